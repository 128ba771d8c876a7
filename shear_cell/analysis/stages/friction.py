"""Stage: the friction law tau_d(v) (tau0, gamma, omega0), binned and by likelihood, with validity gates.

Two estimators (:mod:`shear_cell.analysis.friction_fit`):

* ``friction.binned.*``: the paper's velocity-binned mean torque over slip
  samples fitted by tau_d; block-bootstrapped (the binned sums are kept per
  plate-angle block and refitted per replicate). The binned mean is
  tau_d(v) + E[tau_s | v], biased when the landscape is on (the plate runs
  faster where tau_s is low): not resolved (``model_rejected``) when the
  torque's scatter about the fit exceeds ``binned_max_landscape_ratio``
  times the weakening depth (2 ln 2 - 1) gamma omega0.
* the joint likelihood of friction law, OU landscape (``stochastic_torque.likelihood.D/a``)
  and estimator noise on a fine angle grid, optionally bias-corrected by a
  parametric bootstrap of the bag's scene (:mod:`shear_cell.analysis.bootstrap`);
  errors from the sandwich with the score summed over the plate-angle blocks.

``friction.*`` is the likelihood when it ran and its model holds; the
likelihood models an OU landscape, so on a bag whose scene has another
landscape law its values are not promoted (``wrong_landscape``, with the raw
values in the reason). Without a likelihood (steady sliding, too few slips,
``friction_method: binned``) ``friction.*`` is the binned fit. A parameter
whose optimum lies at a bound or beyond the data (omega0 above the fastest
velocity, D or the noise consistent with 0) is ``at_bound``.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace

import numpy as np

from shear_cell.analysis.bootstrap import (
    CORRECTED,
    DEPTH_FACTOR,
    MIN_FIT_CORRELATION_ANGLES,
    BiasCorrection,
    BootstrapCorrector,
    FitRanges,
    GridFit,
)
from shear_cell.analysis.friction_fit import (
    FrictionFit,
    LikelihoodFit,
    VelocityBins,
    fit_friction,
    fit_friction_likelihood,
    likelihood_errors,
)
from shear_cell.analysis.option_fields import chain_post_init, is_int, is_pos, option, require
from shear_cell.analysis.results import Code, Estimate
from shear_cell.analysis.stages.record import BaseBlockSums
from shear_cell.analysis.uncertainty import BlockPlan, interval, interval_from_err
from shear_cell.errors import AnalysisError

__all__ = ["FRICTION_SMOOTHING_STEPS", "FrictionOptions", "FrictionPoint", "FrictionResult", "LikelihoodData",
           "fit_likelihood", "fit_likelihood_grid", "fit_ranges", "friction_point", "run_friction",
           "smoothing_multiple"]

#: the likelihood grid step is at least (estimator smoothing length in angle) / this
FRICTION_SMOOTHING_STEPS = 8
#: a likelihood parameter (D, a, noise_std) whose relative error exceeds this is consistent with its bound 0
MAX_RELATIVE_ERROR = 1.0
#: a strength (landscape std, estimator noise) below this fraction of the other is at its bound 0
MIN_STRENGTH_RATIO = 1e-2
_KEYS = ("tau0", "gamma", "omega0")


@dataclass(frozen=True)
class FrictionOptions:
    """Options of the friction-law fits and of the likelihood's bootstrap bias correction."""

    friction_bins: int = option(60, "log-spaced velocity bins from the threshold to friction_v_max")
    friction_v_max: float = option(10.0, "upper edge of the velocity bins", "rad/s")
    friction_min_count: int = option(50, "samples per velocity bin, at least")
    friction_method: str = option("likelihood", "likelihood (Kalman filter in angle that models the OU "
                                  "landscape; the binned fit is reported too) | binned (the paper's fit only)")
    friction_grid_step: float = option(2e-4, "angle grid of the likelihood fit (must resolve the slips); "
                                       "coarsened by an integer factor when the estimator smooths over more "
                                       "than 8 steps at the 90th-percentile velocity", "rad")
    friction_max_points: int = option(300_000, "grid points used by the likelihood fit, at most (the first ones)")
    min_events_likelihood: int = option(10, "the likelihood runs on stick-slip records with at least this many "
                                        "slip events")
    binned_max_landscape_ratio: float = option(0.5, "friction.binned.* is not resolved when the torque's scatter "
                                               "about the binned fit exceeds this times the weakening depth "
                                               "(2 ln 2 - 1) gamma omega0 (the landscape biases binned means)")
    friction_bias_correction: str = option("bootstrap", "bootstrap (parametric bootstrap of the bag's scene at "
                                           "the fit; needs the scene, log friction, an OU landscape) | none")
    bootstrap_factor: float = option(1.0, "bootstrap record length / data record length (>= 1)")
    bootstrap_iterations: int = option(1, "1: bias evaluated at the fit; n: re-evaluated at the corrected "
                                       "values (n simulations)")
    bootstrap_seed: int | None = option(None, "seed of the bias-correction run; null: derived from the bag's "
                                        "seed (recorded in results.json)")

    def __post_init__(self) -> None:
        for key in ("friction_bins", "friction_min_count", "friction_max_points"):
            require(self, key, is_int(getattr(self, key), 2), "an integer >= 2")
        require(self, "friction_v_max", is_pos(self.friction_v_max), "a velocity > 0 (rad/s)")
        require(self, "friction_method", self.friction_method in ("likelihood", "binned"), "likelihood | binned")
        require(self, "friction_grid_step", is_pos(self.friction_grid_step), "a grid step > 0 (rad)")
        require(self, "min_events_likelihood", is_int(self.min_events_likelihood, 1), "an integer >= 1")
        require(self, "binned_max_landscape_ratio", is_pos(self.binned_max_landscape_ratio), "a ratio > 0")
        require(self, "friction_bias_correction", self.friction_bias_correction in ("bootstrap", "none"),
                "bootstrap | none")
        require(self, "bootstrap_factor", is_pos(self.bootstrap_factor) and self.bootstrap_factor >= 1,
                "a record-length ratio >= 1")
        require(self, "bootstrap_iterations", is_int(self.bootstrap_iterations, 1), "an integer >= 1")
        require(self, "bootstrap_seed", self.bootstrap_seed is None or is_int(self.bootstrap_seed, 0),
                "null or an integer >= 0")
        chain_post_init(self, FrictionOptions)


