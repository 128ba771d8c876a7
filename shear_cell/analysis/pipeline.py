"""The offline analysis: encoder angles (arrays or a rosbag2 bag) -> every statistic.

Streaming in two layers. Per-sample work (torque estimator, slip detector,
velocity histogram, velocity-binned torque sums, stationary points,
resampling) runs chunk by chunk with bounded state, so memory does not
grow with the bag's duration. What is kept is the series on the plate-angle
grid (torque and velocity, 16 bytes per grid step: 16 MB per 1000 rad at
1 mrad) and the event list; the angle statistics (PDF, autocorrelation,
sum variable, spectrum) are computed from it at the end.

The torque comes from :class:`shear_cell.estimator.StreamingTorqueEstimator`,
the code the ``torque_estimator`` node runs.
"""
from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field, is_dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from shear_cell.analysis.autocorrelation import AutocorrelationFit, autocorrelation, fit_exponential_decay
from shear_cell.analysis.bootstrap import CORRECTED, BiasCorrection, BootstrapCorrector, corrector_for
from shear_cell.analysis.friction_fit import (
    BinnedMeans,
    FrictionFit,
    LikelihoodFit,
    fit_friction,
    fit_friction_likelihood,
)
from shear_cell.analysis.options import AnalysisOptions
from shear_cell.analysis.peak import log_mode
from shear_cell.analysis.powerlaw import PowerLawFit, fit_power_law
from shear_cell.analysis.spectrum import SpectrumFit, angle_spectrum, fit_ou_spectrum
from shear_cell.analysis.sum_variable import SumVariable, sum_variable
from shear_cell.analysis.torque_pdf import TorquePDF, histogram_density, torque_pdf
from shear_cell.analysis.velocity import StreamingVelocityHistogram, VelocityPDF
from shear_cell.analysis.weibull import WeibullFit, fit_weibull
from shear_cell.errors import AnalysisError, ParameterError
from shear_cell.estimator import StreamingAngleResampler, StreamingTorqueEstimator, TorqueEstimate
from shear_cell.statistics import SlipEvents, StreamingSlipDetector
from shear_cell.statistics.threshold import velocity_noise_floor

__all__ = [
    "AnalysisResults",
    "EventStatistics",
    "analyze_arrays",
    "analyze_bag",
    "analyze_chunks",
    "write_results_json",
]

ENCODER_TOPIC = "/encoder/joint_states"
#: the likelihood grid step is at least (estimator smoothing length in angle) / this
FRICTION_SMOOTHING_STEPS = 8
#: the likelihood is used for stick-slip records with at least this many slip events
MIN_EVENTS_LIKELIHOOD = 10


def estimator_wavenumber_limit(rate: float, window: int, polyorder: int, v: np.ndarray) -> float:
    """Largest angle wavenumber (rad^-1) the torque estimate resolves: 0.3 * 2 pi f_c / v_90.

    f_c ~ rate (polyorder + 1) / (3.2 window - 4.6) is the -3 dB frequency of
    the SG smoother (Schafer, IEEE Signal Proc. Mag. 28, 111 (2011)); at
    plate velocity v a time frequency f maps to the wavenumber 2 pi f / v.
    v_90 is the 90th percentile of the grid velocities.
    """
    f_c = rate * (polyorder + 1) / (3.2 * window - 4.6)
    v90 = float(np.percentile(v, 90)) if v.size else 0.0
    return 0.3 * 2 * np.pi * f_c / v90 if v90 > 0 else float("inf")


@dataclass(frozen=True)
class TorqueSummary:
    """Moments of a recorded torque topic (geometry_msgs/WrenchStamped torque.z, N m), sampled in time.

    Attributes: topic, n, mean (N m), std (N m), skewness, gamma_shape (MLE; NaN if a value is <= 0).
    """

    topic: str
    n: int
    mean: float
    std: float
    skewness: float
    gamma_shape: float


def summarize_torque_chunks(chunks: Iterable[np.ndarray], topic: str = "") -> TorqueSummary:
    """Streaming moments and Gamma MLE shape of torque samples (N m), bounded memory."""
    from shear_cell.statistics.rolling import gamma_shape_from_log_ratio

    n, c = 0, None
    s1 = s2 = s3 = slog = 0.0
    nonpos = 0
    for x in chunks:
        x = np.asarray(x, dtype=float)
        x = x[np.isfinite(x)]
        if x.size == 0:
            continue
        if c is None:
            c = float(x[0])
        d = x - c
        n += x.size
        s1 += float(d.sum()); s2 += float((d * d).sum()); s3 += float((d ** 3).sum())
        pos = x > 0
        nonpos += int(x.size - pos.sum())
        slog += float(np.log(x[pos]).sum())
    if n < 2 or c is None:
        raise AnalysisError(f"torque topic {topic}: {n} samples, need >= 2")
    m1 = s1 / n
    var = max(s2 / n - m1 * m1, 0.0)
    m3 = s3 / n - 3 * m1 * s2 / n + 2 * m1 ** 3
    mean = c + m1
    skew = m3 / var ** 1.5 if var > 0 else math.nan
    r = math.nan
    if nonpos == 0 and var > 0:
        sr = math.log(mean) - slog / n
        r = float(gamma_shape_from_log_ratio(sr)) if sr > 0 else math.nan
    return TorqueSummary(topic, n, float(mean), float(math.sqrt(var)), float(skew), r)


