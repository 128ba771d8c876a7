"""Offline simulation pipeline: Simulator -> encoder model -> rosbag2 bag, in chunks.

The same topics and types the node graph records (msg_docs/topics.yaml), as
chosen by a :class:`Recording`: ``/encoder/joint_states`` at the encoder
rate (group ``encoder``), ``/ground_truth/joint_states`` and
``/ground_truth/friction`` at the ground-truth rate or a divisor of it
(``ground_truth``), ``/clock`` at that rate (``clock``); always the latched
``/shear_cell/scene`` (resolved scene YAML + seed, also in the bag
metadata ``custom_data``) and ``/motor/command`` on every change of
omega_D and once per simulated second. Log times equal the header stamps
(simulated time, ns); messages are in time order (ties: the order of
:data:`TOPIC_ORDER`). Memory is flat in the run length: the run advances
``chunk_duration`` simulated seconds at a time, each chunk encoded as
fixed-layout CDR arrays and written as one batch (the MCAP writer
compresses on a second thread).

A run ends early, with a finished bag, when ``stop()`` returns true between
two chunks (the CLI's SIGINT/SIGTERM handlers) or when the disk is full
(:class:`~shear_cell.errors.BagError` saying what was kept).

The encoder samples the ground truth between its samples (cubic Hermite),
so its record ends at the last ground-truth sample ``k / output.rate <=
duration``; ``output.rate`` must therefore be at least ``1 / duration``.
"""
from __future__ import annotations

import math
import shutil
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from shear_cell import __version__
from shear_cell.encoder.model import EncoderModel, EncoderSamples
from shear_cell.errors import BagError, ParameterError
from shear_cell.progress import Progress
from shear_cell.recording import messages as M  # noqa: N812 (M: the message module)
from shear_cell.recording import topics as T  # noqa: N812 (T: the topic contract)
from shear_cell.recording.mcap_writer import CHUNKINGS
from shear_cell.recording.writer import SCENE_KEY, SEED_KEY, BagWriter
from shear_cell.scenes import scene_to_yaml, validate_scene
from shear_cell.scenes.schema import MAX_RATE
from shear_cell.scenes.spec import Scene
from shear_cell.seeds import check_seed

__all__ = ["DEFAULT_CHUNK", "DEFAULT_SEED", "GROUPS", "RECORD_ALL", "RECORD_DEFAULT", "TOPIC_ORDER",
           "OfflineResult", "Recording", "simulate_encoder", "simulate_to_bag"]

#: Simulated seconds per chunk.
DEFAULT_CHUNK = 10.0
#: Seed of ``shear-cell simulate`` when none is given (recorded in the bag like any seed).
DEFAULT_SEED = 0
#: Topics written by the offline simulator, in tie-break order.
TOPIC_ORDER: tuple[str, ...] = (T.CLOCK, T.SCENE, T.MOTOR_COMMAND, T.GT_JOINTS, T.GT_FRICTION, T.ENCODER)
#: Recording groups and their topics (the scene and the motor commands are always recorded).
GROUPS: dict[str, tuple[str, ...]] = {
    "encoder": (T.ENCODER,),
    "ground_truth": (T.GT_JOINTS, T.GT_FRICTION),
    "clock": (T.CLOCK,),
}
ALWAYS: tuple[str, ...] = (T.SCENE, T.MOTOR_COMMAND)

GT_JOINT_NAMES = ("motor", "spring", "plate")
FRICTION_NAMES = ("tau_d", "tau_s")
ENCODER_NAMES = ("motor", "plate")

#: Largest stamp: builtin_interfaces/Time has int32 seconds.
MAX_DURATION = float(2**31 - 1)
#: Highest ground-truth rate (Hz): the scene schema's one rate bound (scenes.schema.MAX_RATE).
MAX_OUTPUT_RATE = MAX_RATE
#: Most samples of one stream held in memory per chunk (~100 MB per stream).
MAX_CHUNK_SAMPLES = 10_000_000
#: zstd shrinks these records at most ~10x (measured 4-10x); the disk check assumes 20x.
_MAX_COMPRESSION = 20.0


