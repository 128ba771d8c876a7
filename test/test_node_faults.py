"""Nothing recorded is lost in the node graph, whatever ends a process; bad input is refused
before anything starts.

Real processes, real signals, on private ROS domains (issue 10):

- the recorder of a running ``shear-cell bringup`` killed with SIGKILL: bringup notices, stops
  the graph, recovers the bag; the recovered ground truth and encoder samples are those of the
  offline simulation of the same seed, bit for bit, from t = 0 to at least what the recorder had
  written 1 s of wall time before the kill (its progress reports, heard by a probe);
- the disk fills up under the recorder (a file size limit, RLIMIT_FSIZE, with SIGXFSZ ignored:
  EFBIG on a real write): it stops recording, says what it kept on its log and on /diagnostics
  (ERROR), exits with code 4; bringup ends the run at once with that reason; the bag holds what
  fit, readable;
- bringup killed with SIGKILL: every node stops by itself (SIGHUP from the kernel,
  PR_SET_PDEATHSIG armed by each node, all at once), none is left running, the recorder still finalizes the bag,
  and with the nodes stopping in no particular order the last half window of torque estimates
  is in it;
- a terminal's Ctrl-C (SIGINT to bringup's process group), twice, the second while the recorder
  (stopped last) drains: every other node got exactly one SIGINT, the torque estimator delivered
  its last samples, the recorder, interrupted a second time, still finalizes the bag with
  everything, and there is no traceback and no orphan;
- the six nodes as ``ros2 launch`` runs them (children of one process, in its process group)
  and a terminal's Ctrl-C: every node gets one SIGINT, all at once (launch forwards none of its
  own after a terminal's SIGINT); the recorder drains until its producers are gone, so the bag
  is finalized with everything, the torque estimator's last half window included;
- a node stopped with SIGTERM stops as on SIGINT; a second signal hurries, a third interrupts,
  and repeated SIGHUPs of a dying supervisor never hurry (the stop handler, in process);
- a node whose supervising parent vanishes stops; unknown parameters of a node started by hand
  are refused; bringup refuses unknown nodes/parameters, bad values and seeds before it starts
  any process.

Each pair of graph runs shares one fixture and runs side by side (two domains) to save wall time.
"""
from __future__ import annotations

import os
import re
import resource
import signal
import subprocess
import sys
import time
from contextlib import ExitStack
from pathlib import Path

import numpy as np
import pytest
from node_procs import Probe, alive, bringup_env, children, command, free_domain, node_env, private_domain

SCENE_ARGS = ["--scene", "paper", "--set", "drive.omega=0.05", "--set", "friction.tau0=0.02",
              "--set", "friction.gamma=0.05", "--set", "landscape.D=1e-4"]
SEED = 5
STOPPED_RUN = 600.0
"""--duration (s) of the runs a signal stops at ~3 s of simulated time: far more than they get, so
none ends by itself while the others of its fixture are still starting on a loaded machine."""
FSIZE_LIMIT = 1_500_000
"""File size limit (bytes) of the disk-full run: ~8 s of the default recording at 1 kHz."""
PACED = ("/ground_truth/joint_states", "/ground_truth/friction", "/encoder/joint_states", "/torque/estimate",
         "/torque/plate_velocity")


def _bringup(tmp: Path, name: str, domain: int, *extra: str, **popen) -> subprocess.Popen[str]:
    cmd = [sys.executable, "-m", "shear_cell", "bringup", *SCENE_ARGS, "--seed", str(SEED),
           "--domain-id", str(domain), "--bag", str(tmp / name), *extra]
    return subprocess.Popen(cmd, env=bringup_env(tmp), cwd=tmp, text=True, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, **popen)


def _limit_file_size() -> None:
    resource.setrlimit(resource.RLIMIT_FSIZE, (FSIZE_LIMIT, FSIZE_LIMIT))
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)   # EFBIG instead of death (inherited across exec)


