"""``motor`` node: the motor controller, publishing stamped drive commands.

The drive profile comes from the cell's latched ``shear_cell/scene``
(``profile: scene``, the default: the scene's ``drive`` section, like every
other node takes its defaults from the scene), or from parameters
(``profile`` constant / steps / ramps with ``speed``, ``times``, ``speeds``;
:mod:`shear_cell.motor.schedule`). Each command is a
``geometry_msgs/TwistStamped`` on ``motor/command`` whose ``twist.angular.z``
is omega_D (rad/s) and whose stamp is the simulated time from which it
applies (zero-order hold). Scheduled commands are published
``command_latency`` before their stamp; a live change of ``speed``
(``ros2 param set /motor speed 0.01``) applies from ``now +
command_latency`` (rounded up to 1 ms) and cancels the rest of the profile.
The latest command is repeated unchanged as a keep-alive every
``keepalive_period`` of simulated time. The first command (t = 0) is sent as
soon as every endpoint is matched, before the clock starts.
"""
from __future__ import annotations

import math
from typing import Any

from geometry_msgs.msg import TwistStamped

from shear_cell.motor.schedule import drive_schedule, schedule
from shear_cell.nodes import tables
from shear_cell.nodes.base import ShearCellNode
from shear_cell.nodes.entry import run
from shear_cell.nodes.flow import READY_NS
from shear_cell.nodes.tables import FROM_SCENE
from shear_cell.scenes.spec import Scene
from shear_cell.stamps import NS_PER_S, s_to_ns


class Motor(ShearCellNode):
    """Publishes the drive command the apparatus follows."""

    NAME = "motor"
    PARAMS = tables.MOTOR

    def __init__(self) -> None:
        super().__init__()
        self.pub = self.publisher("motor/command")
        self._schedule: list[tuple[int, float]] | None = None
        if self.p["profile"] != FROM_SCENE:
            prof = self.p["profile"]
            times = self.p["times"] if prof != "constant" else []
            speeds = self.p["speeds"] if prof != "constant" else []
            self._schedule = [(s_to_ns(t), w) for t, w in schedule(
                prof, self.p["speed"], times, speeds, ramp_step=self.p["ramp_step"],
                max_speed=self.p["max_speed"])]
        else:
            self.await_scene(self._configure)
        self._latency_ns = s_to_ns(self.p["command_latency"])
        self._keepalive_ns = s_to_ns(self.p["keepalive_period"])
        self._last: tuple[int, float] | None = None
        self._last_sent_at = 0
        self.create_timer(0.005, self._tick, clock=self._wall)

    def _configure(self, scene: Scene, seed: int | None) -> None:
        drive = scene.drive
        self._schedule = [(s_to_ns(t), w) for t, w in drive_schedule(
            drive, ramp_step=self.p["ramp_step"], max_speed=self.p["max_speed"])]
        self.set_internal("speed", float(drive.omega))
        self.log_info(f"drive from the scene: {drive.profile}, omega {drive.omega} rad/s"
                      + (f", breakpoints {list(drive.times)} s" if drive.profile != "constant" else ""))

    def validate(self, values: dict[str, Any]) -> None:
        tables.CHECKS[self.NAME](values)

    def ready_extra(self) -> list[str]:
        if self._schedule is None:
            return [("the latched shear_cell/scene (its drive section; from plate_sim), or a profile "
                     "given by parameters (-p profile:=constant -p speed:=0.005)")]
        return []

    def apply(self, changed: dict[str, Any]) -> None:
        if "speed" in changed:
            now = self.now_ns()
            stamp = math.ceil((now + self._latency_ns) / 1_000_000) * 1_000_000
            self._schedule = [(stamp, float(changed["speed"]))]
            self.log_info(f"speed -> {changed['speed']} rad/s from t = {stamp / 1e9} s")
            self._tick()

    def _send(self, stamp_ns: int, omega: float, now: int) -> None:
        msg = TwistStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, NS_PER_S)
        msg.header.frame_id = "motor"
        msg.twist.angular.z = float(omega)
        self.pub.publish(msg)
        self.counters.sent["motor/command"] += 1
        self._last = (stamp_ns, omega)
        self._last_sent_at = now

    def on_ready(self) -> None:
        self._tick()

    def _tick(self) -> None:
        if not self.is_ready or self._schedule is None:
            return
        now = self.now_ns()
        while self._schedule and self._schedule[0][0] - self._latency_ns <= now:
            stamp, omega = self._schedule.pop(0)
            self._send(stamp, omega, now)
        if self._last is not None and now - self._last_sent_at >= self._keepalive_ns:
            self._send(*self._last, now)
        self.report_progress(now if now > 0 else READY_NS)

    def diagnostic_values(self) -> dict[str, Any]:
        return {"omega (rad/s)": self._last[1] if self._last else "none",
                "stamp (s)": self._last[0] / 1e9 if self._last else "none",
                "scheduled": len(self._schedule) if self._schedule is not None else "waiting for the scene"}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``motor`` executable."""
    return run(Motor, argv)


if __name__ == "__main__":
    raise SystemExit(main())
