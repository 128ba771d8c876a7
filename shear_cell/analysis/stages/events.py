"""Stage: slip-event statistics (rate per angle, duration and size distributions) with uncertainties.

For the durations (s) and sizes (rad): mean, median, the Weibull fit of the
peak (mode, mean, shape; :mod:`shear_cell.analysis.weibull`), the mode of
the log-binned PDF (:func:`shear_cell.analysis.peak.log_mode`) and the
power-law exponent of the tail (Clauset-Shalizi-Newman,
:mod:`shear_cell.analysis.powerlaw`). Uncertainties: block bootstrap, each
event in the block of its start angle (events within one correlation angle
are not independent); each replicate refits with its events weighted by
their block's multiplicity (the exponent at the data's xmin, the log-mode
with the data's kernel width h). The log-mode's replicates are a smoothed
bootstrap: each event's ln x is also jittered by N(0, (LOG_MODE_JITTER h)^2)
in every replicate. The mode of a kernel density is an argmax, and a plain
bootstrap of it keeps the sample's own spurious local peaks (every replicate
reuses the same points), so its spread is too narrow (Romano, Ann. Statist.
16, 629 (1988), resamples from a smoother density instead); the jitter draws
the replicates from the density smoothed by LOG_MODE_JITTER h, and the basic
bootstrap interval's centring then takes the extra smoothing's bias out
again. Calibration (``bench/bench_calibration.py``, events case): coverage
of the 95 % interval 83 % -> 91 % at 30 correlation angles. Gates: fewer than ``min_events`` events
-> ``few_events``; the exponent only when the tail holds
``powerlaw_min_tail`` events and the power law beats every alternative
(exponential, lognormal, Weibull) by Vuong's test at ``vuong_p``, else
``model_rejected`` with the likelihood ratios in the reason.
"""
from __future__ import annotations

from contextlib import suppress
from dataclasses import dataclass

import numpy as np

from shear_cell.analysis.option_fields import chain_post_init, is_int, is_pos, option, require
from shear_cell.analysis.peak import log_bandwidth, log_mode
from shear_cell.analysis.powerlaw import PowerLawFit, fit_power_law, power_law_preferred, tail_exponent
from shear_cell.analysis.results import Estimate
from shear_cell.analysis.torque_pdf import histogram_density
from shear_cell.analysis.uncertainty import BlockPlan, interval
from shear_cell.analysis.weibull import WeibullFit, fit_weibull
from shear_cell.errors import AnalysisError
from shear_cell.statistics import SlipEvents

__all__ = ["EventOptions", "EventStatistics", "EventsResult", "run_events"]

_ESTIMATES = ("mean", "median", "peak_mode", "peak_mean", "weibull_shape", "log_mode", "exponent")
#: the log-mode's smoothed bootstrap jitters ln x by this many kernel widths (see the module docstring)
LOG_MODE_JITTER = 1.5
#: mixed into the plan's seed for the jitter stream (one seeded Generator per statistic, reproducible)
_JITTER_STREAM = 0x10C40DE


@dataclass(frozen=True)
class EventOptions:
    """Options of the slip-event statistics."""

    event_bins: int = option(30, "log bins of the duration / size PDFs")
    min_events: int = option(20, "fewest slip events for their statistics")
    powerlaw_min_tail: int = option(50, "smallest tail of the power-law fit (events >= xmin)")
    vuong_p: float = option(0.1, "an exponent is reported only when the power law beats the exponential, "
                            "lognormal and Weibull tails with Vuong p below this")
    weibull_lower: float = option(0.0, "the Weibull peak fit uses durations (s) and sizes (rad) >= this")

    def __post_init__(self) -> None:
        require(self, "event_bins", is_int(self.event_bins, 2), "an integer >= 2")
        require(self, "min_events", is_int(self.min_events, 5), "an integer >= 5")
        require(self, "powerlaw_min_tail", is_int(self.powerlaw_min_tail, 2), "an integer >= 2")
        require(self, "vuong_p", is_pos(self.vuong_p) and self.vuong_p < 1, "a p-value in (0, 1)")
        require(self, "weibull_lower", is_pos(self.weibull_lower, allow_zero=True), "a value >= 0")
        chain_post_init(self, EventOptions)


