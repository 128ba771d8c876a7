"""Plate velocity distribution (uniformly sampled in time)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shear_cell.errors import AnalysisError, ParameterError

__all__ = ["StreamingVelocityHistogram", "VelocityPDF", "velocity_pdf"]


@dataclass(frozen=True)
class VelocityPDF:
    """Velocity distribution.

    Attributes
    ----------
    edges : ndarray
        Log-spaced bin edges (rad/s) above the threshold.
    density : ndarray
        Probability density of the moving samples (s/rad), integrating to 1.
    mean : float
        Time-average velocity (rad/s) over all samples.
    moving_fraction : float
        Fraction of samples with v > threshold.
    threshold : float
        Velocity threshold (rad/s).
    n : int
        Samples.
    """

    edges: np.ndarray
    density: np.ndarray
    mean: float
    moving_fraction: float
    threshold: float
    n: int


class StreamingVelocityHistogram:
    """Fixed log bins of v over [v_lo, v_hi] (rad/s), bounded memory; plus sums for the mean."""

    def __init__(self, *, threshold: float, v_lo: float = 1e-6, v_hi: float = 1e3, bins: int = 120) -> None:
        if not 0 < v_lo < v_hi:
            raise ParameterError("velocity.v_lo/v_hi", (v_lo, v_hi), "0 < v_lo < v_hi (rad/s)")
        if threshold < 0:
            raise ParameterError("velocity.threshold", threshold, "a velocity >= 0 (rad/s)")
        self.threshold = float(threshold)
        self.edges = np.geomspace(v_lo, v_hi, bins + 1)
        self.counts = np.zeros(bins, dtype=np.int64)
        self.n = 0
        self.n_moving = 0
        self.sum_v = 0.0

    def push(self, v: np.ndarray) -> None:
        """Add velocity samples (rad/s)."""
        v = np.asarray(v, dtype=float)
        self.n += v.size
        self.sum_v += float(v.sum())
        mv = v[v > self.threshold]
        self.n_moving += mv.size
        self.counts += np.histogram(mv, self.edges)[0]

    def result(self) -> VelocityPDF:
        """Density of moving samples on the bins that hold data."""
        if self.n == 0:
            raise AnalysisError("velocity: no samples")
        tot = self.counts.sum()
        nz = np.flatnonzero(self.counts)
        if tot == 0:
            edges, dens = self.edges[:2], np.zeros(1)
        else:
            lo, hi = nz[0], nz[-1] + 1
            edges = self.edges[lo: hi + 1]
            dens = self.counts[lo:hi] / (tot * np.diff(edges))
        return VelocityPDF(edges, dens, self.sum_v / self.n, self.n_moving / self.n, self.threshold, self.n)


def velocity_pdf(v: np.ndarray, *, threshold: float, bins: int = 120, v_lo: float = 1e-6,
                 v_hi: float = 1e3) -> VelocityPDF:
    """Velocity PDF on log bins for v > threshold, mean velocity and moving fraction."""
    h = StreamingVelocityHistogram(threshold=threshold, v_lo=v_lo, v_hi=v_hi, bins=bins)
    h.push(np.asarray(v, dtype=float).ravel())
    return h.result()