@dataclass(frozen=True)
class EventStatistics:
    """Distributions of one event quantity (durations in s or sizes in rad)."""

    edges: np.ndarray
    density: np.ndarray
    power_law: PowerLawFit | None
    weibull: WeibullFit | None
    log_mode: float = float("nan")
    """Peak of the log-binned PDF (mode of log x), see :func:`shear_cell.analysis.peak.log_mode`."""


@dataclass(frozen=True)
class AnalysisResults:
    """Everything the analysis computes (see ``to_flat`` for the results.json keys)."""

    options: AnalysisOptions
    kappa: float
    inertia: float
    rate: float
    velocity_threshold: float
    n_samples: int
    duration: float
    grid_phi: np.ndarray
    grid_tau: np.ndarray
    grid_v: np.ndarray
    grid_tau_s: np.ndarray | None
    torque: TorquePDF | None
    at_detachment: TorquePDF | None
    at_stationary: TorquePDF | None
    stationary_tau: np.ndarray
    autocorrelation: AutocorrelationFit | None
    sum_variable: SumVariable | None
    friction: FrictionFit | None
    spectrum: SpectrumFit | None
    events: SlipEvents
    durations: EventStatistics | None
    sizes: EventStatistics | None
    velocity: VelocityPDF | None
    velocity_mean: float
    scene: dict[str, Any] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    recorded_torque: TorqueSummary | None = None
    tau_s_autocorrelation: AutocorrelationFit | None = None
    friction_binned: FrictionFit | None = None
    likelihood: LikelihoodFit | None = None
    bias_correction: BiasCorrection | None = None

    def to_flat(self) -> dict[str, Any]:
        """Dotted keys (SI units) as written to results.json; NaN where not computable."""
        nan = float("nan")
        out: dict[str, Any] = {}
        tq = self.torque
        out["torque.mean"] = tq.mean if tq else nan
        out["torque.std"] = tq.std if tq else nan
        out["torque.skewness"] = tq.skewness if tq else nan
        out["torque.n"] = tq.n if tq else 0
        for key, pdf in (("torque", tq), ("torque.at_detachment", self.at_detachment),
                         ("torque.at_stationary", self.at_stationary)):
            g = pdf.gamma if pdf else None
            out[f"{key}.gamma_shape"] = g.shape if g else nan
            out[f"{key}.gamma_shape_ci"] = list(g.shape_ci) if g else [nan, nan]
            if key != "torque":
                out[f"{key}.mean"] = pdf.mean if pdf else nan
                out[f"{key}.std"] = pdf.std if pdf else nan
                out[f"{key}.n"] = pdf.n if pdf else 0
        ac = self.autocorrelation
        out["autocorrelation.phi_c"] = ac.phi_c if ac else nan
        out["autocorrelation.phi_c_err"] = ac.phi_c_err if ac else nan
        out["autocorrelation.amplitude"] = ac.amplitude if ac else nan
        sv = self.sum_variable
        out["sum_variable.M"] = sv.M.tolist() if sv else []
        out["sum_variable.ks_to_M1"] = sv.ks_to_M1.tolist() if sv else []
        out["sum_variable.kotz_r"] = sv.kotz_r.tolist() if sv else []
        out["sum_variable.measured_r"] = sv.measured_r.tolist() if sv else []
        out["sum_variable.rho"] = sv.rho if sv else nan
        out["sum_variable.r1"] = sv.r1 if sv else nan
        fr = self.friction
        for k in ("tau0", "gamma", "omega0"):
            ok = fr is not None and (k != "omega0" or fr.omega0_resolved)
            out[f"friction.{k}"] = getattr(fr, k) if ok else nan
            out[f"friction.{k}_err"] = getattr(fr, f"{k}_err") if ok else nan
        out["friction.method"] = fr.method if fr is not None else None
        fb = self.friction_binned
        for k in ("tau0", "gamma", "omega0"):
            ok = fb is not None and (k != "omega0" or fb.omega0_resolved)
            out[f"friction.binned.{k}"] = getattr(fb, k) if ok else nan
            out[f"friction.binned.{k}_err"] = getattr(fb, f"{k}_err") if ok else nan
        lk = self.likelihood
        for k in ("D", "a"):
            out[f"stochastic_torque.likelihood.{k}"] = getattr(lk, k) if lk else nan
            out[f"stochastic_torque.likelihood.{k}_err"] = lk.errors[k] if lk else nan
        out["friction.likelihood.noise_std"] = lk.noise_std if lk else nan
        out["friction.likelihood.grid_step"] = lk.step if lk else nan
        out["friction.likelihood.velocity_threshold"] = lk.velocity_threshold if lk else nan
        out["friction.likelihood.n_observed"] = lk.n_observed if lk else 0
        out["friction.likelihood.angle_span"] = lk.angle_span if lk else nan
        bc = self.bias_correction
        out["friction.likelihood.bias_correction"] = "bootstrap" if bc else "none"
        out["friction.likelihood.bootstrap.seed"] = bc.seed if bc else None
        out["friction.likelihood.bootstrap.factor"] = bc.factor if bc else nan
        out["friction.likelihood.bootstrap.duration"] = bc.duration if bc else nan
        for k in CORRECTED:
            out[f"friction.likelihood.uncorrected.{k}"] = bc.fitted[k] if bc else (getattr(lk, k) if lk else nan)
            out[f"friction.likelihood.bootstrap.{k}"] = bc.bootstrap[k] if bc else nan
            out[f"friction.likelihood.bootstrap_truth.{k}"] = bc.bootstrap_truth[k] if bc else nan
        sp = self.spectrum
        for k in ("D", "a"):
            out[f"stochastic_torque.{k}"] = getattr(sp, k) if sp else nan
            out[f"stochastic_torque.{k}_err"] = getattr(sp, f"{k}_err") if sp else nan
        out["stochastic_torque.std"] = float(np.std(self.grid_tau_s)) if self.grid_tau_s is not None else nan
        acs = self.tau_s_autocorrelation
        out["stochastic_torque.a_from_autocorrelation"] = 1.0 / acs.phi_c if acs and acs.phi_c > 0 else nan
        out["events.count"] = len(self.events)
        out["events.velocity_threshold"] = self.velocity_threshold
        out["events.release_threshold"] = self.velocity_threshold * self.options.release_fraction
        out["events.sample_period"] = 1.0 / self.rate if self.rate > 0 else nan
        for name, st in (("duration", self.durations), ("size", self.sizes)):
            pl = st.power_law if st else None
            wb = st.weibull if st else None
            out[f"events.{name}.exponent"] = pl.alpha if pl else nan
            out[f"events.{name}.exponent_err"] = pl.alpha_err if pl else nan
            out[f"events.{name}.xmin"] = pl.xmin if pl else nan
            for c in (pl.comparisons if pl else ()):
                out[f"events.{name}.lr_vs_{c.alternative}"] = c.normalized
                out[f"events.{name}.lr_vs_{c.alternative}_p"] = c.p
            out[f"events.{name}.peak_mode"] = wb.mode if wb else nan
            out[f"events.{name}.peak_mean"] = wb.mean if wb else nan
            out[f"events.{name}.log_mode"] = st.log_mode if st else nan
            out[f"events.{name}.weibull_shape"] = wb.shape if wb else nan
            arr = self.events.duration if name == "duration" else self.events.size
            out[f"events.{name}.mean"] = float(arr.mean()) if arr.size else nan
            out[f"events.{name}.median"] = float(np.median(arr)) if arr.size else nan
        out["velocity.mean"] = self.velocity_mean
        out["velocity.moving_fraction"] = self.velocity.moving_fraction if self.velocity else nan
        out["analysis.kappa"] = self.kappa
        out["analysis.inertia"] = self.inertia
        out["analysis.rate"] = self.rate
        out["analysis.samples"] = self.n_samples
        out["analysis.duration"] = self.duration
        out["analysis.grid_points"] = int(self.grid_phi.size)
        for k, v in asdict(self.options).items():
            out[f"options.{k}"] = list(v) if isinstance(v, tuple) else v
        rt = self.recorded_torque
        if rt is not None:
            out["recorded_torque.topic"] = rt.topic
            out["recorded_torque.n"] = rt.n
            out["recorded_torque.mean"] = rt.mean
            out["recorded_torque.std"] = rt.std
            out["recorded_torque.skewness"] = rt.skewness
            out["recorded_torque.gamma_shape"] = rt.gamma_shape
        out.update(self.scene)
        out["notes"] = list(self.notes)
        return out


