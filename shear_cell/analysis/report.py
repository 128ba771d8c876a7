"""Figures (PNG) and a self-contained HTML report that compares an analysis with the study and the truth.

The only analysis module that imports matplotlib (Agg backend, no display).
It draws and formats; it computes nothing the results do not hold, except
what a figure needs to be read (a histogram, a window of the record).

What the report shows, per analysed record (a :class:`Section`):

- the record's length in s, in rad of plate angle and in correlation angles;
- when the record carries its scene (``scene.*`` keys): a truth table,
  estimate +- 1-sigma error, 95 % interval, the scene's value and the
  deviation ``(value - truth) / err`` in sigmas (:func:`truth_rows`);
- always: the study's reference values next to the measured ones (Gamma
  shape r ~ 10, skewness vs 2/sqrt(r), phi_c ~ 1 rad, Kotz r(M) vs measured
  r(M)) (:func:`study_rows`);
- the figures of the study: plate velocity vs time with the drive (its
  Fig. 2), torque PDFs, the angle autocorrelation (semilog, cut where it
  falls below its own noise level sqrt(phi_c / L)), the sum variable,
  the friction law, torque vs velocity per slip event (Fig. 6), tau_s and
  phi' vs angle (Fig. 7), the tau_s spectrum, slip durations and sizes,
  the velocity PDF with a reference curve;
- every estimate the results mark as not resolved (``validity.X``) as
  "not resolved (reason)": no number, no fit curve, no legend value.

Estimates are read from the flat results (``AnalysisResults.to_flat``, the
keys of results.json): ``X``, ``X_err``, ``X_ci`` and ``validity.X`` as
documented in :mod:`shear_cell.analysis.results`. ``report.html`` embeds
every figure (base64) and links the PNG files next to it, so the single
file can be mailed or archived.
"""
from __future__ import annotations

import base64
import html
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import matplotlib as mpl

mpl.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from scipy import stats

from shear_cell.analysis.friction_fit import log_friction
from shear_cell.analysis.pipeline import AnalysisResults
from shear_cell.analysis.sum_variable import kotz_shape
from shear_cell.analysis.torque_pdf import histogram_density, standardized_gamma_density
from shear_cell.analysis.weibull import weibull_density
from shear_cell.estimator import StreamingTorqueEstimator

__all__ = [
    "CODE_PHRASES",
    "RAW_VALUE_CODES",
    "STUDY_GAMMA_SHAPE",
    "STUDY_PHI_C",
    "Estimate",
    "Section",
    "Table",
    "Trace",
    "deviation_sigmas",
    "estimate",
    "format_entry",
    "format_estimate",
    "make_figures",
    "record_span",
    "record_table",
    "resolution",
    "study_rows",
    "summary_lines",
    "table_html",
    "trace_from_samples",
    "truth_rows",
    "unresolved_table",
    "write_report",
]

#: The study's Gamma shape r of the torque PDF (physics.md, "What the paper measures").
STUDY_GAMMA_SHAPE = 10.0
#: The study's correlation angle phi_c (rad), about 100 grain diameters.
STUDY_PHI_C = 1.0

#: results.json keys of the printed summary.
SUMMARY_KEYS = ("torque.mean", "torque.std", "torque.skewness", "torque.gamma_shape", "autocorrelation.phi_c",
                "friction.tau0", "friction.gamma", "friction.omega0", "stochastic_torque.D",
                "stochastic_torque.a", "events.count", "events.velocity_threshold", "events.duration.exponent",
                "events.duration.peak_mode", "velocity.mean", "recorded_torque.mean", "recorded_torque.std")

_UNITS = {
    "torque": "N m", "friction.tau0": "N m", "friction.gamma": "N m s/rad", "friction.omega0": "rad/s",
    "autocorrelation.phi_c": "rad", "stochastic_torque.D": "N^2 m^2/rad", "stochastic_torque.a": "1/rad",
    "stochastic_torque.std": "N m", "velocity.mean": "rad/s", "events.duration": "s", "events.size": "rad",
    "events.velocity_threshold": "rad/s", "recorded_torque": "N m",
}


def _unit(key: str) -> str:
    if key.endswith(("gamma_shape", "skewness", "exponent", "count", "_r", "moving_fraction", ".shape",
                     "weibull_shape")):
        return ""
    for prefix in sorted(_UNITS, key=len, reverse=True):
        if key.startswith(prefix) or key.replace(".likelihood", "").replace(".binned", "").startswith(prefix):
            return _UNITS[prefix]
    return ""


# --------------------------------------------------------------------------- estimates from the flat results
class Estimate(NamedTuple):
    """One estimate as read from the flat results (``X``, ``X_err``, ``X_ci``, ``validity.X``)."""

    value: float
    err: float
    ci: tuple[float, float]
    resolved: bool
    code: str | None
    reason: str | None

    @property
    def usable(self) -> bool:
        """Resolved with a finite value (a number the report may print or draw)."""
        return self.resolved and math.isfinite(self.value)


def _num(x: Any) -> float:
    if isinstance(x, bool) or x is None:
        return math.nan
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def estimate(flat: Mapping[str, Any], key: str, index: int | None = None) -> Estimate:
    """The estimate ``key`` of the flat results (entry ``index`` of a list-valued one).

    An estimate with a ``validity.key`` record is resolved as that record
    says. Without one (a results file from before the validity records, or
    a descriptive number) a finite value counts as resolved, with its error
    if the results carry ``key_err``.
    """
    def pick(x: Any) -> Any:
        if index is None:
            return x
        return x[index] if isinstance(x, (list, tuple)) and index < len(x) else None

    value = _num(pick(flat.get(key)))
    err = _num(pick(flat.get(f"{key}_err")))
    ci_raw = pick(flat.get(f"{key}_ci"))
    ci = (_num(ci_raw[0]), _num(ci_raw[1])) if isinstance(ci_raw, (list, tuple)) and len(ci_raw) == 2 \
        else (math.nan, math.nan)
    rec = flat.get(f"validity.{key}")
    if isinstance(rec, Mapping):
        resolved = bool(rec.get("resolved")) and math.isfinite(value)
        code, reason = rec.get("code"), rec.get("reason")
        if bool(rec.get("resolved")) and not math.isfinite(value):
            code, reason = "no_data", "no value for this entry"
        return Estimate(value, err, ci, resolved, code, reason)
    if key not in flat:
        return Estimate(math.nan, math.nan, ci, False, "not_computed", "not in these results")
    if math.isfinite(value):
        return Estimate(value, err, ci, True, None, None)
    return Estimate(value, err, ci, False, "no_data", "not computable from this record")


def resolution(flat: Mapping[str, Any], key: str) -> tuple[bool, str | None]:
    """(resolved, code) of the estimate ``key``, list-valued ones included (one validity record per list)."""
    rec = flat.get(f"validity.{key}")
    if isinstance(rec, Mapping):
        return bool(rec.get("resolved")), None if rec.get("resolved") else str(rec.get("code") or "not resolved")
    v = flat.get(key)
    values = v if isinstance(v, (list, tuple)) else [v]
    ok = any(math.isfinite(_num(x)) for x in values)
    return ok, None if ok else ("not_computed" if key not in flat else "no_data")


