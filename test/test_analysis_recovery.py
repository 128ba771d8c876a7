"""Parameter recovery from bags simulated through the encoder model (quantized, sampled).

Simulator -> encoder model -> rosbag2 bag -> analyze_bag. Integrator step
1 ms (rk4) keeps the runs short; the encoder samples at 1 kHz with 3e-5 rad
resolution as in the experiment.

* Friction law, ``recovery`` scene (I 0.05, kappa 0.99, tau0 0.2, gamma
  0.5, omega0 0.01, D 4e-4, a 2). The velocity-binned mean torque over
  slips is tau_d(v) + E[tau_s | v]. The plate runs faster where the
  landscape is low, and over a feasible run E[tau_s | v] varies with v by
  about as much as tau_d itself does in this regime (its whole weakening
  is (2 ln 2 - 1) gamma omega0 = 2e-3 N m; tau_s has std 1.4e-2 N m), so
  gamma is not recoverable to 5% from the data alone here. The estimator chain is checked (1) with the landscape switched off, from the
  data alone, and (2) with the landscape on, subtracting the recorded
  ground-truth tau_s from the *estimated* torque: what remains is the
  estimator's and the binning's own error.
* Landscape (D, a) from the spectrum of tau_s = tau - tau_d(v), ``sliding``
  scene driven at 4 rad/s for 200 s (800 rad of plate angle, 1600
  correlation angles; the statistical error of a is about 6%).
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from shear_cell.analysis.friction_fit import fit_friction, velocity_bins
from shear_cell.analysis.options import AnalysisOptions
from shear_cell.analysis.pipeline import analyze_bag
from shear_cell.estimator import estimate_torque
from shear_cell.offline import simulate_to_bag
from shear_cell.recording.reader import BagReader
from shear_cell.scenes import load_scene

TAU0, GAMMA, OMEGA0, D, A = 0.2, 0.5, 0.01, 4e-4, 2.0
FAST = ["integrator.dt=0.001"]


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("recovery")
    out = {}
    for key, scene, overrides, duration, storage in (
            ("smooth", "recovery", FAST + ["landscape.law=none"], 200.0, "mcap"),
            ("smooth_sqlite", "recovery", FAST + ["landscape.law=none"], 60.0, "sqlite3"),
            ("smooth_mcap", "recovery", FAST + ["landscape.law=none"], 60.0, "mcap"),
            ("rough", "recovery", FAST, 400.0, "mcap"),
            ("sliding", "sliding", FAST + ["drive.omega=4.0"], 200.0, "mcap")):
        path = root / key
        simulate_to_bag(load_scene(scene, overrides), 5, duration, path, storage=storage, progress=False)
        out[key] = path
    return out


def test_friction_law_from_data_without_landscape(bags) -> None:
    res = analyze_bag(bags["smooth"])
    assert len(res.events) > 30
    assert res.friction.tau0 == pytest.approx(TAU0, rel=0.05)
    assert res.friction.gamma == pytest.approx(GAMMA, rel=0.05)
    assert res.friction.omega0 == pytest.approx(OMEGA0, rel=0.15)
    assert res.velocity_mean == pytest.approx(0.005, rel=0.3)   # <phi'> -> omega_D on long runs
    assert res.scene["scene.friction.gamma"] == GAMMA            # the bag documents its scene


def test_friction_law_estimator_chain_with_landscape(bags) -> None:
    """Estimated torque minus the recorded tau_s, binned over slip samples -> tau_d exactly."""
    with BagReader(bags["rough"]) as bag:
        enc = bag.read_all("/encoder/joint_states")
        fr = bag.read_all("/ground_truth/friction")
        scene = bag.scene
    est = estimate_torque(enc["t"], enc["position"][:, 0], enc["position"][:, 1], kappa=scene.spring.kappa,
                          inertia=scene.plate.inertia, window=51, rate=scene.encoder.rate)
    tau_s = np.interp(est.t, fr["t"], fr["effort"][:, 1])
    res = analyze_bag(bags["rough"])
    moving = est.v > res.velocity_threshold
    bins = velocity_bins(est.v[moving], (est.tau - tau_s)[moving],
                         edges=np.geomspace(res.velocity_threshold, 10.0, 61), min_count=50)
    fit = fit_friction(bins)
    assert fit.tau0 == pytest.approx(TAU0, rel=0.05)
    assert fit.gamma == pytest.approx(GAMMA, rel=0.05)
    assert fit.omega0 == pytest.approx(OMEGA0, rel=0.15)
    # the data-only estimate of tau0 is within the landscape's path average
    sigma_path = np.sqrt(2 * D / (A * A * (res.grid_phi[-1] - res.grid_phi[0])))
    assert abs(res.friction.tau0 - TAU0) < 3 * sigma_path


def test_landscape_D_and_a_from_spectrum(bags) -> None:
    res = analyze_bag(bags["sliding"], options=AnalysisOptions(window=21))
    assert res.grid_phi[-1] - res.grid_phi[0] > 700
    assert res.spectrum.D == pytest.approx(1e-3, rel=0.15)       # sliding scene: D 1e-3, a 1
    assert res.spectrum.a == pytest.approx(1.0, rel=0.15)
    assert res.autocorrelation.phi_c == pytest.approx(1.0, rel=0.25)
    assert res.to_flat()["stochastic_torque.a_from_autocorrelation"] == pytest.approx(1.0, rel=0.25)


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
    assert data["friction.gamma"] == pytest.approx(GAMMA, rel=0.05)
    assert data["options.bins"] == 40 and data["scene.plate.inertia"] == 0.05
    assert (out / "report.html").stat().st_size > 10_000 and (out / "friction_law.png").is_file()
    assert "report:" in capsys.readouterr().out
    assert main(["analyze", str(bags["smooth"]), "--out", str(out), "--set", "window=20"]) == 2
