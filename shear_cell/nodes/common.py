"""Shared plumbing of the shear_cell nodes (the only rclpy layer of the package).

Every node of :mod:`shear_cell.nodes` is a :class:`ShearCellNode`: a thin
adapter that maps parameters and messages onto the pure core. This module
holds what every node needs and nothing node specific:

- parameters declared from one table of :class:`Param` per node, with
  ``ParameterDescriptor`` (description, ``FloatingPointRange`` /
  ``IntegerRange``, ``read_only``); live changes are validated in an on-set
  callback (accept, or reject with a reason naming key, value and allowed
  range) and applied in a separate post-set callback;
- QoS profiles and topic types read from the topic contract
  ``msg_docs/topics.yaml`` (:func:`load_contract`), so publishers and
  subscriptions cannot drift from the documentation;
- ``/diagnostics`` at 1 Hz of wall time (message rates, counts, drops,
  last error);
- ``/shear_cell/progress``: flow control. Each consumer node reports the
  simulated time up to which it has processed its input; ``plate_sim``
  keeps a bounded lead over the slowest one so no reliable queue
  (depth 1000) ever overflows, at any real-time factor;
- readiness: a node reports ready (progress stamp -1 s) once its
  publishers and subscriptions are matched with the nodes of the running
  graph (``graph_nodes`` parameter), so nothing published at start-up is lost;
- a Fast DDS profile (:func:`use_dds_profile`, unless the user set one):
  reliable writers heartbeat every 50 ms instead of 3 s, so a sample lost
  in a burst is repaired at once rather than stalling the flow control;
- :func:`run`: ``-h``/``--help`` before ``rclpy.init``, an explicit
  ``EventsExecutor`` (falls back to ``SingleThreadedExecutor``), clean exit
  on SIGINT, SIGTERM (handled here: the node first drains its input and
  publishes what it still holds, :meth:`ShearCellNode.on_stop`) and
  ``ExternalShutdownException``.

Time stamps are converted with :func:`stamp_to_ns` / :func:`ns_to_s`
(``ns / 1e9``, correctly rounded) everywhere, so a bag read offline gives
bit-identical times.
"""
from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from shear_cell.errors import ShearCellError
from shear_cell.nodes.contract import (
    COMMON_PARAMS,
    NODE_NAMES,
    PROGRESS_TOPIC,
    READY_NS,
    Param,
    config_dir,
    contract_path,
    expected_peers,
    help_text,
    load_contract,
    ns_to_s,
    raw_stamp_ns,
    s_to_ns,
    stamp_to_ns,
    topics_of,
)

__all__ = [
    "COMMON_PARAMS",
    "NODE_NAMES",
    "PROGRESS_TOPIC",
    "READY_NS",
    "Param",
    "PolledSubscription",
    "ShearCellNode",
    "config_dir",
    "contract_path",
    "expected_peers",
    "help_text",
    "load_contract",
    "make_executor",
    "msg_class",
    "ns_to_s",
    "publish_raw",
    "qos_profile",
    "raw_stamp_ns",
    "run",
    "s_to_ns",
    "stamp_to_ns",
    "topics_of",
]


