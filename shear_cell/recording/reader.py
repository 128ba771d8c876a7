"""rosbag2 reader: stream a topic as chunks of numpy arrays.

Reads MCAP and sqlite3 bags (directories with metadata.yaml, or a bare
``.mcap``/``.db3`` file) written by :class:`~shear_cell.recording.writer.BagWriter`
or by ``ros2 bag record``. Messages of a topic are decoded ``chunk_size`` at
a time (memory flat in bag length): fixed-layout messages through the
numpy batch codec of :mod:`shear_cell.recording.messages`, anything else
(other layouts, big-endian CDR, other types) through the rosbags typestore.
From MCAP files only the chunks holding the topic are decompressed, and
fixed-size payloads stay one uint8 array per chunk
(:mod:`shear_cell.recording.mcap_index`); other storages go through the
rosbags reader.

Time ``t`` of a sample is its header stamp (s) where the type has one,
the ``clock`` field for rosgraph_msgs/Clock, the stamp of a bare
std_msgs/Header, the log time otherwise.
"""
from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.rosbag2 import Reader, ReaderError

from shear_cell.errors import BagError, ParameterError, ShearCellError
from shear_cell.recording import mcap_index
from shear_cell.recording import messages as M  # noqa: N812 (M: the message module, as in the tests)
from shear_cell.recording import topics as T  # noqa: N812 (T: the topic contract)
from shear_cell.recording.recover import bag_state
from shear_cell.recording.writer import NAMESPACE_KEY, SCENE_KEY, SEED_KEY
from shear_cell.scenes import scene_from_yaml
from shear_cell.scenes.spec import Scene

__all__ = ["BagReader", "Chunk", "decode"]

_NS = 1_000_000_000


class Chunk(dict[str, Any]):
    """A decoded block of one topic: arrays and values by field name.

    A field the message type does not have raises :class:`BagError` naming
    the topic, its type and the fields it has (not a bare KeyError), e.g.
    when a documented topic carries another message type.
    """

    topic: str = "?"
    msgtype: str = "?"

    def __missing__(self, key: str) -> Any:
        raise BagError(f"{self.topic} carries {self.msgtype} messages, which have no field {key!r} "
                       f"(fields: {', '.join(sorted(self))})")


def _chunk(values: dict[str, Any], topic: str, msgtype: str) -> Chunk:
    out = Chunk(values)
    out.topic, out.msgtype = topic, msgtype
    return out


def _stamp_ns(sec: NDArray[Any], nanosec: NDArray[Any]) -> NDArray[np.int64]:
    return sec.astype(np.int64) * _NS + nanosec.astype(np.int64)


def _seconds(t_ns: NDArray[np.int64]) -> NDArray[np.float64]:
    return t_ns / 1e9


def _header_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * _NS + int(msg.header.stamp.nanosec)


#: CDR payloads of a batch: a sequence of bytes, or an (n, size) uint8 array of equal-size messages.
Raws = Sequence[bytes] | NDArray[np.uint8]


class _Pieces:
    """The messages of one decoded chunk, as consecutive pieces (each a :data:`Raws`).

    The MCAP fast path hands over one piece per MCAP chunk, an (n, size)
    view into the decompressed chunk: the fixed-layout decoders read their
    fields straight out of it (one copy per field, none per message).
    """

    def __init__(self, pieces: Sequence[Raws]) -> None:
        self.parts = [p for p in pieces if len(p)]
        self.ends = np.cumsum([len(p) for p in self.parts], dtype=np.int64)

    def __len__(self) -> int:
        return int(self.ends[-1]) if self.ends.size else 0

    def message(self, i: int) -> bytes:
        """Message ``i`` as bytes."""
        k = int(np.searchsorted(self.ends, i, side="right"))
        return bytes(self.parts[k][i - (int(self.ends[k - 1]) if k else 0)])

    def all_bytes(self) -> list[bytes]:
        """Every message as bytes."""
        out: list[bytes] = []
        for part in self.parts:
            out += mcap_index.as_bytes(part) if isinstance(part, np.ndarray) else list(part)
        return out

    def records(self, layout: M.CdrLayout) -> tuple[list[NDArray[Any]], NDArray[np.bool_]]:
        """Each piece parsed with ``layout``, and which messages really have it."""
        recs, oks = [], []
        for part in self.parts:
            rec, ok = layout.decode(part)
            recs.append(rec)
            oks.append(ok)
        return recs, np.concatenate(oks)


