"""Decoding the nodes' inputs from serialized messages: fast templates, general fallback (pure).

A foreign driver publishes standard messages laid out its own way: other
joint names or order, a ``frame_id``, velocities filled. The decoders here
accept any such message and find the values by name:

- **fast path**: a batch is parsed as a numpy view over a CDR template
  (:class:`shear_cell.recording.messages.CdrLayout`, ~0.2 us per message).
  The package's own layout is known from the start; the layout of a
  foreign stream is learned from its first message, so a steady foreign
  stream is decoded as fast as the package's own;
- **general path**: a message no known template fits is deserialized
  (rclpy's ``deserialize_message`` in the nodes, the rosbags typestore
  otherwise) and its values looked up by name;
- a message that cannot be used (wrong type, a joint missing, a position
  missing, a non-finite value, a stamp not after the previous one) is
  counted per reason (:class:`ReasonLog`), never passed on.

No rclpy import: the deserializer is a parameter; tests run these on bytes.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shear_cell.errors import ParameterError
from shear_cell.recording import messages
from shear_cell.recording.messages import CdrLayout

__all__ = ["Batch", "JointStateDecoder", "ReasonLog", "StampJoin", "StampedVectorDecoder", "median_rate"]

Deserializer = Callable[[bytes], Any]
Extractor = Callable[[NDArray[Any]], NDArray[np.float64]]

MAX_LAYOUTS = 8
"""Templates a decoder keeps (its own plus learned foreign layouts)."""


@dataclass
class ReasonLog:
    """Unusable messages counted per reason; says when a reason is due to be logged.

    A reason is logged the first time it occurs and then at most once per
    ``period`` seconds (with the count since the last line), never once per
    message.
    """

    period: float = 10.0
    counts: dict[str, int] = field(default_factory=dict)
    _logged_at: dict[str, float] = field(default_factory=dict)
    _since: dict[str, int] = field(default_factory=dict)

    @property
    def total(self) -> int:
        """Unusable messages so far."""
        return sum(self.counts.values())

    def add(self, reason: str, n: int, now: float) -> str | None:
        """Count ``n`` messages unusable for ``reason`` at time ``now`` (s); return a log line when due."""
        if n <= 0:
            return None
        self.counts[reason] = self.counts.get(reason, 0) + n
        self._since[reason] = self._since.get(reason, 0) + n
        last = self._logged_at.get(reason)
        if last is not None and now - last < self.period:
            return None
        self._logged_at[reason] = now
        since, self._since[reason] = self._since[reason], 0
        total = self.counts[reason]
        more = "" if last is None else f" ({since} since the last report, {total} in all)"
        return f"{since} message(s) skipped: {reason}{more}"


@dataclass(frozen=True)
class Batch:
    """Decoded messages of one batch, in arrival order.

    Attributes
    ----------
    t_ns : ndarray of int64, shape (m,)
        Header stamps (ns), strictly increasing.
    values : ndarray of float64, shape (m, k)
        The requested values (e.g. joint positions in rad, in the decoder's order).
    unusable : dict of str to int
        Messages of the batch left out, per reason.
    """

    t_ns: NDArray[np.int64]
    values: NDArray[np.float64]
    unusable: dict[str, int]

    def __len__(self) -> int:
        return int(self.t_ns.size)


class _TemplateDecoder:
    """Known templates first (fast), then the general path, which learns the template it saw."""

    width: int

    def __init__(self, width: int, deserialize: Deserializer) -> None:
        self.width = width
        self._deserialize = deserialize
        self._layouts: list[tuple[CdrLayout, Extractor]] = []
        self._last_ns: int | None = None
        self.fast = 0
        """Messages decoded by a template."""
        self.general = 0
        """Messages decoded by the general path."""

    def _add_layout(self, layout: CdrLayout, extract: Extractor) -> None:
        if len(self._layouts) < MAX_LAYOUTS and all(lay is not layout for lay, _ in self._layouts):
            self._layouts.append((layout, extract))

    def _general(self, raw: bytes) -> tuple[int, NDArray[np.float64]] | str:
        raise NotImplementedError

    def decode(self, raws: Sequence[bytes]) -> Batch:
        """Decode a batch (arrival order); unusable messages are counted, not returned."""
        n = len(raws)
        t = np.zeros(n, dtype=np.int64)
        vals = np.zeros((n, self.width))
        good = np.zeros(n, dtype=bool)
        rest = np.arange(n)
        hits = [0] * len(self._layouts)
        tried = 0
        unusable: dict[str, int] = {}
        while rest.size:
            # every template not tried yet, then one message by the general path (which may
            # learn its template: the rest of the batch is then tried against it)
            for k in range(tried, len(self._layouts)):
                layout, extract = self._layouts[k]
                sub = raws if rest.size == n else [raws[i] for i in rest.tolist()]
                rec, ok = layout.decode(sub)
                sel = rest[ok]
                if sel.size:
                    t[sel] = rec["sec"][ok].astype(np.int64) * 1_000_000_000 + rec["nanosec"][ok].astype(np.int64)
                    vals[sel] = extract(rec[ok])
                    good[sel] = True
                    self.fast += int(sel.size)
                hits[k] += int(sel.size)
                rest = rest[~ok]
                if rest.size == 0:
                    break
            tried = len(self._layouts)
            if rest.size == 0:
                break
            i, rest = int(rest[0]), rest[1:]
            got = self._general(raws[i])
            hits += [0] * (len(self._layouts) - len(hits))
            if isinstance(got, str):
                unusable[got] = unusable.get(got, 0) + 1
                continue
            t[i], vals[i] = got
            good[i] = True
            self.general += 1
        # the template that served most goes first next time
        order = sorted(range(len(self._layouts)), key=lambda k: -hits[k])
        self._layouts = [self._layouts[k] for k in order]
        finite = np.isfinite(vals).all(axis=1)
        bad = good & ~finite
        if bad.any():
            unusable["a value is NaN or infinite"] = int(bad.sum())
        good &= finite
        t, vals = t[good], vals[good]
        if t.size:
            prev = np.maximum.accumulate(np.concatenate(
                [[self._last_ns if self._last_ns is not None else np.iinfo(np.int64).min], t]))[:-1]
            later = t > prev
            if not later.all():
                unusable["header stamp not after the previous message's"] = int((~later).sum())
                t, vals = t[later], vals[later]
            if t.size:
                self._last_ns = int(t[-1])
        return Batch(t, vals, unusable)


def _rows(rec: NDArray[Any], name: str) -> NDArray[np.float64]:
    return np.asarray(rec[name], dtype=np.float64).reshape(len(rec), -1)


class JointStateDecoder(_TemplateDecoder):
    """Positions of named joints from ``sensor_msgs/JointState`` messages, whatever their layout.

    Parameters
    ----------
    joints : sequence of str
        Joint names whose positions are wanted, in the order wanted (e.g.
        ``['motor', 'plate']``: theta_D and phi, rad).
    deserialize : callable, optional
        ``bytes -> message`` for the general path (default: the rosbags typestore).

    Notes
    -----
    Any order of the names, other joints, any ``frame_id``, velocity and
    effort present or absent: all accepted. The package's own layout (exactly
    these names, positions only, empty frame) is decoded by a template from
    the start.
    """

    def __init__(self, joints: Sequence[str], deserialize: Deserializer | None = None) -> None:
        joints = tuple(str(j) for j in joints)
        if not joints or len(set(joints)) != len(joints) or not all(joints):
            raise ParameterError("joint_names", list(joints), "distinct, non-empty joint names")
        super().__init__(len(joints), deserialize or (lambda raw: messages.deserialize(raw, messages.JOINT_STATE)))
        self.joints = joints
        own = np.arange(len(joints))
        self._add_layout(messages.joint_state_layout(joints, len(joints), 0, 0), self._extractor(own))

    @property
    def expected(self) -> str:
        """The layout this decoder accepts, for log messages."""
        return (f"a sensor_msgs/msg/JointState whose name lists {list(self.joints)} (any order, other "
                "joints allowed; parameter joint_names) with a position (rad) for each, velocity and "
                "effort optional, header stamps increasing")

    @staticmethod
    def _extractor(index: NDArray[np.intp]) -> Extractor:
        def extract(rec: NDArray[Any]) -> NDArray[np.float64]:
            return _rows(rec, "position")[:, index]
        return extract

    def _general(self, raw: bytes) -> tuple[int, NDArray[np.float64]] | str:
        try:
            msg = self._deserialize(raw)
            names = [str(s) for s in msg.name]
            position = np.asarray(msg.position, dtype=np.float64)
            stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        except Exception:
            return "not a sensor_msgs/msg/JointState (cannot be deserialized)"
        missing = [j for j in self.joints if j not in names]
        if missing:
            return f"joint(s) {missing} not in name {names}"
        index = np.array([names.index(j) for j in self.joints], dtype=np.intp)
        if position.size <= int(index.max()):
            return f"position has {position.size} value(s) for name {names}"
        try:
            layout = messages.joint_state_layout(tuple(names), position.size, len(msg.velocity),
                                                 len(msg.effort), str(msg.header.frame_id))
            if bool(layout.decode([raw])[1][0]):
                self._add_layout(layout, self._extractor(index))
        except (ValueError, TypeError, UnicodeError):
            pass  # no template for this one: the general path keeps working
        return stamp, position[index]


_VECTOR_PARTS = {messages.WRENCH_STAMPED: ("wrench", ("force", "torque")),
                 messages.TWIST_STAMPED: ("twist", ("linear", "angular"))}


class StampedVectorDecoder(_TemplateDecoder):
    """Components of ``geometry_msgs/WrenchStamped`` or ``TwistStamped`` messages, any ``frame_id``.

    Parameters
    ----------
    msgtype : str
        ``geometry_msgs/msg/WrenchStamped`` or ``geometry_msgs/msg/TwistStamped``.
    fields : sequence of str
        Components wanted, e.g. ``['torque_z']`` or ``['angular_x', 'angular_z']``.
    frame_id : str
        The frame of the package's own messages (template known from the start).
    deserialize : callable, optional
        ``bytes -> message`` for the general path (default: the rosbags typestore).
    """

    def __init__(self, msgtype: str, fields: Sequence[str], frame_id: str = "plate",
                 deserialize: Deserializer | None = None) -> None:
        if msgtype not in _VECTOR_PARTS:
            raise ParameterError("msgtype", msgtype, f"one of {list(_VECTOR_PARTS)}")
        member, vectors = _VECTOR_PARTS[msgtype]
        for name in fields:
            vec, _, axis = name.partition("_")
            if vec not in vectors or axis not in ("x", "y", "z"):
                raise ParameterError("fields", name, f"<vector>_<axis> with vector in {list(vectors)}")
        super().__init__(len(fields), deserialize or (lambda raw: messages.deserialize(raw, msgtype)))
        self.msgtype, self.fields, self._member = msgtype, tuple(fields), member
        self._add_layout(messages.stamped_vector_layout(msgtype, frame_id), self._extract)

    @property
    def expected(self) -> str:
        """The layout this decoder accepts, for log messages."""
        return f"a {self.msgtype} (any frame_id) with increasing header stamps"

    def _extract(self, rec: NDArray[Any]) -> NDArray[np.float64]:
        return np.column_stack([np.asarray(rec[f], dtype=np.float64) for f in self.fields])

    def _general(self, raw: bytes) -> tuple[int, NDArray[np.float64]] | str:
        try:
            msg = self._deserialize(raw)
            stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
            body = getattr(msg, self._member)
            values = np.array([float(getattr(getattr(body, f.split("_")[0]), f.split("_")[1]))
                               for f in self.fields])
            frame = str(msg.header.frame_id)
        except Exception:
            return f"not a {self.msgtype} (cannot be deserialized)"
        try:
            layout = messages.stamped_vector_layout(self.msgtype, frame)
            if bool(layout.decode([raw])[1][0]):
                self._add_layout(layout, self._extract)
        except (ValueError, TypeError, UnicodeError):
            pass
        return stamp, values


class StampJoin:
    """Pairs two decoded streams by equal header stamps (e.g. torque estimate and plate velocity).

    Both streams arrive in stamp order. A sample is emitted once its stamp is
    on both sides; a sample whose stamp the other side has already passed
    without it is dropped and counted in :attr:`unmatched`.
    """

    def __init__(self, width_a: int, width_b: int) -> None:
        self._ta = np.zeros(0, dtype=np.int64)
        self._tb = np.zeros(0, dtype=np.int64)
        self._va = np.zeros((0, width_a))
        self._vb = np.zeros((0, width_b))
        self.unmatched = 0

    def pending(self) -> int:
        """Samples waiting for their partner."""
        return int(self._ta.size + self._tb.size)

    def push(self, a: Batch, b: Batch) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
        """Add decoded samples of both sides; return ``(t_ns, values_a, values_b)`` of the new pairs."""
        ta, va = np.concatenate([self._ta, a.t_ns]), np.concatenate([self._va, a.values])
        tb, vb = np.concatenate([self._tb, b.t_ns]), np.concatenate([self._vb, b.values])
        common, ia, ib = np.intersect1d(ta, tb, assume_unique=True, return_indices=True)
        # a sample older than the other side's newest stamp and without a partner never gets one
        horizon_a = tb[-1] if tb.size else np.iinfo(np.int64).min
        horizon_b = ta[-1] if ta.size else np.iinfo(np.int64).min
        keep_a = np.ones(ta.size, dtype=bool)
        keep_a[ia] = False
        keep_b = np.ones(tb.size, dtype=bool)
        keep_b[ib] = False
        lost_a = keep_a & (ta < horizon_a)
        lost_b = keep_b & (tb < horizon_b)
        self.unmatched += int(lost_a.sum() + lost_b.sum())
        keep_a &= ~lost_a
        keep_b &= ~lost_b
        self._ta, self._va = ta[keep_a], va[keep_a]
        self._tb, self._vb = tb[keep_b], vb[keep_b]
        return common, va[ia], vb[ib]


def median_rate(t_ns: NDArray[np.int64]) -> float:
    """Sample rate (Hz) from stamps: 1 / median interval (NaN with fewer than two stamps)."""
    if t_ns.size < 2:
        return math.nan
    return 1e9 / float(np.median(np.diff(t_ns)))
