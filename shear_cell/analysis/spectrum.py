"""Power spectrum of the stochastic torque vs angle wavenumber and the OU fit.

Convention (``physics.md``): S(k) = 2D / (a^2 + k^2) is the two-sided
spectrum in angular wavenumber k (rad^-1) with var = (1/2pi) integral S dk
= D/a. From the one-sided Welch density P(f) in cycles per rad,
S(k = 2 pi f) = P(f) / 2.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import get_window, welch
from scipy.special import digamma

from shear_cell.errors import AnalysisError, ParameterError

__all__ = ["Spectrum", "SpectrumFit", "angle_spectrum", "fit_ou_spectrum", "hann_lag_window", "lag_window_spectrum",
           "ou_spectrum"]


def ou_spectrum(k: np.ndarray, D: float, a: float) -> np.ndarray:
    """S(k) = 2D / (a^2 + k^2) (N^2 m^2 rad)."""
    k = np.asarray(k, dtype=float)
    return np.asarray(2 * D / (a * a + k * k))


@dataclass(frozen=True)
class Spectrum:
    """Welch estimate: wavenumbers k (rad^-1), S(k) (N^2 m^2 rad), segments averaged."""

    k: np.ndarray
    S: np.ndarray
    segments: int


def angle_spectrum(x: np.ndarray, *, step: float, nperseg: int = 32768) -> Spectrum:
    """Welch spectrum of a series on a uniform angle grid (two-sided convention above).

    Parameters
    ----------
    x : array_like
        Series on the grid (e.g. tau_s, N m).
    step : float
        Grid step (rad).
    nperseg : int
        Welch segment length (grid points); shortened to the series length.
        The lowest resolved wavenumber is 2 pi / (nperseg step).
    """
    x = np.asarray(x, dtype=float)
    if not step > 0:
        raise ParameterError("spectrum.step", step, "a grid step > 0 (rad)")
    if x.ndim != 1 or x.size < 16:
        raise AnalysisError(f"spectrum: need >= 16 grid values, got {x.size}")
    n = int(min(nperseg, x.size))
    f, P = welch(x, fs=1.0 / step, nperseg=n, detrend="constant", scaling="density")
    nseg = max(1, (x.size - n // 2) // (n - n // 2))
    return Spectrum(2 * np.pi * f[1:], P[1:] / 2, nseg)


@functools.lru_cache(maxsize=4)
def hann_lag_window(n: int) -> np.ndarray:
    """Lag window of Welch's estimate with an n-point Hann segment: W_j = sum_m w_m w_{m+j} / sum_m w_m^2, j < n.

    Read-only and cached by ``n``: the bootstrap's replicate spectra all use the window of the data's.
    """
    w = get_window("hann", n)
    f = np.fft.rfft(w, 2 * n)
    ac = np.fft.irfft(f * np.conj(f), 2 * n)[:n]
    out = np.asarray(ac / ac[0])
    out.flags.writeable = False
    return out


def lag_window_spectrum(c: np.ndarray, *, step: float, n_total: int) -> Spectrum:
    """Spectrum (two-sided convention above) from autocovariances c_0..c_{n-1} with the Hann lag window.

    The expectation of Welch's estimate with n-point Hann segments is
    S(k) = step sum_{|j|<n} W_j c_j cos(k j step) (:func:`hann_lag_window`);
    this is that estimator written on the autocovariance, which the block
    bootstrap resamples. Wavenumbers k_m = 2 pi m / (n step), m = 1..n/2, as
    Welch's. ``segments`` is half the equivalent degrees of freedom
    2 n_total / sum_j W_j^2 (``n_total`` grid values in the record).

    Parameters
    ----------
    c : array_like
        Autocovariance at lags 0..n-1 grid steps (data units squared).
    step : float
        Grid step (rad).
    n_total : int
        Length of the series the autocovariance came from.
    """
    c = np.asarray(c, dtype=float)
    n = c.size
    if n < 16:
        raise AnalysisError(f"spectrum: need >= 16 lags, got {n}")
    if not step > 0:
        raise ParameterError("spectrum.step", step, "a grid step > 0 (rad)")
    W = hann_lag_window(n)
    y = c * W
    sym = np.concatenate([y, [0.0], y[:0:-1]])
    F = np.fft.rfft(sym).real
    m = np.arange(1, n // 2 + 1)
    S = step * F[2 * m]
    nu = 2.0 * n_total / (W[0] ** 2 + 2 * float(np.sum(W[1:] ** 2)))
    return Spectrum(2 * np.pi * m / (n * step), S, max(1, int(nu // 2)))


@dataclass(frozen=True)
class SpectrumFit:
    """Fit of S(k) = 2D/(a^2+k^2): D (N^2 m^2/rad) and a (1/rad) with standard errors.

    ``resolved`` is False when the fitted corner a lies below the lowest
    fitted wavenumber (record too short for the flat part of the spectrum):
    then ``a`` and ``a_err`` are NaN and ``D`` is the high-k asymptote's.
    """

    D: float
    a: float
    D_err: float
    a_err: float
    k_range: tuple[float, float]
    spectrum: Spectrum
    resolved: bool = True


def fit_ou_spectrum(spec: Spectrum, *, k_max: float | None = None, k_min: float = 0.0,
                    start: tuple[float, float] | None = None) -> SpectrumFit:
    """Least squares on log S over wavenumbers in [k_min, k_max].

    Log-spaced wavenumbers weigh each decade alike; the Welch estimate's
    log has constant variance (1/segments), so unweighted log residuals are
    appropriate. Default ``k_max``: a fifth of the Nyquist wavenumber
    (above, grid aliasing and the estimator's smoothing bend the spectrum).
    ``start``: (D, a) to start from (e.g. the data's fit, for bootstrap
    replicates); default from the low-k plateau and its half-height.
    """
    k, S = spec.k, spec.S
    kmax = float(k_max if k_max is not None else k[-1] / 5)
    sel = (k >= k_min) & (k <= kmax) & (S > 0)
    if np.count_nonzero(sel) < 4:
        raise AnalysisError(f"spectrum fit: {np.count_nonzero(sel)} wavenumbers in range, need >= 4")
    kk, ss = k[sel], S[sel]
    # Bin into log-spaced groups (geometric mean of S, mean of k) so decades weigh alike.
    edges = np.geomspace(kk[0], kk[-1] * (1 + 1e-12), min(60, kk.size) + 1)
    idx = np.clip(np.searchsorted(edges, kk, side="right") - 1, 0, edges.size - 2)
    cnt = np.bincount(idx)
    ok = cnt > 0
    kb = np.bincount(idx, kk)[ok] / cnt[ok]
    # Linear mean of S within each group, then its log. A Welch value is about
    # S chi2(2K)/(2K) with K segments, so a group of c values has
    # E[log mean] = log S + digamma(cK) - log(cK): removed here.
    nu = cnt[ok] * max(spec.segments, 1)
    lsb = np.log(np.bincount(idx, ss)[ok] / cnt[ok]) - (digamma(nu) - np.log(nu))
    w = np.sqrt(cnt[ok])

    def resid(p: np.ndarray) -> np.ndarray:
        D, a = np.exp(p)
        r: np.ndarray = w * (np.log(ou_spectrum(kb, D, a)) - lsb)
        return r

    s_low = float(np.exp(lsb[: max(1, lsb.size // 10)].mean()))
    i_half = int(np.argmin(np.abs(np.exp(lsb) - s_low / 2)))
    a0 = float(max(kb[i_half], 1e-6))
    x0 = np.log(start) if start is not None and min(start) > 0 else np.log([s_low * a0 * a0 / 2, a0])
    res = least_squares(resid, x0)
    D, a = np.exp(res.x)
    try:
        J = res.jac
        dof = max(1, kb.size - 2)
        cov = np.linalg.inv(J.T @ J) * (2 * res.cost / dof)
        D_err, a_err = float(D * np.sqrt(max(cov[0, 0], 0.0))), float(a * np.sqrt(max(cov[1, 1], 0.0)))
    except np.linalg.LinAlgError:
        D_err = a_err = float("nan")
    if a < kk[0]:
        # Corner unresolved: keep only the asymptote S ~ 2D/k^2 (fit D with a fixed at 0).
        D = float(np.exp(np.mean(lsb + 2 * np.log(kb) - np.log(2.0))))
        return SpectrumFit(D, float("nan"), float("nan"), float("nan"), (float(kk[0]), float(kk[-1])), spec, False)
    return SpectrumFit(float(D), float(a), D_err, a_err, (float(kk[0]), float(kk[-1])), spec)