def _column(recs: Sequence[NDArray[Any]], name: str) -> NDArray[Any]:
    """Field ``name`` of every record, one contiguous array."""
    return np.concatenate([r[name] for r in recs])


def _stamps(recs: Sequence[NDArray[Any]]) -> NDArray[np.int64]:
    return np.concatenate([_stamp_ns(r["sec"], r["nanosec"]) for r in recs])


def _decode_joint_state(raws: _Pieces, log_ns: NDArray[np.int64], topic: str) -> dict[str, Any]:
    first = M.deserialize(raws.message(0), M.JOINT_STATE)
    names = tuple(first.name)
    counts = (len(first.position), len(first.velocity), len(first.effort))
    layout = M.joint_state_layout(names, *counts, frame_id=first.header.frame_id)
    recs, ok = raws.records(layout)
    n = len(raws)
    t_ns = _stamps(recs)
    cols = {}
    for key, count in zip(("position", "velocity", "effort"), counts, strict=True):
        cols[key] = _column(recs, key).reshape(n, count) if count else np.zeros((n, 0))
    for i in np.flatnonzero(~ok).tolist():
        msg = M.deserialize(raws.message(i), M.JOINT_STATE)
        if tuple(msg.name) != names or (len(msg.position), len(msg.velocity), len(msg.effort)) != counts:
            raise BagError(f"{topic}: JointState message {i} of a chunk has names {list(msg.name)} and "
                           f"sizes {(len(msg.position), len(msg.velocity), len(msg.effort))}; "
                           f"expected {list(names)} and {counts} as in the first message")
        t_ns[i] = _header_ns(msg)
        for key in ("position", "velocity", "effort"):
            if cols[key].shape[1]:
                cols[key][i] = getattr(msg, key)
    return {"t": _seconds(t_ns), "t_ns": t_ns, "log_t_ns": log_ns, "names": names, **cols}


def _decode_stamped_vector(msgtype: str, parts: tuple[str, str]) -> Callable[..., dict[str, Any]]:
    def decode(raws: _Pieces, log_ns: NDArray[np.int64], topic: str) -> dict[str, Any]:
        first = M.deserialize(raws.message(0), msgtype)
        layout = M.stamped_vector_layout(msgtype, first.header.frame_id)
        recs, ok = raws.records(layout)
        t_ns = _stamps(recs)
        names = [f"{p}_{a}" for p in parts for a in "xyz"]
        cols = {name: _column(recs, name).astype(np.float64, copy=False) for name in names}
        body = "twist" if msgtype == M.TWIST_STAMPED else "wrench"
        for i in np.flatnonzero(~ok).tolist():
            msg = M.deserialize(raws.message(i), msgtype)
            t_ns[i] = _header_ns(msg)
            for name in names:
                part, axis = name.split("_")
                cols[name][i] = getattr(getattr(getattr(msg, body), part), axis)
        return {"t": _seconds(t_ns), "t_ns": t_ns, "log_t_ns": log_ns, "frame_id": first.header.frame_id, **cols}

    return decode


def _decode_clock(raws: _Pieces, log_ns: NDArray[np.int64], topic: str) -> dict[str, Any]:
    recs, ok = raws.records(M.clock_layout())
    t_ns = _stamps(recs)
    for i in np.flatnonzero(~ok).tolist():
        msg = M.deserialize(raws.message(i), M.CLOCK)
        t_ns[i] = int(msg.clock.sec) * _NS + int(msg.clock.nanosec)
    return {"t": _seconds(t_ns), "t_ns": t_ns, "log_t_ns": log_ns}


def _decode_string(raws: Sequence[bytes], log_ns: NDArray[np.int64], topic: str) -> dict[str, Any]:
    data = [M.deserialize(r, M.STRING).data for r in raws]
    return {"t": _seconds(log_ns), "t_ns": log_ns, "log_t_ns": log_ns, "data": data}


def _decode_multi_array(raws: Sequence[bytes], log_ns: NDArray[np.int64], topic: str) -> dict[str, Any]:
    msgs = [M.deserialize(r, M.FLOAT64_MULTI_ARRAY) for r in raws]
    return {
        "t": _seconds(log_ns), "t_ns": log_ns, "log_t_ns": log_ns,
        "data": [np.array(m.data, dtype=np.float64) for m in msgs],
        "dims": [tuple((d.label, int(d.size), int(d.stride)) for d in m.layout.dim) for m in msgs],
    }