@dataclass(frozen=True)
class LikelihoodData:
    """The likelihood grid of a record: torque (N m) and velocity (rad/s) every ``step`` rad from ``phi0``
    (float32 from the record stage's accumulator; the fit computes in float64)."""

    tau: np.ndarray
    v: np.ndarray
    phi0: float
    step: float
    #: the arrays hold every ``stride``-th point of the ``step`` grid, at most ``max_points`` of them (the record
    #: stage reads its grid back thinned by the likelihood's stride, :func:`smoothing_multiple`); None: the whole
    #: grid
    stride: int | None = None
    max_points: int | None = None
    #: largest velocity of the whole grid (rad/s) when the arrays are thinned; None: the arrays' own
    v_max_all: float | None = None

    @property
    def v_max(self) -> float:
        """Largest velocity on the whole grid (rad/s; 0 when empty)."""
        if self.v_max_all is not None:
            return float(self.v_max_all)
        return float(self.v.max()) if self.v.size else 0.0


def _thin(data: LikelihoodData, m: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every m-th point of the likelihood grid, the first n: (tau N m, v rad/s, angle rad)."""
    if data.stride is None:
        ftau, fv = data.tau[::m][:n], data.v[::m][:n]
    elif data.stride == m and (data.max_points is None or n <= data.max_points):
        ftau, fv = data.tau[:n], data.v[:n]
    else:
        raise ValueError(f"likelihood grid read back every {data.stride}-th point (at most {data.max_points}): "
                         f"cannot give every {m}-th, the first {n}")
    return ftau, fv, data.phi0 + np.arange(ftau.size) * m * data.step


def smoothing_multiple(grid_v: np.ndarray, step: float, *, rate: float, window: int) -> int:
    """Grid-step multiple m >= 1 so that a likelihood step is at least 1/FRICTION_SMOOTHING_STEPS of the
    estimator's smoothing length in angle at the 90th-percentile velocity (v_90 window / rate)."""
    if not grid_v.size:
        return 1
    smooth = float(np.percentile(np.maximum(grid_v, 0.0), 90)) * window / rate
    return max(1, math.ceil(smooth / (FRICTION_SMOOTHING_STEPS * step)))


def _on_ridge(fit: LikelihoodFit) -> bool:
    """The fit ran to the a -> 0 ridge: fewer than MIN_FIT_CORRELATION_ANGLES correlation angles in its span."""
    return fit.a * fit.angle_span < MIN_FIT_CORRELATION_ANGLES


def fit_ranges(data: LikelihoodData, fit: LikelihoodFit, m: int, max_points: int) -> FitRanges:
    """The physical ranges (:class:`~shear_cell.analysis.bootstrap.FitRanges`) of ``fit`` from the grid points
    it was fitted to (every m-th, the first ``max_points``)."""
    ftau, fv, _ = _thin(data, m, max_points)
    return FitRanges.of_record(ftau, fv, step=fit.step, angle_span=fit.angle_span)


def fit_likelihood(data: LikelihoodData, grid_v: np.ndarray, *, inertia: float, rate: float, threshold: float,
                   window: int, opts: FrictionOptions, m: int | None = None, max_points: int | None = None,
                   start: dict[str, float] | None = None) -> tuple[LikelihoodFit, int]:
    """The friction/landscape likelihood on the fine angle grid (no errors); returns (fit, grid-step multiple m).

    The grid must not be much finer than the estimator's smoothing length in
    angle: every m-th point is kept (a coarser first-crossing grid), m from
    :func:`smoothing_multiple` unless given (the stride of a grid read back
    thinned).
    """
    if m is None:
        m = data.stride if data.stride is not None else smoothing_multiple(grid_v, data.step, rate=rate,
                                                                           window=window)
    g = fit_likelihood_grid(data, inertia=inertia, threshold=threshold, opts=opts, m=m,
                            max_points=max_points or opts.friction_max_points, start=start)
    return g.fit, m


def fit_likelihood_grid(data: LikelihoodData, *, inertia: float, threshold: float, opts: FrictionOptions, m: int,
                        max_points: int, start: dict[str, float] | None) -> GridFit:
    """The likelihood fit (no errors) of every m-th grid point, the first ``max_points``, with the grid data it
    was fitted to (the fit of :func:`fit_likelihood` and of the bootstrap records)."""
    ftau, fv, fphi = _thin(data, m, max_points)
    fit = fit_friction_likelihood(ftau, fv, step=m * data.step, inertia=inertia, velocity_threshold=threshold,
                                  start=start, errors=False)
    return GridFit(fit, ftau, fv, float(fphi[0]) if fphi.size else data.phi0)


@dataclass(frozen=True)
class FrictionPoint:
    """The friction fits before their uncertainties (they shape tau_s, whose correlation sizes the blocks).

    Attributes
    ----------
    binned_fit : FrictionFit or None
    likelihood_fit : LikelihoodFit or None
        The likelihood fit, bias-corrected when the correction ran.
    raw_fit : LikelihoodFit or None
        The uncorrected fit (where the errors are evaluated).
    m : int
        Grid-step multiple of the likelihood grid.
    bias_correction : BiasCorrection or None
    absent : (code, reason) or None
        Why there is no likelihood fit.
    notes : tuple of str
    """

    binned_fit: FrictionFit | None
    likelihood_fit: LikelihoodFit | None
    raw_fit: LikelihoodFit | None
    m: int
    bias_correction: BiasCorrection | None
    absent: tuple[Code, str] | None
    notes: tuple[str, ...]
    binned_error: str | None = None

    def tau_d_fit(self, bins: VelocityBins, vmax: float, landscape_law: str | None) -> FrictionFit | None:
        """The friction law tau_s is formed with: the likelihood's when its model holds, else the binned fit."""
        lik = self.likelihood_fit
        if lik is not None and landscape_law in (None, "ou", "none") and lik.gamma >= 0 and not _on_ridge(lik):
            fb = self.binned_fit
            return lik.friction(fb.bins if fb is not None else bins, bool(lik.omega0 < vmax))
        return self.binned_fit


def friction_point(bins: VelocityBins, grid_v: np.ndarray, lik_data: LikelihoodData | None, *, n_events: int,
                   inertia: float, rate: float, threshold: float, window: int, opts: FrictionOptions,
                   landscape_law: str | None = None, bias_corrector: BootstrapCorrector | None = None,
                   duration: float = math.nan,
                   bootstrap_analyse: Callable[[Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]], int, float,
                                                dict[str, float]], GridFit] | None = None) -> FrictionPoint:
    """The binned fit, the likelihood fit and its bootstrap bias correction (values only).

    ``bootstrap_analyse(chunks, m, factor, start) -> GridFit`` runs the
    record stage and the likelihood on a bootstrap record (same estimator,
    threshold, grid-step multiple m).
    """
    notes: list[str] = []
    fb: FrictionFit | None = None
    fb_err: str | None = None
    try:
        fb = fit_friction(bins)
    except AnalysisError as err:
        fb_err = f"binned friction fit: {err}"
        notes.append(f"friction (binned): {err}")
    if opts.friction_method != "likelihood" or lik_data is None or lik_data.tau.size == 0:
        why = "no likelihood fit (friction_method: binned, or no likelihood grid)"
        return FrictionPoint(fb, None, None, 1, None, ("not_computed", why), tuple(notes), fb_err)
    if n_events < opts.min_events_likelihood:
        why = (f"{n_events} slip events < {opts.min_events_likelihood}: steady sliding, where the velocity barely "
               "varies and the estimator smooths over a long angle")
        notes.append(f"friction likelihood: skipped ({why}); friction.* from the binned fit")
        return FrictionPoint(fb, None, None, 1, None, ("few_events", why), tuple(notes), fb_err)
    try:
        raw, m = fit_likelihood(lik_data, grid_v, inertia=inertia, rate=rate, threshold=threshold, window=window,
                                opts=opts, start=_start(fb))
        if _on_ridge(raw) and _start(fb) is not None:
            # on the a -> 0 ridge (a local optimum): once more from the data's own start, keep the better
            again, _ = fit_likelihood(lik_data, grid_v, inertia=inertia, rate=rate, threshold=threshold,
                                      window=window, opts=opts, m=m)
            raw = again if again.nll < raw.nll else raw
    except AnalysisError as err:
        notes.append(f"friction likelihood: {err}; friction.* from the binned fit")
        return FrictionPoint(fb, None, None, 1, None, ("fit_failed", str(err)), tuple(notes), fb_err)
    if m > 1:
        notes.append(f"friction likelihood: grid step {raw.step:.3g} rad ({m} x friction_grid_step: the estimator "
                     "smooths over several steps at the 90th-percentile velocity)")
    lik, bc = raw, None
    ridge = _on_ridge(raw)
    if ridge and bias_corrector is not None:
        notes.append(f"friction likelihood: no bias correction (the fit ran to the a -> 0 ridge: a = {raw.a:.3g} 1/rad "
                     f"over {raw.angle_span:.3g} rad)")
    if bias_corrector is not None and bootstrap_analyse is not None and landscape_law in (None, "ou") and not ridge:
        start = {k: float(getattr(raw, k)) for k in (*CORRECTED, "noise_std")}
        ranges = fit_ranges(lik_data, raw, m, opts.friction_max_points)
        try:
            bc = bias_corrector(raw, duration, lambda chunks: bootstrap_analyse(chunks, m, bias_corrector.factor,
                                                                                start), ranges)
            c = bc.corrected
            lik = replace(raw, tau0=c["tau0"], gamma=c["gamma"], omega0=c["omega0"], D=c["D"], a=c["a"])
        except AnalysisError as err:
            bc = None
            notes.append(f"friction likelihood: no bias correction ({err})")
    return FrictionPoint(fb, lik, raw, m, bc, None, tuple(notes), fb_err)


