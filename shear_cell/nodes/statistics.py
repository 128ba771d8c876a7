"""``statistics`` node: rolling torque PDF, Gamma shape and slip events, bounded memory.

Subscribes to ``torque/estimate`` (WrenchStamped, torque.z) and
``torque/plate_velocity`` (TwistStamped, angular.x = phi, angular.z = phi'),
any ``frame_id``, pairs them by equal header stamps
(:class:`shear_cell.nodes.decode.StampJoin`; a sample without a partner is
counted unusable) and maps them onto the core (:mod:`shear_cell.statistics`):

- :class:`RollingHistogram` + :class:`RollingMoments` over the last
  ``window`` torque samples -> ``statistics/torque_pdf`` every
  ``publish_period`` of simulated time (layout of msg_docs: edges, density
  integrating to 1, [count, mean, std, skewness, gamma_shape]);
- :class:`StreamingSlipDetector` (plate velocity above the slip threshold)
  -> ``statistics/slip_event`` per completed event ([t_start, duration,
  size, torque_drop, peak_velocity]) and ``statistics/duration_pdf``
  (rolling PDF of the last ``event_window`` durations on log-spaced bins).

The slip threshold: ``velocity_threshold`` if >= 0, else (the default) the
encoder's noise floor :func:`shear_cell.statistics.threshold.velocity_noise_floor`
(resolution, rate, the estimator's window and polyorder), as the offline
analysis delimits events, so a quantization flicker of the encoder is never
a slip event. Resolution and rate come from the parameters
``encoder_resolution`` / ``encoder_rate`` or the latched scene (the rate is
otherwise measured from the stamps).

O(1) work per sample (amortised), memory O(window + event_window).
"""
from __future__ import annotations

from typing import Any

import numpy as np
from geometry_msgs.msg import TwistStamped, WrenchStamped
from numpy.typing import NDArray
from rclpy.publisher import Publisher
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from shear_cell.nodes import tables
from shear_cell.nodes.base import ShearCellNode
from shear_cell.nodes.decode import StampedVectorDecoder, StampJoin, median_rate
from shear_cell.nodes.entry import run
from shear_cell.recording.messages import TWIST_STAMPED, WRENCH_STAMPED
from shear_cell.scenes.spec import Scene
from shear_cell.stamps import NS_PER_S
from shear_cell.statistics import RollingHistogram, RollingMoments, StreamingSlipDetector
from shear_cell.statistics.threshold import velocity_noise_floor

TAU = "torque/estimate"
VEL = "torque/plate_velocity"
MAX_EARLY = 100_000
"""Samples held while the slip threshold is still unknown (more are counted unusable)."""


