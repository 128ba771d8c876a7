"""Each node executable: installed where ``ros2 run`` looks, ``-h`` works before rclpy,
bad parameters are refused with a reason (exit code 2), plate_sim started alone runs alone.
(Starting and stopping the six by hand: test_supervision.py.)

Real processes on a private ROS domain (localhost discovery), the executables of the colcon
install tree (node_procs.py).
"""
from __future__ import annotations

import os
import subprocess

import pytest
from node_procs import EXE_DIR, ROOT, command, node_env, private_domain

NODES = ("motor", "plate_sim", "encoder", "torque_estimator", "statistics", "recorder")


@pytest.mark.parametrize("name", NODES)
def test_executable_is_installed_for_ros2_run(name):
    if not (ROOT / "install").is_dir():
        pytest.skip("no colcon install tree (run scripts/bootstrap.sh)")
    exe = EXE_DIR / name
    assert exe.is_file() and os.access(exe, os.X_OK), exe


def test_help_lists_topics_and_parameters_without_ros(tmp_path):
    env = node_env(tmp_path, 0)
    procs = {n: subprocess.run([*command(n), "-h"], env=env, capture_output=True, text=True, timeout=120,
                               check=False) for n in NODES}
    for name, res in procs.items():
        assert res.returncode == 0, (name, res.stderr)
        assert f"ros2 run shear_cell {name}" in res.stdout
        assert "/diagnostics" in res.stdout and "parameters:" in res.stdout
    assert "speed = 0.005 [0.0, 60.0]" in procs["motor"].stdout
    assert "real_time_factor" in procs["plate_sim"].stdout
    assert "encoder/joint_states" in procs["torque_estimator"].stdout


def test_bad_parameters_are_refused_with_a_reason(tmp_path):
    # each refusal names the parameter, the value and what is allowed (rclpy checks the
    # descriptor's range itself; the node's own checks raise ParameterError)
    cases = {("motor", "speed:=-1.0"): ("speed", "-1.0", "60.0"),
             ("torque_estimator", "window:=50"): ("window=50 is not allowed: expected an odd number",),
             ("torque_estimator", "joint_names:=[plate]"): ("joint_names=['plate'] is not allowed", "two"),
             ("plate_sim", "scene:=no_such_scene"): ("no_such_scene",),
             ("recorder", "storage:=zip"): ("storage='zip'", "mcap"),
             ("plate_sim", "on_peer_loss:=panic"): ("on_peer_loss='panic'", "stop")}
    with private_domain() as domain:
        env = node_env(tmp_path, domain)
        procs = {k: subprocess.Popen([*command(k[0]), "--ros-args", "-p", k[1]], env=env, text=True,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
                 for k in cases}
        for key, proc in procs.items():
            out, _ = proc.communicate(timeout=120)
            assert proc.returncode == 2, (key, out)
            assert all(part in out for part in cases[key]), (key, out)


def test_plate_sim_alone_runs_alone_in_real_time(tmp_path):
    """``ros2 run shear_cell plate_sim`` with no peers on the graph: after startup_wait it
    paces itself (real time even when asked for R = 0: nothing to keep up with), reaches
    its duration and exits by itself."""
    with private_domain() as domain:
        res = subprocess.run([*command("plate_sim"), "--ros-args", "-p", "startup_wait:=0.5", "-p",
                              "duration:=1.0", "-p", "real_time_factor:=0.0"],
                             env=node_env(tmp_path, domain), capture_output=True, text=True, timeout=120,
                             check=False)
    out = res.stdout + res.stderr
    assert res.returncode == 0, out
    assert "is on the ROS graph after 0.5 s: running alone at real_time_factor 1.0" in out
    assert "t = 1.000000 s of simulated time" in out
