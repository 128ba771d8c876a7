"""``torque_estimator`` node: reaction torque from the encoder stream only.

Feeds ``/encoder/joint_states`` (raw subscription, decoded in batches) to
:class:`shear_cell.estimator.StreamingTorqueEstimator` (Savitzky-Golay
smoothing and derivatives over ``window`` samples; tau = kappa (theta_D -
phi) - I phi'', sign of physics.md) and publishes, per encoder sample and
``window // 2`` samples later (the last ``window // 2`` samples of a run,
by the offline edge fit, when the node is stopped with SIGINT/SIGTERM):

- ``/torque/estimate`` (WrenchStamped, torque.z = tau, N m),
- ``/torque/plate_velocity`` (TwistStamped, angular.z = phi' rad/s,
  angular.x = smoothed phi rad, angular.y = phi'' rad/s^2),
- with ``angle_grid``, ``/torque/angle_grid`` (WrenchStamped, force.x =
  grid angle, torque.z = tau there) from
  :class:`shear_cell.estimator.StreamingAngleResampler` (grid ``grid_step``).

kappa and I come from the latched ``/shear_cell/scene`` unless the
``kappa``/``inertia`` parameters are >= 0; the sample rate from the scene's
``encoder.rate`` unless ``rate`` > 0.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from shear_cell.nodes.common import Param, ShearCellNode, publish_raw, run
from shear_cell.nodes.contract import polling_params

ENCODER = "/encoder/joint_states"


class TorqueEstimator(ShearCellNode):
    """Streaming torque estimate from encoder angles."""

    NAME = "torque_estimator"
    PARAMS = (
        Param("window", 51, "Savitzky-Golay window (samples, odd)", low=5, high=10001, read_only=True),
        Param("polyorder", 3, "Savitzky-Golay polynomial order", low=2, high=10, read_only=True),
        Param("kappa", -1.0, "spring stiffness (N m/rad); < 0 = the scene's spring.kappa",
              low=-1.0, high=1e3, read_only=True),
        Param("inertia", -1.0, "moment of inertia (kg m^2); < 0 = the scene's plate.inertia",
              low=-1.0, high=1e3, read_only=True),
        Param("rate", 0.0, "encoder sample rate (Hz); 0 = the scene's encoder.rate", low=0.0,
              high=1e6, read_only=True),
        Param("angle_grid", True, "also publish tau on the uniform plate-angle grid", read_only=True),
        Param("grid_step", 1e-3, "plate-angle grid step (rad)", low=1e-6, high=1.0, read_only=True),
        *polling_params("encoder messages"),
    )

    def validate(self, values: dict[str, Any]) -> str | None:
        if values["window"] % 2 == 0:
            return f"window={values['window']} is not allowed: expected an odd number of samples"
        if not values["polyorder"] < values["window"]:
            return (f"polyorder={values['polyorder']} is not allowed: expected polyorder < window "
                    f"= {values['window']}")
        return None

    def __init__(self) -> None:
        super().__init__()
        from shear_cell.recording.messages import joint_state_layout
        self.estimator: Any = None
        self.resampler: Any = None
        self.layout = joint_state_layout(("motor", "plate"), 2, 0, 0)
        self.buf: list[bytes] = []
        self._take: Any = list   # the encoder input, once the scene is known
        self.pub_tau = self.publisher("/torque/estimate")
        self.pub_vel = self.publisher("/torque/plate_velocity")
        self.pub_grid = self.publisher("/torque/angle_grid") if self.p["angle_grid"] else None
        self.await_scene(self._configure)
        self._timer = self.create_timer(self.p["process_period"], self._flush, clock=self._wall)

    def _configure(self, scene: Any, seed: int | None) -> None:
        from shear_cell.estimator import StreamingAngleResampler, StreamingTorqueEstimator
        kappa = self.p["kappa"] if self.p["kappa"] >= 0 else scene.spring.kappa
        inertia = self.p["inertia"] if self.p["inertia"] >= 0 else scene.plate.inertia
        rate = self.p["rate"] if self.p["rate"] > 0 else scene.encoder.rate
        self.estimator = StreamingTorqueEstimator(kappa, inertia, int(self.p["window"]),
                                                  int(self.p["polyorder"]), rate)
        if self.pub_grid is not None:
            self.resampler = StreamingAngleResampler(float(self.p["grid_step"]), 1)
        self._take = self.batched_input(ENCODER, self._on_encoder)
        self.get_logger().info(f"kappa {kappa} N m/rad, I {inertia} kg m^2, rate {rate} Hz, "
                               f"window {self.p['window']}")

    def ready_extra(self) -> bool:
        return self.estimator is not None

    def _on_encoder(self, cdr: bytes) -> None:
        self.buf.append(cdr)
        if len(self.buf) >= self.p["batch"]:
            self._flush()

    def input_count(self) -> int:
        return sum(self.counters.received.values()) + len(self.buf)

    def _flush(self) -> None:
        self.buf.extend(self._take())
        if not self.buf:
            return
        raws, self.buf = self.buf, []
        self.counters.received[ENCODER] += len(raws)
        rec, ok = self.layout.decode(raws)
        if not ok.all():
            self.error(f"{ENCODER}: {int((~ok).sum())} message(s) with an unexpected layout skipped")
            rec = rec[ok]
        if rec.size == 0:
            return
        t_ns = rec["sec"].astype(np.int64) * 1_000_000_000 + rec["nanosec"].astype(np.int64)
        pos = rec["position"]
        self._publish(self.estimator.push(t_ns / 1e9, pos[:, 0], pos[:, 1]))
        self.report_progress(int(t_ns[-1]))

    def _publish(self, est: Any) -> None:
        """Publish estimates (and the angle-grid points they complete)."""
        from shear_cell.recording.messages import twist_stamped_cdr, wrench_stamped_cdr
        if not len(est):
            return
        out_ns = np.round(est.t * 1e9).astype(np.int64)
        publish_raw(self.pub_tau, wrench_stamped_cdr(out_ns, "plate", torque_z=est.tau))
        publish_raw(self.pub_vel, twist_stamped_cdr(out_ns, "plate", angular_z=est.v, angular_x=est.phi,
                                                    angular_y=est.acc))
        self.counters.sent["/torque/estimate"] += len(out_ns)
        self.counters.sent["/torque/plate_velocity"] += len(out_ns)
        if self.resampler is not None:
            grid = self.resampler.push(est.phi, est.t, est.tau)
            if len(grid):
                g_ns = np.round(grid.t * 1e9).astype(np.int64)
                self.counters.sent["/torque/angle_grid"] += publish_raw(
                    self.pub_grid, wrench_stamped_cdr(g_ns, "plate", torque_z=grid.values[0],
                                                      force_x=grid.phi))

    def finish(self) -> None:
        """End of the run: the last ``window // 2`` samples (edge fit, as offline), then
        wait until the subscribers have them (the recorder stops after this node)."""
        if self.estimator is None:
            return
        self._flush()
        self._publish(self.estimator.flush())
        self.wait_acked([p for p in (self.pub_tau, self.pub_vel, self.pub_grid) if p is not None])

    def diagnostic_values(self) -> dict[str, Any]:
        if self.estimator is None:
            return {"scene": "waiting"}
        return {"kappa (N m/rad)": self.estimator.kappa, "inertia (kg m^2)": self.estimator.inertia,
                "window": self.estimator.window, "delay (samples)": self.estimator.delay}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``torque_estimator`` executable."""
    return run(TorqueEstimator, argv)


if __name__ == "__main__":
    raise SystemExit(main())
