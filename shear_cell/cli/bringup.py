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
is stopped the same way (and the recorder's reason is printed when it could
not write: disk full; a bag left unfinished by a dead recorder is
recovered). Every parameter of the plan is checked against the nodes'
tables before any process starts (:func:`shear_cell.nodes.tables.check_launches`).

No node outlives bringup and nothing recorded is lost however it ends: each
node runs in its own process group (a terminal's Ctrl-C reaches bringup
only, which stops the nodes in order, one SIGINT each; a second Ctrl-C
hurries, a third kills, :class:`Interrupts`) and knows bringup's pid
(``$SHEAR_CELL_PARENT_PID``): it gets SIGHUP from the kernel when bringup
dies (``PR_SET_PDEATHSIG``, armed by the node) and watches for it. This
module imports no rclpy (it only starts processes).
"""
from __future__ import annotations

import argparse
import contextlib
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
from shear_cell.nodes.stopping import PARENT_ENV, PEER_LOST_EXIT, RECORDING_FAILED_EXIT
from shear_cell.recording.topics import normalize_namespace
from shear_cell.seeds import check_seed
from shear_cell.share import share_path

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
    signals: int = 0
    _fh: Any = field(default=None, repr=False)

    def alive(self) -> bool:
        """The process has not exited yet."""
        return self.popen.poll() is None

    def signal(self, sig: int) -> None:
        """Send ``sig`` if the process still runs (counted for SIGINT/SIGTERM)."""
        if self.alive():
            with contextlib.suppress(ProcessLookupError):
                self.popen.send_signal(sig)
                if sig in (signal.SIGINT, signal.SIGTERM):
                    self.signals += 1

    def close(self) -> int:
        """Reap the process; its exit code."""
        self.code = self.popen.wait()
        if self._fh is not None:
            self._fh.close()
            self._fh = None
        return self.code


class Interrupts:
    """SIGINT/SIGTERM of bringup itself, counted (the handlers never raise).

    bringup starts every node in its own process group, so a terminal's Ctrl-C
    reaches bringup only, and bringup alone signals the nodes: one SIGINT each
    (:func:`stop_graph`). The first interrupt stops the graph in
    :data:`~shear_cell.graph.STOP_ORDER` (the recorder last: its bag is
    finalized); one more hurries the stop (every node still running gets
    SIGINT at once: the one stopping ends its waits, the others stop together,
    the recorder still finalizes); one more kills what still runs (SIGKILL;
    the bag is then recovered, :func:`finish_bag`).
    """

    def __init__(self) -> None:
        self.count = 0
        self.first: int | None = None
        self.stopping_since: int | None = None
        """Interrupts counted when the stop began (None while the graph runs)."""
        self._previous = {s: signal.signal(s, self._handle) for s in (signal.SIGINT, signal.SIGTERM)}

    def extra(self) -> int:
        """Interrupts since the stop began."""
        return 0 if self.stopping_since is None else self.count - self.stopping_since

    def _handle(self, signum: int, frame: Any) -> None:
        self.count += 1
        if self.first is None:
            self.first = signum
        extra = self.extra()
        what = ("stopping the graph (again: hurry, a third time: kill the nodes)" if self.stopping_since is None
                else "hurrying the stop (again: kill the nodes)" if extra == 1 else "killing the nodes")
        print(f"bringup: {signal.Signals(signum).name}: {what}", file=sys.stderr, flush=True)

    def restore(self) -> None:
        """Put the previous handlers back."""
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def _wait(proc: Proc, timeout: float, interrupts: Interrupts, seen: int) -> str:
    """'exited', 'timeout', or 'interrupt' (the interrupt count went past ``seen``)."""
    end = time.monotonic() + timeout
    while proc.alive():
        if interrupts.count > seen:
            return "interrupt"
        if time.monotonic() >= end:
            return "timeout"
        time.sleep(0.05)
    return "exited"


def stop_graph(procs: dict[str, Proc], interrupts: Interrupts) -> dict[str, int]:
    """Stop every node and return the exit codes.

    SIGINT in :data:`~shear_cell.graph.STOP_ORDER`, one node at a time (each
    drains its input, delivers what it holds, exits), the recorder last; a
    node that does not exit within :data:`STOP_TIMEOUT` gets SIGTERM, then
    SIGKILL. Interrupts meanwhile hurry or kill (:class:`Interrupts`).
    """
    if interrupts.stopping_since is None:
        interrupts.stopping_since = interrupts.count
    seen = interrupts.count

    def react() -> None:
        nonlocal seen
        seen = interrupts.count
        sig = signal.SIGKILL if interrupts.extra() >= 2 else signal.SIGINT
        for other in procs.values():
            if sig == signal.SIGKILL or other.signals < 2:
                other.signal(sig)

    for name in STOP_ORDER:
        proc = procs.get(name)
        if proc is None:
            continue
        if proc.signals == 0:
            proc.signal(signal.SIGINT)
        for sig, wait in ((None, STOP_TIMEOUT), (signal.SIGTERM, 10.0), (signal.SIGKILL, 10.0)):
            if sig is not None:
                print(f"bringup: {name} did not exit; sending {sig.name}", file=sys.stderr, flush=True)
                proc.signal(sig)
            while (state := _wait(proc, wait, interrupts, seen)) == "interrupt":
                react()
            if state == "exited":
                break
    return {name: proc.close() for name, proc in procs.items()}


def _log_lines(log: Path, prefix: str) -> list[str]:
    """Lines of a node log that start with ``prefix``."""
    try:
        return [line for line in log.read_text(errors="replace").splitlines() if line.startswith(prefix)]
    except OSError:
        return []


def finish_bag(bag: Path, recorder: Proc | None, said: str = "") -> list[str]:
    """Make sure the bag is finished: recover it if the recorder died; what to tell the user
    (the recorder's own reason unless ``said`` already holds it)."""
    from shear_cell.recording.recover import bag_state, recover_bag  # noqa: PLC0415 - only after a run

    notes: list[str] = []
    if recorder is not None:
        notes += [f"bringup: {line}" for line in _log_lines(recorder.log, "recorder: recording stopped")
                  if line not in said]
    if not bag.exists():
        return notes
    state = bag_state(bag)
    if state.finished:
        return notes
    code = recorder.code if recorder is not None else None
    how = (f"was killed by {signal.Signals(-code).name}" if code is not None and code < 0
           else f"exited with code {code}" if code is not None else "is gone")
    try:
        report = recover_bag(bag)
    except Exception as err:
        notes.append(f"bringup: the recorder {how} and left the bag unfinished ({state.reason}); recovering it "
                     f"failed: {err}; try: shear-cell bag recover {bag}")
        return notes
    notes.append(f"bringup: the recorder {how}; recovered the bag: {report.message_count} messages up to "
                 f"t = {report.end_ns / 1e9:.3f} s kept ({'; '.join(report.notes)})")
    return notes


def _start(launch: NodeLaunch, logs: Path, env: dict[str, str]) -> Proc:
    """Start one node of the plan, logging to ``logs/<node>.log``."""
    cmd = command(launch)
    log = logs / f"{launch.name}.log"
    fh = open(log, "wb")  # noqa: SIM115 - closed in Proc.close
    fh.write((" ".join(shlex.quote(c) for c in cmd) + "\n").encode())
    fh.flush()
    # its own process group: a terminal's Ctrl-C reaches bringup only (which stops the nodes in
    # order, one SIGINT each); $SHEAR_CELL_PARENT_PID (in env): the node arms PR_SET_PDEATHSIG and
    # watches its parent, so no node outlives bringup
    popen = subprocess.Popen(cmd, env=env, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                             process_group=0)
    return Proc(node(launch.name), popen, log, _fh=fh)


def _early_exit_reasons(dead: list[Proc]) -> str:
    reasons = [line for p in dead for line in _log_lines(p.log, f"{p.spec.name}: ")
               if "error" in line or "stopped" in line]
    return ": " + "; ".join(reasons) if reasons else ""


# --------------------------------------------------------------------------- verb
def run(args: argparse.Namespace) -> int:
    """Start the graph, wait for the simulated duration, stop it, report; returns the exit code."""
    from shear_cell.nodes.tables import check_launches  # noqa: PLC0415 - parameter tables when the verb runs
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
    launches = check_launches(plan(exp), share_path("config"))   # every node's parameters, too
    if bag.exists():
        raise ParameterError("--bag", str(bag), "a directory that does not exist yet")
    logs = Path(args.log_dir or f"{bag}.logs").resolve()
    logs.mkdir(parents=True, exist_ok=True)
    domain, lock = _domain_lock(args.domain_id, namespace)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_LOG_DIR=str(logs / "ros"), PYTHONUNBUFFERED="1")
    env[PARENT_ENV] = str(os.getpid())
    rtf = args.real_time_factor
    timeout = args.timeout or 90.0 + 3.0 * args.duration / (rtf if rtf > 0 else 1.0)
    procs: dict[str, Proc] = {}
    where = f", namespace {namespace}" if namespace != "/" else ""
    print(f"bringup: scene {scene.name!r} seed {args.seed}, {args.duration:g} s simulated at "
          f"R = {rtf:g}, ROS_DOMAIN_ID={domain}{where}, logs in {logs}", flush=True)
    ok = True
    said = ""
    t0 = time.monotonic()
    interrupts = Interrupts()
    try:
        for launch in launches:
            if interrupts.count:
                break
            procs[launch.name] = _start(launch, logs, env)
        sim = procs.get("plate_sim")
        while sim is not None and sim.alive() and not interrupts.count:
            dead = [p for n, p in procs.items() if n != "plate_sim" and not p.alive()]
            if dead:
                said = _early_exit_reasons(dead)
                print(f"bringup: {', '.join(p.spec.name for p in dead)} exited early (see {dead[0].log})"
                      f"{said}; stopping the graph", file=sys.stderr, flush=True)
                ok = False
                break
            if time.monotonic() - t0 > timeout:
                print(f"bringup: timeout after {timeout:.0f} s of wall time", file=sys.stderr)
                ok = False
                break
            time.sleep(0.2)
    finally:
        codes = stop_graph(procs, interrupts)
        lock.close()
        interrupts.restore()
    wall = time.monotonic() - t0
    for name, code in codes.items():
        if code != 0:
            ok = False
            why = {PEER_LOST_EXIT: " (a peer was lost)"}.get(code, "") if name == "plate_sim" else ""
            if name == "recorder" and code == RECORDING_FAILED_EXIT:
                why = " (it could not write the bag)"
            print(f"bringup: {name} exit code {code}{why} (log {procs[name].log})", file=sys.stderr)
    for line in finish_bag(bag, procs.get("recorder"), said):
        print(line, file=sys.stderr)
    for line in _log_lines(procs["plate_sim"].log, "plate_sim:") if "plate_sim" in procs else []:
        print(line)
    state = "interrupted" if interrupts.count else "done" if ok else "FAILED"
    print(f"bringup: {state} in {wall:.1f} s of wall time; bag: {bag}")
    if bag.exists():
        try:
            from shear_cell.recording.reader import BagReader  # noqa: PLC0415 - rosbags only for the summary

            with BagReader(bag) as reader:
                for topic in reader.topics:
                    print(f"  {topic}: {reader.message_count(topic)} messages")
        except Exception as err:
            print(f"bringup: cannot read the bag summary: {err}", file=sys.stderr)
    if interrupts.first is not None:
        return 128 + interrupts.first   # as a shell reports a command ended by that signal
    return 0 if ok else 1
