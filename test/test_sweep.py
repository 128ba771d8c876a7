"""Sweep: inputs, executors (process pool and a local Dask cluster), the
power-law fit, the paper's sqrt(I) law for the slip-duration peak, and the
split between the sweep (numbers) and its figure (no import cycle)."""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from shear_cell.errors import ParameterError
from shear_cell.sweep import (
    build_points,
    fit_power_law,
    open_executor,
    parse_vary,
    row_from_results,
    run_sweep,
    write_sweep,
)

# Short runs at a reduced sample rate keep the sweep tests to tens of seconds.
FAST = ("output.rate=200", "encoder.rate=200")
# These tests check event statistics, not the friction likelihood: its bootstrap bias correction (one
# more simulation per point) is switched off.
NO_BOOTSTRAP = ("friction_bias_correction=none",)


def test_parse_vary_and_errors() -> None:
    assert parse_vary("plate.inertia=0.01,0.02") == ("plate.inertia", [0.01, 0.02])
    for bad in ("plate.inertia", "inertia=1", "plate.inertia=", "plate.inertia=a,b"):
        with pytest.raises(ParameterError, match="--vary"):
            parse_vary(bad)
    with pytest.raises(ParameterError, match=r"plate\.inertia"):
        build_points("paper", "plate.inertia", [0.01, -1.0], [1], 10.0)
    with pytest.raises(ParameterError, match="--duration"):
        build_points("paper", "plate.inertia", [0.01], [1], 0.0)
    with pytest.raises(ParameterError, match=r"--seeds.*2\*\*63"):
        build_points("paper", "plate.inertia", [0.01], [2**64], 10.0)
    with pytest.raises(ParameterError, match="--executor"), open_executor("mpi://x"):
        pass


def test_fit_power_law_recovers_exponent() -> None:
    x = np.geomspace(1e-3, 1e-1, 6)
    fit = fit_power_law(x, 2.5 * x ** 0.5)
    assert fit["exponent"] == pytest.approx(0.5, abs=1e-12)
    assert fit["prefactor"] == pytest.approx(2.5, rel=1e-12)
    assert math.isnan(fit_power_law([1.0], [1.0])["exponent"])


def _synthetic_row(point) -> dict:
    # A runner with a known answer: mode = 3 sqrt(I), exponent 1.7, the size exponent rejected
    # (pickled to workers).
    flat = {"events.duration.peak_mode": 3.0 * math.sqrt(point.value) * (1 + 0.01 * point.seed),
            "validity.events.duration.peak_mode": {"resolved": True, "code": None},
            "events.duration.exponent": 1.7, "events.size.exponent": None,
            "validity.events.size.exponent": {"resolved": False, "code": "model_rejected", "reason": "Vuong"}}
    return row_from_results(point, flat)


def test_local_pool_runs_every_point_in_order(tmp_path) -> None:
    points = build_points("paper", "plate.inertia", [0.005, 0.01, 0.02], [1, 2], 10.0)
    with open_executor("local", workers=2) as ex:
        res = run_sweep(points, ex, runner=_synthetic_row)
    assert [(r["value"], r["seed"]) for r in res.rows] == [(p.value, p.seed) for p in points]
    assert res.fits["events.duration.peak_mode"]["exponent"] == pytest.approx(0.5, abs=1e-9)
    paths = write_sweep(res, tmp_path)
    assert set(paths) == {"csv", "json"}
    assert all(p.exists() and p.stat().st_size > 0 for p in paths.values())
    data = json.loads(paths["json"].read_text())
    assert [r["value"] for r in data["rows"]] == [r["value"] for r in res.rows]
    # a value that is not resolved is null, with the code saying why
    assert all(r["events.size.exponent"] is None and r["validity.events.size.exponent.code"] == "model_rejected"
               and r["validity.events.duration.peak_mode.code"] == "" for r in data["rows"])
    header, first = paths["csv"].read_text().splitlines()[:2]
    assert dict(zip(header.split(","), first.split(","), strict=True))["validity.events.size.exponent.code"] == \
        "model_rejected"
    assert data["fits"]["events.duration.peak_mode"]["exponent"] == pytest.approx(0.5, abs=1e-9)


