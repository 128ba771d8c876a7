"""``encoder`` node: the two optical encoders (motor angle theta_D, plate angle phi).

Publishes ``/encoder/joint_states`` (names motor, plate; positions
quantized to ``resolution``, rad) at ``rate``. The source of the samples
is a backend chosen by the ``backend`` parameter (:data:`BACKENDS`):

- ``sim``: :class:`shear_cell.encoder.model.EncoderModel` fed with
  plate_sim's ``/ground_truth/joint_states`` (raw subscription, decoded in
  batches); sample times k/rate (+ jitter), positions by cubic Hermite
  interpolation of the ground truth, then quantized.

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

from shear_cell.nodes.common import Param, ShearCellNode, publish_raw, run
from shear_cell.nodes.contract import polling_params

ENCODER_NAMES = ("motor", "plate")


class Backend(Protocol):
    """Source of encoder samples."""

    def start(self, node: Encoder) -> None:
        """Set up inputs (subscriptions, devices); call ``node.emit`` with samples."""

    def flush(self) -> None:
        """Process buffered input (called every ``process_period`` of wall time)."""


class SimBackend:
    """Encoder samples from the simulated ground truth (EncoderModel)."""

    GT = "/ground_truth/joint_states"

    def start(self, node: Encoder) -> None:
        from shear_cell.encoder.model import EncoderModel
        from shear_cell.recording.messages import joint_state_layout
        self.node = node
        self.model = EncoderModel(node.spec, node.encoder_seed)
        self.layout = joint_state_layout(("motor", "spring", "plate"), 3, 3, 3)
        self.rate = float(node.scene.output.rate)
        self.period = 1.0 / self.rate
        self.period_ns = 1e9 / self.rate
        self.buf: list[bytes] = []
        self.prev_ns: int | None = None
        self.batch = int(node.p["batch"])
        self.take = node.batched_input(self.GT, self._on_gt)

    def _on_gt(self, cdr: bytes) -> None:
        self.buf.append(cdr)
        if len(self.buf) >= self.batch:
            self.flush()

    def flush(self) -> None:
        self.buf.extend(self.take())
        if not self.buf:
            return
        raws, self.buf = self.buf, []
        node = self.node
        node.counters.received[self.GT] += len(raws)
        rec, ok = self.layout.decode(raws)
        if not ok.all():
            node.error(f"{self.GT}: {int((~ok).sum())} message(s) with an unexpected layout skipped")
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

    def _count_gaps(self, t_ns: np.ndarray) -> None:
        prev = self.prev_ns if self.prev_ns is not None else int(t_ns[0]) - round(self.period_ns)
        steps = np.diff(np.concatenate([[prev], t_ns])) / self.period_ns
        missing = int(np.round(steps).sum() - steps.size)
        self.prev_ns = int(t_ns[-1])
        if missing > 0:
            self.node.counters.drops += missing
            self.node.error(f"{self.GT}: {missing} message(s) missing before t={int(t_ns[-1])} ns")


BACKENDS: dict[str, type] = {"sim": SimBackend}
"""Encoder backends by name (the ``backend`` parameter)."""


class Encoder(ShearCellNode):
    """Samples and quantizes motor and plate angles."""

    NAME = "encoder"
    PARAMS = (
        Param("backend", "sim", "source of the samples", choices=tuple(BACKENDS), read_only=True),
        Param("rate", 0.0, "sample rate (Hz); 0 = the scene's encoder.rate", low=0.0, high=1e6,
              read_only=True),
        Param("resolution", -1.0, "quantization step (rad); 0 = ideal; < 0 = the scene's "
              "encoder.resolution", low=-1.0, high=1.0, read_only=True),
        Param("jitter", -1.0, "sample-time jitter std (s); < 0 = the scene's encoder.jitter",
              low=-1.0, high=1.0, read_only=True),
        Param("seed", -1, "jitter seed; -1 = the scene's seed", low=-1, high=2**63 - 1,
              read_only=True),
        *polling_params("ground-truth messages"),
    )

    def __init__(self) -> None:
        super().__init__()
        self.scene: Any = None
        self.spec: Any = None
        self.encoder_seed = 0
        self.backend: Any = None
        self.pub = self.publisher("/encoder/joint_states")
        self.await_scene(self._configure)
        self._timer = self.create_timer(self.p["process_period"], self._flush, clock=self._wall)

    def _configure(self, scene: Any, seed: int | None) -> None:
        spec = scene.encoder
        if self.p["rate"] > 0:
            spec = dataclasses.replace(spec, rate=float(self.p["rate"]))
        if self.p["resolution"] >= 0:
            spec = dataclasses.replace(spec, resolution=float(self.p["resolution"]))
        if self.p["jitter"] >= 0:
            spec = dataclasses.replace(spec, jitter=float(self.p["jitter"]))
        self.scene, self.spec = scene, spec
        self.encoder_seed = int(self.p["seed"]) if self.p["seed"] >= 0 else int(seed or 0)
        self.backend = BACKENDS[self.p["backend"]]()
        self.backend.start(self)
        self.get_logger().info(f"backend {self.p['backend']}: rate {spec.rate} Hz, resolution "
                               f"{spec.resolution} rad, jitter {spec.jitter} s")

    def ready_extra(self) -> bool:
        return self.backend is not None

    def emit(self, t: np.ndarray, theta_d: np.ndarray, phi: np.ndarray) -> None:
        """Publish encoder samples (times s, angles rad, already quantized)."""
        from shear_cell.recording.messages import joint_state_cdr
        if len(t) == 0:
            return
        t_ns = np.round(np.asarray(t) * 1e9).astype(np.int64)
        self.counters.sent["/encoder/joint_states"] += publish_raw(
            self.pub, joint_state_cdr(t_ns, ENCODER_NAMES, np.column_stack([theta_d, phi])))

    def _flush(self) -> None:
        if self.backend is not None:
            self.backend.flush()

    def input_count(self) -> int:
        buf = getattr(self.backend, "buf", ())
        return sum(self.counters.received.values()) + len(buf)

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

__all__ = ["BACKENDS", "Backend", "Encoder", "SimBackend", "main"]
