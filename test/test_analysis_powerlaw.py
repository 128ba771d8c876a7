"""Power law (Clauset et al. 2009) on samples with a lower-cutoff body; Weibull peak."""
from __future__ import annotations

import numpy as np
import pytest

from shear_cell.analysis.powerlaw import fit_power_law
from shear_cell.analysis.weibull import fit_weibull
from shear_cell.errors import AnalysisError


def _power_law(rng: np.random.Generator, alpha: float, xmin: float, n: int) -> np.ndarray:
    return xmin * (1 - rng.random(n)) ** (-1 / (alpha - 1))


@pytest.mark.parametrize("alpha", [1.8, 2.5, 3.2])
def test_exponent_and_xmin_with_body(alpha: float) -> None:
    rng = np.random.default_rng(41)
    xmin = 0.1
    x = np.concatenate([_power_law(rng, alpha, xmin, 4000), rng.uniform(0.01, xmin, 2000)])
    fit = fit_power_law(x)
    assert fit.alpha == pytest.approx(alpha, abs=4 * fit.alpha_err)
    assert fit.alpha == pytest.approx(alpha, rel=0.05)
    # xmin excludes the body; above the true cutoff KS noise picks it (Clauset et al. sec. 3.3)
    assert 0.9 * xmin <= fit.xmin < 3 * xmin
    exp_lr = {c.alternative: c for c in fit.comparisons}["exponential"]
    assert exp_lr.R > 0 and exp_lr.p < 0.01          # a power law is clearly not exponential


def test_exponential_data_prefers_exponential() -> None:
    rng = np.random.default_rng(42)
    fit = fit_power_law(rng.exponential(1.0, 3000) + 1.0, xmin=1.0)
    exp_lr = {c.alternative: c for c in fit.comparisons}["exponential"]
    assert exp_lr.R < 0 and exp_lr.p < 0.01


def test_fixed_xmin_closed_form() -> None:
    x = np.array([1.0, 2.0, 4.0, 8.0])
    fit = fit_power_law(x, xmin=1.0, min_tail=2, compare=False)
    assert fit.alpha == pytest.approx(1 + 4 / np.log(64.0))


def test_too_few_samples() -> None:
    with pytest.raises(AnalysisError, match="need >= 50"):
        fit_power_law(np.ones(10) + np.arange(10))


@pytest.mark.parametrize("k", [1.5, 3.0])
def test_weibull_mode_and_mean(k: float) -> None:
    rng = np.random.default_rng(43)
    lam = 0.7
    x = lam * rng.weibull(k, 5000)
    fit = fit_weibull(x)
    from scipy.special import gamma
    assert fit.shape == pytest.approx(k, rel=0.04)
    assert fit.mode == pytest.approx(lam * ((k - 1) / k) ** (1 / k), rel=0.05)
    assert fit.mean == pytest.approx(lam * gamma(1 + 1 / k), rel=0.03)


def test_weibull_truncated_ignores_body() -> None:
    rng = np.random.default_rng(44)
    peak = 1.0 * rng.weibull(4.0, 4000)
    body = rng.uniform(0.0, 0.3, 4000)                 # short events below 0.3
    fit = fit_weibull(np.concatenate([peak, body]), lower=0.3)
    assert fit.shape == pytest.approx(4.0, rel=0.08)
    assert fit.mode == pytest.approx((3 / 4) ** 0.25, rel=0.04)
