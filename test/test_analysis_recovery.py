"""Parameter recovery from bags simulated through the encoder model (quantized, sampled).

Simulator -> encoder model -> rosbag2 bag -> analyze_bag. Integrator step
1 ms (rk4) keeps the runs short; the encoder samples at 1 kHz with 3e-5 rad
resolution as in the experiment.

* Friction law and landscape, ``recovery`` scene (I 0.05, kappa 0.99, tau0
  0.2, gamma 0.5, omega0 0.01, D 4e-4, a 2). The paper's velocity-binned
  mean torque is tau_d(v) + E[tau_s | v] and the plate runs faster where
  the landscape is low: that fit is biased (gamma ~0.1). The joint
  likelihood on the fine angle grid (``friction_fit.fit_friction_likelihood``,
  the pipeline default) is checked (1) on the simulator's ground truth
  (true torque and velocity): consistent, and biased without its
  velocity-sensitivity Jacobian; (2) from the bag data alone.
  Measured (bench/recovery.py, 8000 s = 40 rad, seeds 1-3): ground truth
  gamma +1 %, omega0 +1 %; from the bag without correction gamma +5 %,
  D -8 % (the Savitzky-Golay smoothing in time, not modelled by the
  likelihood); with the paired bootstrap correction (the default) gamma
  +2.4 +- 3.6 %, D -1.5 %, omega0 +0.5 %, and a within its statistical
  error sqrt(2/(a L)) (16 % at L = 40 rad). The CI bag ``rough`` is 1500 s
  (about 7 rad); ``short_corr`` (a = 20, 4000 s = 400 correlation angles)
  resolves a to ~7 %.
* Landscape (D, a) from the spectrum of tau_s = tau - tau_d(v), ``sliding``
  scene driven at 4 rad/s for 200 s (800 rad of plate angle, 1600
  correlation angles; the statistical error of a is about 6%).
"""
from __future__ import annotations

import json
import math
from functools import partial

import numpy as np
import pytest

from shear_cell.analysis import pipeline
from shear_cell.analysis.friction_fit import fit_friction_likelihood
from shear_cell.analysis.options import AnalysisOptions
from shear_cell.estimator.resample import resample_on_angle
from shear_cell.offline import simulate_encoder, simulate_to_bag
from shear_cell.plate.simulator import Simulator
from shear_cell.scenes import load_scene

#: the analysis as ``shear-cell analyze`` runs it: with the simulator for the bootstrap bias correction
analyze_bag = partial(pipeline.analyze_bag, simulate=simulate_encoder)

TAU0, GAMMA, OMEGA0, D, A = 0.2, 0.5, 0.01, 4e-4, 2.0
FAST = ["integrator.dt=0.001"]
ROUGH_DURATION = 1500.0      # s: about 7 rad of plate travel, ~700 slips
A_SHORT = 20.0               # 1/rad: phi_c = 0.05 rad, ~5 slips per correlation angle
SHORT_CORR_DURATION = 4000.0  # s: about 20 rad = 400 correlation angles (a: sd sqrt(2/(a L)) ~ 7 %)


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("recovery")
    out = {}
    for key, scene, overrides, duration, storage in (
            ("smooth", "recovery", [*FAST, "landscape.law=none"], 200.0, "mcap"),
            ("smooth_sqlite", "recovery", [*FAST, "landscape.law=none"], 60.0, "sqlite3"),
            ("smooth_mcap", "recovery", [*FAST, "landscape.law=none"], 60.0, "mcap"),
            ("rough", "recovery", FAST, ROUGH_DURATION, "mcap"),
            ("short_corr", "recovery", [*FAST, f"landscape.a={A_SHORT}"], SHORT_CORR_DURATION, "mcap"),
            ("sliding", "sliding", [*FAST, "drive.omega=4.0"], 200.0, "mcap")):
        path = root / key
        simulate_to_bag(load_scene(scene, overrides), 5, duration, path, storage=storage, progress=False)
        out[key] = path
    return out


@pytest.fixture(scope="module")
def rough(bags):
    """The ``rough`` bag analysed with the defaults (bootstrap correction on), once for the module."""
    return analyze_bag(bags["rough"])


