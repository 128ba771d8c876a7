"""Friction law fitted to velocity-binned mean torque over slip events.

    tau_d(v) = tau0 + gamma (v - 2 omega0 ln(1 + v/omega0)),  v >= 0

Only samples inside slip events (v above the threshold) enter the bins:
during a stick the torque is the static spring torque, not tau_d.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import curve_fit

from shear_cell.errors import AnalysisError, ParameterError

__all__ = ["FrictionFit", "VelocityBins", "log_friction", "velocity_bins", "fit_friction", "BinnedMeans"]


def log_friction(v: np.ndarray, tau0: float, gamma: float, omega0: float) -> np.ndarray:
    """tau_d(v) = tau0 + gamma (v - 2 omega0 ln(1 + v/omega0)) (N m); v >= 0 (rad/s)."""
    v = np.asarray(v, dtype=float)
    return tau0 + gamma * (v - 2 * omega0 * np.log1p(v / omega0))


@dataclass(frozen=True)
class VelocityBins:
    """Mean torque per velocity bin.

    Attributes
    ----------
    edges : ndarray
        Bin edges (rad/s).
    v_mean : ndarray
        Mean velocity in each bin (rad/s).
    tau_mean : ndarray
        Mean torque (N m).
    tau_sem : ndarray
        Standard error of the mean torque (N m): std / sqrt(groups), with
        groups the number of distinct slip events that contributed (samples
        of one event share one stochastic torque tau_s, so they are not
        independent); std / sqrt(count - 1) when no groups are given.
    count : ndarray of int
        Samples per bin.
    groups : ndarray of int
        Distinct events per bin (= count when no groups are given).
    """

    edges: np.ndarray
    v_mean: np.ndarray
    tau_mean: np.ndarray
    tau_sem: np.ndarray
    count: np.ndarray
    groups: np.ndarray


class BinnedMeans:
    """Streaming per-bin sums of v, tau and tau^2 on fixed velocity edges (bounded memory)."""

    def __init__(self, edges: np.ndarray) -> None:
        e = np.asarray(edges, dtype=float)
        if e.ndim != 1 or e.size < 2 or np.any(np.diff(e) <= 0):
            raise ParameterError("friction.edges", e.size, "at least 2 increasing velocity edges (rad/s)")
        self.edges = e
        k = e.size - 1
        self._n = np.zeros(k)
        self._v = np.zeros(k)
        self._t = np.zeros(k)
        self._t2 = np.zeros(k)
        self._g = np.zeros(k)
        self._last_group = np.full(k, -1, dtype=np.int64)

    def push(self, v: np.ndarray, tau: np.ndarray, group: np.ndarray | None = None) -> None:
        """Add samples (only those within the edges count).

        ``group``: non-decreasing integer id of the event each sample belongs to.
        """
        v = np.asarray(v, dtype=float)
        tau = np.asarray(tau, dtype=float)
        b = np.searchsorted(self.edges, v, side="right") - 1
        ok = (b >= 0) & (b < self._n.size)
        b, v, tau = b[ok], v[ok], tau[ok]
        k = self._n.size
        if group is None:
            self._g += np.bincount(b, minlength=k)
        elif b.size:
            g = np.asarray(group, dtype=np.int64)[ok]
            pairs = np.unique(b * (int(g.max()) + 1) + g)
            pb, pg = pairs // (int(g.max()) + 1), pairs % (int(g.max()) + 1)
            new = pg > self._last_group[pb]
            self._g += np.bincount(pb[new], minlength=k)
            np.maximum.at(self._last_group, pb, pg)
        self._n += np.bincount(b, minlength=k)
        self._v += np.bincount(b, v, minlength=k)
        self._t += np.bincount(b, tau, minlength=k)
        self._t2 += np.bincount(b, tau * tau, minlength=k)

    def result(self, min_count: int = 1) -> VelocityBins:
        """Bins with at least ``min_count`` samples."""
        ok = self._n >= max(min_count, 1)
        n = self._n[ok]
        mt = self._t[ok] / n
        var = np.maximum(self._t2[ok] / n - mt * mt, 0.0)
        g = np.minimum(self._g[ok], np.maximum(n - 1, 1))
        sem = np.sqrt(var / np.maximum(g, 1))
        return VelocityBins(self.edges, self._v[ok] / n, mt, sem, n.astype(int), self._g[ok].astype(int))


def velocity_bins(v: np.ndarray, tau: np.ndarray, *, edges: np.ndarray, min_count: int = 10,
                  group: np.ndarray | None = None) -> VelocityBins:
    """Mean torque in velocity bins (pass slip-event samples only).

    Parameters
    ----------
    v : array_like
        Plate velocity (rad/s).
    tau : array_like
        Torque (N m), same length.
    edges : array_like
        Velocity bin edges (rad/s).
    min_count : int
        Bins with fewer samples are dropped.
    group : array_like of int, optional
        Event id of each sample (non-decreasing), for the standard errors.
    """
    b = BinnedMeans(edges)
    v = np.asarray(v, dtype=float)
    tau = np.asarray(tau, dtype=float)
    if v.shape != tau.shape:
        raise ParameterError("v/tau", (v.shape, tau.shape), "arrays of equal shape")
    b.push(v.ravel(), tau.ravel(), None if group is None else np.asarray(group).ravel())
    return b.result(min_count)


@dataclass(frozen=True)
class FrictionFit:
    """Fitted log friction law with standard errors.

    Attributes
    ----------
    tau0, gamma, omega0 : float
        N m, N m s/rad, rad/s.
    tau0_err, gamma_err, omega0_err : float
        Standard errors from the weighted least-squares covariance.
    bins : VelocityBins
        The data fitted.
    omega0_resolved : bool
        False when the fitted minimum lies above the fastest velocity bin
        (slips never reach omega0): omega0 is then only a lower bound and
        tau0, gamma describe the weakening branch alone.
    """

    tau0: float
    gamma: float
    omega0: float
    tau0_err: float
    gamma_err: float
    omega0_err: float
    bins: VelocityBins
    omega0_resolved: bool = True

    def tau_d(self, v: np.ndarray) -> np.ndarray:
        """Fitted tau_d(v) (N m); negative v is clipped to 0 (the law is undefined at v <= -omega0)."""
        return log_friction(np.maximum(np.asarray(v, dtype=float), 0.0), self.tau0, self.gamma, self.omega0)


def fit_friction(bins: VelocityBins, *, weighted: bool = True) -> FrictionFit:
    """Fit (tau0, gamma, omega0) of the log law to binned means.

    Raises
    ------
    AnalysisError
        Fewer than 4 bins, or the fit does not converge.
    """
    if bins.v_mean.size < 4:
        raise AnalysisError(f"friction fit: {bins.v_mean.size} velocity bins, need >= 4 (too few slip samples?)")
    v, y = bins.v_mean, bins.tau_mean
    sigma = np.where(bins.tau_sem > 0, bins.tau_sem, np.max(bins.tau_sem) or 1.0) if weighted else None
    i_min = int(np.argmin(y))
    w0 = float(max(v[i_min], v[v > 0].min() if np.any(v > 0) else 1e-3))
    slope = float(np.polyfit(v[v > 2 * w0], y[v > 2 * w0], 1)[0]) if np.count_nonzero(v > 2 * w0) >= 2 else 1.0
    p0 = (float(y[0]), max(slope, 1e-6), w0)
    try:
        popt, pcov = curve_fit(log_friction, v, y, p0=p0, sigma=sigma, absolute_sigma=False,
                               bounds=([-np.inf, 0.0, 1e-12], [np.inf, np.inf, np.inf]), maxfev=20000)
    except (RuntimeError, ValueError) as err:
        raise AnalysisError(f"friction fit did not converge: {err}") from err
    err = np.sqrt(np.abs(np.diag(pcov)))
    resolved = bool(popt[2] < v.max())
    return FrictionFit(float(popt[0]), float(popt[1]), float(popt[2]), float(err[0]), float(err[1]),
                       float(err[2]), bins, resolved)