def test_sweep_figure_from_plain_rows(tmp_path) -> None:
    """The figure takes the rows and fits as plain data (e.g. re-read from sweep.json): no sweep import."""
    from shear_cell.analysis.sweep_plot import plot_sweep

    rows = [{"value": v, "events.duration.peak_mode": 3 * math.sqrt(v), "events.duration.peak_mean": None,
             "events.duration.exponent": None} for v in (0.005, 0.01, 0.02)]
    fits = {"events.duration.peak_mode": fit_power_law([r["value"] for r in rows],
                                                       [r["events.duration.peak_mode"] for r in rows])}
    png = plot_sweep("plate.inertia", rows, fits, tmp_path / "sweep.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _imports_after(module: str) -> set[str]:
    """Module names loaded by a fresh interpreter that imports ``module``."""
    code = f"import sys, {module}; print(' '.join(sys.modules))"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return set(proc.stdout.split())


def test_no_import_cycle_between_sweep_and_its_figure() -> None:
    """sweep.py computes and imports no plotting; sweep_plot.py draws and imports nothing of the sweep."""
    loaded = _imports_after("shear_cell.sweep")
    assert "shear_cell.analysis.sweep_plot" not in loaded
    assert "matplotlib" not in loaded
    assert "shear_cell.sweep" not in _imports_after("shear_cell.analysis.sweep_plot")


def test_dask_cluster_gives_the_same_rows_as_the_process_pool() -> None:
    distributed = pytest.importorskip("distributed")
    points = build_points("paper", "plate.inertia", [0.005, 0.02], [3], 60.0, FAST, NO_BOOTSTRAP)
    with open_executor("local", workers=2) as ex:
        local = run_sweep(points, ex)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        address = cluster.scheduler_address.replace("tcp://", "dask://")
        with open_executor(address) as ex:
            remote = run_sweep(points, ex)
    # same seeds -> same simulation -> same analysis (NaN, where a fit is not
    # computable on so short a run, compares equal to NaN here)
    assert len(remote.rows) == len(local.rows)
    for r, loc in zip(remote.rows, local.rows, strict=True):
        assert r.keys() == loc.keys()
        for k in r:
            assert r[k] == loc[k] or (isinstance(r[k], float) and math.isnan(r[k]) and math.isnan(loc[k])), k
    assert all(r["events.count"] > 0 for r in local.rows)


@pytest.mark.slow
def test_peak_mode_grows_as_sqrt_inertia() -> None:
    """The paper's law: the slip-duration peak grows as I^0.5 (here within 0.1).

    The peak is located by the mode and the mean of the Weibull fitted to the
    durations (``events.duration.peak_mode``, ``peak_mean``) and on the
    log-binned duration PDF (``log_mode``); all three exponents must be
    0.5 +- 0.1. Events are delimited at the sweep's velocity threshold
    (0.01 rad/s, sweep.SWEEP_ANALYSIS_DEFAULTS). The runs use a 200 Hz
    encoder with an 11-sample (55 ms) smoothing window, short against the
    half period (0.26 s at I = 0.0025). Each record is 4000 s = 20 rad of
    ``paper``, the fewest correlation angles (20) for which the analysis
    resolves event statistics (10 plate-angle blocks of 2 phi_c): slow
    (tens of seconds) for that reason.
    """
    inertias = [0.0025, 0.01, 0.04]
    points = build_points("paper", "plate.inertia", inertias, [1], 4000.0, FAST, ("window=11", *NO_BOOTSTRAP))
    with open_executor("local", workers=2) as ex:
        res = run_sweep(points, ex)
    assert all(r["events.velocity_threshold"] == 0.01 for r in res.rows)
    for q in ("events.duration.peak_mode", "events.duration.peak_mean", "events.duration.log_mode"):
        fit = res.fits[q]
        assert fit["n"] == len(inertias), (q, [r[f"validity.{q}.code"] for r in res.rows])
        assert fit["exponent"] == pytest.approx(0.5, abs=0.1), (q, res.rows)
    # the duration power law: a number only where the analysis supports one, else null with its reason
    for r in res.rows:
        resolved = np.isfinite(r["events.duration.exponent"])
        assert resolved == (r["validity.events.duration.exponent.code"] == ""), r


def test_sweep_threshold_default_is_recorded_and_overridable() -> None:
    from shear_cell.sweep import SWEEP_ANALYSIS_DEFAULTS, analysis_options

    assert SWEEP_ANALYSIS_DEFAULTS == ("velocity_threshold=0.01",)
    (p,) = build_points("paper", "plate.inertia", [0.01], [1], 10.0)
    assert analysis_options(p.analysis).velocity_threshold == 0.01
    (p,) = build_points("paper", "plate.inertia", [0.01], [1], 10.0, analysis=("velocity_threshold=null",))
    assert analysis_options(p.analysis).velocity_threshold is None          # the encoder noise floor
    (p,) = build_points("paper", "plate.inertia", [0.01], [1], 10.0, analysis=("velocity_threshold=0.02",))
    assert analysis_options(p.analysis).velocity_threshold == 0.02


def test_log_mode_finds_the_peak_of_a_log_binned_pdf() -> None:
    from shear_cell.analysis.peak import log_mode

    rng = np.random.default_rng(5)
    # lognormal: the density of log x peaks at the median exp(mu), whatever sigma
    assert log_mode(rng.lognormal(np.log(0.7), 0.5, 40000)) == pytest.approx(0.7, rel=0.03)
    # a Weibull peak plus a power-law excess of short events: the log-mode stays at the peak,
    # the density of log x of Weibull(k, lam) peaks at lam
    peak = 0.5 * rng.weibull(3.0, 20000)
    short = 0.02 * (1 - rng.random(3000)) ** (-1 / 1.5)
    assert log_mode(np.concatenate([peak, short[short < 0.2]])) == pytest.approx(0.5, rel=0.05)
