"""Slip-event detection, offline and streaming (one implementation).

A slip event starts when the plate velocity rises above
``velocity_threshold`` and ends when it falls to ``release_threshold`` or
below (default: the same level; lower = hysteresis against a noisy
estimated velocity). Its start and end are the crossings of these levels,
located by linear interpolation between the samples that straddle them;
time, angle and torque there are interpolated the same way. With the
model's ground truth (v = 0 exactly while stuck) a threshold of 0 gives
the stick samples themselves. Runs that are already under way at the first
sample, or not finished at the last, are not events.

Event statistics depend on the threshold and on the sample period: report
both (``SlipEvents.velocity_threshold``).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from shear_cell.errors import ParameterError

__all__ = ["SlipEvents", "StreamingSlipDetector", "detect_slip_events"]

_FIELDS = ("t_start", "duration", "size", "torque_drop", "peak_velocity", "phi_start", "tau_start", "tau_end")


@dataclass(frozen=True)
class SlipEvents:
    """Completed slip events (arrays of equal length, one entry per event).

    Attributes
    ----------
    t_start : ndarray
        Start time (s), upward threshold crossing.
    duration : ndarray
        End time minus start time (s).
    size : ndarray
        Angular extension phi_end - phi_start (rad).
    torque_drop : ndarray
        tau_start - tau_end (N m).
    peak_velocity : ndarray
        Largest sampled velocity in the event (rad/s).
    phi_start : ndarray
        Plate angle at the start (rad).
    tau_start, tau_end : ndarray
        Torque at the start (detachment) and at the end (N m).
    velocity_threshold : float
        Threshold used (rad/s).
    """

    t_start: np.ndarray
    duration: np.ndarray
    size: np.ndarray
    torque_drop: np.ndarray
    peak_velocity: np.ndarray
    phi_start: np.ndarray
    tau_start: np.ndarray
    tau_end: np.ndarray
    velocity_threshold: float = field(default=0.0)

    def __len__(self) -> int:
        return int(self.t_start.size)

    @staticmethod
    def empty(velocity_threshold: float = 0.0) -> SlipEvents:
        """No events."""
        return SlipEvents.from_columns([np.empty(0) for _ in _FIELDS], velocity_threshold)

    @staticmethod
    def from_columns(cols: list[np.ndarray], velocity_threshold: float) -> SlipEvents:
        """Events from the eight columns in the order of the attributes above."""
        if len(cols) != len(_FIELDS):
            raise ParameterError("events.columns", len(cols), f"{len(_FIELDS)} columns {_FIELDS}")
        c = cols
        return SlipEvents(c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], velocity_threshold=velocity_threshold)

    @staticmethod
    def concat(parts: list[SlipEvents], velocity_threshold: float | None = None) -> SlipEvents:
        """Concatenate event lists (in time order)."""
        thr = velocity_threshold if velocity_threshold is not None else (
            parts[0].velocity_threshold if parts else 0.0)
        if not parts:
            return SlipEvents.empty(thr)
        return SlipEvents.from_columns([np.concatenate([getattr(p, f) for p in parts]) for f in _FIELDS], thr)

    def as_rows(self) -> np.ndarray:
        """Rows ``[t_start, duration, size, torque_drop, peak_velocity]`` (the topic layout)."""
        return np.column_stack([self.t_start, self.duration, self.size, self.torque_drop, self.peak_velocity])


class StreamingSlipDetector:
    """Streaming :func:`detect_slip_events`: same events, whatever the chunking.

    Parameters
    ----------
    velocity_threshold : float
        Velocity above which the plate is slipping (rad/s), >= 0.
    release_threshold : float, optional
        An event ends at or below this velocity (rad/s); default ``velocity_threshold``.

    Memory: one sample plus one open event. Work: O(1) per sample.
    """

    def __init__(self, velocity_threshold: float, release_threshold: float | None = None) -> None:
        if not np.isfinite(velocity_threshold) or velocity_threshold < 0:
            raise ParameterError("events.velocity_threshold", velocity_threshold,
                                 "a finite velocity >= 0 (rad/s)")
        rel = velocity_threshold if release_threshold is None else release_threshold
        if not np.isfinite(rel) or not 0 <= rel <= velocity_threshold:
            raise ParameterError("events.release_threshold", release_threshold,
                                 f"a velocity in [0, velocity_threshold={velocity_threshold}] (rad/s)")
        self.velocity_threshold = float(velocity_threshold)
        self.release_threshold = float(rel)
        self._last: np.ndarray | None = None      # [t, phi, v, tau] of the previous sample
        self._state = False                       # Schmitt-trigger state of the previous sample
        self._open: list[float] | None = None     # [t0, phi0, tau0, peak] of a running event
        self.moving = np.empty(0, dtype=bool)     # state of the samples of the last push

    @property
    def in_event(self) -> bool:
        """True while a (countable) slip event is running."""
        return self._open is not None

    def push(self, t: np.ndarray | float, phi: np.ndarray | float, v: np.ndarray | float,
             tau: np.ndarray | float) -> SlipEvents:
        """Add samples (time order); return the events they completed."""
        cols = [np.atleast_1d(np.asarray(x, dtype=float)) for x in (t, phi, v, tau)]
        n = cols[0].size
        if cols[0].ndim != 1 or any(c.shape != (n,) for c in cols):
            raise ParameterError("t/phi/v/tau", [c.shape for c in cols], "1-D arrays of equal length")
        thr = self.velocity_threshold
        if n == 0:
            return SlipEvents.empty(thr)
        lo = self.release_threshold
        last = self._last
        first = last is None
        x = cols if last is None else [np.concatenate([last[i:i + 1], c]) for i, c in enumerate(cols)]
        tt, pp, vv, qq = x
        # Schmitt trigger: set above thr, reset at or below lo, hold in between.
        raw = np.where(vv > thr, 1, np.where(vv <= lo, 0, -1))
        if not first:
            raw[0] = int(self._state)
        elif raw[0] < 0:
            raw[0] = 0
        idx = np.where(raw >= 0, np.arange(raw.size), 0)
        moving = raw[np.maximum.accumulate(idx)] == 1
        self.moving = moving if first else moving[1:]
        self._state = bool(moving[-1])
        ups = np.flatnonzero(~moving[:-1] & moving[1:])        # crossing of thr between i and i+1
        downs = np.flatnonzero(moving[:-1] & ~moving[1:])      # crossing of lo
        rows: list[list[float]] = []

        def cross(i: int, level: float) -> tuple[float, float, float]:
            f = (level - vv[i]) / (vv[i + 1] - vv[i])
            return (tt[i] + f * (tt[i + 1] - tt[i]), pp[i] + f * (pp[i + 1] - pp[i]),
                    qq[i] + f * (qq[i + 1] - qq[i]))

        # Merge crossings in order; they alternate by construction.
        marks = sorted([(int(i), 1) for i in ups] + [(int(i), -1) for i in downs])
        seg_start = 0  # first index whose velocity belongs to the current open run
        for i, kind in marks:
            if kind == 1:
                t0, p0, q0 = cross(i, thr)
                self._open = [t0, p0, q0, -np.inf]
                seg_start = i + 1
            else:
                if self._open is not None:
                    peak = max(self._open[3], float(vv[seg_start:i + 1].max()))
                    t1, p1, q1 = cross(i, lo)
                    t0, p0, q0 = self._open[:3]
                    rows.append([t0, t1 - t0, p1 - p0, q0 - q1, peak, p0, q0, q1])
                self._open = None
        if self._open is not None and moving[-1]:
            self._open[3] = max(self._open[3], float(vv[seg_start:].max()))
        self._last = np.array([tt[-1], pp[-1], vv[-1], qq[-1]])
        if not rows:
            return SlipEvents.empty(thr)
        arr = np.asarray(rows, dtype=float)
        return SlipEvents.from_columns([arr[:, k] for k in range(arr.shape[1])], thr)


def detect_slip_events(t: np.ndarray, phi: np.ndarray, v: np.ndarray, tau: np.ndarray, *,
                       velocity_threshold: float, release_threshold: float | None = None) -> SlipEvents:
    """Detect slip events: runs with plate velocity above a threshold.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times (s), increasing.
    phi : array_like, shape (n,)
        Plate angle (rad).
    v : array_like, shape (n,)
        Plate velocity (rad/s) (ground truth, or estimated and noisy).
    tau : array_like, shape (n,)
        Reaction torque (N m).
    velocity_threshold : float
        Slipping means v > velocity_threshold (rad/s), >= 0. With an
        estimated velocity choose it a few noise standard deviations up.
    release_threshold : float, optional
        An event ends when v drops to or below this (rad/s), in
        [0, velocity_threshold]; default ``velocity_threshold``. A lower
        release level (hysteresis) stops a noisy velocity that hovers
        near the threshold from splitting one slip into many.

    Returns
    -------
    SlipEvents
        Completed events; start/end at the interpolated threshold crossings.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(6.0); v = np.array([0, 1, 2, 1, 0, 0.0]); phi = np.cumsum(v)
    >>> ev = detect_slip_events(t, phi, v, np.zeros(6), velocity_threshold=0.0)
    >>> float(ev.duration[0]), float(ev.size[0])
    (4.0, 4.0)
    """
    return StreamingSlipDetector(velocity_threshold, release_threshold).push(t, phi, v, tau)
