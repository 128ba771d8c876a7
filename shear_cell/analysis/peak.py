"""Peak of an event-size or duration distribution on logarithmic bins."""
from __future__ import annotations

import numpy as np
from scipy.stats import gaussian_kde

from shear_cell.errors import AnalysisError


def log_mode(x: np.ndarray, *, grid: int = 2048) -> float:
    """Mode of the distribution of ``log x``: the peak of a log-binned PDF.

    Slip durations and sizes are plotted on logarithmic bins (as in the
    source study); the peak seen there is the maximum of the density of
    ``log x``, estimated here by a Gaussian kernel density (Scott's
    bandwidth) on ``log x``. Unlike the mode of a Weibull fitted to all
    events, it is not pulled by the short, noise-driven events of the
    power-law part.

    Parameters
    ----------
    x : array_like
        Positive samples (e.g. durations in s); non-finite and non-positive
        values are ignored.
    grid : int
        Number of evaluation points across the range of ``log x``.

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
    >>> round(log_mode(rng.lognormal(mean=np.log(0.3), sigma=0.4, size=20000)), 2)
    0.3
    """
    a = np.asarray(x, dtype=float).ravel()
    a = a[np.isfinite(a) & (a > 0)]
    if a.size < 5:
        raise AnalysisError(f"log-mode: {a.size} positive samples, need >= 5")
    lx = np.log(a)
    if np.ptp(lx) == 0:
        raise AnalysisError("log-mode: all samples are equal")
    kde = gaussian_kde(lx)
    g = np.linspace(lx.min(), lx.max(), grid)
    return float(np.exp(g[np.argmax(kde(g))]))
