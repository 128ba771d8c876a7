"""``encoder`` node: the two optical encoders (motor angle theta_D, plate angle phi).

Publishes ``encoder/joint_states`` (names ``joint_names``, default motor,
plate; positions quantized to ``resolution``, rad) at ``rate``. The source
of the samples is a backend chosen by the ``backend`` parameter
(:data:`BACKENDS`):

- ``sim``: :class:`shear_cell.encoder.model.EncoderModel` fed with
  plate_sim's ``ground_truth/joint_states`` (decoded in batches); sample
  times k/rate (+ jitter), positions by cubic Hermite interpolation of the
  ground truth, then quantized.

A hardware backend implements :class:`Backend` (``start(node)`` then call
``node.emit(t, theta_d, phi)`` with arrays) and is added to
:data:`BACKENDS`; nothing else changes. Encoder parameters default to the
latched scene's ``encoder`` section (``rate``/``resolution``/``jitter`` < 0
or 0 = from the scene), the jitter seed to the scene's seed.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from shear_cell.encoder.model import EncoderModel
from shear_cell.nodes import tables
from shear_cell.nodes.base import ShearCellNode
from shear_cell.nodes.entry import run
from shear_cell.nodes.io import BatchedInput, publish_raw
from shear_cell.recording.messages import joint_state_cdr, joint_state_layout
from shear_cell.scenes.spec import EncoderSpec, Scene

__all__ = ["BACKENDS", "Backend", "Encoder", "SimBackend", "main"]

GT = "ground_truth/joint_states"


class Backend(Protocol):
    """Source of encoder samples."""

    def start(self, node: Encoder) -> None:
        """Set up inputs (subscriptions, devices); call ``node.emit`` with samples."""

    def flush(self) -> None:
        """Process buffered input (called every ``process_period`` of wall time)."""


class SimBackend:
    """Encoder samples from the simulated ground truth (EncoderModel)."""

    def start(self, node: Encoder) -> None:
        """Subscribe to plate_sim's ground truth."""
        assert node.spec is not None and node.scene is not None
        self.node = node
        self.model = EncoderModel(node.spec, node.encoder_seed)
        self.layout = joint_state_layout(("motor", "spring", "plate"), 3, 3, 3)
        self.rate = float(node.scene.output.rate)
        self.period = 1.0 / self.rate
        self.period_ns = 1e9 / self.rate
        self.prev_ns: int | None = None
        self.input: BatchedInput = node.batched_input(GT, self.flush)

    def flush(self) -> None:
        """Decode what arrived, sample it, publish."""
        raws = self.input.take()
        if not raws:
            return
        node = self.node
        rec, ok = self.layout.decode(raws)
        if not ok.all():
            node.skip(GT, {"not the layout plate_sim publishes": int((~ok).sum())},
                      "names [motor, spring, plate] with 3 positions, velocities and efforts")
            rec = rec[ok]
        if rec.size == 0:
            return
        t_ns = rec["sec"].astype(np.int64) * 1_000_000_000 + rec["nanosec"].astype(np.int64)
        self._count_gaps(t_ns)
        # exact ground-truth times k * (1/rate), as the simulator computes them
        t = np.round(t_ns * 1e-9 * self.rate) * self.period
        pos, vel = rec["position"], rec["velocity"]
        out = self.model.push(t, pos[:, 0], pos[:, 2], vel[:, 0], vel[:, 2])
        node.emit(out.t, out.theta_d, out.phi)
        node.report_progress(int(t_ns[-1]))

    def _count_gaps(self, t_ns: NDArray[np.int64]) -> None:
        prev = self.prev_ns if self.prev_ns is not None else int(t_ns[0]) - round(self.period_ns)
        steps = np.diff(np.concatenate([[prev], t_ns])) / self.period_ns
        missing = int(np.round(steps).sum() - steps.size)
        self.prev_ns = int(t_ns[-1])
        if missing > 0:
            self.node.counters.drops += missing
            self.node.error(f"{GT}: {missing} message(s) missing before t={int(t_ns[-1])} ns", key="gt gaps")


BACKENDS: dict[str, type[Backend]] = {"sim": SimBackend}
"""Encoder backends by name (the ``backend`` parameter; the names are also listed in
:data:`shear_cell.nodes.tables.ENCODER_BACKENDS`, which the parameter table offers)."""
if tuple(BACKENDS) != tables.ENCODER_BACKENDS:
    raise ImportError(f"encoder backends {list(BACKENDS)} differ from tables.ENCODER_BACKENDS")


class Encoder(ShearCellNode):
    """Samples and quantizes motor and plate angles."""

    NAME = "encoder"
    PARAMS = tables.ENCODER

    def __init__(self) -> None:
        super().__init__()
        self.scene: Scene | None = None
        self.spec: EncoderSpec | None = None
        self.encoder_seed = 0
        self.backend: Backend | None = None
        self.names = tuple(str(n) for n in self.p["joint_names"])
        self.pub = self.publisher("encoder/joint_states")
        self.await_scene(self._configure)
        self.create_timer(self.p["process_period"], self._flush, clock=self._wall)

    def validate(self, values: dict[str, Any]) -> None:
        tables.CHECKS[self.NAME](values)

    def _configure(self, scene: Scene, seed: int | None) -> None:
        spec = scene.encoder
        if self.p["rate"] > 0:
            spec = dataclasses.replace(spec, rate=float(self.p["rate"]))
        if self.p["resolution"] >= 0:
            spec = dataclasses.replace(spec, resolution=float(self.p["resolution"]))
        if self.p["jitter"] >= 0:
            spec = dataclasses.replace(spec, jitter=float(self.p["jitter"]))
        self.scene, self.spec = scene, spec
        self.encoder_seed = int(self.p["seed"]) if self.p["seed"] >= 0 else int(seed or 0)
        backend = BACKENDS[self.p["backend"]]()
        backend.start(self)
        self.backend = backend
        self.log_info(f"backend {self.p['backend']}: rate {spec.rate} Hz, resolution "
                      f"{spec.resolution} rad, jitter {spec.jitter} s")

    def ready_extra(self) -> list[str]:
        if self.backend is None:
            return ["the latched shear_cell/scene (from plate_sim): the encoder section and seed"]
        return []

    def emit(self, t: NDArray[np.float64], theta_d: NDArray[np.float64], phi: NDArray[np.float64]) -> None:
        """Publish encoder samples (times s, angles rad, already quantized)."""
        if len(t) == 0:
            return
        t_ns = np.round(np.asarray(t) * 1e9).astype(np.int64)
        self.counters.sent["encoder/joint_states"] += publish_raw(
            self.pub, joint_state_cdr(t_ns, self.names, np.column_stack([theta_d, phi])))

    def _flush(self) -> None:
        if self.backend is not None:
            self.backend.flush()

    def finish(self) -> None:
        self._flush()
        self.wait_acked([self.pub])

    def diagnostic_values(self) -> dict[str, Any]:
        if self.spec is None:
            return {"backend": self.p["backend"], "scene": "waiting"}
        return {"backend": self.p["backend"], "rate (Hz)": self.spec.rate,
                "resolution (rad)": self.spec.resolution, "jitter (s)": self.spec.jitter}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``encoder`` executable."""
    return run(Encoder, argv)


if __name__ == "__main__":
    raise SystemExit(main())
