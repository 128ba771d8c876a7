"""Helpers of the node tests: node processes as ``ros2 run`` starts them, a private ROS domain,
a probe node in the test process, and the process table (children, liveness, memory).

``ros2 run shear_cell <exe>`` execs ``<prefix>/lib/shear_cell/<exe>``: the tests run those
executables of the colcon install tree (``python -m shear_cell.nodes.<exe>`` when there is
none), with this checkout first on PYTHONPATH so they run this tree's code.
"""
from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

ROOT = Path(__file__).resolve().parents[1]
EXE_DIR = ROOT / "install" / "shear_cell" / "lib" / "shear_cell"
if str(ROOT / "bench") not in sys.path:   # the benchmarks' /proc helpers, shared with bench_soak
    sys.path.insert(0, str(ROOT / "bench"))

from benchlib import node_pids, rss_mb  # noqa: E402, F401 (rss_mb: re-exported for the tests)


def node_env(tmp: Path, domain: int) -> dict[str, str]:
    """Environment of a node process on ``domain`` (localhost discovery, logs under ``tmp``)."""
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_LOG_DIR=str(tmp / "ros_log"), PYTHONUNBUFFERED="1",
               PYTHONPATH=os.pathsep.join([str(ROOT)] + [p for p in [env.get("PYTHONPATH")] if p]))
    return env


def command(name: str) -> list[str]:
    """What ``ros2 run shear_cell <name>`` runs."""
    exe = EXE_DIR / name
    return [str(exe)] if exe.is_file() else [sys.executable, "-m", f"shear_cell.nodes.{name}"]


@contextmanager
def private_domain(first: int = 101, last: int = 232) -> Iterator[int]:
    """A ROS_DOMAIN_ID no bringup (root namespace) and no other test of this machine uses.

    Takes the lock file ``shear-cell bringup`` takes for the root namespace, so neither
    picks it while the test runs."""
    start = first + os.getpid() % (last - first + 1)
    for i in range(last - first + 1):
        dom = first + (start - first + i) % (last - first + 1)
        fh: IO[str] = open(f"/tmp/shear_cell_bringup_domain_{dom}_root.lock", "w")  # noqa: SIM115
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            continue
        try:
            yield dom
        finally:
            fh.close()
        return
    raise RuntimeError("no free ROS domain id")


class Nodes:
    """Node processes started as ``ros2 run`` would, each logging to ``tmp/<label>.log``."""

    def __init__(self, tmp: Path, domain: int) -> None:
        self.tmp, self.domain = tmp, domain
        self.procs: dict[str, tuple[subprocess.Popen[bytes], IO[bytes]]] = {}

    def start(self, label: str, name: str, args: Sequence[str] = ()) -> subprocess.Popen[bytes]:
        log = open(self.tmp / f"{label}.log", "wb")  # noqa: SIM115 - closed in stop()
        proc = subprocess.Popen(command(name) + list(args), env=node_env(self.tmp, self.domain), stdout=log,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        self.procs[label] = (proc, log)
        return proc

    def log(self, label: str) -> str:
        return (self.tmp / f"{label}.log").read_text(errors="replace")

    def wait_log(self, label: str, text: str, timeout: float, spin: Callable[[], Any] | None = None) -> bool:
        """Wait until ``text`` is in the log of ``label`` (False on timeout or when it exited)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if text in self.log(label):
                return True
            if self.procs[label][0].poll() is not None:
                return text in self.log(label)
            if spin is not None:
                spin()
            else:
                time.sleep(0.1)
        return False

    def stop(self, label: str, sig: int = signal.SIGINT, timeout: float = 60.0) -> int:
        proc, log = self.procs[label]
        if proc.poll() is None:
            proc.send_signal(sig)
        try:
            code = proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            code = proc.wait()
        log.close()
        return code

    def stop_all(self) -> dict[str, int]:
        return {label: self.stop(label) for label in list(self.procs)}


class Probe:
    """An rclpy node in the test process, on the nodes' domain (own context)."""

    def __init__(self, domain: int, name: str = "test_probe") -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node(name, context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)

    def spin(self, seconds: float = 0.05) -> None:
        """Handle every event of the next ``seconds`` (spin_once would handle one)."""
        from rclpy.task import Future
        self.executor.spin_until_future_complete(Future(), timeout_sec=seconds)

    def spin_until(self, cond: Callable[[], bool], timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.spin()
            if cond():
                return True
        return False

    def close(self) -> None:
        self.node.destroy_node()
        self.ctx.try_shutdown()


NODE_NAMES = ("motor", "plate_sim", "encoder", "torque_estimator", "statistics", "recorder")


def children(parent: int) -> dict[str, int]:
    """Node processes whose parent is ``parent`` (e.g. a bringup): node name -> pid."""
    return node_pids(parent, NODE_NAMES)


def alive(pid: int) -> bool:
    """The process exists and is not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


def bringup_env(tmp: Path) -> dict[str, str]:
    """Environment of a ``shear-cell bringup`` subprocess running this checkout."""
    env = dict(os.environ)
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_LOG_DIR=str(tmp / "ros_log"),
               PYTHONPATH=os.pathsep.join([str(ROOT)] + [p for p in [env.get("PYTHONPATH")] if p]))
    return env


def free_domain(first: int, last: int) -> int:
    """A ROS_DOMAIN_ID in [first, last] whose bringup lock (root namespace) nobody holds now
    (released again: pass it to ``bringup --domain-id``, which takes it)."""
    start = first + os.getpid() % (last - first + 1)
    for i in range(last - first + 1):
        dom = first + (start - first + i) % (last - first + 1)
        with open(f"/tmp/shear_cell_bringup_domain_{dom}_root.lock", "w") as fh:
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                continue
            return dom
    raise RuntimeError("no free ROS domain id")
