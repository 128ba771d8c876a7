"""``statistics`` node: rolling torque PDF, Gamma shape and slip events, bounded memory.

Subscribes to ``/torque/estimate`` and ``/torque/plate_velocity`` (same
stamps, raw subscriptions decoded in batches) and maps them onto the core
(:mod:`shear_cell.statistics`):

- :class:`RollingHistogram` + :class:`RollingMoments` over the last
  ``window`` torque samples -> ``/statistics/torque_pdf`` every
  ``publish_period`` of simulated time (layout of msg_docs: edges, density
  integrating to 1, [count, mean, std, skewness, gamma_shape]);
- :class:`StreamingSlipDetector` (plate velocity above
  ``velocity_threshold``) -> ``/statistics/slip_event`` per completed event
  ([t_start, duration, size, torque_drop, peak_velocity]) and
  ``/statistics/duration_pdf`` (rolling PDF of the last ``event_window``
  durations on log-spaced bins).

O(1) work per sample (amortised), memory O(window + event_window).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from shear_cell.nodes.common import Param, ShearCellNode, run
from shear_cell.nodes.contract import polling_params

TAU = "/torque/estimate"
VEL = "/torque/plate_velocity"


class Statistics(ShearCellNode):
    """Rolling statistics of the estimated torque and slip events."""

    NAME = "statistics"
    PARAMS = (
        Param("window", 100_000, "torque samples in the rolling PDF and moments", low=10,
              high=10_000_000, read_only=True),
        Param("torque_min", 0.0, "lowest torque bin edge (N m)", low=-1e3, high=1e3, read_only=True),
        Param("torque_max", 0.3, "highest torque bin edge (N m)", low=-1e3, high=1e3, read_only=True),
        Param("bins", 60, "torque bins", low=1, high=10_000, read_only=True),
        Param("publish_period", 1.0, "period of /statistics/torque_pdf (s of simulated time)",
              low=1e-3, high=1e6, read_only=True),
        Param("velocity_threshold", 1e-3, "slipping means estimated plate velocity above this "
              "(rad/s); a few noise std of the estimated velocity", low=0.0, high=100.0,
              read_only=True),
        Param("event_window", 1000, "slip events in the rolling duration PDF", low=1,
              high=1_000_000, read_only=True),
        Param("duration_min", 1e-3, "lowest duration bin edge (s)", low=1e-9, high=1e6, read_only=True),
        Param("duration_max", 100.0, "highest duration bin edge (s)", low=1e-9, high=1e9,
              read_only=True),
        Param("duration_bins", 50, "log-spaced duration bins", low=1, high=10_000, read_only=True),
        *polling_params("messages"),
    )

    def validate(self, values: dict[str, Any]) -> str | None:
        if not values["torque_min"] < values["torque_max"]:
            return (f"torque_max={values['torque_max']} is not allowed: expected > torque_min "
                    f"= {values['torque_min']}")
        if not values["duration_min"] < values["duration_max"]:
            return (f"duration_max={values['duration_max']} is not allowed: expected > "
                    f"duration_min = {values['duration_min']}")
        return None

    def __init__(self) -> None:
        super().__init__()
        from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

        from shear_cell.recording.messages import stamped_vector_layout
        from shear_cell.statistics import RollingHistogram, RollingMoments, StreamingSlipDetector
        self._msg, self._dim = Float64MultiArray, MultiArrayDimension
        p = self.p
        self.hist = RollingHistogram(np.linspace(p["torque_min"], p["torque_max"], p["bins"] + 1),
                                     int(p["window"]))
        self.moments = RollingMoments(int(p["window"]))
        self.detector = StreamingSlipDetector(float(p["velocity_threshold"]))
        self.durations = RollingHistogram(
            np.geomspace(p["duration_min"], p["duration_max"], p["duration_bins"] + 1),
            int(p["event_window"]))
        self.tau_layout = stamped_vector_layout("geometry_msgs/msg/WrenchStamped", "plate")
        self.vel_layout = stamped_vector_layout("geometry_msgs/msg/TwistStamped", "plate")
        self.buf_tau: list[bytes] = []
        self.buf_vel: list[bytes] = []
        self.events = 0
        self._next_pdf_ns: int | None = None
        self._period_ns = int(round(p["publish_period"] * 1e9))
        self.pub_pdf = self.publisher("/statistics/torque_pdf")
        self.pub_event = self.publisher("/statistics/slip_event")
        self.pub_dur = self.publisher("/statistics/duration_pdf")
        self.subscription("/shear_cell/scene", self._on_scene, msg_type=String)
        self._take_tau = self.batched_input(TAU, self._on(self.buf_tau))
        self._take_vel = self.batched_input(VEL, self._on(self.buf_vel))
        self._timer = self.create_timer(p["process_period"], self._flush, clock=self._wall)

    def _on_scene(self, msg: Any) -> None:
        self.counters.received["/shear_cell/scene"] += 1

    def _on(self, buf: list[bytes]) -> Any:
        def cb(cdr: bytes) -> None:
            buf.append(cdr)
            if len(buf) >= self.p["batch"]:
                self._flush()
        return cb

    @staticmethod
    def _decode(layout: Any, raws: list[bytes]) -> tuple[np.ndarray, Any, np.ndarray]:
        rec, ok = layout.decode(raws)
        t_ns = rec["sec"].astype(np.int64) * 1_000_000_000 + rec["nanosec"].astype(np.int64)
        return t_ns, rec, ok

    def _flush(self) -> None:
        self.buf_tau.extend(self._take_tau())
        self.buf_vel.extend(self._take_vel())
        n = min(len(self.buf_tau), len(self.buf_vel))
        if n == 0:
            return
        raws_tau, self.buf_tau[:] = self.buf_tau[:n], self.buf_tau[n:]
        raws_vel, self.buf_vel[:] = self.buf_vel[:n], self.buf_vel[n:]
        self.counters.received[TAU] += n
        self.counters.received[VEL] += n
        t_ns, tau_rec, ok1 = self._decode(self.tau_layout, raws_tau)
        t2_ns, vel_rec, ok2 = self._decode(self.vel_layout, raws_vel)
        good = ok1 & ok2 & (t_ns == t2_ns)
        if not good.all():
            self.error(f"{int((~good).sum())} torque/velocity message pair(s) with unexpected layout "
                       "or unequal stamps skipped")
            t_ns, tau_rec, vel_rec = t_ns[good], tau_rec[good], vel_rec[good]
            if t_ns.size == 0:
                return
        tau = tau_rec["torque_z"]
        phi, v = vel_rec["angular_x"], vel_rec["angular_z"]
        self._publish_pdfs_before(t_ns, tau)
        events = self.detector.push(t_ns / 1e9, phi, v, tau)
        if len(events):
            rows = events.as_rows()
            self.durations.push(events.duration)
            for row in rows:
                self._publish(self.pub_event, "/statistics/slip_event", row, [("event", 5)])
                dens = self.durations.density()
                self._publish(self.pub_dur, "/statistics/duration_pdf",
                              np.concatenate([self.durations.edges, dens]),
                              [("edges", dens.size + 1), ("density", dens.size)])
            self.events += len(events)
        self.report_progress(int(t_ns[-1]))

    def input_count(self) -> int:
        return sum(self.counters.received.values()) + len(self.buf_tau) + len(self.buf_vel)

    def finish(self) -> None:
        self._flush()
        self.wait_acked([self.pub_pdf, self.pub_event, self.pub_dur])

    def _publish_pdfs_before(self, t_ns: np.ndarray, tau: np.ndarray) -> None:
        """Push torque samples; publish the PDF at each multiple of publish_period crossed."""
        if self._next_pdf_ns is None:
            self._next_pdf_ns = (int(t_ns[0]) // self._period_ns + 1) * self._period_ns
        start = 0
        while True:
            k = int(np.searchsorted(t_ns, self._next_pdf_ns, side="left"))  # samples before the mark
            if k >= t_ns.size:
                break
            self.hist.push(tau[start:k])
            self.moments.push(tau[start:k])
            self._publish_pdf()
            start = k
            self._next_pdf_ns += self._period_ns
        self.hist.push(tau[start:])
        self.moments.push(tau[start:])

    def _publish_pdf(self) -> None:
        m = self.moments
        dens = self.hist.density()
        summary = [float(m.count), m.mean, m.std, m.skewness, m.gamma_shape] if m.count else \
            [0.0, np.nan, np.nan, np.nan, np.nan]
        self._publish(self.pub_pdf, "/statistics/torque_pdf",
                      np.concatenate([self.hist.edges, dens, summary]),
                      [("edges", dens.size + 1), ("density", dens.size), ("summary", 5)])

    def _publish(self, pub: Any, topic: str, data: np.ndarray, dims: list[tuple[str, int]]) -> None:
        msg = self._msg()
        stride = sum(s for _, s in dims)
        for label, size in dims:
            msg.layout.dim.append(self._dim(label=label, size=size, stride=stride))
        msg.data = np.asarray(data, dtype=np.float64).tolist()
        pub.publish(msg)
        self.counters.sent[topic] += 1

    def diagnostic_values(self) -> dict[str, Any]:
        return {"slip events": self.events, "torque samples in window": self.moments.count,
                "velocity threshold (rad/s)": self.detector.velocity_threshold}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``statistics`` executable."""
    return run(Statistics, argv)


if __name__ == "__main__":
    raise SystemExit(main())
