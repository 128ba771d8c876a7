"""rosbag2 writer: a thin layer over the rosbags Writer (bag format version 9).

Topics are registered with a QoS profile name of ``msg_docs/topics.yaml``;
messages are written as CDR bytes (see :mod:`shear_cell.recording.messages`
for fast batch serialization). Memory stays flat: rosbags flushes MCAP
chunks of ~1 MiB and sqlite3 pages as it goes.
"""
from __future__ import annotations

import functools
import shutil
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from shear_cell.errors import BagError
from shear_cell.recording import messages, topics

__all__ = ["SCENE_KEY", "SEED_KEY", "STORAGES", "BagWriter"]

STORAGES: tuple[str, ...] = ("mcap", "sqlite3")
#: custom_data keys of the bag metadata written by shear_cell.
SCENE_KEY = "shear_cell.scene"
SEED_KEY = "shear_cell.seed"

Storage = Literal["mcap", "sqlite3"]


class BagWriter:
    """Write a rosbag2 bag (MCAP or sqlite3), refusing to overwrite.

    Parameters
    ----------
    path : str or Path
        Bag directory to create; must not exist.
    storage : {'mcap', 'sqlite3'}
        Storage plugin (MCAP is the Jazzy default).
    metadata : dict of str to str
        Stored as ``custom_data`` in ``metadata.yaml`` (and in the storage's
        own metadata record); non-string values are converted with ``str``.

    Notes
    -----
    On an exception inside the ``with`` block the partial bag directory is
    removed; on KeyboardInterrupt the bag is closed properly (a valid,
    shorter bag) before the interrupt propagates.

    Examples
    --------
    >>> from shear_cell.recording import messages
    >>> with BagWriter("/tmp/doc_bag", metadata={"note": "x"}) as bag:  # doctest: +SKIP
    ...     bag.add_topic("/clock", messages.CLOCK, "clock")
    ...     bag.write_many("/clock", [0, 1000], messages.clock_cdr([0, 1000]))
    """

    def __init__(self, path: str | Path, storage: Storage = "mcap", *,
                 metadata: Mapping[str, Any] | None = None) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        self.path = Path(path)
        if storage not in STORAGES:
            from shear_cell.errors import ParameterError

            raise ParameterError("storage", storage, "one of " + ", ".join(STORAGES))
        if self.path.exists():
            raise BagError(f"{self.path} exists already; refusing to overwrite it "
                           "(choose another output directory or remove it)")
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self.storage = storage
        self._writer = Writer(self.path, version=9, storage_plugin=plugin)
        for key, value in (metadata or {}).items():
            self._writer.set_custom_data(str(key), value if isinstance(value, str) else str(value))
        self._connections: dict[str, Any] = {}
        self._types: dict[str, str] = {}
        self._open = False
        self.counts: dict[str, int] = {}

    def __enter__(self) -> BagWriter:
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None or issubclass(exc_type, KeyboardInterrupt):
            self.close()
        else:
            self.abort()

    def open(self) -> None:
        """Create the bag directory and the storage file."""
        from rosbags.rosbag2 import WriterError

        try:
            self._writer.open()
        except WriterError as err:
            raise BagError(f"{self.path}: cannot create bag: {err}") from err
        self._open = True

    def close(self) -> None:
        """Finish the storage file and write metadata.yaml."""
        if self._open:
            self._open = False
            self._writer.close()

    def abort(self) -> None:
        """Drop the partial bag (directory removed)."""
        if self._open:
            self._open = False
            self._writer.abort()
            shutil.rmtree(self.path, ignore_errors=True)

    def set_metadata(self, key: str, value: str) -> None:
        """Set one custom_data entry (allowed until close)."""
        self._writer.set_custom_data(key, value)

    def add_topic(self, topic: str, msgtype: str, qos: str) -> None:
        """Register a topic with its type and a QoS profile name of topics.yaml."""
        if topic in self._connections:
            raise BagError(f"{self.path}: topic {topic} added twice")
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=messages.typestore(),
            offered_qos_profiles=[topics.rosbags_qos(qos)],
        )
        self._types[topic] = msgtype
        self.counts[topic] = 0

    def add_contract_topic(self, topic: str) -> None:
        """Register a topic with the type and QoS given by msg_docs/topics.yaml."""
        spec = topics.topic(topic)
        self.add_topic(topic, spec.type, spec.qos)

    def _connection(self, topic: str) -> Any:
        try:
            return self._connections[topic]
        except KeyError:
            raise BagError(f"{self.path}: topic {topic} was not added "
                           f"(added: {', '.join(self._connections) or 'none'})") from None

    def write_raw(self, topic: str, t_ns: int, cdr: bytes) -> None:
        """Write one serialized message with log time ``t_ns`` (ns)."""
        self._writer.write(self._connection(topic), int(t_ns), cdr)
        self.counts[topic] += 1

    def write(self, topic: str, t_ns: int, msg: Any) -> None:
        """Serialize a typestore message and write it."""
        self.write_raw(topic, t_ns, messages.serialize(msg, self._types[self._check(topic)]))

    def _check(self, topic: str) -> str:
        self._connection(topic)
        return topic

    def write_many(self, topic: str, t_ns: Iterable[int], cdrs: Sequence[bytes]) -> None:
        """Write many serialized messages of one topic (log times in ns)."""
        conn = self._connection(topic)
        write = self._writer.write
        n = 0
        for stamp, data in zip(t_ns, cdrs, strict=True):
            write(conn, int(stamp), data)
            n += 1
        self.counts[topic] += n

    def write_interleaved(self, items: Iterable[tuple[str, int, bytes]]) -> None:
        """Write (topic, t_ns, cdr) triples in the order given (one message at a time)."""
        conns = self._connections
        write = self._writer.write
        for topic, stamp, data in items:
            write(conns[topic] if topic in conns else self._connection(topic), int(stamp), data)
            self.counts[topic] += 1

    def write_batch(self, topic_names: Sequence[str], topic_index: NDArray[np.integer],
                    t_ns: NDArray[np.integer], cdrs: Sequence[bytes], *, bulk: bool = True) -> None:
        """Write many messages of several topics, in the order given.

        Parameters
        ----------
        topic_names : sequence of str
            Topics referred to by ``topic_index``.
        topic_index : ndarray of int, shape (n,)
            Topic of each message (index into ``topic_names``).
        t_ns : ndarray of int, shape (n,)
            Log time of each message (ns).
        cdrs : sequence of bytes, length n
            Serialized messages.
        bulk : bool
            Use the bulk path (below) when available; False forces the
            one-message-at-a-time path of the rosbags Writer.

        Notes
        -----
        The bulk path produces exactly the bytes (MCAP) or rows (sqlite3)
        the rosbags Writer would produce message by message, about 5x
        faster: MCAP message records are built with numpy and appended to
        the pending chunk, with the same chunk boundaries (~1 MiB) and
        message indices; sqlite3 uses one ``executemany``. It relies on
        internals of rosbags 0.11 (checked at run time, else the public
        per-message path is used); test_bag.py checks the equivalence.
        """
        idx = np.asarray(topic_index, dtype=np.int64)
        stamps = np.asarray(t_ns, dtype=np.int64)
        if not (idx.shape == stamps.shape == (len(cdrs),)):
            raise BagError(f"{self.path}: write_batch needs equal lengths, got "
                           f"{idx.shape}, {stamps.shape}, {len(cdrs)}")
        if idx.size == 0:
            return
        conns = [self._connection(name) for name in topic_names]
        ids = np.array([c.id for c in conns], dtype=np.int64)[idx]
        kind = _bulk_kind(self._writer) if bulk else None
        if kind == "mcap":
            _bulk_mcap(self._writer, conns, idx, ids, stamps, cdrs)
        elif kind == "sqlite3":
            _bulk_sqlite(self._writer, conns, idx, ids, stamps, cdrs)
        else:
            write = self._writer.write
            for k, stamp, data in zip(idx.tolist(), stamps.tolist(), cdrs, strict=True):
                write(conns[k], stamp, data)
        counts = np.bincount(idx, minlength=len(conns))
        for name, count in zip(topic_names, counts.tolist(), strict=True):
            self.counts[name] += count