def test_friction_law_from_data_without_landscape(bags) -> None:
    """Landscape off: the binned fit is unbiased (no selection); the likelihood agrees within its (block sandwich)
    error; the landscape's D is driven to 0 and reported as a bound, not as a number."""
    res = analyze_bag(bags["smooth"])
    flat = res.to_flat()
    assert len(res.events) > 30
    assert flat["friction.binned.tau0"] == pytest.approx(TAU0, rel=0.05)
    assert flat["friction.binned.gamma"] == pytest.approx(GAMMA, rel=0.05)
    assert flat["friction.binned.omega0"] == pytest.approx(OMEGA0, rel=0.15)
    for k, true in (("tau0", TAU0), ("gamma", GAMMA), ("omega0", OMEGA0)):
        assert abs(flat[f"friction.{k}"] - true) < 4 * flat[f"friction.{k}_err"], k
        assert flat[f"validity.friction.{k}"]["err_method"] == "sandwich"
    assert res.likelihood.D < 1e-6                                # no landscape: D -> 0 ...
    assert flat["stochastic_torque.likelihood.D"] is None or math.isnan(flat["stochastic_torque.likelihood.D"])
    assert flat["validity.stochastic_torque.likelihood.D"]["code"] == "at_bound"   # ... a bound, not a value
    assert flat["validity.stochastic_torque.D"]["code"] == "at_bound"              # the spectrum is flat
    # <phi'> = omega_D between slip starts (the spring's loading transient excluded), within its error
    v, err = flat["velocity.mean"], flat["velocity.mean_err"]
    assert abs(v - 0.005) < 3 * err + 1e-9 and err < 1e-3 * 0.005
    assert res.scene["scene.friction.gamma"] == GAMMA            # the bag documents its scene


def test_likelihood_is_consistent_on_the_ground_truth() -> None:
    """True torque and velocity of the simulator -> the likelihood gives the scene's parameters back;
    without the Jacobian term it does not (the plate's velocity at a grid point depends on the landscape
    within the last grid step)."""
    scene = load_scene("recovery", FAST)
    gt = Simulator(scene, 11).run(2000.0)
    step = 2e-4
    g = resample_on_angle(gt.phi, gt.t, gt.tau, gt.v, step=step)
    kw = {"step": step, "inertia": scene.plate.inertia, "velocity_threshold": 3.3e-3, "noise": False}
    fit = fit_friction_likelihood(g.values[0], g.values[1], **kw)
    L = fit.angle_span
    assert L > 8.0
    assert fit.tau0 == pytest.approx(TAU0, rel=0.03)
    assert fit.gamma == pytest.approx(GAMMA, rel=0.06)
    assert fit.omega0 == pytest.approx(OMEGA0, rel=0.06)
    assert pytest.approx(D, rel=0.06) == fit.D
    assert fit.a == pytest.approx(A, rel=3 * np.sqrt(2 / (A * L)))     # record-length limited
    biased = fit_friction_likelihood(g.values[0], g.values[1], jacobian=False, errors=False, **kw)
    assert biased.omega0 > 1.15 * OMEGA0


def test_friction_law_and_landscape_from_data_with_landscape(rough) -> None:
    """Data only (encoder angles of the bag): the likelihood recovers what the binned fit cannot. The record
    (7 rad, 14 correlation angles) is too short for honest error bars: every estimate is reported as not
    resolved (short_record), and the fits themselves are checked here."""
    res = rough
    flat = res.to_flat()
    assert flat["friction.method"] == "likelihood"
    assert flat["friction.likelihood.bias_correction"] == "bootstrap"
    assert len(res.events) > 300
    L = flat["friction.likelihood.angle_span"]
    assert L > 5.0
    lik = res.likelihood
    # tau0 is limited by the landscape's path average over L: sd sqrt(2 D / (a^2 L)) (2.6 % at 7 rad)
    assert abs(lik.tau0 - TAU0) < 3 * np.sqrt(2 * D / (A * A * L))
    # gamma: sd over seeds ~4 % at 7 rad (bench/recovery.py: ~2 % at 40 rad)
    assert lik.gamma == pytest.approx(GAMMA, rel=0.12)
    assert lik.omega0 == pytest.approx(OMEGA0, rel=0.15)
    assert pytest.approx(D, rel=0.15) == lik.D
    # a: 7 rad are 14 correlation angles, sd sqrt(2/(a L)) = 26 %; a is checked on the short_corr bag
    assert lik.a == pytest.approx(A, rel=1.0)
    # the estimator noise is measured (quantization through the SG second derivative, window 51 at 1 kHz)
    assert 1e-4 < lik.noise_std < 2e-3
    # the paper's binned fit of the same data is far off (selection: fast where the landscape is low) ...
    assert abs(res.friction_binned.gamma - GAMMA) > 0.2 * GAMMA
    assert flat["validity.friction.binned.gamma"]["code"] in ("model_rejected", "short_record")
    # ... and what is reported from a record this short (14-22 correlation angles, at the limit of 10 blocks of
    # 2 phi_c) either is not resolved (short_record) or carries an error bar that covers the truth
    truth = {"friction.tau0": TAU0, "friction.gamma": GAMMA, "friction.omega0": OMEGA0,
             "stochastic_torque.likelihood.D": D, "stochastic_torque.likelihood.a": A}
    assert flat["record.correlation_angles"] < 30
    for k, true in truth.items():
        v = flat[f"validity.{k}"]
        if v["resolved"]:
            assert abs(flat[k] - true) < 4 * flat[f"{k}_err"], (k, flat[k], flat[f"{k}_err"])
        else:
            assert v["code"] == "short_record" and math.isnan(flat[k]), (k, v)