@dataclass(frozen=True)
class Recording:
    """What a simulated bag holds.

    Attributes
    ----------
    groups : tuple of str
        Any of :data:`GROUPS` (``encoder``, ``ground_truth``, ``clock``); the
        scene and the motor commands are always recorded.
    ground_truth_rate : float, optional
        Rate (Hz) of the recorded ground truth and clock, a divisor of
        ``output.rate`` (every k-th sample is kept); None = ``output.rate``.
        The simulation and the encoder always use every ground-truth sample.
    compression : {'zstd', 'lz4', 'none'}, optional
        MCAP chunk compression (default zstd); sqlite3: none.
    chunking : {'auto', 'time', 'topic'}
        Which topics share an MCAP chunk (:class:`~shear_cell.recording.writer.BagWriter`;
        'auto' = 'time' here: chunks cut by simulated time, all topics together).
    """

    groups: tuple[str, ...] = ("encoder", "ground_truth", "clock")
    ground_truth_rate: float | None = None
    compression: str | None = None
    chunking: str = "auto"

    def topics(self) -> tuple[str, ...]:
        """The recorded topics, in :data:`TOPIC_ORDER`."""
        wanted = set(ALWAYS).union(*(GROUPS[g] for g in self.groups))
        return tuple(t for t in TOPIC_ORDER if t in wanted)

    def decimation(self, output_rate: float) -> int:
        """Keep every k-th ground-truth sample; ParameterError unless the rate divides ``output_rate``."""
        if self.ground_truth_rate is None:
            return 1
        rate = self.ground_truth_rate
        ratio = output_rate / rate if isinstance(rate, (int, float)) and rate > 0 else math.nan
        k = round(ratio) if math.isfinite(ratio) else 0
        if k < 1 or abs(ratio - k) > 1e-9 * k:
            raise ParameterError("ground_truth_rate", rate,
                                 f"output.rate / k for an integer k >= 1 (output.rate = {output_rate:g} Hz)")
        return k

    def check(self, output_rate: float) -> None:
        """ParameterError for unknown groups or a ground-truth rate that does not divide ``output_rate``."""
        unknown = [g for g in self.groups if g not in GROUPS]
        if unknown or not self.groups:
            raise ParameterError("record", ",".join(self.groups),
                                 f"a comma-separated subset of {', '.join(GROUPS)}")
        if self.chunking not in CHUNKINGS:
            raise ParameterError("chunking", self.chunking, "one of " + ", ".join(CHUNKINGS))
        self.decimation(output_rate)


#: Everything at full rate (the library default; what the node graph records of the simulator).
RECORD_ALL = Recording()
#: The CLI default: encoder at its rate, ground truth at 100 Hz (10 ms, the experiment's resampling), no clock.
RECORD_DEFAULT = Recording(groups=("encoder", "ground_truth"), ground_truth_rate=100.0)


