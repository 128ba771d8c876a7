"""Process entry of every node executable: ``-h``, rclpy start-up, signals, clean exit.

:func:`run` is what each ``lib/shear_cell/<exe>`` (``ros2 run shear_cell
<exe>``) calls: ``-h``/``--help`` before ``rclpy.init``, an explicit
``EventsExecutor`` (falls back to ``SingleThreadedExecutor``), the one place
where signals are handled (:class:`~shear_cell.nodes.stopping.StopRequest`:
the first SIGINT/SIGTERM, or the end of the supervising parent, lets the
node drain its input and publish what it still holds; a second one hurries
that), bad or unknown parameters reported as ``<node>: error: ...`` with
exit code 2, and the node's own exit code otherwise. It also points Fast DDS at
the graph's profile (:func:`use_dds_profile`) and, with
``$SHEAR_CELL_PROFILE``, runs the node under cProfile.
"""
from __future__ import annotations

import contextlib
import cProfile
import hashlib
import os
import sys
import tempfile
import time
from collections.abc import Sequence

import rclpy
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from rclpy.utilities import ok as rclpy_ok

from shear_cell.errors import ShearCellError
from shear_cell.nodes.base import ShearCellNode
from shear_cell.nodes.params import COMMON_PARAMS, help_text
from shear_cell.nodes.stopping import ParentWatch, StopRequest, cli_parameters
from shear_cell.nodes.tables import unknown_parameter

__all__ = ["DDS_HEARTBEAT_NS", "DDS_LEASE_S", "PROFILE_ENV", "SPIN_SLICE", "dds_profile_file",
           "make_executor", "run", "use_dds_profile"]


def make_executor() -> Executor:
    """``rclpy.experimental.EventsExecutor`` (5-10x faster), else ``SingleThreadedExecutor``."""
    try:
        from rclpy.experimental.events_executor import EventsExecutor  # noqa: PLC0415 - experimental in Jazzy
        return EventsExecutor()
    except Exception:  # not built into this rclpy
        return SingleThreadedExecutor()


DDS_PROFILE_ENV = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
DDS_HEARTBEAT_NS = 50_000_000
"""Heartbeat period of the reliable DDS writers (ns; Fast DDS default 3 s).

When a burst of samples overflows a reader's transport buffer, the lost samples are
repaired after the writer's next heartbeat, or at once when newer samples reveal the
gap. Under flow control nothing newer comes (plate_sim waits for the stalled reader),
so with the default each such loss stalled the whole graph for up to 3 s (measured:
gaps of 0.1-2.3 s in the encoder's progress at R = 0; gone at 50 ms)."""

DDS_LEASE_S = 4
"""Participant lease (s; Fast DDS default 20 s, announced every second here): a node whose
process died leaves the ROS graph after this long, so plate_sim's supervision can tell a
dead peer (gone) from a hung one (still listed)."""

_DDS_PROFILE = f"""<?xml version="1.0" encoding="UTF-8" ?>
<!-- written by shear_cell.nodes.entry: reliable writers heartbeat every
     {DDS_HEARTBEAT_NS / 1e6:g} ms (Fast DDS default 3 s), see DDS_HEARTBEAT_NS; participants
     announce themselves every second and expire {DDS_LEASE_S} s after their last announcement -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="shear_cell_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>{DDS_LEASE_S}</sec></leaseDuration>
          <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="shear_cell_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>{DDS_HEARTBEAT_NS}</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
"""


def dds_profile_file() -> str:
    """Path of the Fast DDS XML profile of the graph (written once to the temp directory)."""
    digest = hashlib.sha256(_DDS_PROFILE.encode()).hexdigest()[:12]
    path = os.path.join(tempfile.gettempdir(), f"shear_cell_fastdds_{digest}.xml")
    if not os.path.isfile(path):
        tmp = f"{path}.{os.getpid()}"
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(_DDS_PROFILE)
        os.replace(tmp, path)
    return path


def use_dds_profile() -> None:
    """Point Fast DDS at :func:`dds_profile_file` unless the user chose a profile file."""
    if any(os.environ.get(k) for k in DDS_PROFILE_ENV):
        return
    with contextlib.suppress(OSError):  # read-only temp directory: keep the DDS defaults
        os.environ[DDS_PROFILE_ENV[0]] = dds_profile_file()


PROFILE_ENV = "SHEAR_CELL_PROFILE"
"""Environment variable: a directory; each node then runs under cProfile and writes
``<dir>/<node>.prof`` at exit (``python -m pstats``), for bench/bench_graph.py."""


def _profiler(name: str) -> tuple[cProfile.Profile, str] | None:
    """A running ``cProfile.Profile`` and its output path when $SHEAR_CELL_PROFILE is set."""
    out = os.environ.get(PROFILE_ENV)
    if not out:
        return None
    os.makedirs(out, exist_ok=True)
    prof = cProfile.Profile(time.process_time)  # CPU, not wall: waiting is not cost
    prof.enable()
    return prof, os.path.join(out, f"{name}.prof")


