"""The analysis nodes on a real encoder: a driver written here, as another lab's would be.

The test publishes ``encoder/joint_states`` as a foreign driver does: joints named
``plate_joint, aux, motor_joint`` (another order, an extra joint), velocity filled, a
frame id, wall-clock stamps, no /clock and no scene. The angles are a known analytic
motion, quantized to encoder ticks: the motor turns at constant speed, the plate sticks
and slips three times (quintic smooth steps), and while stuck its reading flickers by
one tick now and then (a plate resting on a tick boundary). torque_estimator and
statistics run with configuration from parameters alone.

Expected, independently of the nodes:
- the estimated torque equals the closed form tau = kappa (theta_D - phi) - I phi'' of
  the published motion, within the Savitzky-Golay error bound (quantization plus the
  range of phi'' over a window), and carries the driver's stamps exactly;
- the slip events are the three slips, none smaller than one encoder tick (the default
  threshold is the encoder's noise floor: a one-tick flicker is not a slip);
- messages the nodes cannot use are counted per reason on /diagnostics and logged once.
"""
from __future__ import annotations

import time

import numpy as np
import pytest
from node_procs import Nodes, Probe, private_domain

KAPPA, INERTIA, Q, RATE = 0.36, 0.01, 3e-5, 1000.0
OMEGA = 0.05                      # motor speed (rad/s)
SLIPS = (1.0, 2.5, 4.0)           # slip start times (s after the first sample)
SLIP_TIME, SLIP_SIZE = 0.4, 0.02  # duration (s) and size (rad) of each slip
DURATION = 5.5                    # s of data
FLICKERS = (0.3, 0.7, 1.7, 2.1, 3.2, 3.6, 4.8, 5.2)  # s: one-tick flickers (10 ms) while stuck
W, ORDER = 51, 3
NAMES = ["plate_joint", "aux", "motor_joint"]


def motion(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """theta_D, phi, phi', phi'' (rad, rad/s, rad/s^2) of the analytic motion."""
    phi, v, a = np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)
    for t0 in SLIPS:
        x = np.clip((t - t0) / SLIP_TIME, 0.0, 1.0)
        inside = (t > t0) & (t < t0 + SLIP_TIME)
        phi += SLIP_SIZE * (10 * x**3 - 15 * x**4 + 6 * x**5)
        v += np.where(inside, SLIP_SIZE / SLIP_TIME * (30 * x**2 - 60 * x**3 + 30 * x**4), 0.0)
        a += np.where(inside, SLIP_SIZE / SLIP_TIME**2 * (60 * x - 180 * x**2 + 120 * x**3), 0.0)
    return OMEGA * t, phi, v, a