@dataclass(frozen=True)
class EventStatistics:
    """Distribution of one event quantity (durations in s or sizes in rad).

    Attributes
    ----------
    edges, density : ndarray
        Log-binned histogram (figures).
    power_law, weibull : fit or None
        The raw fits (figures only when the matching estimate is resolved).
    estimates : dict of Estimate
        ``mean``, ``median``, ``peak_mode``, ``peak_mean`` (Weibull), ``weibull_shape``,
        ``log_mode``, ``exponent``.
    """

    edges: np.ndarray
    density: np.ndarray
    power_law: PowerLawFit | None
    weibull: WeibullFit | None
    estimates: dict[str, Estimate]

    @property
    def log_mode(self) -> float:
        """Peak of the log-binned PDF (NaN when not resolved)."""
        return self.estimates["log_mode"].value

    def flat(self, key: str) -> dict[str, object]:
        """``key.<estimate>`` (with _err, _ci, validity), ``key.xmin``, ``key.n_tail``, ``key.lr_vs_*``."""
        out: dict[str, object] = {}
        for name in _ESTIMATES:
            out.update(self.estimates[name].flat(f"{key}.{name}"))
        pl = self.power_law
        out[f"{key}.xmin"] = pl.xmin if pl else float("nan")
        out[f"{key}.n_tail"] = pl.n_tail if pl else 0
        for c in (pl.comparisons if pl else ()):
            out[f"{key}.lr_vs_{c.alternative}"] = c.normalized
            out[f"{key}.lr_vs_{c.alternative}_p"] = c.p
        return out


@dataclass(frozen=True)
class EventsResult:
    """Slip events and their statistics.

    Attributes
    ----------
    events : SlipEvents
    rate : Estimate
        Events per rad of plate travel (1/rad).
    durations, sizes : EventStatistics
    release_threshold, sample_period : float
        rad/s, s.
    """

    events: SlipEvents
    rate: Estimate
    durations: EventStatistics
    sizes: EventStatistics
    release_threshold: float
    sample_period: float

    def flat(self) -> dict[str, object]:
        """results.json entries (``events.*``)."""
        out: dict[str, object] = {"events.count": len(self.events),
                                  "events.velocity_threshold": self.events.velocity_threshold,
                                  "events.release_threshold": self.release_threshold,
                                  "events.sample_period": self.sample_period}
        out.update(self.rate.flat("events.rate"))
        out.update(self.durations.flat("events.duration"))
        out.update(self.sizes.flat("events.size"))
        return out


def _weighted_median(xs: np.ndarray, ws: np.ndarray) -> float:
    c = np.cumsum(ws)
    if c[-1] <= 0:
        return float("nan")
    return float(xs[int(np.searchsorted(c, 0.5 * c[-1]))])


