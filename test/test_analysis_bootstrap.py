"""Parametric-bootstrap bias correction (shear_cell.analysis.bootstrap): the pieces.

The end-to-end check (bags through the encoder model, the corrected values
against the scene's parameters) is in test_analysis_recovery.py.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from shear_cell.analysis.bootstrap import (
    CORRECTED,
    BootstrapCorrector,
    CorrectionRefusedError,
    FitRanges,
    GridFit,
    bootstrap_seed,
    correct,
    deviation,
    fitted_scene,
    record_seed,
)
from shear_cell.analysis.friction_fit import LikelihoodFit
from shear_cell.errors import AnalysisError, ParameterError
from shear_cell.offline import simulate_encoder
from shear_cell.scenes import load_scene

TRUE = {"tau0": 0.2, "gamma": 0.5, "omega0": 0.01, "D": 4e-4, "a": 2.0}


def _fit(values: dict[str, float]) -> LikelihoodFit:
    errs = {k: 0.01 * abs(v) for k, v in values.items()} | {"noise_std": math.nan}
    return LikelihoodFit(values["tau0"], values["gamma"], values["omega0"], values["D"], values["a"], 1e-3, errs,
                         2e-4, 3e-3, 1000, 1.0, 0.0)


def test_correction_subtracts_the_mean_estimator_error_of_the_records() -> None:
    """An estimator with bias b: on records simulated at theta_j it returns theta_j (1 + b) (tau0: + 0.004),
    whatever the theta_j. At theta_hat = theta (1 + b) the correction returns theta exactly; an unbiased
    estimator is left alone."""
    b = {"gamma": 0.05, "omega0": -0.03, "D": -0.08, "a": 0.1}
    hat = {k: TRUE[k] * (1 + b.get(k, 0.0)) for k in CORRECTED}
    hat["tau0"] = TRUE["tau0"] + 0.004
    draws = [{k: (hat[k] + d) if k == "tau0" else hat[k] * (1 + d) for k in CORRECTED} for d in (-0.02, 0.0, 0.03)]
    fits = [{k: (x[k] + 0.004) if k == "tau0" else x[k] * (1 + b[k]) for k in CORRECTED} for x in draws]
    devs = {k: np.array([deviation(k, f[k], x[k]) for f, x in zip(fits, draws, strict=True)]) for k in CORRECTED}
    corr = correct(hat, devs)
    for k in CORRECTED:
        assert corr[k] == pytest.approx(TRUE[k], rel=1e-12), k
    same = correct(hat, dict.fromkeys(CORRECTED, np.zeros(3)))
    assert same == pytest.approx(hat)


def test_correct_rejects_non_positive_values() -> None:
    with pytest.raises(AnalysisError, match="gamma"):
        deviation("gamma", -0.1, 0.5)


def test_seed_is_derived_reproducibly_and_never_the_data_seed() -> None:
    seeds = [bootstrap_seed(s) for s in range(200)]
    assert seeds == [bootstrap_seed(s) for s in range(200)]
    assert all(s != d for d, s in enumerate(seeds))
    assert len(set(seeds)) == 200
    assert bootstrap_seed(None) == bootstrap_seed(0)
    assert bootstrap_seed(7, requested=123) == 123
    with pytest.raises(ParameterError, match="bootstrap_seed"):
        bootstrap_seed(7, requested=-1)


def test_fitted_scene_replaces_only_the_fitted_parameters() -> None:
    scene = load_scene("recovery")
    fit = {"tau0": 0.21, "gamma": 0.52, "omega0": 0.011, "D": 3.9e-4, "a": 2.2}
    s = fitted_scene(scene, fit)
    assert (s.friction.tau0, s.friction.gamma, s.friction.omega0) == (0.21, 0.52, 0.011)
    assert (s.landscape.D, s.landscape.a) == (3.9e-4, 2.2)
    assert (s.spring, s.plate, s.drive, s.encoder, s.integrator) == (
        scene.spring, scene.plate, scene.drive, scene.encoder, scene.integrator)
    with pytest.raises(AnalysisError, match="gamma"):
        fitted_scene(scene, {**fit, "gamma": -0.003})        # weakening not resolved
    with pytest.raises(AnalysisError, match="landscape law 'gamma'"):
        fitted_scene(load_scene("paper_gamma"), fit)
    with pytest.raises(AnalysisError, match="friction law 'linear'"):
        fitted_scene(replace(scene, friction=replace(scene.friction, law="linear")), fit)


def test_corrector_simulates_m_records_about_the_fit_and_takes_their_spread_as_the_error() -> None:
    """Each bootstrap record is the scene at a parameter draw through the encoder model (same quantization and
    rate, factor x the duration, its own seed); with a stand-in analysis that returns the draw with a known
    bias and a known scatter, the correction and its error follow in closed form: mean and sd of the
    estimator's errors, sqrt(factor + 1/m) on the sd, Student t with m - 1 degrees of freedom downstream."""
    scene = load_scene("recovery", ["integrator.dt=0.001"])
    corr = BootstrapCorrector(scene, seed=11, factor=1.5, records=3, simulate=simulate_encoder)
    seen: list[dict[str, np.ndarray]] = []
    hat = {"tau0": 0.2, "gamma": 0.5, "omega0": 0.01, "D": 4e-4, "a": 2.0}
    luck = iter((0.9, 1.0, 1.1))            # the records' own scatter of the gamma estimate

    def analyse(chunks):
        t, th, ph = (np.concatenate(c) for c in zip(*chunks, strict=True))
        seen.append({"t": t, "phi": ph, "theta": th})
        return GridFit(replace(_fit({**hat, "gamma": 0.55 * next(luck)}), angle_span=ph[-1] - ph[0]), np.empty(0),
                       np.empty(0), 0.0)

    fit = replace(_fit(hat), step=2e-4, velocity_threshold=3.3e-3)
    bc = corr(fit, 60.0, analyse)                     # no covariance: every record at the fit itself
    assert len(seen) == 3 and bc.records == 3 and bc.dof == 2
    for rec in seen:
        t, phi = rec["t"], rec["phi"]
        assert t[0] == 0.0 and t[-1] == pytest.approx(90.0, abs=1e-3)
        assert np.median(np.diff(t)) == pytest.approx(1e-3)
        ticks = phi / scene.encoder.resolution
        assert np.allclose(ticks, np.round(ticks), atol=1e-6)              # quantized angles
    assert not np.array_equal(seen[0]["phi"], seen[1]["phi"])               # each record its own seed
    assert record_seed(11, 0) == 11 and len({record_seed(11, j) for j in range(3)}) == 3
    assert bc.duration == 90.0 and bc.seed == 11 and bc.factor == 1.5
    e = np.log(0.55 * np.array([0.9, 1.0, 1.1]) / 0.5)
    assert bc.bias["gamma"] == pytest.approx(e.mean())
    assert bc.corrected["gamma"] == pytest.approx(0.5 * np.exp(-e.mean()))
    assert bc.errors["gamma"] == pytest.approx(e.std(ddof=1) * np.sqrt(1.5 + 1 / 3) * bc.corrected["gamma"])
    assert bc.corrected["D"] == pytest.approx(4e-4) and bc.errors["D"] == pytest.approx(0.0, abs=1e-18)
    with pytest.raises(ParameterError, match="bootstrap_factor"):
        BootstrapCorrector(scene, 1, factor=0.5, simulate=simulate_encoder)
    with pytest.raises(ParameterError, match="bootstrap_records"):
        BootstrapCorrector(scene, 1, records=1, simulate=simulate_encoder)


