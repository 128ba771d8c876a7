"""Weibull fit of the peak of the slip duration / size distribution.

p(x) = (k/l) (x/l)^(k-1) exp(-(x/l)^k), x >= 0; mode l ((k-1)/k)^(1/k)
(k > 1, else 0), mean l Gamma(1 + 1/k). With ``lower`` the fit uses only
x >= lower (likelihood of the left-truncated law), so a power-law body at
small x does not bias the peak. Optional per-sample weights (integer
multiplicities of a block bootstrap) enter the likelihood as weights.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize
from scipy.special import gamma as gamma_fn

from shear_cell.errors import AnalysisError, ParameterError

__all__ = ["WeibullFit", "fit_weibull", "weibull_density"]

#: bracket of ln k searched by the profile likelihood (k from 0.01 to 1e4)
LOG_SHAPE_BOUNDS = (np.log(1e-2), np.log(1e4))
#: tolerance of ln k
LOG_SHAPE_XTOL = 1e-10


@dataclass(frozen=True)
class WeibullFit:
    """Weibull shape k, scale l (data units), mode and mean (data units), samples used."""

    shape: float
    scale: float
    mode: float
    mean: float
    n: int
    lower: float


def weibull_density(x: np.ndarray, shape: float, scale: float) -> np.ndarray:
    """Weibull density (1/data unit)."""
    x = np.asarray(x, dtype=float)
    z = np.clip(x / scale, 0, None)
    return np.asarray(shape / scale * z ** (shape - 1) * np.exp(-z ** shape))


def fit_weibull(x: np.ndarray, *, lower: float = 0.0, weights: np.ndarray | None = None) -> WeibullFit:
    """Maximum-likelihood Weibull fit (location 0), optionally left-truncated at ``lower``.

    The scale is profiled out (lambda^k = sum w (x^k - lower^k) / sum w) and
    ln k found by a bounded scalar search of the profile likelihood.

    Parameters
    ----------
    x : array_like
        Positive samples (e.g. durations in s).
    lower : float
        Left truncation (data units), >= 0.
    weights : array_like, optional
        Non-negative weight of each sample (default 1).

    Raises
    ------
    AnalysisError
        Fewer than 5 positive samples (with positive weight) above ``lower``.
    """
    x = np.asarray(x, dtype=float).ravel()
    w = np.ones_like(x) if weights is None else np.asarray(weights, dtype=float).ravel()
    if w.shape != x.shape or np.any(w < 0):
        raise ParameterError("weibull.weights", w.shape, f"non-negative weights, one per sample ({x.size})")
    ok = np.isfinite(x) & (x > 0) & (x >= lower) & (w > 0)
    x, w = x[ok], w[ok]
    if x.size < 5:
        raise AnalysisError(f"Weibull fit: {x.size} samples >= {lower}, need >= 5")
    wsum = float(w.sum())
    lx = np.log(x)
    c = float(np.exp(np.sum(w * lx) / wsum))
    y = x / c                   # scale-free for conditioning
    ly = lx - np.log(c)
    ylo = lower / c
    mean_ly = float(np.sum(w * ly) / wsum)

    def profile(lk: float) -> float:
        k = float(np.exp(lk))
        with np.errstate(over="ignore", under="ignore", invalid="ignore"):
            yk = y ** k
            s = float(np.sum(w * (yk - ylo ** k))) / wsum
        if not (math.isfinite(s) and s > 0):
            return float("inf")
        # per-sample mean of ln k - k ln lam + (k - 1) ln y - (y/lam)^k + (lo/lam)^k with lam^k = s
        return -(float(np.log(k)) - float(np.log(s)) + (k - 1) * mean_ly - 1.0)

    res = optimize.minimize_scalar(profile, bounds=LOG_SHAPE_BOUNDS, method="bounded",
                                   options={"xatol": LOG_SHAPE_XTOL})
    k = float(np.exp(res.x))
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        s = float(np.sum(w * (y ** k - ylo ** k))) / wsum
    scale = float(s ** (1 / k) * c) if math.isfinite(s) and s > 0 else math.nan
    if not (math.isfinite(scale) and scale > 0 and math.isfinite(k)):
        raise AnalysisError(f"Weibull fit: no finite optimum (shape {k:.3g}); the {x.size} samples are "
                            "not Weibull-like")
    mode = scale * ((k - 1) / k) ** (1 / k) if k > 1 else 0.0
    return WeibullFit(k, scale, float(mode), float(scale * gamma_fn(1 + 1 / k)), int(x.size), float(lower))
