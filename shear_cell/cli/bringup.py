"""``shear-cell bringup``: run the whole node graph, one process per node, into a bag.

As ``ros2 launch shear_cell shear_cell.launch.py`` would, but with no ROS
tooling: every node of :data:`shear_cell.nodes.graph.GRAPH` is started as
its own process (the installed executable ``<prefix>/lib/shear_cell/<node>``
of the colcon install tree, else ``python -m shear_cell.nodes.<node>``)
with ``--ros-args --params-file config/<node>.yaml -p use_sim_time:=true``,
on a private ``ROS_DOMAIN_ID`` with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
(two bringups on one machine do not cross-talk). ``plate_sim`` stops by
itself at ``--duration`` seconds of simulated time once the graph is idle;
the other nodes are then stopped with SIGINT, the recorder last so the bag
is finalized. This module imports no rclpy (it only starts processes).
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
from shear_cell.nodes.contract import config_dir
from shear_cell.nodes.graph import GRAPH, START_ORDER, STOP_ORDER, NodeSpec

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


def parse_params(items: list[str]) -> dict[str, list[str]]:
    """``NODE:NAME=VALUE`` strings to ``{node: ['NAME:=VALUE', ...]}``."""
    names = {s.name for s in GRAPH}
    out: dict[str, list[str]] = {}
    for item in items:
        node, sep, rest = item.partition(":")
        key, eq, value = rest.partition("=")
        if not sep or not eq or node not in names or not key:
            raise ParameterError("--param", item, f"NODE:NAME=VALUE with NODE one of {sorted(names)}")
        out.setdefault(node, []).append(f"{key}:={value}")
    return out


def _yaml_list(values: list[str] | tuple[Any, ...]) -> str:
    return "[" + ", ".join(repr(v) if isinstance(v, str) else repr(float(v)) for v in values) + "]"


def node_arguments(spec: NodeSpec, args: argparse.Namespace, scene: Any, bag: Path,
                   extra: dict[str, list[str]]) -> list[str]:
    """``--ros-args`` of one node: params file, use_sim_time, bringup settings, user params."""
    out = ["--ros-args", "--params-file", str(config_dir() / spec.config)]
    params: list[str] = []
    if spec.use_sim_time:
        params.append("use_sim_time:=true")
    if spec.name == "plate_sim":
        params += [f"scene:={args.scene}", f"seed:={args.seed}", f"duration:={float(args.duration)}",
                   f"real_time_factor:={float(args.real_time_factor)}",
                   f"scene_overrides:={_yaml_list(args.overrides or [''])}"]
    elif spec.name == "motor":  # the motor follows the scene's drive profile
        d = scene.drive
        params += [f"profile:={d.profile}", f"speed:={float(d.omega)}"]
        if d.profile != "constant":
            params += [f"times:={_yaml_list(d.times)}", f"speeds:={_yaml_list(d.omegas)}"]
    elif spec.name == "recorder":
        params += [f"path:={bag}", f"storage:={args.storage}"]
    params += extra.get(spec.name, [])
    for prm in params:
        out += ["-p", prm]
    return out


def _domain_lock(preferred: int | None) -> tuple[int, IO[str]]:
    """A ROS_DOMAIN_ID no other bringup on this machine holds (flock on /tmp)."""
    start = preferred if preferred is not None else os.getpid() % 100 + 1
    candidates = [start] if preferred is not None else [(start + i - 1) % 100 + 1 for i in range(100)]
    for dom in candidates:
        fh = open(f"/tmp/shear_cell_bringup_domain_{dom}.lock", "w")  # noqa: SIM115
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return dom, fh
        except OSError:
            fh.close()
    raise ParameterError("--domain-id", preferred, "a ROS_DOMAIN_ID not used by another bringup")


@dataclass
class Proc:
    """One running node process."""

    spec: NodeSpec
    popen: subprocess.Popen[bytes]
    log: Path
    stopped_by_us: bool = False
    code: int | None = None
    _fh: Any = field(default=None, repr=False)


def _stop(proc: Proc) -> int:
    """SIGINT, wait, escalate; return the exit code."""
    if proc.popen.poll() is None:
        proc.stopped_by_us = True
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
    from shear_cell.scenes import load_scene
    if not args.duration > 0:
        raise ParameterError("--duration", args.duration, "a simulated time > 0 (s)")
    if not args.real_time_factor >= 0:
        raise ParameterError("--real-time-factor", args.real_time_factor, "R >= 0 (0 = as fast as possible)")
    scene = load_scene(args.scene, args.overrides)   # validates before anything starts
    extra = parse_params(args.params)
    bag = Path(args.bag or time.strftime("bringup_%Y%m%d_%H%M%S", time.gmtime())).resolve()
    if bag.exists():
        raise ParameterError("--bag", str(bag), "a directory that does not exist yet")
    logs = Path(args.log_dir or f"{bag}.logs").resolve()
    logs.mkdir(parents=True, exist_ok=True)
    domain, lock = _domain_lock(args.domain_id)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_LOG_DIR=str(logs / "ros"), PYTHONUNBUFFERED="1")
    rtf = args.real_time_factor
    timeout = args.timeout or 90.0 + 3.0 * args.duration / (rtf if rtf > 0 else 1.0)
    by_name = {s.name: s for s in GRAPH}
    procs: dict[str, Proc] = {}
    print(f"bringup: scene {scene.name!r} seed {args.seed}, {args.duration:g} s simulated at "
          f"R = {rtf:g}, ROS_DOMAIN_ID={domain}, logs in {logs}", flush=True)
    ok = True
    t0 = time.monotonic()

    def _terminate(signum: int, frame: Any) -> None:  # SIGTERM: stop the graph like Ctrl-C
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        for name in START_ORDER:
            spec = by_name[name]
            cmd = executable(spec) + node_arguments(spec, args, scene, bag, extra)
            log = logs / f"{name}.log"
            fh = open(log, "wb")  # noqa: SIM115 - closed in _stop
            fh.write((" ".join(shlex.quote(c) for c in cmd) + "\n").encode())
            fh.flush()
            popen = subprocess.Popen(cmd, env=env, stdout=fh, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL)
            procs[name] = Proc(spec, popen, log, _fh=fh)
        sim = procs["plate_sim"]
        while sim.popen.poll() is None:
            dead = [p for n, p in procs.items() if n != "plate_sim" and p.popen.poll() is not None]
            if dead:
                print(f"bringup: {', '.join(p.spec.name for p in dead)} exited early "
                      f"(see {dead[0].log})", file=sys.stderr)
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
            print(f"bringup: {name} exit code {code} (log {procs[name].log})", file=sys.stderr)
    summary = [line for line in procs["plate_sim"].log.read_text(errors="replace").splitlines()
               if line.startswith("plate_sim:")] if "plate_sim" in procs else []
    for line in summary:
        print(line)
    print(f"bringup: {'done' if ok else 'FAILED'} in {wall:.1f} s of wall time; bag: {bag}")
    if bag.exists():
        try:
            from shear_cell.recording.reader import BagReader
            with BagReader(bag) as reader:
                for topic in reader.topics:
                    print(f"  {topic}: {reader.message_count(topic)} messages")
        except Exception as err:
            print(f"bringup: cannot read the bag summary: {err}", file=sys.stderr)
    return 0 if ok else 1
