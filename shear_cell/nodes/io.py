"""Message I/O of the nodes: QoS from the contract, raw publishing, batched raw input.

- :func:`qos_profile`: the ``QoSProfile`` of a named profile of
  ``msg_docs/topics.yaml``, so endpoints cannot drift from the documentation;
- :func:`publish_raw`: serialized messages through one handle lock;
- :class:`PolledSubscription`: a raw subscription no executor dispatches,
  taken in batches (~2 us per message instead of one executor callback);
- :class:`BatchedInput`: the one high-rate input helper of the nodes
  (encoder, torque_estimator, statistics, recorder). It owns the buffer of
  serialized messages, the polled subscription and its fallback (a raw
  callback subscription when polling is off or rclpy's internals refuse),
  the message count, and the decoding of header stamps.
"""
from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from rclpy.type_support import check_is_valid_msg_type

from shear_cell.recording import topics
from shear_cell.stamps import raw_stamps_ns

__all__ = ["BatchedInput", "PolledSubscription", "msg_class", "publish_raw", "qos_profile"]

_RELIABILITY = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}
_DURABILITY = {"volatile": DurabilityPolicy.VOLATILE, "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}
_HISTORY = {"keep_last": HistoryPolicy.KEEP_LAST, "keep_all": HistoryPolicy.KEEP_ALL}


def qos_profile(name: str) -> QoSProfile:
    """``rclpy.qos.QoSProfile`` of a named profile of the contract."""
    p = topics.qos(name)
    return QoSProfile(  # type: ignore[no-untyped-call]  # rclpy: QoSProfile.__init__ is unannotated
        reliability=_RELIABILITY[p.reliability], durability=_DURABILITY[p.durability],
        history=_HISTORY[p.history], depth=int(p.depth))


def msg_class(type_name: str) -> Any:
    """Python message class of ``pkg/msg/Type``."""
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def publish_raw(publisher: Publisher, cdrs: Sequence[bytes]) -> int:
    """Publish serialized messages through one handle lock (no per-message type checks)."""
    impl = publisher.handle
    with impl:
        send = impl.publish_raw
        for cdr in cdrs:
            send(cdr)
    return len(cdrs)


class PolledSubscription:
    """A raw subscription that no executor dispatches: the node takes its messages in batches.

    It belongs to the node like any subscription (the ROS graph shows it; QoS,
    remapping and matching are the same), but costs ~2 us per message taken
    instead of one executor callback per message. The messages wait in the
    reader's history (its QoS depth) until :meth:`take` is called, so the node
    must poll at least as fast as the flow control lets the history fill.
    """

    def __init__(self, node: Node, topic: str, msg_type: Any, qos: QoSProfile) -> None:
        check_is_valid_msg_type(msg_type)  # type: ignore[no-untyped-call]  # rclpy: unannotated; imports the type support
        c_qos = qos.get_c_qos_profile()  # type: ignore[no-untyped-call]  # rclpy: unannotated
        with node.handle:
            self._impl = _rclpy.Subscription(node.handle, msg_type, topic, c_qos)
        self.msg_type = msg_type

    @property
    def topic_name(self) -> str:
        """Fully qualified (resolved, remapped) topic name."""
        name: str = self._impl.get_topic_name()
        return name

    def get_publisher_count(self) -> int:
        """Matched publishers."""
        count: int = self._impl.get_publisher_count()
        return count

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


class BatchedInput:
    """High-rate raw input of one topic, handed to the node in batches.

    With ``poll`` the messages wait in a :class:`PolledSubscription` until
    :meth:`take`; otherwise (or when rclpy's internals refuse a polled
    subscription) a raw callback subscription appends each message to the
    buffer and calls ``on_full`` once ``batch`` messages are waiting.
    :meth:`take` returns everything buffered, oldest first, and counts it in
    :attr:`received`.

    Parameters
    ----------
    node : rclpy.node.Node
        Owner.
    topic : str
        Topic name (relative names resolve under the node's namespace).
    msg_type : type
        Message class (for the type support).
    qos : QoSProfile
        Subscriber QoS.
    poll : bool
        Take from the reader's history (True) or by callbacks.
    batch : int
        Callback mode: call ``on_full`` when this many messages are buffered.
    on_full : callable
        Callback mode: the node's processing step.
    warn : callable
        Where to say that polling fell back to callbacks (the node's logger).
    """

    def __init__(self, node: Node, topic: str, msg_type: Any, qos: QoSProfile, *, poll: bool,
                 batch: int, on_full: Callable[[], None], warn: Callable[[str], object] = print) -> None:
        self.topic = topic
        self.received = 0
        self._buf: list[bytes] = []
        self._batch = int(batch)
        self._on_full = on_full
        self._polled: PolledSubscription | None = None
        self._sub: Subscription | None = None
        if poll:
            try:
                self._polled = PolledSubscription(node, topic, msg_type, qos)
            except Exception as err:  # rclpy internals changed: a callback does the same job
                warn(f"{topic}: polled subscription failed ({err}); using a callback")
        if self._polled is None:
            self._sub = node.create_subscription(msg_type, topic, self._on_message, qos, raw=True)

    @property
    def polled(self) -> bool:
        """True when the input is taken from the reader's history (no callbacks)."""
        return self._polled is not None

    @property
    def topic_name(self) -> str:
        """Fully qualified (resolved, remapped) topic name."""
        if self._polled is not None:
            return self._polled.topic_name
        assert self._sub is not None
        name: str = self._sub.topic_name
        return name

    def get_publisher_count(self) -> int:
        """Matched publishers."""
        if self._polled is not None:
            return self._polled.get_publisher_count()
        assert self._sub is not None
        return self._sub.get_publisher_count()

    def _on_message(self, cdr: bytes) -> None:
        self._buf.append(cdr)
        if len(self._buf) >= self._batch:
            self._on_full()

    def pending(self) -> int:
        """Messages received by callback and not taken yet."""
        return len(self._buf)

    def take(self) -> list[bytes]:
        """Every waiting message (oldest first); counted in :attr:`received`."""
        out, self._buf = self._buf, []
        if self._polled is not None:
            out.extend(self._polled.take())
        self.received += len(out)
        return out

    @staticmethod
    def stamps(cdrs: Sequence[bytes]) -> NDArray[np.int64]:
        """Header stamps (ns) of serialized messages whose first field is a header."""
        return raw_stamps_ns(cdrs)

    def destroy(self) -> None:
        """Release a polled subscription (callback subscriptions go with the node)."""
        if self._polled is not None:
            self._polled.destroy()