@dataclass(frozen=True)
class FrictionResult:
    """Friction law and the likelihood's landscape, with uncertainties and validity.

    Attributes
    ----------
    friction : dict of Estimate
        ``tau0`` (N m), ``gamma`` (N m s/rad), ``omega0`` (rad/s) promoted to ``friction.*``.
    method : str or None
        Where ``friction.*`` comes from: ``likelihood`` or ``binned``.
    binned : dict of Estimate
        ``friction.binned.*``.
    likelihood : dict of Estimate
        ``D`` (N^2 m^2/rad), ``a`` (1/rad), ``noise_std`` (N m) of the likelihood.
    binned_fit, likelihood_fit : FrictionFit, LikelihoodFit or None
        The raw fits (figures, diagnosis).
    tau_d_fit : FrictionFit or None
        The fit used to form tau_s = tau - tau_d(v) (the promoted one, else the best available).
    bias_correction : BiasCorrection or None
    notes : tuple of str
    """

    friction: dict[str, Estimate]
    method: str | None
    binned: dict[str, Estimate]
    likelihood: dict[str, Estimate]
    binned_fit: FrictionFit | None
    likelihood_fit: LikelihoodFit | None
    tau_d_fit: FrictionFit | None
    bias_correction: BiasCorrection | None
    notes: tuple[str, ...] = ()

    def flat(self) -> dict[str, object]:
        """results.json entries (``friction.*``, ``stochastic_torque.likelihood.*``)."""
        nan = float("nan")
        out: dict[str, object] = {"friction.method": self.method}
        for k in _KEYS:
            out.update(self.friction[k].flat(f"friction.{k}"))
            out.update(self.binned[k].flat(f"friction.binned.{k}"))
        out.update(self.likelihood["D"].flat("stochastic_torque.likelihood.D"))
        out.update(self.likelihood["a"].flat("stochastic_torque.likelihood.a"))
        out.update(self.likelihood["noise_std"].flat("friction.likelihood.noise_std"))
        lk = self.likelihood_fit
        out["friction.likelihood.grid_step"] = lk.step if lk else nan
        out["friction.likelihood.velocity_threshold"] = lk.velocity_threshold if lk else nan
        out["friction.likelihood.n_observed"] = lk.n_observed if lk else 0
        out["friction.likelihood.angle_span"] = lk.angle_span if lk else nan
        bc = self.bias_correction
        out["friction.likelihood.bias_correction"] = "bootstrap" if bc else "none"
        out["friction.likelihood.bootstrap.seed"] = bc.seed if bc else None
        out["friction.likelihood.bootstrap.factor"] = bc.factor if bc else nan
        out["friction.likelihood.bootstrap.duration"] = bc.duration if bc else nan
        # diagnostics of the correction (no uncertainty of their own): only beside a resolved corrected estimate
        for k in CORRECTED:
            est = self.friction[k] if k in _KEYS else self.likelihood[k]
            on = est.resolved and self.method == "likelihood"
            out[f"friction.likelihood.uncorrected.{k}"] = (bc.fitted[k] if bc else est.value) if on else nan
            out[f"friction.likelihood.bootstrap.{k}"] = bc.bootstrap[k] if bc and on else nan
            out[f"friction.likelihood.bootstrap_truth.{k}"] = bc.bootstrap_truth[k] if bc and on else nan
            # what the bootstrap fit is compared with: the same record's ground-truth fit (paired), or the values it
            # was simulated at (the likelihood's exact-data bias corrected too)
            out[f"friction.likelihood.bootstrap_reference.{k}"] = (
                ("simulated" if k in bc.full else "truth") if bc and on else None)
        return out


