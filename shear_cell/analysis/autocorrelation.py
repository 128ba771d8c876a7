"""Autocorrelation of a series on a uniform angle grid and its exponential fit."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import curve_fit

from shear_cell.errors import AnalysisError, ParameterError

__all__ = ["AUTOCORR_BLOCK", "AutocorrelationFit", "StreamingAutocovariance", "autocorrelation", "autocovariance",
           "fit_exponential_decay"]


#: series longer than this many samples are correlated block by block (:class:`StreamingAutocovariance`):
#: the FFT's working arrays stay O(block + max_lag) instead of O(4 x the series)
AUTOCORR_BLOCK = 1 << 16


def autocovariance(x: np.ndarray, *, max_lag: int) -> np.ndarray:
    """Unbiased autocovariance <dx_i dx_{i+k}> (divided by n - k), k = 0..max_lag (FFT), in x's units squared.

    ``x`` is on a uniform grid (e.g. the 1 mrad angle grid); lags are in
    grid steps. A series longer than ``AUTOCORR_BLOCK`` is correlated in
    blocks of that length (the same sums, to rounding; the working arrays
    are O(block + max_lag), independent of the series' length).
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or x.size < 3:
        raise AnalysisError(f"autocorrelation: need a 1-D series of >= 3 samples, got shape {x.shape}")
    if max_lag < 1 or max_lag >= x.size:
        raise ParameterError("autocorrelation.max_lag", max_lag, f"an integer in [1, {x.size - 1}]")
    d = x - x.mean()
    if d.size > AUTOCORR_BLOCK:
        acc = StreamingAutocovariance(max_lag)
        for lo in range(0, d.size, AUTOCORR_BLOCK):
            acc.push(d[lo:lo + AUTOCORR_BLOCK])
        return acc.covariance()
    nfft = 1 << int(np.ceil(np.log2(2 * x.size)))
    f = np.fft.rfft(d, nfft)
    c: np.ndarray = np.fft.irfft(f * np.conj(f), nfft)[: max_lag + 1]
    c /= (x.size - np.arange(max_lag + 1))
    return c


def autocorrelation(x: np.ndarray, *, max_lag: int) -> np.ndarray:
    """Normalized autocorrelation C(k) = <dx_i dx_{i+k}> / <dx^2>, k = 0..max_lag (:func:`autocovariance`).

    Raises
    ------
    AnalysisError
        Too short or a constant series.
    """
    c = autocovariance(x, max_lag=max_lag)
    if c[0] <= 0:
        raise AnalysisError("autocorrelation: the series is constant")
    out: np.ndarray = c / c[0]
    return out


class StreamingAutocovariance:
    """Lag sums sum_i x_i x_{i+k} for k = 0..max_lag, accumulated chunk by chunk.

    Memory O(max_lag); work O((chunk + max_lag) log) per chunk (FFT).
    :meth:`correlation` returns the same normalized C(k) as :func:`autocorrelation`.
    """

    def __init__(self, max_lag: int) -> None:
        if max_lag < 1:
            raise ParameterError("autocorrelation.max_lag", max_lag, "an integer >= 1")
        self.max_lag = int(max_lag)
        self._tail = np.empty(0)
        self._head = np.empty(0)
        self._lag = np.zeros(self.max_lag + 1)
        self._sum = 0.0
        self.n = 0

    def push(self, x: np.ndarray) -> None:
        """Add the next samples of the series."""
        x = np.asarray(x, dtype=float)
        if x.size == 0:
            return
        L = self.max_lag
        y = np.concatenate([self._tail, x])
        m = self._tail.size
        nfft = 1 << int(np.ceil(np.log2(y.size + L + 1)))
        # sum_j x_j * y_{m + j - k}, for j over the new samples: pairs whose later element is new.
        fy = np.fft.rfft(y, nfft)
        fx = np.fft.rfft(x, nfft)
        cc = np.fft.irfft(fx * np.conj(fy), nfft)   # cc[s] = sum_j x_j y_{j - s}
        k = np.arange(L + 1)
        s = (k - m) % nfft                          # x_j y_{j + m - k} -> shift s = k - m
        self._lag += cc[s]
        if self._head.size < L:
            self._head = np.concatenate([self._head, x[: L - self._head.size]])
        self._tail = y[-L:]
        self._sum += float(x.sum())
        self.n += x.size

    def correlation(self) -> np.ndarray:
        """Normalized autocorrelation (k = 0..max_lag, limited to n - 1).

        Raises
        ------
        AnalysisError
            Fewer than 2 samples, or a constant series.
        """
        cov = self.covariance()
        if cov[0] <= 0:
            raise AnalysisError("autocorrelation: the series is constant")
        out: np.ndarray = cov / cov[0]
        return out

    def covariance(self) -> np.ndarray:
        """Unbiased autocovariance (divided by n - k; k = 0..max_lag, limited to n - 1).

        Raises
        ------
        AnalysisError
            Fewer than 2 samples.
        """
        n, L = self.n, min(self.max_lag, self.n - 1)
        if L < 1:
            raise AnalysisError("autocorrelation: fewer than 2 samples")
        m = self._sum / n
        k = np.arange(L + 1)
        head_c = np.concatenate([[0.0], np.cumsum(self._head)])[np.minimum(k, self._head.size)]
        tail_rev = self._tail[::-1]
        tail_c = np.concatenate([[0.0], np.cumsum(tail_rev)])[np.minimum(k, tail_rev.size)]
        # sum_{i<n-k} x_i = S - (last k) ; sum_{i>=k} x_i = S - (first k)
        cov: np.ndarray = (self._lag[: L + 1] - m * ((self._sum - tail_c) + (self._sum - head_c))
                           + (n - k) * m * m) / (n - k)
        return cov


@dataclass(frozen=True)
class AutocorrelationFit:
    """Exponential fit C(dphi) ~ A exp(-dphi / phi_c).

    Attributes
    ----------
    lags : ndarray
        Lag angles (rad).
    acf : ndarray
        Normalized autocorrelation at the lags.
    phi_c : float
        Correlation angle (rad).
    phi_c_err : float
        Standard error of phi_c from the fit covariance (rad; it ignores the
        correlation between lags: not an uncertainty of the record).
    amplitude : float
        A (1 for a pure exponential; < 1 with a faster initial decay).
    fit_range : tuple of float
        Lags used (rad).
    bound : bool
        True when the autocorrelation falls below ``min_acf`` within 3 lags:
        no fit, ``phi_c`` is the upper bound lag / ln(1 / min_acf) of an
        exponential that drops that fast.
    """

    lags: np.ndarray
    acf: np.ndarray
    phi_c: float
    phi_c_err: float
    amplitude: float
    fit_range: tuple[float, float]
    bound: bool = False


def fit_exponential_decay(lags: np.ndarray, acf: np.ndarray, *, min_lag: float = 0.0,
                          min_acf: float = 0.2) -> AutocorrelationFit:
    """Fit A exp(-lag / phi_c) to the autocorrelation.

    Parameters
    ----------
    lags : array_like
        Lag angles (rad), increasing from 0.
    acf : array_like
        Normalized autocorrelation.
    min_lag : float, optional
        Smallest lag fitted (rad): skips a faster initial decay.
    min_acf : float, optional
        Fit up to the first lag where the autocorrelation drops below this.
    """
    lags = np.asarray(lags, dtype=float)
    acf = np.asarray(acf, dtype=float)
    if lags.shape != acf.shape or lags.ndim != 1:
        raise ParameterError("lags/acf", (lags.shape, acf.shape), "1-D arrays of equal length")
    if not 0 < min_acf < 1:
        raise ParameterError("autocorrelation.min_acf", min_acf, "a value in (0, 1)")
    below = np.flatnonzero(acf < min_acf)
    end = below[0] if below.size else acf.size
    sel = (lags >= min_lag) & (np.arange(lags.size) < end)
    if np.count_nonzero(sel) < 3:
        raise AnalysisError(f"autocorrelation fit: {np.count_nonzero(sel)} lags in range, need 3 "
                            f"(min_lag={min_lag}, min_acf={min_acf}, series too short or grid too coarse?)")
    x, y = lags[sel], acf[sel]
    slope, icpt = np.polyfit(x, np.log(np.clip(y, 1e-12, None)), 1)
    p0 = (float(np.exp(icpt)), float(-1 / slope) if slope < 0 else float(x[-1]))
    popt, pcov = curve_fit(lambda h, A, pc: A * np.exp(-h / pc), x, y, p0=p0, maxfev=10000)
    return AutocorrelationFit(lags, acf, float(popt[1]), float(np.sqrt(pcov[1, 1])), float(popt[0]),
                              (float(x[0]), float(x[-1])))
