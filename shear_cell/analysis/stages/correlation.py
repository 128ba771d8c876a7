"""Stage: autocorrelation of a series on the plate-angle grid and its correlation angle phi_c.

C(dphi) is fitted by A exp(-dphi / phi_c) from ``acf_min_lag`` to the first
lag where C drops below ``acf_min_acf`` (:mod:`shear_cell.analysis.autocorrelation`).
The point estimate comes first (:func:`correlation_point`): its phi_c sizes
the plate-angle blocks of every uncertainty of the record. Then
:func:`run_correlation` block-bootstraps it: per-block sums of the lagged
products d_i d_{i+j} (blocks of blocks, each replicate centred at its own
mean) give a replicate autocorrelation, refitted the same way.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shear_cell.analysis.autocorrelation import AutocorrelationFit, autocorrelation, fit_exponential_decay
from shear_cell.analysis.option_fields import chain_post_init, is_pos, option, require
from shear_cell.analysis.results import Code, Estimate
from shear_cell.analysis.uncertainty import BlockPlan, interval, replicate_autocovariances
from shear_cell.errors import AnalysisError

__all__ = ["REPLICATE_BATCH_VALUES", "CorrelationOptions", "CorrelationResult", "correlation_point", "run_correlation"]


@dataclass(frozen=True)
class CorrelationOptions:
    """Options of the angle autocorrelation."""

    acf_max_lag: float = option(5.0, "largest autocorrelation lag", "rad")
    acf_min_lag: float = option(0.0, "smallest lag of the exponential fit (skips a faster initial decay)", "rad")
    acf_min_acf: float = option(0.2, "the exponential fit stops where the autocorrelation first drops below "
                                "this, in (0, 1)")

    def __post_init__(self) -> None:
        require(self, "acf_max_lag", is_pos(self.acf_max_lag), "a lag > 0 (rad)")
        require(self, "acf_min_lag", is_pos(self.acf_min_lag, allow_zero=True), "a lag >= 0 (rad)")
        require(self, "acf_min_acf", is_pos(self.acf_min_acf) and self.acf_min_acf < 1, "a value in (0, 1)")
        chain_post_init(self, CorrelationOptions)


#: values (replicates x lags) of the replicates' autocovariances formed at once (memory bound, 8 bytes each)
REPLICATE_BATCH_VALUES = 1 << 18


def _max_lag(n: int, step: float, opts: CorrelationOptions) -> int:
    return int(min(round(opts.acf_max_lag / step), n - 1))


def correlation_point(x: np.ndarray, step: float, opts: CorrelationOptions) -> AutocorrelationFit:
    """The autocorrelation of ``x`` on the grid (``step`` rad) and its exponential fit.

    Raises
    ------
    AnalysisError
        Too short a series, a constant series, or too few lags above ``acf_min_acf``.
    """
    x = np.asarray(x, dtype=float)
    if x.size < 10:
        raise AnalysisError(f"autocorrelation: {x.size} grid points, need >= 10")
    m = _max_lag(x.size, step, opts)
    lags = np.arange(m + 1) * step
    acf = autocorrelation(x, max_lag=m)
    try:
        return fit_exponential_decay(lags, acf, min_lag=opts.acf_min_lag, min_acf=opts.acf_min_acf)
    except AnalysisError:
        below = np.flatnonzero(acf < opts.acf_min_acf)
        if opts.acf_min_lag > 0 or not below.size or below[0] > 3:
            raise
        k1 = int(below[0])
        return AutocorrelationFit(lags, acf, float(k1 * step / np.log(1 / opts.acf_min_acf)), float("nan"), 1.0,
                                  (0.0, float(k1 * step)), bound=True)


@dataclass(frozen=True)
class CorrelationResult:
    """phi_c (rad) and amplitude A of C(dphi) ~ A exp(-dphi/phi_c), with uncertainties.

    Attributes
    ----------
    phi_c, amplitude : Estimate
    fit : AutocorrelationFit or None
        The data's lags (rad), autocorrelation and fit range (for figures).
    acf_err : ndarray
        Bootstrap standard deviation of C at each lag (empty when not resolved):
        where C falls below about 2 acf_err it is no longer estimable.
    phi_c_replicates : ndarray
        phi_c of each bootstrap replicate (rad), for joint statistics (Kotz r(M)).
    """

    phi_c: Estimate
    amplitude: Estimate
    fit: AutocorrelationFit | None
    acf_err: np.ndarray
    phi_c_replicates: np.ndarray

    def flat(self, key: str = "autocorrelation") -> dict[str, object]:
        """results.json entries under ``key``."""
        out: dict[str, object] = {**self.phi_c.flat(f"{key}.phi_c"), **self.amplitude.flat(f"{key}.amplitude")}
        out[f"{key}.fit_range"] = list(self.fit.fit_range) if self.fit else [float("nan")] * 2
        return out

    @staticmethod
    def failed(code: Code, reason: str) -> CorrelationResult:
        """No autocorrelation (``code`` one of the validity codes)."""
        e = Estimate.unresolved(code, reason)
        return CorrelationResult(e, e, None, np.empty(0), np.empty(0))


def _refit(acf: np.ndarray, lags: np.ndarray, opts: CorrelationOptions) -> tuple[float, float]:
    try:
        f = fit_exponential_decay(lags, acf, min_lag=opts.acf_min_lag, min_acf=opts.acf_min_acf)
    except (AnalysisError, RuntimeError, ValueError):
        return float("nan"), float("nan")
    return f.phi_c, f.amplitude


def run_correlation(x: np.ndarray, step: float, plan: BlockPlan, opts: CorrelationOptions,
                    point: AutocorrelationFit) -> CorrelationResult:
    """Block-bootstrap the correlation fit ``point`` of the grid series ``x`` (``step`` rad)."""
    x = np.asarray(x, dtype=float)
    if point.bound:
        why = (f"the autocorrelation falls below {opts.acf_min_acf:g} within {point.fit_range[1]:.3g} rad "
               f"({round(point.fit_range[1] / step)} grid steps): phi_c < {point.phi_c:.3g} rad, not resolved by "
               "the grid")
        e = Estimate.unresolved("at_bound", why, raw=point.phi_c)
        return CorrelationResult(e, Estimate.unresolved("at_bound", why), point, np.empty(0), np.empty(0))
    if not plan.resolved:
        return CorrelationResult(interval(point.phi_c, np.empty(0), plan),
                                 interval(point.amplitude, np.empty(0), plan), point, np.empty(0), np.empty(0))
    lags = point.lags
    reps = np.empty((plan.replicates, 2))
    band = _RunningSpread(lags.size)   # the replicates' acf spread by lag, without a (replicates, lags) table
    # each replicate's autocovariance about its own mean, a batch of rows at a time: (rows, lags) buffers
    # whatever the number of blocks (no (blocks, lags) tables: they grew with the record up to max_blocks)
    rows = max(1, REPLICATE_BATCH_VALUES // max(lags.size, 1))
    for lo, cs in replicate_autocovariances(x, plan, lags.size, rows, own_mean=True):
        acfs = np.divide(cs, cs[:, :1], out=cs)   # each replicate's autocorrelation, in the batch's buffer
        band.add(acfs)
        for i, acf in enumerate(acfs, start=lo):
            reps[i] = _refit(acf, lags, opts)
    phi_c = interval(point.phi_c, reps[:, 0], plan, positive=True)
    amp = interval(point.amplitude, reps[:, 1], plan, positive=True)
    return CorrelationResult(phi_c, amp, point, band.std(ddof=1), reps[:, 0])


class _RunningSpread:
    """Mean and sum of squared deviations of rows added batch by batch (Chan et al.'s pairwise update).

    The standard deviation over every added row, column by column, as
    ``np.std(rows, axis=0, ddof=ddof)`` gives it (to rounding), holding two
    rows' worth of values instead of all of them. NaN propagates as in np.std.
    """

    def __init__(self, size: int) -> None:
        self.count = 0
        self.mean = np.zeros(size)
        self.m2 = np.zeros(size)

    def add(self, rows: np.ndarray) -> None:
        """Add the rows of a (k, size) batch."""
        k = rows.shape[0]
        if k == 0:
            return
        mean_b = rows.mean(axis=0)
        m2_b = ((rows - mean_b) ** 2).sum(axis=0)
        total = self.count + k
        delta = mean_b - self.mean
        self.mean += delta * (k / total)
        self.m2 += m2_b + delta * delta * (self.count * k / total)
        self.count = total

    def std(self, ddof: int = 0) -> np.ndarray:
        """Standard deviation of the added rows, column by column (NaN with <= ddof rows)."""
        if self.count - ddof <= 0:
            return np.full(self.mean.shape, np.nan)
        out: np.ndarray = np.sqrt(self.m2 / (self.count - ddof))
        return out
