"""The rules of a drive profile, in one place: the scene's ``drive`` section and the motor node's parameters.

A drive is a profile name, an initial motor speed and, for ``steps`` and
``ramps``, breakpoints (times in s, speeds in rad/s). The scene schema
(``drive.*`` keys), :func:`shear_cell.motor.drive.drive_from_spec` and the
motor node (``profile``, ``speed``, ``times``, ``speeds``, ``max_speed``)
all check a drive with :func:`check_drive`, naming the offending key in
their own vocabulary (:class:`DriveKeys`).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from shear_cell.errors import ParameterError

__all__ = ["MOTOR_KEYS", "PROFILES", "SCENE_KEYS", "DriveKeys", "check_drive"]

#: drive profiles: one speed; zero-order-hold steps at the breakpoints; piecewise-linear ramps through them
PROFILES = ("constant", "steps", "ramps")


@dataclass(frozen=True)
class DriveKeys:
    """The names under which a drive's fields are reported in errors."""

    profile: str
    speed: str
    times: str
    speeds: str


#: a scene's ``drive`` section
SCENE_KEYS = DriveKeys("drive.profile", "drive.omega", "drive.times", "drive.omegas")
#: the motor node's parameters
MOTOR_KEYS = DriveKeys("profile", "speed", "times", "speeds")


def check_drive(profile: str, speed: float, times: Sequence[float], speeds: Sequence[float], *,
                keys: DriveKeys = SCENE_KEYS, max_speed: float = math.inf) -> None:
    """Raise :class:`ParameterError` unless the drive is well formed.

    Parameters
    ----------
    profile : {'constant', 'steps', 'ramps'}
    speed : float
        Motor speed from t = 0 (rad/s), in [0, max_speed].
    times : sequence of float
        Breakpoint times (s): for ``steps`` and ``ramps`` at least one,
        finite, >= 0 and strictly increasing; ignored for ``constant``.
    speeds : sequence of float
        Motor speed at each breakpoint (rad/s), as many as ``times``, each in [0, max_speed].
    keys : DriveKeys
        Names of the fields in the error (the scene's or the motor node's).
    max_speed : float
        Largest allowed speed (rad/s).

    Raises
    ------
    ParameterError
        Naming the first offending field (``times[i]`` for a single breakpoint), its value and the
        allowed range.
    """
    if profile not in PROFILES:
        raise ParameterError(keys.profile, profile, f"one of {list(PROFILES)}")
    allowed = f"a finite speed in [0, {max_speed:g}] rad/s"
    if not (math.isfinite(speed) and 0.0 <= speed <= max_speed):
        raise ParameterError(keys.speed, speed, allowed)
    if profile == "constant":
        return
    if not len(times):
        raise ParameterError(keys.times, tuple(times), f"at least one breakpoint time (s) for profile {profile!r}")
    if len(speeds) != len(times):
        raise ParameterError(keys.speeds, tuple(speeds), f"as many values as {keys.times} ({len(times)})")
    for i, t in enumerate(times):
        if not (math.isfinite(t) and t >= 0.0):
            raise ParameterError(f"{keys.times}[{i}]", t, "a finite time >= 0 (s)")
        if i and not t > times[i - 1]:
            raise ParameterError(f"{keys.times}[{i}]", t, f"strictly increasing times: > {times[i - 1]!r} (s)")
    for i, w in enumerate(speeds):
        if not (math.isfinite(w) and 0.0 <= w <= max_speed):
            raise ParameterError(f"{keys.speeds}[{i}]", w, allowed)