def _g(x: float, digits: int = 4) -> str:
    """``x`` to ``digits`` significant digits; positional (20000, not 2e+04) between 1e-3 and 1e6."""
    if not math.isfinite(x):
        return "n/a"
    if x != 0 and 1e-3 <= abs(x) < 1e6:
        return str(np.format_float_positional(x, precision=digits, unique=True, fractional=False, trim="-"))
    return f"{x:.{digits}g}"


#: What each validity code means, in words (shear_cell/analysis/results.py).
CODE_PHRASES = {
    "short_record": "the record is too short", "few_events": "too few events",
    "model_rejected": "the data do not support the fit's model",
    "wrong_landscape": "the fit's landscape model is not the record's",
    "at_bound": "the fit ran to a bound of its parameters or beyond the data",
    "fit_failed": "the fit failed", "no_data": "no data", "not_computed": "not computed",
    "no_uncertainty": "its uncertainty could not be estimated",
}
#: Codes whose reason quotes the rejected fit's own value: the estimate's cell gives the code's phrase
#: instead, so that no number of an invalid fit appears where results are read (the full reason is in
#: the "Not resolved" table, as a diagnosis).
RAW_VALUE_CODES = frozenset({"model_rejected", "at_bound", "fit_failed", "no_uncertainty"})


def format_estimate(est: Estimate, unit: str = "") -> str:
    """``value +- err unit``, or ``not resolved (reason)`` with no number of the estimate.

    The reason is the validity record's, except for :data:`RAW_VALUE_CODES`
    (whose reasons quote the rejected value): their phrase from :data:`CODE_PHRASES`.
    """
    if not est.usable:
        if est.code in RAW_VALUE_CODES or not est.reason:
            why = CODE_PHRASES.get(est.code or "", est.code or "no value")
            if est.reason:
                why += "; see 'Not resolved'"
        else:
            why = est.reason
        return f"not resolved ({why})"
    u = f" {unit}" if unit else ""
    if math.isfinite(est.err):
        return f"{_g(est.value)} ± {_g(est.err, 2)}{u}"
    return f"{_g(est.value)}{u} (no uncertainty)"


def format_entry(flat: Mapping[str, Any], key: str) -> str:
    """An estimate (it has ``validity.key``) as :func:`format_estimate`; a descriptive number as it is."""
    if f"validity.{key}" in flat:
        return format_estimate(estimate(flat, key), _unit(key))
    v = flat.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return "n/a" if v is None else str(v)
    unit = _unit(key)
    return f"{_g(float(v)) if isinstance(v, float) else v}{' ' + unit if unit else ''}"


def deviation_sigmas(value: float, err: float, truth: float) -> float:
    """``(value - truth) / err``: the deviation from the truth in units of the reported 1-sigma error.

    NaN when any input is not finite or ``err`` is not positive.
    """
    if not (math.isfinite(value) and math.isfinite(err) and math.isfinite(truth)) or err <= 0:
        return math.nan
    return (value - truth) / err


# --------------------------------------------------------------------------- tables
@dataclass(frozen=True)
class Table:
    """A table of the report: a title, a header, rows of text cells and a note under it."""

    title: str
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    note: str = ""


def _scene(flat: Mapping[str, Any], key: str) -> Any:
    return flat.get(f"scene.{key}")


def _truth_items(flat: Mapping[str, Any]) -> list[tuple[str, str, float]]:
    """(label, results key, truth) for every quantity whose truth the record's scene fixes."""
    if _scene(flat, "landscape.law") is None:
        return []
    law = _scene(flat, "landscape.law")
    fric = _scene(flat, "friction.law")
    D, a = _num(_scene(flat, "landscape.D")), _num(_scene(flat, "landscape.a"))
    items: list[tuple[str, str, float]] = [
        ("friction tau0 (likelihood)", "friction.tau0", _num(_scene(flat, "friction.tau0"))),
        ("friction gamma (likelihood)", "friction.gamma", _num(_scene(flat, "friction.gamma"))),
    ]
    if fric == "log":
        items.append(("friction omega0 (likelihood)", "friction.omega0", _num(_scene(flat, "friction.omega0"))))
    items += [("friction tau0 (binned)", "friction.binned.tau0", _num(_scene(flat, "friction.tau0"))),
              ("friction gamma (binned)", "friction.binned.gamma", _num(_scene(flat, "friction.gamma")))]
    if fric == "log":
        items.append(("friction omega0 (binned)", "friction.binned.omega0", _num(_scene(flat, "friction.omega0"))))
    if law in ("ou", "gamma"):
        items += [("landscape D (spectrum)", "stochastic_torque.D", D),
                  ("landscape a (spectrum)", "stochastic_torque.a", a),
                  ("landscape D (likelihood)", "stochastic_torque.likelihood.D", D),
                  ("landscape a (likelihood)", "stochastic_torque.likelihood.a", a),
                  ("landscape a (autocorrelation of tau_s)", "stochastic_torque.a_from_autocorrelation", a)]
        if D >= 0 and a > 0:
            items.append(("std of tau_s = sqrt(D/a)", "stochastic_torque.std", math.sqrt(D / a)))
        shape = _num(_scene(flat, "landscape.shape"))
        skew = 0.0 if law == "ou" else (2 / math.sqrt(shape) if shape > 0 else math.nan)
        items.append(("skewness of tau_s (" + ("Gaussian" if law == "ou" else "Gamma 2/sqrt(r)") + ")",
                      "stochastic_torque.skewness", skew))
    if _scene(flat, "drive.profile") == "constant":
        items.append(("<phi'> = omega_D", "velocity.mean", _num(_scene(flat, "drive.omega"))))
    return [(label, key, truth) for label, key, truth in items if key in flat and math.isfinite(truth)]


def truth_rows(flat: Mapping[str, Any]) -> Table | None:
    """Truth vs estimate for every quantity the record's scene fixes; None without a scene.

    Columns: quantity, estimate +- err, 95 % interval, truth, deviation
    ``(value - truth) / err`` (sigmas), whether the interval covers the
    truth. An unresolved estimate shows "not resolved (reason)" and no
    deviation.
    """
    items = _truth_items(flat)
    if not items:
        return None
    rows = []
    for label, key, truth in items:
        est = estimate(flat, key)
        unit = _unit(key)
        if est.usable:
            dev = deviation_sigmas(est.value, est.err, truth)
            lo, hi = est.ci
            ci = f"[{_g(lo)}, {_g(hi)}]" if math.isfinite(lo) and math.isfinite(hi) else "n/a"
            covers = "yes" if math.isfinite(lo) and lo <= truth <= hi else ("no" if math.isfinite(lo) else "n/a")
            rows.append((label, format_estimate(est, unit), ci, f"{_g(truth)} {unit}".strip(),
                         "n/a" if not math.isfinite(dev) else f"{dev:+.2f}", covers))
        else:
            rows.append((label, format_estimate(est), "", f"{_g(truth)} {unit}".strip(), "", ""))
    return Table("Estimates vs the scene's truth", ("quantity", "estimate ± 1σ", "95 % interval", "truth",
                                                    "deviation (σ)", "interval covers truth"), tuple(rows),
                 "deviation = (estimate - truth) / 1σ error. The truth is the scene the record was simulated "
                 "with (scene.* in results.json); about 1 in 20 resolved estimates should miss its 95 % "
                 "interval by chance.")