def _unresolved(code: Code, reason: str, keys: tuple[str, ...] = _KEYS) -> dict[str, Estimate]:
    return {k: Estimate.unresolved(code, reason) for k in keys}


def _binned_replicates(base: BaseBlockSums, plan: BlockPlan, data: VelocityBins, fit: FrictionFit,
                       min_count: int) -> np.ndarray:
    """(tau0, gamma, omega0) refitted to each replicate's binned means (bins with data in both)."""
    blk = plan.index(base.centres())
    K, nb = plan.count, base.binned.shape[1]
    sums = np.zeros((K, nb * 4))
    np.add.at(sums, blk, base.binned.reshape(base.binned.shape[0], nb * 4))
    edges = data.edges
    # the data's bins (those kept) by their index on the edges
    kept = np.searchsorted(edges, data.v_mean, side="right") - 1
    sem = np.full(nb, np.nan)
    sem[kept] = data.tau_sem
    out = np.full((plan.replicates, 3), np.nan)
    for i, w in enumerate(plan.weights):
        s = (w @ sums).reshape(nb, 4)
        n = s[:, 0]
        ok = (n >= max(min_count, 1)) & np.isfinite(sem)
        if np.count_nonzero(ok) < 4:
            continue
        vb = VelocityBins(edges, s[ok, 1] / n[ok], s[ok, 2] / n[ok], sem[ok], n[ok].astype(int), n[ok].astype(int))
        try:
            f = fit_friction(vb, start=(fit.tau0, max(fit.gamma, 1e-9), fit.omega0))
        except AnalysisError:
            continue
        out[i] = (f.tau0, f.gamma, f.omega0)
    return out