def readings(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What the encoder reads: ticks (floor), the plate one tick up during each flicker."""
    theta, phi, _, _ = motion(t)
    phi_q = np.floor(phi / Q) * Q
    for tf in FLICKERS:
        phi_q[(t >= tf) & (t < tf + 0.01)] += Q
    return np.floor(theta / Q) * Q, phi_q


@pytest.fixture(scope="module")
def foreign(tmp_path_factory):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    tmp = tmp_path_factory.mktemp("foreign")
    with private_domain() as domain:
        nodes = Nodes(tmp, domain)
        graph = ["-p", "graph_nodes:=[torque_estimator, statistics]"]
        nodes.start("torque_estimator", "torque_estimator", ["--ros-args", *graph,
                    "-p", "joint_names:=[motor_joint, plate_joint]", "-p", f"kappa:={KAPPA}",
                    "-p", f"inertia:={INERTIA}"])
        nodes.start("statistics", "statistics", ["--ros-args", *graph, "-p", f"encoder_resolution:={Q}"])
        probe = Probe(domain, "foreign_driver")
        deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        got = {"tau": [], "events": [], "diag": {}}
        node = probe.node
        node.create_subscription(WrenchStamped, "torque/estimate", lambda m: got["tau"].append(
            (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, m.wrench.torque.z)), deep)
        node.create_subscription(Float64MultiArray, "statistics/slip_event",
                                 lambda m: got["events"].append(list(m.data)), deep)

        def on_diag(msg):
            for st in msg.status:
                got["diag"][st.name] = {kv.key: kv.value for kv in st.values}

        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, QoSProfile(depth=100))
        pub = node.create_publisher(JointState, "encoder/joint_states", deep)
        try:
            for label in ("torque_estimator", "statistics"):
                assert nodes.wait_log(label, "ready: all endpoints matched", 120, probe.spin), nodes.log(label)
            assert probe.spin_until(lambda: pub.get_subscription_count() >= 1
                                    and node.count_publishers("torque/estimate") >= 1
                                    and node.count_publishers("statistics/slip_event") >= 1, 60)
            probe.spin_until(lambda: False, 1.0)   # discovery is not symmetric: let both ends match
            t0_ns = time.time_ns() // 1_000_000 * 1_000_000   # wall-clock stamps, 1 ms apart
            n = round(DURATION * RATE)
            t = np.arange(n) / RATE
            theta_q, phi_q = readings(t)
            _, _, v, _ = motion(t)
            bad = {k: [] for k in ("missing", "nan")}
            for k in range(n):
                msg = JointState(name=NAMES, position=[float(phi_q[k]), 1.0, float(theta_q[k])],
                                 velocity=[float(v[k]), 0.0, OMEGA])
                msg.header.frame_id = "encoder_link"
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t0_ns + k * 1_000_000, 1_000_000_000)
                pub.publish(msg)
                if k in (2000, 2001, 2002):     # a message without the motor joint, three times
                    bad["missing"].append(JointState(name=["plate_joint"], position=[0.0], header=msg.header))
                    pub.publish(bad["missing"][-1])
                if k % 100 == 99:
                    probe.spin(0.02)            # about 4x real time, but a driver with no flow control
                    # must stay inside the reader queue (depth 1000) also on a loaded machine: let the
                    # estimator catch up when it is more than half a queue behind
                    probe.spin_until(lambda k=k: len(got["tau"]) >= k - W // 2 - 500, 30)
            assert probe.spin_until(lambda: len(got["tau"]) >= n - W // 2, 60), len(got["tau"])
            probe.spin_until(lambda: False, 1.5)              # a /diagnostics after the last message
            assert nodes.stop("torque_estimator") == 0       # publishes the last window // 2
            probe.spin_until(lambda: len(got["tau"]) >= n, 10)
            probe.spin_until(lambda: False, 1.0)
            assert nodes.stop("statistics") == 0
        finally:
            probe.close()
            nodes.stop_all()
        return {"t0_ns": t0_ns, "n": n, "got": got, "logs": {k: nodes.log(k) for k in nodes.procs}}


def _peano(c: np.ndarray) -> np.ndarray:
    """K with sum_j c_j f_j = sum_m K_m (f_{m+1} - 2 f_m + f_{m-1}) for filters that
    annihilate constants and lines (j, m = -h..h)."""
    h = c.size // 2
    j = np.arange(-h, h + 1)
    return np.array([np.sum((j[j > m] - m) * c[j > m]) for m in range(-h + 1, h)])


def test_torque_matches_the_closed_form_of_the_published_motion(foreign):
    from scipy.ndimage import maximum_filter1d, minimum_filter1d
    from scipy.signal import savgol_coeffs
    got, n, t0_ns = foreign["got"], foreign["n"], foreign["t0_ns"]
    stamps = np.array([s for s, _ in got["tau"]])
    tau = np.array([x for _, x in got["tau"]])
    # one estimate per good sample, carrying the driver's wall-clock stamps to the ns
    assert np.array_equal(stamps, t0_ns + np.arange(n) * 1_000_000)
    t = np.arange(n) / RATE
    theta, phi, _, acc = motion(t)
    closed = KAPPA * (theta - phi) - INERTIA * acc
    c0 = savgol_coeffs(W, ORDER, deriv=0, use="dot")
    c2 = savgol_coeffs(W, ORDER, deriv=2, delta=1 / RATE, use="dot")
    h = W // 2
    # error bound: quantization (0 <= error < q per angle, plus the one-tick flickers) through
    # the linear filters, and the smoothing of phi'' (at most its range over the window)
    acc_range = maximum_filter1d(acc, W) - minimum_filter1d(acc, W)
    bound = 2 * Q * (KAPPA * np.abs(c0).sum() + INERTIA * np.abs(c2).sum()) + INERTIA * acc_range + 1e-9
    k0 = _peano(c0 - (np.arange(W) == h))   # smoothing of the true stretch: second differences
    d2 = np.abs(np.diff(phi, 2, prepend=phi[0], append=phi[-1]))
    bound += KAPPA * np.abs(k0).sum() * maximum_filter1d(d2, W)
    inner = slice(h, n - h)
    err = np.abs(tau - closed)
    assert np.all(err[inner] <= bound[inner]), float(np.max(err[inner] / bound[inner]))
    assert np.sqrt(np.mean(err[inner] ** 2)) < 0.1 * np.std(closed[inner])


def test_slip_events_are_the_real_slips_none_below_one_tick(foreign):
    events = np.array(foreign["got"]["events"]).reshape(-1, 5)
    assert len(events) == len(SLIPS), events
    t_start = events[:, 0] - foreign["t0_ns"] / 1e9
    np.testing.assert_allclose(t_start, SLIPS, atol=0.1)
    assert np.all(events[:, 2] >= Q)                                   # no event under one tick
    np.testing.assert_allclose(events[:, 2], SLIP_SIZE, rtol=0.1)      # each is one whole slip
    assert np.all(events[:, 1] > 0.5 * SLIP_TIME) and np.all(events[:, 1] < SLIP_TIME + 0.1)
    assert "encoder noise floor: resolution 3e-05 rad, rate 1000.0 Hz (measured)" in foreign["logs"]["statistics"]


def test_unusable_messages_are_counted_and_logged_once(foreign):
    diag = foreign["got"]["diag"]["/torque_estimator"]
    key = "unusable encoder/joint_states: joint(s) ['motor_joint'] not in name ['plate_joint']"
    assert diag[key] == "3" and diag["unusable"] == "3"
    assert int(diag["decoded by template"]) >= foreign["n"] - 1 and diag["decoded in general"] == "1"
    log = foreign["logs"]["torque_estimator"]
    assert log.count("not in name ['plate_joint']") == 1                 # once, not per message
    assert "expected a sensor_msgs/msg/JointState whose name lists ['motor_joint', 'plate_joint']" in log
    assert "rate 1000.0 Hz (measured)" in log