class _Accumulator:
    """Per-sample streaming stage: bounded state, fed with encoder chunks."""

    def __init__(self, kappa: float, inertia: float, rate: float, thr: float, opts: AnalysisOptions) -> None:
        self.est = StreamingTorqueEstimator(kappa, inertia, opts.window, opts.polyorder, rate)
        self.det = StreamingSlipDetector(thr, thr * opts.release_fraction)
        self._runs = 0
        self.grid = StreamingAngleResampler(opts.grid_step, 2)
        self.fgrid = StreamingAngleResampler(opts.friction_grid_step, 2) if opts.friction_method == "likelihood" \
            else None
        self.f_tau: list[np.ndarray] = []
        self.f_v: list[np.ndarray] = []
        self._f_n = 0
        self.vel = StreamingVelocityHistogram(threshold=thr)
        self.fric = BinnedMeans(np.geomspace(max(thr, 1e-9), opts.friction_v_max, opts.friction_bins + 1))
        self.thr = thr
        self.events: list[SlipEvents] = []
        self.g_phi: list[np.ndarray] = []
        self.g_tau: list[np.ndarray] = []
        self.g_v: list[np.ndarray] = []
        self.stat: list[np.ndarray] = []
        self._carry: tuple[float, float, bool, float] | None = None   # t, acc, moving, tau
        self.n = 0
        self.t_first = math.nan
        self.t_last = math.nan
        self.phi_first = math.nan
        self.phi_last = math.nan

    def push(self, t: np.ndarray, theta_d: np.ndarray, phi: np.ndarray) -> None:
        if t.size == 0:
            return
        if self.n == 0:
            self.t_first, self.phi_first = float(t[0]), float(phi[0])
        self.n += t.size
        self.t_last, self.phi_last = float(t[-1]), float(phi[-1])
        self._consume(self.est.push(t, theta_d, phi))

    def finish(self) -> None:
        self._consume(self.est.flush())

    def _consume(self, e: TorqueEstimate) -> None:
        if len(e) == 0:
            return
        self.events.append(self.det.push(e.t, e.phi, e.v, e.tau))
        self.vel.push(e.v)
        moving = self.det.moving
        prev = np.concatenate([[self._carry[2] if self._carry else False], moving[:-1]])
        run = self._runs + np.cumsum(moving & ~prev)
        self._runs = int(run[-1])
        self.fric.push(e.v[moving], e.tau[moving], run[moving])
        g = self.grid.push(e.phi, e.t, e.tau, e.v)
        self.g_phi.append(g.phi)
        self.g_tau.append(g.values[0])
        self.g_v.append(g.values[1])
        if self.fgrid is not None:
            fg = self.fgrid.push(e.phi, e.t, e.tau, e.v)
            self.f_tau.append(fg.values[0])
            self.f_v.append(fg.values[1])
            self._f_n += fg.phi.size
        # stationary points of velocity (phi'' = 0) while slipping; the carry links chunks
        t, acc, tau = e.t, e.acc, e.tau
        if self._carry is not None:
            c = self._carry
            t = np.concatenate([[c[0]], t]); acc = np.concatenate([[c[1]], acc])
            moving = np.concatenate([[c[2]], moving]); tau = np.concatenate([[c[3]], tau])
        i = np.flatnonzero((acc[:-1] * acc[1:] < 0) & moving[:-1] & moving[1:])
        f = acc[i] / (acc[i] - acc[i + 1])
        self.stat.append(tau[i] + f * (tau[i + 1] - tau[i]))
        self._carry = (float(t[-1]), float(acc[-1]), bool(moving[-1]), float(tau[-1]))


