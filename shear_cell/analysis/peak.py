"""Peak of an event-size or duration distribution on logarithmic bins."""
from __future__ import annotations

import numpy as np

from shear_cell.errors import AnalysisError, ParameterError

__all__ = ["log_bandwidth", "log_mode"]


def log_bandwidth(x: np.ndarray) -> float:
    """Scott's kernel bandwidth of ``log x`` (the default of :func:`log_mode`), in units of ln x.

    Raises
    ------
    AnalysisError
        Fewer than 5 positive samples, or all equal.
    """
    lx = _logs(x)
    return float(np.std(lx, ddof=1) * lx.size ** (-1 / 5))


def _logs(x: np.ndarray) -> np.ndarray:
    a = np.asarray(x, dtype=float).ravel()
    a = a[np.isfinite(a) & (a > 0)]
    if a.size < 5:
        raise AnalysisError(f"log-mode: {a.size} positive samples, need >= 5")
    lx = np.asarray(np.log(a), dtype=float)
    if not np.ptp(lx) > 1e-12 * max(1.0, float(np.abs(lx).max())):
        raise AnalysisError("log-mode: all samples are equal")
    return lx


def log_mode(x: np.ndarray, *, grid: int = 2048, weights: np.ndarray | None = None,
             bandwidth: float | None = None) -> float:
    """Mode of the distribution of ``log x``: the peak of a log-binned PDF.

    Slip durations and sizes are plotted on logarithmic bins (as in the
    source study); the peak seen there is the maximum of the density of
    ``log x``, estimated here by a Gaussian kernel density on ``log x``
    (Scott's bandwidth unless ``bandwidth`` is given), evaluated on a
    ``grid``-point lattice by linear binning and FFT convolution. Unlike the
    mode of a Weibull fitted to all events, it is not pulled by the short,
    noise-driven events of the power-law part.

    Parameters
    ----------
    x : array_like
        Positive samples (e.g. durations in s); non-finite and non-positive
        values are ignored.
    grid : int
        Number of lattice points across the range of ``log x``.
    weights : array_like, optional
        Weight of each sample (e.g. bootstrap multiplicities), >= 0.
    bandwidth : float, optional
        Kernel standard deviation in ln x (default :func:`log_bandwidth`).

    Returns
    -------
    float
        The mode, in the units of ``x``.

    Raises
    ------
    AnalysisError
        Fewer than 5 usable samples, or all equal.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> bool(abs(log_mode(rng.lognormal(mean=np.log(0.3), sigma=0.4, size=20000)) / 0.3 - 1) < 0.1)
    True
    """
    a = np.asarray(x, dtype=float).ravel()
    w = np.ones_like(a) if weights is None else np.asarray(weights, dtype=float).ravel()
    if w.shape != a.shape or np.any(w < 0):
        raise ParameterError("log_mode.weights", w.shape, f"non-negative weights, one per sample ({a.size})")
    ok = np.isfinite(a) & (a > 0) & (w > 0)
    lx = _logs(a[ok])
    w = w[ok]
    bw = log_bandwidth(a[ok]) if bandwidth is None else float(bandwidth)
    if not bw > 0:
        raise ParameterError("log_mode.bandwidth", bandwidth, "a kernel width > 0 (ln units)")
    lo, hi = float(lx.min()), float(lx.max())
    g = np.linspace(lo, hi, grid)
    dg = g[1] - g[0]
    pos = (lx - lo) / dg
    i = np.minimum(np.floor(pos).astype(np.intp), grid - 2)
    f = pos - i
    mass = np.bincount(i, w * (1 - f), minlength=grid) + np.bincount(i + 1, w * f, minlength=grid)
    half = int(min(np.ceil(5 * bw / dg), 4 * grid))
    kern = np.exp(-0.5 * (np.arange(-half, half + 1) * dg / bw) ** 2)
    nfft = 1 << int(np.ceil(np.log2(grid + kern.size)))
    dens = np.fft.irfft(np.fft.rfft(mass, nfft) * np.fft.rfft(kern, nfft), nfft)[half: half + grid]
    return float(np.exp(g[int(np.argmax(dens))]))
