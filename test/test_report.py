"""The report: truth and study tables, "not resolved (reason)" instead of numbers, figures only of what
is resolved, and a self-contained HTML whose every linked file exists."""
from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pytest

from shear_cell.analysis.pipeline import AnalysisResults, analyze_arrays
from shear_cell.analysis.report import (
    Section,
    deviation_sigmas,
    estimate,
    format_estimate,
    make_figures,
    resolution,
    study_rows,
    summary_lines,
    trace_from_samples,
    truth_rows,
    unresolved_table,
    write_report,
)
from shear_cell.offline import simulate_encoder
from shear_cell.scenes import load_scene

SCENE = {"scene.landscape.law": "ou", "scene.landscape.D": 0.001, "scene.landscape.a": 1.0,
         "scene.landscape.shape": 10.0, "scene.friction.law": "log", "scene.friction.tau0": 0.1,
         "scene.friction.gamma": 0.01, "scene.friction.omega0": 0.1, "scene.drive.profile": "constant",
         "scene.drive.omega": 0.005, "scene.plate.inertia": 0.01, "scene.spring.kappa": 0.36}


def _resolved(key: str, value: float, err: float) -> dict[str, Any]:
    return {key: value, f"{key}_err": err, f"{key}_ci": [value - 1.96 * err, value + 1.96 * err],
            f"validity.{key}": {"resolved": True, "code": None, "reason": None, "err_method": "block_bootstrap"}}


def _unresolved(key: str, code: str, reason: str) -> dict[str, Any]:
    return {key: None, f"{key}_err": None, f"{key}_ci": [None, None],
            f"validity.{key}": {"resolved": False, "code": code, "reason": reason, "err_method": None}}


def _row(table: Any, label: str) -> tuple[str, ...]:
    (row,) = [r for r in table.rows if r[0] == label]
    return tuple(row)


def test_truth_table_deviation_is_value_minus_truth_over_error() -> None:
    flat = {**SCENE, **_resolved("stochastic_torque.D", 0.0013, 0.0001),
            **_resolved("stochastic_torque.a", 0.9, 0.2),
            **_resolved("velocity.mean", 0.00499, 0.00002)}
    table = truth_rows(flat)
    assert table is not None
    # D: (0.0013 - 0.001) / 0.0001 = +3 sigma, outside its 95 % interval [0.001104, 0.001496]
    row = _row(table, "landscape D (spectrum)")
    assert row[4] == "+3.00" and row[5] == "no" and row[3].startswith("0.001 ")
    # a: (0.9 - 1) / 0.2 = -0.5 sigma, inside [0.508, 1.292]
    row = _row(table, "landscape a (spectrum)")
    assert row[4] == "-0.50" and row[5] == "yes"
    assert _row(table, "<phi'> = omega_D")[4] == "-0.50"
    assert deviation_sigmas(1.0, 0.0, 0.5) != deviation_sigmas(1.0, 0.0, 0.5)    # no error, no deviation (NaN)


def test_unresolved_estimate_renders_reason_and_no_number() -> None:
    reason = "the record spans 2.1 rad = 2.1 correlation angles: fewer than 10 blocks of 2 phi_c"
    flat = {**SCENE, **_unresolved("stochastic_torque.a", "short_record", reason),
            **_resolved("friction.tau0", 0.1, 0.002),
            # the fit's own rejected value is quoted in the reason (A1's records do): it must not reach a cell
            **_unresolved("friction.omega0", "at_bound", "fit 1.5e+09 rad/s above the fastest slip 0.49 rad/s")}
    est = estimate(flat, "stochastic_torque.a")
    assert not est.usable and est.code == "short_record"
    assert format_estimate(est, "1/rad") == f"not resolved ({reason})"
    table = truth_rows(flat)
    assert table is not None
    row = _row(table, "landscape a (spectrum)")
    assert row[1] == f"not resolved ({reason})" and row[2] == row[4] == row[5] == ""   # no interval, no deviation
    row = _row(table, "friction omega0 (likelihood)")
    assert row[1].startswith("not resolved (the fit ran to a bound") and "1.5e+09" not in " ".join(row)
    # the reason, raw value included, is listed once as a diagnosis
    (diag,) = [r for r in unresolved_table(flat).rows if r[0] == "friction.omega0"]
    assert diag[1] == "at_bound" and "1.5e+09" in diag[2]
    # a resolved neighbour keeps its number
    assert _row(table, "friction tau0 (likelihood)")[1] == "0.1 ± 0.002 N m"
    # an estimate whose validity says resolved but whose value is null is not printed either
    flat["validity.friction.tau0"] = {"resolved": True}
    flat["friction.tau0"] = None
    assert format_estimate(estimate(flat, "friction.tau0")).startswith("not resolved")