def _angle_autocorrelation(x: np.ndarray, step: float, opts: AnalysisOptions) -> AutocorrelationFit:
    """Autocorrelation of ``x`` on the angle grid (``step`` rad) and its exponential fit (phi_c)."""
    max_lag = int(min(round(opts.acf_max_lag / step), x.size - 1))
    return fit_exponential_decay(np.arange(max_lag + 1) * step, autocorrelation(x, max_lag=max_lag),
                                 min_lag=opts.acf_min_lag, min_acf=opts.acf_min_acf)


def _event_stats(x: np.ndarray, opts: AnalysisOptions, label: str, notes: list[str]) -> EventStatistics | None:
    if x.size < 2:
        notes.append(f"{label}: {x.size} events, no distribution")
        return None
    try:
        edges, dens = histogram_density(x, bins=opts.event_bins, log=True)
    except AnalysisError as err:
        notes.append(f"{label}: {err}")
        return None
    pl = wb = None
    try:
        pl = fit_power_law(x, min_tail=min(opts.powerlaw_min_tail, x.size))
    except AnalysisError as err:
        notes.append(f"{label} power law: {err}")
    try:
        wb = fit_weibull(x, lower=opts.weibull_lower)
    except AnalysisError as err:
        notes.append(f"{label} Weibull: {err}")
    try:
        lm = log_mode(x)
    except AnalysisError as err:
        notes.append(f"{label} log-mode: {err}")
        lm = float("nan")
    return EventStatistics(edges, dens, pl, wb, lm)


