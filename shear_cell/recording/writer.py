"""rosbag2 bag writer (bag format version 9): MCAP or sqlite3, crash-safe, chunk-compressed.

A bag directory holds one storage file and ``metadata.yaml``. What survives
which end of the writing process:

- normal close, an exception in the ``with`` block, KeyboardInterrupt:
  the bag is finished (every message written so far), never deleted;
  SIGINT/SIGTERM arriving *while* it is being finished are held back until
  it is done (:func:`~shear_cell.recording.signals.deferred_signals`);
- SIGKILL, a crash, a power cut (with ``fsync=True``): everything written
  more than ``flush_period`` (default 0.5 s) of wall time before survives:
  MCAP chunks are closed by size *and* by time, sqlite3 commits by time.
  ``metadata.yaml`` is written as soon as the topics are known (with the
  custom data: scene, seed) and marked unfinished;
  :func:`shear_cell.recording.recover.recover_bag` (``shear-cell bag
  recover DIR``) turns such a bag into a finished one;
- a failed write (disk full, file size limit): the writer keeps the
  complete chunks / committed transactions, finishes the file there and
  raises :class:`~shear_cell.errors.BagError` saying what was kept.

Topics are registered with a QoS profile name of ``msg_docs/topics.yaml``.
Messages go in as CDR bytes (see :mod:`shear_cell.recording.messages` for
batch serialization), in batches: :meth:`BagWriter.write_batch` (any
topics, in arrival order) or :meth:`BagWriter.write_blocks` (one
time-sorted block per topic, e.g. fixed-size messages as a 2-D uint8
array; the fastest path). MCAP chunks are zstd-compressed by default
(readable by ``ros2 bag``, the ``mcap`` library and rosbags) and written by
a background thread. Blocks are cut into chunks by time, all topics
together (one global order for every reader); batches in arrival order
(a recorder's) put each busy topic into chunks of its own, so that
reading one topic decompresses only its chunks (``chunking``).
"""
from __future__ import annotations

import atexit
import contextlib
import errno
import math
import weakref
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import numpy as np
import yaml
from numpy.typing import NDArray
from rosbags.interfaces import Qos

from shear_cell import __version__
from shear_cell.errors import BagError, ParameterError
from shear_cell.recording import messages, topics
from shear_cell.recording.bag_metadata import UNFINISHED_KEY, TopicEntry, metadata_dict, qos_text, write_metadata
from shear_cell.recording.compression import COMPRESSIONS
from shear_cell.recording.mcap_writer import CHUNKINGS, McapFileWriter
from shear_cell.recording.signals import deferred_signals
from shear_cell.recording.sqlite_writer import Sqlite3FileWriter
from shear_cell.recording.storage import Block, StorageFullError, StorageWriter

__all__ = ["NAMESPACE_KEY", "SCENE_KEY", "SEED_KEY", "STORAGES", "UNFINISHED_KEY", "BagWriter"]

STORAGES: tuple[str, ...] = ("mcap", "sqlite3")
#: custom_data keys of the bag metadata written by shear_cell.
SCENE_KEY = "shear_cell.scene"
SEED_KEY = "shear_cell.seed"
NAMESPACE_KEY = "shear_cell.namespace"
"""custom_data key: the ROS namespace of the recorded cell ('/' = none)."""
UNFINISHED_NOTE = "the writer has not finished this bag; if it is gone, run: shear-cell bag recover DIR"

Storage = Literal["mcap", "sqlite3"]
_SUFFIX = {"mcap": ".mcap", "sqlite3": ".db3"}
_OPEN: weakref.WeakSet[BagWriter] = weakref.WeakSet()