def record_span(flat: Mapping[str, Any]) -> tuple[float, float, float]:
    """(duration s, angle span rad, correlation angles) of a record.

    Correlation angles: the angle span over the measured phi_c when that is
    resolved, else over the scene's 1/a when the record carries its scene,
    else over the measured phi_c (NaN without one).
    """
    duration = _num(flat.get("analysis.duration"))
    span = _num(flat.get("record.angle_span"))
    if not math.isfinite(span):
        span = _num(flat.get("velocity.mean")) * duration
    pc = estimate(flat, "autocorrelation.phi_c")
    a = _num(_scene(flat, "landscape.a"))
    raw = _num(flat.get("record.phi_c"))
    phi_c = pc.value if pc.usable else (1 / a if a > 0 else raw)
    return duration, span, span / phi_c if phi_c > 0 else math.nan


def record_table(flat: Mapping[str, Any]) -> Table:
    """Length of the record in s, rad of plate angle and correlation angles, with its events and samples."""
    duration, span, corr = record_span(flat)
    pc = estimate(flat, "autocorrelation.phi_c")
    a = _num(_scene(flat, "landscape.a"))
    basis = "measured phi_c" if pc.usable else ("the scene's phi_c = 1/a" if a > 0 else "the unresolved phi_c")
    rows = [("simulated / recorded time", f"{_g(duration)} s"),
            ("plate angle swept", f"{_g(span)} rad"),
            (f"correlation angles (angle swept / {basis})", _g(corr, 3)),
            ("encoder samples", str(flat.get("analysis.samples", "n/a"))),
            ("sample period", f"{_g(_num(flat.get('events.sample_period')))} s"),
            ("slip events", str(flat.get("events.count", "n/a"))),
            ("slip velocity threshold", f"{_g(_num(flat.get('events.velocity_threshold')))} rad/s")]
    if "record.blocks" in flat:
        plan = flat.get("validity.record")
        ok = not isinstance(plan, Mapping) or plan.get("resolved")
        rows.append(("uncertainty blocks (plate angle)",
                     f"{flat['record.blocks']} x {_g(_num(flat.get('record.block_length')))} rad" if ok else
                     f"not resolved ({plan.get('reason') if isinstance(plan, Mapping) else ''})"))
    return Table("The record", ("", "value"), tuple(rows),
                 "Below about 10 correlation angles most landscape statistics are not resolved (physics.md).")


def study_rows(flat: Mapping[str, Any]) -> Table:
    """The study's reference values next to the measured ones.

    Gamma shape r of the torque PDF (study ~ 10), skewness vs the Gamma
    relation 2/sqrt(r), the correlation angle (study ~ 1 rad), the Gamma
    shapes at detachment and at stationary points, Kotz r(M) vs the
    measured r(M) for each block length, the slip-duration PDF.
    """
    r_study = STUDY_GAMMA_SHAPE
    rows: list[tuple[str, str, str, str]] = []
    r = estimate(flat, "torque.gamma_shape")
    rows.append(("Gamma shape r of the torque PDF (angle grid)", format_estimate(r), f"r ≈ {r_study:g}",
                 f"{(r.value - r_study) / r.err:+.1f} σ from {r_study:g}" if r.usable and r.err > 0 else ""))
    sk = estimate(flat, "torque.skewness")
    cmp = f"study: 2/sqrt({r_study:g}) = {2 / math.sqrt(r_study):.3g}"
    if r.usable and r.value > 0:
        g = 2 / math.sqrt(r.value)
        g_err = r.err / r.value ** 1.5 if math.isfinite(r.err) else math.nan
        cmp = f"2/sqrt(r) of the measured r = {_g(g, 3)} ± {_g(g_err, 2)}"
        if sk.usable and math.isfinite(sk.err) and math.isfinite(g_err):
            dev = deviation_sigmas(sk.value, math.hypot(sk.err, g_err), g)
            cmp += f" ({dev:+.1f} σ)" if math.isfinite(dev) else ""
    rows.append(("torque skewness", format_estimate(sk), f"2/sqrt(r) ≈ {2 / math.sqrt(r_study):.2f} (Gamma)", cmp))
    for key, label in (("torque.at_detachment.gamma_shape", "Gamma shape at detachment (static)"),
                       ("torque.at_stationary.gamma_shape", "Gamma shape at stationary velocity (phi'' = 0)")):
        rows.append((label, format_estimate(estimate(flat, key)), "skewed, Gamma-like", ""))
    pc = estimate(flat, "autocorrelation.phi_c")
    a = _num(_scene(flat, "landscape.a"))
    rows.append(("correlation angle phi_c of tau", format_estimate(pc, "rad"), f"≈ {STUDY_PHI_C:g} rad",
                 f"scene: 1/a = {_g(1 / a, 3)} rad (tau_s)" if a > 0 else ""))
    Ms = flat.get("sum_variable.M") or []
    for i, m in enumerate(Ms):
        meas = estimate(flat, "sum_variable.measured_r", i)
        kotz = estimate(flat, "sum_variable.kotz_r", i)
        diff = ""
        if meas.usable and kotz.usable:
            e = math.hypot(meas.err, kotz.err) if math.isfinite(meas.err) and math.isfinite(kotz.err) else math.nan
            dev = deviation_sigmas(meas.value, e, kotz.value)
            diff = f"measured / Kotz = {meas.value / kotz.value:.3g}" + (f" ({dev:+.1f} σ)" if math.isfinite(dev)
                                                                           else "")
        rows.append((f"r(M) of Z_M, M = {m}: measured", format_estimate(meas),
                     f"Kotz: {format_estimate(kotz)}", diff))
    ex = estimate(flat, "events.duration.exponent")
    rows.append(("slip durations: power-law exponent", format_estimate(ex),
                 "power law + peak; exponent independent of I", ""))
    pk = estimate(flat, "events.duration.peak_mode")
    rows.append(("slip durations: peak mode (Weibull)", format_estimate(pk, "s"), "grows as sqrt(I)",
                 "needs an inertia sweep (shear-cell sweep)"))
    return Table("Measured vs the study", ("quantity", "measured ± 1σ", "study", "comparison"), tuple(rows),
                 "The study's values are for its apparatus; r ≈ 10 and phi_c ≈ 1 rad are the orders to compare "
                 "with, not truths of this scene.")


