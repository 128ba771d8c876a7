"""Rolling statistics over the last N samples: O(1) work per sample, bounded memory.

For the ``statistics`` node (and usable anywhere): :class:`RollingHistogram`
(fixed bin edges; probability density over the window integrating to 1 over
the in-range samples) and :class:`RollingMoments` (mean, std, skewness and
the Gamma shape by maximum likelihood). Both keep a ring buffer of the last
``window`` samples (memory O(window)) and update running sums when a sample
enters and the oldest leaves.
"""
from __future__ import annotations

import numpy as np
from scipy.special import digamma, polygamma

from shear_cell.errors import ParameterError

__all__ = ["RollingHistogram", "RollingMoments", "gamma_shape_from_log_ratio"]


def _check_window(window: int) -> int:
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 1:
        raise ParameterError("statistics.window", window, "an integer >= 1 (samples)")
    return int(window)


class _Ring:
    """Ring buffer of the last ``window`` values (float64)."""

    def __init__(self, window: int) -> None:
        self.buf = np.zeros(window)
        self.n = 0          # valid entries
        self.pos = 0        # next write

    def push(self, x: np.ndarray) -> np.ndarray:
        """Store x; return the values that fell out (oldest first)."""
        w = self.buf.size
        if x.size >= w:
            old = self.values() if self.n else np.empty(0)
            dropped = np.concatenate([old, x[:-w]])
            self.buf[:] = x[-w:]
            self.n, self.pos = w, 0
            return dropped
        free = w - self.n
        n_drop = max(0, x.size - free)
        idx = (self.pos + np.arange(x.size)) % w
        dropped = self.buf[idx[free:]].copy() if n_drop else np.empty(0)
        self.buf[idx] = x
        self.pos = (self.pos + x.size) % w
        self.n = min(w, self.n + x.size)
        return dropped

    def values(self) -> np.ndarray:
        """Window content, oldest first."""
        w = self.buf.size
        if self.n < w:
            return self.buf[(self.pos - self.n + np.arange(self.n)) % w]
        return np.roll(self.buf, -self.pos)


class RollingHistogram:
    """Histogram of the last ``window`` samples on fixed bin edges.

    Parameters
    ----------
    edges : array_like
        Increasing bin edges (units of the data, e.g. N m). A value equal to
        the last edge falls in the last bin, as in ``numpy.histogram``.
    window : int
        Number of most recent samples counted (>= 1).

    Notes
    -----
    Work per sample: one binary search (O(log bins)) and two counter updates;
    memory: ``window`` bin indices plus the counts.
    """

    def __init__(self, edges: np.ndarray, window: int) -> None:
        e = np.asarray(edges, dtype=float)
        if e.ndim != 1 or e.size < 2 or not np.all(np.isfinite(e)) or np.any(np.diff(e) <= 0):
            raise ParameterError("statistics.edges", e.tolist() if e.size < 8 else f"{e.size} edges",
                                 "at least 2 finite, strictly increasing bin edges")
        self.edges = e
        self.window = _check_window(window)
        self.counts = np.zeros(e.size - 1, dtype=np.int64)
        self.outside = 0
        self._ring = _Ring(self.window)   # stores bin index (-1 = outside) as float

    def _bins(self, x: np.ndarray) -> np.ndarray:
        b = np.searchsorted(self.edges, x, side="right") - 1
        b[x == self.edges[-1]] = self.edges.size - 2
        b[(b < 0) | (b >= self.edges.size - 1) | ~np.isfinite(x)] = -1
        return b

    def push(self, x: np.ndarray | float) -> None:
        """Add samples (oldest leave the window)."""
        x = np.atleast_1d(np.asarray(x, dtype=float))
        b = self._bins(x)
        dropped = self._ring.push(b.astype(float)).astype(np.int64)
        for arr, sign in ((b, 1), (dropped, -1)):
            inside = arr[arr >= 0]
            self.counts += sign * np.bincount(inside, minlength=self.counts.size)
            self.outside += sign * int(np.count_nonzero(arr < 0))

    @property
    def count(self) -> int:
        """Samples in the window (inside and outside the edges)."""
        return int(self.counts.sum()) + self.outside

    def density(self) -> np.ndarray:
        """Probability density of the in-range window samples (1/unit), integrating to 1.

        Zeros when no sample is in range.
        """
        total = self.counts.sum()
        if total == 0:
            return np.zeros(self.counts.size)
        dens: np.ndarray = self.counts / (total * np.diff(self.edges))
        return dens