def test_study_table_compares_skewness_with_the_gamma_relation() -> None:
    flat = {**_resolved("torque.gamma_shape", 16.0, 2.0), **_resolved("torque.skewness", 0.5, 0.05),
            "sum_variable.M": [1, 16], **_resolved("sum_variable.measured_r", 16.0, 2.0),
            "sum_variable.kotz_r": [16.0, 20.0], "sum_variable.kotz_r_err": [2.0, 2.0],
            "validity.sum_variable.kotz_r": {"resolved": True},
            **_unresolved("events.duration.exponent", "model_rejected", "Vuong: lognormal preferred (p = 0.4)")}
    flat["sum_variable.measured_r"] = [16.0, 30.0]
    flat["sum_variable.measured_r_err"] = [2.0, 3.0]
    table = study_rows(flat)
    # 2/sqrt(16) = 0.5, d(2/sqrt(r))/dr = -r^-1.5: +- 2 / 64 = 0.031; the skewness 0.5 is 0 sigma from it
    assert "2/sqrt(r) of the measured r = 0.5 ± 0.031 (+0.0 σ)" in _row(table, "torque skewness")[3]
    # study r ~ 10: (16 - 10) / 2 = +3 sigma
    assert _row(table, "Gamma shape r of the torque PDF (angle grid)")[3] == "+3.0 σ from 10"
    # M = 16: 30 / 20 = 1.5, (30 - 20) / hypot(3, 2) = +2.8 sigma
    assert _row(table, "r(M) of Z_M, M = 16: measured")[3] == "measured / Kotz = 1.5 (+2.8 σ)"
    assert _row(table, "slip durations: power-law exponent")[1] == \
        "not resolved (the data do not support the fit's model; see 'Not resolved')"
    # a list-valued estimate is resolved as its one validity record says
    assert resolution(flat, "sum_variable.measured_r") == (True, None)
    assert resolution(flat, "events.duration.exponent") == (False, "model_rejected")
    assert resolution(flat, "no.such.key") == (False, "not_computed")


@pytest.fixture(scope="module")
def short_run() -> tuple[AnalysisResults, Any]:
    """600 s of `paper` at 200 Hz (3 rad, about 3 correlation angles), analysed from its encoder samples."""
    scene = load_scene("paper", ["output.rate=200", "encoder.rate=200"])
    chunks = [enc for _, enc in simulate_encoder(scene, 3, 600.0)]
    t, th, ph = (np.concatenate([getattr(c, k) for c in chunks]) for k in ("t", "theta_d", "phi"))
    from shear_cell.analysis.options import options_from_mapping

    opts = options_from_mapping({"window": 11, "friction_bias_correction": "none"})
    res = analyze_arrays(t, th, ph, kappa=0.36, inertia=0.01, rate=200.0, options=opts, resolution=3e-5)
    trace = trace_from_samples(t[:40_000], th[:40_000], ph[:40_000], kappa=0.36, inertia=0.01, rate=200.0,
                               window=11)
    return res, trace


def _labels(fig: Any) -> list[str]:
    return [lab for ax in fig.axes for lab in ax.get_legend_handles_labels()[1]]