class GraphProbe(Probe):
    """Probe of one bringup's domain: its /clock, the recorder's progress, /diagnostics errors."""

    def __init__(self, domain: int) -> None:
        super().__init__(domain, "fault_probe")
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import Header

        from shear_cell.nodes.io import qos_profile
        from shear_cell.recording import topics
        self.t = -1.0
        self.recorder: list[tuple[float, int]] = []   # (wall time, progress ns) of the recorder
        self.errors: list[tuple[str, str]] = []       # (node, message) of ERROR statuses

        def on_clock(msg):
            self.t = msg.clock.sec + 1e-9 * msg.clock.nanosec

        def on_progress(msg):
            if msg.frame_id == "/recorder":
                self.recorder.append((time.monotonic(), msg.stamp.sec * 1_000_000_000 + msg.stamp.nanosec))

        def on_diag(msg):
            self.errors += [(st.name, st.message) for st in msg.status if st.level == DiagnosticStatus.ERROR]

        self.node.create_subscription(Clock, "/clock", on_clock,
                                      QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        self.node.create_subscription(Header, "/shear_cell/progress", on_progress,
                                      qos_profile(topics.topic("shear_cell/progress").subscriber_qos[0]))
        self.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, QoSProfile(depth=100))

    def recorder_progress_before(self, wall: float) -> int:
        """The recorder's latest progress (ns) reported at or before ``wall``."""
        before = [ns for at, ns in self.recorder if at <= wall]
        return max(before) if before else -1


