"""Stage: stability of the sum variable Z_M on the angle grid, measured and Kotz Gamma shapes r(M).

``sum_variable.measured_r`` is mean^2 / var of Z_M (the moment Gamma shape),
``sum_variable.kotz_r`` the prediction r1 M^2 / sum rho^|i-j| from the
single-value shape r1 and rho = exp(-step / phi_c)
(:mod:`shear_cell.analysis.sum_variable`). Both are block-bootstrapped
jointly with the autocorrelation: a replicate's var Z_M is
(1/M) [c_0 + 2 sum_{k<M} (1 - k/M) c_k] from its lagged-product sums, its
r1 = mean^2 / c_0 and its rho from its own phi_c. The Kolmogorov-Smirnov
distances to M = 1 are descriptive (no uncertainty).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shear_cell.analysis.option_fields import chain_post_init, is_int, option, require
from shear_cell.analysis.results import EstimateList
from shear_cell.analysis.stages.correlation import CorrelationResult
from shear_cell.analysis.sum_variable import SumVariable, kotz_shape, sum_variable
from shear_cell.analysis.uncertainty import BlockPlan, lag_sums, replicate_list
from shear_cell.errors import AnalysisError, ParameterError

__all__ = ["SumVariableOptions", "SumVariableResult", "run_sum_variable"]


@dataclass(frozen=True)
class SumVariableOptions:
    """Options of the sum variable."""

    M: tuple[int, ...] = option((1, 16, 256, 512), "block lengths of the sum variable Z_M (grid points; must "
                                "contain 1)")
    overlapping_blocks: bool = option(True, "sliding-window means for Z_M (false: disjoint blocks)")

    def __post_init__(self) -> None:
        require(self, "M", len(self.M) > 0 and all(is_int(m, 1) for m in self.M) and 1 in self.M,
                "a list of integers >= 1 that contains 1")
        chain_post_init(self, SumVariableOptions)


@dataclass(frozen=True)
class SumVariableResult:
    """Z_M statistics with uncertainties.

    Attributes
    ----------
    M : ndarray of int
        Block lengths used (grid points).
    measured_r, kotz_r : EstimateList
        Gamma shapes of Z_M, measured and predicted (one entry per M).
    data : SumVariable or None
        Standardized Z_M samples, KS distances, r1 and rho of the data (for figures).
    note : str or None
        Block lengths dropped (series too short), when any.
    """

    M: np.ndarray
    measured_r: EstimateList
    kotz_r: EstimateList
    data: SumVariable | None
    note: str | None = None

    def flat(self) -> dict[str, object]:
        """results.json entries (``sum_variable.*``)."""
        d = self.data
        nan = float("nan")
        out: dict[str, object] = {"sum_variable.M": self.M.tolist(),
                                  "sum_variable.ks_to_M1": d.ks_to_M1.tolist() if d else [],
                                  "sum_variable.rho": d.rho if d else nan, "sum_variable.r1": d.r1 if d else nan}
        out.update(self.measured_r.flat("sum_variable.measured_r"))
        out.update(self.kotz_r.flat("sum_variable.kotz_r"))
        return out


def _var_zm(c: np.ndarray, M: np.ndarray) -> np.ndarray:
    """var Z_M from autocovariances c_0..c_{M-1} (grid points), for each M."""
    out = np.empty(M.size)
    for i, m in enumerate(M):
        k = np.arange(1, int(m))
        out[i] = (c[0] + 2 * np.sum((1 - k / m) * c[1:int(m)])) / m
    return out


def run_sum_variable(x: np.ndarray, step: float, plan: BlockPlan, corr: CorrelationResult,
                     opts: SumVariableOptions) -> SumVariableResult:
    """Z_M of the grid torque ``x`` (N m, ``step`` rad) with the correlation stage's phi_c and replicates."""
    x = np.asarray(x, dtype=float)
    want = np.asarray(sorted(set(opts.M)), dtype=int)
    Ms = want[(want == 1) | (2 * want <= x.size)]
    note = f"sum variable: M > {x.size // 2} dropped (series too short)" if Ms.size < want.size else None
    fit = corr.fit
    if fit is None or not fit.phi_c > 0:
        reason = corr.phi_c.validity.reason or "no correlation angle"
        return SumVariableResult(Ms, EstimateList.unresolved(Ms.size, "fit_failed", reason),
                                 EstimateList.unresolved(Ms.size, "fit_failed", reason), None, note)
    try:
        data = sum_variable(x, step=step, phi_c=fit.phi_c, M=tuple(int(m) for m in Ms),
                            overlapping=opts.overlapping_blocks)
    except (AnalysisError, ParameterError) as err:
        return SumVariableResult(Ms, EstimateList.unresolved(Ms.size, "few_events", str(err)),
                                 EstimateList.unresolved(Ms.size, "few_events", str(err)), None, note)
    if not plan.resolved:
        return SumVariableResult(Ms, replicate_list(data.measured_r, np.empty(0), plan),
                                 replicate_list(data.kotz_r, np.empty(0), plan), data, note)
    ls = lag_sums(x, plan, int(Ms[-1]))     # per-block lag sums up to the largest M only (blocks x M)
    meas = np.empty((plan.replicates, Ms.size))
    kotz = np.empty((plan.replicates, Ms.size))
    phis = corr.phi_c_replicates
    cs = ls.autocovariances(plan.weights, int(Ms[-1]))
    ms = ls.replicate_means(plan.weights)
    for i in range(plan.replicates):
        c, m = cs[i], float(ms[i])
        meas[i] = m * m / _var_zm(c, Ms)
        pc = float(phis[i]) if phis.size > i else float("nan")
        r1 = m * m / c[0]
        if np.isfinite(pc) and pc > 0 and r1 > 0:
            kotz[i] = np.asarray(kotz_shape(float(r1), float(np.exp(-step / pc)), Ms), dtype=float)
        else:
            kotz[i] = np.nan
    kotz_est = replicate_list(data.kotz_r, kotz, plan, positive=True)
    if not corr.phi_c.resolved:
        v = corr.phi_c.validity
        kotz_est = EstimateList.unresolved(Ms.size, v.code or "fit_failed",
                                           f"Kotz r(M) needs the correlation angle: {v.reason}")
    return SumVariableResult(Ms, replicate_list(data.measured_r, meas, plan, positive=True), kotz_est, data, note)
