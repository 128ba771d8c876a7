"""Torque probability densities: histogram, moments and the Gamma fit.

The paper fits the torque PDF by a Gamma density (shape r ~ 10) and
compares standardized PDFs with the standardized Gamma density

    P(z) = sqrt(r)/Gamma(r) exp(-sqrt(r) z - r) (sqrt(r) z + r)^(r-1),

the density of (X - r)/sqrt(r) for X ~ Gamma(r, 1).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats
from scipy.special import gammaln, polygamma

from shear_cell.errors import AnalysisError, ParameterError
from shear_cell.statistics.rolling import gamma_shape_from_log_ratio

__all__ = [
    "GammaFit",
    "TorquePDF",
    "gamma_mle",
    "histogram_density",
    "standardized_gamma_density",
    "torque_pdf",
    "values_at_stationary_velocity",
]


@dataclass(frozen=True)
class GammaFit:
    """Gamma maximum-likelihood fit (location 0).

    Attributes
    ----------
    shape : float
        Shape r (dimensionless).
    scale : float
        Scale (data units, e.g. N m).
    shape_ci : tuple of float
        Asymptotic (Fisher information) confidence interval of r at ``confidence``,
        computed with ``n_effective`` independent samples (lower end clipped at 0).
    n : int
        Number of samples.
    n_effective : float
        Independent samples assumed for the interval.
    confidence : float
        Confidence level of ``shape_ci``.
    """

    shape: float
    scale: float
    shape_ci: tuple[float, float]
    n: int
    n_effective: float
    confidence: float


def _clean(name: str, x: object, min_n: int = 2) -> np.ndarray:
    arr: np.ndarray = np.asarray(x, dtype=float).ravel()
    finite = np.isfinite(arr)
    if not finite.all():       # a copy only when there is something to drop
        arr = arr[finite]
    if arr.size < min_n:
        raise AnalysisError(f"{name}: {arr.size} finite samples, need at least {min_n}")
    return arr


def gamma_mle(x: np.ndarray, *, confidence: float = 0.95, n_effective: float | None = None) -> GammaFit:
    """Fit a Gamma density (location 0) by maximum likelihood.

    Parameters
    ----------
    x : array_like
        Positive samples (e.g. torque, N m).
    confidence : float, optional
        Level of the shape's confidence interval, in (0, 1).
    n_effective : float, optional
        Number of independent samples for the interval (correlated data:
        fewer than ``len(x)``). Default ``len(x)``.

    Returns
    -------
    GammaFit

    Raises
    ------
    AnalysisError
        Fewer than 2 samples, a sample <= 0, or all samples equal.

    Notes
    -----
    The shape solves ln r - digamma(r) = ln(mean x) - mean(ln x). Its
    asymptotic variance with the scale unknown is r / (n (r psi1(r) - 1)).
    """
    if not 0 < confidence < 1:
        raise ParameterError("confidence", confidence, "a level in (0, 1)")
    x = _clean("gamma_mle", x)
    if np.any(x <= 0):
        raise AnalysisError(f"gamma_mle: {np.count_nonzero(x <= 0)} samples <= 0; a Gamma fit needs x > 0")
    s = float(np.log(x.mean()) - np.mean(np.log(x)))
    if not s > 0:
        raise AnalysisError("gamma_mle: all samples are equal")
    r = float(gamma_shape_from_log_ratio(s))
    n_eff = float(x.size if n_effective is None else n_effective)
    if not n_eff > 0:
        raise ParameterError("n_effective", n_effective, "a number of samples > 0")
    se = np.sqrt(r / (n_eff * (r * float(polygamma(1, r)) - 1.0)))
    z = float(stats.norm.ppf(0.5 + confidence / 2))
    return GammaFit(r, float(x.mean() / r), (float(max(r - z * se, 0.0)), float(r + z * se)), int(x.size), n_eff,
                    confidence)


def standardized_gamma_density(z: np.ndarray, r: float) -> np.ndarray:
    """Standardized Gamma density P(z) (zero mean, unit variance), zero outside its support.

    Parameters
    ----------
    z : array_like
        Standardized values (dimensionless).
    r : float
        Gamma shape, > 0.
    """
    if not r > 0:
        raise ParameterError("r", r, "a Gamma shape > 0")
    z = np.asarray(z, dtype=float)
    u = np.sqrt(r) * z + r
    out = np.zeros_like(z)
    ok = u > 0
    out[ok] = np.exp(0.5 * np.log(r) - gammaln(r) - np.sqrt(r) * z[ok] - r + (r - 1) * np.log(u[ok]))
    return out


def histogram_density(x: np.ndarray, *, bins: int | np.ndarray = 50,
                      log: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Histogram as a probability density (edges, density); ``log``: log-spaced bins."""
    x = _clean("histogram", x, 1)
    if log:
        x = x[x > 0]
        if x.size == 0:
            raise AnalysisError("histogram: no positive sample for log bins")
        if isinstance(bins, (int, np.integer)):
            lo, hi = float(x.min()), float(x.max())
            hi = hi * (1 + 1e-9) if hi > lo else lo * 2
            bins = np.geomspace(lo, hi, int(bins) + 1)
    try:
        density, edges = np.histogram(x, bins=bins, density=True)
    except ValueError as err:      # a range too narrow for the bins (a constant series)
        raise AnalysisError(f"histogram: values in [{x.min():.6g}, {x.max():.6g}]: {err}") from err
    return edges, density


