"""ROS 2 messages of the topic contract: builders and fast batch CDR codecs.

Single messages are built and (de)serialized with the rosbags typestore for
ROS 2 Jazzy (``Stores.ROS2_JAZZY``). For the high-rate topics (JointState,
WrenchStamped, TwistStamped, Clock at 1 kHz) the batch codecs build and parse
thousands of messages at once: with fixed names and frame_id every message
of a topic has the same CDR layout, so a batch is a numpy structured array
over a repeated template (about 0.2 us per message instead of ~5 us through
the typestore). The layout follows the CDR (XCDR1, little endian) rules
used by rosbags and rmw_fastrtps: 4-byte encapsulation header, then each
primitive aligned to its size relative to the end of that header, strings
as uint32 length (with the NUL) + bytes + NUL, sequences as uint32 count +
elements (no alignment after an empty sequence's count). test_bag.py checks
every layout against the typestore's own serializer byte for byte.
"""
from __future__ import annotations

import functools
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore

__all__ = [
    "CLOCK",
    "FLOAT64_MULTI_ARRAY",
    "JOINT_STATE",
    "STRING",
    "TWIST_STAMPED",
    "WRENCH_STAMPED",
    "CdrLayout",
    "clock_array",
    "clock_cdr",
    "clock_layout",
    "clock_msg",
    "deserialize",
    "float64_multi_array",
    "joint_state",
    "joint_state_array",
    "joint_state_cdr",
    "joint_state_layout",
    "serialize",
    "split_stamp",
    "stamped_vector_layout",
    "string_msg",
    "twist_stamped",
    "twist_stamped_array",
    "twist_stamped_cdr",
    "typestore",
    "wrench_stamped",
    "wrench_stamped_cdr",
]

JOINT_STATE = "sensor_msgs/msg/JointState"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
CLOCK = "rosgraph_msgs/msg/Clock"
STRING = "std_msgs/msg/String"
FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"

_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR little endian, options 0
_NS = 1_000_000_000


@functools.lru_cache(maxsize=1)
def typestore() -> Any:
    """The rosbags typestore of ROS 2 Jazzy (cached)."""
    return get_typestore(Stores.ROS2_JAZZY)


def split_stamp(t_ns: ArrayLike) -> tuple[NDArray[np.int32], NDArray[np.uint32]]:
    """Split times in ns (>= 0) into builtin_interfaces/Time (sec, nanosec)."""
    ns = np.asarray(t_ns, dtype=np.int64)
    sec, nsec = np.divmod(ns, _NS)
    return sec.astype(np.int32), nsec.astype(np.uint32)


def _stamp(t_ns: int) -> Any:
    ts = typestore()
    sec, nsec = divmod(int(t_ns), _NS)
    return ts.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)


def _header(t_ns: int, frame_id: str) -> Any:
    return typestore().types["std_msgs/msg/Header"](stamp=_stamp(t_ns), frame_id=frame_id)


def serialize(msg: Any, msgtype: str) -> bytes:
    """CDR bytes of one message (typestore)."""
    return bytes(typestore().serialize_cdr(msg, msgtype))


def deserialize(raw: bytes | memoryview, msgtype: str) -> Any:
    """One message from CDR bytes (typestore), tolerating trailing padding.

    ``typestore().deserialize_cdr`` rejects more than 3 bytes after the
    message; buffers serialized by rmw_fastrtps (e.g. rclpy's
    ``serialize_message``) can carry more, so the typestore's own
    deserializer is called directly and trailing bytes are ignored.
    """
    if len(raw) < 4 or bytes(raw[:2]) not in {b"\x00\x00", b"\x00\x01"}:
        raise SerdeError(f"Invalid or unsupported CDR encapsulation for {msgtype!r}.")
    ts = typestore()
    msgdef = ts.get_msgdef(msgtype)
    func = msgdef.deserialize_cdr_le if raw[1] else msgdef.deserialize_cdr_be
    try:
        message, _pos = func(memoryview(raw)[4:], 0, msgdef.cls, ts)
    except (struct.error, UnicodeDecodeError, ValueError, IndexError) as exc:
        raise SerdeError(f"Could not deserialize {msgtype!r}: {exc}") from exc
    return message


# --- single-message builders ------------------------------------------------

def _f64(values: ArrayLike | None) -> NDArray[np.float64]:
    return np.zeros(0) if values is None else np.ascontiguousarray(values, dtype=np.float64).reshape(-1)


def joint_state(t_ns: int, names: Sequence[str], position: ArrayLike | None = None,
                velocity: ArrayLike | None = None, effort: ArrayLike | None = None,
                frame_id: str = "") -> Any:
    """sensor_msgs/JointState at ``t_ns`` (ns); None = empty sequence. SI units."""
    return typestore().types[JOINT_STATE](
        header=_header(t_ns, frame_id), name=list(names),
        position=_f64(position), velocity=_f64(velocity), effort=_f64(effort),
    )


