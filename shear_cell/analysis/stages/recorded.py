"""Stage: summary of a recorded torque topic (e.g. the ``torque_estimator`` node's ``/torque/estimate``).

A cross-check of the live estimator against the offline analysis, not an
estimate of the apparatus: moments of the recorded samples in time, with no
uncertainty (``recorded_torque.*`` are descriptive, see
:mod:`shear_cell.analysis.results`). The Gamma shape uses the positive
samples; non-positive ones are counted in ``recorded_torque.gamma_excluded``.
"""
from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from shear_cell.errors import AnalysisError
from shear_cell.statistics.rolling import gamma_shape_from_log_ratio

__all__ = ["TorqueSummary", "summarize_torque_chunks"]


@dataclass(frozen=True)
class TorqueSummary:
    """Moments of a recorded torque topic (geometry_msgs/WrenchStamped torque.z, N m), sampled in time.

    Attributes
    ----------
    topic : str
    n : int
        Samples.
    mean, std : float
        N m.
    skewness : float
    gamma_shape : float
        Gamma MLE shape of the positive samples (NaN if none).
    gamma_excluded : int
        Samples <= 0 left out of the Gamma fit.
    """

    topic: str
    n: int
    mean: float
    std: float
    skewness: float
    gamma_shape: float
    gamma_excluded: int = 0

    def flat(self) -> dict[str, object]:
        """``recorded_torque.*`` entries."""
        return {f"recorded_torque.{k}": getattr(self, k)
                for k in ("topic", "n", "mean", "std", "skewness", "gamma_shape", "gamma_excluded")}


def summarize_torque_chunks(chunks: Iterable[np.ndarray], topic: str = "") -> TorqueSummary:
    """Streaming moments and Gamma MLE shape of torque samples (N m), bounded memory.

    Raises
    ------
    AnalysisError
        Fewer than 2 finite samples.
    """
    n, c = 0, None
    s1 = s2 = s3 = slog = spos = 0.0
    npos = 0
    for chunk in chunks:
        x = np.asarray(chunk, dtype=float)
        x = x[np.isfinite(x)]
        if x.size == 0:
            continue
        if c is None:
            c = float(x[0])
        d = x - c
        n += x.size
        s1 += float(d.sum())
        s2 += float((d * d).sum())
        s3 += float((d ** 3).sum())
        pos = x[x > 0]
        npos += pos.size
        spos += float(pos.sum())
        slog += float(np.log(pos).sum())
    if n < 2 or c is None:
        raise AnalysisError(f"torque topic {topic}: {n} samples, need >= 2")
    m1 = s1 / n
    var = max(s2 / n - m1 * m1, 0.0)
    m3 = s3 / n - 3 * m1 * s2 / n + 2 * m1 ** 3
    mean = c + m1
    skew = m3 / var ** 1.5 if var > 0 else math.nan
    r = math.nan
    if npos >= 2:
        sr = math.log(spos / npos) - slog / npos
        r = float(gamma_shape_from_log_ratio(sr)) if sr > 0 else math.nan
    return TorqueSummary(topic, n, float(mean), float(math.sqrt(var)), float(skew), r, n - npos)