# --------------------------------------------------------------------------- QoS
def qos_profile(name: str, contract: dict[str, Any] | None = None) -> Any:
    """``rclpy.qos.QoSProfile`` of a named profile of the contract."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    c = contract or load_contract()
    p = c["qos_profiles"][name]
    return QoSProfile(
        reliability={"reliable": ReliabilityPolicy.RELIABLE,
                     "best_effort": ReliabilityPolicy.BEST_EFFORT}[p["reliability"]],
        durability={"volatile": DurabilityPolicy.VOLATILE,
                    "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}[p["durability"]],
        history={"keep_last": HistoryPolicy.KEEP_LAST, "keep_all": HistoryPolicy.KEEP_ALL}[p["history"]],
        depth=int(p["depth"]))


def publish_raw(publisher: Any, cdrs: Sequence[bytes]) -> int:
    """Publish serialized messages through one handle lock (no per-message type checks)."""
    impl = publisher.handle
    with impl:
        send = impl.publish_raw
        for cdr in cdrs:
            send(cdr)
    return len(cdrs)


class PolledSubscription:
    """A raw subscription that no executor dispatches: the node takes its messages in batches.

    It belongs to the node like any subscription (the ROS graph shows it; QoS and
    matching are the same), but costs ~2 us per message taken instead of one executor
    callback per message. The messages wait in the reader's history (its QoS depth)
    until :meth:`take` is called, so the node must poll at least as fast as the flow
    control lets the history fill.
    """

    def __init__(self, node: Any, topic: str, msg_type: Any, qos: Any) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.type_support import check_is_valid_msg_type
        check_is_valid_msg_type(msg_type)  # imports the type support (else: a None capsule)
        with node.handle:
            self._impl = _rclpy.Subscription(node.handle, msg_type, topic, qos.get_c_qos_profile())
        self.topic = topic
        self.msg_type = msg_type

    def take(self, limit: int = 100_000) -> list[bytes]:
        """Serialized messages waiting in the reader's history (oldest first, at most ``limit``)."""
        out: list[bytes] = []
        impl, mtype = self._impl, self.msg_type
        with impl:
            take, add = impl.take_message, out.append
            for _ in range(limit):
                got = take(mtype, True)
                if got is None:
                    break
                add(got[0])
        return out

    def destroy(self) -> None:
        """Release the subscription (before the node is destroyed)."""
        self._impl.destroy_when_not_in_use()


def msg_class(type_name: str) -> Any:
    """Python message class of ``pkg/msg/Type``."""
    import importlib
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


# --------------------------------------------------------------------------- diagnostics
@dataclass
class Counters:
    """Message counters of one node, reported on /diagnostics."""

    received: dict[str, int] = field(default_factory=dict)
    sent: dict[str, int] = field(default_factory=dict)
    drops: int = 0
    errors: int = 0
    last_error: str = ""
    _prev: dict[str, int] = field(default_factory=dict)
    _prev_wall: float = field(default_factory=time.monotonic)

    def rates(self) -> dict[str, float]:
        """Message rates (Hz of wall time) since the previous call, per 'rx topic'/'tx topic'."""
        now = time.monotonic()
        dt = max(now - self._prev_wall, 1e-9)
        cur = {f"rx {k}": v for k, v in self.received.items()}
        cur.update({f"tx {k}": v for k, v in self.sent.items()})
        out = {k: (v - self._prev.get(k, 0)) / dt for k, v in cur.items()}
        self._prev, self._prev_wall = cur, now
        return out


def _rclpy_node_base() -> type:
    from rclpy.node import Node
    return Node