def test_bootstrap_removes_the_estimator_bias(bags, rough) -> None:
    """Without the correction the time smoothing of the estimator biases D low (~ -9 %, bench); the paired
    bootstrap (encoder fit vs ground-truth fit of one record simulated at the fit) finds that bias and
    removes it. Independent check: the scene's D, which the correction never sees. Every tolerance is the
    statistic's own reported error (no number tuned to one realization)."""
    flat = rough.to_flat()
    bc = rough.bias_correction
    raw, corrected = bc.fitted["D"], rough.likelihood.D
    # the bootstrap's own fits of one record: its encoder fit is biased low against its ground-truth fit, by
    # more than 2 of the paired difference's own standard deviations (of ln D)
    assert math.log(bc.bootstrap["D"] / bc.bootstrap_truth["D"]) < -2 * bc.correction_sd["D"]
    # the corrected D covers the truth within 3 of its reported errors (data fit and correction combined) ...
    err = rough.likelihood.errors["D"]
    assert abs(corrected - D) < 3 * err, (corrected, err)
    assert flat["friction.likelihood.bootstrap.seed"] not in (None, flat["scene.seed"])
    off = analyze_bag(bags["rough"], options=AnalysisOptions(friction_bias_correction="none"))
    assert off.to_flat()["friction.likelihood.bias_correction"] == "none"
    assert raw == off.likelihood.D
    # without the simulator (the analysis does not import it) the same fit comes out uncorrected, and says so
    plain = pipeline.analyze_bag(bags["rough"])
    assert plain.likelihood is not None and raw == plain.likelihood.D
    assert any("no simulate callable given" in n for n in plain.notes), plain.notes


@pytest.mark.slow  # ~25 s: a long record analysed with the bootstrap correction
def test_all_five_parameters_on_a_record_of_many_correlation_angles(bags) -> None:
    """phi_c = 0.05 rad and 20 rad of travel: a is resolved (sd ~7 %) and every parameter is within
    the issue's bounds except gamma, whose seed-to-seed spread at this length (~3 %) needs the bench's
    8000 s records for the 5 % bound."""
    flat = analyze_bag(bags["short_corr"]).to_flat()
    L = flat["friction.likelihood.angle_span"]
    assert A_SHORT * L > 300
    assert flat["friction.tau0"] == pytest.approx(TAU0, rel=0.05)
    assert flat["friction.gamma"] == pytest.approx(GAMMA, rel=0.12)
    assert flat["friction.omega0"] == pytest.approx(OMEGA0, rel=0.15)
    assert flat["stochastic_torque.likelihood.D"] == pytest.approx(D, rel=0.15)
    assert flat["stochastic_torque.likelihood.a"] == pytest.approx(A_SHORT, rel=0.15)
    # resolved, with block-sandwich errors that cover the truth (4 sigma: five parameters, one seed; the
    # coverage over seeds is bench/bench_calibration.py's)
    truth = {"friction.tau0": TAU0, "friction.gamma": GAMMA, "friction.omega0": OMEGA0,
             "stochastic_torque.likelihood.D": D, "stochastic_torque.likelihood.a": A_SHORT}
    for k, true in truth.items():
        assert flat[f"validity.{k}"]["resolved"], (k, flat[f"validity.{k}"])
        assert abs(flat[k] - true) < 4 * flat[f"{k}_err"], (k, flat[k], flat[f"{k}_err"])


def test_landscape_d_and_a_from_spectrum(bags) -> None:
    res = analyze_bag(bags["sliding"], options=AnalysisOptions(window=21))
    assert res.grid_phi[-1] - res.grid_phi[0] > 700
    assert pytest.approx(1e-3, rel=0.15) == res.spectrum.D       # sliding scene: D 1e-3, a 1
    assert res.spectrum.a == pytest.approx(1.0, rel=0.15)
    assert res.to_flat()["friction.method"] == "binned"        # steady sliding: no slip events