def test_parameter_draws_follow_the_covariance_and_stay_inside_the_ranges() -> None:
    """The records' parameters: drawn from N(fit, C) in the fit coordinates (tau0, gamma, ln omega0, ln a,
    ln D), reproducibly from the bootstrap seed; a draw outside the record's ranges is drawn again."""
    from shear_cell.analysis.friction_fit import COVARIANCE_COORDINATES

    tau, v = _record()
    ranges = FitRanges.of_record(tau, v, step=2e-3, angle_span=40.0)
    sd = np.array([0.004, 0.02, 0.05, 0.1, 0.03])
    corr = np.eye(5)
    corr[3, 4] = corr[4, 3] = 0.8                       # ln a and ln D move together
    cov = corr * np.outer(sd, sd)
    c = BootstrapCorrector(load_scene("recovery"), 5, records=4000, simulate=simulate_encoder)
    draws = c.draw(TRUE, cov, ranges)
    assert draws == c.draw(TRUE, cov, ranges)
    x = np.array([[d[k] if k in ("tau0", "gamma") else np.log(d[k]) for k in COVARIANCE_COORDINATES]
                  for d in draws])
    x0 = np.array([TRUE[k] if k in ("tau0", "gamma") else np.log(TRUE[k]) for k in COVARIANCE_COORDINATES])
    assert np.allclose(x.mean(axis=0), x0, atol=4 * sd / np.sqrt(4000))
    assert np.allclose(x.std(axis=0), sd, rtol=0.05)
    assert np.corrcoef(x[:, 3], x[:, 4])[0, 1] == pytest.approx(0.8, abs=0.03)
    # a covariance reaching far outside the ranges (a below 2 / 40 rad^-1): every draw still inside
    wide = np.diag([1e-6, 1e-6, 1e-6, 16.0, 1e-6])
    assert all(not ranges.violations(d) for d in c.draw(TRUE, wide, ranges)[:200])
    assert all(d == TRUE for d in c.draw(TRUE, None, ranges)[:3])


