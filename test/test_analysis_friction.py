"""Friction law fitted to velocity-binned means of synthetic tau_d(v) + noise."""
from __future__ import annotations

import numpy as np
import pytest

from shear_cell.analysis.friction_fit import BinnedMeans, fit_friction, log_friction, velocity_bins
from shear_cell.errors import AnalysisError

TAU0, GAMMA, OMEGA0 = 0.2, 0.5, 0.01


def test_log_friction_landmarks() -> None:
    v = np.array([0.0, OMEGA0, 2.5129 * OMEGA0])
    tau = log_friction(v, TAU0, GAMMA, OMEGA0)
    assert tau[0] == TAU0
    assert tau[1] == pytest.approx(TAU0 - (2 * np.log(2) - 1) * GAMMA * OMEGA0)
    assert tau[2] == pytest.approx(TAU0, abs=1e-4 * GAMMA * OMEGA0)


def test_fit_recovers_parameters_with_honest_errors() -> None:
    rng = np.random.default_rng(31)
    v = rng.uniform(0.0005, 0.04, 200_000)
    tau = log_friction(v, TAU0, GAMMA, OMEGA0) + 0.002 * rng.standard_normal(v.size)
    bins = velocity_bins(v, tau, edges=np.geomspace(5e-4, 0.04, 41), min_count=50)
    fit = fit_friction(bins)
    for name, true in (("tau0", TAU0), ("gamma", GAMMA), ("omega0", OMEGA0)):
        est, err = getattr(fit, name), getattr(fit, f"{name}_err")
        assert abs(est - true) < 4 * err, name
        assert est == pytest.approx(true, rel=0.02), name
    np.testing.assert_allclose(fit.tau_d(np.array([-1.0, 0.0])), [fit.tau0, fit.tau0])   # v < 0 clipped


def test_groups_set_the_standard_error() -> None:
    """Samples of one event share an offset: the error counts events, not samples."""
    b = BinnedMeans(np.array([0.0, 1.0, 2.0]))
    v = np.full(100, 0.5)
    tau = np.repeat([1.0, 3.0], 50)
    b.push(v[:30], tau[:30], np.zeros(30, dtype=int))
    b.push(v[30:], tau[30:], np.repeat([0, 1], [20, 50]))
    r = b.result()
    assert r.count.tolist() == [100] and r.groups.tolist() == [2]
    assert r.tau_sem[0] == pytest.approx(1.0 / np.sqrt(2))
    r2 = velocity_bins(v, tau, edges=np.array([0.0, 1.0]), min_count=1)
    assert r2.tau_sem[0] == pytest.approx(1.0 / np.sqrt(99))


def test_too_few_bins() -> None:
    bins = velocity_bins(np.array([0.1, 0.2]), np.array([1.0, 1.0]), edges=np.array([0.0, 1.0]), min_count=1)
    with pytest.raises(AnalysisError, match="velocity bins"):
        fit_friction(bins)


def test_omega0_unresolved_when_slips_stay_below_it() -> None:
    rng = np.random.default_rng(32)
    v = rng.uniform(0.0005, 0.003, 50_000)              # all far below omega0 = 0.1
    tau = log_friction(v, TAU0, GAMMA, 0.1) + 1e-4 * rng.standard_normal(v.size)
    fit = fit_friction(velocity_bins(v, tau, edges=np.geomspace(5e-4, 3e-3, 21), min_count=50))
    assert not fit.omega0_resolved
    assert fit.tau0 == pytest.approx(TAU0, rel=0.01)
