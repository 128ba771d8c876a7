"""Quenched landscape tau_s(phi): statistics, quenching, step-size independence."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from shear_cell.errors import ParameterError, SimulationError
from shear_cell.plate.landscape import RING, Landscape
from shear_cell.scenes.spec import LandscapeSpec


def _acf(x: np.ndarray, lags: np.ndarray) -> np.ndarray:
    x = x - x.mean()
    return np.array([np.mean(x[: x.size - k] * x[k:]) for k in lags]) / np.var(x)


def test_ou_variance_and_correlation():
    D, a = 2e-3, 2.0
    ls = Landscape(LandscapeSpec(law="ou", D=D, a=a), seed=11)
    step = 0.01 / a
    x = ls(np.arange(0.0, 2500.0 / a, step))
    # 2500 correlation angles: std of the variance estimate ~ sqrt(2/1250) ~ 4 %
    assert abs(np.var(x) / (D / a) - 1.0) < 0.12
    lags = np.array([10, 50, 100, 200])
    np.testing.assert_allclose(_acf(x, lags), np.exp(-a * lags * step), atol=0.06)


def test_ou_spectrum_at_small_scales():
    # exact refinement: increments over tiny angles have variance 2 D dphi
    # (a linear-interpolated grid would give (dphi/h)^2 times less)
    D, a = 1e-3, 1.0
    ls = Landscape(LandscapeSpec(law="ou", D=D, a=a), seed=5)
    for dphi in (1e-4, 1e-7, 1e-10):
        phi = np.arange(4000) * 0.00731 + 1.0
        pairs = np.empty(2 * phi.size)
        pairs[0::2] = phi
        pairs[1::2] = phi + dphi
        x = ls(pairs)
        inc = x[1::2] - x[0::2]
        assert abs(np.var(inc) / (2 * D * dphi) - 1.0) < 0.1


def test_gamma_marginal_and_correlation():
    D, a, r = 1e-3, 10.0, 3.0
    ls = Landscape(LandscapeSpec(law="gamma", D=D, a=a, shape=r), seed=2)
    # 30000 nearly independent samples: spacing 3 correlation angles
    xs = ls(np.arange(0.0, 9000.0, 3.0 / a))
    theta = np.sqrt(D / (a * r))
    z = xs / theta + r  # should be Gamma(r, 1)
    assert abs(np.mean(xs)) < 4 * np.sqrt(D / a / xs.size)
    assert abs(np.var(xs) / (D / a) - 1) < 0.05
    assert stats.kstest(z, stats.gamma(r).cdf).pvalue > 0.01
    assert abs(stats.skew(xs) / (2 / np.sqrt(r)) - 1) < 0.1
    shape, _, _ = stats.gamma.fit(xs, method="MM")
    assert abs(shape / r - 1) < 0.15
    step = 0.01 / a
    x = ls(np.arange(9000.0, 9000.0 + 1500.0 / a, step))
    lags = np.array([20, 50, 100])
    np.testing.assert_allclose(_acf(x, lags), np.exp(-a * lags * step), atol=0.07)


@pytest.mark.parametrize("law", ["ou", "gamma"])
def test_value_independent_of_step_sequence(law):
    spec = LandscapeSpec(law=law, D=1e-3, a=1.0, shape=2.0)
    rng = np.random.default_rng(0)
    targets = np.sort(rng.uniform(0.0, 30.0, 500))
    a = Landscape(spec, seed=9)
    b = Landscape(spec, seed=9)
    c = Landscape(spec, seed=9)
    va = a(targets)  # direct
    # b: fine steps with the targets interleaved (like an integrator with dt -> 0)
    fine = np.sort(np.concatenate([targets, np.arange(0.0, 30.0, 3.7e-4)]))
    vb_all = b(fine)
    vb = vb_all[np.searchsorted(fine, targets)]
    # c: coarse forward pass first, then the targets in reverse order
    c(np.arange(0.0, 31.0, 0.25))
    vc = c(targets[::-1])[::-1]
    assert np.array_equal(va, vb) and np.array_equal(va, vc)


def test_seed_and_none():
    spec = LandscapeSpec(law="ou", D=1e-3, a=1.0)
    phi = np.linspace(0.0, 5.0, 100)
    assert np.array_equal(Landscape(spec, 1)(phi), Landscape(spec, 1)(phi))
    assert not np.array_equal(Landscape(spec, 1)(phi), Landscape(spec, 2)(phi))
    none = Landscape(LandscapeSpec(law="none"), 1)
    assert np.all(none(phi) == 0.0) and none.state.base.size == 0
    zero_d = Landscape(LandscapeSpec(law="ou", D=0.0), 1)
    assert np.all(zero_d(phi) == 0.0) and zero_d.state.base.size == 0


def test_memory_bounded_and_window():
    ls = Landscape(LandscapeSpec(law="ou", D=1e-3, a=10.0), seed=1)
    size = ls.state.base.size
    far = 1e-3 * RING * 5  # five ring lengths of base cells (h0 = 1e-3 rad)
    ls(np.linspace(0.0, far, 20000))
    assert ls.state.base.size == size == RING
    with pytest.raises(SimulationError):
        ls(np.array([0.0]))


def test_parameter_errors():
    with pytest.raises(ParameterError, match=r"landscape\.shape"):
        Landscape(LandscapeSpec(law="gamma", D=1e-3, a=1.0, shape=2.3), 0)
    with pytest.raises(ParameterError, match=r"landscape\.a"):
        Landscape(LandscapeSpec(law="ou", D=1e-3, a=0.0), 0)
    with pytest.raises(ParameterError, match=r"landscape\.D"):
        Landscape(LandscapeSpec(law="ou", D=-1.0, a=1.0), 0)


def test_hash_normals_are_standard_normal():
    from scipy.special import ndtri

    from shear_cell.plate.landscape import _ndtri, hash_normal

    p = np.concatenate([np.linspace(1e-9, 1 - 1e-9, 20001), np.logspace(-300, -2, 300)])
    approx = np.array([_ndtri(x) for x in p])
    assert np.max(np.abs(approx - ndtri(p)) / np.maximum(np.abs(ndtri(p)), 1e-3)) < 1.2e-9
    z = np.array([hash_normal(np.uint64(3), 0, 5, i, 7) for i in range(20000)])
    assert stats.kstest(z, "norm").pvalue > 0.01


def test_gamma_spectrum_at_small_scales():
    # the gamma law is refined exactly too: Y = |X|^2 of an n-dimensional OU vector (rate a/2, unit
    # variance) has increments 2 X.dX, variance 4 |X|^2 a dphi, so tau_s increments have variance
    # (D/a)/(2n) * 4 n a dphi = 2 D dphi, as for the OU law, at every resolution
    D, a = 1e-3, 1.0
    for shape in (0.5, 10.0):
        ls = Landscape(LandscapeSpec(law="gamma", D=D, a=a, shape=shape), seed=6)
        for dphi in (1e-4, 1e-7, 1e-10):
            phi = np.arange(4000) * 0.00731 + 1.0
            pairs = np.empty(2 * phi.size)
            pairs[0::2] = phi
            pairs[1::2] = phi + dphi
            x = ls(pairs)
            inc = x[1::2] - x[0::2]
            assert abs(np.var(inc) / (2 * D * dphi) - 1.0) < 0.15, (shape, dphi)


def test_scalar_query_and_seed_range():
    ls = Landscape(LandscapeSpec(law="ou", D=1e-3, a=1.0), seed=2**63 - 1)
    assert ls(0.25).shape == () and float(ls(0.25)) == float(ls([0.25])[0])
    with pytest.raises(ParameterError, match="seed"):
        Landscape(LandscapeSpec(law="ou", D=1e-3, a=1.0), seed=2**63)
