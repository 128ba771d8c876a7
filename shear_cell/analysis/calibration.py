"""Calibration of the reported uncertainties against known truth: synthetic records and coverage.

Each *case* simulates a record whose truth is known in closed form, runs the
analysis stage that estimates it (the same code the pipeline runs), and
returns one :class:`~shear_cell.analysis.results.Estimate` per quantity.
:func:`coverage` then says, over many seeds, how often the reported
interval ``X_ci`` covers the truth and how large the errors are against
the reported ``X_err``. ``bench/bench_calibration.py`` runs these (and the
full pipeline on simulated scenes) at two record lengths;
``test/test_calibration.py`` runs a short version.

Cases (``record`` = the record's length in correlation angles 1/a):

``landscape``
    a Gamma(r) series with correlation exp(-a |dphi|) on a uniform angle
    grid (the ``gamma`` landscape law: the sum of 2 r squared OU
    components of rate a / 2): torque mean, std, skewness 2/sqrt(r), Gamma
    shape r, phi_c = 1/a, amplitude 1, Z_M shapes r(M) (Kotz, exact for this
    correlation), spectrum D = var a and a, std;
``events``
    slip events at the angles of an inhomogeneous Poisson process whose
    rate, durations (Weibull) and sizes (Pareto) follow one OU process in
    angle through a Gaussian copula (events within a correlation angle are
    alike, as on a landscape): rate per rad, mean, median, Weibull mode,
    mean and shape, log-mode of the durations, power-law exponent of the sizes;
``likelihood``
    torque = tau_d(v) + OU landscape + white noise on a grid, with a
    velocity independent of the landscape (inertia 0: the likelihood's
    model holds exactly): tau0, gamma, omega0, D, a.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats
from scipy.signal import lfilter
from scipy.special import gamma as gamma_fn

from shear_cell.analysis.friction_fit import fit_friction_likelihood, log_friction
from shear_cell.analysis.options import AnalysisOptions
from shear_cell.analysis.results import Estimate
from shear_cell.analysis.stages.correlation import correlation_point, run_correlation
from shear_cell.analysis.stages.events import run_events
from shear_cell.analysis.stages.landscape import spectrum_estimates
from shear_cell.analysis.stages.sum_variable import run_sum_variable
from shear_cell.analysis.stages.torque import moments_with_uncertainty
from shear_cell.analysis.sum_variable import kotz_shape
from shear_cell.analysis.uncertainty import BlockPlan, interval_from_err, plan_for
from shear_cell.errors import AnalysisError, ParameterError
from shear_cell.statistics import SlipEvents

__all__ = ["CASES", "Coverage", "Trial", "coverage", "events_case", "landscape_case", "likelihood_case",
           "ou_series"]


@dataclass(frozen=True)
class Trial:
    """One seed of one case: the estimates and the truth of each quantity."""

    estimates: dict[str, Estimate]
    truth: dict[str, float]


@dataclass(frozen=True)
class Coverage:
    """Coverage of one quantity over seeds.

    Attributes
    ----------
    quantity : str
    seeds : int
        Trials run.
    resolved : int
        Trials where the estimate was resolved (the others say why: ``codes``).
    covered : float
        Fraction of the resolved trials whose interval contains the truth.
    mean_z : float
        Mean of (X - truth) / X_err over the resolved trials (bias against the reported error).
    rms_z : float
        Root mean square of (X - truth) / X_err (1 for honest errors).
    codes : dict
        Validity code -> count for the unresolved trials.
    """

    quantity: str
    seeds: int
    resolved: int
    covered: float
    mean_z: float
    rms_z: float
    codes: dict[str, int]


def coverage(trials: Sequence[Trial]) -> list[Coverage]:
    """Coverage, mean and rms standardized error of every quantity of ``trials``."""
    if not trials:
        return []
    out = []
    for q in trials[0].estimates:
        hits, zs = [], []
        codes: dict[str, int] = {}
        for tr in trials:
            e, t = tr.estimates[q], tr.truth[q]
            if not e.resolved:
                c = e.validity.code or "?"
                codes[c] = codes.get(c, 0) + 1
                continue
            hits.append(e.ci[0] <= t <= e.ci[1])
            zs.append((e.value - t) / e.err if e.err > 0 else math.inf)
        z = np.asarray(zs, dtype=float)
        zf = z[np.isfinite(z)]
        out.append(Coverage(q, len(trials), len(hits), float(np.mean(hits)) if hits else math.nan,
                            float(zf.mean()) if zf.size else math.nan,
                            float(np.sqrt(np.mean(zf * zf))) if zf.size else math.nan, codes))
    return out


def ou_series(n: int, step: float, a: float, var: float, rng: np.random.Generator) -> np.ndarray:
    """An OU process in angle (exact AR(1) update), stationary start: n points every ``step`` rad."""
    rho = math.exp(-a * step)
    e = rng.standard_normal(n) * math.sqrt(var * (1 - rho * rho))
    e[0] = rng.standard_normal() * math.sqrt(var)
    out: np.ndarray = lfilter([1.0], [1.0, -rho], e)
    return out


def _plan(phi: np.ndarray, x: np.ndarray, step: float, opts: AnalysisOptions, seed: int) -> BlockPlan:
    try:
        pc = correlation_point(x, step, opts).phi_c
    except AnalysisError:
        pc = math.nan
    return plan_for(float(phi[0]), float(phi[-1]), pc, opts, seed)


def landscape_case(seed: int, *, record: float, shape: float = 10.0, a: float = 1.0, mean: float = 0.1,
                   points_per_corr: int = 50, M: tuple[int, ...] = (1, 16, 64),
                   options: AnalysisOptions | None = None) -> Trial:
    """A Gamma(shape) series with correlation exp(-a dphi), ``record`` correlation angles long (module docstring)."""
    if not (2 * shape == int(2 * shape) and shape > 0):
        raise ParameterError("calibration.shape", shape, "a multiple of 0.5 (2 shape OU components)")
    opts = options or AnalysisOptions(M=M)
    rng = np.random.default_rng(seed)
    step = 1.0 / (a * points_per_corr)
    n = int(record * points_per_corr)
    comps = np.array([ou_series(n, step, a / 2, 1.0, rng) for _ in range(int(2 * shape))])
    scale = mean / shape
    x = 0.5 * scale * np.sum(comps ** 2, axis=0)          # sum of 2r N(0,1)^2 / 2 ~ Gamma(r, 1)
    phi = np.arange(n) * step
    plan = _plan(phi, x, step, opts, seed)
    mom = moments_with_uncertainty(x, phi, plan, min_points=10, bins=opts.bins)
    est: dict[str, Estimate] = {"torque.mean": mom.mean, "torque.std": mom.std, "torque.skewness": mom.skewness,
                                "torque.gamma_shape": mom.gamma_shape}
    var = shape * scale * scale
    truth = {"torque.mean": mean, "torque.std": math.sqrt(var), "torque.skewness": 2 / math.sqrt(shape),
             "torque.gamma_shape": shape}
    try:
        point = correlation_point(x, step, opts)
        corr = run_correlation(x, step, plan, opts, point)
        est["autocorrelation.phi_c"] = corr.phi_c
        sv = run_sum_variable(x, step, plan, corr, opts)
        rM = kotz_shape(shape, math.exp(-a * step), np.asarray(sv.M))
        for j, m in enumerate(sv.M):
            est[f"sum_variable.measured_r[M={m}]"] = sv.measured_r.items[j] if sv.measured_r.resolved else \
                Estimate.unresolved(sv.measured_r.validity.code or "fit_failed", sv.measured_r.validity.reason or "")
            est[f"sum_variable.kotz_r[M={m}]"] = sv.kotz_r.items[j] if sv.kotz_r.resolved else \
                Estimate.unresolved(sv.kotz_r.validity.code or "fit_failed", sv.kotz_r.validity.reason or "")
            truth[f"sum_variable.measured_r[M={m}]"] = truth[f"sum_variable.kotz_r[M={m}]"] = float(np.ravel(rM)[j])
    except AnalysisError as err:
        est["autocorrelation.phi_c"] = Estimate.unresolved("fit_failed", str(err))
    truth["autocorrelation.phi_c"] = 1 / a
    try:
        D, aa, sd, _, _ = spectrum_estimates(x, step, plan, nperseg=opts.welch_nperseg, k_max=math.pi / step / 5)
    except AnalysisError as err:
        D = aa = sd = Estimate.unresolved("fit_failed", str(err))
    est.update({"stochastic_torque.D": D, "stochastic_torque.a": aa, "stochastic_torque.std": sd})
    truth.update({"stochastic_torque.D": var * a, "stochastic_torque.a": a, "stochastic_torque.std": math.sqrt(var)})
    return Trial(est, truth)


def events_case(seed: int, *, record: float, per_corr: float = 20.0, a: float = 1.0, sigma: float = 1.0,
                weibull: tuple[float, float] = (2.5, 0.6), pareto: tuple[float, float] = (2.5, 0.01),
                options: AnalysisOptions | None = None) -> Trial:
    """Correlated slip events, ``record`` correlation angles long, ``per_corr`` events per correlation angle.

    One OU process U(phi) (unit variance, rate a) modulates the event rate
    (``exp(sigma U - sigma^2 / 2)`` times the mean rate) and, through the
    Gaussian copula q = Phi(U - sigma) (uniform over the events, whose U is
    N(sigma, 1) because the rate weighs them), sets each event's duration (Weibull(k, l):
    mode l ((k-1)/k)^(1/k), mean l Gamma(1 + 1/k), median l ln2^(1/k),
    log-mode l) and size (Pareto(alpha, xmin)).
    """
    opts = options or AnalysisOptions()
    rng = np.random.default_rng(seed)
    span = record / a
    step = 0.01 / a
    n = int(span / step) + 1
    u = ou_series(n, step, a, 1.0, rng)
    phi_grid = np.arange(n) * step
    rate0 = per_corr * a
    lam = rate0 * np.exp(sigma * u - sigma * sigma / 2)
    counts = rng.poisson(lam * step)
    idx = np.repeat(np.arange(n), counts)
    phi = phi_grid[idx] + rng.uniform(0, step, idx.size)
    order = np.argsort(phi)
    phi, idx = phi[order], idx[order]
    q = stats.norm.cdf(u[idx] - sigma)       # U at an event is N(sigma, 1) (rate-weighted): q is uniform
    q = np.clip(q, 1e-12, 1 - 1e-12)
    k, scale = weibull
    alpha, xmin = pareto
    dur = scale * (-np.log1p(-q)) ** (1 / k)
    size = xmin * (1 - q) ** (-1 / (alpha - 1))
    z = np.zeros(idx.size)
    ev = SlipEvents.from_columns([phi, dur, size, z, z, phi, z, z], 0.0)
    plan = plan_for(0.0, span, 1.0 / a, opts, seed)
    res = run_events(ev, plan, opts, release_threshold=0.0, sample_period=1e-3)
    d, s = res.durations.estimates, res.sizes.estimates
    est = {"events.rate": res.rate, "events.duration.mean": d["mean"], "events.duration.median": d["median"],
           "events.duration.peak_mode": d["peak_mode"], "events.duration.peak_mean": d["peak_mean"],
           "events.duration.weibull_shape": d["weibull_shape"], "events.duration.log_mode": d["log_mode"],
           "events.size.exponent": s["exponent"]}
    truth = {"events.rate": rate0, "events.duration.mean": scale * gamma_fn(1 + 1 / k),
             "events.duration.median": scale * math.log(2) ** (1 / k),
             "events.duration.peak_mode": scale * ((k - 1) / k) ** (1 / k),
             "events.duration.peak_mean": scale * gamma_fn(1 + 1 / k), "events.duration.weibull_shape": k,
             "events.duration.log_mode": scale, "events.size.exponent": alpha}
    return Trial(est, truth)


def likelihood_case(seed: int, *, record: float, a: float = 2.0, D: float = 4e-4, tau0: float = 0.2,
                    gamma: float = 0.5, omega0: float = 0.01, noise: float = 2e-4, step: float = 1e-3,
                    options: AnalysisOptions | None = None) -> Trial:
    """tau = tau_d(v) + OU(phi) + white noise with an exogenous velocity, ``record`` correlation angles long."""
    opts = options or AnalysisOptions()
    rng = np.random.default_rng(seed)
    n = int(record / (a * step))
    cycle = np.concatenate([np.sin(np.linspace(0, np.pi, 40)) * 0.035, np.zeros(5)])
    v = np.resize(cycle, n) * rng.uniform(0.7, 1.1, n // cycle.size + 1).repeat(cycle.size)[:n]
    tau = log_friction(v, tau0, gamma, omega0) + ou_series(n, step, a, D / a, rng) + noise * rng.standard_normal(n)
    phi = np.arange(n) * step
    plan = plan_for(0.0, float(phi[-1]), 1.0 / a, opts, seed)
    truth = {"friction.tau0": tau0, "friction.gamma": gamma, "friction.omega0": omega0,
             "stochastic_torque.likelihood.D": D, "stochastic_torque.likelihood.a": a}
    try:
        fit = fit_friction_likelihood(tau, v, step=step, inertia=0.0, velocity_threshold=1e-3,
                                      block_index=plan.index(phi) if plan.resolved else None)
    except AnalysisError as err:
        e = Estimate.unresolved("fit_failed", str(err))
        return Trial(dict.fromkeys(truth, e), truth)
    est = {"friction.tau0": interval_from_err(fit.tau0, fit.errors["tau0"], plan),
           "friction.gamma": interval_from_err(fit.gamma, fit.errors["gamma"], plan),
           "friction.omega0": interval_from_err(fit.omega0, fit.errors["omega0"], plan, positive=True),
           "stochastic_torque.likelihood.D": interval_from_err(fit.D, fit.errors["D"], plan, positive=True),
           "stochastic_torque.likelihood.a": interval_from_err(fit.a, fit.errors["a"], plan, positive=True)}
    return Trial(est, truth)


#: case name -> function(seed, record=...) -> Trial
CASES: dict[str, Callable[..., Trial]] = {"landscape": landscape_case, "events": events_case,
                                         "likelihood": likelihood_case}
