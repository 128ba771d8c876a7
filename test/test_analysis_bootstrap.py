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
    EXACT_FIT_SD_RATIO,
    BootstrapCorrector,
    CorrectionRefusedError,
    FitRanges,
    GridFit,
    bootstrap_seed,
    correct,
    correction_spreads,
    fitted_scene,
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


def test_correction_removes_the_paired_bias() -> None:
    """An estimator with bias b on encoder data and none on exact data: at theta_hat = theta (1 + b) the
    bootstrap's encoder fit is theta_true* (1 + b). The log correction returns theta exactly, whatever the
    bootstrap record's own statistical error (theta_true* != theta_hat); tau0 (additive) likewise."""
    b = {"gamma": 0.05, "omega0": -0.03, "D": -0.08, "a": 0.1}
    hat = {k: TRUE[k] * (1 + b.get(k, 0.0)) for k in CORRECTED}
    hat["tau0"] = TRUE["tau0"] + 0.004
    noise = {"tau0": 0.003, "gamma": 0.97, "omega0": 1.02, "D": 1.1, "a": 0.8}    # the bootstrap record's luck
    truth = {k: (hat[k] + noise[k]) if k == "tau0" else hat[k] * noise[k] for k in CORRECTED}
    boot = {k: (truth[k] + 0.004) if k == "tau0" else truth[k] * (1 + b[k]) for k in CORRECTED}
    corr, err = correct(hat, boot, truth, dict.fromkeys(CORRECTED, 1.0))
    for k in CORRECTED:
        assert corr[k] == pytest.approx(TRUE[k], rel=1e-12), k
    assert err["tau0"] == 1.0 and err["gamma"] == pytest.approx(1 / 1.05)
    # an unbiased estimator is left alone
    same, _ = correct(hat, truth, truth, {})
    assert same == pytest.approx(hat)


def test_correct_rejects_non_positive_values() -> None:
    hat = dict(TRUE)
    with pytest.raises(AnalysisError, match="gamma"):
        correct(hat, {**hat, "gamma": -0.1}, hat, {})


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


def test_corrector_simulates_the_fitted_scene_and_fits_its_ground_truth() -> None:
    """The bootstrap record is the fitted scene through the encoder model (same quantization and rate,
    factor x the duration, its own seed); the analysis callback gets exactly those samples, and the
    ground-truth fit of the same record recovers the fitted parameters (no encoder in between)."""
    scene = load_scene("recovery", ["integrator.dt=0.001"])
    corr = BootstrapCorrector(scene, seed=11, factor=1.5, simulate=simulate_encoder)
    seen = {}
    hat = {"tau0": 0.2, "gamma": 0.5, "omega0": 0.01, "D": 4e-4, "a": 2.0}

    def analyse(chunks):
        t, th, ph = (np.concatenate(c) for c in zip(*chunks, strict=True))
        seen.update(t=t, phi=ph, theta=th)
        span = ph[-1] - ph[0]
        return GridFit(replace(_fit({k: v * 1.1 for k, v in hat.items()}), angle_span=span), np.empty(0),
                       np.empty(0), 0.0)

    fit = replace(_fit(hat), step=2e-4, velocity_threshold=3.3e-3)
    bc = corr(fit, 200.0, analyse)
    t, phi = seen["t"], seen["phi"]
    assert t[0] == 0.0 and t[-1] == pytest.approx(300.0, abs=1e-3)
    assert np.median(np.diff(t)) == pytest.approx(1e-3)
    ticks = phi / scene.encoder.resolution
    assert np.allclose(ticks, np.round(ticks), atol=1e-6)                  # quantized angles
    assert seen["theta"][-1] == pytest.approx(scene.drive.omega * 300.0, abs=2 * scene.encoder.resolution)
    assert bc.duration == 300.0 and bc.seed == 11 and bc.factor == 1.5
    # 300 s = 1.5 rad of exact data: the friction law within a few standard errors (gamma ~3 %)
    assert bc.bootstrap_truth["gamma"] == pytest.approx(0.5, rel=0.12)
    assert bc.bootstrap_truth["omega0"] == pytest.approx(0.01, rel=0.12)
    span = seen["phi"][-1] - seen["phi"][0]      # tau0: the landscape's path average, sd sqrt(2 D / (a^2 L))
    assert abs(bc.bootstrap_truth["tau0"] - 0.2) < 3 * np.sqrt(2 * 4e-4 / (4.0 * span))
    assert bc.bias["gamma"] == pytest.approx(0.55 / bc.bootstrap_truth["gamma"] - 1)
    assert bc.corrected["gamma"] == pytest.approx(0.5 * bc.bootstrap_truth["gamma"] / 0.55)
    # no grid data from the (stand-in) analysis: the correction's own error is unknown, and so is the total
    assert all(np.isnan(v) for v in bc.correction_sd.values()) and np.isnan(bc.errors["gamma"])
    with pytest.raises(ParameterError, match="bootstrap_factor"):
        BootstrapCorrector(scene, 1, factor=0.5, simulate=simulate_encoder)


def test_correction_refuses_a_degenerate_bootstrap_fit() -> None:
    """A bootstrap fit on the a -> 0 ridge (tau0 traded against the landscape's level) is not a bias:
    refused with the parameter named, rather than applied."""
    hat = dict(TRUE)
    with pytest.raises(AnalysisError, match="a bias factor"):
        correct(hat, {**hat, "a": 1e-6}, hat, {})
    with pytest.raises(AnalysisError, match="tau0 bias"):
        correct(hat, {**hat, "tau0": 1.1}, hat, {})
    ok, _ = correct(hat, {**hat, "a": 2.4}, hat, {})          # a 20 % bias is a bias
    assert ok["a"] == pytest.approx(2.0 * 2.0 / 2.4)