def unresolved_table(flat: Mapping[str, Any]) -> Table:
    """Every estimate the results mark as not resolved: key, code, reason."""
    rows = []
    for k in sorted(flat):
        rec = flat[k]
        if k.startswith("validity.") and isinstance(rec, Mapping) and not rec.get("resolved"):
            rows.append((k.removeprefix("validity."), str(rec.get("code") or ""), str(rec.get("reason") or "")))
    return Table("Not resolved", ("estimate", "code", "reason (the numbers that decided it)"), tuple(rows),
                 "Codes: shear_cell/analysis/results.py. These estimates are null in results.json and are not "
                 "drawn in any figure; a value quoted in a reason is the rejected fit's, a diagnosis, not a result.")


def summary_lines(results: AnalysisResults | Mapping[str, Any]) -> list[str]:
    """Text summary: ``key = value ± err`` or ``key = not resolved (reason)`` per :data:`SUMMARY_KEYS`, notes."""
    flat = results if isinstance(results, Mapping) else results.to_flat()
    lines = [f"{key} = {format_entry(flat, key)}" for key in SUMMARY_KEYS if key in flat]
    lines.extend(f"note: {n}" for n in flat.get("notes", []) or [])
    return lines


# --------------------------------------------------------------------------- a stretch of the record in time
@dataclass(frozen=True)
class Trace:
    """A stretch of the record in time, for the figures in time (the study's Fig. 2).

    Attributes
    ----------
    t : ndarray
        Sample times (s).
    v : ndarray
        Estimated plate velocity phi' (rad/s).
    omega_d : ndarray
        Drive (motor) angular velocity (rad/s), from the motor encoder.
    tau : ndarray
        Estimated reaction torque (N m).
    """

    t: np.ndarray
    v: np.ndarray
    omega_d: np.ndarray
    tau: np.ndarray


def trace_from_samples(t: np.ndarray, theta_d: np.ndarray, phi: np.ndarray, *, kappa: float, inertia: float,
                       rate: float, window: int = 51, polyorder: int = 3, drive_smoothing: float = 1.0) -> Trace:
    """Plate velocity, drive velocity and torque of encoder samples (s, rad, rad), for the time figures.

    The plate velocity and torque come from the torque estimator (the
    analysis' and the node's code, same ``window`` and ``polyorder``); the
    drive velocity is the motor angle's slope over ``drive_smoothing``
    seconds (the motor encoder is quantized like the plate's).
    """
    est = StreamingTorqueEstimator(kappa, inertia, window, polyorder, rate)
    a = est.push(np.asarray(t, float), np.asarray(theta_d, float), np.asarray(phi, float))
    b = est.flush()
    tt = np.concatenate([a.t, b.t])
    half = max(1, round(drive_smoothing * rate / 2))
    th = np.asarray(theta_d, float)
    ts = np.asarray(t, float)
    lo = np.clip(np.arange(th.size) - half, 0, th.size - 1)
    hi = np.clip(np.arange(th.size) + half, 0, th.size - 1)
    dt = ts[hi] - ts[lo]
    omega = np.where(dt > 0, (th[hi] - th[lo]) / np.where(dt > 0, dt, 1.0), np.nan)
    return Trace(tt, np.concatenate([a.v, b.v]), np.interp(tt, ts, omega), np.concatenate([a.tau, b.tau]))


# --------------------------------------------------------------------------- figures
@dataclass(frozen=True)
class _Data:
    """What the figures read: the results object, its flat entries, an optional time trace."""

    res: AnalysisResults
    flat: Mapping[str, Any]
    trace: Trace | None

    def est(self, key: str, index: int | None = None) -> Estimate:
        return estimate(self.flat, key, index)

    @property
    def has_scene(self) -> bool:
        return _scene(self.flat, "landscape.law") is not None


FigureMaker = Callable[[_Data], tuple[Figure, str] | None]


def _label_est(name: str, est: Estimate, unit: str = "") -> str:
    return f"{name} = {format_estimate(est, unit)}"


def _tau_d(law: str, tau0: float, gamma: float, omega0: float, v: np.ndarray) -> np.ndarray:
    """tau_d(v) (N m) at v >= 0: the log law the analysis fits (``friction_fit.log_friction``), or linear."""
    v = np.asarray(v, float)
    return log_friction(v, tau0, gamma, omega0) if law == "log" else tau0 + gamma * v


def _fitted_law(d: _Data, prefix: str) -> tuple[Callable[[np.ndarray], np.ndarray], str] | None:
    """The fitted tau_d of ``friction`` or ``friction.binned`` if every parameter it needs is resolved."""
    law = str(_scene(d.flat, "friction.law") or "log")
    t0, g, w0 = d.est(f"{prefix}.tau0"), d.est(f"{prefix}.gamma"), d.est(f"{prefix}.omega0")
    if not (t0.usable and g.usable and (law != "log" or w0.usable)):
        return None
    label = (f"{prefix}: tau0 = {format_estimate(t0, 'N m')}, gamma = {format_estimate(g, 'N m s/rad')}"
             + (f", omega0 = {format_estimate(w0, 'rad/s')}" if law == "log" else ""))
    return (lambda v: _tau_d(law, t0.value, g.value, w0.value, v)), label


def _scene_law(d: _Data) -> Callable[[np.ndarray], np.ndarray] | None:
    law = _scene(d.flat, "friction.law")
    if law not in ("log", "linear"):
        return None
    p = [_num(_scene(d.flat, f"friction.{k}")) for k in ("tau0", "gamma", "omega0")]
    return lambda v: _tau_d(str(law), p[0], p[1], p[2], v)


def _not_resolved_text(ax: Axes, what: str, est: Estimate) -> None:
    ax.text(0.5, 0.5, f"{what}:\n{format_estimate(est)}", ha="center", va="center", wrap=True, fontsize=8,
            transform=ax.transAxes)


def _fig_velocity_time(d: _Data) -> tuple[Figure, str] | None:
    tr = d.trace
    if tr is None or tr.t.size < 2:
        return None
    ev = d.res.events
    t0 = float(ev.t_start[0]) - 5.0 if len(ev) else float(tr.t[0])
    sel = (tr.t >= t0) & (tr.t <= t0 + 60.0)
    if sel.sum() < 2:
        sel = np.ones(tr.t.size, bool)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 5.5), sharex=True)
    ax1.plot(tr.t[sel], tr.v[sel], lw=0.7, label="plate phi' (estimated)")
    ax1.plot(tr.t[sel], tr.omega_d[sel], "k--", lw=1, label="drive omega_D (motor encoder)")
    ax1.axhline(d.res.velocity_threshold, color="C3", lw=0.6, ls=":", label="slip threshold")
    ax1.set_ylabel("angular velocity (rad/s)")
    ax1.legend(fontsize=7, loc="upper right")
    ax2.plot(tr.t[sel], tr.tau[sel], lw=0.7, color="C2")
    ax2.set_xlabel("time t (s)")
    ax2.set_ylabel("torque tau (N m)")
    fig.suptitle("Plate velocity and torque vs time, with the drive (the study's Fig. 2)")
    return fig, ("60 s of the record from 5 s before the first slip: the plate sticks (phi' = 0) while the "
                 "spring loads at omega_D and slips when kappa (theta_D - phi) exceeds tau0 + tau_s(phi).")


