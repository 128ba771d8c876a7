"""Rolling histogram and moments: equal to batch computations over the same window."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from shear_cell.errors import ParameterError
from shear_cell.statistics import RollingHistogram, RollingMoments, gamma_shape_from_log_ratio


@pytest.mark.parametrize("chunk", [1, 17, 1000, 5000])
def test_rolling_histogram_equals_batch(chunk: int) -> None:
    rng = np.random.default_rng(2)
    x = rng.gamma(10.0, 0.01, 7000)
    edges = np.linspace(0.03, 0.2, 41)
    h = RollingHistogram(edges, window=1500)
    for i in range(0, x.size, chunk):
        h.push(x[i:i + chunk])
        end = min(i + chunk, x.size)
        last = x[max(0, end - 1500): end]
        if i % (7 * chunk) == 0 or i + chunk >= x.size:
            ref, _ = np.histogram(last, edges, density=True)
            np.testing.assert_allclose(h.density(), ref, rtol=1e-12)
            assert np.sum(h.density() * np.diff(edges)) == pytest.approx(1.0, rel=1e-12)
            assert h.count == last.size
            assert h.outside == np.count_nonzero((last < edges[0]) | (last > edges[-1]))


def test_histogram_last_edge_inclusive_like_numpy() -> None:
    h = RollingHistogram([0.0, 1.0, 2.0], window=3)
    h.push([2.0, 0.0, 5.0])
    np.testing.assert_array_equal(h.counts, [1, 1])
    assert h.outside == 1


@pytest.mark.parametrize("chunk", [1, 250, 4000])
def test_rolling_moments_equal_batch(chunk: int) -> None:
    rng = np.random.default_rng(4)
    x = 1000.0 + rng.gamma(8.0, 0.02, 9000)    # large offset: tests the shifted sums
    m = RollingMoments(window=2000)
    for i in range(0, x.size, chunk):
        m.push(x[i:i + chunk])
    last = x[-2000:]
    assert m.count == 2000
    assert m.mean == pytest.approx(last.mean(), rel=1e-13)
    assert m.std == pytest.approx(last.std(), rel=1e-8)
    assert m.skewness == pytest.approx(stats.skew(last), rel=1e-5)


def test_gamma_shape_mle_matches_scipy() -> None:
    rng = np.random.default_rng(5)
    x = rng.gamma(10.0, 0.01, 3000)
    m = RollingMoments(window=3000)
    m.push(x)
    r_ref, _, _ = stats.gamma.fit(x, floc=0)
    assert m.gamma_shape == pytest.approx(r_ref, rel=1e-4)
    for r in (0.3, 1.0, 10.0, 300.0):
        from scipy.special import digamma
        s = np.log(r) - digamma(r)
        assert gamma_shape_from_log_ratio(s) == pytest.approx(r, rel=1e-10)


def test_bad_window_and_edges() -> None:
    with pytest.raises(ParameterError, match=r"statistics\.window"):
        RollingMoments(0)
    with pytest.raises(ParameterError, match=r"statistics\.edges"):
        RollingHistogram([1.0, 0.0], 10)