@dataclass(frozen=True)
class TorquePDF:
    """Torque distribution summary.

    Attributes
    ----------
    edges, density : ndarray
        Histogram (N m; 1/(N m)), integrating to 1.
    mean, std : float
        N m.
    skewness : float
        Dimensionless.
    gamma : GammaFit or None
        Gamma fit (location 0) of the positive samples; None without two distinct ones.
    n : int
        Number of samples.
    n_excluded : int
        Samples <= 0 left out of the Gamma fit.
    """

    edges: np.ndarray
    density: np.ndarray
    mean: float
    std: float
    skewness: float
    gamma: GammaFit | None
    n: int
    n_excluded: int = 0

    def standardized(self, x: np.ndarray) -> np.ndarray:
        """(x - mean)/std."""
        return (np.asarray(x, dtype=float) - self.mean) / self.std


def torque_pdf(tau: np.ndarray, *, bins: int = 60, confidence: float = 0.95,
               n_effective: float | None = None) -> TorquePDF:
    """Histogram, mean, standard deviation, skewness and Gamma MLE of torque samples.

    Parameters
    ----------
    tau : array_like
        Torque samples (N m).
    bins : int, optional
        Number of histogram bins.
    confidence, n_effective
        Passed to :func:`gamma_mle`.
    """
    x = _clean("torque_pdf", tau, 3)
    edges, density = histogram_density(x, bins=bins)
    positive = x > 0
    pos = x if positive.all() else x[positive]
    del positive
    fit = gamma_mle(pos, confidence=confidence, n_effective=n_effective) if pos.size >= 2 and np.ptp(pos) > 0 \
        else None
    d = x - x.mean()
    m2 = float(d @ d) / d.size
    skew = float((d * d) @ d) / d.size / m2 ** 1.5 if m2 > 0 else float("nan")
    return TorquePDF(edges, density, float(x.mean()), float(np.sqrt(m2)), skew, fit, int(x.size),
                     int(x.size - pos.size))


def values_at_stationary_velocity(t: np.ndarray, acc: np.ndarray, moving: np.ndarray,
                                  *series: np.ndarray) -> tuple[np.ndarray, ...]:
    """Series interpolated where phi'' crosses zero while the plate moves.

    Parameters
    ----------
    t : array_like
        Times (s).
    acc : array_like
        Plate acceleration phi'' (rad/s^2).
    moving : array_like of bool
        True where the plate is slipping (both samples of a crossing must be moving).
    *series : array_like
        Series to interpolate (e.g. torque).

    Returns
    -------
    tuple of ndarray
        Crossing times (s), then each series at the crossings.
    """
    acc = np.asarray(acc, dtype=float)
    moving = np.asarray(moving, dtype=bool)
    i = np.flatnonzero((np.sign(acc[:-1]) * np.sign(acc[1:]) < 0) & moving[:-1] & moving[1:])
    f = acc[i] / (acc[i] - acc[i + 1])
    out = []
    for series_k in (t, *series):
        s = np.asarray(series_k, dtype=float)
        out.append(s[i] + f * (s[i + 1] - s[i]))
    return tuple(out)