def _fig_torque_pdf(d: _Data) -> tuple[Figure, str] | None:
    r = d.res
    if r.torque is None:
        return None
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    series = ((r.torque, r.grid_tau, "global (angle grid)"), (r.at_detachment, r.events.tau_start, "at detachment"),
              (r.at_stationary, r.stationary_tau, "at stationary velocity (phi''=0)"))
    for pdf, samples, label in series:
        if pdf is None:
            continue
        c = 0.5 * (pdf.edges[1:] + pdf.edges[:-1])
        ax1.plot(c, pdf.density, drawstyle="steps-mid", label=f"{label} (n={pdf.n})")
        x = np.asarray(samples, float)
        x = x[np.isfinite(x)]
        if x.size > 10 and pdf.std > 0:
            ze, zd = histogram_density((x - pdf.mean) / pdf.std, bins=40)
            ax2.semilogy(0.5 * (ze[1:] + ze[:-1]), np.where(zd > 0, zd, np.nan), "o", ms=3, label=label)
    z = np.linspace(-4, 4, 400)
    shape = d.est("torque.gamma_shape")
    if shape.usable and shape.value > 0:
        m, s = r.torque.mean, r.torque.std
        ax1.plot(m + s * z, standardized_gamma_density(z, shape.value) / s, "k--",
                 label=_label_est("Gamma fit r", shape))
        ax2.semilogy(z, standardized_gamma_density(z, shape.value), "k-", label=f"P(z), r = {shape.value:.3g}")
        note = "Black: the Gamma density of the fitted shape r (same mean and std)."
    else:
        note = f"No Gamma curve: {format_estimate(shape)}."
    ax2.semilogy(z, standardized_gamma_density(z, STUDY_GAMMA_SHAPE), color="0.6", ls=":",
                 label=f"study: P(z), r = {STUDY_GAMMA_SHAPE:g}")
    ax1.set_xlabel("torque tau (N m)")
    ax1.set_ylabel("probability density (1/(N m))")
    ax1.legend(fontsize=7)
    ax2.set_xlabel("standardized torque z = (tau - <tau>)/sigma")
    ax2.set_ylabel("probability density")
    ax2.set_ylim(1e-4, 2)
    ax2.legend(fontsize=7)
    fig.suptitle("Torque PDFs")
    return fig, ("Torque sampled uniformly in plate angle (1 mrad grid), at detachment and at stationary points "
                 f"of the velocity. {note} Grey dotted: the study's r ≈ 10.")


def _acf_noise(d: _Data, phi_c: float) -> float:
    _, span, _ = record_span(d.flat)
    return math.sqrt(phi_c / span) if phi_c > 0 and span > 0 else math.nan


def _fig_autocorrelation(d: _Data) -> tuple[Figure, str] | None:
    ac = d.res.autocorrelation
    if ac is None:
        return None
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    pc = d.est("autocorrelation.phi_c")
    # the noise level of an ACF estimate at large lags: sqrt(phi_c / L) for a record of L rad
    phi_c_level = pc.value if pc.usable else float(np.trapezoid(np.clip(ac.acf, 0, None), ac.lags))
    noise = _acf_noise(d, phi_c_level)
    below = np.flatnonzero(ac.acf < noise) if math.isfinite(noise) else np.empty(0, int)
    cut = int(below[0]) if below.size else ac.lags.size
    ax.semilogy(ac.lags[:cut], ac.acf[:cut], label="C(dphi) of tau, measured")
    curves = ["measured"]
    acs = d.res.tau_s_autocorrelation
    if acs is not None:
        bs = np.flatnonzero(acs.acf < noise) if math.isfinite(noise) else np.empty(0, int)
        cs = int(bs[0]) if bs.size else acs.lags.size
        ax.semilogy(acs.lags[:cs], acs.acf[:cs], "C2", lw=0.8, label="C(dphi) of tau_s = tau - tau_d(phi')")
    if pc.usable:
        x = ac.lags[:cut]
        ax.semilogy(x, ac.amplitude * np.exp(-x / pc.value), "k--", label=_label_est("fit A exp(-dphi/phi_c), phi_c",
                                                                                       pc, "rad"))
        curves.append("exponential fit")
    a = _num(_scene(d.flat, "landscape.a"))
    if a > 0:
        x = ac.lags[:cut]
        ax.semilogy(x, np.exp(-a * x), color="0.5", ls=":", label=f"scene: exp(-a dphi) of tau_s, a = {a:g} 1/rad")
    if math.isfinite(noise):
        ax.axhline(noise, color="C3", lw=0.6, ls=":", label=f"noise level sqrt(phi_c/L) = {noise:.2g}")
    ax.set_xlabel("angle lag dphi (rad)")
    ax.set_ylabel("autocorrelation")
    ax.legend(fontsize=7)
    ax.set_title("Torque autocorrelation vs angle (semilog)")
    fit_note = "" if pc.usable else f" No exponential fit drawn: phi_c {format_estimate(pc)}."
    return fig, ("Cut where the estimate first falls below its own noise level sqrt(phi_c / L) (L the angle "
                 f"swept): beyond it the curve is not estimable from this record.{fit_note}")


def _fig_sum_variable(d: _Data) -> tuple[Figure, str] | None:
    sv = d.res.sum_variable
    if sv is None:
        return None
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for m, e, dens in zip(sv.M, sv.pdf_edges, sv.pdf_density, strict=True):
        ax1.semilogy(0.5 * (e[1:] + e[:-1]), np.where(dens > 0, dens, np.nan), label=f"M = {m}")
    shape = d.est("torque.gamma_shape")
    zz = np.linspace(-4, 4, 400)
    if shape.usable:
        ax1.semilogy(zz, standardized_gamma_density(zz, shape.value), "k--", label=f"P(z), r = {shape.value:.3g}")
    ax1.set_xlabel("standardized Z_M")
    ax1.set_ylabel("probability density")
    ax1.set_ylim(1e-4, 2)
    ax1.legend(fontsize=7)
    meas = [d.est("sum_variable.measured_r", i) for i in range(len(sv.M))]
    kotz = [d.est("sum_variable.kotz_r", i) for i in range(len(sv.M))]
    M = np.asarray(sv.M, float)
    ok = np.array([e.usable for e in meas])
    if ok.any():
        ax2.errorbar(M[ok], [e.value for e, o in zip(meas, ok, strict=True) if o],
                     yerr=[e.err if math.isfinite(e.err) else 0 for e, o in zip(meas, ok, strict=True) if o],
                     fmt="o", label="measured mean^2/var of Z_M")
    kok = np.array([e.usable for e in kotz])
    rho, r1 = d.est("sum_variable.rho"), d.est("sum_variable.r1")
    if kok.any() and rho.usable and r1.usable:
        Mf = np.unique(np.geomspace(1, max(M.max(), 2), 100).astype(int))
        ax2.plot(Mf, kotz_shape(r1.value, rho.value, Mf), "k-",
                 label=f"Kotz r(M): r1 = {r1.value:.3g}, rho = {rho.value:.5f}")
    ax2.set_xscale("log")
    ax2.set_yscale("log")
    if not (ok.any() or kok.any()):
        _not_resolved_text(ax2, "r(M)", meas[0] if meas else d.est("sum_variable.measured_r"))
    ax2.set_xlabel("M (grid points summed)")
    ax2.set_ylabel("Gamma shape r(M)")
    if ax2.get_legend_handles_labels()[0]:
        ax2.legend(fontsize=7)
    fig.suptitle("Sum variable Z_M")
    return fig, ("Left: the rescaled PDFs of Z_M (the study: they nearly coincide). Right: the measured Gamma "
                 "shape of Z_M vs the Kotz prediction r(M) from r and the one-step correlation rho.")