def _vec3(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
    return typestore().types["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))


def twist_stamped(t_ns: int, frame_id: str, *, angular_z: float = 0.0, angular_x: float = 0.0,
                  angular_y: float = 0.0, linear: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Any:
    """geometry_msgs/TwistStamped (angular in rad/s, linear in m/s)."""
    ts = typestore()
    twist = ts.types["geometry_msgs/msg/Twist"](linear=_vec3(*linear), angular=_vec3(angular_x, angular_y, angular_z))
    return ts.types[TWIST_STAMPED](header=_header(t_ns, frame_id), twist=twist)


def wrench_stamped(t_ns: int, frame_id: str, *, torque_z: float = 0.0, force_x: float = 0.0) -> Any:
    """geometry_msgs/WrenchStamped (torque in N m, force in N)."""
    ts = typestore()
    wrench = ts.types["geometry_msgs/msg/Wrench"](force=_vec3(force_x), torque=_vec3(0.0, 0.0, torque_z))
    return ts.types[WRENCH_STAMPED](header=_header(t_ns, frame_id), wrench=wrench)


def string_msg(text: str) -> Any:
    """std_msgs/String."""
    return typestore().types[STRING](data=text)


def clock_msg(t_ns: int) -> Any:
    """rosgraph_msgs/Clock at ``t_ns`` (ns)."""
    return typestore().types[CLOCK](clock=_stamp(t_ns))


def float64_multi_array(data: ArrayLike, dims: Sequence[tuple[str, int]] = ()) -> Any:
    """std_msgs/Float64MultiArray with layout dims ``(label, size)`` (stride = size)."""
    ts = typestore()
    dim = [ts.types["std_msgs/msg/MultiArrayDimension"](label=lab, size=int(n), stride=int(n)) for lab, n in dims]
    layout = ts.types["std_msgs/msg/MultiArrayLayout"](dim=dim, data_offset=0)
    return ts.types[FLOAT64_MULTI_ARRAY](layout=layout, data=_f64(data))


# --- fixed-layout batch codecs ----------------------------------------------

@dataclass(frozen=True)
class CdrLayout:
    """Byte layout shared by every message of a fixed-shape batch.

    Attributes
    ----------
    template : bytes
        One serialized message with zero numeric fields.
    const_mask : ndarray of bool
        Bytes that must equal ``template`` in every message (encapsulation
        id, string lengths and contents, sequence counts); numeric fields,
        padding and the encapsulation options are free.
    dtype : numpy.dtype
        Structured dtype over one message (fields ``sec``, ``nanosec`` and
        the float64 fields, each with its element count).
    """

    template: bytes
    const_mask: NDArray[np.bool_]
    dtype: np.dtype[Any]

    @property
    def size(self) -> int:
        """Message length (bytes)."""
        return len(self.template)

    def encode_array(self, n: int, values: dict[str, ArrayLike]) -> NDArray[np.uint8]:
        """Serialize ``n`` messages into an (n, size) uint8 array (row i = message i's CDR bytes).

        ``values[field]`` has shape (n,) or (n, count); fields not given keep
        the template's zeros. The fastest form for
        :meth:`shear_cell.recording.writer.BagWriter.write_blocks`.
        """
        raw = np.empty((n, self.size), dtype=np.uint8)
        raw[:] = np.frombuffer(self.template, dtype=np.uint8)
        rec = raw.reshape(-1).view(self.dtype)
        for name, val in values.items():
            rec[name] = val
        return raw

    def encode(self, n: int, values: dict[str, ArrayLike]) -> list[bytes]:
        """Serialize ``n`` messages; ``values[field]`` has shape (n,) or (n, count)."""
        buf = self.encode_array(n, values).tobytes()
        size = self.size
        return [buf[i:i + size] for i in range(0, n * size, size)]

    def decode(self, raws: Sequence[bytes | memoryview] | NDArray[np.uint8]
               ) -> tuple[NDArray[Any], NDArray[np.bool_]]:
        """Parse messages of this layout; returns (records, ok) where ``ok``
        flags the messages that really have this layout (others: garbage rows).

        ``raws``: a sequence of messages, or an (n, k) uint8 array of n
        messages of k bytes each (no per-message object: the fast path of
        the reader). Trailing bytes after a complete message are ignored
        (rmw_fastrtps pads serialized messages; ``ros2 bag record`` stores
        the padding). The constant bytes (string lengths and contents,
        sequence counts) fix the structure, so a message whose prefix
        matches them has exactly this layout.
        """
        size = self.size
        if isinstance(raws, np.ndarray):
            n = raws.shape[0]
            if raws.ndim != 2 or raws.shape[1] < size:
                u8 = np.broadcast_to(np.frombuffer(self.template, dtype=np.uint8), (n, size)).copy()
                ok = np.zeros(n, dtype=bool)
            else:
                u8 = raws[:, :size]  # a view (rows may be strided: records inside an MCAP chunk)
                if u8.strides[1] != 1:
                    u8 = np.ascontiguousarray(u8)
                ok = np.ones(n, dtype=bool)
        else:
            n = len(raws)
            lengths = np.fromiter((len(r) for r in raws), dtype=np.int64, count=n)
            ok = lengths >= size
            buf = b"".join(
                (r if k == size else bytes(r[:size])) if k >= size else self.template
                for r, k in zip(raws, lengths.tolist(), strict=True)
            )
            u8 = np.frombuffer(buf, dtype=np.uint8).reshape(n, size)
        # constant bytes: XOR with the template under the mask (flat, vectorized), rows only if any differ
        diff = np.bitwise_xor(u8, np.frombuffer(self.template, dtype=np.uint8))
        diff &= self.const_bytes
        if np.count_nonzero(diff):
            ok &= ~diff.any(axis=1)
        return u8.view(self.dtype).reshape(n), ok

    @functools.cached_property
    def const_bytes(self) -> NDArray[np.uint8]:
        """The constant-byte mask as 0xff / 0x00 bytes."""
        return np.where(self.const_mask, 0xFF, 0).astype(np.uint8)


class _Builder:
    """Walks a message in CDR order, recording constant bytes and numeric fields."""

    def __init__(self) -> None:
        self.buf = bytearray(_ENCAPSULATION)
        self.const = [True, True, False, False]
        self.fields: list[tuple[str, str, int, int]] = []  # name, format, offset, count

    def _put(self, data: bytes, const: bool) -> None:
        self.buf += data
        self.const += [const] * len(data)

    def align(self, n: int) -> None:
        pad = (-(len(self.buf) - 4)) % n
        self._put(b"\x00" * pad, False)

    def u32_const(self, value: int) -> None:
        self.align(4)
        self._put(int(value).to_bytes(4, "little"), True)

    def field(self, name: str, fmt: str, size: int, count: int = 1) -> None:
        self.align(size)
        self.fields.append((name, fmt, len(self.buf), count))
        self._put(b"\x00" * (size * count), False)

    def string(self, text: str) -> None:
        data = text.encode("utf8") + b"\x00"
        self.u32_const(len(data))
        self._put(data, True)

    def header(self, frame_id: str) -> None:
        self.field("sec", "<i4", 4)
        self.field("nanosec", "<u4", 4)
        self.string(frame_id)

    def f64_sequence(self, name: str, count: int) -> None:
        self.u32_const(count)
        if count:
            self.field(name, "<f8", 8, count)

    def vector3(self, prefix: str) -> None:
        for axis in "xyz":
            self.field(f"{prefix}_{axis}", "<f8", 8)

    def layout(self) -> CdrLayout:
        formats = [fmt if count == 1 else (fmt, (count,)) for _, fmt, _, count in self.fields]
        dtype = np.dtype({
            "names": [f[0] for f in self.fields], "formats": formats,
            "offsets": [f[2] for f in self.fields], "itemsize": len(self.buf),
        })
        return CdrLayout(bytes(self.buf), np.array(self.const, dtype=bool), dtype)


@functools.lru_cache(maxsize=64)
def joint_state_layout(names: tuple[str, ...], n_position: int, n_velocity: int,
                       n_effort: int, frame_id: str = "") -> CdrLayout:
    """Layout of a JointState with these names, sequence lengths and frame_id."""
    b = _Builder()
    b.header(frame_id)
    b.u32_const(len(names))
    for name in names:
        b.string(name)
    b.f64_sequence("position", n_position)
    b.f64_sequence("velocity", n_velocity)
    b.f64_sequence("effort", n_effort)
    return b.layout()


@functools.lru_cache(maxsize=16)
def stamped_vector_layout(msgtype: str, frame_id: str) -> CdrLayout:
    """Layout of TwistStamped (linear, angular) or WrenchStamped (force, torque)."""
    first, second = {TWIST_STAMPED: ("linear", "angular"), WRENCH_STAMPED: ("force", "torque")}[msgtype]
    b = _Builder()
    b.header(frame_id)
    b.vector3(first)
    b.vector3(second)
    return b.layout()


@functools.lru_cache(maxsize=1)
def clock_layout() -> CdrLayout:
    """Layout of rosgraph_msgs/Clock."""
    b = _Builder()
    b.field("sec", "<i4", 4)
    b.field("nanosec", "<u4", 4)
    return b.layout()


def _rows(values: ArrayLike | None, n: int, name: str) -> NDArray[np.float64]:
    if values is None:
        return np.zeros((n, 0))
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr.reshape(n, -1)
    if arr.shape[0] != n:
        raise ValueError(f"{name}: {arr.shape[0]} rows for {n} stamps")
    return arr


def joint_state_array(t_ns: ArrayLike, names: Sequence[str], position: ArrayLike | None = None,
                      velocity: ArrayLike | None = None, effort: ArrayLike | None = None,
                      frame_id: str = "") -> NDArray[np.uint8]:
    """CDR bytes of n JointState messages as an (n, size) uint8 array (see :func:`joint_state_cdr`)."""
    sec, nsec = split_stamp(t_ns)
    n = sec.shape[0]
    arrays = {k: _rows(v, n, k) for k, v in (("position", position), ("velocity", velocity), ("effort", effort))}
    layout = joint_state_layout(tuple(names), *(arrays[k].shape[1] for k in ("position", "velocity", "effort")),
                                frame_id=frame_id)
    values: dict[str, ArrayLike] = {"sec": sec, "nanosec": nsec}
    values.update({k: (v[:, 0] if v.shape[1] == 1 else v) for k, v in arrays.items() if v.shape[1]})
    return layout.encode_array(n, values)


def _split(rows: NDArray[np.uint8]) -> list[bytes]:
    buf = rows.tobytes()
    size = rows.shape[1]
    return [buf[i:i + size] for i in range(0, len(buf), size)]


def joint_state_cdr(t_ns: ArrayLike, names: Sequence[str], position: ArrayLike | None = None,
                    velocity: ArrayLike | None = None, effort: ArrayLike | None = None,
                    frame_id: str = "") -> list[bytes]:
    """CDR bytes of n JointState messages at once.

    Parameters
    ----------
    t_ns : array_like of int, shape (n,)
        Header stamps (ns since the bag's epoch; simulated time).
    names : sequence of str
        Joint names (same for every message).
    position, velocity, effort : array_like, shape (n, k) or None
        Values (rad, rad/s, N m); None = empty sequence.
    frame_id : str
        Header frame.
    """
    return _split(joint_state_array(t_ns, names, position, velocity, effort, frame_id))


def _stamped_vector_array(msgtype: str, t_ns: ArrayLike, frame_id: str,
                          fields: dict[str, ArrayLike | None]) -> NDArray[np.uint8]:
    sec, nsec = split_stamp(t_ns)
    n = sec.shape[0]
    values: dict[str, ArrayLike] = {"sec": sec, "nanosec": nsec}
    values.update({k: np.broadcast_to(np.asarray(v, dtype=np.float64), (n,))
                   for k, v in fields.items() if v is not None})
    return stamped_vector_layout(msgtype, frame_id).encode_array(n, values)


def twist_stamped_array(t_ns: ArrayLike, frame_id: str, *, angular_z: ArrayLike | None = None,
                        angular_x: ArrayLike | None = None, angular_y: ArrayLike | None = None) -> NDArray[np.uint8]:
    """CDR bytes of n TwistStamped messages as an (n, size) uint8 array (angular velocities in rad/s)."""
    return _stamped_vector_array(TWIST_STAMPED, t_ns, frame_id,
                                 {"angular_x": angular_x, "angular_y": angular_y, "angular_z": angular_z})


def twist_stamped_cdr(t_ns: ArrayLike, frame_id: str, *, angular_z: ArrayLike | None = None,
                      angular_x: ArrayLike | None = None, angular_y: ArrayLike | None = None) -> list[bytes]:
    """CDR bytes of n TwistStamped messages (angular velocities in rad/s; linear 0)."""
    return _split(twist_stamped_array(t_ns, frame_id, angular_z=angular_z, angular_x=angular_x, angular_y=angular_y))


def wrench_stamped_cdr(t_ns: ArrayLike, frame_id: str, *, torque_z: ArrayLike | None = None,
                       force_x: ArrayLike | None = None) -> list[bytes]:
    """CDR bytes of n WrenchStamped messages (torque in N m, force in N; others 0)."""
    return _split(_stamped_vector_array(WRENCH_STAMPED, t_ns, frame_id, {"torque_z": torque_z, "force_x": force_x}))


def clock_array(t_ns: ArrayLike) -> NDArray[np.uint8]:
    """CDR bytes of n rosgraph_msgs/Clock messages as an (n, size) uint8 array."""
    sec, nsec = split_stamp(t_ns)
    return clock_layout().encode_array(sec.shape[0], {"sec": sec, "nanosec": nsec})


def clock_cdr(t_ns: ArrayLike) -> list[bytes]:
    """CDR bytes of n rosgraph_msgs/Clock messages."""
    return _split(clock_array(t_ns))
