"""Motor drive profiles as zero-order-hold command schedules (pure, no rclpy).

The ``motor`` node turns a drive profile into a list of commands
``(t, omega)``: from simulated time ``t`` (s) on, the motor turns at
``omega`` (rad/s). Profiles mirror :class:`shear_cell.scenes.spec.DriveSpec`:

- ``constant``: one command (0, speed);
- ``steps``: (0, speed), then (times[i], speeds[i]);
- ``ramps``: (0, speed) until times[0], then the piecewise-linear profile
  through (times[i], speeds[i]) sampled every ``ramp_step`` seconds (each
  sample held until the next), constant after the last point.

:func:`check_profile` is the one validator of a drive given as motor
parameters; a drive taken from a scene was validated by the scene schema
and passes it too (:func:`drive_schedule`).
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from shear_cell.errors import ParameterError
from shear_cell.scenes.spec import DriveSpec

__all__ = ["PROFILES", "check_profile", "drive_schedule", "schedule"]

PROFILES = ("constant", "steps", "ramps")


def check_profile(profile: str, speed: float, times: Sequence[float], speeds: Sequence[float],
                  max_speed: float) -> None:
    """Raise :class:`ParameterError` unless the profile is well formed.

    Speeds must lie in [0, max_speed] (rad/s), times be finite, >= 0 and
    strictly increasing (s), and ``times``/``speeds`` have equal lengths.
    """
    if profile not in PROFILES:
        raise ParameterError("profile", profile, f"one of {list(PROFILES)}")
    for key, values in (("speed", [speed]), ("speeds", list(speeds))):
        for v in values:
            if not (0.0 <= v <= max_speed):
                raise ParameterError(key, v, f"0 <= omega <= max_speed = {max_speed} rad/s")
    if profile == "constant":
        return
    if len(times) != len(speeds):
        raise ParameterError("times", list(times), f"as many times as speeds ({len(speeds)})")
    t = np.asarray(times, dtype=float)
    if t.size and (t[0] < 0 or np.any(np.diff(t) <= 0) or not np.all(np.isfinite(t))):
        raise ParameterError("times", list(times), "finite, >= 0, strictly increasing (s)")


def schedule(profile: str, speed: float, times: Sequence[float] = (), speeds: Sequence[float] = (),
             *, ramp_step: float = 0.1, max_speed: float = 60.0) -> list[tuple[float, float]]:
    """Return the command schedule ``[(t, omega), ...]`` of a profile (t ascending, s; rad/s).

    Examples
    --------
    >>> schedule("steps", 0.005, [10.0], [0.01])
    [(0.0, 0.005), (10.0, 0.01)]
    >>> schedule("ramps", 0.0, [1.0, 2.0], [0.0, 1.0], ramp_step=0.5)
    [(0.0, 0.0), (1.0, 0.0), (1.5, 0.5), (2.0, 1.0)]
    """
    check_profile(profile, speed, times, speeds, max_speed)
    if ramp_step <= 0:
        raise ParameterError("ramp_step", ramp_step, "a time step > 0 (s)")
    out = [(0.0, float(speed))]
    if profile == "constant" or not len(times):
        return out
    if profile == "steps":
        pts = [(float(t), float(w)) for t, w in zip(times, speeds, strict=True)]
    else:
        t0, t1 = float(times[0]), float(times[-1])
        n = int(np.floor((t1 - t0) / ramp_step + 1e-9))
        grid = t0 + ramp_step * np.arange(n + 1)
        if grid[-1] < t1:
            grid = np.append(grid, t1)
        omegas = np.interp(grid, np.asarray(times, float), np.asarray(speeds, float))
        pts = [(float(t), float(w)) for t, w in zip(grid, omegas, strict=True)]
    return pts if pts[0][0] == 0.0 else out + pts


def drive_schedule(drive: DriveSpec, *, ramp_step: float = 0.1,
                   max_speed: float = 60.0) -> list[tuple[float, float]]:
    """:func:`schedule` of a scene's drive section (``drive.profile``, ``omega``, ``times``, ``omegas``)."""
    constant = drive.profile == "constant"
    return schedule(drive.profile, drive.omega, () if constant else drive.times,
                    () if constant else drive.omegas, ramp_step=ramp_step, max_speed=max_speed)
