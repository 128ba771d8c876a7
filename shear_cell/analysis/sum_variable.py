"""Stability of the sum variable Z_M = sum_{i=1..M} tau(phi_i) / M on the angle grid.

For a Gamma(r1) marginal with correlation rho^|i-j| between grid points, the
Gamma whose mean and variance equal those of Z_M has the shape

    r(M) = r1 M^2 / sum_{i,j=1..M} rho^|i-j|
         = r1 M^2 / [M + 2 rho/(1-rho) (M - (1-rho^M)/(1-rho))]

(Kotz et al.). It matches the first two moments exactly and nothing more:
the third cumulant of Z_M depends on the three-point cumulants of the
process, which the correlation function does not fix.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shear_cell.errors import AnalysisError, ParameterError

__all__ = ["SumVariable", "block_means", "kotz_shape", "ks_distance", "sum_variable"]


def kotz_shape(r1: float, rho: float, M: int | np.ndarray) -> np.ndarray | float:
    """Gamma shape of Z_M by mean/variance matching (see module docstring).

    Parameters
    ----------
    r1 : float
        Gamma shape of a single value (M = 1), > 0.
    rho : float
        Correlation between neighbouring grid values, in [0, 1).
    M : int or array of int
        Number of values summed, >= 1.
    """
    if not r1 > 0:
        raise ParameterError("sum_variable.r1", r1, "a Gamma shape > 0")
    if not 0 <= rho < 1:
        raise ParameterError("sum_variable.rho", rho, "a correlation in [0, 1)")
    Ma = np.asarray(M, dtype=float)
    if np.any(Ma < 1):
        raise ParameterError("sum_variable.M", M, "integers >= 1")
    if rho == 0:
        denom = Ma.copy()
    else:
        # M - (1 - rho^M)/(1 - rho) = sum_{k<M} (1 - rho^k), summed with expm1 so rho -> 1 stays accurate
        lr = np.log(rho)
        inner = np.array([-np.expm1(np.arange(int(m)) * lr).sum() for m in Ma.ravel()]).reshape(Ma.shape)
        denom = Ma + 2 * rho / (-np.expm1(lr)) * inner
    out = r1 * Ma ** 2 / denom
    return out if out.ndim else float(out)


def block_means(x: np.ndarray, M: int, *, overlapping: bool = True) -> np.ndarray:
    """Means of M consecutive values: sliding (overlapping) or non-overlapping blocks."""
    x = np.asarray(x, dtype=float)
    if M < 1 or x.size < M:
        raise ParameterError("sum_variable.M", M, f"an integer in [1, {x.size}] (series length)")
    if overlapping:
        c = np.concatenate([[0.0], np.cumsum(x - x.mean())])
        out: np.ndarray = (c[M:] - c[:-M]) / M + x.mean()
        return out
    n = x.size // M
    means: np.ndarray = x[: n * M].reshape(n, M).mean(axis=1)
    return means


#: values whose empirical CDFs ks_distance compares at once (bounded memory)
KS_CHUNK = 1 << 16


def ks_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sample Kolmogorov-Smirnov distance sup_x |F_a(x) - F_b(x)| of two **sorted** samples.

    The statistic of :func:`scipy.stats.ks_2samp` (the largest CDF difference
    over the pooled values), evaluated ``KS_CHUNK`` values at a time: no
    pooled copy and no index arrays of the samples' length, as scipy forms.
    """
    d = 0.0
    for s, other in ((a, b), (b, a)):
        for lo in range(0, s.size, KS_CHUNK):
            v = s[lo:lo + KS_CHUNK]
            diff = np.searchsorted(s, v, side="right") / s.size - np.searchsorted(other, v, side="right") / other.size
            d = max(d, float(np.max(np.abs(diff))))
    return d


#: bins of the standardized Z_M histograms
PDF_BINS = 50