def _flatten_scene(scene: Any, seed: int | None) -> dict[str, Any]:
    if scene is None:
        return {}
    out: dict[str, Any] = {}

    def walk(prefix: str, obj: Any) -> None:
        if is_dataclass(obj):
            for k, v in asdict(obj).items():
                walk(f"{prefix}.{k}", v)
        elif isinstance(obj, dict):
            for k, v in obj.items():
                walk(f"{prefix}.{k}", v)
        else:
            out[prefix] = list(obj) if isinstance(obj, tuple) else obj

    walk("scene", scene)
    out["scene.seed"] = seed
    return out


def analyze_chunks(chunks: Iterable[tuple[np.ndarray, np.ndarray, np.ndarray]], *, kappa: float,
                   inertia: float, rate: float, options: AnalysisOptions | None = None,
                   resolution: float | None = None, scene: dict[str, Any] | None = None,
                   progress: Callable[[int], None] | None = None,
                   bias_corrector: BootstrapCorrector | None = None) -> AnalysisResults:
    """Analyse encoder samples given as chunks ``(t, theta_d, phi)`` (s, rad, rad).

    Parameters
    ----------
    chunks : iterable of (t, theta_d, phi)
        Encoder samples in time order.
    kappa : float
        Spring stiffness (N m/rad).
    inertia : float
        Moment of inertia (kg m^2).
    rate : float
        Encoder sample rate (Hz).
    options : AnalysisOptions, optional
    resolution : float, optional
        Encoder resolution (rad), for the automatic velocity threshold.
    scene : dict, optional
        Flat ``scene.*`` entries copied into the results.
    progress : callable, optional
        Called with the number of samples processed so far.
    bias_corrector : BootstrapCorrector, optional
        Corrects the likelihood fit by a parametric bootstrap of the
        generative model (``shear_cell.analysis.bootstrap``); None: no correction.
    """
    opts = options or AnalysisOptions()
    if opts.velocity_threshold is not None:
        thr = float(opts.velocity_threshold)
    else:
        res = opts.resolution if opts.resolution is not None else resolution
        if res is None:
            raise ParameterError("analysis.velocity_threshold", None,
                                 "a threshold (rad/s), or an encoder resolution to derive it from "
                                 "(options.resolution or the bag's scene)")
        thr = velocity_noise_floor(res, rate, opts.window, opts.polyorder)
    acc = _Accumulator(kappa, inertia, rate, thr, opts)
    for t, theta_d, phi in chunks:
        acc.push(np.asarray(t, dtype=float), np.asarray(theta_d, dtype=float), np.asarray(phi, dtype=float))
        if progress is not None:
            progress(acc.n)
    if acc.n < opts.window:
        raise AnalysisError(f"{acc.n} encoder samples, fewer than the estimator window ({opts.window})")
    acc.finish()
    return _finalize(acc, kappa, inertia, rate, thr, opts, scene or {}, bias_corrector)


def _likelihood_fit(acc: _Accumulator, gv: np.ndarray, fb: FrictionFit | None, inertia: float, rate: float,
                    thr: float, opts: AnalysisOptions, m: int | None = None,
                    max_points: int | None = None,
                    start: dict[str, float] | None = None) -> tuple[LikelihoodFit, int]:
    """The friction/landscape likelihood on the fine angle grid; returns (fit, grid-step multiple m).

    The grid must not be much finer than the estimator's smoothing length in
    angle (v_90 * window / rate): every m-th point is kept (a coarser
    first-crossing grid), m >= 1, unless ``m`` is given. The optimizer starts
    from ``start``, else from the binned fit ``fb``.
    """
    fstep = opts.friction_grid_step
    if m is None:
        m = 1
        if gv.size:
            smooth = float(np.percentile(np.maximum(gv, 0.0), 90)) * opts.window / rate
            m = max(1, math.ceil(smooth / (FRICTION_SMOOTHING_STEPS * fstep)))
    n = max_points or opts.friction_max_points
    ftau = np.concatenate(acc.f_tau)[::m][:n]
    fv = np.concatenate(acc.f_v)[::m][:n]
    if start is None and fb is not None:
        start = {"tau0": fb.tau0, "gamma": max(fb.gamma, 1e-6), "omega0": fb.omega0}
    return fit_friction_likelihood(ftau, fv, step=m * fstep, inertia=inertia, velocity_threshold=thr,
                                   start=start), m


