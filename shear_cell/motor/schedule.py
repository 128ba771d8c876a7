"""Motor drive profiles as zero-order-hold command schedules (pure, no rclpy).

The ``motor`` node turns a drive profile into a list of commands
``(t, omega)``: from simulated time ``t`` (s) on, the motor turns at
``omega`` (rad/s). Profiles mirror :class:`shear_cell.scenes.spec.DriveSpec`:

- ``constant``: one command (0, speed);
- ``steps``: (0, speed), then (times[i], speeds[i]);
- ``ramps``: (0, speed) until times[0], then the piecewise-linear profile
  through (times[i], speeds[i]) sampled every ``ramp_step`` seconds (each
  sample held until the next), constant after the last point.

:func:`shear_cell.scenes.drive_rules.check_drive` is the one validator of a
drive, whether given as motor parameters (``MOTOR_KEYS``) or as a scene's
``drive`` section (:func:`drive_schedule`).
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from shear_cell.errors import ParameterError
from shear_cell.scenes.drive_rules import MOTOR_KEYS, check_drive
from shear_cell.scenes.spec import DriveSpec

__all__ = ["drive_schedule", "schedule"]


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
    check_drive(profile, speed, list(times), list(speeds), keys=MOTOR_KEYS, max_speed=max_speed)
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