def gamma_shape_from_log_ratio(s: float | np.ndarray) -> float | np.ndarray:
    """Gamma shape MLE r solving ln r - digamma(r) = s, with s = ln(mean) - mean(ln x) > 0.

    Minka's closed-form start plus Newton steps (relative accuracy ~1e-12).
    """
    s = np.asarray(s, dtype=float)
    r = (3.0 - s + np.sqrt((s - 3.0) ** 2 + 24.0 * s)) / (12.0 * s)
    for _ in range(8):
        f = np.log(r) - digamma(r) - s
        fp = 1.0 / r - polygamma(1, r)
        r = np.maximum(r - f / fp, r / 10.0)
    return r if r.ndim else float(r)


class RollingMoments:
    """Mean, standard deviation, skewness and Gamma shape over the last ``window`` samples.

    Parameters
    ----------
    window : int
        Number of most recent samples (>= 1).

    Notes
    -----
    Running sums of (x - c), (x - c)^2, (x - c)^3 about a reference c (the
    first sample) and of ln x (for the Gamma MLE, positive samples only) are
    updated per sample and recomputed from the buffer every ``window``
    samples so rounding cannot accumulate (amortised O(1)).
    """

    def __init__(self, window: int) -> None:
        self.window = _check_window(window)
        self._ring = _Ring(self.window)
        self._c: float | None = None
        self._s = np.zeros(3)
        self._slog = 0.0
        self._nonpos = 0
        self._since = 0

    def _terms(self, x: np.ndarray) -> tuple[np.ndarray, float, int]:
        d = x - self._c
        pos = x > 0
        return (np.array([d.sum(), (d * d).sum(), (d ** 3).sum()]), float(np.log(x[pos]).sum()),
                int(x.size - np.count_nonzero(pos)))

    def push(self, x: np.ndarray | float) -> None:
        """Add samples."""
        x = np.atleast_1d(np.asarray(x, dtype=float))
        if x.size == 0:
            return
        if self._c is None:
            self._c = float(x[0])
        dropped = self._ring.push(x)
        a, la, na = self._terms(x)
        b, lb, nb = self._terms(dropped)
        self._s += a - b
        self._slog += la - lb
        self._nonpos += na - nb
        self._since += x.size
        if self._since >= self.window:
            vals = self._ring.values()
            self._c = float(vals.mean())
            self._s, self._slog, self._nonpos = self._terms(vals)
            self._since = 0

    @property
    def count(self) -> int:
        """Samples in the window."""
        return self._ring.n

    @property
    def mean(self) -> float:
        """Mean (data units)."""
        return float(self._c + self._s[0] / self.count) if self.count else float("nan")

    @property
    def variance(self) -> float:
        """Population variance (data units squared)."""
        n = self.count
        if n == 0:
            return float("nan")
        m1 = self._s[0] / n
        return float(max(self._s[1] / n - m1 * m1, 0.0))

    @property
    def std(self) -> float:
        """Population standard deviation (data units)."""
        return float(np.sqrt(self.variance))

    @property
    def skewness(self) -> float:
        """Sample skewness (population moments, biased estimator)."""
        n = self.count
        var = self.variance
        if n == 0 or var == 0:
            return float("nan")
        m1 = self._s[0] / n
        m3 = self._s[2] / n - 3 * m1 * self._s[1] / n + 2 * m1 ** 3
        return float(m3 / var ** 1.5)

    @property
    def gamma_shape(self) -> float:
        """Gamma shape r by maximum likelihood (NaN if any sample is <= 0 or all are equal)."""
        n = self.count
        if n < 2 or self._nonpos:
            return float("nan")
        s = np.log(self.mean) - self._slog / n
        if not s > 0:
            return float("nan")
        return float(gamma_shape_from_log_ratio(s))