def _bootstrap_likelihood(chunks: Iterable[tuple[np.ndarray, np.ndarray, np.ndarray]], kappa: float,
                          inertia: float, rate: float, thr: float, opts: AnalysisOptions, m: int,
                          factor: float, start: dict[str, float]) -> LikelihoodFit:
    """The likelihood stage alone on a bootstrap record: same estimator, threshold, grid step m and point cap
    (scaled by the record-length ``factor``) as the data's fit, started from the data's fit ``start`` (the
    parameters the record was simulated with: the binned start can lead the simplex to the a -> 0
    ridge, where tau0 and the landscape's level trade off)."""
    acc = _Accumulator(kappa, inertia, rate, thr, opts)
    for t, theta_d, phi in chunks:
        acc.push(np.asarray(t, dtype=float), np.asarray(theta_d, dtype=float), np.asarray(phi, dtype=float))
    acc.finish()
    if not acc.f_tau:
        raise AnalysisError("bootstrap record: no grid points")
    lik, _ = _likelihood_fit(acc, np.empty(0), None, inertia, rate, thr, opts, m=m,
                             max_points=int(math.ceil(factor * opts.friction_max_points)), start=start)
    return lik


def _finalize(acc: _Accumulator, kappa: float, inertia: float, rate: float, thr: float,
              opts: AnalysisOptions, scene: dict[str, Any],
              bias_corrector: BootstrapCorrector | None = None) -> AnalysisResults:
    notes: list[str] = []
    step = opts.grid_step
    gphi = np.concatenate(acc.g_phi) if acc.g_phi else np.empty(0)
    gtau = np.concatenate(acc.g_tau) if acc.g_tau else np.empty(0)
    gv = np.concatenate(acc.g_v) if acc.g_v else np.empty(0)
    events = SlipEvents.concat(acc.events, velocity_threshold=thr)
    stat_tau = np.concatenate(acc.stat) if acc.stat else np.empty(0)

    ac = None
    if gtau.size >= 10:
        try:
            ac = _angle_autocorrelation(gtau, step, opts)
        except AnalysisError as err:
            notes.append(f"autocorrelation: {err}")
    else:
        notes.append(f"angle grid: {gtau.size} points (plate moved {acc.phi_last - acc.phi_first:.3g} rad)")

    n_eff = gtau.size * step / (2 * ac.phi_c) if ac and ac.phi_c > 0 else None

    def pdf(x: np.ndarray, label: str, n_effective: float | None = None) -> TorquePDF | None:
        try:
            return torque_pdf(x, bins=opts.bins, confidence=opts.confidence,
                              n_effective=None if n_effective is None else max(n_effective, 1.0))
        except AnalysisError as err:
            notes.append(f"{label}: {err}")
            return None

    tq = pdf(gtau, "torque PDF", n_eff)
    det = pdf(events.tau_start, "torque at detachment")
    sta = pdf(stat_tau, "torque at stationary velocity")

    sv = None
    if ac is not None:
        Ms = tuple(m for m in opts.M if m == 1 or 2 * m <= gtau.size)
        if len(Ms) < len(opts.M):
            notes.append(f"sum variable: M > {gtau.size // 2} dropped (series too short)")
        try:
            sv = sum_variable(gtau, step=step, phi_c=ac.phi_c, M=Ms, overlapping=opts.overlapping_blocks)
        except (AnalysisError, ParameterError) as err:
            notes.append(f"sum variable: {err}")

    fb = fr = lik = bc = None
    try:
        fb = fit_friction(acc.fric.result(opts.friction_min_count))
        if not fb.omega0_resolved:
            notes.append(f"friction (binned): omega0 not resolved (fit {fb.omega0:.3g} rad/s > fastest binned velocity "
                         f"{fb.bins.v_mean.max():.3g} rad/s: slips do not reach the minimum of tau_d); "
                         "friction.binned.omega0 reported as null")
    except AnalysisError as err:
        notes.append(f"friction (binned): {err}")
    fr = fb
    if opts.friction_method == "likelihood" and acc.f_tau and len(events) < MIN_EVENTS_LIKELIHOOD:
        notes.append(f"friction likelihood: skipped ({len(events)} slip events < {MIN_EVENTS_LIKELIHOOD}: "
                     "steady sliding, where the velocity barely varies and the estimator smooths over a "
                     "long angle); friction.* from the binned fit")
    elif opts.friction_method == "likelihood" and acc.f_tau:
        try:
            lik, m = _likelihood_fit(acc, gv, fb, inertia, rate, thr, opts)
            if m > 1:
                notes.append(f"friction likelihood: grid step {lik.step:.3g} rad ({m} x friction_grid_step: the "
                             "estimator smooths over several steps at the 90th-percentile velocity)")
            if bias_corrector is not None:
                try:
                    bc = bias_corrector(lik, acc.t_last - acc.t_first,
                                        lambda chunks: _bootstrap_likelihood(
                                            chunks, kappa, inertia, rate, thr, opts, m, bias_corrector.factor,
                                            {k: getattr(lik, k) for k in (*CORRECTED, "noise_std")}))
                    lik = replace(lik, errors={**lik.errors, **bc.errors}, **bc.corrected)
                except AnalysisError as err:
                    notes.append(f"friction likelihood: no bias correction ({err})")
            vmax = max((float(x.max()) for x in acc.f_v if x.size), default=0.0)
            fr = lik.friction(fb.bins if fb is not None else acc.fric.result(1), bool(lik.omega0 < vmax))
            if not fr.omega0_resolved:
                notes.append(f"friction: omega0 not resolved (likelihood fit {lik.omega0:.3g} rad/s above the "
                             f"fastest velocity {vmax:.3g} rad/s); friction.omega0 reported as null")
        except AnalysisError as err:
            notes.append(f"friction likelihood: {err}; friction.* from the binned fit")

    tau_s = sp = ac_s = None
    if fr is not None and gtau.size:
        tau_s = gtau - fr.tau_d(gv)
        if tau_s.size >= 10:
            try:
                ac_s = _angle_autocorrelation(tau_s, step, opts)
            except AnalysisError as err:
                notes.append(f"autocorrelation of tau_s: {err}")
        try:
            spec = angle_spectrum(tau_s, step=step, nperseg=opts.welch_nperseg)
            k_max = opts.spectrum_k_max
            if k_max is None:
                k_max = min(spec.k[-1] / 5, estimator_wavenumber_limit(rate, opts.window, opts.polyorder, gv))
            sp = fit_ou_spectrum(spec, k_max=k_max)
            if not sp.resolved:
                notes.append(f"spectrum: corner a below the lowest wavenumber {sp.k_range[0]:.3g} 1/rad "
                             f"(angle record {gphi[-1] - gphi[0]:.3g} rad too short): a not resolved, "
                             "D from the high-k asymptote")
        except AnalysisError as err:
            notes.append(f"spectrum: {err}")

    durations = _event_stats(events.duration, opts, "durations", notes)
    sizes = _event_stats(events.size, opts, "sizes", notes)
    try:
        vel = acc.vel.result()
    except AnalysisError as err:
        vel = None
        notes.append(f"velocity: {err}")
    span = acc.t_last - acc.t_first
    vmean = (acc.phi_last - acc.phi_first) / span if span > 0 else math.nan
    return AnalysisResults(opts, kappa, inertia, rate, thr, acc.n, span, gphi, gtau, gv, tau_s, tq, det, sta,
                           stat_tau, ac, sv, fr, sp, events, durations, sizes, vel, float(vmean), scene,
                           tuple(notes), None, ac_s, fb, lik, bc)


