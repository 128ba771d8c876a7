"""End-to-end analysis on synthetic encoder arrays with known friction law, landscape and events."""
from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.signal import lfilter

from shear_cell.analysis.friction_fit import log_friction
from shear_cell.analysis.options import AnalysisOptions, options_from_mapping
from shear_cell.analysis.pipeline import analyze_arrays, write_results_json
from shear_cell.errors import ParameterError
from shear_cell.statistics import detect_slip_events

KAPPA, INERTIA, RATE, Q = 0.99, 0.05, 1000.0, 3e-5
TAU0, GAMMA, OMEGA0, D, A = 0.2, 0.5, 0.01, 4e-6, 2.0

REQUIRED_KEYS = ("torque.mean", "torque.std", "torque.skewness", "torque.gamma_shape",
                 "torque.at_detachment.gamma_shape", "torque.at_stationary.gamma_shape", "autocorrelation.phi_c",
                 "sum_variable.M", "sum_variable.ks_to_M1", "sum_variable.kotz_r", "sum_variable.rho",
                 "friction.tau0", "friction.gamma", "friction.omega0", "stochastic_torque.D", "stochastic_torque.a",
                 "events.count", "events.velocity_threshold", "events.duration.exponent",
                 "events.duration.peak_mode", "events.duration.peak_mean", "events.size.exponent", "velocity.mean")


def _synthetic(seed: int = 0, n_ev: int = 120):
    """Half-sine slips separated by sticks; theta_D chosen so that
    kappa (theta_D - phi) - I phi'' = tau_d(phi') + tau_s(phi) exactly (OU landscape, weak)."""
    rng = np.random.default_rng(seed)
    dt = 1 / RATE
    v_parts, acc_parts = [], []
    for _ in range(n_ev):
        ns = int(rng.integers(200, 1500))
        v_parts += [np.zeros(ns)]
        acc_parts += [np.zeros(ns)]
        nd = int(rng.integers(400, 2500))
        T, amp = nd * dt, rng.uniform(0.01, 0.06)
        s = np.arange(1, nd) * dt
        v_parts += [amp * np.sin(np.pi * s / T)]
        acc_parts += [amp * np.pi / T * np.cos(np.pi * s / T)]
    v_parts += [np.zeros(500)]
    acc_parts += [np.zeros(500)]
    v = np.concatenate(v_parts)
    acc = np.concatenate(acc_parts)
    t = np.arange(v.size) * dt
    phi = np.concatenate([[0.0], np.cumsum((v[1:] + v[:-1]) / 2 * dt)])
    h = 1e-4
    rho = np.exp(-A * h)
    n_grid = int(phi[-1] / h) + 3
    e = rng.standard_normal(n_grid) * np.sqrt(D / A * (1 - rho**2))
    e[0] = rng.standard_normal() * np.sqrt(D / A)
    tau_s = np.interp(phi, np.arange(n_grid) * h, lfilter([1.0], [1.0, -rho], e))
    tau = log_friction(v, TAU0, GAMMA, OMEGA0) + tau_s
    theta_d = phi + (tau + INERTIA * acc) / KAPPA
    quant = lambda x: np.round(x / Q) * Q  # noqa: E731
    return t, quant(theta_d), quant(phi), v, tau


@pytest.fixture(scope="module")
def run():
    t, theta_d, phi, v, tau = _synthetic()
    res = analyze_arrays(t, theta_d, phi, kappa=KAPPA, inertia=INERTIA, rate=RATE, resolution=Q,
                         chunk_size=7919)
    return t, theta_d, phi, v, tau, res


def test_events_match_the_true_velocity(run) -> None:
    t, _, phi, v, tau, res = run
    thr = res.velocity_threshold
    truth = detect_slip_events(t, phi, v, tau, velocity_threshold=thr, release_threshold=thr / 2)
    assert len(res.events) == len(truth) == 120
    # start/end are threshold crossings of a smoothed velocity: within a few ms of the truth
    np.testing.assert_allclose(res.events.t_start, truth.t_start, atol=0.02)
    np.testing.assert_allclose(res.events.duration, truth.duration, atol=0.03)
    np.testing.assert_allclose(res.events.size, truth.size, rtol=0.02, atol=2e-4)