class _Simulator(Protocol):
    @property
    def t(self) -> float: ...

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
        Simulated time recorded (s): the requested duration, or less if the run was stopped.
    counts : dict
        Messages written per topic.
    mean_velocity : float
        (phi(end) - phi(0)) / duration (rad/s); equals omega_D on long runs.
    stuck_fraction : float
        Fraction of ground-truth samples with the plate stuck.
    wall_time : float
        Wall-clock time of the run (s).
    stopped : str
        Why the run ended before ``duration`` ('' if it did not), e.g. 'SIGTERM'.
    bag_bytes : int
        Size of the bag directory (bytes).
    times : dict
        Wall time (s) spent simulating, in the encoder model, encoding and writing.
    """

    path: Path
    storage: str
    seed: int
    duration: float
    counts: dict[str, int] = field(default_factory=dict)
    mean_velocity: float = math.nan
    stuck_fraction: float = math.nan
    wall_time: float = 0.0
    stopped: str = ""
    bag_bytes: int = 0
    times: dict[str, float] = field(default_factory=dict)


def _default_factory(scene: Scene, seed: int) -> _Simulator:
    from shear_cell.plate.simulator import Simulator  # noqa: PLC0415 (numba: 0.6 s, only when a run starts)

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


def _chunk_blocks(gt: Any, enc: EncoderSamples, kappa: float, commands: _CommandTracker, topics: Sequence[str],
                  keep: int, rate: float) -> list[tuple[str, NDArray[np.int64], NDArray[np.uint8]]]:
    """One chunk as one (topic, stamps, CDR rows) block per recorded topic, in :data:`TOPIC_ORDER`."""
    t_ns = _ns(gt.t)
    omega_d = np.asarray(gt.omega_d, dtype=np.float64)
    blocks: list[tuple[str, NDArray[np.int64], NDArray[np.uint8]]] = []
    sel = commands.select(t_ns, omega_d)
    if keep > 1:
        k = np.rint(np.asarray(gt.t, dtype=np.float64) * rate).astype(np.int64)
        rows = np.flatnonzero(k % keep == 0)
    else:
        rows = np.arange(t_ns.size)
    g_ns = t_ns[rows]
    for topic in topics:
        if topic == T.CLOCK:
            blocks.append((topic, g_ns, M.clock_array(g_ns)))
        elif topic == T.MOTOR_COMMAND:
            blocks.append((topic, t_ns[sel], M.twist_stamped_array(t_ns[sel], "motor", angular_z=omega_d[sel])))
        elif topic == T.GT_JOINTS:
            stretch = np.asarray(gt.stretch, dtype=np.float64)[rows]
            v = np.asarray(gt.v, dtype=np.float64)[rows]
            om = omega_d[rows]
            spring = kappa * stretch
            tau = np.asarray(gt.tau_d, dtype=np.float64)[rows] + np.asarray(gt.tau_s, dtype=np.float64)[rows]
            position = np.column_stack((np.asarray(gt.theta_d)[rows], stretch, np.asarray(gt.phi)[rows]))
            blocks.append((topic, g_ns, M.joint_state_array(
                g_ns, GT_JOINT_NAMES, position, np.column_stack((om, om - v, v)),
                np.column_stack((spring, spring, tau)))))
        elif topic == T.GT_FRICTION:
            blocks.append((topic, g_ns, M.joint_state_array(
                g_ns, FRICTION_NAMES, None, None,
                np.column_stack((np.asarray(gt.tau_d)[rows], np.asarray(gt.tau_s)[rows])))))
        elif topic == T.ENCODER:
            e_ns = _ns(enc.t)
            blocks.append((topic, e_ns, M.joint_state_array(e_ns, ENCODER_NAMES,
                                                            np.column_stack((enc.theta_d, enc.phi)))))
    return blocks


def _check_run(scene: Scene, duration: float, seed: int, chunk_duration: float) -> int:
    """ParameterError for a bad duration, seed or chunk (before any work); returns the seed as int."""
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) \
            or not (math.isfinite(duration) and 0 < duration <= MAX_DURATION):
        raise ParameterError("--duration", duration,
                             f"a number of seconds in (0, {MAX_DURATION:.0f}] (header stamps have int32 seconds)")
    seed = check_seed(seed, "--seed")
    EncoderModel(scene.encoder, seed)  # validates encoder.rate, resolution, jitter
    rate = scene.output.rate
    if isinstance(rate, (int, float)) and rate > MAX_OUTPUT_RATE:
        raise ParameterError("output.rate", rate, f"a rate in (0, {MAX_OUTPUT_RATE:.0e}] Hz")
    if isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0 and rate * duration < 1:
        raise ParameterError("output.rate", rate,
                             f">= 1/--duration = {1 / duration:.6g} Hz: the encoder samples between ground-truth "
                             "samples, so a run needs at least two of them")
    fastest = max(scene.output.rate, scene.encoder.rate)
    hi = MAX_CHUNK_SAMPLES / fastest if math.isfinite(fastest) and fastest > 0 else math.inf
    if isinstance(chunk_duration, bool) or not isinstance(chunk_duration, (int, float)) \
            or not (math.isfinite(chunk_duration) and 1e-3 <= chunk_duration <= hi):
        raise ParameterError("--chunk", chunk_duration,
                             f"a number of seconds in [0.001, {hi:.6g}] (at most {MAX_CHUNK_SAMPLES:.0e} samples "
                             f"of the fastest stream, {fastest:g} Hz, per chunk)")
    return seed


def _uncompressed_rate(scene: Scene, record: Recording) -> float:
    """Bag bytes per simulated second without compression (MCAP records and indices)."""
    gt_rate = scene.output.rate / record.decimation(scene.output.rate)
    per = {T.CLOCK: (43, gt_rate), T.GT_JOINTS: (187, gt_rate), T.GT_FRICTION: (107, gt_rate),
           T.ENCODER: (107, scene.encoder.rate), T.MOTOR_COMMAND: (107, 1.0)}
    return sum((size + 16) * rate for topic, (size, rate) in per.items() if topic in record.topics())


def _check_output(out: Path, storage: str, scene: Scene, record: Recording, duration: float) -> None:
    if storage not in ("mcap", "sqlite3"):
        raise ParameterError("--storage", storage, "one of 'mcap', 'sqlite3'")
    record.check(scene.output.rate)
    if out.exists():
        raise BagError(f"{out} exists already; refusing to overwrite it (choose another --out or remove it)")
    parent = next((p for p in out.absolute().parents if p.exists()), Path("/"))
    free = shutil.disk_usage(parent).free
    ratio = 1.0 if storage == "sqlite3" or record.compression == "none" else _MAX_COMPRESSION
    need = _uncompressed_rate(scene, record) * duration / ratio
    if need > free:
        raise ParameterError("--duration", duration,
                             f"at most ~{free * ratio / _uncompressed_rate(scene, record):.3g} s: the bag would need "
                             f"at least ~{need / 1e9:.3g} GB and {parent} has {free / 1e9:.3g} GB free")


def _run_chunks(sim: _Simulator, encoder: EncoderModel, duration: float, chunk_duration: float,
                times: dict[str, float] | None = None, wall_target: float | None = None
                ) -> Iterator[tuple[float, Any, EncoderSamples]]:
    """``(t_end, ground truth, encoder samples)`` per non-empty chunk of at most ``chunk_duration`` simulated s.

    With ``wall_target`` (s) a chunk that took longer than that in wall time makes the next ones
    shorter (down to 1 ms simulated), so that a slow scene still hands its samples to the bag
    writer (and sees a stop request) about every ``wall_target`` seconds. The results do not
    depend on where chunks end (the simulator and the encoder model are chunk-invariant).
    """
    clock = time.perf_counter
    span = chunk_duration
    k = 0  # chunks end on the grid j * chunk_duration unless they have to be shorter
    t = 0.0
    while True:
        grid = min((k + 1) * chunk_duration, duration)
        t_end = grid if t + span >= grid * (1 - 1e-12) else t + span
        t0 = clock()
        gt = sim.run(t_end)
        t1 = clock()
        if t_end == grid:
            k += 1
        if len(gt.t):
            enc = encoder.push(gt.t, gt.theta_d, gt.phi, gt.omega_d, gt.v)
            if times is not None:
                times["simulate"] = times.get("simulate", 0.0) + t1 - t0
                times["encoder"] = times.get("encoder", 0.0) + clock() - t1
            yield t_end, gt, enc
        if t_end >= duration:
            return
        if wall_target is not None:
            wall = clock() - t0
            span = min(chunk_duration, max(1e-3, (t_end - t) * wall_target / wall)) if wall > wall_target \
                else min(chunk_duration, 2 * span)
        t = t_end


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
    validate_scene(scene)
    seed = _check_run(scene, duration, seed, chunk_duration)
    sim = _default_factory(scene, seed)
    for _, gt, enc in _run_chunks(sim, EncoderModel(scene.encoder, seed), float(duration), chunk_duration):
        yield gt, enc


def _dir_bytes(path: Path) -> int:
    try:
        return sum(p.stat().st_size for p in path.iterdir() if p.is_file())
    except OSError:
        return 0


def simulate_to_bag(scene: Scene, seed: int, duration: float, out: str | Path, *,
                    storage: str = "mcap", chunk_duration: float = DEFAULT_CHUNK,
                    progress: bool | None = None, simulator_factory: SimulatorFactory | None = None,
                    record: Recording = RECORD_ALL, stop: Callable[[], str] | None = None) -> OfflineResult:
    """Simulate ``scene`` for ``duration`` seconds and record it as a rosbag2 bag.

    Parameters
    ----------
    scene : Scene
        Validated again here (nothing runs on a bad scene).
    seed : int
        Seed of the landscape and of the encoder jitter, in [0, 2**63 - 1]; recorded.
    duration : float
        Simulated time (s), in (0, 2**31 - 1].
    out : str or Path
        Bag directory to create (must not exist).
    storage : {'mcap', 'sqlite3'}
        rosbag2 storage plugin.
    chunk_duration : float
        Simulated seconds per chunk (memory bound; the results do not
        depend on it), >= 0.001 s and at most 1e7 samples of the fastest stream.
    progress : bool, optional
        Progress on stderr: True a bar, False nothing, None (default) a bar
        on a terminal, else a line every few seconds.
    simulator_factory : callable, optional
        ``(scene, seed) -> simulator`` with the
        ``shear_cell.plate.simulator.Simulator`` interface (default: that class).
    record : Recording
        Topics and ground-truth rate to record (default: everything at full rate).
    stop : callable, optional
        Polled between chunks: a non-empty string (the reason, e.g.
        'SIGTERM') ends the run early with a finished bag.

    Returns
    -------
    OfflineResult

    Raises
    ------
    ParameterError
        Bad scene, duration, seed, chunk, storage or recording (before any work),
        or a duration whose bag cannot fit on the disk.
    BagError
        ``out`` exists already or cannot be created, or the disk filled up
        (the bag is then closed with what fitted, and the message says so).
    """
    out = Path(out)
    validate_scene(scene)
    seed = _check_run(scene, duration, seed, chunk_duration)
    duration = float(duration)
    _check_output(out, storage, scene, record, duration)
    factory = simulator_factory or _default_factory
    sim = factory(scene, seed)
    encoder = EncoderModel(scene.encoder, seed)
    text = scene_to_yaml(scene, seed)
    keep = record.decimation(scene.output.rate)
    topics = record.topics()
    meta = {SCENE_KEY: text, SEED_KEY: str(seed), "shear_cell.producer": "shear-cell simulate",
            "shear_cell.version": __version__, "shear_cell.duration": repr(duration),
            "shear_cell.record": ",".join(record.groups),
            "shear_cell.ground_truth_rate": repr(scene.output.rate / keep)}
    commands = _CommandTracker()
    start = time.monotonic()
    phi0 = phi1 = math.nan
    stuck = 0
    n_gt = 0
    reached = 0.0
    stopped = ""
    times: dict[str, float] = {}
    clock = time.perf_counter
    with BagWriter(out, "sqlite3" if storage == "sqlite3" else "mcap", metadata=meta,
                   compression=record.compression,
                   chunking="time" if record.chunking == "auto" else record.chunking) as bag, \
            Progress(duration, "simulate", unit="s", enabled=progress) as bar:
        for topic in topics:
            bag.add_contract_topic(topic)
        bag.write_raw(T.SCENE, 0, M.serialize(M.string_msg(text), M.STRING))
        for t_end, gt, enc in _run_chunks(sim, encoder, duration, chunk_duration, times, wall_target=0.5):
            t0 = clock()
            blocks = _chunk_blocks(gt, enc, scene.spring.kappa, commands, [t for t in topics if t != T.SCENE],
                                   keep, scene.output.rate)
            t1 = clock()
            bag.write_blocks(blocks)
            times["encode"] = times.get("encode", 0.0) + t1 - t0
            times["write"] = times.get("write", 0.0) + clock() - t1
            if math.isnan(phi0):
                phi0 = float(gt.phi[0])
            phi1 = float(gt.phi[-1])
            stuck += int(np.count_nonzero(gt.stuck))
            n_gt += len(gt.t)
            reached = t_end
            bar.update(t_end)
            if stop is not None and (stopped := stop()):
                break
        t_close = clock()
    times["write"] = times.get("write", 0.0) + clock() - t_close
    counts = dict(bag.counts)
    return OfflineResult(
        path=out, storage=storage, seed=seed, duration=reached, counts=counts,
        mean_velocity=(phi1 - phi0) / reached if reached > 0 else math.nan,
        stuck_fraction=stuck / n_gt if n_gt else math.nan, wall_time=time.monotonic() - start,
        stopped=stopped, bag_bytes=_dir_bytes(out), times=times,
    )