def _statistics(x: np.ndarray, blocks: np.ndarray, plan: BlockPlan, opts: EventOptions,
                label: str) -> EventStatistics:
    x = np.asarray(x, dtype=float)
    ok = np.isfinite(x) & (x > 0)
    x, blocks = x[ok], blocks[ok]
    n = x.size
    if n < opts.min_events:
        e = Estimate.unresolved("few_events", f"{label}: {n} events, need >= {opts.min_events}")
        edges, dens = histogram_density(x, bins=opts.event_bins, log=True) if n else (np.empty(0), np.empty(0))
        return EventStatistics(edges, dens, None, None, dict.fromkeys(_ESTIMATES, e))
    edges, dens = histogram_density(x, bins=opts.event_bins, log=True)
    values: dict[str, float] = {"mean": float(x.mean()), "median": float(np.median(x))}
    wb: WeibullFit | None = None
    pl: PowerLawFit | None = None
    fail: dict[str, Estimate] = {}
    try:
        wb = fit_weibull(x, lower=opts.weibull_lower)
        values.update(peak_mode=wb.mode, peak_mean=wb.mean, weibull_shape=wb.shape)
    except AnalysisError as err:
        for k in ("peak_mode", "peak_mean", "weibull_shape"):
            fail[k] = Estimate.unresolved("few_events", f"{label} Weibull: {err}")
    try:
        bw = log_bandwidth(x)
        values["log_mode"] = log_mode(x, bandwidth=bw)
    except AnalysisError as err:
        bw = float("nan")
        fail["log_mode"] = Estimate.unresolved("fit_failed", f"{label} log-mode: {err}")
    try:
        pl = fit_power_law(x, min_tail=min(opts.powerlaw_min_tail, n))
        values["exponent"] = pl.alpha
    except AnalysisError as err:
        fail["exponent"] = Estimate.unresolved("few_events", f"{label} power law: {err}")
    reps = {k: np.full(plan.replicates, np.nan) for k in values}
    jitter = np.random.default_rng([plan.seed, _JITTER_STREAM, 0 if label == "durations" else 1])
    order = np.argsort(x)
    xs = x[order]
    for i, w in enumerate(plan.weights):
        we = w[blocks]
        if we.sum() <= 0:
            continue
        reps["mean"][i] = float(np.sum(we * x) / we.sum())
        reps["median"][i] = _weighted_median(xs, we[order])
        if wb is not None:
            with suppress(AnalysisError):
                r = fit_weibull(x, lower=opts.weibull_lower, weights=we)
                reps["peak_mode"][i], reps["peak_mean"][i], reps["weibull_shape"][i] = r.mode, r.mean, r.shape
        if "log_mode" in values:
            with suppress(AnalysisError):
                xj = x * np.exp(LOG_MODE_JITTER * bw * jitter.standard_normal(x.size))
                reps["log_mode"][i] = log_mode(xj, weights=we, bandwidth=bw)
        if pl is not None:
            reps["exponent"][i] = tail_exponent(x, pl.xmin, we)
    est: dict[str, Estimate] = dict(fail)
    for k, v in values.items():
        est[k] = interval(v, reps[k], plan, positive=True)
    if wb is not None and wb.shape <= 1:
        est["peak_mode"] = est["peak_mode"].gate(False, "model_rejected",
                                                 f"{label}: Weibull shape {wb.shape:.3g} <= 1, the density has "
                                                 "no interior peak (mode at 0)")
    if pl is not None:
        if pl.n_tail < opts.powerlaw_min_tail:
            est["exponent"] = Estimate.unresolved("few_events", f"{label} power law: tail of {pl.n_tail} events "
                                                  f">= xmin {pl.xmin:.3g}, need >= {opts.powerlaw_min_tail}",
                                                  raw=pl.alpha)
        else:
            ok_pl, why = power_law_preferred(pl, opts.vuong_p)
            est["exponent"] = est["exponent"].gate(
                ok_pl, "model_rejected", f"{label}: the tail (>= {pl.xmin:.3g}, {pl.n_tail} events) is not a "
                f"power law preferred to every alternative at Vuong p < {opts.vuong_p:g} ({why}); fitted exponent "
                f"{pl.alpha:.3g} not reported")
    return EventStatistics(edges, dens, pl, wb, {k: est[k] for k in _ESTIMATES})


def run_events(events: SlipEvents, plan: BlockPlan, opts: EventOptions, *, release_threshold: float,
               sample_period: float) -> EventsResult:
    """The event stage: rate, duration and size statistics of ``events`` with the plan's blocks."""
    blocks = plan.index(events.phi_start)
    n = len(events)
    if plan.resolved and plan.span > 0:
        nb = np.bincount(blocks, minlength=plan.count).astype(float)
        rate = interval(n / plan.span, plan.weights @ nb / plan.span, plan, positive=n > 0)
        if n < opts.min_events:
            rate = rate.gate(False, "few_events", f"{n} slip events, need >= {opts.min_events}")
    else:
        rate = interval(n / plan.span if plan.span > 0 else float("nan"), np.empty(0), plan)
    return EventsResult(events, rate, _statistics(events.duration, blocks, plan, opts, "durations"),
                        _statistics(events.size, blocks, plan, opts, "sizes"), release_threshold, sample_period)