def analyze_arrays(t: np.ndarray, theta_d: np.ndarray, phi: np.ndarray, *, kappa: float, inertia: float,
                   rate: float | None = None, options: AnalysisOptions | None = None,
                   resolution: float | None = None, chunk_size: int = 100_000,
                   bias_corrector: BootstrapCorrector | None = None) -> AnalysisResults:
    """Analyse encoder arrays (s, rad, rad) in memory; same code path as :func:`analyze_bag`.

    ``rate`` defaults to ``(n - 1) / (t[-1] - t[0])``. Arrays carry no scene:
    pass ``bias_corrector=BootstrapCorrector(scene, seed)`` for the
    bootstrap bias correction of the likelihood fit (see :func:`analyze_chunks`).
    """
    t = np.asarray(t, dtype=float)
    theta_d = np.asarray(theta_d, dtype=float)
    phi = np.asarray(phi, dtype=float)
    if not (t.ndim == 1 and t.shape == theta_d.shape == phi.shape):
        raise ParameterError("t/theta_d/phi", (t.shape, theta_d.shape, phi.shape), "1-D arrays of equal length")
    if t.size < 2:
        raise AnalysisError("need at least 2 samples")
    if rate is None:
        rate = (t.size - 1) / (t[-1] - t[0])

    def gen() -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        for i in range(0, t.size, chunk_size):
            yield t[i:i + chunk_size], theta_d[i:i + chunk_size], phi[i:i + chunk_size]

    return analyze_chunks(gen(), kappa=kappa, inertia=inertia, rate=float(rate), options=options,
                          resolution=resolution, bias_corrector=bias_corrector)


def _joint_columns(names: tuple[str, ...], joints: tuple[str, str]) -> tuple[int, int]:
    if names and all(j in names for j in joints):
        return names.index(joints[0]), names.index(joints[1])
    return 0, 1


