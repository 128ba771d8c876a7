"""``shear-cell bringup``: the whole graph as real processes on a private domain, into a bag.

One real-time run (R = 1, 1 kHz ground truth and encoder) serves most tests: during it
the test joins the domain, waits for 2 s of simulated time and changes the motor speed
live (a bad value first: refused with a reason). A second run checks zero loss at the highest
fixed factor claimed (CLAIMED_RTF); zero loss as fast as the graph keeps up (R = 0, sqlite3
storage) is test_soak.py's (60 s of simulated time).
Expectations are independent of the nodes: the offline Simulator replaying the recorded
command history, the offline estimator / event detector on the recorded streams,
closed-form stamp grids.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENE_ARGS = ["--scene", "paper", "--set", "drive.omega=0.05", "--set", "friction.tau0=0.02",
              "--set", "friction.gamma=0.05", "--set", "landscape.D=1e-4"]
DURATION = 8.0
CLAIMED_RTF = 5.0
"""Highest fixed real-time factor claimed with zero loss (bench/bench_graph.py, bench/README.md)."""
NEW_SPEED = 0.08
SEED = 7


def _env(tmp: Path) -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_LOG_DIR=str(tmp / "ros_log"),
               PYTHONPATH=os.pathsep.join([str(ROOT)] + [p for p in [env.get("PYTHONPATH")] if p]))
    return env


def _bringup(tmp: Path, domain: int, *extra: str) -> subprocess.Popen[str]:
    cmd = [sys.executable, "-m", "shear_cell", "bringup", *SCENE_ARGS, "--seed", str(SEED),
           "--domain-id", str(domain), "--bag", str(tmp / "bag"), *extra]
    return subprocess.Popen(cmd, env=_env(tmp), cwd=tmp, text=True, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT)


class Probe:
    """A test-side rclpy node on the bringup's domain (own context)."""

    def __init__(self, domain: int) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("test_probe", context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.t = -1.0
        self.node.create_subscription(Clock, "/clock", self._clock,
                                      QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))

    def _clock(self, msg) -> None:
        self.t = msg.clock.sec + msg.clock.nanosec * 1e-9

    def spin_until(self, cond, timeout: float, proc: subprocess.Popen | None = None) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)
            if cond():
                return True
            if proc is not None and proc.poll() is not None:
                return False
        return False

    def set_param(self, node: str, name: str, value: float):
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters
        cli = self.node.create_client(SetParameters, f"/{node}/set_parameters")
        assert cli.wait_for_service(timeout_sec=30)
        req = SetParameters.Request(parameters=[Parameter(name=name, value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE, double_value=value))])
        fut = cli.call_async(req)
        assert self.spin_until(fut.done, 30)
        return fut.result().results[0]

    def close(self) -> None:
        self.node.destroy_node()
        self.ctx.try_shutdown()


@pytest.fixture(scope="module")
def fixed_started(tmp_path_factory):
    """The fixed-R run (:func:`fixed_run`), started first: it runs side by side with the live run."""
    tmp = tmp_path_factory.mktemp("bringup_fixed")
    domain = 60 + os.getpid() % 10
    proc = _bringup(tmp, domain, "--duration", str(DURATION), "--real-time-factor", str(CLAIMED_RTF))
    yield tmp, proc
    if proc.poll() is None:
        proc.kill()
        proc.communicate()


@pytest.fixture(scope="module")
def live_run(tmp_path_factory, fixed_started):
    tmp = tmp_path_factory.mktemp("bringup_rt")
    domain = 70 + os.getpid() % 10
    proc = _bringup(tmp, domain, "--duration", str(DURATION), "--real-time-factor", "1")
    probe = Probe(domain)
    try:
        assert probe.spin_until(lambda: probe.t >= 2.0, 180, proc), "the clock never reached 2 s"
        rejected = probe.set_param("motor", "speed", -0.1)
        t_before = probe.t
        accepted = probe.set_param("motor", "speed", NEW_SPEED)
        t_after = probe.t
    finally:
        probe.close()
    out, _ = proc.communicate(timeout=300)
    return {"bag": tmp / "bag", "rc": proc.returncode, "out": out, "rejected": rejected,
            "accepted": accepted, "t_before": t_before, "t_after": t_after, "logs": tmp / "bag.logs"}