def _decode_generic(msgtype: str) -> Callable[..., dict[str, Any]]:
    def decode(raws: Sequence[bytes], log_ns: NDArray[np.int64], topic: str) -> dict[str, Any]:
        try:
            msgs = [M.deserialize(r, msgtype) for r in raws]
        except KeyError as err:
            raise BagError(f"{topic}: message type {msgtype} is not in the ROS 2 Jazzy typestore") from err
        if msgs and hasattr(msgs[0], "header"):
            t_ns = np.array([_header_ns(m) for m in msgs], dtype=np.int64)
        elif msgtype == "std_msgs/msg/Header":
            t_ns = np.array([int(m.stamp.sec) * _NS + int(m.stamp.nanosec) for m in msgs], dtype=np.int64)
        else:
            t_ns = log_ns
        return {"t": _seconds(t_ns), "t_ns": t_ns, "log_t_ns": log_ns, "messages": msgs}

    return decode


_DECODERS: dict[str, Callable[..., dict[str, Any]]] = {
    M.JOINT_STATE: _decode_joint_state,
    M.WRENCH_STAMPED: _decode_stamped_vector(M.WRENCH_STAMPED, ("force", "torque")),
    M.TWIST_STAMPED: _decode_stamped_vector(M.TWIST_STAMPED, ("linear", "angular")),
    M.CLOCK: _decode_clock,
    M.STRING: _decode_string,
    M.FLOAT64_MULTI_ARRAY: _decode_multi_array,
}


#: The decoders that read the pieces as they are (the fixed-layout batch codecs); the others get bytes.
_PIECE_DECODERS = frozenset({M.JOINT_STATE, M.WRENCH_STAMPED, M.TWIST_STAMPED, M.CLOCK})


def decode(msgtype: str, raws: Raws, log_ns: Sequence[int] | NDArray[np.int64], topic: str = "?") -> Chunk:
    """Decode CDR messages of one type into a chunk dict (see :meth:`BagReader.iter_chunks`).

    ``raws``: the messages as a sequence of bytes, or as an (n, size) uint8
    array when they all have the same size (row i = message i).
    """
    return _decode_pieces(msgtype, [raws], np.asarray(log_ns, dtype=np.int64), topic)


def _decode_pieces(msgtype: str, pieces: Sequence[Raws], log: NDArray[np.int64], topic: str) -> Chunk:
    """:func:`decode` of messages given as consecutive pieces."""
    raws = _Pieces(pieces)
    if len(raws) == 0:
        return _empty(msgtype, topic)
    if msgtype in _PIECE_DECODERS:
        return _chunk(_DECODERS[msgtype](raws, log, topic), topic, msgtype)
    return _chunk(_DECODERS.get(msgtype, _decode_generic(msgtype))(raws.all_bytes(), log, topic), topic, msgtype)


def _empty(msgtype: str, topic: str = "?") -> Chunk:
    e = np.empty(0, dtype=np.int64)
    out: dict[str, Any] = {"t": np.empty(0), "t_ns": e, "log_t_ns": e.copy()}
    if msgtype == M.JOINT_STATE:
        out.update(names=(), position=np.zeros((0, 0)), velocity=np.zeros((0, 0)), effort=np.zeros((0, 0)))
    return _chunk(out, topic, msgtype)


