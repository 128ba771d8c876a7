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


# --- joint likelihood (friction_fit.fit_friction_likelihood) -----------------------------------------

def _ou(n: int, h: float, D: float, a: float, rng: np.random.Generator) -> np.ndarray:
    rho = np.exp(-a * h)
    s = np.empty(n)
    s[0] = np.sqrt(D / a) * rng.standard_normal()
    w = np.sqrt(D / a * (1 - rho * rho)) * rng.standard_normal(n)
    for i in range(1, n):
        s[i] = rho * s[i - 1] + w[i]
    return s


def test_likelihood_equals_dense_gaussian_density() -> None:
    """Kalman likelihood (inertia 0: no Jacobian) = multivariate normal density of the observed points."""
    from scipy.stats import multivariate_normal

    from shear_cell.analysis.friction_fit import likelihood_nll

    rng = np.random.default_rng(41)
    n, h, D, a, R = 80, 0.05, 4e-4, 2.0, 1e-5
    v = np.abs(0.02 * np.sin(np.arange(n) / 7.0)) + rng.uniform(0, 0.002, n)
    thr = 0.006
    tau = log_friction(v, TAU0, GAMMA, OMEGA0) + _ou(n, h, D, a, rng) + np.sqrt(R) * rng.standard_normal(n)
    obs = np.zeros(n, dtype=bool)
    obs[1:] = v[:-1] > thr                       # selection by the previous point's velocity
    assert 10 < obs.sum() < n - 10
    idx = np.flatnonzero(obs)
    cov = D / a * np.exp(-a * h * np.abs(idx[:, None] - idx[None, :])) + R * np.eye(idx.size)
    expected = -multivariate_normal(log_friction(v[idx], TAU0, GAMMA, OMEGA0), cov).logpdf(tau[idx])
    got = likelihood_nll(tau, v, step=h, inertia=0.0, velocity_threshold=thr, tau0=TAU0, gamma=GAMMA,
                         omega0=OMEGA0, D=D, a=a, R=R)
    assert got == pytest.approx(expected, rel=1e-10)


def test_likelihood_jacobian_term() -> None:
    """With inertia the likelihood adds -sum log(1 + gamma g'(v_prev) h / (2 I v_prev)) over observed points."""
    from shear_cell.analysis.friction_fit import likelihood_nll

    rng = np.random.default_rng(42)
    n, h, inertia, thr = 200, 2e-4, 0.05, 3e-3
    v = rng.uniform(0.0, 0.03, n)
    tau = log_friction(v, TAU0, GAMMA, OMEGA0) + 1e-3 * rng.standard_normal(n)
    kw = {"step": h, "velocity_threshold": thr, "tau0": TAU0, "gamma": GAMMA, "omega0": OMEGA0, "D": 4e-4, "a": 2.0,
          "R": 1e-8}
    vp = v[:-1][v[:-1] > thr]
    jac = np.sum(np.log1p(GAMMA * (vp - OMEGA0) / (vp + OMEGA0) * h / (2 * inertia * vp)))
    with_j = likelihood_nll(tau, v, inertia=inertia, **kw)
    assert with_j == pytest.approx(likelihood_nll(tau, v, inertia=inertia, jacobian=False, **kw) - jac, rel=1e-12)
    assert likelihood_nll(tau, v, inertia=0.0, **kw) == likelihood_nll(tau, v, inertia=inertia, jacobian=False, **kw)


def test_likelihood_recovers_all_parameters_when_velocity_is_exogenous() -> None:
    """v independent of the landscape (inertia 0): tau0, gamma, omega0, D, a and the noise come back.

    The velocity-binned fit of the same data is unbiased here too (no selection);
    the likelihood must agree with the truth within its own standard errors.
    """
    from shear_cell.analysis.friction_fit import fit_friction_likelihood

    rng = np.random.default_rng(43)
    n, h, D, a, noise = 120_000, 1e-3, 4e-4, 2.0, 2e-4          # 120 rad of travel: a to ~ +-9 %
    cycle = np.concatenate([np.sin(np.linspace(0, np.pi, 40)) * 0.035, np.zeros(5)])
    v = np.resize(cycle, n) * rng.uniform(0.7, 1.1, n // cycle.size + 1).repeat(cycle.size)[:n]
    tau = log_friction(v, TAU0, GAMMA, OMEGA0) + _ou(n, h, D, a, rng) + noise * rng.standard_normal(n)
    fit = fit_friction_likelihood(tau, v, step=h, inertia=0.0, velocity_threshold=1e-3)
    truth = {"tau0": TAU0, "gamma": GAMMA, "omega0": OMEGA0, "D": D, "a": a, "noise_std": noise}
    for name, true in truth.items():
        est, err = getattr(fit, name), fit.errors[name]
        assert np.isfinite(err) and err > 0, name
        assert abs(est - true) < 4 * err, (name, est, err)
    assert fit.gamma == pytest.approx(GAMMA, rel=0.05)
    assert fit.omega0 == pytest.approx(OMEGA0, rel=0.1)
    assert fit.angle_span == pytest.approx((n - 1) * h)


def test_likelihood_rejects_too_few_points_and_bad_input() -> None:
    from shear_cell.analysis.friction_fit import fit_friction_likelihood
    from shear_cell.errors import ParameterError

    v = np.full(100, 0.02)
    with pytest.raises(AnalysisError, match="observed grid points"):
        fit_friction_likelihood(np.zeros(100), v, step=1e-3, inertia=0.0, velocity_threshold=1e-3)
    with pytest.raises(ParameterError, match="grid_step"):
        fit_friction_likelihood(np.zeros(300), np.full(300, 0.02), step=0.0, inertia=0.0, velocity_threshold=0.0)