def _spin_all(probes, until, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for probe in probes:
            probe.spin(0.02)
        if until():
            return True
    return False


def _read(bag: Path, topic: str) -> dict:
    from shear_cell.recording.reader import BagReader
    with BagReader(bag) as r:
        return r.read_all(topic)


def _offline(bag: Path, n_gt: int, n_enc: int):
    """Ground truth and encoder samples of the offline simulation of the bag's scene and seed."""
    from shear_cell.offline import simulate_encoder
    from shear_cell.recording.reader import BagReader
    with BagReader(bag) as r:
        scene, seed = r.scene, r.seed
    assert seed == SEED
    rate = scene.output.rate
    chunks = list(simulate_encoder(scene, seed, max(n_gt, n_enc) / rate + 0.1))
    gt_phi = np.concatenate([c[0].phi for c in chunks])[:n_gt]
    enc = [np.concatenate([getattr(c[1], f) for c in chunks])[:n_enc] for f in ("t", "theta_d", "phi")]
    return gt_phi, enc


def _assert_prefix_of_the_offline_run(bag: Path) -> dict:
    """Ground truth from t = 0 on the contiguous 1 ms grid and encoder samples, both equal to the
    offline simulation bit for bit; returns the last stamp (ns) per paced topic."""
    gt, enc = _read(bag, "/ground_truth/joint_states"), _read(bag, "/encoder/joint_states")
    assert gt["t_ns"].size > 1000 and enc["t_ns"].size > 1000
    assert gt["t_ns"][0] == 0 and np.all(np.diff(gt["t_ns"]) == 1_000_000)
    gt_phi, (t, theta_d, phi) = _offline(bag, gt["t_ns"].size, enc["t_ns"].size)
    assert np.array_equal(gt["position"][:, 2], gt_phi)
    assert np.array_equal(enc["t_ns"], np.round(t * 1e9).astype(np.int64))
    assert np.array_equal(enc["position"][:, 0], theta_d) and np.array_equal(enc["position"][:, 1], phi)
    return {topic: int(_read(bag, topic)["t_ns"][-1]) for topic in PACED}


def _bag_finished(bag: Path) -> bool:
    from shear_cell.recording.recover import bag_state
    return bag_state(bag).finished


# --------------------------------------------------------------------------- no graph needed
def test_bringup_refuses_bad_parameters_before_starting_anything(tmp_path, monkeypatch, capsys):
    """Unknown node, unknown parameter (named, with the known names and the closest one), a value
    of the wrong type or refused by the node's own check, a bad seed: exit code 2, and not one
    process started, no bag, no log directory."""
    from shear_cell.cli.main import main

    def no_process(*args, **kwargs):
        raise AssertionError(f"a process was started: {args}")

    monkeypatch.setattr(subprocess, "Popen", no_process)
    bag = tmp_path / "bag"
    base = ["bringup", "--duration", "1", "--bag", str(bag), "--domain-id", "231"]
    cases = {("--param", "torque_estimator:windw=31"): ["torque_estimator:windw=31", "did you mean 'window'",
                                                        "polyorder", "use_sim_time"],
             ("--param", "estimator:window=31"): ["estimator:window=31", "torque_estimator"],
             ("--param", "motor:speed=fast"): ["motor:speed='fast'", "a float"],
             ("--param", "motor:speed=-1"): ["motor:speed=-1 ", "0.0 <= speed <= 60.0"],
             ("--param", "torque_estimator:window=50"): ["torque_estimator:window=50", "an odd number"],
             ("--param", "recorder:compression=lz4", "--storage", "sqlite3"): ["recorder:compression='lz4'"],
             ("--seed", "-1"): ["--seed=-1", "2**63 - 1"]}
    for extra, parts in cases.items():
        assert main([*base, *extra]) == 2, extra
        err = capsys.readouterr().err
        assert all(part in err for part in parts), (extra, err)
        assert "Traceback" not in err
    assert not bag.exists() and not (tmp_path / "bag.logs").exists()


def test_node_started_by_hand_refuses_an_unknown_parameter(tmp_path):
    """rclpy ignores ``-p windw:=31``; the node refuses it (exit code 2, the name and the known
    parameters). A parameter file may serve several nodes (``/**``): there an unknown name is
    only a warning, and the node runs."""
    shared = tmp_path / "shared.yaml"
    shared.write_text("/**:\n  ros__parameters:\n    kappa: 0.36\n    encoder_resolution: 3.0e-5\n")
    with private_domain() as domain:
        env = node_env(tmp_path, domain)
        bad = subprocess.Popen([*command("torque_estimator"), "--ros-args", "-p", "windw:=31"], env=env,
                               text=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        ok = subprocess.Popen([*command("torque_estimator"), "--ros-args", "--params-file", str(shared)],
                              env=env, text=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        out, _ = bad.communicate(timeout=120)
        assert bad.returncode == 2, out
        want = ("torque_estimator: error: windw=31 is not allowed: expected a parameter of torque_estimator "
                "(did you mean 'window'?)")
        assert want in out and "kappa" in out
        lines: list[str] = []
        end = time.monotonic() + 120
        while time.monotonic() < end and not any("does not have (ignored)" in line for line in lines):
            lines.append(ok.stdout.readline())
        ok.send_signal(signal.SIGTERM)   # as `kill`, systemd or docker stop it: a clean stop too
        rest, _ = ok.communicate(timeout=60)
    log = "".join(lines) + rest
    assert ok.returncode == 0, log
    assert re.search(r"^torque_estimator: stopped by SIGTERM$", log, re.MULTILINE), log
    assert "parameter file(s) set ['encoder_resolution'], which torque_estimator does not have (ignored)" in log


def test_stop_handler_counts_signals_and_never_hurries_on_hangups():
    """The node processes' one signal handler (shear_cell.nodes.stopping.StopRequest), with real
    signals to this process: SIGTERM is a first stop like SIGINT; SIGHUPs (the kernel sends one per
    exiting thread of a dying supervisor) only ask for that same stop, however many; a second
    SIGINT/SIGTERM hurries; a third interrupts, unless the node is already shutting down."""
    from shear_cell.nodes.stopping import StopRequest

    def deliver(sig: int) -> None:
        os.kill(os.getpid(), sig)
        time.sleep(0.01)   # the Python-level handler runs at the next bytecode boundary

    before = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    stop = StopRequest(hangup="the parent process 7 is gone")
    try:
        assert stop.signum is None and not stop.hurry
        deliver(signal.SIGTERM)
        assert (stop.signum, stop.reason, stop.hurry) == (signal.SIGTERM, "SIGTERM", False)
        for _ in range(3):
            deliver(signal.SIGHUP)
        assert (stop.count, stop.hurry, stop.reason) == (1, False, "SIGTERM")
        deliver(signal.SIGINT)
        assert stop.hurry and stop.reason == "SIGTERM, then SIGINT (hurrying)"
        with pytest.raises(KeyboardInterrupt):
            deliver(signal.SIGINT)
        stop.shutting_down = True
        deliver(signal.SIGTERM)   # only counted now
        assert stop.count == 4
    finally:
        stop.restore()
    hup = StopRequest(hangup="the parent process 7 is gone")
    try:
        for _ in range(4):
            deliver(signal.SIGHUP)
        assert (hup.signum, hup.count, hup.hurry) == (signal.SIGHUP, 1, False)
        assert hup.reason == "the parent process 7 is gone"
    finally:
        hup.restore()
    assert {sig: signal.getsignal(sig) for sig in before} == before


def test_a_node_whose_supervising_parent_vanishes_stops(tmp_path):
    """A node started by a supervisor (bringup, launch) with $SHEAR_CELL_PARENT_PID: the
    supervisor is killed with SIGKILL: the node stops cleanly on its own (the kernel's SIGHUP,
    PR_SET_PDEATHSIG armed by the node itself). A node whose named supervisor is not its parent
    any more when it looks (re-parented before it armed that) stops too, by its own check."""
    from shear_cell.nodes.stopping import PARENT_ENV
    log = tmp_path / "motor.log"
    parent_code = (
        "import os, subprocess, sys, time\n"
        f"env = dict(os.environ, {PARENT_ENV}=str(os.getpid()))\n"
        f"p = subprocess.Popen({command('motor')!r}, env=env, stdout=open({str(log)!r}, 'wb'),"
        " stderr=subprocess.STDOUT)\n"
        "print(p.pid, flush=True)\n"
        "time.sleep(600)\n")
    with private_domain() as domain:
        env = node_env(tmp_path, domain)
        orphan = subprocess.Popen(command("motor"), env={**env, PARENT_ENV: "1"}, text=True,
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        parent = subprocess.Popen([sys.executable, "-c", parent_code], env=env, text=True, stdout=subprocess.PIPE)
        child = int(parent.stdout.readline())
        end = time.monotonic() + 120
        while time.monotonic() < end and "waiting for" not in log.read_text(errors="replace"):
            time.sleep(0.1)
        assert alive(child), log.read_text()
        parent.kill()
        parent.wait()
        end = time.monotonic() + 20
        while time.monotonic() < end and alive(child):
            time.sleep(0.1)
        text = log.read_text(errors="replace")
        if alive(child):
            os.kill(child, signal.SIGKILL)
        out, _ = orphan.communicate(timeout=120)
    assert not alive(child), text
    assert re.search(r"motor: stopped by the parent process \d+ is gone \(SIGHUP from the kernel\)$", text,
                     re.MULTILINE), text
    assert orphan.returncode == 0, out
    assert "stopping (the parent process 1 is gone)" in out, out


# --------------------------------------------------------------------------- the recorder's faults
@pytest.fixture(scope="module")
def recorder_faults(tmp_path_factory):
    """Side by side: (a) a real-time run whose recorder is killed with SIGKILL at 3 s of simulated
    time, (b) a run as fast as the graph keeps up under a file size limit."""
    tmp = tmp_path_factory.mktemp("recorder_faults")
    dom_a, dom_b = free_domain(150, 169), free_domain(170, 189)
    probe_a, probe_b = GraphProbe(dom_a), GraphProbe(dom_b)
    try:
        full = _bringup(tmp, "full", dom_b, "--duration", "60", "--real-time-factor", "0",
                        preexec_fn=_limit_file_size)
        killed = _bringup(tmp, "killed", dom_a, "--duration", "30", "--real-time-factor", "1")
        assert _spin_all([probe_a, probe_b], lambda: probe_a.t >= 3.0 or killed.poll() is not None, 180), \
            "run (a) never reached 3 s"
        recorder = children(killed.pid)["recorder"]
        os.kill(recorder, signal.SIGKILL)
        kill_wall = time.monotonic()
        _spin_all([probe_a, probe_b], lambda: killed.poll() is not None and full.poll() is not None, 240)
        out_a, _ = killed.communicate(timeout=60)
        out_b, _ = full.communicate(timeout=60)
    finally:
        probe_a.close()
        probe_b.close()
    return {"a": {"bag": tmp / "killed", "rc": killed.returncode, "out": out_a, "kill_wall": kill_wall,
                  "written_1s_before": probe_a.recorder_progress_before(kill_wall - 1.0)},
            "b": {"bag": tmp / "full", "rc": full.returncode, "out": out_b, "errors": probe_b.errors,
                  "logs": tmp / "full.logs"}}


def test_sigkill_of_the_recorder_keeps_the_bag_up_to_a_second_before(recorder_faults):
    res = recorder_faults["a"]
    out = res["out"]
    assert res["rc"] == 1, out
    assert "bringup: recorder exited early" in out
    assert "the recorder was killed by SIGKILL; recovered the bag" in out, out
    assert _bag_finished(res["bag"])
    last = _assert_prefix_of_the_offline_run(res["bag"])
    # everything the recorder had written 1 s of wall time before its death survived
    assert res["written_1s_before"] > 0
    for topic, t_ns in last.items():
        assert t_ns >= res["written_1s_before"], (topic, t_ns, res["written_1s_before"])


def test_a_full_disk_stops_the_recording_cleanly_and_bringup_says_why(recorder_faults):
    res = recorder_faults["b"]
    out = res["out"]
    assert res["rc"] == 1, out
    assert "timeout" not in out and "Traceback" not in out
    m = re.search(r"bringup: recorder exited early .*recording stopped: (.*); stopping the graph", out)
    assert m, out
    assert "File too large [EFBIG]" in m.group(1) and "messages (log time up to" in m.group(1), m.group(1)
    assert "bringup: recorder exit code 4 (it could not write the bag)" in out
    assert any(name == "/recorder" and "recording stopped" in msg and "EFBIG" in msg
               for name, msg in res["errors"]), res["errors"]
    assert "[ERROR]" in (res["logs"] / "recorder.log").read_text()
    # the bag holds what fit: finished by the writer, readable, within the limit, a prefix of the run
    assert _bag_finished(res["bag"])
    assert all(f.stat().st_size <= FSIZE_LIMIT for f in res["bag"].iterdir())
    _assert_prefix_of_the_offline_run(res["bag"])


# --------------------------------------------------------------------------- bringup's end
def _launch_like(tmp: Path, name: str, domain: int) -> dict[str, subprocess.Popen[bytes]]:
    """The nodes of bringup's plan for the same arguments, started as ``ros2 launch`` starts them:
    the same command lines, children of this process with its pid in $SHEAR_CELL_PARENT_PID (the
    launch file's additional_env), all in one process group (launch's, the terminal's)."""
    from shear_cell.cli import bringup
    from shear_cell.graph import Experiment, plan
    from shear_cell.nodes.stopping import PARENT_ENV
    from shear_cell.nodes.tables import check_launches
    from shear_cell.share import share_path
    exp = Experiment(scene="paper", overrides=tuple(SCENE_ARGS[3::2]), seed=SEED, duration=STOPPED_RUN,
                     real_time_factor=1.0, bag=str(tmp / name))
    logs = tmp / f"{name}.logs"
    logs.mkdir()
    env = {**node_env(logs, domain), PARENT_ENV: str(os.getpid())}
    procs: dict[str, subprocess.Popen[bytes]] = {}
    group = 0
    for launch in check_launches(plan(exp), share_path("config")):
        with open(logs / f"{launch.name}.log", "wb") as log:
            procs[launch.name] = subprocess.Popen(bringup.command(launch), env=env, stdout=log,
                                                  stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                                  process_group=group)
        group = group or procs[launch.name].pid
    return procs


@pytest.fixture(scope="module")
def bringup_ends(tmp_path_factory):
    """Side by side, real time: (c) bringup killed with SIGKILL at 3 s, (d) two Ctrl-C of a
    terminal (SIGINT to bringup's process group), the second once the recorder is stopping,
    (e) the nodes as ``ros2 launch`` runs them, one Ctrl-C of the terminal at 3 s."""
    tmp = tmp_path_factory.mktemp("bringup_ends")
    dom_c, dom_d = free_domain(190, 209), free_domain(210, 229)
    held = ExitStack()
    dom_e = held.enter_context(private_domain(101, 149))
    probe_c, probe_d, probe_e = GraphProbe(dom_c), GraphProbe(dom_d), GraphProbe(dom_e)
    launched: dict[str, subprocess.Popen[bytes]] = {}
    try:
        killed = _bringup(tmp, "killed", dom_c, "--duration", str(STOPPED_RUN), start_new_session=True)
        ctrl_c = _bringup(tmp, "ctrl_c", dom_d, "--duration", str(STOPPED_RUN), start_new_session=True)
        launched = _launch_like(tmp, "launched", dom_e)
        probes = [probe_c, probe_d, probe_e]
        assert _spin_all(probes, lambda: min(p.t for p in probes) >= 3.0, 180), "the runs never reached 3 s"
        os.killpg(next(iter(launched.values())).pid, signal.SIGINT)   # the terminal's Ctrl-C under launch
        nodes_c, nodes_d = children(killed.pid), children(ctrl_c.pid)
        assert len(nodes_c) == len(nodes_d) == 6, (nodes_c, nodes_d)
        os.kill(killed.pid, signal.SIGKILL)
        killed_at = time.monotonic()
        os.killpg(ctrl_c.pid, signal.SIGINT)            # what a terminal's Ctrl-C does
        recorder_log = tmp / "ctrl_c.logs" / "recorder.log"
        _spin_all(probes, lambda: "stopping (SIGINT)" in recorder_log.read_text(), 90)
        os.killpg(ctrl_c.pid, signal.SIGINT)            # the second Ctrl-C, while the recorder drains
        _spin_all(probes, lambda: not any(alive(p) for p in nodes_c.values()), 30)
        orphans = {n: p for n, p in nodes_c.items() if alive(p)}
        gone_after = time.monotonic() - killed_at
        out_d, _ = ctrl_c.communicate(timeout=120)
        killed.wait(timeout=10)
        for pid in orphans.values():
            os.kill(pid, signal.SIGKILL)
        left_d = {n: p for n, p in nodes_d.items() if alive(p)}
        _spin_all(probes, lambda: all(p.poll() is not None for p in launched.values()), 90)
        codes_e = {n: p.poll() for n, p in launched.items()}
    finally:
        for proc in launched.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        probe_c.close()
        probe_d.close()
        probe_e.close()
        held.close()
    return {"c": {"bag": tmp / "killed", "orphans": orphans, "gone_after": gone_after, "logs": tmp / "killed.logs"},
            "d": {"bag": tmp / "ctrl_c", "rc": ctrl_c.returncode, "out": out_d, "left": left_d,
                  "logs": tmp / "ctrl_c.logs"},
            "e": {"bag": tmp / "launched", "codes": codes_e, "logs": tmp / "launched.logs"}}


def _complete_tail(bag: Path) -> None:
    """One estimate per encoder sample (the estimator's last window // 2 delivered at its stop),
    one encoder sample per ground-truth sample."""
    gt, enc, est, vel = (_read(bag, t)["t_ns"] for t in PACED[:1] + PACED[2:])
    assert np.array_equal(enc, gt), (enc.size, gt.size)
    assert np.array_equal(est, enc) and np.array_equal(vel, enc), (est.size, enc.size)


@pytest.mark.slow  # shares a ~60 s fixture of three graph runs
def test_sigkill_of_bringup_leaves_no_node_running_and_a_finished_bag(bringup_ends):
    res = bringup_ends["c"]
    assert not res["orphans"], f"still running {res['gone_after']:.1f} s after bringup's death: {res['orphans']}"
    print(f"every node gone {res['gone_after']:.1f} s after the SIGKILL of bringup")
    for name in ("motor", "plate_sim", "encoder", "torque_estimator", "statistics", "recorder"):
        log = (res["logs"] / f"{name}.log").read_text()
        assert re.search(rf"^{name}: stopped by the parent process \d+ is gone \(SIGHUP from the kernel\)$", log,
                         re.MULTILINE), (name, log[-600:])   # PDEATHSIG: once per node, never a hurry
    assert _bag_finished(res["bag"])
    _assert_prefix_of_the_offline_run(res["bag"])
    _complete_tail(res["bag"])   # all stopped at once, and still nothing lost


@pytest.mark.slow  # shares a ~60 s fixture of three graph runs
def test_ctrl_c_twice_stops_cleanly_one_sigint_per_node(bringup_ends):
    res = bringup_ends["d"]
    out = res["out"]
    assert res["rc"] == 130, out
    assert "Traceback" not in out and "KeyboardInterrupt" not in out
    assert "bringup: SIGINT: stopping the graph" in out and "bringup: SIGINT: hurrying the stop" in out
    assert not res["left"], res["left"]
    logs = {n: (res["logs"] / f"{n}.log").read_text() for n in ("motor", "plate_sim", "encoder",
                                                               "torque_estimator", "statistics", "recorder")}
    for name in ("motor", "plate_sim", "encoder", "torque_estimator", "statistics"):   # one SIGINT each
        assert re.search(rf"^{name}: stopped by SIGINT$", logs[name], re.MULTILINE), (name, logs[name][-500:])
    assert "recorder: stopped by SIGINT, then SIGINT (hurrying)" in logs["recorder"]
    assert "finalized" in logs["recorder"]
    assert _bag_finished(res["bag"])
    _assert_prefix_of_the_offline_run(res["bag"])
    _complete_tail(res["bag"])


@pytest.mark.slow  # shares a ~60 s fixture of three graph runs
def test_ctrl_c_under_launch_stops_every_node_at_once_and_loses_nothing(bringup_ends):
    """ros2 launch's order: one SIGINT to every node at the same moment (not bringup's order, the
    recorder last); every node stops cleanly, none hurried, and the bag holds everything."""
    res = bringup_ends["e"]
    logs = {n: (res["logs"] / f"{n}.log").read_text(errors="replace") for n in res["codes"]}
    assert all(code == 0 for code in res["codes"].values()), (res["codes"], {n: t[-800:] for n, t in logs.items()})
    for name, log in logs.items():
        assert re.search(rf"^{name}: stopped by SIGINT$", log, re.MULTILINE), (name, log[-600:])
    assert "finalized" in logs["recorder"]
    assert _bag_finished(res["bag"])
    last = _assert_prefix_of_the_offline_run(res["bag"])
    assert min(last.values()) >= 3_000_000_000   # stopped at 3 s of simulated time or later
    _complete_tail(res["bag"])
