"""``motor`` node: the motor controller, publishing stamped drive commands.

The drive profile comes from parameters (:mod:`shear_cell.nodes.profile`:
constant, steps, ramps). Each command is a ``geometry_msgs/TwistStamped``
on ``/motor/command`` whose ``twist.angular.z`` is omega_D (rad/s) and
whose stamp is the simulated time from which it applies (zero-order hold).
Scheduled commands are published ``command_latency`` before their stamp;
a live change of ``speed`` (``ros2 param set /motor speed 0.01``) applies
from ``now + command_latency`` (rounded up to 1 ms) and cancels the rest of
the profile. The latest command is repeated unchanged as a keep-alive every
``keepalive_period`` of simulated time. The first command (t = 0) is sent as
soon as every endpoint is matched, before the clock starts.
"""
from __future__ import annotations

import math
from typing import Any

from shear_cell.errors import ParameterError
from shear_cell.nodes.common import READY_NS, Param, ShearCellNode, run, s_to_ns
from shear_cell.nodes.profile import PROFILES, check_profile, schedule

MAX_SPEED = 60.0
"""Largest motor speed of the apparatus (rad/s), physics.md."""


class Motor(ShearCellNode):
    """Publishes the drive command the apparatus follows."""

    NAME = "motor"
    PARAMS = (
        Param("profile", "constant", "drive profile", choices=PROFILES, read_only=True),
        Param("speed", 0.005, "motor angular velocity omega_D (rad/s): initial value of the profile; "
              "a live change overrides the profile from now + command_latency",
              low=0.0, high=MAX_SPEED),
        Param("times", [0.0], "profile breakpoint times (s of simulated time), strictly increasing "
              "(steps, ramps)", read_only=True),
        Param("speeds", [0.005], "profile speeds at the breakpoints (rad/s)", read_only=True),
        Param("ramp_step", 0.1, "time between commands along a ramp (s)", low=1e-3, high=100.0,
              read_only=True),
        Param("max_speed", MAX_SPEED, "largest accepted speed (rad/s)", low=0.0, high=MAX_SPEED,
              read_only=True),
        Param("command_latency", 1.0, "a command applies this long after it is sent (s of simulated "
              "time); must exceed plate_sim's max_lead", low=0.0, high=60.0, read_only=True),
        Param("keepalive_period", 1.0, "repeat the latest command this often (s of simulated time)",
              low=0.01, high=3600.0, read_only=True),
    )

    def __init__(self) -> None:
        super().__init__()
        from geometry_msgs.msg import TwistStamped
        self._msg_type = TwistStamped
        self.pub = self.publisher("/motor/command")
        prof = self.p["profile"]
        times = self.p["times"] if prof != "constant" else []
        speeds = self.p["speeds"] if prof != "constant" else []
        self._schedule = [(s_to_ns(t), w) for t, w in schedule(
            prof, self.p["speed"], times, speeds, ramp_step=self.p["ramp_step"],
            max_speed=self.p["max_speed"])]
        self._latency_ns = s_to_ns(self.p["command_latency"])
        self._keepalive_ns = s_to_ns(self.p["keepalive_period"])
        self._last: tuple[int, float] | None = None
        self._last_sent_at = 0
        self._timer = self.create_timer(0.005, self._tick, clock=self._wall)

    def validate(self, values: dict[str, Any]) -> str | None:
        try:
            times = values["times"] if values["profile"] != "constant" else []
            speeds = values["speeds"] if values["profile"] != "constant" else []
            check_profile(values["profile"], values["speed"], times, speeds, values["max_speed"])
        except ParameterError as err:
            return str(err)
        return None

    def apply(self, changed: dict[str, Any]) -> None:
        if "speed" in changed:
            now = self.get_clock().now().nanoseconds
            stamp = math.ceil((now + self._latency_ns) / 1_000_000) * 1_000_000
            self._schedule = [(stamp, float(changed["speed"]))]
            self.get_logger().info(f"speed -> {changed['speed']} rad/s from t = {stamp / 1e9} s")
            self._tick()

    def _send(self, stamp_ns: int, omega: float, now: int) -> None:
        msg = self._msg_type()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.header.frame_id = "motor"
        msg.twist.angular.z = float(omega)
        self.pub.publish(msg)
        self.counters.sent["/motor/command"] += 1
        self._last = (stamp_ns, omega)
        self._last_sent_at = now

    def on_ready(self) -> None:
        self._tick()

    def _tick(self) -> None:
        if not self.is_ready:
            return
        now = self.get_clock().now().nanoseconds
        while self._schedule and self._schedule[0][0] - self._latency_ns <= now:
            stamp, omega = self._schedule.pop(0)
            self._send(stamp, omega, now)
        if self._last is not None and now - self._last_sent_at >= self._keepalive_ns:
            self._send(*self._last, now)
        self.report_progress(now if now > 0 else READY_NS)

    def diagnostic_values(self) -> dict[str, Any]:
        return {"omega (rad/s)": self._last[1] if self._last else "none",
                "stamp (s)": self._last[0] / 1e9 if self._last else "none",
                "scheduled": len(self._schedule)}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``motor`` executable."""
    return run(Motor, argv)


if __name__ == "__main__":
    raise SystemExit(main())
