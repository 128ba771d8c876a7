"""``shear-cell bringup``: run the whole node graph of one cell, one process per node, into a bag.

As ``ros2 launch shear_cell shear_cell.launch.py`` would, but with no ROS
tooling: both start the nodes of :func:`shear_cell.graph.plan` (the same
experiment for the same arguments), each as its own process (the installed
executable ``<prefix>/lib/shear_cell/<node>`` of the colcon install tree,
else ``python -m shear_cell.nodes.<node>``) with ``--ros-args --params-file
config/<node>.yaml`` and the plan's parameters, on a private
``ROS_DOMAIN_ID`` with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (two
bringups on one machine do not cross-talk). With ``--namespace`` the cell
lives under that namespace and several cells may share one
``--domain-id``. ``plate_sim`` stops by itself at ``--duration`` seconds of
simulated time once the graph is idle (or early, exit code 3, when one of
its peers is lost); the other nodes are then stopped with SIGINT, the
recorder last so the bag is finalized. When any node exits early the graph
is stopped the same way. This module imports no rclpy (it only starts
processes).
"""
from __future__ import annotations

import argparse
import fcntl
import os
import shlex
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from shear_cell.errors import ParameterError
from shear_cell.graph import GRAPH, STOP_ORDER, Experiment, NodeLaunch, NodeSpec, node, plan
from shear_cell.recording.topics import normalize_namespace
from shear_cell.seeds import check_seed
from shear_cell.share import share_path

PEER_LOST_EXIT = 3
"""plate_sim's exit code when it ended the run because a peer was lost (shear_cell.nodes.plate_sim)."""

STOP_TIMEOUT = 30.0
"""Wall seconds a node gets to exit after SIGINT before SIGTERM, then SIGKILL."""


def register(subparsers: Any) -> None:
    """Add the ``bringup`` verb."""
    p = subparsers.add_parser(
        "bringup", help="run the ROS 2 node graph (one process per node) and record a bag",
        description=__doc__.split("\n\n")[1] if __doc__ else None)
    p.add_argument("--scene", default="paper", metavar="NAME",
                   help="shipped scene name or scene YAML path (default: paper)")
    p.add_argument("--duration", type=float, required=True, metavar="SIM_SECONDS",
                   help="simulated time to run (s), > 0")
    p.add_argument("--real-time-factor", type=float, default=1.0, metavar="R",
                   help="simulated seconds per wall second; 0 = as fast as the graph keeps up "
                        "(default: 1)")
    p.add_argument("--bag", metavar="DIR", default=None,
                   help="bag directory to create (default: ./bringup_<UTC time>)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="simulation seed (default: 0)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="scene override, e.g. --set plate.inertia=0.02 (repeatable)")
    p.add_argument("--param", dest="params", action="append", default=[], metavar="NODE:NAME=VALUE",
                   help="node parameter, e.g. --param torque_estimator:window=31 (repeatable)")
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap",
                   help="bag storage plugin (default: mcap)")
    p.add_argument("--namespace", default="/", metavar="NS",
                   help="ROS namespace of the cell, e.g. /cell2 (default: none); cells in different "
                        "namespaces may share one --domain-id")
    p.add_argument("--motor-speed", type=float, default=None, metavar="RAD_PER_S",
                   help="motor speed omega_D instead of the scene's drive.omega (default: the scene's)")
    p.add_argument("--domain-id", type=int, default=None, metavar="ID",
                   help="ROS_DOMAIN_ID (default: a free one derived from the pid)")
    p.add_argument("--timeout", type=float, default=None, metavar="WALL_SECONDS",
                   help="give up after this much wall time (default: from duration and R)")
    p.add_argument("--log-dir", default=None, metavar="DIR",
                   help="node logs (default: <bag>.logs)")
    p.set_defaults(func=run)


# --------------------------------------------------------------------------- pure helpers
def executable(spec: NodeSpec) -> list[str]:
    """Command that starts a node: the installed executable, else ``python -m``."""
    roots = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    roots.append(str(Path(__file__).resolve().parents[2] / "install" / "shear_cell"))
    for root in roots:
        exe = Path(root) / "lib" / "shear_cell" / spec.name
        if exe.is_file() and os.access(exe, os.X_OK):
            return [str(exe)]
    return [sys.executable, "-m", spec.module]


def parse_params(items: list[str]) -> tuple[tuple[str, str, str], ...]:
    """``NODE:NAME=VALUE`` strings to ``(node, name, value text)`` triples (ParameterError if malformed)."""
    names = {s.name for s in GRAPH}
    out = []
    for item in items:
        name, sep, rest = item.partition(":")
        key, eq, value = rest.partition("=")
        if not sep or not eq or name not in names or not key:
            raise ParameterError("--param", item, f"NODE:NAME=VALUE with NODE one of {sorted(names)}")
        out.append((name, key, value))
    return tuple(out)


def experiment(args: argparse.Namespace, bag: Path) -> Experiment:
    """The :class:`~shear_cell.graph.Experiment` the arguments describe."""
    return Experiment(scene=args.scene, overrides=tuple(args.overrides), seed=int(args.seed),
                      duration=float(args.duration), real_time_factor=float(args.real_time_factor),
                      bag=str(bag), storage=args.storage, namespace=args.namespace,
                      motor_speed=args.motor_speed, params=parse_params(args.params))


def command(launch: NodeLaunch) -> list[str]:
    """The full command line of one node of the plan."""
    return executable(node(launch.name)) + launch.ros_arguments(share_path("config"))


