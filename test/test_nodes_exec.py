"""Each node executable: installed where ``ros2 run`` looks, ``-h`` works before rclpy,
bad parameters are refused with a reason, and it starts and stops cleanly on SIGINT/SIGTERM.

Real processes on a private ROS domain (localhost discovery). The executables are the
colcon install tree's (install/shear_cell/lib/shear_cell/, built by scripts/bootstrap.sh);
the checkout is put first on PYTHONPATH so they run this tree's code.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXE_DIR = ROOT / "install" / "shear_cell" / "lib" / "shear_cell"
NODES = ("motor", "plate_sim", "encoder", "torque_estimator", "statistics", "recorder")


def node_env(tmp_path: Path, domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_LOG_DIR=str(tmp_path / "ros_log"), PYTHONUNBUFFERED="1",
               PYTHONPATH=os.pathsep.join([str(ROOT)] + [p for p in [env.get("PYTHONPATH")] if p]))
    return env


def command(name: str) -> list[str]:
    exe = EXE_DIR / name
    return [str(exe)] if exe.is_file() else [sys.executable, "-m", f"shear_cell.nodes.{name}"]


@pytest.mark.parametrize("name", NODES)
def test_executable_is_installed_for_ros2_run(name):
    if not (ROOT / "install").is_dir():
        pytest.skip("no colcon install tree (run scripts/bootstrap.sh)")
    exe = EXE_DIR / name
    assert exe.is_file() and os.access(exe, os.X_OK), exe


def test_help_lists_topics_and_parameters_without_ros(tmp_path):
    env = node_env(tmp_path, 0)
    procs = {n: subprocess.run(command(n) + ["-h"], env=env, capture_output=True, text=True, timeout=120)
             for n in NODES}
    for name, res in procs.items():
        assert res.returncode == 0, (name, res.stderr)
        assert f"ros2 run shear_cell {name}" in res.stdout
        assert "/diagnostics" in res.stdout and "parameters:" in res.stdout
    assert "speed = 0.005 [0.0, 60.0]" in procs["motor"].stdout
    assert "real_time_factor" in procs["plate_sim"].stdout


def test_bad_parameters_are_refused_with_a_reason(tmp_path):
    env = node_env(tmp_path, 50 + os.getpid() % 10)
    cases = {("motor", "speed:=-1.0"): "speed", ("torque_estimator", "window:=50"): "window=50",
             ("plate_sim", "scene:=no_such_scene"): "no_such_scene",
             ("recorder", "storage:=zip"): "storage"}
    procs = {k: subprocess.Popen(command(k[0]) + ["--ros-args", "-p", k[1]], env=env, text=True,
                                 stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
             for k in cases}
    for key, proc in procs.items():
        out, _ = proc.communicate(timeout=120)
        assert proc.returncode == 2, (key, out)
        assert cases[key] in out, (key, out)


def test_each_node_starts_and_stops_cleanly(tmp_path):
    """Alone in its graph (graph_nodes = [itself]) every node becomes ready; SIGINT
    (SIGTERM for the recorder) stops it with exit code 0; the recorder leaves a bag."""
    env = node_env(tmp_path, 60 + os.getpid() % 10)
    bag = tmp_path / "bag"
    procs = {}
    for name in NODES:
        args = ["--ros-args", "-p", f"graph_nodes:=['{name}']"]
        if name != "plate_sim":
            args += ["-p", "use_sim_time:=true"]
        if name == "recorder":
            args += ["-p", f"path:={bag}"]
        log = open(tmp_path / f"{name}.log", "w")
        procs[name] = (subprocess.Popen(command(name) + args, env=env, stdout=log,
                                        stderr=subprocess.STDOUT), log)
    deadline = time.monotonic() + 120
    pending = set(NODES)
    while pending and time.monotonic() < deadline:
        for name in list(pending):
            if "ready: all endpoints matched" in (tmp_path / f"{name}.log").read_text():
                pending.discard(name)
            assert procs[name][0].poll() is None, (tmp_path / f"{name}.log").read_text()
        time.sleep(0.2)
    assert not pending, {n: (tmp_path / f"{n}.log").read_text() for n in pending}
    time.sleep(1.0)
    for name, (proc, _) in procs.items():
        proc.send_signal(signal.SIGTERM if name == "recorder" else signal.SIGINT)
    for name, (proc, log) in procs.items():
        try:
            code = proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            code = proc.wait()
        log.close()
        assert code == 0, (name, (tmp_path / f"{name}.log").read_text())
    assert (bag / "metadata.yaml").is_file()
    assert "finalized" in (tmp_path / "recorder.log").read_text()
    sim_log = (tmp_path / "plate_sim.log").read_text()
    assert "simulation started" in sim_log and "of simulated time" in sim_log
