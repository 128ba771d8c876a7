"""``torque_estimator`` node: reaction torque from an encoder stream, any driver's.

Input: ``encoder/joint_states``, any standard ``sensor_msgs/JointState``
stream. The motor and plate joints are found by name (``joint_names``,
default ``[motor, plate]``), in any order, among other joints; any
``frame_id``; velocity and effort present or absent; times from the header
stamps (:class:`shear_cell.nodes.decode.JointStateDecoder`: the package's
own layout and every layout seen once are decoded by a template, others by
deserializing). Messages that cannot be used are counted per reason on
/diagnostics and logged once per reason (then throttled) with the layout
expected.

Configuration from parameters alone: ``kappa`` (N m/rad), ``inertia``
(kg m^2), ``rate`` (Hz). A value < 0 (0 for the rate) is taken from the
latched ``shear_cell/scene`` when a plate_sim publishes one; the rate
otherwise is measured (median interval of the first ``window`` stamps).

Output, per encoder sample and ``window // 2`` samples later (the last
``window // 2`` samples of a run, by the offline edge fit, when the node is
stopped with SIGINT/SIGTERM), from
:class:`shear_cell.estimator.StreamingTorqueEstimator` (Savitzky-Golay over
``window`` samples; tau = kappa (theta_D - phi) - I phi'', physics.md sign):

- ``torque/estimate`` (WrenchStamped, torque.z = tau, N m),
- ``torque/plate_velocity`` (TwistStamped, angular.z = phi' rad/s,
  angular.x = smoothed phi rad, angular.y = phi'' rad/s^2),
- with ``angle_grid``, ``torque/angle_grid`` (WrenchStamped, force.x =
  grid angle, torque.z = tau there) from
  :class:`shear_cell.estimator.StreamingAngleResampler` (grid ``grid_step``).
"""
from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from shear_cell.estimator import StreamingAngleResampler, StreamingTorqueEstimator, TorqueEstimate
from shear_cell.nodes import tables
from shear_cell.nodes.base import ShearCellNode
from shear_cell.nodes.decode import JointStateDecoder, median_rate
from shear_cell.nodes.entry import run
from shear_cell.nodes.io import publish_raw
from shear_cell.recording.messages import twist_stamped_cdr, wrench_stamped_cdr
from shear_cell.scenes.spec import Scene
from shear_cell.stamps import NS_PER_S

ENCODER = "encoder/joint_states"
FRAME = "plate"
MAX_EARLY = 100_000
"""Samples held while kappa, inertia or the rate are still unknown (more are counted unusable)."""