def _read(bag: Path, topic: str) -> dict:
    from shear_cell.recording.reader import BagReader
    with BagReader(bag) as r:
        return r.read_all(topic)


def _scene(bag: Path):
    from shear_cell.recording.reader import BagReader
    with BagReader(bag) as r:
        return r.scene, r.seed


def test_bringup_finishes_cleanly_and_finalizes_the_bag(live_run):
    assert live_run["rc"] == 0, live_run["out"]
    assert f"bag: {live_run['bag']}" in live_run["out"]
    assert (live_run["bag"] / "metadata.yaml").is_file()
    scene, seed = _scene(live_run["bag"])
    assert seed == SEED and scene.drive.omega == 0.05 and scene.friction.tau0 == 0.02
    assert "late commands 0" in live_run["out"]


def test_ground_truth_equals_the_offline_simulator_bit_for_bit(live_run):
    from shear_cell.plate.commands import replay
    from shear_cell.plate.simulator import GroundTruth, Simulator
    bag = live_run["bag"]
    scene, seed = _scene(bag)
    gt, fr, cmd = (_read(bag, t) for t in ("/ground_truth/joint_states", "/ground_truth/friction",
                                           "/motor/command"))
    commands = list(zip(cmd["t_ns"].tolist(), cmd["angular_z"].tolist(), strict=True))
    ref = GroundTruth.concat(replay(Simulator(scene, seed), commands, DURATION))
    assert np.array_equal(gt["t_ns"], np.round(ref.t * 1e9).astype(np.int64))
    pos, vel, eff = gt["position"], gt["velocity"], gt["effort"]
    for got, want in ((pos[:, 0], ref.theta_d), (pos[:, 1], ref.stretch), (pos[:, 2], ref.phi),
                      (vel[:, 0], ref.omega_d), (vel[:, 2], ref.v), (eff[:, 2], ref.tau),
                      (fr["effort"][:, 0], ref.tau_d), (fr["effort"][:, 1], ref.tau_s)):
        assert np.array_equal(got, want)
    # before the live change the node followed the scene: the plain offline run agrees too
    first_change = min(s for s, w in commands if w != 0.05) / 1e9
    plain = Simulator(scene, seed).run(DURATION)
    k = np.searchsorted(plain.t, first_change, side="right")
    assert k > 2000 and np.array_equal(pos[:k, 2], plain.phi[:k])


def test_live_motor_speed_change_is_validated_applied_and_recorded(live_run):
    assert not live_run["rejected"].successful
    assert "speed" in live_run["rejected"].reason and "-0.1" in live_run["rejected"].reason
    assert live_run["accepted"].successful
    bag = live_run["bag"]
    cmd = _read(bag, "/motor/command")
    changed = cmd["t"][cmd["angular_z"] == NEW_SPEED]
    assert changed.size >= 1
    t_apply = changed.min()
    # applied command_latency (1 s, config/motor.yaml) after the change, on the 1 ms grid;
    # the clocks of motor, plate_sim and the probe differ by at most plate_sim's max_lead (0.8 s)
    assert live_run["t_before"] - 0.8 <= t_apply - 1.0 <= live_run["t_after"] + 0.8
    assert np.isclose(t_apply * 1000, round(t_apply * 1000))
    gt = _read(bag, "/ground_truth/joint_states")
    omega = gt["velocity"][:, 0]
    # a step of the zero-order hold: old speed before the stamp, new after it (the sample at
    # the stamp itself may show either, the stamp being rounded to ns)
    assert np.all(omega[gt["t"] < t_apply - 1e-6] == 0.05)
    assert np.all(omega[gt["t"] > t_apply + 1e-6] == NEW_SPEED)


def _contiguous(t_ns: np.ndarray, period_ns: int) -> bool:
    return bool(np.all(np.diff(t_ns) == period_ns))