def _fig_friction(d: _Data) -> tuple[Figure, str] | None:
    fr = d.res.friction_binned or d.res.friction
    if fr is None:
        return None
    b = fr.bins
    fig, ax = plt.subplots(figsize=(7, 4.4))
    ax.errorbar(b.v_mean, b.tau_mean, yerr=b.tau_sem, fmt="o", ms=3, label="binned mean torque (slip samples)")
    v = np.geomspace(max(float(b.v_mean.min()), 1e-6), float(b.v_mean.max()), 300)
    drawn = []
    for prefix, style in (("friction", "k-"), ("friction.binned", "C1--")):
        law = _fitted_law(d, prefix)
        if law is not None:
            ax.plot(v, law[0](v), style, label=law[1])
            drawn.append(prefix)
    truth = _scene_law(d)
    if truth is not None:
        ax.plot(v, truth(v), color="0.5", ls=":", label="the scene's tau_d (truth)")
    ax.set_xscale("log")
    ax.set_xlabel("plate velocity phi' (rad/s)")
    ax.set_ylabel("mean torque (N m)")
    ax.legend(fontsize=6)
    ax.set_title("Friction law over slip events")
    missing = [p for p in ("friction", "friction.binned") if p not in drawn]
    note = "".join(f" {p}.*: not drawn (" + "; ".join(
        f"{k} {format_estimate(d.est(f'{p}.{k}'))}" for k in ("tau0", "gamma", "omega0")
        if not d.est(f"{p}.{k}").usable) + ")." for p in missing)
    return fig, ("Torque averaged in velocity bins over the slip samples (the study's fit) with the fitted laws "
                 f"where resolved.{note}")


def _event_segments(d: _Data, n_max: int = 40) -> list[tuple[np.ndarray, np.ndarray]]:
    """(v, tau) on the angle grid within ``n_max`` slip events spread evenly over the record."""
    r = d.res
    ev = r.events
    out: list[tuple[np.ndarray, np.ndarray]] = []
    if len(r.grid) == 0 or len(ev) == 0:
        return out
    phi = r.grid_phi
    pick = np.unique(np.linspace(0, len(ev) - 1, min(n_max, len(ev))).astype(int))
    for p0, size in zip(ev.phi_start[pick], ev.size[pick], strict=True):
        i0, i1 = np.searchsorted(phi, [p0, p0 + size])
        if i1 - i0 >= 3:
            out.append((r.grid_v[i0:i1], r.grid_tau[i0:i1]))
    return out


def _fig_events_torque_velocity(d: _Data) -> tuple[Figure, str] | None:
    segs = _event_segments(d)
    if not segs:
        return None
    fig, ax = plt.subplots(figsize=(7, 4.4))
    for i, (v, tau) in enumerate(segs):
        ax.plot(v, tau, lw=0.6, alpha=0.6, color="C0", label="one slip event (torque vs velocity)" if i == 0 else None)
    vmax = max(float(v.max()) for v, _ in segs)
    vv = np.linspace(0, vmax, 300)
    law = _fitted_law(d, "friction")
    if law is not None:
        ax.plot(vv, law[0](vv), "k-", lw=1.5, label=law[1])
    truth = _scene_law(d)
    if truth is not None:
        ax.plot(vv, truth(vv), color="0.4", ls="--", lw=1.2, label="the scene's tau_d (truth)")
    ax.set_xlabel("plate velocity phi' (rad/s)")
    ax.set_ylabel("torque tau (N m)")
    ax.legend(fontsize=6)
    ax.set_title("Torque vs velocity during slip events (the study's Fig. 6)")
    return fig, (f"{len(segs)} slip events spread over the record, on the 1 mrad angle grid: each loop is one slip; "
                 "the friction law is the deterministic part, the spread around it the landscape tau_s."
                 + ("" if law is not None else " The fitted law is not drawn (not resolved)."))


def _fig_landscape_angle(d: _Data) -> tuple[Figure, str] | None:
    r = d.res
    if len(r.grid) < 10:
        return None
    phi = r.grid_phi
    pc = d.est("autocorrelation.phi_c")
    width = 10 * (pc.value if pc.usable else 1.0)
    sel = phi <= phi[0] + width
    use_s = r.grid_tau_s is not None and d.est("friction.tau0").usable and d.est("friction.gamma").usable
    y = r.grid_tau_s if use_s and r.grid_tau_s is not None else r.grid_tau
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 5.5), sharex=True)
    ax1.plot(phi[sel], y[sel], lw=0.6)
    ax1.set_ylabel("tau_s = tau - tau_d(phi') (N m)" if use_s else "torque tau (N m)")
    if use_s and d.has_scene:
        s = math.sqrt(max(_num(_scene(d.flat, "landscape.D")), 0.0) / _num(_scene(d.flat, "landscape.a")))
        for k in (-1, 1):
            ax1.axhline(k * s, color="0.5", ls=":", lw=0.8, label="± sqrt(D/a) of the scene" if k == 1 else None)
        ax1.legend(fontsize=7)
    ax2.plot(phi[sel], r.grid_v[sel], lw=0.6, color="C1")
    ax2.set_xlabel("plate angle phi (rad)")
    ax2.set_ylabel("plate velocity phi' (rad/s)")
    fig.suptitle("Stochastic torque and plate velocity vs angle (the study's Fig. 7)")
    what = "tau_s = tau - tau_d(phi') with the fitted tau_d" if use_s else \
        "the torque tau (tau_s needs a resolved friction law)"
    return fig, f"The first {phi[sel][-1] - phi[0]:.3g} rad of the 1 mrad angle grid: {what}, and phi'."