def test_friction_law_recovered(run) -> None:
    fr = run[-1].friction
    assert fr.tau0 == pytest.approx(TAU0, rel=0.01)
    assert fr.gamma == pytest.approx(GAMMA, rel=0.05)
    assert fr.omega0 == pytest.approx(OMEGA0, rel=0.1)


def test_default_threshold_ignores_a_creeping_quantized_plate() -> None:
    """A plate that creeps one encoder tick at a time (true velocity 3e-5 rad/s, far below any slip) is no slip
    at the default threshold (the encoder's noise floor); a third of that floor counts the tick steps as
    spurious slips. Independent of how the floor is computed: only the physics of a creeping plate."""
    n = 60_000                                     # 60 s at 1 kHz, one tick per second
    t = np.arange(n) / RATE
    phi = Q * np.floor(t)                          # quantized creep: a step of one tick every second
    theta_d = phi + 0.2 / KAPPA                    # the spring holds the plate's static friction
    default = analyze_arrays(t, theta_d, phi, kappa=KAPPA, inertia=INERTIA, rate=RATE, resolution=Q)
    assert len(default.events) == 0
    third = AnalysisOptions(velocity_threshold=default.velocity_threshold / 3)
    low = analyze_arrays(t, theta_d, phi, kappa=KAPPA, inertia=INERTIA, rate=RATE, options=third)
    assert len(low.events) >= 50                   # ~one spurious "slip" per tick step
    assert np.all(low.events.size < 2 * Q)          # each no larger than a tick or two


def test_velocity_and_torque_summaries(run) -> None:
    t, _, phi, v, tau, res = run
    assert res.velocity_mean == pytest.approx((phi[-1] - phi[0]) / (t[-1] - t[0]))
    assert res.velocity.moving_fraction == pytest.approx(np.mean(v > res.velocity_threshold), abs=0.01)
    grid_truth = np.interp(res.grid_phi, phi[np.r_[True, np.diff(phi) > 0]], tau[np.r_[True, np.diff(phi) > 0]])
    assert res.torque.mean == pytest.approx(grid_truth.mean(), abs=3e-4)
    assert res.torque.std == pytest.approx(grid_truth.std(), rel=0.05)
    assert res.at_detachment.n == len(res.events)
    assert res.at_stationary.n >= len(res.events)      # at least the velocity maximum of each slip


def test_results_json_has_every_key(run, tmp_path) -> None:
    res = run[-1]
    path = write_results_json(res, tmp_path / "results.json")
    data = json.loads(path.read_text())
    for key in REQUIRED_KEYS:
        assert key in data, key
    assert data["events.count"] == 120
    assert data["sum_variable.M"] == [1, 16, 256, 512]
    assert len(data["sum_variable.kotz_r"]) == 4


def test_report_writes_figures_and_html(run, tmp_path) -> None:
    from shear_cell.analysis.report import write_report

    path = write_report(run[-1], tmp_path)
    text = path.read_text()
    for name in ("torque_pdf", "autocorrelation", "friction_law", "slip_events", "velocity_pdf"):
        png = tmp_path / f"{name}.png"
        assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"alt='{name}'" in text
    assert "data:image/png;base64," in text and "friction.gamma" in text


def test_chunking_does_not_change_results() -> None:
    t, theta_d, phi, _, _ = _synthetic(seed=3, n_ev=15)
    a = analyze_arrays(t, theta_d, phi, kappa=KAPPA, inertia=INERTIA, rate=RATE, resolution=Q, chunk_size=100_000)
    b = analyze_arrays(t, theta_d, phi, kappa=KAPPA, inertia=INERTIA, rate=RATE, resolution=Q, chunk_size=997)
    np.testing.assert_allclose(a.events.duration, b.events.duration, rtol=1e-12)
    np.testing.assert_allclose(a.grid_tau, b.grid_tau, rtol=0, atol=1e-12)
    assert a.friction.gamma == pytest.approx(b.friction.gamma, rel=1e-6)   # optimizer tolerance


def test_options_validation() -> None:
    with pytest.raises(ParameterError, match=r"analysis\.window"):
        AnalysisOptions(window=20)
    with pytest.raises(ParameterError, match=r"analysis\.bogus"):
        options_from_mapping({"bogus": 1})
    assert options_from_mapping({"M": [1, 4]}).M == (1, 4)
    t = np.arange(100) / RATE
    with pytest.raises(ParameterError, match=r"analysis\.velocity_threshold"):
        analyze_arrays(t, t, t, kappa=1.0, inertia=0.0, rate=RATE)     # no threshold, no resolution


