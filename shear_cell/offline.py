"""Offline simulation pipeline: Simulator -> encoder model -> rosbag2 bag, in chunks.

The same topics and types the node graph records (msg_docs/topics.yaml):
``/clock`` and ``/ground_truth/*`` at the ground-truth rate,
``/encoder/joint_states`` at the encoder rate, ``/motor/command`` on every
change of omega_D and once per simulated second (keep-alive), and the
latched ``/shear_cell/scene`` (resolved scene YAML + seed, also stored in
the bag metadata ``custom_data``). Log times equal the header stamps
(simulated time, ns); within a chunk messages are written in time order
(ties: the topic order above). Memory is flat in the run length: the run
advances ``chunk_duration`` simulated seconds at a time.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from shear_cell import __version__
from shear_cell.encoder.model import EncoderModel, EncoderSamples
from shear_cell.errors import BagError, ParameterError
from shear_cell.progress import Progress
from shear_cell.recording import messages as M
from shear_cell.recording import topics as T
from shear_cell.recording.writer import SCENE_KEY, SEED_KEY, BagWriter
from shear_cell.scenes import scene_to_yaml, validate_scene
from shear_cell.scenes.spec import Scene

__all__ = ["DEFAULT_CHUNK", "TOPIC_ORDER", "OfflineResult", "simulate_encoder", "simulate_to_bag"]

#: Simulated seconds per chunk.
DEFAULT_CHUNK = 10.0
#: Topics written by the offline simulator, in tie-break order.
TOPIC_ORDER: tuple[str, ...] = (T.CLOCK, T.SCENE, T.MOTOR_COMMAND, T.GT_JOINTS, T.GT_FRICTION, T.ENCODER)

GT_JOINT_NAMES = ("motor", "spring", "plate")
FRICTION_NAMES = ("tau_d", "tau_s")
ENCODER_NAMES = ("motor", "plate")


class _Simulator(Protocol):
    t: float

    def run(self, t_end: float) -> Any: ...


SimulatorFactory = Callable[[Scene, int], _Simulator]


@dataclass(frozen=True)
class OfflineResult:
    """Summary of an offline run.

    Attributes
    ----------
    path : Path
        Bag directory written.
    storage : str
        'mcap' or 'sqlite3'.
    seed : int
        Seed of the simulator and the encoder jitter.
    duration : float
        Simulated time (s).
    counts : dict
        Messages written per topic.
    mean_velocity : float
        (phi(end) - phi(0)) / duration (rad/s); equals omega_D on long runs.
    stuck_fraction : float
        Fraction of ground-truth samples with the plate stuck.
    wall_time : float
        Wall-clock time of the run (s).
    """

    path: Path
    storage: str
    seed: int
    duration: float
    counts: dict[str, int] = field(default_factory=dict)
    mean_velocity: float = math.nan
    stuck_fraction: float = math.nan
    wall_time: float = 0.0


def _default_factory(scene: Scene, seed: int) -> _Simulator:
    from shear_cell.plate.simulator import Simulator

    return Simulator(scene, seed)


def _ns(t: NDArray[np.float64]) -> NDArray[np.int64]:
    return np.rint(np.asarray(t, dtype=np.float64) * 1e9).astype(np.int64)


class _CommandTracker:
    """Decides when /motor/command is published: on change and each new second."""

    def __init__(self) -> None:
        self.last_omega = math.nan
        self.last_second = -1

    def select(self, t_ns: NDArray[np.int64], omega: NDArray[np.float64]) -> NDArray[np.intp]:
        if t_ns.size == 0:
            return np.empty(0, dtype=np.intp)
        prev_omega = np.concatenate(([self.last_omega], omega[:-1]))
        second = t_ns // 1_000_000_000
        prev_second = np.concatenate(([self.last_second], second[:-1]))
        mask = (omega != prev_omega) | (second != prev_second)
        self.last_omega = float(omega[-1])
        self.last_second = int(second[-1])
        return np.flatnonzero(mask)


def _chunk_messages(gt: Any, enc: EncoderSamples, kappa: float,
                    commands: _CommandTracker) -> tuple[list[NDArray[np.int64]], list[list[bytes]], list[int]]:
    """Serialize one chunk; returns per-topic stamps, CDR lists and topic indices."""
    t_ns = _ns(gt.t)
    spring = kappa * np.asarray(gt.stretch, dtype=np.float64)
    tau = np.asarray(gt.tau_d, dtype=np.float64) + np.asarray(gt.tau_s, dtype=np.float64)
    omega_d = np.asarray(gt.omega_d, dtype=np.float64)
    v = np.asarray(gt.v, dtype=np.float64)
    stamps: list[NDArray[np.int64]] = []
    cdrs: list[list[bytes]] = []
    order: list[int] = []

    def add(topic: str, s: NDArray[np.int64], c: list[bytes]) -> None:
        stamps.append(s)
        cdrs.append(c)
        order.append(TOPIC_ORDER.index(topic))

    add(T.CLOCK, t_ns, M.clock_cdr(t_ns))
    sel = commands.select(t_ns, omega_d)
    add(T.MOTOR_COMMAND, t_ns[sel], M.twist_stamped_cdr(t_ns[sel], "motor", angular_z=omega_d[sel]))
    add(T.GT_JOINTS, t_ns, M.joint_state_cdr(
        t_ns, GT_JOINT_NAMES,
        np.column_stack((gt.theta_d, gt.stretch, gt.phi)),
        np.column_stack((omega_d, omega_d - v, v)),
        np.column_stack((spring, spring, tau)),
    ))
    add(T.GT_FRICTION, t_ns, M.joint_state_cdr(t_ns, FRICTION_NAMES, None, None,
                                               np.column_stack((gt.tau_d, gt.tau_s))))
    e_ns = _ns(enc.t)
    add(T.ENCODER, e_ns, M.joint_state_cdr(e_ns, ENCODER_NAMES, np.column_stack((enc.theta_d, enc.phi))))
    return stamps, cdrs, order


def _write_sorted(bag: BagWriter, stamps: list[NDArray[np.int64]], cdrs: list[list[bytes]],
                  order: list[int]) -> None:
    t_all = np.concatenate(stamps)
    k_all = np.concatenate([np.full(s.size, k, dtype=np.int64) for s, k in zip(stamps, order, strict=True)])
    flat = [c for cs in cdrs for c in cs]
    perm = np.lexsort((k_all, t_all))
    bag.write_batch(TOPIC_ORDER, k_all[perm], t_all[perm], [flat[i] for i in perm.tolist()])


def _check_run(duration: float, seed: int, chunk_duration: float) -> None:
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not (math.isfinite(duration) and duration > 0):
        raise ParameterError("--duration", duration, "a finite number of seconds > 0")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ParameterError("--seed", seed, "an integer >= 0")
    if not (math.isfinite(chunk_duration) and chunk_duration > 0):
        raise ParameterError("chunk_duration", chunk_duration, "a finite number of seconds > 0")


def _check_inputs(duration: float, seed: int, chunk_duration: float, storage: str, out: Path) -> None:
    _check_run(duration, seed, chunk_duration)
    if storage not in ("mcap", "sqlite3"):
        raise ParameterError("--storage", storage, "one of 'mcap', 'sqlite3'")
    if out.exists():
        raise BagError(f"{out} exists already; refusing to overwrite it "
                       "(choose another --out or remove it)")


def _run_chunks(sim: _Simulator, encoder: EncoderModel, duration: float,
                chunk_duration: float) -> Iterator[tuple[float, Any, EncoderSamples]]:
    """``(t_end, ground truth, encoder samples)`` per non-empty chunk of ``chunk_duration`` simulated seconds."""
    n_chunks = max(1, math.ceil(duration / chunk_duration - 1e-12))
    for k in range(1, n_chunks + 1):
        t_end = duration if k == n_chunks else min(k * chunk_duration, duration)
        gt = sim.run(t_end)
        if len(gt.t):
            yield t_end, gt, encoder.push(gt.t, gt.theta_d, gt.phi, gt.omega_d, gt.v)


def simulate_encoder(scene: Scene, seed: int, duration: float, *,
                     chunk_duration: float = DEFAULT_CHUNK) -> Iterator[tuple[Any, EncoderSamples]]:
    """``(ground truth, encoder samples)`` chunks of ``scene`` for ``duration`` s, in memory.

    The same simulator, encoder model and seeds as :func:`simulate_to_bag`,
    so the encoder samples equal what that bag records (for notebooks,
    benchmarks and the analysis' bootstrap: no bag I/O).

    Raises
    ------
    ParameterError
        Bad scene, duration, seed or chunk duration (before any work).
    """
    _check_run(duration, seed, chunk_duration)
    validate_scene(scene)
    sim = _default_factory(scene, int(seed))
    for _, gt, enc in _run_chunks(sim, EncoderModel(scene.encoder, int(seed)), float(duration), chunk_duration):
        yield gt, enc


def simulate_to_bag(scene: Scene, seed: int, duration: float, out: str | Path, *,
                    storage: str = "mcap", chunk_duration: float = DEFAULT_CHUNK,
                    progress: bool | None = None,
                    simulator_factory: SimulatorFactory | None = None) -> OfflineResult:
    """Simulate ``scene`` for ``duration`` seconds and record it as a rosbag2 bag.

    Parameters
    ----------
    scene : Scene
        Validated again here (nothing runs on a bad scene).
    seed : int
        Seed of the landscape and of the encoder jitter (>= 0); recorded.
    duration : float
        Simulated time (s), > 0.
    out : str or Path
        Bag directory to create (must not exist).
    storage : {'mcap', 'sqlite3'}
        rosbag2 storage plugin.
    chunk_duration : float
        Simulated seconds per chunk (memory bound; the results do not
        depend on it).
    progress : bool, optional
        Progress bar on stderr; default: when stderr is a terminal.
    simulator_factory : callable, optional
        ``(scene, seed) -> simulator`` with the
        ``shear_cell.plate.simulator.Simulator`` interface (default: that class).

    Returns
    -------
    OfflineResult

    Raises
    ------
    ParameterError
        Bad scene, duration, seed or storage (before any work).
    BagError
        ``out`` exists already or the bag cannot be written.
    """
    out = Path(out)
    _check_inputs(duration, seed, chunk_duration, storage, out)
    validate_scene(scene)
    seed = int(seed)
    duration = float(duration)
    factory = simulator_factory or _default_factory
    sim = factory(scene, seed)
    encoder = EncoderModel(scene.encoder, seed)
    text = scene_to_yaml(scene, seed)
    meta = {SCENE_KEY: text, SEED_KEY: str(seed), "shear_cell.producer": "shear-cell simulate",
            "shear_cell.version": __version__, "shear_cell.duration": repr(duration)}
    commands = _CommandTracker()
    start = time.monotonic()
    phi0 = phi1 = math.nan
    stuck = 0
    n_gt = 0
    with BagWriter(out, storage, metadata=meta) as bag, \
            Progress(duration, "simulate", unit="s", enabled=progress) as bar:  # type: ignore[arg-type]
        for topic in TOPIC_ORDER:
            bag.add_contract_topic(topic)
        bag.write_raw(T.SCENE, 0, M.serialize(M.string_msg(text), M.STRING))
        for t_end, gt, enc in _run_chunks(sim, encoder, duration, chunk_duration):
            _write_sorted(bag, *_chunk_messages(gt, enc, scene.spring.kappa, commands))
            if math.isnan(phi0):
                phi0 = float(gt.phi[0])
            phi1 = float(gt.phi[-1])
            stuck += int(np.count_nonzero(gt.stuck))
            n_gt += len(gt.t)
            bar.update(t_end)
        counts = dict(bag.counts)
    return OfflineResult(
        path=out, storage=storage, seed=seed, duration=duration, counts=counts,
        mean_velocity=(phi1 - phi0) / duration, stuck_fraction=stuck / n_gt if n_gt else math.nan,
        wall_time=time.monotonic() - start,
    )
