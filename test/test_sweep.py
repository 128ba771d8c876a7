"""Sweep: inputs, executors (process pool and a local Dask cluster), the
power-law fit, and the paper's sqrt(I) law for the slip-duration peak."""
from __future__ import annotations

import math

import numpy as np
import pytest

from shear_cell.errors import ParameterError
from shear_cell.sweep import (
    SWEEP_KEYS,
    build_points,
    fit_power_law,
    open_executor,
    parse_vary,
    run_sweep,
    write_sweep,
)

# Short runs at a reduced sample rate keep the sweep tests to tens of seconds.
FAST = ("output.rate=200", "encoder.rate=200")


def test_parse_vary_and_errors() -> None:
    assert parse_vary("plate.inertia=0.01,0.02") == ("plate.inertia", [0.01, 0.02])
    for bad in ("plate.inertia", "inertia=1", "plate.inertia=", "plate.inertia=a,b"):
        with pytest.raises(ParameterError, match="--vary"):
            parse_vary(bad)
    with pytest.raises(ParameterError, match="plate.inertia"):
        build_points("paper", "plate.inertia", [0.01, -1.0], [1], 10.0)
    with pytest.raises(ParameterError, match="--duration"):
        build_points("paper", "plate.inertia", [0.01], [1], 0.0)
    with pytest.raises(ParameterError, match="--executor"), open_executor("mpi://x"):
        pass


def test_fit_power_law_recovers_exponent() -> None:
    x = np.geomspace(1e-3, 1e-1, 6)
    fit = fit_power_law(x, 2.5 * x ** 0.5)
    assert fit["exponent"] == pytest.approx(0.5, abs=1e-12)
    assert fit["prefactor"] == pytest.approx(2.5, rel=1e-12)
    assert math.isnan(fit_power_law([1.0], [1.0])["exponent"])


def _synthetic_row(point) -> dict:
    # A runner with a known answer: mode = 3 sqrt(I), exponent 1.7 (pickled to workers).
    row = {"key": point.key, "value": point.value, "seed": point.seed, **dict.fromkeys(SWEEP_KEYS, math.nan)}
    row["events.duration.peak_mode"] = 3.0 * math.sqrt(point.value) * (1 + 0.01 * point.seed)
    row["events.duration.exponent"] = 1.7
    return row


def test_local_pool_runs_every_point_in_order(tmp_path) -> None:
    points = build_points("paper", "plate.inertia", [0.005, 0.01, 0.02], [1, 2], 10.0)
    with open_executor("local", workers=2) as ex:
        res = run_sweep(points, ex, runner=_synthetic_row)
    assert [(r["value"], r["seed"]) for r in res.rows] == [(p.value, p.seed) for p in points]
    assert res.fits["events.duration.peak_mode"]["exponent"] == pytest.approx(0.5, abs=1e-9)
    paths = write_sweep(res, tmp_path)
    assert all(p.exists() and p.stat().st_size > 0 for p in paths.values())


def test_dask_cluster_gives_the_same_rows_as_the_process_pool() -> None:
    distributed = pytest.importorskip("distributed")
    points = build_points("paper", "plate.inertia", [0.005, 0.02], [3], 60.0, FAST)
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
    for r, l in zip(remote.rows, local.rows):
        assert r.keys() == l.keys()
        for k in r:
            assert r[k] == l[k] or (isinstance(r[k], float) and math.isnan(r[k]) and math.isnan(l[k])), k
    assert all(r["events.count"] > 0 for r in local.rows)


def test_peak_mode_grows_as_sqrt_inertia() -> None:
    """The paper's law: the slip-duration peak grows as I^0.5 (here within 0.1).

    The peak is located by the mode and the mean of the Weibull fitted to the
    durations (``events.duration.peak_mode``, ``peak_mean``) and on the
    log-binned duration PDF (``log_mode``); all three exponents must be
    0.5 +- 0.1. Events are delimited at the sweep's velocity threshold
    (0.01 rad/s, sweep.SWEEP_ANALYSIS_DEFAULTS). The runs use a 200 Hz
    encoder with an 11-sample (55 ms) smoothing window, short against the
    half period (0.26 s at I = 0.0025).
    """
    inertias = [0.0025, 0.01, 0.04]
    points = build_points("paper", "plate.inertia", inertias, [1], 1200.0, FAST, ("window=11",))
    with open_executor("local", workers=2) as ex:
        res = run_sweep(points, ex)
    assert all(r["events.velocity_threshold"] == 0.01 for r in res.rows)
    for q in ("events.duration.peak_mode", "events.duration.peak_mean", "events.duration.log_mode"):
        fit = res.fits[q]
        assert fit["n"] == len(inertias)
        assert fit["exponent"] == pytest.approx(0.5, abs=0.1), (q, res.rows)
    # the power-law exponent of the durations does not depend on I (the paper): finite everywhere
    assert all(np.isfinite(r["events.duration.exponent"]) for r in res.rows)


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