@dataclass(frozen=True)
class SumVariable:
    """Rescaled distributions of Z_M.

    Attributes
    ----------
    M : ndarray of int
        Block lengths (grid points).
    pdf_edges, pdf_density : tuple of ndarray
        Histogram of the standardized (Z_M - mean)/std for each M
        (``PDF_BINS`` bins: edges, dimensionless, and probability density):
        what the figure shows, kept instead of the series (``N`` values per M).
    ks_to_M1 : ndarray
        Two-sample Kolmogorov-Smirnov distance of each standardized Z_M to M = 1.
    measured_r : ndarray
        mean^2 / variance of Z_M (moment Gamma shape; same matching as Kotz).
    kotz_r : ndarray
        r(M) predicted from ``r1`` and ``rho``.
    r1 : float
        Gamma shape used for M = 1.
    rho : float
        exp(-dphi / phi_c).
    overlapping : bool
        Sliding blocks (True) or disjoint blocks.
    """

    M: np.ndarray
    pdf_edges: tuple[np.ndarray, ...]
    pdf_density: tuple[np.ndarray, ...]
    ks_to_M1: np.ndarray  # noqa: N815 (M is the paper's block length; results.json key sum_variable.ks_to_M1)
    measured_r: np.ndarray
    kotz_r: np.ndarray
    r1: float
    rho: float
    overlapping: bool


def sum_variable(tau: np.ndarray, *, step: float, phi_c: float, M: tuple[int, ...] = (1, 16, 256, 512),
                 r1: float | None = None, overlapping: bool = True) -> SumVariable:
    """Z_M statistics of a torque series on a uniform angle grid.

    Parameters
    ----------
    tau : array_like
        Torque on the angle grid (N m), positive.
    step : float
        Grid step dphi (rad).
    phi_c : float
        Correlation angle (rad), for rho = exp(-step/phi_c).
    M : tuple of int
        Block lengths; must contain 1.
    r1 : float, optional
        Gamma shape of a single value for the Kotz prediction; default the
        moment shape mean^2/var of the series (the matching Kotz assumes).
    overlapping : bool
        Sliding-window means (more samples, correlated) or disjoint blocks.
    """
    x = np.asarray(tau, dtype=float)
    if x.ndim != 1:
        raise ParameterError("tau", x.shape, "a 1-D series on the angle grid")
    Ms = np.asarray(sorted({int(m) for m in M}), dtype=int)
    if Ms.size == 0 or Ms[0] != 1:
        raise ParameterError("sum_variable.M", tuple(M), "block lengths including 1")
    if not step > 0 or not phi_c > 0:
        raise ParameterError("sum_variable.step/phi_c", (step, phi_c), "positive angles (rad)")
    if x.size < 2 * Ms[-1] if overlapping else x.size < 10 * Ms[-1]:
        raise AnalysisError(f"sum_variable: {x.size} grid values are too few for M = {Ms[-1]}")
    edges, dens, meas, ks = [], [], [], []
    z1 = np.empty(0)
    for m in Ms:  # one Z_M at a time besides Z_1 (each is as long as the series)
        z = block_means(x, int(m), overlapping=overlapping)
        sd = z.std()
        if sd == 0:
            raise AnalysisError(f"sum_variable: Z_{m} is constant")
        mean = z.mean()
        meas.append(mean ** 2 / z.var())
        z -= mean                 # standardized in place: no second series
        z /= sd
        d, e = np.histogram(z, bins=PDF_BINS, density=True)
        edges.append(e)
        dens.append(d)
        z.sort()
        if m == 1:
            z1 = z
        ks.append(ks_distance(z1, z))
        del z
    rho = float(np.exp(-step / phi_c))
    r1v = float(meas[0] if r1 is None else r1)
    return SumVariable(Ms, tuple(edges), tuple(dens), np.asarray(ks), np.asarray(meas),
                       np.asarray(kotz_shape(r1v, rho, Ms)), r1v, rho, overlapping)
