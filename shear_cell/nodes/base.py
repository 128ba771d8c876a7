"""The base class of every shear_cell node: parameters, contract endpoints, readiness, diagnostics.

Every node of :mod:`shear_cell.nodes` is a :class:`ShearCellNode`, a thin
adapter that maps parameters and messages onto the pure core:

- parameters declared from one table of :class:`~shear_cell.nodes.params.Param`
  per node (descriptors with ranges, read-only flags); a value is checked
  by ``Param.check`` and the node's :meth:`~ShearCellNode.validate`, which
  raise :class:`~shear_cell.errors.ParameterError`: at start-up the process
  exits with code 2 and the message, a live change is rejected with it as
  the reason; accepted live changes go to :meth:`~ShearCellNode.apply`;
- endpoints of contract topics only (type and QoS from
  ``msg_docs/topics.yaml``); relative names resolve under the node's
  namespace, so ``-r __ns:=/cell2`` moves the whole cell;
- readiness: the node is ready once each of its endpoints is matched with
  the nodes of its cell that the contract names (``graph_nodes``) and its
  own start-up conditions hold (:meth:`~ShearCellNode.ready_extra`, e.g.
  the latched scene). Until then it says what it waits for at start-up and
  every ``wait_log_period``;
- ``shear_cell/progress``: flow-control reports (:mod:`shear_cell.nodes.flow`)
  keyed by the fully qualified node name, and a heartbeat;
- ``/diagnostics`` at 1 Hz of wall time: message rates and counts, drops,
  unusable input per reason, errors (each logged once per kind, then
  throttled).
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.duration import Duration
from rclpy.executors import Executor
from rclpy.impl.rcutils_logger import RcutilsLogger
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription
from rclpy.task import Future
from std_msgs.msg import Header, String

from shear_cell.errors import ParameterError
from shear_cell.nodes.decode import ReasonLog
from shear_cell.nodes.flow import HEARTBEAT, READY_NS
from shear_cell.nodes.io import BatchedInput, PolledSubscription, msg_class, qos_profile
from shear_cell.nodes.params import COMMON_PARAMS, Param
from shear_cell.nodes.stopping import StopRequest
from shear_cell.recording import topics
from shear_cell.scenes import scene_from_yaml
from shear_cell.stamps import NS_PER_S

__all__ = ["Counters", "ShearCellNode"]

PROGRESS = "shear_cell/progress"
DIAGNOSTICS = "/diagnostics"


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

    def rates(self, received: dict[str, int]) -> dict[str, float]:
        """Message rates (Hz of wall time) since the previous call, per 'rx topic'/'tx topic'."""
        now = time.monotonic()
        dt = max(now - self._prev_wall, 1e-9)
        cur = {f"rx {k}": v for k, v in received.items()}
        cur.update({f"tx {k}": v for k, v in self.sent.items()})
        out = {k: (v - self._prev.get(k, 0)) / dt for k, v in cur.items()}
        self._prev, self._prev_wall = cur, now
        return out


@dataclass(frozen=True)
class _Endpoint:
    role: str            # 'producers' (a publisher) or 'consumers' (a subscription)
    spec: topics.TopicSpec
    handle: Any          # Publisher, Subscription, PolledSubscription or BatchedInput


class ShearCellNode(Node):
    """Base class of the shear_cell nodes (see the module docstring).

    Subclasses set ``NAME``, ``PARAMS`` and ``SUMMARY``, call
    ``super().__init__()``, create their endpoints with :meth:`publisher`,
    :meth:`subscription` and :meth:`batched_input`, and may override
    :meth:`validate` (cross-parameter checks), :meth:`apply` (live changes),
    :meth:`ready_extra`, :meth:`on_ready`, :meth:`diagnostic_values`,
    :meth:`extra_statuses`, :meth:`finish` and :meth:`on_shutdown`.
    """

    NAME: ClassVar[str] = "node"
    PARAMS: ClassVar[tuple[Param, ...]] = ()
    SUMMARY: ClassVar[str] = ""

    exit_code: int = 0
    """Process exit code once the node stops (plate_sim: 3 when a peer was lost)."""

    stop_request: StopRequest | None = None
    """Set by :func:`shear_cell.nodes.entry.run`: the process's stop signals (see :attr:`hurry`)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(self.NAME, **kwargs)
        self.log: RcutilsLogger = self.get_logger()  # type: ignore[no-untyped-call]  # rclpy: unannotated
        self.fqn = self.get_fully_qualified_name()
        self.counters = Counters()
        self.unusable = ReasonLog()
        self._error_logged: dict[str, float] = {}
        self._table = {p.name: p for p in self.PARAMS + COMMON_PARAMS}
        self.p: dict[str, Any] = {}
        for spec in self._table.values():
            value = self.declare_parameter(spec.name, spec.default, spec.descriptor()).value
            spec.check(value)
            self.p[spec.name] = value
        self.validate(dict(self.p))
        self._internal_set = False
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)
        self.graph = [str(n) for n in self.p["graph_nodes"]]
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._endpoints: list[_Endpoint] = []
        self._inputs: list[BatchedInput] = []
        self._diag_pub = self.publisher(DIAGNOSTICS, DiagnosticArray, count=False)
        self._progress_pub: Publisher | None = None
        if any(t.name == PROGRESS for t in topics.topics_of(self.NAME, "producers")):
            self._progress_pub = self.publisher(PROGRESS, Header, count=False)
        self._progress_ns: int | None = None
        self._progress_sent: int | None = None
        self._progress_wall = 0.0
        self._wait_logged = -math.inf
        self._clock_seen = False
        self.is_ready = False
        self.create_timer(self.p["diagnostics_period"], self._publish_diagnostics, clock=self._wall)
        self.create_timer(self.p["progress_period"], self._tick_progress, clock=self._wall)

    # -- logging (rclpy's logger methods are unannotated: typed once here) ---------------------
    def log_info(self, text: str) -> None:
        """Log at INFO."""
        self.log.info(text)  # type: ignore[no-untyped-call]  # rclpy: unannotated

    def log_warning(self, text: str) -> None:
        """Log at WARN."""
        self.log.warning(text)  # type: ignore[no-untyped-call]  # rclpy: unannotated

    def log_error(self, text: str) -> None:
        """Log at ERROR (see :meth:`error` to count it on /diagnostics too)."""
        self.log.error(text)  # type: ignore[no-untyped-call]  # rclpy: unannotated

    # -- parameters ----------------------------------------------------------------------
    def validate(self, values: dict[str, Any]) -> None:
        """Cross-parameter check of the would-be values; raise :class:`ParameterError` to refuse."""

    def apply(self, changed: dict[str, Any]) -> None:
        """Apply accepted live parameter changes (``self.p`` is already updated)."""

    def set_internal(self, name: str, value: Any) -> None:
        """Set one of the node's own parameters from inside (shown by ``ros2 param get``; no :meth:`apply`)."""
        self._internal_set = True
        try:
            self.set_parameters([Parameter(name, value=value)])  # type: ignore[no-untyped-call]  # rclpy
        finally:
            self._internal_set = False

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        new = dict(self.p)
        try:
            for prm in params:
                spec = self._table.get(prm.name)
                if spec is None:
                    continue  # e.g. use_sim_time: handled by rclpy
                spec.check(prm.value)
                new[prm.name] = prm.value
            self.validate(new)
        except ParameterError as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True, reason="")

    def _post_set(self, params: list[Parameter]) -> None:
        changed = {p.name: p.value for p in params if p.name in self._table}
        if not changed or not hasattr(self, "p"):
            return
        self.p.update(changed)
        if self._internal_set:
            return
        try:
            self.apply(changed)
        except Exception as err:
            self.error(f"applying {changed}: {err}")

    # -- endpoints -----------------------------------------------------------------------
    def _spec(self, name: str, role: str) -> topics.TopicSpec:
        spec = topics.topic(name)
        if self.NAME not in getattr(spec, role):
            raise ParameterError("topic", name, f"a topic of msg_docs/topics.yaml with {self.NAME} among its {role}")
        return spec

    def _subscriber_qos(self, spec: topics.TopicSpec, qos: str | None) -> str:
        name = qos or spec.subscriber_qos[0]
        if name not in spec.subscriber_qos:
            raise ParameterError("qos", name, f"a subscriber QoS of {spec.name}: {list(spec.subscriber_qos)}")
        return name

    def publisher(self, name: str, msg_type: Any = None, *, count: bool = True) -> Publisher:
        """Publisher of a contract topic (type and QoS from topics.yaml)."""
        spec = self._spec(name, "producers")
        pub = self.create_publisher(msg_type or msg_class(spec.type), spec.name, qos_profile(spec.qos))
        self._endpoints.append(_Endpoint("producers", spec, pub))
        if count:
            self.counters.sent.setdefault(spec.name, 0)
        return pub

    def subscription(self, name: str, callback: Callable[[Any], None], *, raw: bool = False,
                     msg_type: Any = None, qos: str | None = None) -> Subscription:
        """Subscription of a contract topic (type and QoS from topics.yaml); the callback counts."""
        spec = self._spec(name, "consumers")
        profile = qos_profile(self._subscriber_qos(spec, qos))
        self.counters.received.setdefault(spec.name, 0)

        def counted(msg: Any) -> None:
            self.counters.received[spec.name] += 1
            callback(msg)

        sub = self.create_subscription(msg_type or msg_class(spec.type), spec.name, counted, profile, raw=raw)
        self._endpoints.append(_Endpoint("consumers", spec, sub))
        return sub

    def batched_input(self, name: str, on_full: Callable[[], None], *, qos: str | None = None,
                      poll: bool | None = None, batch: int | None = None) -> BatchedInput:
        """High-rate input of a contract topic (:class:`~shear_cell.nodes.io.BatchedInput`).

        ``poll`` and ``batch`` default to the node's ``poll`` / ``batch`` parameters.
        """
        spec = self._spec(name, "consumers")
        inp = BatchedInput(self, spec.name, msg_class(spec.type), qos_profile(self._subscriber_qos(spec, qos)),
                           poll=bool(self.p.get("poll", False) if poll is None else poll),
                           batch=int(self.p.get("batch", 100) if batch is None else batch),
                           on_full=on_full, warn=self.log_warning)
        self._endpoints.append(_Endpoint("consumers", spec, inp))
        self._inputs.append(inp)
        return inp

    def skip(self, topic: str, unusable: dict[str, int], expected: str) -> None:
        """Count input messages that cannot be used (per reason); log each reason once, then throttled."""
        now = time.monotonic()
        for reason, n in unusable.items():
            line = self.unusable.add(f"{topic}: {reason}", n, now)
            if line is not None:
                self.log_warning(f"{line}; expected {expected}")

    def await_scene(self, configure: Callable[[Any, int | None], None]) -> None:
        """Subscribe to the latched ``shear_cell/scene``; call ``configure(scene, seed)`` with the first
        resolved scene (later copies are counted and ignored). :attr:`configured` is True once that
        call has returned."""
        self.configured = False

        def on_scene(msg: String) -> None:
            if self.configured:
                return
            configure(*scene_from_yaml(msg.data))
            self.configured = True

        self.subscription("shear_cell/scene", on_scene, msg_type=String)

    def destroy_inputs(self) -> None:
        """Release the polled subscriptions (before the node is destroyed)."""
        for ep in self._endpoints:
            if isinstance(ep.handle, (BatchedInput, PolledSubscription)):
                ep.handle.destroy()

    def received(self) -> dict[str, int]:
        """Messages received per topic (contract name), batched inputs included."""
        out = dict(self.counters.received)
        for inp in self._inputs:
            out[inp.topic] = inp.received
        return out

    def undeclared_overrides(self) -> dict[str, Any]:
        """Parameters given to the node (command line, parameter files) that it does not declare.

        rclpy ignores them silently; :func:`shear_cell.nodes.entry.run` refuses
        those of the command line and warns about those of files.
        """
        overrides: dict[str, Parameter] = getattr(self, "_parameter_overrides", {})
        return {name: prm.value for name, prm in overrides.items() if not self.has_parameter(name)}

    def input_count(self) -> int:
        """Messages received so far, buffered ones included (idle detection of :meth:`drain`)."""
        return sum(self.received().values()) + sum(inp.pending() for inp in self._inputs)

    # -- readiness, progress, diagnostics ---------------------------------------------------
    def ready_extra(self) -> list[str]:
        """Node-specific start-up conditions still awaited (e.g. the latched scene); [] = none."""
        return []

    def unmatched(self) -> list[str]:
        """Endpoints not yet matched with the nodes of the cell the contract names."""
        missing = []
        for ep in self._endpoints:
            if ep.spec.name in (PROGRESS, DIAGNOSTICS):
                continue
            if ep.role == "producers":
                want = topics.expected_peers(self.NAME, ep.spec.name, "consumers", self.graph)
                have = ep.handle.get_subscription_count()
                what = "subscriber"
            else:
                want = topics.expected_peers(self.NAME, ep.spec.name, "producers", self.graph)
                have = ep.handle.get_publisher_count()
                what = "publisher"
            if have < len(want):
                missing.append(f"{what}s of {ep.handle.topic_name} ({', '.join(want)}; {have}/{len(want)} matched)")
        return missing

    def waiting_for(self) -> list[str]:
        """What the node still waits for before it is ready."""
        return self.unmatched() + self.ready_extra()

    def clock_note(self) -> list[str]:
        """``/clock`` not seen yet although the node follows simulated time."""
        if self._clock_seen:
            return []
        if self.get_parameter("use_sim_time").value and self.get_clock().now().nanoseconds == 0:
            return ["the first /clock message (use_sim_time is true: the cell's plate_sim publishes it)"]
        self._clock_seen = True
        return []

    def _log_waiting(self, what: Sequence[str]) -> None:
        now = time.monotonic()
        if what and now - self._wait_logged >= self.p["wait_log_period"]:
            self._wait_logged = now
            self.log_info("waiting for: " + "; ".join(what))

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
        if not self.context.ok():   # shut down by a callback of this executor batch
            return
        if not self.is_ready:
            waiting = self.waiting_for()
            if waiting:
                self._log_waiting(waiting + self.clock_note())
                return
            self.is_ready = True
            self.log_info("ready: all endpoints matched")
            self._wait_logged = time.monotonic()
            if self._progress_ns is None:
                self._progress_ns = READY_NS
            self.on_ready()
        else:
            self._log_waiting(self.clock_note())
        if self._progress_pub is None or self._progress_ns is None:
            return
        now = time.monotonic()
        # publish on change, and re-send every HEARTBEAT s: plate_sim's supervision hears that
        # the node is alive, and late joiners do not always get the transient-local sample
        if self._progress_ns == self._progress_sent and now - self._progress_wall < HEARTBEAT:
            return
        self._progress_wall = now
        t = self._progress_ns
        msg = Header(frame_id=self.fqn)
        msg.stamp.sec, msg.stamp.nanosec = divmod(t, NS_PER_S)
        self._progress_pub.publish(msg)
        self._progress_sent = t

    def on_ready(self) -> None:
        """Called once when every endpoint is matched."""

    def error(self, text: str, key: str | None = None) -> None:
        """Record an error (counted, shown on /diagnostics; logged once per ``key``, then every 10 s)."""
        self.counters.errors += 1
        self.counters.last_error = text
        key = key or text
        now = time.monotonic()
        if now - self._error_logged.get(key, -math.inf) >= 10.0:
            self._error_logged[key] = now
            self.log_error(text)

    def diagnostic_values(self) -> dict[str, Any]:
        """Node-specific key/values for /diagnostics."""
        return {}

    def extra_statuses(self) -> list[DiagnosticStatus]:
        """Further statuses for /diagnostics (plate_sim: its missing peers)."""
        return []

    def _publish_diagnostics(self) -> None:
        if not self.context.ok():   # shut down by a callback of this executor batch
            return
        c = self.counters
        received = self.received()
        values = {f"rate {k} (Hz)": f"{v:.1f}" for k, v in c.rates(received).items()}
        values.update({f"count rx {k}": str(v) for k, v in received.items()})
        values.update({f"count tx {k}": str(v) for k, v in c.sent.items()})
        values.update({f"unusable {k}": str(v) for k, v in self.unusable.counts.items()})
        values.update({"drops": str(c.drops), "unusable": str(self.unusable.total), "errors": str(c.errors),
                       "last_error": c.last_error, "ready": str(self.is_ready)})
        values.update({k: str(v) for k, v in self.diagnostic_values().items()})
        level = DiagnosticStatus.OK
        if c.drops or self.unusable.total:
            level = DiagnosticStatus.WARN
        if c.errors:
            level = DiagnosticStatus.ERROR
        message = c.last_error or ("ok" if self.is_ready else "waiting for: " + "; ".join(self.waiting_for()))
        status = DiagnosticStatus(level=level, name=self.fqn, message=message, hardware_id=self.NAME,
                                  values=[KeyValue(key=k, value=v) for k, v in values.items()])
        msg = DiagnosticArray(status=[status, *self.extra_statuses()])
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(max(self.now_ns(), 0), NS_PER_S)
        self._diag_pub.publish(msg)

    def now_ns(self) -> int:
        """Current time of the node's clock in ns, used to stamp /diagnostics."""
        ns: int = self.get_clock().now().nanoseconds
        return ns

    # -- stopping ----------------------------------------------------------------------------
    @property
    def hurry(self) -> bool:
        """A second stop signal came: end every wait of the stop at once."""
        return self.stop_request is not None and self.stop_request.hurry

    def drain_inputs(self) -> list[BatchedInput]:
        """Inputs whose producers :meth:`drain` waits for (default: the high-rate batched inputs)."""
        return list(self._inputs)

    def upstream(self) -> int:
        """Publishers still matched on :meth:`drain_inputs` (producers that have not exited yet)."""
        return sum(inp.get_publisher_count() for inp in self.drain_inputs())

    def drain(self, executor: Executor, idle: float = 0.3, alive_idle: float = 2.0, limit: float = 10.0) -> None:
        """Spin until the input is complete: the producers are gone and nothing arrived for ``idle`` s.

        The producers upstream deliver what they still hold when they stop
        (e.g. the estimator's last ``window // 2`` samples) and exit after
        their subscribers acknowledged it, so once none is matched any more
        and the input has been quiet for ``idle`` s of wall time, everything
        is in. That holds whatever order the nodes are stopped in (bringup
        stops producers first; ``ros2 launch``, a terminal's Ctrl-C to a
        process group or the death of bringup stop them all at once, and
        then up to ``max_lead`` of data is still in flight). With producers
        still matched, ``alive_idle`` s of quiet input end the drain; with
        producers that keep publishing (only this node was asked to stop),
        ``limit`` does; a second stop signal (:attr:`hurry`) ends it at once.
        """
        never = Future()  # type: ignore[no-untyped-call]  # rclpy: unannotated
        start = time.monotonic()
        seen, quiet_since = self.input_count(), start
        said = False
        while self.context.ok() and not self.hurry and time.monotonic() - start < limit:
            executor.spin_until_future_complete(never, timeout_sec=0.05)
            n, now = self.input_count(), time.monotonic()
            if n != seen:
                seen, quiet_since = n, now
            quiet = now - quiet_since
            upstream = self.upstream()
            if quiet >= alive_idle or (quiet >= idle and upstream == 0):
                break
            if not said and upstream and now - start >= alive_idle:
                said = True
                self.log_info(f"stopping: {upstream} producer(s) of the input still publish; waiting at most "
                              f"{limit - (now - start):.0f} s more for them to stop (stop again to skip)")

    def finish(self) -> None:
        """Process buffered input and publish what is still held (context alive)."""

    def on_stop(self, executor: Executor) -> None:
        """First SIGINT/SIGTERM, context still alive: :meth:`drain`, then :meth:`finish`.

        What a node publishes here reaches the nodes downstream (and the
        recorder) before they stop: they wait for their producers to exit
        (:meth:`drain`), and each producer waits until its subscribers
        acknowledged its last messages (:meth:`wait_acked`).
        """
        self.drain(executor)
        self.finish()

    def wait_acked(self, publishers: Sequence[Publisher | None], timeout: float = 2.0) -> None:
        """Wait (bounded, and not after a second stop signal) until every subscriber acknowledged
        what ``publishers`` sent."""
        end = time.monotonic() + timeout
        for pub in publishers:
            while pub is not None and not self.hurry:
                left = end - time.monotonic()
                if left <= 0 or pub.wait_for_all_acked(Duration(seconds=min(left, 0.1))):
                    break

    def on_shutdown(self) -> None:
        """Called once after spinning stops (context may be shut down: do not publish)."""