def test_correction_refuses_a_degenerate_bootstrap_fit() -> None:
    """A bootstrap fit on the a -> 0 ridge (tau0 traded against the landscape's level) is not a bias:
    refused with the parameter named, rather than applied."""
    with pytest.raises(AnalysisError, match="a bias factor"):
        deviation("a", 1e-6, 2.0)
    with pytest.raises(AnalysisError, match="tau0 bias"):
        deviation("tau0", 1.1, 0.2)
    assert deviation("a", 2.4, 2.0) == pytest.approx(np.log(1.2))          # a 20 % bias is a bias


def test_iterated_correction_re_evaluates_the_bias_at_the_corrected_values() -> None:
    """iterations = 2: the second set of records is drawn about the first corrected values. With a bias that
    depends on gamma (factor 1 + (gamma - 0.4)), the fixed point arithmetic is known: 0.5 -> 0.5/1.1 ->
    0.5/(1 + 0.5/1.1 - 0.4)."""
    scene = load_scene("recovery")
    hat = {"tau0": 0.2, "gamma": 0.5, "omega0": 0.01, "D": 4e-4, "a": 2.0}
    corr = BootstrapCorrector(scene, seed=3, iterations=2, records=2, simulate=simulate_encoder)
    simulated = []

    def record_fit(values, seed, duration, analyse):        # stands in for simulate + the fit
        simulated.append(dict(values))
        return {**values, "gamma": values["gamma"] * (1 + values["gamma"] - 0.4)}

    corr.record_fit = record_fit
    bc = corr(_fit(hat), 100.0, analyse=None)
    assert len(simulated) == 4 and simulated[0] == hat
    assert simulated[2]["gamma"] == pytest.approx(0.5 / 1.1)
    assert bc.corrected["gamma"] == pytest.approx(0.5 / (1 + 0.5 / 1.1 - 0.4))
    assert bc.corrected["D"] == pytest.approx(4e-4)
    with pytest.raises(ParameterError, match="bootstrap_iterations"):
        BootstrapCorrector(scene, 1, iterations=0, simulate=simulate_encoder)


