"""A by-hand graph started with the README's six command lines runs the experiment, and a
node of it killed with SIGKILL is noticed: plate_sim names the lost peer in its log and
on /diagnostics (a STALE or ERROR status for it), ends the run cleanly (exit code 3,
nothing published lost), and the recorder, stopped with Ctrl-C as the README says,
leaves a finalized bag holding the run up to the kill.

The command lines are read from README.md ("Starting the nodes by hand"), with
``ros2 run shear_cell <exe>`` replaced by the executable ``ros2 run`` would exec.
"""
from __future__ import annotations

import re
import shlex
import signal
import time

import numpy as np
import pytest
from node_procs import ROOT, Nodes, Probe, private_domain

KILLED = "torque_estimator"


def readme_commands() -> dict[str, list[str]]:
    """The README's by-hand command lines: node name -> arguments after the executable."""
    text = (ROOT / "README.md").read_text()
    section = text.split("## Starting the nodes by hand", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```\n(.*?)```", section, re.DOTALL)
    assert block, "README: no command block in 'Starting the nodes by hand'"
    out = {}
    for line in block.group(1).strip().splitlines():
        words = shlex.split(line)
        assert words[:3] == ["ros2", "run", "shear_cell"], line
        out[words[3]] = words[4:]
    return out


@pytest.fixture(scope="module")
def killed_run(tmp_path_factory):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    tmp = tmp_path_factory.mktemp("by_hand")
    cmds = readme_commands()
    assert list(cmds) == ["recorder", "statistics", "torque_estimator", "encoder", "motor", "plate_sim"]
    with private_domain() as domain:
        nodes = Nodes(tmp, domain)
        probe = Probe(domain, "supervision_probe")
        clock = [-1.0]
        lost: list[tuple[float, bytes, str]] = []

        def on_diag(msg):
            for st in msg.status:
                if st.name == f"/{KILLED}" and st.level in (DiagnosticStatus.STALE, DiagnosticStatus.ERROR):
                    values = {kv.key: kv.value for kv in st.values}
                    if values.get("reported by") == "/plate_sim":
                        lost.append((time.monotonic(), st.level, st.message))

        probe.node.create_subscription(Clock, "/clock", lambda m: clock.__setitem__(
            0, m.clock.sec + 1e-9 * m.clock.nanosec), QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        probe.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, QoSProfile(depth=100))
        cwd_bag = tmp / "bag_by_hand"
        try:
            for name, args in cmds.items():
                nodes.start(name, name, [a.replace("path:=bag_by_hand", f"path:={cwd_bag}") for a in args])
            assert probe.spin_until(lambda: clock[0] >= 2.0, 180), {n: nodes.log(n) for n in cmds}
            t_kill = clock[0]
            nodes.procs[KILLED][0].send_signal(signal.SIGKILL)
            killed_at = time.monotonic()
            sim = nodes.procs["plate_sim"][0]
            probe.spin_until(lambda: sim.poll() is not None, 60)
            probe.spin_until(lambda: bool(lost), 5)
            codes = {"plate_sim": nodes.stop("plate_sim"), KILLED: nodes.stop(KILLED)}
            for name in ("motor", "encoder", "statistics", "recorder"):  # Ctrl-C, the recorder last
                codes[name] = nodes.stop(name, signal.SIGINT)
        finally:
            probe.close()
            for label, (proc, _) in nodes.procs.items():
                if proc.poll() is None:
                    proc.kill()
                    nodes.stop(label)
    return {"codes": codes, "t_kill": t_kill, "killed_at": killed_at, "lost": lost, "bag": cwd_bag,
            "logs": {n: nodes.log(n) for n in cmds}}


def test_the_readme_lines_ran_the_experiment_and_the_bag_is_finalized(killed_run):
    from shear_cell.recording.reader import BagReader
    codes = killed_run["codes"]
    assert codes[KILLED] == -signal.SIGKILL
    assert all(codes[n] == 0 for n in ("motor", "encoder", "statistics", "recorder")), codes
    assert "simulation started" in killed_run["logs"]["plate_sim"]
    assert (killed_run["bag"] / "metadata.yaml").is_file()
    with BagReader(killed_run["bag"]) as bag:
        gt = bag.read_all("/ground_truth/joint_states")
        enc = bag.read_all("/encoder/joint_states")
        est = bag.read_all("/torque/estimate")
        assert bag.scene is not None and bag.scene.name == "paper"
    # nothing the graph published was lost: contiguous 1 kHz stamps from 0 past the kill
    assert gt["t_ns"][0] == 0 and np.all(np.diff(gt["t_ns"]) == 1_000_000)
    assert gt["t"][-1] >= killed_run["t_kill"]
    assert np.array_equal(enc["t_ns"], gt["t_ns"][:enc["t_ns"].size]) and enc["t"][-1] >= killed_run["t_kill"] - 1
    assert est["t_ns"].size > 1000  # the estimator worked until it was killed


def test_plate_sim_names_the_lost_peer_and_ends_the_run(killed_run):
    log = killed_run["logs"]["plate_sim"]
    assert killed_run["codes"]["plate_sim"] == 3, log
    m = re.search(rf"peer /{KILLED} lost: no progress report for ([0-9.]+) s", log)
    assert m, log
    assert float(m.group(1)) >= 5.0   # peer_timeout (config default) of silence, not less
    assert f"peer(s) ['/{KILLED}'] lost; exiting" in log
    # /diagnostics: a status for the lost peer, STALE (still listed) or ERROR (gone), from plate_sim
    assert killed_run["lost"], "no STALE/ERROR status of the killed node on /diagnostics"
    print(f"lost peer on /diagnostics {killed_run['lost'][0][0] - killed_run['killed_at']:.1f} s after the kill")