def test_torque_autocorrelation_from_encoder_equals_that_of_the_true_torque(bags) -> None:
    """phi_c of the torque estimated from encoder data = phi_c of the recorded true torque.

    In steady sliding the torque's correlation angle is not the landscape's
    1/a: the velocity responds to tau_s over about one oscillator period, i.e.
    over several rad at 4 rad/s, and tau_d(v) adds that correlation (measured
    on the simulator's ground truth, 800 rad: phi_c(tau) 1.14 / 1.32 rad vs
    phi_c(tau_s) 0.97 / 1.09 rad for seeds 1 / 2). What the analysis must get
    right is the statistic of the torque itself, through the encoder model
    and the estimator: compared here with the same statistic computed
    independently from the recorded ground truth.
    """
    from shear_cell.analysis.autocorrelation import autocorrelation, fit_exponential_decay
    from shear_cell.recording.reader import BagReader

    opts = AnalysisOptions(window=21)
    res = analyze_bag(bags["sliding"], options=opts)
    with BagReader(bags["sliding"]) as bag:
        gt = bag.read_all("/ground_truth/joint_states")
    grid = resample_on_angle(gt["position"][:, 2], gt["t"], gt["effort"][:, 2], step=opts.grid_step)
    n = round(opts.acf_max_lag / opts.grid_step)
    true = fit_exponential_decay(np.arange(n + 1) * opts.grid_step,
                                 autocorrelation(grid.values[0], max_lag=n),
                                 min_lag=opts.acf_min_lag, min_acf=opts.acf_min_acf)
    assert res.autocorrelation.phi_c == pytest.approx(true.phi_c, rel=0.05)
    assert 0.7 < true.phi_c < 2.0  # of the order of the landscape's 1 rad


def test_mcap_and_sqlite3_give_identical_results(bags) -> None:
    a = analyze_bag(bags["smooth_mcap"]).to_flat()
    b = analyze_bag(bags["smooth_sqlite"]).to_flat()
    assert a["events.count"] > 5 and np.isfinite(a["friction.gamma"])
    assert json.dumps(a, sort_keys=True, default=str) == json.dumps(b, sort_keys=True, default=str)


def test_cli_analyze_writes_results_and_report(bags, tmp_path, capsys) -> None:
    from shear_cell.cli.main import main

    out = tmp_path / "ana"
    assert main(["analyze", str(bags["smooth"]), "--out", str(out), "--no-progress", "--set", "bins=40"]) == 0
    data = json.loads((out / "results.json").read_text())
    assert data["friction.binned.gamma"] == pytest.approx(GAMMA, rel=0.05)
    assert data["friction.method"] == "likelihood" and data["friction.gamma"] == pytest.approx(GAMMA, rel=0.2)
    assert data["options.bins"] == 40 and data["scene.plate.inertia"] == 0.05
    assert (out / "report.html").stat().st_size > 10_000 and (out / "friction_law.png").is_file()
    assert "report:" in capsys.readouterr().out
    assert main(["analyze", str(bags["smooth"]), "--out", str(out), "--set", "window=20"]) == 2


def test_in_memory_samples_equal_the_bag(bags) -> None:
    """offline.simulate_encoder (no bag I/O: the bootstrap's and the long benchmarks' path) yields exactly
    the encoder samples the bag records (times to the bag's 1 ns stamps, angles bit for bit), and the
    analysis of both agrees (to the ns rounding of the stamps)."""
    from shear_cell.analysis.pipeline import analyze_chunks
    from shear_cell.offline import simulate_encoder
    from shear_cell.recording.reader import BagReader

    scene = load_scene("recovery", [*FAST, "landscape.law=none"])
    with BagReader(bags["smooth_mcap"]) as bag:
        rec = bag.read_all("/encoder/joint_states")
    parts = [s for _, s in simulate_encoder(scene, 5, 60.0)]
    t = np.concatenate([p.t for p in parts])
    assert t.size == rec["t"].size
    assert np.max(np.abs(t - rec["t"])) < 1e-9
    assert np.array_equal(np.concatenate([p.theta_d for p in parts]), rec["position"][:, 0])
    assert np.array_equal(np.concatenate([p.phi for p in parts]), rec["position"][:, 1])
    a = analyze_bag(bags["smooth_mcap"])
    b = analyze_chunks(((p.t, p.theta_d, p.phi) for p in parts), kappa=scene.spring.kappa,
                       inertia=scene.plate.inertia, rate=scene.encoder.rate,
                       resolution=scene.encoder.resolution)
    assert len(a.events) == len(b.events) > 5
    for name in ("friction_binned", "likelihood"):
        for k in ("tau0", "gamma", "omega0"):
            assert getattr(getattr(b, name), k) == pytest.approx(getattr(getattr(a, name), k), rel=1e-6), (name, k)
    np.testing.assert_allclose(b.grid_tau, a.grid_tau, rtol=1e-9)
    np.testing.assert_allclose(b.events.duration, a.events.duration, rtol=1e-6)