@atexit.register
def _finish_open_bags() -> None:
    """A program that exits without closing its bags still leaves them finished."""
    for bag in list(_OPEN):
        with contextlib.suppress(BagError):
            bag.close()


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
    compression : {'zstd', 'lz4', 'none'}, optional
        MCAP chunk compression (default zstd); sqlite3: only 'none' (the default).
    compression_level : int, optional
        zstd level (1 fastest, the default; up to 22).
    chunk_size : int
        MCAP chunk size before compression (bytes), >= 1024; sqlite3: a commit every
        ``chunk_size / 2`` message bytes (the database grows ~1.6x the message bytes).
    flush_period : float
        Longest wall time (s) a written message waits before it is in the
        file (MCAP chunk closed, sqlite3 transaction committed), in [0, 60].
    threaded : bool
        MCAP: compress and write chunks in a background thread.
    chunking : {'auto', 'time', 'topic'}
        MCAP: which messages share a chunk. 'time': all topics, cut by log
        time in :meth:`write_blocks` (chunks never overlap in time); 'topic':
        each busy topic in chunks of its own, the quiet ones together (reading
        one topic decompresses only its chunks); 'auto' (default): 'time' for
        :meth:`write_blocks`, 'topic' for the other writes (a recorder's
        arrival order). Every reader reads either.
    fsync : bool
        Also survive power loss (``fsync`` per chunk / synchronous commits).

    Examples
    --------
    >>> from shear_cell.recording import messages
    >>> with BagWriter("/tmp/doc_bag", metadata={"note": "x"}) as bag:  # doctest: +SKIP
    ...     bag.add_topic("/clock", messages.CLOCK, "clock")
    ...     bag.write_many("/clock", [0, 1000], messages.clock_cdr([0, 1000]))
    """

    def __init__(self, path: str | Path, storage: Storage = "mcap", *,
                 metadata: Mapping[str, Any] | None = None, compression: str | None = None,
                 compression_level: int | None = None, chunk_size: int = 2**20, flush_period: float = 0.5,
                 threaded: bool = True, chunking: str = "auto", fsync: bool = False) -> None:
        self.path = Path(path)
        if storage not in STORAGES:
            raise ParameterError("storage", storage, "one of " + ", ".join(STORAGES))
        allowed = ("none",) if storage == "sqlite3" else ("zstd", "lz4", "none")
        if compression is None:
            compression = allowed[0]
        if compression not in allowed:
            raise ParameterError("compression", compression, f"one of {', '.join(allowed)} for {storage}")
        if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1024:
            raise ParameterError("chunk_size", chunk_size, "an integer >= 1024 (bytes)")
        if not (isinstance(flush_period, (int, float)) and math.isfinite(flush_period) and 0 <= flush_period <= 60):
            raise ParameterError("flush_period", flush_period, "a number of seconds in [0, 60]")
        if chunking not in CHUNKINGS:
            raise ParameterError("chunking", chunking, "one of " + ", ".join(CHUNKINGS))
        if self.path.exists():
            raise BagError(f"{self.path} exists already; refusing to overwrite it "
                           "(choose another output directory or remove it)")
        self.storage = storage
        self.compression = "" if compression == "none" else compression
        assert self.compression in COMPRESSIONS
        self._level = compression_level
        self._chunk_size = chunk_size
        self._flush_period = float(flush_period)
        self._threaded = bool(threaded)
        self._chunking = chunking
        self._fsync = bool(fsync)
        self._custom = {str(k): v if isinstance(v, str) else str(v) for k, v in (metadata or {}).items()}
        self._file: StorageWriter | None = None
        self._ids: dict[str, int] = {}
        self._entries: list[TopicEntry] = []
        self._open = False
        self._done = False
        self._t_min = 2**63 - 1
        self._t_max = 0
        self.counts: dict[str, int] = {}

    # --- life cycle ---------------------------------------------------------------

    def __enter__(self) -> BagWriter:
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()  # whatever ended the block: keep what was written

    @property
    def file_path(self) -> Path:
        """The storage file inside the bag directory."""
        return self.path / f"{self.path.name}{_SUFFIX[self.storage]}"

    def open(self) -> None:
        """Create the bag directory, the storage file and a first metadata.yaml."""
        try:
            self.path.mkdir(parents=True)
        except FileExistsError:
            raise BagError(f"{self.path} exists already; refusing to overwrite it") from None
        except OSError as err:
            raise BagError(f"{self.path}: cannot create the bag directory: {err.strerror or err}") from err
        try:
            if self.storage == "mcap":
                self._file = McapFileWriter(self.file_path, compression=self.compression, level=self._level,
                                            chunk_size=self._chunk_size, flush_period=self._flush_period,
                                            threaded=self._threaded, chunking=self._chunking, fsync=self._fsync,
                                            library=f"shear_cell {__version__}")
            else:
                self._file = Sqlite3FileWriter(self.file_path, flush_period=self._flush_period, fsync=self._fsync,
                                               commit_size=self._chunk_size // 2)
            self._open = True
            _OPEN.add(self)
            self._write_metadata(final=False)
        except (OSError, ValueError) as err:
            raise BagError(f"{self.path}: cannot create the bag: {err}") from err

    def _storage(self) -> StorageWriter:
        if self._file is None or not self._open:
            state = "finished" if self._done else "not open (use 'with BagWriter(...) as bag:')"
            raise BagError(f"{self.path}: the bag is {state}")
        return self._file

    def close(self) -> None:
        """Finish the storage file and write the final metadata.yaml (SIGINT/SIGTERM held back meanwhile)."""
        if not self._open:
            return
        with deferred_signals():
            self._open = False
            self._done = True
            _OPEN.discard(self)
            assert self._file is not None
            try:
                self._file.close(self._serialized_metadata())
            except StorageFullError as err:
                self._failed(err)
            self._write_metadata(final=True)

    def abort(self) -> None:
        """Stop without finishing: what was flushed stays in the directory (recoverable)."""
        if self._open and self._file is not None:
            self._open = False
            self._done = True
            _OPEN.discard(self)
            self._file.abort()

    def set_metadata(self, key: str, value: str) -> None:
        """Set one custom_data entry (allowed until close)."""
        self._custom[str(key)] = str(value)
        if self._open:
            self._write_metadata(final=False)

    # --- topics -------------------------------------------------------------------

    def add_topic(self, topic: str, msgtype: str, qos: str) -> None:
        """Register a topic with its type and a QoS profile name of topics.yaml."""
        self.add_topic_qos(topic, msgtype, (topics.rosbags_qos(qos),))

    def add_topic_qos(self, topic: str, msgtype: str, qos: Sequence[Qos]) -> None:
        """Register a topic with explicit offered QoS profiles (rosbags :class:`~rosbags.interfaces.Qos`)."""
        storage = self._storage()
        if topic in self._ids:
            raise BagError(f"{self.path}: topic {topic} added twice")
        ts = messages.typestore()
        try:
            msgdef, _ = ts.generate_msgdef(msgtype, ros_version=2)
            digest = ts.hash_rihs01(msgtype)
        except KeyError as err:
            raise BagError(f"{self.path}: {topic}: message type {msgtype} is not in the ROS 2 Jazzy typestore") from err
        encoding = "ros2idl" if msgdef.startswith("=" * 80 + "\nIDL: ") else "ros2msg"
        try:
            self._ids[topic] = storage.add_topic(topic, msgtype, encoding, msgdef, digest, qos_text(qos))
        except StorageFullError as err:
            self._failed(err)
        self._entries.append(TopicEntry(topic, msgtype, tuple(qos), digest))
        self.counts[topic] = 0
        self._write_metadata(final=False)

    def add_contract_topic(self, topic: str) -> None:
        """Register a topic with the type and QoS given by msg_docs/topics.yaml."""
        spec = topics.topic(topic)
        self.add_topic(topic, spec.type, spec.qos)

    def _id(self, topic: str) -> int:
        try:
            return self._ids[topic]
        except KeyError:
            raise BagError(f"{self.path}: topic {topic} was not added "
                           f"(added: {', '.join(self._ids) or 'none'})") from None

    # --- messages -----------------------------------------------------------------

    def write_raw(self, topic: str, t_ns: int, cdr: bytes) -> None:
        """Write one serialized message with log time ``t_ns`` (ns)."""
        self._write(np.array([self._id(topic)]), np.array([int(t_ns)], dtype=np.int64), [cdr], {topic: 1})

    def write(self, topic: str, t_ns: int, msg: Any) -> None:
        """Serialize a typestore message and write it."""
        self._id(topic)
        entry = next(e for e in self._entries if e.name == topic)
        self.write_raw(topic, t_ns, messages.serialize(msg, entry.msgtype))

    def write_many(self, topic: str, t_ns: Iterable[int], cdrs: Sequence[bytes]) -> None:
        """Write many serialized messages of one topic (log times in ns)."""
        stamps = np.fromiter((int(t) for t in t_ns), dtype=np.int64)
        if stamps.size != len(cdrs):
            raise BagError(f"{self.path}: write_many: {stamps.size} times for {len(cdrs)} messages")
        self._write(np.full(stamps.size, self._id(topic)), stamps, cdrs, {topic: stamps.size})

    def write_interleaved(self, items: Iterable[tuple[str, int, bytes]]) -> None:
        """Write (topic, t_ns, cdr) triples in the order given."""
        names, stamps, cdrs = [], [], []
        for topic, stamp, data in items:
            names.append(topic)
            stamps.append(int(stamp))
            cdrs.append(data)
        uniq = sorted(set(names))
        ids = {name: self._id(name) for name in uniq}
        self._write(np.array([ids[n] for n in names], dtype=np.int64), np.array(stamps, dtype=np.int64), cdrs,
                    {n: names.count(n) for n in uniq})

    def write_batch(self, topic_names: Sequence[str], topic_index: NDArray[np.integer],
                    t_ns: NDArray[np.integer], cdrs: Sequence[bytes]) -> None:
        """Write many messages of several topics, in the order given.

        Parameters
        ----------
        topic_names : sequence of str
            Topics referred to by ``topic_index``.
        topic_index : ndarray of int, shape (n,)
            Topic of each message (index into ``topic_names``).
        t_ns : ndarray of int, shape (n,)
            Log time of each message (ns, >= 0).
        cdrs : sequence of bytes, length n
            Serialized messages.
        """
        idx = np.asarray(topic_index, dtype=np.int64)
        stamps = np.asarray(t_ns, dtype=np.int64)
        if not (idx.shape == stamps.shape == (len(cdrs),)):
            raise BagError(f"{self.path}: write_batch needs equal lengths, got "
                           f"{idx.shape}, {stamps.shape}, {len(cdrs)}")
        if idx.size == 0:
            return
        ids = np.array([self._id(name) for name in topic_names], dtype=np.int64)
        counts = np.bincount(idx, minlength=len(topic_names))
        self._write(ids[idx], stamps, cdrs, {n: int(c) for n, c in zip(topic_names, counts.tolist(), strict=True)})

    def write_blocks(self, blocks: Sequence[tuple[str, NDArray[np.integer], NDArray[np.uint8] | Sequence[bytes]]]
                     ) -> None:
        """Write one time-sorted block per topic, all covering the same span of time.

        Parameters
        ----------
        blocks : sequence of (topic, t_ns, payloads)
            ``t_ns``: non-decreasing log times (ns, >= 0); ``payloads``: an
            (n, size) uint8 array of fixed-size CDR messages (see
            :meth:`~shear_cell.recording.messages.CdrLayout.encode_array`) or
            a sequence of n bytes.

        Notes
        -----
        In MCAP the messages are cut into chunks by time, so a reader
        sorting within chunks (they all do) sees them in time order, ties
        in block order; sqlite3 rows are inserted in that order.
        """
        storage = self._storage()
        out: list[Block] = []
        counts: dict[str, int] = {}
        for topic, t_ns, payloads in blocks:
            stamps = np.asarray(t_ns, dtype=np.int64)
            n = payloads.shape[0] if isinstance(payloads, np.ndarray) else len(payloads)
            if stamps.shape != (n,):
                raise BagError(f"{self.path}: {topic}: {stamps.shape} times for {n} messages")
            if n and (stamps[0] < 0 or np.any(np.diff(stamps) < 0)):
                raise BagError(f"{self.path}: {topic}: log times must be >= 0 and non-decreasing within a block")
            out.append((self._id(topic), stamps, payloads))
            counts[topic] = counts.get(topic, 0) + n
        try:
            storage.write_blocks(out)
        except StorageFullError as err:
            self._failed(err)
        for topic, n in counts.items():
            self.counts[topic] += n
        for _, stamps, _ in out:
            if stamps.size:
                self._t_min = min(self._t_min, int(stamps[0]))
                self._t_max = max(self._t_max, int(stamps[-1]))

    def _write(self, ids: NDArray[np.int64], stamps: NDArray[np.int64], cdrs: Sequence[bytes],
               counts: Mapping[str, int]) -> None:
        storage = self._storage()
        if stamps.size and int(stamps.min()) < 0:
            raise BagError(f"{self.path}: log time {int(stamps.min())} ns < 0 (rosbag2 log times are >= 0)")
        try:
            storage.write_messages(ids, stamps, cdrs)
        except StorageFullError as err:
            self._failed(err)
        for topic, n in counts.items():
            self.counts[topic] += n
        if stamps.size:
            self._t_min = min(self._t_min, int(stamps.min()))
            self._t_max = max(self._t_max, int(stamps.max()))

    def flush(self) -> None:
        """Put everything written so far into the file now (survives any death of the process)."""
        try:
            self._storage().flush()
        except StorageFullError as err:
            self._failed(err)

    def flush_if_due(self) -> None:
        """:meth:`flush` if a message has waited ``flush_period`` (for a recorder's idle timer)."""
        try:
            self._storage().flush_if_due()
        except StorageFullError as err:
            self._failed(err)

    # --- metadata and failures ----------------------------------------------------------

    def _failed(self, err: StorageFullError) -> None:
        """The storage could not write: it kept what fitted; finish metadata.yaml and raise BagError."""
        self._open = False
        self._done = True
        _OPEN.discard(self)
        self._write_metadata(final=True)
        kept = f"{err.messages} messages (log time up to {err.end_ns / 1e9:.6g} s)" if err.messages else "no messages"
        if err.finished:
            tail = f"the bag was closed with the {kept} that were complete before it"
            if err.dropped_chunks:
                tail += f" (its last {err.dropped_chunks} chunk(s) given up to make room for the summary)"
        else:
            tail = (f"the {kept} complete before it are in {self.file_path.name}, but the file could not be "
                    f"finished: free some space, then run: shear-cell bag recover {self.path}")
        code = errno.errorcode.get(err.errno or 0, "")
        raise BagError(f"{self.path}: cannot write the bag: {err.strerror or err.cause}"
                       f"{f' [{code}]' if code else ''}; {tail}") from err

    def _info(self, final: bool, written: bool = False) -> dict[str, Any]:
        """Metadata of the bag: provisional (unfinished mark, counts 0), of what was written, or of the file."""
        custom = dict(self._custom)
        entries = list(self._entries)
        start = end = 0
        if written:
            entries = [TopicEntry(e.name, e.msgtype, e.qos, e.digest, self.counts[e.name]) for e in entries]
            start, end = self._t_min, self._t_max
        elif final and self._file is not None:
            stats = self._file.statistics
            entries = [TopicEntry(e.name, e.msgtype, e.qos, e.digest, stats.channel_counts.get(self._ids[e.name], 0))
                       for e in entries]
            start, end = stats.start, stats.end
        if not final:
            custom[UNFINISHED_KEY] = UNFINISHED_NOTE.replace("DIR", str(self.path))
        return metadata_dict(self.storage, self.file_path.name, entries, start, end, custom)

    def _serialized_metadata(self) -> str:
        """The metadata stored inside the storage file at close (what was written)."""
        return yaml.safe_dump(self._info(final=True, written=True), default_flow_style=False).strip()

    def _write_metadata(self, final: bool) -> None:
        try:
            write_metadata(self.path, self._info(final))
        except OSError as err:
            if final:
                raise BagError(f"{self.path}: the storage file is finished but metadata.yaml could not be "
                               f"written ({err.strerror or err}): free some space, then run: "
                               f"shear-cell bag recover {self.path}") from err
            raise BagError(f"{self.path}: cannot write metadata.yaml: {err.strerror or err}") from err
