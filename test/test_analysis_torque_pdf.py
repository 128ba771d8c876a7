"""Torque PDF: Gamma MLE with confidence interval, standardized Gamma density, stationary points."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate, stats

from shear_cell.analysis.torque_pdf import (
    gamma_mle,
    standardized_gamma_density,
    torque_pdf,
    values_at_stationary_velocity,
)
from shear_cell.errors import AnalysisError


def test_gamma_shape_recovered_within_ci() -> None:
    rng = np.random.default_rng(11)
    x = rng.gamma(10.0, 0.01, 20000)
    fit = gamma_mle(x)
    assert fit.shape_ci[0] < 10.0 < fit.shape_ci[1]
    assert fit.shape == pytest.approx(10.0, rel=0.03)
    assert fit.scale * fit.shape == pytest.approx(x.mean(), rel=1e-12)
    r_ref, _, _ = stats.gamma.fit(x, floc=0)
    assert fit.shape == pytest.approx(r_ref, rel=1e-4)


def test_gamma_ci_coverage() -> None:
    """The 90% interval covers the true shape in about 90% of replicates."""
    rng = np.random.default_rng(12)
    hits = [(lambda f: f.shape_ci[0] < 8.0 < f.shape_ci[1])(gamma_mle(rng.gamma(8.0, 1.0, 400), confidence=0.9))
            for _ in range(400)]
    assert np.mean(hits) == pytest.approx(0.9, abs=0.045)


def test_gamma_rejects_nonpositive() -> None:
    with pytest.raises(AnalysisError, match="<= 0"):
        gamma_mle([1.0, 2.0, -1.0])


@pytest.mark.parametrize("r", [2.0, 10.0, 50.0])
def test_standardized_gamma_density_moments(r: float) -> None:
    lo = -np.sqrt(r)
    m0 = integrate.quad(lambda z: standardized_gamma_density(np.array([z]), r)[0], lo, 40, limit=200)[0]
    m1 = integrate.quad(lambda z: z * standardized_gamma_density(np.array([z]), r)[0], lo, 40, limit=200)[0]
    m2 = integrate.quad(lambda z: z * z * standardized_gamma_density(np.array([z]), r)[0], lo, 40, limit=200)[0]
    assert (m0, m1, m2) == pytest.approx((1.0, 0.0, 1.0), abs=1e-7)
    z = np.linspace(lo + 0.1, 5, 7)
    ref = stats.gamma.pdf(r + np.sqrt(r) * z, r) * np.sqrt(r)
    np.testing.assert_allclose(standardized_gamma_density(z, r), ref, rtol=1e-10)
    assert standardized_gamma_density(np.array([lo - 1.0]), r)[0] == 0.0


def test_torque_pdf_summary() -> None:
    rng = np.random.default_rng(13)
    x = rng.gamma(5.0, 0.02, 5000)
    p = torque_pdf(x, bins=40)
    assert np.sum(p.density * np.diff(p.edges)) == pytest.approx(1.0)
    assert p.mean == pytest.approx(x.mean()) and p.std == pytest.approx(x.std())
    assert p.skewness == pytest.approx(2 / np.sqrt(5.0), abs=0.15)


def test_values_at_stationary_velocity() -> None:
    t = np.linspace(0, 10, 10001)
    acc = np.cos(t)                      # zeros at pi/2 + k pi
    moving = t < 7.0
    tc, tau_c = values_at_stationary_velocity(t, acc, moving, 2 * t)
    np.testing.assert_allclose(tc, [np.pi / 2, 3 * np.pi / 2], atol=1e-6)
    np.testing.assert_allclose(tau_c, 2 * tc, atol=1e-12)


def test_gamma_shape_with_a_few_nonpositive_samples_is_fitted_on_the_rest_and_counted() -> None:
    """A few samples <= 0 (estimator noise at a near-zero torque) are excluded and counted, not a silent null;
    many of them reject the Gamma model (location 0)."""
    from shear_cell.analysis.stages.torque import moments_with_uncertainty
    from shear_cell.analysis.uncertainty import plan_blocks

    rng = np.random.default_rng(14)
    x = rng.gamma(10.0, 0.01, 100_000)
    phi = np.arange(x.size) * 1e-3
    plan = plan_blocks(0.0, phi[-1], 0.001, replicates=50, seed=1)
    few = x.copy()
    few[:5] = -0.001
    m = moments_with_uncertainty(few, phi, plan)
    assert m.gamma_excluded == 5 and m.gamma_shape.resolved
    assert m.gamma_shape.value == pytest.approx(gamma_mle(x[5:]).shape, rel=1e-12)
    assert m.gamma_shape.ci[0] < 10.0 < m.gamma_shape.ci[1]
    assert m.pdf is not None and m.pdf.gamma is not None            # the figure keeps its Gamma overlay
    many = x - 0.05                                                # ~10 % below 0: not a location-0 Gamma
    r = moments_with_uncertainty(many, phi, plan)
    assert r.gamma_shape.validity.code == "model_rejected" and r.gamma_excluded > 1000
    assert r.mean.resolved                                         # the moments stay reported