def test_torque_only_bag(tmp_path) -> None:
    """A bag with only a WrenchStamped torque topic gives the recorded-torque summary."""
    from scipy import stats

    from shear_cell.analysis.pipeline import analyze_bag
    from shear_cell.recording import messages as M  # noqa: N812 (the recording modules' own alias)
    from shear_cell.recording.writer import BagWriter
    from shear_cell.statistics import gamma_shape_from_log_ratio

    rng = np.random.default_rng(9)
    tau = rng.gamma(10.0, 0.01, 3000)
    t_ns = (np.arange(tau.size) * 1_000_000).astype(np.int64)
    path = tmp_path / "bag"
    with BagWriter(path, "mcap", metadata={}) as bag:
        bag.add_topic("/lab/torque", M.WRENCH_STAMPED, "reliable_deep")
        for t, cdr in zip(t_ns, M.wrench_stamped_cdr(t_ns, "plate", torque_z=tau), strict=True):
            bag.write_raw("/lab/torque", int(t), cdr)
    res = analyze_bag(path, torque_topic="/lab/torque", options=AnalysisOptions(chunk_size=700))
    rt = res.recorded_torque
    assert rt.n == tau.size
    assert rt.mean == pytest.approx(tau.mean(), rel=1e-12)
    assert rt.std == pytest.approx(tau.std(), rel=1e-9)
    assert rt.skewness == pytest.approx(stats.skew(tau), rel=1e-6)
    s = np.log(tau.mean()) - np.log(tau).mean()
    assert rt.gamma_shape == pytest.approx(gamma_shape_from_log_ratio(s), rel=1e-9)
    flat = res.to_flat()
    assert flat["recorded_torque.n"] == tau.size and "only the recorded torque" in flat["notes"][0]
    from shear_cell.analysis.report import write_report
    assert write_report(res, tmp_path / "out").is_file()


def test_config_file_is_generated_from_the_option_fields() -> None:
    """config/analysis.yaml is the text generated from the option fields (one source of the option docs), and
    parses back to exactly the defaults."""
    from pathlib import Path

    import yaml

    from shear_cell.analysis.options import options_yaml

    text = (Path(__file__).resolve().parents[1] / "config" / "analysis.yaml").read_text()
    assert text == options_yaml(), "regenerate: python -m shear_cell.analysis.options > config/analysis.yaml"
    assert options_from_mapping(yaml.safe_load(text)) == AnalysisOptions()


def _bag_without_scene(path, names, t_ns, position, msgtype=None):
    """A bag with one encoder topic and no scene (as a lab would record it)."""
    from shear_cell.recording import messages as M  # noqa: N812 (the recording modules' own alias)
    from shear_cell.recording.writer import BagWriter

    with BagWriter(path, "mcap", metadata={}) as bag:
        if msgtype == M.WRENCH_STAMPED:
            bag.add_topic("/encoder/joint_states", M.WRENCH_STAMPED, "reliable_deep")
            for t, cdr in zip(t_ns, M.wrench_stamped_cdr(t_ns, "plate", torque_z=position[:, 0]), strict=True):
                bag.write_raw("/encoder/joint_states", int(t), cdr)
            return path
        bag.add_topic("/encoder/joint_states", M.JOINT_STATE, "reliable_deep")
        for t, cdr in zip(t_ns, M.joint_state_cdr(t_ns, names, position=position), strict=True):
            bag.write_raw("/encoder/joint_states", int(t), cdr)
    return path


@pytest.fixture(scope="module")
def lab_bags(tmp_path_factory):
    """Bags without a scene: good, a 1-joint JointState, a torque topic where the encoder is documented,
    duplicated messages (every stamp twice)."""
    from shear_cell.recording import messages as M  # noqa: N812 (the recording modules' own alias)

    root = tmp_path_factory.mktemp("lab")
    t, theta_d, phi, _, _ = _synthetic(seed=3, n_ev=4)
    t_ns = np.round(t * 1e9).astype(np.int64)
    pos = np.column_stack([theta_d, phi])
    return {"good": _bag_without_scene(root / "good", ("motor", "plate"), t_ns, pos),
            "one": _bag_without_scene(root / "one", ("plate",), t_ns, pos[:, 1:]),
            "wrench": _bag_without_scene(root / "wrench", (), t_ns, pos, msgtype=M.WRENCH_STAMPED),
            "dup": _bag_without_scene(root / "dup", ("motor", "plate"), np.repeat(t_ns[:3000], 2),
                                      np.repeat(pos[:3000], 2, axis=0))}


