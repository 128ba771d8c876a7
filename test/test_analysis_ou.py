"""An OU series in angle (exact AR(1) update) -> phi_c, D, a; streaming autocovariance."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from shear_cell.analysis.autocorrelation import StreamingAutocovariance, autocorrelation, fit_exponential_decay
from shear_cell.analysis.spectrum import angle_spectrum, fit_ou_spectrum, ou_spectrum

D, A, H = 4e-4, 2.0, 1e-3


def _ou(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    rho = np.exp(-A * H)
    e = rng.standard_normal(n) * np.sqrt(D / A * (1 - rho**2))
    e[0] = rng.standard_normal() * np.sqrt(D / A)
    return lfilter([1.0], [1.0, -rho], e)


@pytest.fixture(scope="module")
def ou() -> np.ndarray:
    return _ou(3_000_000, 21)   # 3000 rad = 6000 correlation angles


def test_phi_c_from_autocorrelation(ou: np.ndarray) -> None:
    c = autocorrelation(ou, max_lag=2000)
    fit = fit_exponential_decay(np.arange(2001) * H, c)
    assert fit.phi_c == pytest.approx(1 / A, rel=0.03)
    assert fit.amplitude == pytest.approx(1.0, abs=0.03)


def test_d_and_a_from_spectrum(ou: np.ndarray) -> None:
    spec = angle_spectrum(ou, step=H, nperseg=1 << 15)
    # the Welch estimate follows the convention S(k) = 2D/(a^2+k^2), var = D/a
    low = spec.S[0] * spec.k[0]          # the band 0 <= k < k[0] (k = 0 is not returned)
    assert (np.trapezoid(spec.S, spec.k) + low) / np.pi == pytest.approx(np.var(ou), rel=0.03)
    fit = fit_ou_spectrum(spec, k_max=200.0)
    assert pytest.approx(D, rel=0.03) == fit.D
    assert fit.a == pytest.approx(A, rel=0.03)
    assert ou_spectrum(np.array([0.0]), fit.D, fit.a)[0] == pytest.approx(2 * fit.D / fit.a**2)


@pytest.mark.parametrize("chunk", [1, 97, 5000])
def test_streaming_autocovariance_equals_batch(chunk: int) -> None:
    x = _ou(6000, 3) + 0.3
    ref = autocorrelation(x, max_lag=400)
    s = StreamingAutocovariance(400)
    for i in range(0, x.size, chunk):
        s.push(x[i:i + chunk])
    np.testing.assert_allclose(s.correlation(), ref, atol=1e-10)


def test_long_series_correlated_in_blocks_equals_the_direct_sums(monkeypatch: pytest.MonkeyPatch) -> None:
    # a series of several blocks (and a ragged last one), against the O(n L) lag sums written out
    import shear_cell.analysis.autocorrelation as ac

    monkeypatch.setattr(ac, "AUTOCORR_BLOCK", 4096)
    x = _ou(3 * 4096 + 517, 8) + 0.1
    L = 700
    d = x - x.mean()
    direct = np.array([np.dot(d[: d.size - k], d[k:]) / (d.size - k) for k in range(L + 1)])
    np.testing.assert_allclose(ac.autocorrelation(x, max_lag=L), direct / direct[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ac.autocovariance(x, max_lag=L), direct, rtol=0, atol=1e-12 * direct[0])
    short = x[:4000]  # one FFT over the whole series (below the block length)
    ds = short - short.mean()
    np.testing.assert_allclose(ac.autocovariance(short, max_lag=50),
                               [np.dot(ds[: ds.size - k], ds[k:]) / (ds.size - k) for k in range(51)],
                               rtol=0, atol=1e-12 * np.var(short))
    with pytest.raises(ac.AnalysisError, match="constant"):
        ac.autocorrelation(np.full(3 * 4096, 0.25), max_lag=10)


def test_unresolved_corner_is_reported_not_guessed() -> None:
    """A record much shorter than 1/a: no flat part, a is NaN, D still from 2D/k^2."""
    rng = np.random.default_rng(5)
    a_small, h, n = 0.01, 1e-3, 20000          # 20 rad of record, correlation angle 100 rad
    rho = np.exp(-a_small * h)
    e = rng.standard_normal(n) * np.sqrt(D / a_small * (1 - rho**2))
    x = lfilter([1.0], [1.0, -rho], e)
    fit = fit_ou_spectrum(angle_spectrum(x, step=h, nperseg=1 << 12), k_max=300.0)
    assert not fit.resolved and np.isnan(fit.a)
    assert pytest.approx(D, rel=0.15) == fit.D