@pytest.mark.parametrize("run", ["live_run", "fixed_run"])
def test_zero_message_loss(run, request):
    res = request.getfixturevalue(run)
    assert res["rc"] == 0, res["out"]
    bag = res["bag"]
    n = round(DURATION * 1000) + 1
    gt = _read(bag, "/ground_truth/joint_states")
    fr = _read(bag, "/ground_truth/friction")
    enc = _read(bag, "/encoder/joint_states")
    est = _read(bag, "/torque/estimate")
    vel = _read(bag, "/torque/plate_velocity")
    assert gt["t_ns"].size == fr["t_ns"].size == enc["t_ns"].size == n
    assert gt["t_ns"][0] == 0 and _contiguous(gt["t_ns"], 1_000_000) and _contiguous(enc["t_ns"], 1_000_000)
    assert np.array_equal(fr["t_ns"], gt["t_ns"])
    # one estimate per encoder sample: the last window//2 come from the estimator's flush when
    # bringup stops it (before the recorder)
    assert np.array_equal(est["t_ns"], enc["t_ns"]) and np.array_equal(vel["t_ns"], est["t_ns"])
    grid = _read(bag, "/torque/angle_grid")
    k = np.round(grid["force_x"] / 1e-3)
    assert grid["force_x"].size > 100 and np.all(np.diff(k) == 1)


def test_encoder_output_is_quantized(live_run):
    bag = live_run["bag"]
    scene, _ = _scene(bag)
    q = scene.encoder.resolution
    enc = _read(bag, "/encoder/joint_states")
    gt = _read(bag, "/ground_truth/joint_states")
    pos = enc["position"]
    steps = pos / q
    assert np.all(np.abs(steps - np.round(steps)) < 1e-6)
    # same 1 kHz grid: each sample counts the whole ticks of the true angle (floor)
    true = gt["position"][:, [0, 2]]
    assert np.all((true - pos >= 0) & (true - pos < q))
    assert np.unique(pos[:, 1]).size > 50  # the plate moved over many steps


def _peano(c: np.ndarray) -> np.ndarray:
    """K with sum_j c_j f_j = sum_m K_m (f_{m+1} - 2 f_m + f_{m-1}) for filters that
    annihilate constants and lines (j, m = -h..h)."""
    h = c.size // 2
    j = np.arange(-h, h + 1)
    return np.array([np.sum((j[j > m] - m) * c[j > m]) for m in range(-h + 1, h)])