class BagReader:
    """Read a rosbag2 bag (MCAP or sqlite3) as chunks of arrays.

    Parameters
    ----------
    path : str or Path
        Bag directory (or a bare .mcap/.db3 file).

    Examples
    --------
    >>> with BagReader("run1") as bag:  # doctest: +SKIP
    ...     for chunk in bag.iter_chunks("/encoder/joint_states"):
    ...         t, theta_d, phi = chunk["t"], chunk["position"][:, 0], chunk["position"][:, 1]
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f"bag {str(self.path)!r} does not exist")
        self._reader: Any = None
        self._scene_loaded = False
        self._scene: Scene | None = None
        self._seed: int | None = None

    def __enter__(self) -> BagReader:
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def open(self) -> None:
        """Open the bag.

        Raises
        ------
        BagError
            Unreadable bag; a bag whose writer did not finish it (killed,
            disk full, still running) says so and how to recover it.
        """
        state = bag_state(self.path)
        if not state.recoverable:
            raise BagError(f"{self.path}: cannot read bag: {state.reason}")
        if not state.finished:
            raise BagError(f"{self.path}: the bag is unfinished: {state.reason}. If its writer is gone, "
                           f"recover it (keeps every complete chunk): shear-cell bag recover {self.path}")
        try:
            self._reader = Reader(self.path)
            self._reader.open()
            mcap_index.compact_chunk_indices(self._reader)   # ~1 kB per chunk as rosbags holds it: a fifth
        except (ReaderError, FileNotFoundError, OSError) as err:
            self._reader = None
            raise BagError(f"{self.path}: cannot read bag: {err}") from err

    def close(self) -> None:
        """Close the bag."""
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    def _open_reader(self) -> Any:
        if self._reader is None:
            raise BagError(f"{self.path}: bag is not open (use 'with BagReader(path) as bag:')")
        return self._reader

    @property
    def topics(self) -> dict[str, str]:
        """Topic name -> message type."""
        return {name: info.msgtype for name, info in self._open_reader().topics.items()}

    @property
    def namespace(self) -> str:
        """The ROS namespace of the recorded cell ('/' for none).

        From the bag metadata (the package's recorder writes it), else from the
        topic names (a bag of ``ros2 bag record`` under ``/cell2`` holds
        ``/cell2/encoder/joint_states``).

        Raises
        ------
        BagError
            The topics belong to several cells and the metadata does not say which.
        """
        recorded = self.metadata["custom_data"].get(NAMESPACE_KEY)
        if recorded:
            return T.normalize_namespace(str(recorded))
        try:
            return T.bag_namespace(self.topics)
        except ParameterError as err:
            raise BagError(f"{self.path}: {err}") from err

    def resolve(self, name: str) -> str:
        """Full topic name of the contract topic ``name`` (e.g. ``encoder/joint_states``) in this bag."""
        return T.resolve(name, self.namespace)

    def message_count(self, topic: str) -> int:
        """Number of messages on ``topic`` (0 if absent)."""
        return sum(c.msgcount for c in self._open_reader().connections if c.topic == topic)

    @property
    def metadata(self) -> dict[str, Any]:
        """Bag metadata: ``custom_data`` (dict of str), ``start_ns`` and
        ``duration_ns`` (ns), ``message_count``, ``ros_distro``, ``storage``."""
        reader = self._open_reader()
        meta = getattr(reader.storage, "metadata", None)
        custom = dict(getattr(meta, "custom", None) or {})
        storage = "mcap" if any(self.path.glob("*.mcap")) or self.path.suffix == ".mcap" else "sqlite3"
        return {
            "custom_data": custom, "start_ns": int(reader.start_time) if reader.message_count else 0,
            "duration_ns": int(reader.duration), "message_count": int(reader.message_count),
            "ros_distro": reader.ros_distro, "storage": storage,
        }

    def _load_scene(self) -> None:
        if self._scene_loaded:
            return
        custom = self.metadata["custom_data"]
        text = custom.get(SCENE_KEY)
        scene_topic = self.resolve(T.SCENE.lstrip("/")) if text is None else T.SCENE
        if text is None and scene_topic in self.topics:
            for chunk in self.iter_chunks(scene_topic, chunk_size=1):
                if chunk["data"]:
                    text = chunk["data"][0]
                break
        if text is not None:
            try:
                self._scene, self._seed = scene_from_yaml(text)
            except ShearCellError as err:
                raise BagError(f"{self.path}: the recorded scene is invalid: {err}") from err
        if self._seed is None and SEED_KEY in custom:
            try:
                self._seed = int(custom[SEED_KEY])
            except ValueError:
                self._seed = None
        self._scene_loaded = True

    @property
    def scene(self) -> Scene | None:
        """The recorded scene (metadata custom data, else the bag's ``shear_cell/scene`` topic), or None."""
        self._load_scene()
        return self._scene

    @property
    def seed(self) -> int | None:
        """The recorded seed, or None."""
        self._load_scene()
        return self._seed

    def iter_chunks(self, topic: str, chunk_size: int = 100_000, *, fast: bool = True,
                    msgtype: str | None = None) -> Iterator[Chunk]:
        """Stream one topic as dicts of arrays, ``chunk_size`` messages at a time.

        Yields
        ------
        dict
            ``t`` (s, header stamp; clock value for Clock; log time if the
            type has no header), ``t_ns`` (the same in int ns), ``log_t_ns``,
            plus by type: JointState: ``names`` (tuple), ``position``,
            ``velocity``, ``effort`` (n, k) arrays; WrenchStamped:
            ``force_x|y|z``, ``torque_x|y|z``; TwistStamped:
            ``linear_x|y|z``, ``angular_x|y|z``; Float64MultiArray: ``data``
            (list of arrays), ``dims``; String: ``data`` (list of str);
            other types: ``messages`` (typestore objects).

        Raises
        ------
        BagError
            Unknown topic, a topic not of type ``msgtype`` (when given), or
            messages of a chunk that cannot share one array. A chunk asked
            for a field its type does not have raises BagError too.

        Notes
        -----
        For MCAP files the messages of ``topic`` are located through the
        chunks' message indices (:mod:`shear_cell.recording.mcap_index`):
        only the chunks holding the topic are decompressed, and chunks that
        overlap in time are merged holding only the overlap in memory;
        ``fast=False`` forces the rosbags reader (same messages, same order,
        same chunks).
        """
        if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
            raise ParameterError("chunk_size", chunk_size, "an integer >= 1")
        reader = self._open_reader()
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            raise BagError(f"{self.path}: no topic {topic} (topics: {', '.join(sorted(self.topics))})")
        types = sorted({c.msgtype for c in conns})
        if msgtype is not None and types != [msgtype]:
            raise BagError(f"{self.path}: {topic} carries {', '.join(types)} messages; expected {msgtype}")
        if len(types) > 1:
            raise BagError(f"{self.path}: {topic} carries several message types ({', '.join(types)})")
        kind = types[0]
        if fast:
            batches = mcap_index.topic_batches(reader, topic)
            if batches is not None:
                yield from self._chunks_from_batches(batches, kind, topic, chunk_size)
                return
        raws: list[bytes] = []
        logs: list[int] = []
        for _conn, log_ns, raw in reader.messages(connections=conns):
            raws.append(raw)
            logs.append(log_ns)
            if len(raws) >= chunk_size:
                yield decode(kind, raws, logs, topic)
                raws, logs = [], []
        if raws:
            yield decode(kind, raws, logs, topic)

    def _chunks_from_batches(self, batches: Iterator[mcap_index.Batch], msgtype: str, topic: str,
                             chunk_size: int) -> Iterator[Chunk]:
        """Decode the batches of the MCAP fast path ``chunk_size`` messages at a time."""
        held: list[mcap_index.Batch] = []
        pending = 0

        def flush() -> Chunk:
            log = np.concatenate([b.log_ns for b in held]) if len(held) > 1 else held[0].log_ns
            return _decode_pieces(msgtype, [b.payloads for b in held], log, topic)

        try:
            for batch in batches:
                rest = batch
                while len(rest):
                    head, rest = rest.split(min(len(rest), chunk_size - pending))
                    held.append(head)
                    pending += len(head)
                    if pending == chunk_size:
                        out = flush()
                        held, pending = [], 0
                        yield out
            if pending:
                yield flush()
        except ValueError as err:
            raise BagError(f"{self.path}: {topic}: {err}") from err

    def read_all(self, topic: str) -> Chunk:
        """The whole topic in one chunk (for short bags and tests)."""
        parts = list(self.iter_chunks(topic))
        if not parts:
            return _empty(self.topics.get(topic, ""), topic)
        return concat_chunks(parts)


def concat_chunks(parts: Sequence[dict[str, Any]]) -> Chunk:
    """Concatenate chunks of one topic (arrays concatenated, lists joined)."""
    out: dict[str, Any] = {}
    for key, first in parts[0].items():
        if isinstance(first, np.ndarray):
            out[key] = np.concatenate([p[key] for p in parts])
        elif isinstance(first, list):
            out[key] = [x for p in parts for x in p[key]]
        else:
            out[key] = first
    return _chunk(out, getattr(parts[0], "topic", "?"), getattr(parts[0], "msgtype", "?"))