def _binned(fb: FrictionFit | None, fb_err: str | None, bins: VelocityBins, base: BaseBlockSums, plan: BlockPlan,
            grid_tau: np.ndarray, grid_v: np.ndarray, opts: FrictionOptions) -> tuple[dict[str, Estimate], list[str]]:
    notes: list[str] = []
    if fb is None:
        return _unresolved("fit_failed", fb_err or "no binned fit"), notes
    reps = _binned_replicates(base, plan, bins, fb, opts.friction_min_count) if plan.resolved else np.empty((0, 3))
    est = {k: interval(getattr(fb, k), reps[:, j] if reps.size else np.empty(0), plan, positive=(k == "omega0"))
           for j, k in enumerate(_KEYS)}
    vmax = float(bins.v_mean.max())
    if not fb.omega0_resolved:
        why = (f"fit {fb.omega0:.3g} rad/s above the fastest binned velocity {vmax:.3g} rad/s: slips do not reach "
               "the minimum of tau_d")
        est["omega0"] = Estimate.unresolved("at_bound", why, raw=fb.omega0)
        notes.append(f"friction (binned): omega0 not resolved ({why})")
    depth = DEPTH_FACTOR * fb.gamma * min(fb.omega0, vmax)
    if grid_tau.size:
        scatter = float(np.std(grid_tau - fb.tau_d(grid_v)))
        ratio = scatter / depth if depth > 0 else math.inf
        why = (f"the torque scatters by {scatter:.3g} N m about the binned fit, {ratio:.3g} x the weakening depth "
               f"{depth:.3g} N m (> {opts.binned_max_landscape_ratio:g}): the binned means are tau_d(v) + "
               "E[tau_s | v], biased by the landscape")
        for k in _KEYS:
            est[k] = est[k].gate(ratio <= opts.binned_max_landscape_ratio, "model_rejected", why)
    return est, notes