def _record(n: int = 20_000, h: float = 2e-3) -> tuple[np.ndarray, np.ndarray]:
    """A stick-slip-like grid record of the recovery scene's law: velocity cycles up to 0.035 rad/s."""
    from shear_cell.analysis.calibration import ou_series
    from shear_cell.analysis.friction_fit import log_friction

    rng = np.random.default_rng(3)
    cycle = np.concatenate([np.sin(np.linspace(0, np.pi, 40)) * 0.035, np.zeros(5)])
    v = np.resize(cycle, n)
    return log_friction(v, 0.2, 0.5, 0.01) + ou_series(n, h, 2.0, 4e-4, rng), v


def test_an_absurd_fit_is_refused_before_anything_is_simulated() -> None:
    """omega0 ~ 1e9 rad/s with an estimator noise of 1e-45 N m (seen on a short record): the corrector names
    the parameter out of the record's physical range and never starts the simulation (which, at such values,
    would describe no measured apparatus and need not even finish)."""
    tau, v = _record()
    ranges = FitRanges.of_record(tau, v, step=2e-3, angle_span=40.0)
    assert ranges.violations(TRUE) == {}                       # the scene's own values are physical
    calls: list[object] = []

    def simulate(scene, seed, duration):
        calls.append(scene)
        raise AssertionError("simulated an absurd scene")

    corr = BootstrapCorrector(load_scene("recovery"), 11, simulate=simulate)
    absurd = replace(_fit({**TRUE, "omega0": 1.5e9}), noise_std=2.4e-45)
    with pytest.raises(CorrectionRefusedError, match="omega0") as info:
        corr(absurd, 2000.0, analyse=None, ranges=ranges)
    assert set(info.value.violations) == {"omega0"} and calls == []
    # each range, one parameter at a time (v_max 0.035 rad/s, 40 rad, grid step 2e-3 rad, torque std ~0.02 N m)
    for k, bad in (("tau0", 50.0), ("gamma", -0.03), ("gamma", 200.0), ("omega0", 0.5), ("a", 0.01), ("a", 1e4),
                   ("D", 10.0), ("D", math.nan)):
        assert set(ranges.violations({**TRUE, k: bad})) == {k}, (k, bad)
    # a negative tau0 also leaves tau_d's weakening depth above it
    assert set(ranges.violations({**TRUE, "tau0": -0.1})) == {"tau0", "gamma"}
    # the range check also guards an iteration's corrected values, and a record of no duration
    with pytest.raises(AnalysisError, match="duration"):
        corr(_fit(TRUE), 0.0, analyse=None, ranges=ranges)


def test_the_friction_stage_reports_an_out_of_range_fit_at_bound_with_its_raw_value() -> None:
    """The same ranges gate the reported estimates: the absurd omega0 is not resolved (``at_bound``), its
    number is in ``validity.X.raw_value`` (machine-readable, not only in the reason), the others stay."""
    from shear_cell.analysis.stages.friction import _gate_likelihood
    from shear_cell.analysis.uncertainty import plan_blocks

    tau, v = _record()
    ranges = FitRanges.of_record(tau, v, step=2e-3, angle_span=40.0)
    plan = plan_blocks(0.0, 40.0, 0.5, seed=1)
    fit = replace(_fit({**TRUE, "omega0": 1.5e9}), err_method="sandwich", angle_span=40.0)
    fr, land = _gate_likelihood(fit, plan, float(v.max()), "ou", "log", ranges)
    flat = fr["omega0"].flat("friction.omega0")
    assert flat["validity.friction.omega0"]["code"] == "at_bound"
    assert flat["validity.friction.omega0"]["raw_value"] == 1.5e9 and math.isnan(flat["friction.omega0"])
    assert fr["tau0"].resolved and fr["gamma"].resolved and land["D"].resolved
    assert fr["tau0"].flat("friction.tau0")["validity.friction.tau0"]["raw_value"] is None