# --- bulk paths over rosbags 0.11 internals ------------------------------------

_MCAP_CHUNK_LIMIT = 2**20  # McapWriter closes a chunk once it exceeds 1 MiB
_MCAP_MESSAGE_HEADER = np.dtype([("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                                 ("log_time", "<u8"), ("publish_time", "<u8")])  # packed: 31 bytes


def _bulk_kind(writer: Any) -> str | None:
    """'mcap' / 'sqlite3' if the bulk path applies to this rosbags Writer, else None."""
    import rosbags
    from rosbags.rosbag2 import CompressionMode

    version = getattr(rosbags, "__version__", "") or _dist_version("rosbags")
    if not version.startswith("0.11.") or writer.compression_mode != CompressionMode.NONE:
        return None
    storage = writer.storage
    name = type(storage).__name__
    if name == "McapWriter" and all(hasattr(storage, a) for a in ("chunk", "channel_stats", "close_chunk")):
        return "mcap"
    if name == "Sqlite3Writer" and hasattr(storage, "cursor"):
        return "sqlite3"
    return None


@functools.cache
def _dist_version(name: str) -> str:
    """Installed version of distribution ``name`` ('' if absent); cached (metadata lookups are slow)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return ""


def _account(writer: Any, conns: Sequence[Any], idx: NDArray[np.int64], stamps: NDArray[np.int64]) -> None:
    counts = np.bincount(idx, minlength=len(conns))
    for conn, count in zip(conns, counts.tolist(), strict=True):
        writer.counts[conn.id] += count
    writer.min_timestamp = min(writer.min_timestamp, int(stamps.min()))
    writer.max_timestamp = max(writer.max_timestamp, int(stamps.max()))


def _bulk_sqlite(writer: Any, conns: Sequence[Any], idx: NDArray[np.int64], ids: NDArray[np.int64],
                 stamps: NDArray[np.int64], cdrs: Sequence[bytes]) -> None:
    writer.storage.cursor.executemany(
        "INSERT INTO messages (topic_id, timestamp, data) VALUES(?, ?, ?)",
        zip(ids.tolist(), stamps.tolist(), cdrs, strict=True),
    )
    _account(writer, conns, idx, stamps)


def _bulk_mcap(writer: Any, conns: Sequence[Any], idx: NDArray[np.int64], ids: NDArray[np.int64],
               stamps: NDArray[np.int64], cdrs: Sequence[bytes]) -> None:
    storage = writer.storage
    n = len(cdrs)
    lengths = np.fromiter((len(c) for c in cdrs), dtype=np.int64, count=n)
    head = np.empty(n, dtype=_MCAP_MESSAGE_HEADER)
    head["op"] = 0x05
    head["length"] = 22 + lengths
    head["channel"] = ids
    head["sequence"] = 0
    head["log_time"] = stamps
    head["publish_time"] = stamps
    hbuf = head.tobytes()
    sizes = 31 + lengths
    i = 0
    while i < n:
        chunk = storage.chunk
        pos0 = chunk.bio.tell()
        ends = pos0 + np.cumsum(sizes[i:])
        over = np.flatnonzero(ends > _MCAP_CHUNK_LIMIT)
        k = i + int(over[0]) + 1 if over.size else n
        starts = np.concatenate(([pos0], ends[:k - i - 1]))
        parts: list[bytes] = []
        for m in range(i, k):
            parts.append(hbuf[31 * m:31 * m + 31])
            parts.append(cdrs[m])
        chunk.bio.write(b"".join(parts))
        seg_ids, seg_ts = ids[i:k], stamps[i:k]
        uniq, first = np.unique(seg_ids, return_index=True)
        for cid in uniq[np.argsort(first)].tolist():
            sel = seg_ids == cid
            chunk.msgs[cid].extend(zip(seg_ts[sel].tolist(), starts[sel].tolist(), strict=True))
            storage.channel_stats[cid] += int(np.count_nonzero(sel))
        lo, hi = int(seg_ts.min()), int(seg_ts.max())
        chunk.message_start_time = min(chunk.message_start_time, lo)
        chunk.message_end_time = max(chunk.message_end_time, hi)
        storage.message_start_time = min(storage.message_start_time, lo)
        storage.message_end_time = max(storage.message_end_time, hi)
        if over.size:
            storage.close_chunk()
        i = k
    _account(writer, conns, idx, stamps)