def _gate_likelihood(lik: LikelihoodFit, plan: BlockPlan, vmax: float, landscape_law: str | None,
                     friction_law: str | None, ranges: FitRanges | None = None
                     ) -> tuple[dict[str, Estimate], dict[str, Estimate]]:
    """The likelihood's friction and landscape estimates with their gates (``ranges``: the physical ranges of
    the record, a value outside them is ``at_bound``)."""
    e = lik.errors
    fr = {"tau0": interval_from_err(lik.tau0, e["tau0"], plan),
          "gamma": interval_from_err(lik.gamma, e["gamma"], plan),
          "omega0": interval_from_err(lik.omega0, e["omega0"], plan, positive=True)}
    land = {k: interval_from_err(getattr(lik, k), e[k], plan, positive=True) for k in ("D", "a", "noise_std")}
    if lik.err_method != "sandwich":
        why = "the block sandwich covariance could not be formed (singular information): no honest error bar"
        fr = {k: v.gate(False, "no_uncertainty", why) for k, v in fr.items()}
        land = {k: v.gate(False, "no_uncertainty", why) for k, v in land.items()}
    fr["omega0"] = fr["omega0"].gate(lik.omega0 < vmax, "at_bound",
                                     f"likelihood fit omega0 {lik.omega0:.3g} rad/s above the fastest velocity "
                                     f"{vmax:.3g} rad/s: slips do not reach the minimum of tau_d")
    for k in ("D", "a", "noise_std"):
        val, err = getattr(lik, k), e[k]
        land[k] = land[k].gate(math.isfinite(err) and err <= MAX_RELATIVE_ERROR * val, "at_bound",
                               f"likelihood fit {k} = {val:.3g} +- {err:.3g}: consistent with 0 (the bound), "
                               "not a measurement")
    if ranges is not None:
        for k, why in ranges.violations({k: float(getattr(lik, k)) for k in CORRECTED}).items():
            part = fr if k in fr else land
            part[k] = part[k].gate(False, "at_bound", f"likelihood fit outside the record's physical range: {why}")
    # a strength driven to zero against the other: the landscape's std sqrt(D/a) against the noise, the noise
    # against the landscape's innovation per grid step sqrt(2 D h)
    land_sd, innov = math.sqrt(lik.D / lik.a), math.sqrt(2 * lik.D * lik.step)
    if land_sd < MIN_STRENGTH_RATIO * lik.noise_std:
        why = (f"likelihood fit: the landscape's std sqrt(D/a) = {land_sd:.3g} N m is below {MIN_STRENGTH_RATIO:g} x "
               f"the estimator noise {lik.noise_std:.3g} N m: D driven to its bound 0 (no landscape resolved)")
        land["D"] = land["D"].gate(False, "at_bound", why)
        land["a"] = land["a"].gate(False, "at_bound", why)
    if lik.noise_std < MIN_STRENGTH_RATIO * innov:
        why = (f"likelihood fit: the estimator noise {lik.noise_std:.3g} N m is below {MIN_STRENGTH_RATIO:g} x the "
               f"landscape's innovation per grid step {innov:.3g} N m: driven to its bound 0")
        land["noise_std"] = land["noise_std"].gate(False, "at_bound", why)
    if _on_ridge(lik):
        why = (f"the likelihood fit ran to the a -> 0 ridge (a = {lik.a:.3g} 1/rad: fewer than "
               f"{MIN_FIT_CORRELATION_ANGLES:g} correlation angles in its {lik.angle_span:.3g} rad; tau0 "
               f"{lik.tau0:.4g} N m trades against the landscape's level): a bound, not a measurement")
        fr = {k: Estimate.unresolved("at_bound", why, raw=getattr(lik, k)) for k in _KEYS}
        land = {k: Estimate.unresolved("at_bound", why, raw=getattr(lik, k)) for k in ("D", "a", "noise_std")}
    if landscape_law is not None and landscape_law not in ("ou", "none"):
        why = (f"the likelihood models an OU landscape, the record's scene has landscape law {landscape_law!r}: "
               f"its fit (tau0 {lik.tau0:.4g} N m, gamma {lik.gamma:.4g} N m s/rad, omega0 {lik.omega0:.4g} rad/s, "
               f"D {lik.D:.3g}, a {lik.a:.3g}) is not promoted; see friction.binned.* and stochastic_torque.*")
        fr = {k: Estimate.unresolved("wrong_landscape", why, raw=getattr(lik, k)) for k in _KEYS}
        land = {k: Estimate.unresolved("wrong_landscape", why, raw=getattr(lik, k)) for k in ("D", "a", "noise_std")}
    elif friction_law is not None and friction_law != "log":
        why = f"the likelihood fits the log friction law, the record's scene has friction law {friction_law!r}"
        fr = {k: Estimate.unresolved("model_rejected", why, raw=getattr(lik, k)) for k in _KEYS}
    return fr, land