class TorqueEstimator(ShearCellNode):
    """Streaming torque estimate from encoder angles."""

    NAME = "torque_estimator"
    PARAMS = tables.TORQUE_ESTIMATOR

    def validate(self, values: dict[str, Any]) -> None:
        tables.CHECKS[self.NAME](values)

    def __init__(self) -> None:
        super().__init__()
        self.decoder = JointStateDecoder(self.p["joint_names"],
                                         deserialize=lambda raw: deserialize_message(raw, JointState))
        self.kappa: float | None = float(self.p["kappa"]) if self.p["kappa"] >= 0 else None
        self.inertia: float | None = float(self.p["inertia"]) if self.p["inertia"] >= 0 else None
        self.rate: float | None = float(self.p["rate"]) if self.p["rate"] > 0 else None
        self.rate_source = "parameter" if self.rate is not None else ""
        self.estimator: StreamingTorqueEstimator | None = None
        self.resampler: StreamingAngleResampler | None = None
        self._early: list[tuple[NDArray[np.int64], NDArray[np.float64]]] = []
        self._epoch_ns: int | None = None   # whole second of the first stamp (0 for simulated time)
        self.pub_tau = self.publisher("torque/estimate")
        self.pub_vel = self.publisher("torque/plate_velocity")
        self.pub_grid = self.publisher("torque/angle_grid") if self.p["angle_grid"] else None
        self.await_scene(self._on_scene)
        self.input = self.batched_input(ENCODER, self._flush)
        self.create_timer(self.p["process_period"], self._flush, clock=self._wall)
        if self.kappa is not None and self.inertia is not None:
            self.log_info(f"kappa {self.kappa} N m/rad, I {self.inertia} kg m^2 from parameters")

    def _on_scene(self, scene: Scene, seed: int | None) -> None:
        given = []
        if self.kappa is None:
            self.kappa = float(scene.spring.kappa)
            given.append("kappa")
        if self.inertia is None:
            self.inertia = float(scene.plate.inertia)
            given.append("inertia")
        if self.rate is None:
            self.rate, self.rate_source = float(scene.encoder.rate), "scene"
            given.append("rate")
        if given:
            self.log_info(f"from the scene: {', '.join(given)} (kappa {self.kappa} N m/rad, I {self.inertia} "
                          f"kg m^2, rate {self.rate} Hz)")

    def ready_extra(self) -> list[str]:
        missing = [k for k in ("kappa", "inertia") if getattr(self, k) is None]
        if missing:
            return [f"{' and '.join(missing)}: the latched shear_cell/scene (from plate_sim), or "
                    + " ".join(f"-p {k}:=VALUE" for k in missing)]
        return []

    def _build(self) -> bool:
        """Create the estimator once kappa, inertia and the rate are known."""
        if self.estimator is not None:
            return True
        if self.kappa is None or self.inertia is None:
            return False
        if self.rate is None:
            held = np.concatenate([t for t, _ in self._early]) if self._early else np.zeros(0, np.int64)
            if held.size < int(self.p["window"]):
                return False
            self.rate, self.rate_source = median_rate(held[: int(self.p["window"])]), "measured"
        self.estimator = StreamingTorqueEstimator(self.kappa, self.inertia, int(self.p["window"]),
                                                  int(self.p["polyorder"]), self.rate)
        if self.pub_grid is not None:
            self.resampler = StreamingAngleResampler(float(self.p["grid_step"]), 1)
        self.log_info(f"estimating: kappa {self.kappa} N m/rad, I {self.inertia} kg m^2, rate {self.rate} Hz "
                      f"({self.rate_source}), window {self.p['window']}, joints {list(self.decoder.joints)}")
        return True

    def _flush(self) -> None:
        raws = self.input.take()
        if raws:
            batch = self.decoder.decode(raws)
            self.skip(ENCODER, batch.unusable, self.decoder.expected)
            if len(batch):
                self._early.append((batch.t_ns, batch.values))
        if not self._early or not self._build():
            held = sum(t.size for t, _ in self._early)
            if held > MAX_EARLY:
                t, _ = self._early.pop(0)
                self.skip(ENCODER, {"arrived while kappa, inertia or the rate were unknown": int(t.size)},
                          "the scene or the parameters kappa, inertia first")
            return
        assert self.estimator is not None
        t_ns = np.concatenate([t for t, _ in self._early])
        pos = np.concatenate([v for _, v in self._early])
        self._early = []
        if self._epoch_ns is None:
            # times relative to a whole second: a wall-clock stamp (~1.7e9 s) keeps its ns in float64
            self._epoch_ns = int(t_ns[0]) // NS_PER_S * NS_PER_S
        self._publish(self.estimator.push((t_ns - self._epoch_ns) / 1e9, pos[:, 0], pos[:, 1]))
        self.report_progress(int(t_ns[-1]))

    def _publish(self, est: TorqueEstimate) -> None:
        """Publish estimates (and the angle-grid points they complete)."""
        if not len(est):
            return
        epoch = self._epoch_ns or 0
        out_ns = np.round(est.t * 1e9).astype(np.int64) + epoch
        publish_raw(self.pub_tau, wrench_stamped_cdr(out_ns, FRAME, torque_z=est.tau))
        publish_raw(self.pub_vel, twist_stamped_cdr(out_ns, FRAME, angular_z=est.v, angular_x=est.phi,
                                                    angular_y=est.acc))
        self.counters.sent["torque/estimate"] += len(out_ns)
        self.counters.sent["torque/plate_velocity"] += len(out_ns)
        if self.resampler is not None and self.pub_grid is not None:
            grid = self.resampler.push(est.phi, est.t, est.tau)
            if len(grid):
                g_ns = np.round(grid.t * 1e9).astype(np.int64) + epoch
                self.counters.sent["torque/angle_grid"] += publish_raw(
                    self.pub_grid, wrench_stamped_cdr(g_ns, FRAME, torque_z=grid.values[0], force_x=grid.phi))

    def finish(self) -> None:
        """End of the run: the last ``window // 2`` samples (edge fit, as offline), then
        wait until the subscribers have them (the recorder stops after this node)."""
        self._flush()
        if self.estimator is None:
            return
        self._publish(self.estimator.flush())
        self.wait_acked([self.pub_tau, self.pub_vel, self.pub_grid])

    def diagnostic_values(self) -> dict[str, Any]:
        out: dict[str, Any] = {"joints": list(self.decoder.joints), "decoded by template": self.decoder.fast,
                               "decoded in general": self.decoder.general}
        if self.estimator is None:
            out["estimator"] = "waiting for " + "; ".join(self.ready_extra() or ["the sample rate (measuring)"])
            return out
        out.update({"kappa (N m/rad)": self.estimator.kappa, "inertia (kg m^2)": self.estimator.inertia,
                    "rate (Hz)": f"{self.estimator.rate} ({self.rate_source})", "window": self.estimator.window,
                    "delay (samples)": self.estimator.delay})
        return out


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``torque_estimator`` executable."""
    return run(TorqueEstimator, argv)


if __name__ == "__main__":
    raise SystemExit(main())

__all__ = ["TorqueEstimator", "main"]
