"""Piecewise-linear motor drive omega_D(t) (rad/s) and its exact integral.

A drive is a list of segments ``[t_k, t_{k+1})`` (s) on which
``omega_D(t) = w_k + sigma_k (t - t_k)``; the last segment extends to
infinity. Constant drives, zero-order-hold steps, linear ramps and the
motor node's ``set_drive_speed`` override are all of this form, so the motor
angle ``theta_D(t)`` and the stretch gained during a stick (its integral
between two times) are quadratic polynomials per segment, and the time at
which a stick ends has a closed form (:func:`reach_time`).

The compiled functions (:func:`shear_cell.jit.kernel`) take the segment arrays ``(tk, wk, sk, thk)``
(start times, start velocities, slopes, motor angle at the start) so the
compiled simulation loop can call them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shear_cell.errors import ParameterError
from shear_cell.jit import kernel
from shear_cell.scenes.drive_rules import check_drive
from shear_cell.scenes.spec import DriveSpec


@dataclass(frozen=True)
class DriveProfile:
    """Piecewise-linear omega_D(t).

    Attributes
    ----------
    tk : ndarray
        Segment start times (s), strictly increasing, ``tk[0] = 0``.
    wk : ndarray
        omega_D at each segment start (rad/s), >= 0.
    sk : ndarray
        Slope of omega_D on each segment (rad/s^2); 0 on the last one.
    thk : ndarray
        Motor angle theta_D at each segment start (rad), theta_D(0) = 0.
    """

    tk: np.ndarray
    wk: np.ndarray
    sk: np.ndarray
    thk: np.ndarray

    @classmethod
    def from_segments(cls, tk: np.ndarray, wk: np.ndarray, sk: np.ndarray) -> DriveProfile:
        """Build a profile from start times, start velocities and slopes (SI units)."""
        tk = np.ascontiguousarray(tk, dtype=np.float64)
        wk = np.ascontiguousarray(wk, dtype=np.float64)
        sk = np.ascontiguousarray(sk, dtype=np.float64)
        thk = np.zeros_like(tk)
        for k in range(1, tk.size):
            thk[k] = thk[k - 1] + seg_integral(tk, wk, sk, k - 1, tk[k - 1], tk[k])
        for a in (tk, wk, sk, thk):
            a.setflags(write=False)
        return cls(tk, wk, sk, thk)

    def omega(self, t: np.ndarray | float) -> np.ndarray:
        """omega_D at times ``t >= tk[0]`` (s) in rad/s."""
        t = np.asarray(t, dtype=np.float64)
        k = np.maximum(np.searchsorted(self.tk, t, side="right") - 1, 0)
        out: np.ndarray = self.wk[k] + self.sk[k] * (t - self.tk[k])
        return out

    def theta(self, t: np.ndarray | float) -> np.ndarray:
        """theta_D at times ``t >= tk[0]`` (s) in rad (exact integral of omega_D from 0)."""
        t = np.asarray(t, dtype=np.float64)
        k = np.maximum(np.searchsorted(self.tk, t, side="right") - 1, 0)
        x = t - self.tk[k]
        out: np.ndarray = self.thk[k] + x * (self.wk[k] + 0.5 * self.sk[k] * x)
        return out

    def override(self, omega: float, t_from: float) -> DriveProfile:
        """Zero-order hold ``omega_D = omega`` from ``t_from`` (s) on.

        The profile before ``t_from`` is kept unchanged, including the motor
        angles at the segment starts (so the past, and stick phases started
        before ``t_from``, are reproduced bitwise).
        """
        if not (math.isfinite(omega) and omega >= 0.0):
            raise ParameterError("drive.omega", omega, "a finite value >= 0 rad/s")
        if not (math.isfinite(t_from) and t_from >= self.tk[0]):
            raise ParameterError("t_from", t_from, f"a finite time >= {self.tk[0]} s")
        keep = self.tk < t_from
        k = int(np.count_nonzero(keep)) - 1
        th_from = self.thk[0] if k < 0 else self.thk[k] + seg_integral(
            self.tk, self.wk, self.sk, k, self.tk[k], t_from)
        tk = np.append(self.tk[keep], t_from)
        wk = np.append(self.wk[keep], omega)
        sk = np.append(self.sk[keep], 0.0)
        thk = np.append(self.thk[keep], th_from)
        for a in (tk, wk, sk, thk):
            a.setflags(write=False)
        return DriveProfile(tk, wk, sk, thk)

    def prune(self, t_keep: float) -> DriveProfile:
        """Drop the segments that end at or before ``t_keep`` (s).

        The result is valid for ``t >= t_keep`` only and is bitwise equal
        there; it keeps memory bounded when the drive is overridden often.
        """
        k = max(int(np.searchsorted(self.tk, t_keep, side="right")) - 1, 0)
        if k == 0:
            return self
        return DriveProfile(self.tk[k:], self.wk[k:], self.sk[k:], self.thk[k:])


def drive_from_spec(spec: DriveSpec) -> DriveProfile:
    """Build the :class:`DriveProfile` of a scene's ``drive`` section.

    Raises
    ------
    ParameterError
        A drive that :func:`shear_cell.scenes.drive_rules.check_drive` refuses.
    """
    check_drive(spec.profile, spec.omega, spec.times, spec.omegas)
    times = np.asarray(spec.times, dtype=np.float64)
    omegas = np.asarray(spec.omegas, dtype=np.float64)
    if spec.profile == "constant":
        return DriveProfile.from_segments(np.array([0.0]), np.array([spec.omega]), np.array([0.0]))
    if spec.profile == "steps":
        tk, wk, sk = times, omegas, np.zeros_like(times)
    else:
        sk = np.zeros_like(times)
        sk[:-1] = np.diff(omegas) / np.diff(times)
        tk, wk = times, omegas
    if tk[0] > 0.0:
        tk = np.concatenate(([0.0], tk))
        wk = np.concatenate(([spec.omega], wk))
        sk = np.concatenate(([0.0], sk))
    return DriveProfile.from_segments(tk, wk, sk)


# ---------------------------------------------------------------- compiled helpers

@kernel()
def seg_index(tk: np.ndarray, t: float) -> int:
    """Index k of the segment containing ``t`` (largest k with ``tk[k] <= t``)."""
    return max(int(np.searchsorted(tk, t, side="right")) - 1, 0)


@kernel()
def seg_end(tk: np.ndarray, k: int) -> float:
    """End time (s) of segment k (inf for the last one)."""
    if k + 1 < tk.size:
        return float(tk[k + 1])
    return math.inf


@kernel()
def seg_omega(tk: np.ndarray, wk: np.ndarray, sk: np.ndarray, k: int, t: float) -> float:
    """omega_D(t) (rad/s) on segment k."""
    return float(wk[k] + sk[k] * (t - tk[k]))


@kernel()
def seg_integral(tk: np.ndarray, wk: np.ndarray, sk: np.ndarray, k: int, a: float, b: float) -> float:
    """Integral of omega_D over ``[a, b]`` inside segment k (rad)."""
    return float((b - a) * (wk[k] + 0.5 * sk[k] * ((a - tk[k]) + (b - tk[k]))))


@kernel()
def integral(tk: np.ndarray, wk: np.ndarray, sk: np.ndarray, a: float, b: float) -> float:
    """Integral of omega_D over ``[a, b]``, ``a <= b`` (rad), segment by segment."""
    k = seg_index(tk, a)
    acc = 0.0
    lo = a
    while True:
        hi = seg_end(tk, k)
        if b <= hi:
            return acc + seg_integral(tk, wk, sk, k, lo, b)
        acc += seg_integral(tk, wk, sk, k, lo, hi)
        lo = hi
        k += 1


@kernel()
def theta_at(tk: np.ndarray, wk: np.ndarray, sk: np.ndarray, thk: np.ndarray, t: float) -> float:
    """Motor angle theta_D(t) (rad)."""
    k = seg_index(tk, t)
    return float(thk[k] + seg_integral(tk, wk, sk, k, tk[k], t))


@kernel()
def reach_time(tk: np.ndarray, wk: np.ndarray, sk: np.ndarray, t0: float, need: float) -> float:
    """Smallest ``t >= t0`` with ``integral(t0, t) >= need`` (s); inf if never.

    Closed form per segment: on a segment starting (for this search) at
    ``a`` with ``omega_D(a) = w`` and slope ``sigma`` the integral is
    ``w x + sigma x^2 / 2`` with ``x = t - a``, solved as
    ``x = 2 need / (w + sqrt(w^2 + 2 sigma need))`` (no cancellation).
    omega_D >= 0 is assumed, so the integral is non-decreasing.
    """
    if need <= 0.0:
        return t0
    k = seg_index(tk, t0)
    lo = t0
    rem = need
    while True:
        hi = seg_end(tk, k)
        w = seg_omega(tk, wk, sk, k, lo)
        sig = sk[k]
        full = seg_integral(tk, wk, sk, k, lo, hi) if hi < np.inf else (np.inf if (w > 0.0 or sig > 0.0) else 0.0)
        if full >= rem:
            disc = w * w + 2.0 * sig * rem
            if disc < 0.0:
                disc = 0.0
            den = w + math.sqrt(disc)
            if den <= 0.0:
                return np.inf
            x = 2.0 * rem / den
            t = lo + x
            if t > hi:
                t = hi
            return t
        if hi == np.inf:
            return np.inf
        rem -= full
        lo = hi
        k += 1