def test_torque_estimate_matches_the_true_torque(live_run):
    """Error bound of tau = kappa (theta_D - phi) - I phi'' (Savitzky-Golay, window w = 51,
    order 3, dt = 1 ms) on angles quantized to q, per sample:

    - quantization (linear filters, 0 <= error < q per angle):
      kappa q sum|c0| + I q sum|c2| (c0, c2: smoothing and 2nd-derivative weights);
    - smoothing of the true motion: the 2nd-derivative filter equals a weighted mean of
      second differences with a nonnegative Peano kernel of unit mass (checked below),
      so its error is at most the range of phi'' over the window (large only at
      stick/slip transitions); likewise the smoothed stretch errs by at most
      sum|K0| max|second difference of the stretch|.

    The node's output must also equal the offline estimator on the recorded samples."""
    from scipy.ndimage import maximum_filter1d, minimum_filter1d
    from scipy.signal import savgol_coeffs

    from shear_cell.estimator import estimate_torque
    bag = live_run["bag"]
    scene, _ = _scene(bag)
    enc, est, gt = (_read(bag, t) for t in ("/encoder/joint_states", "/torque/estimate",
                                            "/ground_truth/joint_states"))
    w, kappa, inertia, q, dt = 51, scene.spring.kappa, scene.plate.inertia, scene.encoder.resolution, 1e-3
    off = estimate_torque(enc["t"], enc["position"][:, 0], enc["position"][:, 1], kappa=kappa,
                          inertia=inertia, window=w, polyorder=3, rate=1000.0)
    m = est["t_ns"].size
    np.testing.assert_allclose(est["torque_z"], off.tau[:m], rtol=0, atol=1e-12)

    c0 = savgol_coeffs(w, 3, deriv=0, use="dot")
    c2 = savgol_coeffs(w, 3, deriv=2, delta=dt, use="dot")
    k2 = _peano(c2) * dt ** 2
    assert k2.min() >= -1e-12 and np.isclose(k2.sum(), 1.0)
    k0 = _peano(c0 - (np.arange(w) == w // 2))
    tau_true = gt["effort"][:m, 2]
    stretch = gt["position"][:m, 1]
    acc = (kappa * stretch - tau_true) / inertia                  # true phi'' (model)
    d2s = np.abs(np.diff(stretch, 2, prepend=stretch[0], append=stretch[-1]))
    bound = (kappa * q * np.abs(c0).sum() + inertia * q * np.abs(c2).sum()
             + inertia * (maximum_filter1d(acc, w) - minimum_filter1d(acc, w))
             + kappa * np.abs(k0).sum() * maximum_filter1d(d2s, w))
    err = np.abs(est["torque_z"] - tau_true)
    h = w // 2
    inner = slice(h, m - h)   # the first samples are edge fits (offline too)
    assert np.all(err[inner] <= bound[inner]), float(np.max(err[inner] / bound[inner]))
    assert np.sqrt(np.mean(err ** 2)) < 0.25 * np.std(tau_true)  # small against the signal


def test_statistics_pdfs_integrate_to_one_and_events_equal_offline(live_run):
    from shear_cell.statistics import detect_slip_events
    from shear_cell.statistics.threshold import velocity_noise_floor
    bag = live_run["bag"]
    pdfs = _read(bag, "/statistics/torque_pdf")
    assert len(pdfs["data"]) >= int(DURATION) - 1
    for data in pdfs["data"]:
        n = (len(data) - 6) // 2
        edges, dens, summary = data[: n + 1], data[n + 1: 2 * n + 1], data[2 * n + 1:]
        assert summary.size == 5 and summary[0] > 0
        assert np.isclose(np.sum(dens * np.diff(edges)), 1.0, rtol=0, atol=1e-12)
    est, vel = _read(bag, "/torque/estimate"), _read(bag, "/torque/plate_velocity")
    # the node's default threshold: the encoder's noise floor (3e-5 rad, 1 kHz, window 51, order 3)
    scene, _ = _scene(bag)
    floor = velocity_noise_floor(scene.encoder.resolution, scene.encoder.rate, 51, 3)
    ref = detect_slip_events(est["t"], vel["angular_x"], vel["angular_z"], est["torque_z"],
                             velocity_threshold=floor)
    got = np.array(_read(bag, "/statistics/slip_event")["data"]).reshape(-1, 5)
    assert len(ref) >= 2
    np.testing.assert_allclose(got, ref.as_rows(), rtol=0, atol=1e-12)
    for data in _read(bag, "/statistics/duration_pdf")["data"]:
        n = (len(data) - 1) // 2
        assert np.isclose(np.sum(data[n + 1:] * np.diff(data[: n + 1])), 1.0, atol=1e-12)


def test_every_node_reported_diagnostics_without_drops(live_run):
    from rosbags.rosbag2 import Reader

    from shear_cell.recording.messages import deserialize
    seen = {}
    with Reader(live_run["bag"]) as raw:
        for conn, _, data in raw.messages():
            if conn.topic == "/diagnostics":
                for st in deserialize(data, conn.msgtype).status:
                    seen[st.hardware_id] = {kv.key: kv.value for kv in st.values}
    assert set(seen) == {"motor", "plate_sim", "encoder", "torque_estimator", "statistics", "recorder"}
    for name, values in seen.items():
        assert values["drops"] == "0" and values["errors"] == "0", (name, values)


@pytest.fixture(scope="module")
def fixed_run(fixed_started):
    """The highest fixed real-time factor claimed (bench/bench_graph.py measures what it
    achieves; here only the zero loss is asserted, speed is no test's business)."""
    tmp, proc = fixed_started
    out, _ = proc.communicate(timeout=300)
    print(out)
    return {"bag": tmp / "bag", "rc": proc.returncode, "out": out}