def test_bag_without_scene_asks_for_every_missing_value_at_once(lab_bags) -> None:
    from shear_cell.analysis.pipeline import analyze_bag

    with pytest.raises(ParameterError) as err:
        analyze_bag(lab_bags["good"])
    msg = str(err.value)
    for item in ("--set kappa=", "--set inertia=", "--set resolution="):
        assert item in msg, msg
    res = analyze_bag(lab_bags["good"], options=AnalysisOptions(kappa=KAPPA, inertia=INERTIA, resolution=Q))
    assert len(res.events) == 4


def test_unknown_joint_names_are_an_error_naming_the_joints_found(lab_bags) -> None:
    from shear_cell.analysis.pipeline import analyze_bag

    opts = AnalysisOptions(kappa=KAPPA, inertia=INERTIA, resolution=Q)
    with pytest.raises(ParameterError, match=r"analysis\.joints.*motor, plate"):
        analyze_bag(lab_bags["good"], options=opts, joints=("motor", "plat"))
    with pytest.raises(ParameterError, match=r"1 joint"):
        analyze_bag(lab_bags["one"], options=opts, joints=("motor", "plate"))


def test_wrong_message_type_and_duplicated_messages_are_clear_errors(lab_bags) -> None:
    from shear_cell.analysis.pipeline import analyze_bag

    opts = AnalysisOptions(kappa=KAPPA, inertia=INERTIA, resolution=Q)
    with pytest.raises(ParameterError, match="WrenchStamped"):
        analyze_bag(lab_bags["wrench"], options=opts)
    with pytest.raises(ParameterError, match=r"analysis\.rate.*do not increase"):
        analyze_bag(lab_bags["dup"], options=opts)                        # was ZeroDivisionError
    with pytest.raises(ParameterError, match="strictly increasing"):
        analyze_bag(lab_bags["dup"], options=AnalysisOptions(kappa=KAPPA, inertia=INERTIA, resolution=Q,
                                                             rate=RATE))   # the estimator names the stamps


def test_likelihood_is_not_promoted_for_a_landscape_it_does_not_model(tmp_path) -> None:
    """A record whose scene has the gamma landscape law: the OU likelihood's fit is not reported as friction.*
    (wrong_landscape), its raw values are in their own machine-readable field ``validity.X.raw_value``, the
    binned fit keeps its own validity."""
    from shear_cell.analysis.pipeline import analyze_chunks

    t, theta_d, phi, _, _ = _synthetic(seed=4, n_ev=40)
    res = analyze_chunks([(t, theta_d, phi)], kappa=KAPPA, inertia=INERTIA, rate=RATE, resolution=Q,
                         scene={"scene.landscape.law": "gamma", "scene.friction.law": "log"})
    flat = res.to_flat()
    assert flat["friction.method"] == "likelihood"
    for k in ("friction.tau0", "friction.gamma", "friction.omega0", "stochastic_torque.likelihood.D"):
        v = flat[f"validity.{k}"]
        assert v["code"] == "wrong_landscape" and "'gamma'" in v["reason"], (k, v)
        assert np.isnan(flat[k])
    lik = res.likelihood
    assert lik is not None
    for k, raw in (("friction.tau0", lik.tau0), ("friction.gamma", lik.gamma), ("friction.omega0", lik.omega0),
                   ("stochastic_torque.likelihood.D", lik.D), ("stochastic_torque.likelihood.a", lik.a)):
        assert flat[f"validity.{k}"]["raw_value"] == raw, k
    assert flat["validity.friction.binned.gamma"]["code"] != "wrong_landscape"
    # a resolved estimate has no raw value (its value is the result); results.json carries the field as a number
    resolved = [k for k, v in flat.items() if k.startswith("validity.") and isinstance(v, dict) and v["resolved"]]
    assert resolved and all(flat[k]["raw_value"] is None for k in resolved)
    doc = json.loads(write_results_json(res, tmp_path / "results.json").read_text())
    assert doc["validity.friction.gamma"]["raw_value"] == pytest.approx(lik.gamma)
