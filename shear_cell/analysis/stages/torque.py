"""Stage: torque PDFs and moments (global on the angle grid, at detachment, at stationary points).

Mean, standard deviation, skewness and the Gamma maximum-likelihood shape of
three samples of the torque: the plate-angle grid (every angle once, the
paper's global PDF), the torque at the start of each slip (detachment,
static), and at the stationary points of the velocity (phi'' = 0 while
slipping). Uncertainties: block bootstrap over plate-angle blocks, each
sample assigned to the block of its plate angle (events within one
correlation angle are not independent). The Gamma fit (location 0) uses the
positive samples; non-positive ones are excluded and counted
(``*.gamma_excluded``), and the shape is not resolved (``model_rejected``)
when they are more than ``max_nonpositive_fraction`` of the sample.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shear_cell.analysis.option_fields import chain_post_init, is_int, is_pos, option, require
from shear_cell.analysis.results import Estimate
from shear_cell.analysis.torque_pdf import TorquePDF, torque_pdf
from shear_cell.analysis.uncertainty import BlockPlan, block_sums, interval
from shear_cell.errors import AnalysisError
from shear_cell.statistics.rolling import gamma_shape_from_log_ratio

__all__ = ["TorqueMoments", "TorqueOptions", "TorqueResult", "moments_with_uncertainty", "run_torque"]


@dataclass(frozen=True)
class TorqueOptions:
    """Options of the torque PDFs."""

    bins: int = option(60, "histogram bins of the torque PDFs")
    max_nonpositive_fraction: float = option(1e-3, "the Gamma shape (location 0) is not resolved when more "
                                             "than this fraction of the torque samples is <= 0 (they are "
                                             "excluded and counted below it)")
    min_points: int = option(30, "fewest detachment or stationary points for their statistics")

    def __post_init__(self) -> None:
        require(self, "bins", is_int(self.bins, 2), "an integer >= 2")
        require(self, "max_nonpositive_fraction", is_pos(self.max_nonpositive_fraction, allow_zero=True)
                and self.max_nonpositive_fraction < 1, "a fraction in [0, 1)")
        require(self, "min_points", is_int(self.min_points, 5), "an integer >= 5")
        chain_post_init(self, TorqueOptions)


@dataclass(frozen=True)
class TorqueMoments:
    """Moments and Gamma shape of one torque sample, with uncertainties.

    Attributes
    ----------
    mean, std : Estimate
        N m.
    skewness, gamma_shape : Estimate
        Dimensionless.
    n : int
        Samples.
    gamma_excluded : int
        Samples <= 0 left out of the Gamma fit.
    pdf : TorquePDF or None
        Histogram (for figures).
    """

    mean: Estimate
    std: Estimate
    skewness: Estimate
    gamma_shape: Estimate
    n: int
    gamma_excluded: int
    pdf: TorquePDF | None

    def flat(self, key: str) -> dict[str, object]:
        """``key.mean``, ``key.std``, ``key.skewness``, ``key.gamma_shape`` (with _err, _ci, validity), counts."""
        out: dict[str, object] = {f"{key}.n": self.n, f"{key}.gamma_excluded": self.gamma_excluded}
        for name in ("mean", "std", "skewness", "gamma_shape"):
            out.update(getattr(self, name).flat(f"{key}.{name}"))
        return out


def _moments(S: np.ndarray, c: float) -> tuple[np.ndarray, ...]:
    """mean, std, skewness, Gamma shape from summed columns (..., 7): n, sd, sd2, sd3, n+, sum x+, sum log x+."""
    n = S[..., 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        m1 = S[..., 1] / n
        var = np.maximum(S[..., 2] / n - m1 * m1, 0.0)
        m3 = S[..., 3] / n - 3 * m1 * S[..., 2] / n + 2 * m1 ** 3
        skew = m3 / var ** 1.5
        npos = S[..., 4]
        s = np.log(S[..., 5] / npos) - S[..., 6] / npos
        shape = np.where(s > 0, gamma_shape_from_log_ratio(np.where(s > 0, s, 1.0)), np.nan)
    return c + m1, np.sqrt(var), skew, np.asarray(shape, dtype=float)


#: samples whose moment terms are formed at once (seven float64 columns of this length: bounded memory)
SUM_CHUNK = 1 << 16


def _sums(x: np.ndarray, phi: np.ndarray, c: float,
          plan: BlockPlan | None) -> tuple[np.ndarray, np.ndarray | None]:
    """Totals of the seven moment terms of ``x`` about ``c`` (count, d, d^2, d^3, [x > 0], x [x > 0],
    log x [x > 0]) and, with ``plan``, their sums per block (7, K), ``SUM_CHUNK`` samples at a time."""
    totals = np.zeros(7)
    sums = np.zeros((7, plan.count)) if plan is not None else None
    for lo in range(0, x.size, SUM_CHUNK):
        xs = x[lo:lo + SUM_CHUNK]
        pos = xs > 0
        d = xs - c
        cols = (np.ones(xs.size), d, d * d, d ** 3, pos.astype(float), np.where(pos, xs, 0.0),
                np.where(pos, np.log(np.where(pos, xs, 1.0)), 0.0))
        totals += [float(col.sum()) for col in cols]
        if sums is not None and plan is not None:
            sums += block_sums(plan, phi[lo:lo + SUM_CHUNK], *cols)
    return totals, sums


def moments_with_uncertainty(x: np.ndarray, phi: np.ndarray, plan: BlockPlan, *, min_points: int = 3,
                             max_nonpositive_fraction: float = 1e-3, bins: int = 60,
                             label: str = "torque") -> TorqueMoments:
    """Moments and Gamma shape of samples ``x`` (N m) at plate angles ``phi`` (rad), block-bootstrapped.

    Parameters
    ----------
    x, phi : array_like
        Samples and the plate angle of each (for the block it belongs to).
    plan : BlockPlan
    min_points : int
        Fewer samples: every estimate ``few_events``.
    max_nonpositive_fraction : float
        More non-positive samples than this fraction: the Gamma shape ``model_rejected``.
    bins : int
        Histogram bins.
    label : str
        Name used in the reasons.
    """
    x = np.asarray(x, dtype=float)
    phi = np.asarray(phi, dtype=float)
    ok = np.isfinite(x) & np.isfinite(phi)
    if not ok.all():
        x, phi = x[ok], phi[ok]
    n = int(x.size)
    excluded = int(n - np.count_nonzero(x > 0))
    if n < max(min_points, 3):
        e = Estimate.unresolved("few_events", f"{label}: {n} samples, need >= {max(min_points, 3)}")
        return TorqueMoments(e, e, e, e, n, excluded, None)
    try:
        pdf: TorquePDF | None = torque_pdf(x, bins=bins)
    except AnalysisError:
        pdf = None
    c = float(x.mean())
    totals, sums = _sums(x, phi, c, plan if plan.resolved else None)
    mean, std, skew, shape = (float(v) for v in _moments(totals, c))
    reps = _moments(plan.weights @ sums.T, c) if sums is not None else (np.empty(0),) * 4
    est = [interval(v, r, plan, positive=p) for v, r, p in zip((mean, std, skew, shape), reps,
                                                                   (False, True, False, True), strict=True)]
    frac = excluded / n
    if est[3].resolved or math.isfinite(shape):
        est[3] = est[3].gate(frac <= max_nonpositive_fraction, "model_rejected",
                             f"{label}: {excluded} of {n} samples ({frac:.2%}) are <= 0, more than "
                             f"{max_nonpositive_fraction:.2%}: not a Gamma density with location 0 "
                             f"(shape {shape:.4g} of the positive samples not reported)")
    if not math.isfinite(shape):
        est[3] = Estimate.unresolved("fit_failed", f"{label}: no positive spread for a Gamma fit")
    return TorqueMoments(est[0], est[1], est[2], est[3], n, excluded, pdf)


@dataclass(frozen=True)
class TorqueResult:
    """The three torque samples' statistics (``torque.*``, ``torque.at_detachment.*``, ``torque.at_stationary.*``)."""

    global_: TorqueMoments
    at_detachment: TorqueMoments
    at_stationary: TorqueMoments

    def flat(self) -> dict[str, object]:
        """results.json entries."""
        return {**self.global_.flat("torque"), **self.at_detachment.flat("torque.at_detachment"),
                **self.at_stationary.flat("torque.at_stationary")}


def run_torque(grid_phi: np.ndarray, grid_tau: np.ndarray, detach_phi: np.ndarray, detach_tau: np.ndarray,
               stat_phi: np.ndarray, stat_tau: np.ndarray, plan: BlockPlan, opts: TorqueOptions) -> TorqueResult:
    """The torque stage on the angle grid and at the detachment and stationary points (rad, N m)."""
    frac, bins = opts.max_nonpositive_fraction, opts.bins
    return TorqueResult(
        moments_with_uncertainty(grid_tau, grid_phi, plan, min_points=10, label="torque (angle grid)",
                                 max_nonpositive_fraction=frac, bins=bins),
        moments_with_uncertainty(detach_tau, detach_phi, plan, min_points=opts.min_points,
                                 label="torque at detachment", max_nonpositive_fraction=frac, bins=bins),
        moments_with_uncertainty(stat_tau, stat_phi, plan, min_points=opts.min_points,
                                 label="torque at stationary velocity", max_nonpositive_fraction=frac, bins=bins))
