"""Weibull fit of the peak of the slip duration / size distribution.

p(x) = (k/l) (x/l)^(k-1) exp(-(x/l)^k), x >= 0; mode l ((k-1)/k)^(1/k)
(k > 1, else 0), mean l Gamma(1 + 1/k). With ``lower`` the fit uses only
x >= lower (likelihood of the left-truncated law), so a power-law body at
small x does not bias the peak.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import optimize
from scipy.special import gamma as gamma_fn

from shear_cell.errors import AnalysisError

__all__ = ["WeibullFit", "fit_weibull", "weibull_density"]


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
    return shape / scale * z ** (shape - 1) * np.exp(-z ** shape)


def fit_weibull(x: np.ndarray, *, lower: float = 0.0) -> WeibullFit:
    """Maximum-likelihood Weibull fit (location 0), optionally left-truncated at ``lower``.

    Raises
    ------
    AnalysisError
        Fewer than 5 positive samples above ``lower``.
    """
    x = np.asarray(x, dtype=float).ravel()
    x = x[np.isfinite(x) & (x > 0) & (x >= lower)]
    if x.size < 5:
        raise AnalysisError(f"Weibull fit: {x.size} samples >= {lower}, need >= 5")
    lx = np.log(x)
    c = float(np.exp(lx.mean()))
    y = x / c                   # scale-free for conditioning
    ylo = lower / c

    def nll(p: np.ndarray) -> float:
        k, lam = np.exp(p)
        z = y / lam
        ll = np.log(k / lam) + (k - 1) * np.log(z) - z ** k
        return float(-(ll.sum() + y.size * (ylo / lam) ** k))   # + survival at lower

    k0 = 1.2 / max(lx.std(), 1e-6)
    res = optimize.minimize(nll, np.log([k0, 1.0]), method="Nelder-Mead",
                            options={"xatol": 1e-10, "fatol": 1e-12, "maxiter": 5000})
    k, lam = np.exp(res.x)
    scale = float(lam * c)
    mode = scale * ((k - 1) / k) ** (1 / k) if k > 1 else 0.0
    return WeibullFit(float(k), scale, float(mode), float(scale * gamma_fn(1 + 1 / k)), int(x.size), float(lower))