def test_iterated_correction_re_evaluates_the_bias_at_the_corrected_values() -> None:
    """iterations = 2: the second bias is evaluated at the first corrected values. With a bias that depends on
    gamma (factor 1 + (gamma - 0.4)), the fixed point arithmetic is known: 0.5 -> 0.5/1.1 -> 0.5/(1 + 0.5/1.1 - 0.4)."""
    scene = load_scene("recovery")
    hat = {"tau0": 0.2, "gamma": 0.5, "omega0": 0.01, "D": 4e-4, "a": 2.0}
    corr = BootstrapCorrector(scene, seed=3, iterations=2, simulate=simulate_encoder)
    simulated = []

    def paired(values, fit_, duration, analyse):        # stands in for simulate + the two fits
        simulated.append(dict(values))
        same = dict.fromkeys(values, 0.01)    # the exact fit as spread as the encoder fit: the paired correction
        return ({**values, "gamma": values["gamma"] * (1 + values["gamma"] - 0.4)}, dict(values),
                {"paired": same, "truth": same, "encoder": same})

    corr.paired_fits = paired
    bc = corr(_fit(hat), 100.0, analyse=None)
    assert len(simulated) == 2 and simulated[0] == hat
    assert simulated[1]["gamma"] == pytest.approx(0.5 / 1.1)
    assert bc.corrected["gamma"] == pytest.approx(0.5 / (1 + 0.5 / 1.1 - 0.4))
    assert bc.corrected["D"] == pytest.approx(4e-4)
    # the errors: the data fit's (1 % here) rescaled, and the correction's own (1 % of the log) in quadrature
    c = bc.corrected["gamma"]
    assert bc.errors["gamma"] == pytest.approx(np.hypot(0.005 * c / 0.5, 0.01 * c))
    assert bc.errors["tau0"] == pytest.approx(np.hypot(0.002, 0.01))
    with pytest.raises(ParameterError, match="bootstrap_iterations"):
        BootstrapCorrector(scene, 1, iterations=0, simulate=simulate_encoder)


@pytest.mark.parametrize("truth_sd", [0.002, 0.02])
def test_exact_data_bias_is_corrected_where_the_exact_fit_is_precise(truth_sd: float) -> None:
    """The bootstrap fit is compared with the values it was simulated at (plain bootstrap: the likelihood's own
    exact-data bias corrected too) where the exact fit's spread is at most EXACT_FIT_SD_RATIO of the encoder
    fit's, else with the exact fit (paired); the correction's error is the encoder fit's spread or the paired one."""
    scene = load_scene("recovery")
    hat = {"tau0": 0.2, "gamma": 0.5, "omega0": 0.01, "D": 4e-4, "a": 2.0}
    corr = BootstrapCorrector(scene, seed=3, simulate=simulate_encoder)
    enc = {**hat, "gamma": 0.55}            # the encoder chain: +10 %
    exact = {**hat, "gamma": 0.51}          # the likelihood on exact data: +2 %

    def paired(values, fit_, duration, analyse):
        return (dict(enc), dict(exact), {"paired": dict.fromkeys(values, 0.015),
                                         "truth": dict.fromkeys(values, truth_sd),
                                         "encoder": dict.fromkeys(values, 0.02)})

    corr.paired_fits = paired
    bc = corr(_fit(hat), 100.0, analyse=None)
    full = truth_sd <= EXACT_FIT_SD_RATIO * 0.02
    assert ("gamma" in bc.full) is full and set(bc.full) == (set(CORRECTED) if full else set())
    reference = 0.5 if full else 0.51
    assert bc.corrected["gamma"] == pytest.approx(0.5 * reference / 0.55)
    assert bc.bias["gamma"] == pytest.approx(0.55 / reference - 1)
    assert bc.correction_sd["gamma"] == (0.02 if full else 0.015)
    assert bc.simulated == hat


def test_correction_error_vanishes_for_identical_fits_and_grows_with_the_estimator_noise() -> None:
    """The paired difference of two fits of the same record: near zero when the two see (almost) the same data;
    with extra estimator noise on one of them, a clearly positive spread (the correction's own error)."""
    from shear_cell.analysis.calibration import ou_series
    from shear_cell.analysis.friction_fit import fit_friction_likelihood, log_friction

    rng = np.random.default_rng(5)
    n, h = 20_000, 2e-3
    cycle = np.concatenate([np.sin(np.linspace(0, np.pi, 40)) * 0.035, np.zeros(5)])
    v = np.resize(cycle, n)
    tau = log_friction(v, 0.2, 0.5, 0.01) + ou_series(n, h, 2.0, 2e-4, rng)
    noisy = tau + 5e-4 * rng.standard_normal(n)
    kw = {"step": h, "inertia": 0.0, "velocity_threshold": 1e-3, "errors": False}
    exact = GridFit(fit_friction_likelihood(tau, v, noise=False, **kw), tau, v, 0.0)
    tiny = tau + 1e-5 * rng.standard_normal(n)     # (a noise of exactly 0 is the noise fit's bound)
    same = correction_spreads(GridFit(fit_friction_likelihood(tiny, v, **kw), tiny, v, 0.0), exact,
                              inertia=0.0)["paired"]
    other = correction_spreads(GridFit(fit_friction_likelihood(noisy, v, **kw), noisy, v, 0.0), exact,
                               inertia=0.0)["paired"]
    for k in CORRECTED:
        assert other[k] > 0 and np.isfinite(other[k]), k
        assert same[k] < 0.2 * other[k], (k, same[k], other[k])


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