def test_no_fit_curve_or_legend_value_for_an_unresolved_fit(short_run: tuple[AnalysisResults, Any]) -> None:
    res, _ = short_run
    flat = res.to_flat()
    flat.update(_resolved("events.duration.exponent", 2.5, 0.1))
    flat.update(_resolved("events.size.exponent", 1.8, 0.1))
    flat.update(_resolved("torque.gamma_shape", 9.0, 1.0))
    shown = make_figures(res, flat=flat)
    assert any("power law alpha = 2.5 ± 0.1" in lab for lab in _labels(shown["slip_events"][0]))
    assert any("Gamma fit r = 9 ± 1" in lab for lab in _labels(shown["torque_pdf"][0]))
    flat.update(_unresolved("events.duration.exponent", "model_rejected", "Vuong p = 0.5"))
    flat.update(_unresolved("events.size.exponent", "model_rejected", "Vuong p = 0.6"))
    flat.update(_unresolved("torque.gamma_shape", "short_record", "3 correlation angles"))
    hidden = make_figures(res, flat=flat)
    labels = _labels(hidden["slip_events"][0]) + _labels(hidden["torque_pdf"][0])
    assert not any("power law" in lab or "Gamma fit" in lab for lab in labels), labels
    assert "power law not resolved (the data do not support the fit's model" in hidden["slip_events"][1]
    for fig, _ in (*shown.values(), *hidden.values()):
        plt.close(fig)


def test_figures_of_the_study_are_drawn(short_run: tuple[AnalysisResults, Any]) -> None:
    res, trace = short_run
    figs = make_figures(res, trace)
    # Fig. 2 (velocity vs time with the drive), Fig. 6 (torque vs velocity per event), Fig. 7 (angle)
    for name in ("velocity_time", "torque_velocity_events", "landscape_angle", "autocorrelation",
                 "velocity_pdf"):
        assert name in figs, sorted(figs)
    fig, _ = figs["velocity_time"]
    (drive,) = [ln for ln in fig.axes[0].get_lines() if "drive" in str(ln.get_label())]
    # the drive's velocity read off the motor encoder is the scene's omega_D
    assert np.nanmedian(drive.get_ydata()) == pytest.approx(0.005, rel=0.02)
    ax = figs["autocorrelation"][0].axes[0]
    assert ax.get_yscale() == "log"
    (acf,) = [ln for ln in ax.get_lines() if str(ln.get_label()).startswith("C(dphi) of tau,")]
    (noise,) = [ln for ln in ax.get_lines() if "noise level" in str(ln.get_label())]
    # truncated where it falls below its own noise level
    assert np.asarray(acf.get_ydata()).min() >= np.asarray(noise.get_ydata())[0]
    for f, _ in figs.values():
        plt.close(f)


def test_report_html_is_self_contained_and_its_links_exist(short_run: tuple[AnalysisResults, Any],
                                                            tmp_path: Path) -> None:
    res, trace = short_run
    path = write_report([Section("short", "A short record", res, trace, ("supports events",))], tmp_path,
                        title="test report")
    text = path.read_text(encoding="utf-8")
    srcs = re.findall(r"<img[^>]*src='([^']*)'", text)
    assert len(srcs) >= 8 and all(s.startswith("data:image/png;base64,") for s in srcs)
    hrefs = re.findall(r"href='([^']*)'", text)
    assert len(hrefs) == len(srcs)
    assert all((tmp_path / h).is_file() and not re.match(r"^[a-z]+:", h) for h in hrefs)
    assert not re.search(r"(src|href)=['\"]?(https?:|//)", text)
    assert "<script" not in text and "<link" not in text
    assert "supports events" in text and "Measured vs the study" in text and "The record" in text


def test_summary_lines_print_unresolved_estimates_without_number() -> None:
    flat = {**_unresolved("autocorrelation.phi_c", "short_record", "2.9 correlation angles < 10"),
            **_resolved("torque.mean", 0.107, 0.004), "events.count": 12, "notes": []}
    lines = summary_lines(flat)
    assert "autocorrelation.phi_c = not resolved (2.9 correlation angles < 10)" in lines
    assert "torque.mean = 0.107 ± 0.004 N m" in lines
    assert "events.count = 12" in lines
    assert not any(math.isnan(float(x)) for line in lines for x in re.findall(r"= ([-\d.e]+)", line))