class Statistics(ShearCellNode):
    """Rolling statistics of the estimated torque and slip events."""

    NAME = "statistics"
    PARAMS = tables.STATISTICS

    def validate(self, values: dict[str, Any]) -> None:
        tables.CHECKS[self.NAME](values)

    def __init__(self) -> None:
        super().__init__()
        p = self.p
        self.hist = RollingHistogram(np.linspace(p["torque_min"], p["torque_max"], p["bins"] + 1),
                                     int(p["window"]))
        self.moments = RollingMoments(int(p["window"]))
        self.durations = RollingHistogram(
            np.geomspace(p["duration_min"], p["duration_max"], p["duration_bins"] + 1),
            int(p["event_window"]))
        self.detector: StreamingSlipDetector | None = None
        self.threshold_source = ""
        self.resolution: float | None = float(p["encoder_resolution"]) if p["encoder_resolution"] >= 0 else None
        self.rate: float | None = float(p["encoder_rate"]) if p["encoder_rate"] > 0 else None
        if p["velocity_threshold"] >= 0:
            self._start_detector(float(p["velocity_threshold"]), "parameter")
        self.tau_decoder = StampedVectorDecoder(WRENCH_STAMPED, ["torque_z"],
                                                deserialize=lambda raw: deserialize_message(raw, WrenchStamped))
        self.vel_decoder = StampedVectorDecoder(TWIST_STAMPED, ["angular_x", "angular_z"],
                                                deserialize=lambda raw: deserialize_message(raw, TwistStamped))
        self.join = StampJoin(1, 2)
        self._early: list[tuple[NDArray[np.int64], NDArray[np.float64]]] = []
        self._epoch_ns: int | None = None   # whole second of the first stamp (0 for simulated time)
        self.events = 0
        self._next_pdf_ns: int | None = None
        self._period_ns = round(p["publish_period"] * 1e9)
        self.pub_pdf = self.publisher("statistics/torque_pdf")
        self.pub_event = self.publisher("statistics/slip_event")
        self.pub_dur = self.publisher("statistics/duration_pdf")
        self.await_scene(self._on_scene)
        self.in_tau = self.batched_input(TAU, self._flush)
        self.in_vel = self.batched_input(VEL, self._flush)
        self.create_timer(p["process_period"], self._flush, clock=self._wall)

    def _start_detector(self, threshold: float, source: str) -> None:
        self.detector = StreamingSlipDetector(threshold)
        self.threshold_source = source
        self.log_info(f"slip events above {threshold:.6g} rad/s ({source})")

    def _noise_floor(self, rate_source: str) -> None:
        assert self.resolution is not None and self.rate is not None
        floor = velocity_noise_floor(self.resolution, self.rate, int(self.p["estimator_window"]),
                                     int(self.p["estimator_polyorder"]))
        self._start_detector(floor, f"encoder noise floor: resolution {self.resolution} rad, rate {self.rate} Hz "
                             f"({rate_source}), window {self.p['estimator_window']}, "
                             f"polyorder {self.p['estimator_polyorder']}")

    def _on_scene(self, scene: Scene, seed: int | None) -> None:
        if self.resolution is None:
            self.resolution = float(scene.encoder.resolution)
        rate_source = "parameter"
        if self.rate is None:
            self.rate, rate_source = float(scene.encoder.rate), "scene"
        if self.detector is None:
            self._noise_floor(rate_source)

    def ready_extra(self) -> list[str]:
        if self.detector is None and self.resolution is None:
            return [("the encoder resolution for the slip threshold: the latched shear_cell/scene (from "
                     "plate_sim), or -p encoder_resolution:=RAD (or -p velocity_threshold:=RAD_PER_S)")]
        return []

    def _flush(self) -> None:
        raws_tau, raws_vel = self.in_tau.take(), self.in_vel.take()
        if not raws_tau and not raws_vel and not self._early:
            return
        a = self.tau_decoder.decode(raws_tau)
        b = self.vel_decoder.decode(raws_vel)
        self.skip(TAU, a.unusable, self.tau_decoder.expected)
        self.skip(VEL, b.unusable, self.vel_decoder.expected)
        lost = self.join.unmatched
        t_ns, tau, vel = self.join.push(a, b)
        if self.join.unmatched > lost:
            self.skip(TAU, {f"no sample with the same stamp on {VEL}": self.join.unmatched - lost},
                      f"one {VEL} message per {TAU} message, with equal header stamps")
        if t_ns.size:
            self._early.append((t_ns, np.column_stack([tau[:, 0], vel])))
        if not self._early:
            return
        if self.detector is None:
            if self.resolution is not None and self.rate is None:
                held = np.concatenate([t for t, _ in self._early])
                if held.size >= int(self.p["estimator_window"]):
                    self.rate = median_rate(held)
                    self._noise_floor("measured")
            if self.detector is None:
                if sum(t.size for t, _ in self._early) > MAX_EARLY:
                    t, _ = self._early.pop(0)
                    self.skip(TAU, {"arrived before the slip threshold was known": int(t.size)},
                              "the scene or the parameter encoder_resolution first")
                return
        t_ns = np.concatenate([t for t, _ in self._early])
        vals = np.concatenate([v for _, v in self._early])
        self._early = []
        self._process(t_ns, vals[:, 0], vals[:, 1], vals[:, 2])

    def _process(self, t_ns: NDArray[np.int64], tau: NDArray[np.float64], phi: NDArray[np.float64],
                 v: NDArray[np.float64]) -> None:
        assert self.detector is not None
        self._publish_pdfs_before(t_ns, tau)
        if self._epoch_ns is None:
            # times relative to a whole second: a wall-clock stamp (~1.7e9 s) keeps its ns in float64
            self._epoch_ns = int(t_ns[0]) // NS_PER_S * NS_PER_S
        events = self.detector.push((t_ns - self._epoch_ns) / 1e9, phi, v, tau)
        if len(events):
            rows = events.as_rows()
            rows[:, 0] += self._epoch_ns / 1e9
            self.durations.push(events.duration)
            for row in rows:
                self._publish(self.pub_event, "statistics/slip_event", row, [("event", 5)])
                dens = self.durations.density()
                self._publish(self.pub_dur, "statistics/duration_pdf",
                              np.concatenate([self.durations.edges, dens]),
                              [("edges", dens.size + 1), ("density", dens.size)])
            self.events += len(events)
        self.report_progress(int(t_ns[-1]))

    def finish(self) -> None:
        self._flush()
        self.wait_acked([self.pub_pdf, self.pub_event, self.pub_dur])

    def _publish_pdfs_before(self, t_ns: NDArray[np.int64], tau: NDArray[np.float64]) -> None:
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
        self._publish(self.pub_pdf, "statistics/torque_pdf",
                      np.concatenate([self.hist.edges, dens, summary]),
                      [("edges", dens.size + 1), ("density", dens.size), ("summary", 5)])

    def _publish(self, pub: Publisher, topic: str, data: NDArray[np.float64],
                 dims: list[tuple[str, int]]) -> None:
        msg = Float64MultiArray()
        stride = sum(s for _, s in dims)
        for label, size in dims:
            msg.layout.dim.append(MultiArrayDimension(label=label, size=size, stride=stride))
        msg.data = np.asarray(data, dtype=np.float64).tolist()
        pub.publish(msg)
        self.counters.sent[topic] += 1

    def diagnostic_values(self) -> dict[str, Any]:
        out: dict[str, Any] = {"slip events": self.events, "torque samples in window": self.moments.count,
                               "unpaired samples": self.join.unmatched}
        if self.detector is not None:
            out["velocity threshold (rad/s)"] = f"{self.detector.velocity_threshold!r}"
            out["velocity threshold source"] = self.threshold_source
        return out


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``statistics`` executable."""
    return run(Statistics, argv)


if __name__ == "__main__":
    raise SystemExit(main())