def _fig_spectrum(d: _Data) -> tuple[Figure, str] | None:
    sp = d.res.spectrum
    if sp is None:
        return None
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    s = sp.spectrum
    ax.loglog(s.k, s.S, lw=0.6, label=f"Welch ({s.segments} segments)")
    k = s.k[(s.k >= sp.k_range[0]) & (s.k <= sp.k_range[1])]
    D, a = d.est("stochastic_torque.D"), d.est("stochastic_torque.a")
    if D.usable and a.usable:
        ax.loglog(k, 2 * D.value / (a.value ** 2 + k ** 2), "k--",
                  label=f"2D/(a^2+k^2): D = {format_estimate(D)}, a = {format_estimate(a)}")
        note = "Black: the fit over the marked range."
    else:
        note = f"No fit drawn: D {format_estimate(D)}; a {format_estimate(a)}."
    sD, sa = _num(_scene(d.flat, "landscape.D")), _num(_scene(d.flat, "landscape.a"))
    if sD > 0 and sa > 0:
        ax.loglog(s.k[s.k > 0], 2 * sD / (sa ** 2 + s.k[s.k > 0] ** 2), color="0.5", ls=":",
                  label=f"scene: D = {sD:g}, a = {sa:g}")
    ax.axvspan(sp.k_range[0], sp.k_range[1], color="0.9", zorder=0)
    ax.set_xlabel("angle wavenumber k (1/rad)")
    ax.set_ylabel("S(k) of tau_s (N^2 m^2 rad)")
    ax.legend(fontsize=6)
    ax.set_title("Spectrum of the stochastic torque tau_s = tau - tau_d(phi')")
    return fig, f"Shaded: the fitted wavenumber range. {note}"


def _fig_events(d: _Data) -> tuple[Figure, str] | None:
    r = d.res
    if r.durations is None and r.sizes is None:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    notes = []
    for ax, st, name, unit in ((axes[0], r.durations, "duration", "s"), (axes[1], r.sizes, "size", "rad")):
        if st is None:
            ax.set_visible(False)
            continue
        c = np.sqrt(st.edges[1:] * st.edges[:-1])
        ax.loglog(c, np.where(st.density > 0, st.density, np.nan), "o", ms=3, label="events (log bins)")
        x = np.geomspace(st.edges[0], st.edges[-1], 300)
        ex = d.est(f"events.{name}.exponent")
        if ex.usable and st.power_law is not None:
            pl = st.power_law
            xx = x[x >= pl.xmin]
            ax.loglog(xx, pl.n_tail / pl.n * (ex.value - 1) / pl.xmin * (xx / pl.xmin) ** (-ex.value), "k--",
                      label=_label_est("power law alpha", ex))
        else:
            notes.append(f"{name} power law {format_estimate(ex)}")
        mode = d.est(f"events.{name}.peak_mode")
        if mode.usable and st.weibull is not None:
            w = st.weibull
            ax.loglog(x, w.n / max(len(r.events), 1) * weibull_density(x, w.shape, w.scale), "r-",
                      label=_label_est("Weibull peak mode", mode, unit))
        else:
            notes.append(f"{name} Weibull peak {format_estimate(mode)}")
        pos = st.density[st.density > 0]
        if pos.size:
            ax.set_ylim(pos.min() / 5, pos.max() * 5)
        ax.set_xlabel(f"slip {name} ({unit})")
        ax.set_ylabel(f"probability density (1/{unit})")
        ax.legend(fontsize=6)
    fig.suptitle(f"Slip events (threshold {r.velocity_threshold:.3g} rad/s, dt {1 / r.rate:.3g} s)")
    return fig, ("Log-binned PDFs of slip durations and sizes. " + ("; ".join(notes) + "." if notes else ""))


def _fig_velocity(d: _Data) -> tuple[Figure, str] | None:
    vp = d.res.velocity
    if vp is None or vp.density.sum() == 0:
        return None
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    c = np.sqrt(vp.edges[1:] * vp.edges[:-1])
    ax.loglog(c, np.where(vp.density > 0, vp.density, np.nan), "o", ms=3, label="moving samples (in time)")
    thr = d.res.velocity_threshold
    v = np.geomspace(max(float(vp.edges[0]), thr, 1e-9), float(vp.edges[-1]), 300)
    kappa, D = _num(_scene(d.flat, "spring.kappa")), _num(_scene(d.flat, "landscape.D"))
    gam, omega = _num(_scene(d.flat, "friction.gamma")), _num(_scene(d.flat, "drive.omega"))
    abbm = (_num(_scene(d.flat, "plate.inertia")) == 0 and _scene(d.flat, "friction.law") == "linear"
            and D > 0 and gam > 0)
    if abbm:
        shape, scale = gam * kappa * omega / D, D / (gam * kappa)
        dist = stats.gamma(shape, scale=scale)
        ax.loglog(v, dist.pdf(v) / dist.sf(thr), "k--",
                  label=f"ABBM: Gamma(c = {shape:.3g}, scale {scale:.3g} rad/s) | v > threshold")
        ref = ("Black: the ABBM model's stationary velocity PDF (Gamma with shape c = gamma kappa omega_D / D and "
               "scale D/(gamma kappa), from the scene; conditioned on v above the threshold): a closed form, "
               "not a fit.")
    else:
        w = vp.density * np.diff(vp.edges)
        m = float((c * w).sum() / w.sum())
        var = float(((c - m) ** 2 * w).sum() / w.sum())
        if var > 0:
            dist = stats.gamma(m * m / var, scale=var / m)
            ax.loglog(v, dist.pdf(v) / max(float(dist.sf(thr)), 1e-300), "k:",
                      label="Gamma with the moving samples' mean and variance (descriptive)")
        ref = ("Dotted: a Gamma density with the same mean and variance as the moving samples (moment matching; "
               "descriptive, not an estimate); the inertial scene has no closed-form velocity PDF.")
    ax.set_xlabel("plate velocity phi' (rad/s)")
    ax.set_ylabel("probability density of moving samples (s/rad)")
    ax.legend(fontsize=6)
    mean = d.est("velocity.mean")
    mf = d.est("velocity.moving_fraction")
    ax.set_title(f"Velocity PDF (<phi'> = {format_estimate(mean, 'rad/s')})", fontsize=9)
    return fig, f"{ref} Moving fraction: {format_estimate(mf)}."


#: every figure, in the order of the report
FIGURES: dict[str, FigureMaker] = {
    "velocity_time": _fig_velocity_time,
    "torque_pdf": _fig_torque_pdf,
    "autocorrelation": _fig_autocorrelation,
    "sum_variable": _fig_sum_variable,
    "friction_law": _fig_friction,
    "torque_velocity_events": _fig_events_torque_velocity,
    "landscape_angle": _fig_landscape_angle,
    "tau_s_spectrum": _fig_spectrum,
    "slip_events": _fig_events,
    "velocity_pdf": _fig_velocity,
}