def _domain_lock(preferred: int | None, namespace: str) -> tuple[int, IO[str]]:
    """A ROS_DOMAIN_ID no other bringup of the same namespace on this machine holds (flock on /tmp)."""
    start = preferred if preferred is not None else os.getpid() % 100 + 1
    candidates = [start] if preferred is not None else [(start + i - 1) % 100 + 1 for i in range(100)]
    tag = namespace.strip("/").replace("/", "_") or "root"
    for dom in candidates:
        fh = open(f"/tmp/shear_cell_bringup_domain_{dom}_{tag}.lock", "w")  # noqa: SIM115
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return dom, fh
        except OSError:
            fh.close()
    raise ParameterError("--domain-id", preferred, f"a ROS_DOMAIN_ID where no other bringup runs namespace {namespace}")


@dataclass
class Proc:
    """One running node process."""

    spec: NodeSpec
    popen: subprocess.Popen[bytes]
    log: Path
    code: int | None = None
    _fh: Any = field(default=None, repr=False)


def _stop(proc: Proc) -> int:
    """SIGINT, wait, escalate; return the exit code."""
    if proc.popen.poll() is None:
        for sig, wait in ((signal.SIGINT, STOP_TIMEOUT), (signal.SIGTERM, 10.0), (signal.SIGKILL, 10.0)):
            proc.popen.send_signal(sig)
            try:
                proc.popen.wait(timeout=wait)
                break
            except subprocess.TimeoutExpired:
                print(f"bringup: {proc.spec.name} did not exit after {sig.name}", file=sys.stderr)
    proc.code = proc.popen.wait()
    if proc._fh is not None:
        proc._fh.close()
    return proc.code


# --------------------------------------------------------------------------- verb
def run(args: argparse.Namespace) -> int:
    """Start the graph, wait for the simulated duration, stop it, report; returns the exit code."""
    from shear_cell.scenes import load_scene  # noqa: PLC0415 - the scene schema only when the verb runs

    if not args.duration > 0:
        raise ParameterError("--duration", args.duration, "a simulated time > 0 (s)")
    if not args.real_time_factor >= 0:
        raise ParameterError("--real-time-factor", args.real_time_factor, "R >= 0 (0 = as fast as possible)")
    check_seed(args.seed, "--seed")
    namespace = normalize_namespace(args.namespace)
    bag = Path(args.bag or time.strftime("bringup_%Y%m%d_%H%M%S", time.gmtime())).resolve()
    exp = experiment(args, bag)
    scene = load_scene(exp.scene, exp.scene_overrides())   # validates before anything starts
    launches = plan(exp)
    if bag.exists():
        raise ParameterError("--bag", str(bag), "a directory that does not exist yet")
    logs = Path(args.log_dir or f"{bag}.logs").resolve()
    logs.mkdir(parents=True, exist_ok=True)
    domain, lock = _domain_lock(args.domain_id, namespace)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_LOG_DIR=str(logs / "ros"), PYTHONUNBUFFERED="1")
    rtf = args.real_time_factor
    timeout = args.timeout or 90.0 + 3.0 * args.duration / (rtf if rtf > 0 else 1.0)
    procs: dict[str, Proc] = {}
    where = f", namespace {namespace}" if namespace != "/" else ""
    print(f"bringup: scene {scene.name!r} seed {args.seed}, {args.duration:g} s simulated at "
          f"R = {rtf:g}, ROS_DOMAIN_ID={domain}{where}, logs in {logs}", flush=True)
    ok = True
    t0 = time.monotonic()

    def _terminate(signum: int, frame: Any) -> None:  # SIGTERM: stop the graph like Ctrl-C
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        for launch in launches:
            cmd = command(launch)
            log = logs / f"{launch.name}.log"
            fh = open(log, "wb")  # noqa: SIM115 - closed in _stop
            fh.write((" ".join(shlex.quote(c) for c in cmd) + "\n").encode())
            fh.flush()
            popen = subprocess.Popen(cmd, env=env, stdout=fh, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL)
            procs[launch.name] = Proc(node(launch.name), popen, log, _fh=fh)
        sim = procs["plate_sim"]
        while sim.popen.poll() is None:
            dead = [p for n, p in procs.items() if n != "plate_sim" and p.popen.poll() is not None]
            if dead:
                print(f"bringup: {', '.join(p.spec.name for p in dead)} exited early "
                      f"(see {dead[0].log}); stopping the graph", file=sys.stderr)
                ok = False
                break
            if time.monotonic() - t0 > timeout:
                print(f"bringup: timeout after {timeout:.0f} s of wall time", file=sys.stderr)
                ok = False
                break
            time.sleep(0.2)
    except KeyboardInterrupt:
        print("bringup: interrupted; stopping the graph", file=sys.stderr)
        ok = False
    finally:
        codes = {}
        for name in STOP_ORDER:
            if name in procs:
                codes[name] = _stop(procs[name])
        lock.close()
        signal.signal(signal.SIGTERM, previous)
    wall = time.monotonic() - t0
    for name, code in codes.items():
        if code != 0:
            ok = False
            why = " (a peer was lost)" if name == "plate_sim" and code == PEER_LOST_EXIT else ""
            print(f"bringup: {name} exit code {code}{why} (log {procs[name].log})", file=sys.stderr)
    summary = [line for line in procs["plate_sim"].log.read_text(errors="replace").splitlines()
               if line.startswith("plate_sim:")] if "plate_sim" in procs else []
    for line in summary:
        print(line)
    print(f"bringup: {'done' if ok else 'FAILED'} in {wall:.1f} s of wall time; bag: {bag}")
    if bag.exists():
        try:
            from shear_cell.recording.reader import BagReader  # noqa: PLC0415 - rosbags only for the summary

            with BagReader(bag) as reader:
                for topic in reader.topics:
                    print(f"  {topic}: {reader.message_count(topic)} messages")
        except Exception as err:
            print(f"bringup: cannot read the bag summary: {err}", file=sys.stderr)
    return 0 if ok else 1