def analyze_bag(path: str | Path, *, options: AnalysisOptions | None = None, encoder_topic: str = ENCODER_TOPIC,
                joints: tuple[str, str] = ("motor", "plate"), torque_topic: str | None = None,
                progress: Callable[[int, int], None] | None = None) -> AnalysisResults:
    """Analyse a rosbag2 bag (MCAP or sqlite3) from its encoder JointState topic.

    Parameters
    ----------
    path : str or Path
        Bag directory.
    options : AnalysisOptions, optional
        kappa, inertia, rate and resolution default to the bag's scene.
    encoder_topic : str
        sensor_msgs/JointState topic with motor and plate angles (rad).
    joints : (str, str)
        Joint names of the motor and plate angle (columns 0 and 1 if absent).
    torque_topic : str, optional
        geometry_msgs/WrenchStamped topic of a recorded torque (e.g. the
        torque_estimator node's ``/torque/estimate``): summarized as
        ``recorded_torque.*``. A bag with this topic and no encoder topic
        gives the torque summary only.
    progress : callable, optional
        ``progress(done, total)`` in messages.

    Raises
    ------
    BagError
        Unreadable bag or missing topic.
    ParameterError
        kappa / inertia neither in the options nor in the bag's scene.
    """
    from shear_cell.recording.reader import BagReader

    opts = options or AnalysisOptions()
    with BagReader(path) as bag:
        scene = bag.scene
        recorded = None
        if torque_topic is not None:
            recorded = summarize_torque_chunks(
                (ch["torque_z"] for ch in bag.iter_chunks(torque_topic, chunk_size=opts.chunk_size)), torque_topic)
            if encoder_topic not in bag.topics:
                return _torque_only(opts, recorded, _flatten_scene(scene, bag.seed), encoder_topic)
        kappa = opts.kappa if opts.kappa is not None else (scene.spring.kappa if scene else None)
        inertia = opts.inertia if opts.inertia is not None else (scene.plate.inertia if scene else None)
        if kappa is None or inertia is None:
            raise ParameterError("analysis.kappa/inertia", (kappa, inertia),
                                 "values from --config/options when the bag carries no scene")
        resolution = opts.resolution if opts.resolution is not None else (
            scene.encoder.resolution if scene else None)
        total = bag.message_count(encoder_topic)
        chunks = bag.iter_chunks(encoder_topic, chunk_size=opts.chunk_size)
        first = next(chunks, None)
        if first is None:
            raise AnalysisError(f"{path}: topic {encoder_topic} has no messages")
        rate = opts.rate if opts.rate is not None else (scene.encoder.rate if scene else None)
        if rate is None:
            dt = np.median(np.diff(first["t"]))
            rate = 1.0 / float(dt)
        i_m, i_p = _joint_columns(tuple(first.get("names", ())), joints)

        def gen() -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
            for ch in (first, *()):
                yield ch["t"], ch["position"][:, i_m], ch["position"][:, i_p]
            for ch in chunks:
                yield ch["t"], ch["position"][:, i_m], ch["position"][:, i_p]

        cb = (lambda n: progress(n, total)) if progress is not None else None
        corrector = corrector_for(scene, bag.seed, opts)
        res = analyze_chunks(gen(), kappa=float(kappa), inertia=float(inertia), rate=float(rate), options=opts,
                             resolution=resolution, scene=_flatten_scene(scene, bag.seed), progress=cb,
                             bias_corrector=corrector)
        if opts.friction_bias_correction == "bootstrap" and scene is None and res.likelihood is not None:
            res = replace(res, notes=res.notes + ("friction likelihood: no bias correction (the bag carries no "
                                                  "scene to simulate the bootstrap from)",))
        return replace(res, recorded_torque=recorded) if recorded is not None else res


def _torque_only(opts: AnalysisOptions, recorded: TorqueSummary, scene: dict[str, Any],
                 encoder_topic: str) -> AnalysisResults:
    z = np.empty(0)
    nan = math.nan
    return AnalysisResults(opts, nan, nan, nan, nan, recorded.n, nan, z, z, z, None, None, None, None, z, None,
                           None, None, None, SlipEvents.empty(nan), None, None, None, nan, scene,
                           (f"no encoder topic {encoder_topic}: only the recorded torque is summarized",),
                           recorded)


def _jsonable(x: Any) -> Any:
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, (np.floating, np.integer)):
        return _jsonable(x.item())
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    return x


def write_results_json(results: AnalysisResults, path: str | Path) -> Path:
    """Write the flat dotted-key results (NaN written as null) and return the path."""
    p = Path(path)
    p.write_text(json.dumps(_jsonable(results.to_flat()), indent=1, sort_keys=True) + "\n")
    return p