def run_friction(point: FrictionPoint, bins: VelocityBins, base: BaseBlockSums, plan: BlockPlan, *,
                 grid_tau: np.ndarray, grid_v: np.ndarray, lik_data: LikelihoodData | None, inertia: float,
                 opts: FrictionOptions, landscape_law: str | None = None,
                 friction_law: str | None = None) -> FrictionResult:
    """The friction stage's estimates: ``point``'s fits with their uncertainties and gates.

    Parameters
    ----------
    point : FrictionPoint
        From :func:`friction_point`.
    bins : VelocityBins
        Binned mean torque of the slip samples.
    base : BaseBlockSums
        The same sums per base block (for the bootstrap).
    plan : BlockPlan
    grid_tau, grid_v : ndarray
        Torque (N m) and velocity (rad/s) on the angle grid (the binned fit's validity).
    lik_data : LikelihoodData or None
        The likelihood grid.
    inertia : float
        kg m^2.
    opts : FrictionOptions
    landscape_law, friction_law : str or None
        The scene's laws when the bag carries its scene.
    """
    notes = list(point.notes)
    binned, bn = _binned(point.binned_fit, point.binned_error, bins, base, plan, grid_tau, grid_v, opts)
    notes += bn
    vmax = lik_data.v_max if lik_data is not None else 0.0
    tau_d = point.tau_d_fit(bins, vmax, landscape_law)
    raw, lik = point.raw_fit, point.likelihood_fit
    if raw is None or lik is None or lik_data is None:
        code, why = point.absent or ("not_computed", "no likelihood fit")
        return FrictionResult(binned, "binned", binned, _unresolved(code, why, ("D", "a", "noise_std")),
                              point.binned_fit, None, tau_d, None, tuple(notes))
    if plan.resolved:
        ftau, fv, fphi = _thin(lik_data, point.m, opts.friction_max_points)
        raw = likelihood_errors(raw, ftau, fv, inertia=inertia, block_index=plan.index(fphi))
        bc = point.bias_correction
        lik = replace(lik, errors=bc.combine(raw.errors) if bc else raw.errors, hessian_errors=raw.hessian_errors,
                      err_method=raw.err_method)
    ranges = fit_ranges(lik_data, lik, point.m, opts.friction_max_points)
    fr, land = _gate_likelihood(lik, plan, vmax, landscape_law, friction_law, ranges)
    return FrictionResult(fr, "likelihood", binned, land, point.binned_fit, lik, tau_d, point.bias_correction,
                          tuple(notes))


def _start(fb: FrictionFit | None) -> dict[str, float] | None:
    """The binned fit as the likelihood's start, unless its omega0 is at a bound (an absurd start leads the
    simplex to the a -> 0 ridge); None: the likelihood's own start from the data."""
    if fb is None or not fb.omega0_resolved:
        return None
    return {"tau0": fb.tau0, "gamma": max(fb.gamma, 1e-6), "omega0": fb.omega0}

