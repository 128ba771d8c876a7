"""Resampling of time series onto a uniform plate-angle grid.

The grid is ``phi_k = k * step`` for integers k (anchored at 0, so offline
and streaming resampling, and different bags, share grid points). Each grid
angle gets the values linearly interpolated at the first time the plate
reaches it. The plate angle is made non-decreasing by a running maximum
first (the model's plate never moves backwards, v >= 0; estimated angles
may jitter back by a quantization step).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shear_cell.errors import ParameterError

__all__ = ["AngleGrid", "StreamingAngleResampler", "resample_on_angle"]


@dataclass(frozen=True)
class AngleGrid:
    """Values on the uniform plate-angle grid.

    Attributes
    ----------
    phi : ndarray
        Grid angles k * step (rad).
    t : ndarray
        Interpolated time at which the plate first reached each grid angle (s).
    values : tuple of ndarray
        The resampled series, in the order given.
    step : float
        Grid step (rad).
    """

    phi: np.ndarray
    t: np.ndarray
    values: tuple[np.ndarray, ...]
    step: float

    def __len__(self) -> int:
        return int(self.phi.size)


def _check_step(step: float) -> float:
    if not np.isfinite(step) or step <= 0:
        raise ParameterError("grid.step", step, "a finite angle step > 0 (rad)")
    return float(step)


class StreamingAngleResampler:
    """Streaming :func:`resample_on_angle`: same grid points and values.

    Parameters
    ----------
    step : float
        Grid step (rad), > 0. Default 1e-3 (1 mrad, as in the experiment).
    nvalues : int
        Number of value series pushed with each sample.

    Memory: one sample. Work: O(1) per sample plus O(1) per grid point.
    """

    def __init__(self, step: float = 1e-3, nvalues: int = 1) -> None:
        self.step = _check_step(step)
        if nvalues < 0:
            raise ParameterError("grid.nvalues", nvalues, "an integer >= 0")
        self.nvalues = int(nvalues)
        self._last: np.ndarray | None = None   # [phi_max, t, values...]
        self._k_next = 0

    def push(self, phi: np.ndarray, t: np.ndarray, *values: np.ndarray) -> AngleGrid:
        """Add samples (time order); return the grid points they completed."""
        phi = np.atleast_1d(np.asarray(phi, dtype=float))
        t = np.atleast_1d(np.asarray(t, dtype=float))
        vals = [np.atleast_1d(np.asarray(v, dtype=float)) for v in values]
        if len(vals) != self.nvalues:
            raise ParameterError("values", len(vals), f"{self.nvalues} value series")
        if phi.ndim != 1 or t.shape != phi.shape or any(v.shape != phi.shape for v in vals):
            raise ParameterError("phi/t/values", [phi.shape, t.shape] + [v.shape for v in vals],
                                 "1-D arrays of equal length")
        if phi.size and not np.all(np.isfinite(phi)):
            raise ParameterError("phi", "NaN/inf", "finite plate angles (rad)")
        if phi.size == 0:
            return AngleGrid(np.empty(0), np.empty(0), tuple(np.empty(0) for _ in vals), self.step)
        if self._last is None:
            start = float(phi[0])
            self._k_next = int(np.floor(start / self.step)) + 1
            cols = [phi, t, *vals]
        else:
            cols = [np.concatenate([self._last[i:i + 1], c]) for i, c in enumerate([phi, t, *vals])]
        pm = np.maximum.accumulate(cols[0])
        k_last = int(np.floor(pm[-1] / self.step))
        ks = np.arange(self._k_next, k_last + 1)
        g = ks * self.step
        g = g[g <= pm[-1]]
        ks = ks[: g.size]
        j = np.searchsorted(pm, g, side="left")
        j = np.maximum(j, 1)
        lo, hi = pm[j - 1], pm[j]
        f = (g - lo) / (hi - lo)
        out = [c[j - 1] + f * (c[j] - c[j - 1]) for c in cols[1:]]
        if ks.size:
            self._k_next = int(ks[-1]) + 1
        last = np.array([pm[-1]] + [c[-1] for c in cols[1:]])
        self._last = last
        return AngleGrid(g, out[0], tuple(out[1:]), self.step)


def resample_on_angle(phi: np.ndarray, t: np.ndarray, *values: np.ndarray, step: float = 1e-3) -> AngleGrid:
    """Resample series onto the uniform plate-angle grid ``k * step``.

    Parameters
    ----------
    phi : array_like, shape (n,)
        Plate angle (rad), nominally non-decreasing.
    t : array_like, shape (n,)
        Sample times (s).
    *values : array_like, shape (n,)
        Series to resample (e.g. torque in N m, velocity in rad/s).
    step : float, optional
        Grid step (rad), default 1e-3.

    Returns
    -------
    AngleGrid
        Grid angles strictly above ``phi[0]`` up to ``max(phi)``, crossing
        times and values linearly interpolated at the first crossing.

    Raises
    ------
    ParameterError
        On a bad step or mismatched arrays.
    """
    return StreamingAngleResampler(step, len(values)).push(phi, t, *values)
