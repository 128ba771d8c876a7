"""Kotz r(M) vs brute-force sums over the correlation matrix; Z_M statistics."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from shear_cell.analysis.sum_variable import block_means, kotz_shape, sum_variable
from shear_cell.errors import ParameterError


@pytest.mark.parametrize("rho", [0.0, 0.3, 0.9, 0.999])
@pytest.mark.parametrize("M", [1, 2, 16, 256])
def test_kotz_equals_mean_variance_matching(rho: float, M: int) -> None:
    """r(M) is the Gamma shape mean^2/var of Z_M for Gamma(r1) values with corr rho^|i-j|."""
    r1, theta = 7.0, 0.013
    i = np.arange(M)
    corr = rho ** np.abs(i[:, None] - i[None, :])
    mean_z = r1 * theta                              # E[Z_M]
    var_z = r1 * theta**2 * corr.sum() / M**2        # Var[Z_M] = sum_ij cov / M^2
    assert kotz_shape(r1, rho, M) == pytest.approx(mean_z**2 / var_z, rel=1e-10)


def test_kotz_limits() -> None:
    assert kotz_shape(3.0, 0.0, 50) == pytest.approx(150.0)          # independent: shapes add
    assert kotz_shape(3.0, 1 - 1e-9, 50) == pytest.approx(3.0, rel=1e-5)   # fully correlated
    with pytest.raises(ParameterError, match=r"sum_variable\.rho"):
        kotz_shape(3.0, 1.0, 4)


def test_kotz_matches_only_two_moments() -> None:
    """Third cumulant of Z_M for a correlated Gamma-marginal process differs from the Kotz Gamma's.

    Process: x_i = sum of squares of 2 r1 AR(1) Gaussians (chi-square, a Gamma(r1, 2) marginal).
    Its correlation is rho_g^(2|i-j|); the triple sum of its third cumulants differs from the
    value 2 r(M) theta_M^3 that the matched Gamma implies.
    """
    r1, rho_g, M = 2, 0.9, 16
    rho = rho_g**2
    i = np.arange(M)
    cg = rho_g ** np.abs(i[:, None] - i[None, :])
    # For chi-square from 2 r1 independent Gaussian channels: cov = 2 (2 r1) cg^2 / 2 ... per channel:
    # kappa2(i,j) = 2 cg_ij^2, kappa3(i,j,k) = 8 cg_ij cg_jk cg_ki (per channel), times 2 r1 channels.
    n_ch = 2 * r1
    k2 = n_ch * 2 * cg**2
    k3 = n_ch * 8 * np.einsum("ij,jk,ki->", cg, cg, cg)
    mean = n_ch * M
    var = k2.sum()
    np.testing.assert_allclose(k2 / k2[0, 0], rho ** np.abs(i[:, None] - i[None, :]))
    r_M = kotz_shape(r1, rho, M)
    assert mean**2 / var == pytest.approx(r_M, rel=1e-10)
    theta_M = var / mean
    k3_gamma = 2 * r_M * theta_M**3
    assert abs(k3 / k3_gamma - 1) > 0.05


def test_block_means() -> None:
    x = np.arange(10.0)
    np.testing.assert_allclose(block_means(x, 4, overlapping=False), [1.5, 5.5])
    np.testing.assert_allclose(block_means(x, 4, overlapping=True), np.arange(7) + 1.5)


def test_sum_variable_on_correlated_gamma_series() -> None:
    rng = np.random.default_rng(8)
    rho_g = np.exp(-1e-3 / 0.2)          # chi-square from AR(1) channels: corr rho_g^2
    n, ch = 400_000, 20                  # r1 = 10
    e = rng.standard_normal((ch, n)) * np.sqrt(1 - rho_g**2)
    g = lfilter([1.0], [1.0, -rho_g], e, axis=1)
    x = (g**2).sum(axis=0) * 0.01
    phi_c = 0.1                          # correlation rho_g^(2k) = exp(-k dphi / 0.1)
    sv = sum_variable(x, step=1e-3, phi_c=phi_c, M=(1, 16, 256))
    assert sv.rho == pytest.approx(np.exp(-1e-3 / phi_c))
    np.testing.assert_allclose(sv.measured_r, sv.kotz_r, rtol=0.1)
    assert sv.ks_to_M1[0] == 0.0 and np.all(sv.ks_to_M1[1:] > 0)
    for m, e, d in zip(sv.M, sv.pdf_edges, sv.pdf_density, strict=True):
        # densities of the standardized Z_M: unit mass, mean 0 and variance 1 to the bins' resolution
        w = np.diff(e)
        mid = 0.5 * (e[1:] + e[:-1])
        assert np.sum(d * w) == pytest.approx(1.0)
        assert abs(np.sum(mid * d * w)) < 0.02 and np.sum(mid**2 * d * w) == pytest.approx(1.0, abs=0.05)
        z = block_means(x, int(m), overlapping=True)
        np.testing.assert_allclose(d, np.histogram((z - z.mean()) / z.std(), bins=len(d), density=True)[0])