def make_figures(results: AnalysisResults, trace: Trace | None = None, *,
                 flat: Mapping[str, Any] | None = None) -> dict[str, tuple[Figure, str]]:
    """Every figure that the results (and the optional time ``trace``) allow: name -> (figure, caption).

    Which fits are drawn, and the values in legends, come from the flat
    results (``flat``, default ``results.to_flat()``): an estimate whose
    ``validity`` says not resolved has no curve and no legend value. The
    caller closes the figures (``plt.close(fig)``).
    """
    d = _Data(results, results.to_flat() if flat is None else flat, trace)
    out = {}
    for name, make in FIGURES.items():
        got = make(d)
        if got is not None:
            out[name] = got
    return out


# --------------------------------------------------------------------------- the HTML
@dataclass(frozen=True)
class Section:
    """One analysed record of a report.

    Attributes
    ----------
    name : str
        Short id, used as the prefix of its PNG files ("" for none).
    title : str
        Heading.
    results : AnalysisResults
    trace : Trace, optional
        A stretch of the record in time (for the velocity-vs-time figure).
    supports : tuple of str
        What this record supports (sentences shown above its tables).
    tables : tuple of Table
        Extra tables (e.g. live vs offline statistics).
    """

    name: str
    title: str
    results: AnalysisResults
    trace: Trace | None = None
    supports: tuple[str, ...] = ()
    tables: tuple[Table, ...] = field(default=())


_CSS = ("body{font-family:sans-serif;max-width:1150px;margin:auto;padding:0 1em}"
        "table{border-collapse:collapse;margin-bottom:0.4em}td,th{border:1px solid #ccc;padding:2px 6px;"
        "font-size:13px;vertical-align:top}th{background:#f0f0f0}img{max-width:100%}"
        ".note{font-size:12px;color:#555;margin-top:0}.nr{color:#a33}figure{margin:1em 0}"
        "figcaption{font-size:12px;color:#333}")


def _cell(text: str) -> str:
    cls = " class='nr'" if text.startswith("not resolved") else ""
    return f"<td{cls}>{html.escape(text)}</td>"


def table_html(t: Table) -> str:
    """One table as HTML (cells escaped; "not resolved" cells marked)."""
    head = "".join(f"<th>{html.escape(h)}</th>" for h in t.header)
    body = "".join("<tr>" + "".join(_cell(c) for c in row) + "</tr>" for row in t.rows)
    note = f"<p class='note'>{html.escape(t.note)}</p>" if t.note else ""
    return f"<h3>{html.escape(t.title)}</h3><table><tr>{head}</tr>{body}</table>{note}"


def _all_entries(flat: Mapping[str, Any]) -> str:
    """Every results.json entry; estimates folded into one formatted cell."""
    est_keys = {k.removeprefix("validity.") for k in flat if k.startswith("validity.")}
    rows = []
    for k in sorted(flat):
        if k == "notes" or k.startswith("validity.") or any(k == f"{e}_err" or k == f"{e}_ci" for e in est_keys):
            continue
        if k in est_keys:
            val = flat[k]
            if isinstance(val, list):
                text = "; ".join(format_estimate(estimate(flat, k, i)) for i in range(len(val)))
            else:
                text = format_estimate(estimate(flat, k), _unit(k))
        else:
            v = flat[k]
            text = "n/a" if v is None else (_g(v, 6) if isinstance(v, float) else str(v))   # null: n/a, not None
        rows.append((k, text))
    return ("<details><summary>All results.json entries</summary>"
            + table_html(Table("", ("key", "value"), tuple(rows))) + "</details>")


def _section_html(s: Section, out: Path) -> str:
    flat = s.results.to_flat()
    parts = [f"<h2>{html.escape(s.title)}</h2>"]
    if s.supports:
        parts.append("<ul>" + "".join(f"<li>{html.escape(x)}</li>" for x in s.supports) + "</ul>")
    parts.append(table_html(record_table(flat)))
    parts.extend(table_html(t) for t in s.tables)
    tt = truth_rows(flat)
    parts.append(table_html(tt) if tt is not None else
                 "<p>The record carries no scene: no truth to compare with.</p>")
    parts.append(table_html(study_rows(flat)))
    figs = make_figures(s.results, s.trace)
    prefix = f"{s.name}_" if s.name else ""
    for name, (fig, caption) in figs.items():
        fig.tight_layout()
        path = out / f"{prefix}{name}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        b64 = base64.b64encode(path.read_bytes()).decode("ascii")
        parts.append(f"<figure><img alt='{html.escape(name)}' src='data:image/png;base64,{b64}'>"
                     f"<figcaption>{html.escape(caption)} <a href='{html.escape(path.name)}'>"
                     f"{html.escape(path.name)}</a></figcaption></figure>")
    nr = unresolved_table(flat)
    if nr.rows:
        parts.append(table_html(nr))
    notes = flat.get("notes") or []
    if notes:
        parts.append("<h3>Notes of the analysis</h3><ul>" + "".join(f"<li>{html.escape(str(n))}</li>"
                                                                     for n in notes) + "</ul>")
    parts.append(_all_entries(flat))
    return "\n".join(parts)


def write_report(sections: Section | Sequence[Section] | AnalysisResults, out: str | Path, *,
                 title: str = "shear_cell analysis", preamble: Sequence[str] = (),
                 tables: Sequence[Table] = (), trace: Trace | None = None) -> Path:
    """Write the PNGs and ``out/report.html`` (figures embedded base64 and linked, tables).

    Parameters
    ----------
    sections : Section, sequence of Section, or AnalysisResults
        The analysed records (an AnalysisResults is one untitled section
        with ``trace``).
    out : str or Path
        Output directory (created).
    title : str
        Page title.
    preamble : sequence of str
        Paragraphs under the title (e.g. which numbers each record supports).
    tables : sequence of Table
        Tables under the preamble (e.g. the wall time of each stage).

    Returns
    -------
    Path
        ``out/report.html``.
    """
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    if isinstance(sections, AnalysisResults):
        secs: Sequence[Section] = (Section("", "Results", sections, trace),)
    elif isinstance(sections, Section):
        secs = (sections,)
    else:
        secs = sections
    first = secs[0].results
    head = (f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{_CSS}</style></head><body>")
    parts = [head, f"<h1>{html.escape(title)}</h1>"]
    parts.extend(f"<p>{html.escape(p)}</p>" for p in preamble)
    parts.append("<p>SI units throughout (rad, rad/s, N m, s). Torque tau = kappa (theta_D - phi) - I phi'' "
                 "(minus sign, see physics.md). Every estimate is shown as value ± 1σ standard error (which "
                 "accounts for the correlation along the record; results.json X_err, 95 % interval X_ci) or as "
                 "'not resolved (reason)' with no number. Event statistics depend on the velocity threshold "
                 f"({first.velocity_threshold:.4g} rad/s) and the sample period ({1 / first.rate:.4g} s).</p>")
    parts.extend(table_html(t) for t in tables)
    parts.extend(_section_html(s, d) for s in secs)
    parts.append("</body></html>")
    path = d / "report.html"
    path.write_text("\n".join(parts), encoding="utf-8")
    return path