class ShearCellNode(_rclpy_node_base()):  # type: ignore[misc]
    """Base class of the shear_cell nodes (see the module docstring).

    Subclasses set ``NAME``, ``PARAMS`` and ``SUMMARY``, call
    ``super().__init__()``, create their endpoints with :meth:`publisher` /
    :meth:`subscription`, and may override :meth:`validate` (cross-parameter
    checks), :meth:`apply` (live changes), :meth:`ready_extra`,
    :meth:`diagnostic_values` and :meth:`on_shutdown`.
    """

    NAME = "node"
    PARAMS: tuple[Param, ...] = ()
    SUMMARY = ""

    def __init__(self, **kwargs: Any) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.clock import Clock, ClockType
        from std_msgs.msg import Header
        super().__init__(self.NAME, **kwargs)
        self.contract = load_contract()
        self.counters = Counters()
        self._table = {p.name: p for p in self.PARAMS + COMMON_PARAMS}
        self.p: dict[str, Any] = {}
        for spec in self._table.values():
            value = self.declare_parameter(spec.name, spec.default, spec.descriptor()).value
            reason = spec.check(value)
            if reason:
                raise ValueError(reason)
            self.p[spec.name] = value
        reason = self.validate(dict(self.p))
        if reason:
            raise ValueError(reason)
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)
        self.graph = list(self.p["graph_nodes"])
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._endpoints: list[tuple[str, str, Any]] = []   # (role, topic, handle)
        self._diag_pub = self.publisher("/diagnostics", DiagnosticArray, count=False)
        self._progress_pub = None
        if PROGRESS_TOPIC in topics_of(self.NAME, "producers", self.contract):
            self._progress_pub = self.publisher(PROGRESS_TOPIC, Header, count=False)
        self._progress_ns: int | None = None
        self._progress_sent: int | None = None
        self._progress_wall = 0.0
        self.is_ready = False
        self._diag_timer = self.create_timer(self.p["diagnostics_period"], self._publish_diagnostics,
                                             clock=self._wall)
        self._progress_timer = self.create_timer(self.p["progress_period"], self._tick_progress,
                                                 clock=self._wall)

    # -- parameters ----------------------------------------------------------------------
    def validate(self, values: dict[str, Any]) -> str | None:
        """Cross-parameter check of the would-be values; return a rejection reason or None."""
        return None

    def apply(self, changed: dict[str, Any]) -> None:
        """Apply accepted live parameter changes (``self.p`` is already updated)."""

    def _on_set(self, params: list[Any]) -> Any:
        from rcl_interfaces.msg import SetParametersResult
        new = dict(self.p)
        for prm in params:
            spec = self._table.get(prm.name)
            if spec is None:
                continue  # e.g. use_sim_time: handled by rclpy
            reason = spec.check(prm.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            new[prm.name] = prm.value
        reason = self.validate(new)
        return SetParametersResult(successful=reason is None, reason=reason or "")

    def _post_set(self, params: list[Any]) -> None:
        changed = {p.name: p.value for p in params if p.name in self._table}
        if not changed or not hasattr(self, "p"):
            return
        self.p.update(changed)
        try:
            self.apply(changed)
        except Exception as err:
            self.error(f"applying {changed}: {err}")

    # -- endpoints -----------------------------------------------------------------------
    def _topic(self, topic: str, role: str) -> dict[str, Any]:
        t = self.contract["topics"].get(topic)
        if t is None or self.NAME not in t.get(role, []):
            raise ValueError(f"{self.NAME}: topic {topic} is not in msg_docs/topics.yaml "
                             f"with {self.NAME} among its {role}")
        return t

    def publisher(self, topic: str, msg_type: Any = None, *, count: bool = True) -> Any:
        """Publisher of a contract topic (type and QoS from topics.yaml)."""
        t = self._topic(topic, "producers")
        pub = self.create_publisher(msg_type or msg_class(t["type"]), topic,
                                    qos_profile(t["qos"], self.contract))
        self._endpoints.append(("producers", topic, pub))
        if count:
            self.counters.sent.setdefault(topic, 0)
        return pub

    def subscription(self, topic: str, callback: Callable[[Any], None], *, raw: bool = False,
                     msg_type: Any = None, qos: str | None = None) -> Any:
        """Subscription of a contract topic (type and QoS from topics.yaml)."""
        t = self._topic(topic, "consumers")
        allowed = t.get("subscriber_qos", [t["qos"]])
        name = qos or allowed[0]
        if name not in allowed:
            raise ValueError(f"{topic}: QoS {name} not allowed for subscribers ({allowed})")
        sub = self.create_subscription(msg_type or msg_class(t["type"]), topic, callback,
                                       qos_profile(name, self.contract), raw=raw)
        self._endpoints.append(("consumers", topic, sub))
        self.counters.received.setdefault(topic, 0)
        return sub

    def await_scene(self, configure: Callable[[Any, int | None], None]) -> None:
        """Subscribe to the latched ``/shear_cell/scene``; call ``configure(scene, seed)`` with the first
        resolved scene (later copies are counted and ignored). :attr:`configured` is True once that
        call has returned."""
        from std_msgs.msg import String

        self.configured = False

        def on_scene(msg: Any) -> None:
            from shear_cell.scenes import scene_from_yaml
            self.counters.received["/shear_cell/scene"] += 1
            if self.configured:
                return
            configure(*scene_from_yaml(msg.data))
            self.configured = True

        self.subscription("/shear_cell/scene", on_scene, msg_type=String)

    def polled_subscription(self, topic: str, *, qos: str | None = None) -> PolledSubscription:
        """:class:`PolledSubscription` of a contract topic (type and QoS from topics.yaml);
        falls back to nothing: callers use :meth:`subscription` if this raises."""
        t = self._topic(topic, "consumers")
        allowed = t.get("subscriber_qos", [t["qos"]])
        name = qos or allowed[0]
        if name not in allowed:
            raise ValueError(f"{topic}: QoS {name} not allowed for subscribers ({allowed})")
        sub = PolledSubscription(self, topic, msg_class(t["type"]), qos_profile(name, self.contract))
        self._endpoints.append(("consumers", topic, sub))
        self.counters.received.setdefault(topic, 0)
        return sub

    def batched_input(self, topic: str, callback: Callable[[bytes], None]) -> Callable[[], list[bytes]]:
        """High-rate raw input: a :class:`PolledSubscription` when the node's ``poll``
        parameter is true (returns its ``take``, to call from the processing timer), else
        (or if rclpy's internals refuse) a raw subscription calling ``callback`` per
        message (returns a function giving nothing)."""
        if self.p.get("poll", False):
            try:
                return self.polled_subscription(topic).take
            except Exception as err:
                self.get_logger().warning(f"{topic}: polled subscription failed ({err}); "
                                          "using a callback")
        self.subscription(topic, callback, raw=True)
        return list

    def destroy_polled(self) -> None:
        """Release the polled subscriptions (before the node is destroyed)."""
        for _, _, handle in self._endpoints:
            if isinstance(handle, PolledSubscription):
                handle.destroy()

    # -- readiness, progress, diagnostics ---------------------------------------------------
    def ready_extra(self) -> bool:
        """Node-specific start-up condition (e.g. the latched scene has arrived)."""
        return True

    def unmatched(self) -> list[str]:
        """Endpoints not yet matched with the expected nodes of the graph."""
        missing = []
        for role, topic, handle in self._endpoints:
            if topic in (PROGRESS_TOPIC, "/diagnostics"):
                continue
            if role == "producers":
                want = expected_peers(self.NAME, topic, "consumers", self.graph, self.contract)
                have = handle.get_subscription_count()
            else:
                want = expected_peers(self.NAME, topic, "producers", self.graph, self.contract)
                have = self.count_publishers(topic)
            if have < want:
                missing.append(f"{topic} ({have}/{want})")
        return missing

    def report_progress(self, t_ns: int) -> None:
        """All input up to simulated time ``t_ns`` (ns) has been processed.

        Published at once when the previous report is older than half the
        progress period (low latency for plate_sim's flow control), else by the
        progress timer.
        """
        self._progress_ns = t_ns
        if self.is_ready and time.monotonic() - self._progress_wall >= 0.5 * self.p["progress_period"]:
            self._tick_progress()

    def _tick_progress(self) -> None:
        if not self.is_ready:
            if self.unmatched() or not self.ready_extra():
                return
            self.is_ready = True
            self.get_logger().info("ready: all endpoints matched")
            if self._progress_ns is None:
                self._progress_ns = READY_NS
            self.on_ready()
        if self._progress_pub is None:
            return
        now = time.monotonic()
        # publish on change, and re-send every 0.5 s: late joiners do not always get the
        # transient-local sample (measured with rmw_fastrtps), a heartbeat makes it robust
        if self._progress_ns == self._progress_sent and now - self._progress_wall < 0.5:
            return
        self._progress_wall = now
        from std_msgs.msg import Header
        t = self._progress_ns
        msg = Header(frame_id=self.NAME)
        msg.stamp.sec, msg.stamp.nanosec = divmod(t, 1_000_000_000)
        self._progress_pub.publish(msg)
        self._progress_sent = t

    def on_ready(self) -> None:
        """Called once when every endpoint is matched."""

    def error(self, text: str) -> None:
        """Record an error (logged, counted, shown on /diagnostics)."""
        self.counters.errors += 1
        self.counters.last_error = text
        self.get_logger().error(text)

    def diagnostic_values(self) -> dict[str, Any]:
        """Node-specific key/values for /diagnostics."""
        return {}

    def _publish_diagnostics(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        c = self.counters
        values = {f"rate {k} (Hz)": f"{v:.1f}" for k, v in c.rates().items()}
        values.update({f"count rx {k}": str(v) for k, v in c.received.items()})
        values.update({f"count tx {k}": str(v) for k, v in c.sent.items()})
        values.update({"drops": str(c.drops), "errors": str(c.errors), "last_error": c.last_error,
                       "ready": str(self.is_ready)})
        values.update({k: str(v) for k, v in self.diagnostic_values().items()})
        level = DiagnosticStatus.OK
        if c.drops:
            level = DiagnosticStatus.WARN
        if c.errors:
            level = DiagnosticStatus.ERROR
        status = DiagnosticStatus(level=level, name=self.get_fully_qualified_name(),
                                  message=c.last_error or ("ok" if self.is_ready else "waiting for peers"),
                                  hardware_id=self.NAME,
                                  values=[KeyValue(key=k, value=v) for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(max(self.now_ns(), 0), 1_000_000_000)
        self._diag_pub.publish(msg)

    def now_ns(self) -> int:
        """Current (simulated) time in ns, used to stamp /diagnostics."""
        return self.get_clock().now().nanoseconds

    def input_count(self) -> int:
        """Messages received so far, buffered ones included (idle detection of :meth:`drain`)."""
        return sum(self.counters.received.values())

    def drain(self, executor: Any, idle: float = 0.3, limit: float = 5.0) -> None:
        """Spin until no input arrived for ``idle`` s of wall time (at most ``limit`` s)."""
        from rclpy.task import Future
        never = Future()
        end = time.monotonic() + limit
        seen, quiet_since = self.input_count(), time.monotonic()
        while self.context.ok() and time.monotonic() < end:
            executor.spin_until_future_complete(never, timeout_sec=0.05)
            n = self.input_count()
            if n != seen:
                seen, quiet_since = n, time.monotonic()
            elif time.monotonic() - quiet_since >= idle:
                break

    def finish(self) -> None:
        """Process buffered input and publish what is still held (context alive)."""

    def on_stop(self, executor: Any) -> None:
        """First SIGINT/SIGTERM, context still alive: :meth:`drain`, then :meth:`finish`.

        ``bringup`` stops producers first, so what a node publishes here reaches
        the nodes downstream (and the recorder, stopped last) before they stop.
        """
        self.drain(executor)
        self.finish()

    def wait_acked(self, publishers: Sequence[Any], timeout: float = 2.0) -> None:
        """Wait (bounded) until every subscriber acknowledged what ``publishers`` sent."""
        from rclpy.duration import Duration
        for pub in publishers:
            pub.wait_for_all_acked(Duration(seconds=timeout))

    def on_shutdown(self) -> None:
        """Called once after spinning stops (context may be shut down: do not publish)."""


# --------------------------------------------------------------------------- main
def make_executor() -> Any:
    """``rclpy.experimental.EventsExecutor`` (5-10x faster), else ``SingleThreadedExecutor``."""
    try:
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    except Exception:
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor()


DDS_PROFILE_ENV = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
DDS_HEARTBEAT_NS = 50_000_000
"""Heartbeat period of the reliable DDS writers (ns; Fast DDS default 3 s).

When a burst of samples overflows a reader's transport buffer, the lost samples are
repaired after the writer's next heartbeat, or at once when newer samples reveal the
gap. Under flow control nothing newer comes (plate_sim waits for the stalled reader),
so with the default each such loss stalled the whole graph for up to 3 s (measured:
gaps of 0.1-2.3 s in the encoder's progress at R = 0; gone at 50 ms)."""

_DDS_PROFILE = f"""<?xml version="1.0" encoding="UTF-8" ?>
<!-- written by shear_cell.nodes.common: reliable writers heartbeat every
     {DDS_HEARTBEAT_NS / 1e6:g} ms (Fast DDS default 3 s), see DDS_HEARTBEAT_NS -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="shear_cell_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>{DDS_HEARTBEAT_NS}</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
"""


def dds_profile_file() -> str:
    """Path of the Fast DDS XML profile of the graph (written once to the temp directory)."""
    import hashlib
    import tempfile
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
    try:
        os.environ[DDS_PROFILE_ENV[0]] = dds_profile_file()
    except OSError:  # read-only temp directory: keep the DDS defaults
        pass


PROFILE_ENV = "SHEAR_CELL_PROFILE"
"""Environment variable: a directory; each node then runs under cProfile and writes
``<dir>/<node>.prof`` at exit (``python -m pstats``), for bench/bench_graph.py."""


def _profiler(name: str) -> Any:
    """A running ``cProfile.Profile`` (with ``out_path``) when $SHEAR_CELL_PROFILE is set."""
    out = os.environ.get(PROFILE_ENV)
    if not out:
        return None
    import cProfile
    os.makedirs(out, exist_ok=True)
    prof = cProfile.Profile(time.process_time)  # CPU, not wall: waiting is not cost
    prof.out_path = os.path.join(out, f"{name}.prof")
    prof.enable()
    return prof


SPIN_SLICE = 0.1
"""Wall seconds per executor call of :func:`run` (the latency of a SIGINT/SIGTERM)."""


class _StopRequest:
    """SIGINT/SIGTERM handler: the first signal asks the spin loop to stop (the node then
    delivers what is pending, :meth:`ShearCellNode.on_stop`); a second one interrupts."""

    def __init__(self) -> None:
        import signal
        self.signum: int | None = None
        self._previous = {s: signal.signal(s, self._handle) for s in (signal.SIGINT, signal.SIGTERM)}

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signum is not None:
            raise KeyboardInterrupt
        self.signum = signum

    def restore(self) -> None:
        import signal
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def run(node_cls: type[ShearCellNode], argv: Sequence[str] | None = None) -> int:
    """Run one node until SIGINT/SIGTERM; return the process exit code.

    ``-h``/``--help`` (before any ``--ros-args``) prints the node's topics and
    parameters and returns 0 without initialising rclpy.

    Signals are handled here, not by rclpy (``SignalHandlerOptions.NO``): on
    the first SIGINT/SIGTERM the spin loop ends, the node's
    :meth:`ShearCellNode.on_stop` runs with the context still alive (it drains
    its input and publishes what it still holds, e.g. the torque estimator's
    last ``window // 2`` samples), then the node is destroyed. A second signal
    interrupts at once.
    """
    argv = list(sys.argv if argv is None else argv)
    user = argv[1:argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    if "-h" in user or "--help" in user:
        summary = node_cls.SUMMARY or sys.modules[node_cls.__module__].__doc__ or ""
        print(help_text(node_cls.NAME, node_cls.PARAMS, summary))
        return 0
    if user:
        print(f"{node_cls.NAME}: unexpected arguments {user} (see -h)", file=sys.stderr)
        return 2
    import rclpy
    from rclpy.exceptions import InvalidParameterValueException
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions
    from rclpy.task import Future
    use_dds_profile()
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = _StopRequest()
    node = None
    code = 0
    profiler = _profiler(node_cls.NAME)
    try:
        node = node_cls()
        executor = make_executor()
        executor.add_node(node)
        # One executor call handles every event of a SPIN_SLICE (spin_once would return to
        # Python after each message); the never-done future only bounds the call's duration.
        never = Future()
        while node.context.ok() and stop.signum is None:
            executor.spin_until_future_complete(never, timeout_sec=SPIN_SLICE)
        if stop.signum is not None and node.context.ok():
            node.on_stop(executor)
        code = getattr(node, "exit_code", 0)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = getattr(node, "exit_code", 0) if node is not None else 0
    except (ValueError, ShearCellError, InvalidParameterValueException) as err:
        # bad parameters (out of range, rejected), scene or bag path at start-up
        print(f"{node_cls.NAME}: error: {err}", file=sys.stderr)
        code = 2
    finally:
        if profiler is not None:
            profiler.disable()
            profiler.dump_stats(profiler.out_path)
        if node is not None:
            print(f"{node_cls.NAME}: {time.process_time():.2f} s of CPU time", flush=True)
            try:
                node.on_shutdown()
            finally:
                node.destroy_polled()
                node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        stop.restore()
    return code