SPIN_SLICE = 0.1
"""Wall seconds per executor call of :func:`run` (the latency of a SIGINT/SIGTERM or of a vanished parent)."""


def _user_arguments(argv: Sequence[str]) -> list[str]:
    args = list(argv[1:])
    return args[:args.index("--ros-args")] if "--ros-args" in args else args


def _check_overrides(node: ShearCellNode, argv: Sequence[str]) -> None:
    """Refuse parameters of the command line the node does not have (rclpy ignores them); warn
    about those of parameter files (a file under ``/**`` may serve several nodes)."""
    undeclared = node.undeclared_overrides()
    given = cli_parameters(argv, node.NAME)
    known = [p.name for p in node.PARAMS + COMMON_PARAMS] + ["use_sim_time"]
    for name, value in undeclared.items():
        if name in given:
            raise unknown_parameter(node.NAME, name, value, known)
    if undeclared:
        node.log_warning(f"parameter file(s) set {sorted(undeclared)}, which {node.NAME} does not have "
                         f"(ignored); its parameters: {', '.join(known)}")


def run(node_cls: type[ShearCellNode], argv: Sequence[str] | None = None) -> int:
    """Run one node until it is stopped (or stops itself); return the process exit code.

    ``-h``/``--help`` (before any ``--ros-args``) prints the node's topics and
    parameters and returns 0 without initialising rclpy. A parameter given
    with ``-p`` that the node does not have is refused (exit code 2), like a
    bad value.

    Signals are handled here, not by rclpy (``SignalHandlerOptions.NO``), by
    :class:`~shear_cell.nodes.stopping.StopRequest`: on the first
    SIGINT/SIGTERM (or when the parent named by ``$SHEAR_CELL_PARENT_PID`` is
    gone) the spin loop ends and the node's :meth:`ShearCellNode.on_stop`
    runs with the context still alive: it drains its input until its
    producers are gone and publishes what it still holds (e.g. the torque
    estimator's last ``window // 2`` samples), then the node is destroyed
    (the recorder finalizes its bag). A second signal ends those waits at
    once; a third interrupts.
    """
    argv = list(sys.argv if argv is None else argv)
    user = _user_arguments(argv)
    if "-h" in user or "--help" in user:
        summary = node_cls.SUMMARY or sys.modules[node_cls.__module__].__doc__ or ""
        print(help_text(node_cls.NAME, node_cls.PARAMS, summary))
        return 0
    if user:
        print(f"{node_cls.NAME}: unexpected arguments {user} (see -h)", file=sys.stderr)
        return 2
    use_dds_profile()
    parent = ParentWatch()
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = StopRequest(hangup=f"the parent process {parent.pid} is gone (SIGHUP from the kernel)"
                       if parent.pid is not None else "SIGHUP")
    parent.arm()   # after the handler: the parent's death is a clean stop, never a kill
    node: ShearCellNode | None = None
    code = 0
    profiler = _profiler(node_cls.NAME)
    try:
        node = node_cls()
        node.stop_request = stop
        _check_overrides(node, argv)
        executor = make_executor()
        executor.add_node(node)
        # One executor call handles every event of a SPIN_SLICE (spin_once would return to
        # Python after each message); the never-done future only bounds the call's duration.
        never = Future()  # type: ignore[no-untyped-call]  # rclpy: unannotated
        while node.context.ok() and stop.signum is None:
            if parent.gone():
                stop.request(f"the parent process {parent.pid} is gone")
                break
            try:
                executor.spin_until_future_complete(never, timeout_sec=SPIN_SLICE)
            except _rclpy.RCLError:
                if node.context.ok():
                    raise
                break   # a callback shut the node down (its run is over); a later one of the batch failed
        if stop.signum is not None and node.context.ok():
            node.log_info(f"stopping ({stop.reason}): draining the input, delivering what is held")
            node.on_stop(executor)
        code = node.exit_code
    except (KeyboardInterrupt, ExternalShutdownException):
        code = node.exit_code if node is not None else 0
    except (ShearCellError, ValueError, InvalidParameterValueException, InvalidParameterTypeException) as err:
        # bad parameters (out of range, wrong type, rejected, unknown), scene or bag path at start-up
        print(f"{node_cls.NAME}: error: {err}", file=sys.stderr)
        code = 2
    finally:
        stop.shutting_down = True   # from here on, further signals are only counted
        if profiler is not None:
            profiler[0].disable()
            profiler[0].dump_stats(profiler[1])
        if node is not None:
            print(f"{node_cls.NAME}: {time.process_time():.2f} s of CPU time", flush=True)
            if stop.signum is not None:
                print(f"{node_cls.NAME}: stopped by {stop.reason}", flush=True)
            try:
                node.on_shutdown()
            finally:
                node.destroy_inputs()
                node.destroy_node()  # type: ignore[no-untyped-call]  # rclpy: unannotated
        if rclpy_ok():
            rclpy.shutdown()
        stop.restore()
    return code
