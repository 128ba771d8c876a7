"""A crash-safe, chunk-compressed MCAP writer for rosbag2 (profile 'ros2').

What reaches the file, and when:

- the Header, then each Schema and Channel record as soon as it is added
  (top level, outside chunks), so a file cut anywhere later still says
  what its messages are;
- messages in chunks of about ``chunk_size`` uncompressed bytes, each
  chunk closed when it is full *or* ``flush_period`` wall-clock seconds
  after its first message, whichever comes first, then compressed (zstd by
  default), written with one ``write`` call followed by its Message Index
  records. So a writer killed by any signal leaves every chunk closed
  before it intact: at most ``flush_period`` seconds (plus the chunks still
  queued, a few milliseconds) are lost. :func:`shear_cell.recording.recover.recover_bag`
  rebuilds the summary of such a file;
- at :meth:`McapFileWriter.close`: the last chunk, the ``rosbag2``
  Metadata record, Data End, the summary section and the Footer.

With ``threaded=True`` a background thread compresses and writes the
chunks (both release the GIL: a second core does that work) while the
caller builds the next ones; the queue holds at most a few chunks, so
memory stays bounded. A failed write (disk full, file size limit) is
reported at the next call: the file is cut back to its last complete
chunk and finished there (:class:`StorageFullError` says what survived).

Messages are given in batches: :meth:`write_messages` (any channels, in
arrival order) and :meth:`write_blocks` (one sorted block per channel
covering the same time span, e.g. a simulated chunk). Record headers and
message indices are built with numpy; fixed-size messages (a 2-D uint8
array of CDR payloads) are copied once into the chunk.

How messages are grouped into chunks (``chunking``):

- ``'time'``: all channels share the open chunk. :meth:`write_blocks` cuts
  it by log time, each block's messages contiguous inside a chunk, so
  chunks never overlap in time and every reader sees one global order
  (ties in block order);
- ``'topic'``: a channel that is busy has chunks of its own (closed by
  size, or by time with the others), the quiet channels share one; so
  reading one topic decompresses only its own chunks (a recorder's bag
  interleaves many topics at 1 kHz), at the price of chunks overlapping
  in time across topics (every MCAP reader merges them);
- ``'auto'`` (default): ``'time'`` for :meth:`write_blocks`, ``'topic'``
  for :meth:`write_messages`.
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import queue
import threading
import time
import zlib
from array import array
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from shear_cell.recording import compression as comp
from shear_cell.recording import mcap_format as fmt
from shear_cell.recording.bag_metadata import ROS_DISTRO
from shear_cell.recording.storage import Block, StorageFullError

__all__ = ["McapFileWriter"]

#: Record head of a Message record: opcode, length, channel, sequence, log time, publish time (31 bytes).
_MESSAGE_HEAD = np.dtype([("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                          ("log_time", "<u8"), ("publish_time", "<u8")])
_HEAD_SIZE = _MESSAGE_HEAD.itemsize  # 31 (packed)
#: The system call that puts bytes into the file (a module attribute so that tests can inject faults).
_os_write = os.write
#: Chunks waiting for the writer thread (bounds memory: each is at most ~chunk_size bytes).
_QUEUE_CHUNKS = 4
#: Chunking modes (see the module docstring).
CHUNKINGS: tuple[str, ...] = ("auto", "time", "topic")
#: With 'topic' chunking, a channel with at least chunk_size / _OWN_CHUNK_FRACTION bytes waiting when
#: the chunks are closed by time gets a chunk of its own; the quieter channels share one.
_OWN_CHUNK_FRACTION = 64
#: The key of the shared open chunk (channel ids start at 1).
_SHARED = 0

@dataclass
class _Pending:
    """The chunk being filled."""

    parts: list[memoryview | bytes] = field(default_factory=list)
    size: int = 0
    start: int = 2**63 - 1
    end: int = 0
    index: dict[int, list[NDArray[np.uint64]]] = field(default_factory=dict)
    since: float = 0.0

    def absorb(self, other: _Pending) -> None:
        """Append ``other``'s records after this chunk's (its index offsets shifted accordingly)."""
        for cid, parts in other.index.items():
            shifted = []
            for entries in parts:
                moved = entries.copy()
                moved[:, 1] += np.uint64(self.size)
                shifted.append(moved)
            self.index.setdefault(cid, []).extend(shifted)
        self.since = min(self.since, other.since) if self.parts else other.since
        self.parts.extend(other.parts)
        self.size += other.size
        self.start = min(self.start, other.start)
        self.end = max(self.end, other.end)


@dataclass(frozen=True)
class _ChunkJob:
    """A closed chunk for the writer thread: its records, time range and Message Index records."""

    records: bytes
    start: int
    end: int
    channels: tuple[int, ...]
    index_records: tuple[bytes, ...]
    counts: dict[int, int]



class _ChunkLog:
    """The chunks written so far, packed (about 160 bytes per chunk, not ~770 bytes of Python objects).

    A recorder's bag in per-topic chunks holds ~11 chunks per second of
    recording; a list of :class:`~shear_cell.recording.mcap_format.ChunkInfo`
    objects grew its memory by ~40 MB per hour. Kept here: each chunk's
    Chunk Index record (bytes, as the summary needs it), its start and end
    log times, file offset and message counts per channel, in typed arrays.
    """

    def __init__(self) -> None:
        self._index = bytearray()
        self._index_ends = array("Q")
        self._start = array("q")
        self._end = array("q")
        self._offset = array("Q")
        self._messages = array("Q")
        self._count_ends = array("Q")
        self._cids = array("H")
        self._ns = array("Q")
        self._totals: dict[int, int] = {}

    def __len__(self) -> int:
        return len(self._offset)

    def append(self, info: fmt.ChunkInfo) -> None:
        """Add one written chunk."""
        self._index += info.index_record()
        self._index_ends.append(len(self._index))
        self._start.append(info.start)
        self._end.append(info.end)
        self._offset.append(info.offset)
        self._messages.append(sum(info.counts.values()))
        for cid, n in info.counts.items():
            self._cids.append(cid)
            self._ns.append(n)
            self._totals[cid] = self._totals.get(cid, 0) + n
        self._count_ends.append(len(self._cids))

    def pop(self) -> int:
        """Forget the newest chunk; return its file offset (bytes)."""
        offset = self._offset.pop()
        for arr in (self._index_ends, self._start, self._end, self._messages, self._count_ends):
            arr.pop()
        keep_index = self._index_ends[-1] if self._index_ends else 0
        del self._index[keep_index:]
        keep = self._count_ends[-1] if self._count_ends else 0
        for cid, n in zip(self._cids[keep:], self._ns[keep:], strict=True):
            self._totals[cid] -= n
        del self._cids[keep:]
        del self._ns[keep:]
        return offset

    def index_records(self) -> bytes:
        """The Chunk Index records of every chunk, in order."""
        return bytes(self._index)

    def statistics(self) -> fmt.Statistics:
        """Messages per channel and log-time range (ns) of the chunks that hold messages."""
        messages = np.frombuffer(self._messages, dtype=np.uint64) if len(self) else np.zeros(0, np.uint64)
        full = messages > 0
        start = int(np.frombuffer(self._start, dtype=np.int64)[full].min()) if full.any() else 0
        end = int(np.frombuffer(self._end, dtype=np.int64)[full].max()) if full.any() else 0
        counts = {cid: n for cid, n in self._totals.items() if n}
        return fmt.Statistics(sum(counts.values()), start, end, counts)


class McapFileWriter:
    """Write one MCAP file (profile ``ros2``), crash-safe and chunk-compressed.

    Parameters
    ----------
    path : Path
        File to create (must not exist).
    compression : {'zstd', 'lz4', ''}
        Chunk compression ('' = none).
    level : int, optional
        zstd level (default :data:`shear_cell.recording.compression.DEFAULT_LEVEL`).
    chunk_size : int
        Uncompressed bytes after which a chunk is closed, > 0.
    flush_period : float
        Longest wall-clock time (s) a message waits in an open chunk, >= 0
        (0: every write call closes its chunk).
    threaded : bool
        Compress and write chunks in a background thread.
    chunking : {'auto', 'time', 'topic'}
        How messages are grouped into chunks (see the module docstring).
    fsync : bool
        ``fsync`` after every chunk and at close (survives power loss, costs
        a disk flush each time); without it the data reaches the kernel at
        once and survives any death of the process.
    library : str
        Written into the Header record.
    """

    def __init__(self, path: Path, *, compression: str = "zstd", level: int | None = None,
                 chunk_size: int = 2**20, flush_period: float = 0.5, threaded: bool = True,
                 chunking: str = "auto", fsync: bool = False, library: str = "shear_cell") -> None:
        self.path = Path(path)
        self.compression = compression
        self._compress = comp.compressor(compression, level)
        if not chunk_size > 0:
            raise ValueError(f"chunk_size={chunk_size!r}: expected > 0 bytes")
        if not flush_period >= 0:
            raise ValueError(f"flush_period={flush_period!r}: expected >= 0 s")
        if chunking not in CHUNKINGS:
            raise ValueError(f"chunking={chunking!r}: expected one of {', '.join(CHUNKINGS)}")
        self.chunking = chunking
        self.chunk_size = int(chunk_size)
        self.flush_period = float(flush_period)
        self._fsync = bool(fsync)
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        with contextlib.suppress(OSError):  # held while writing: recovery refuses a live file (if the fs locks)
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        self._pos = 0
        self._good_end = 0  # end of the last complete record group (what survives a failed write)
        self._error: OSError | None = None
        self._closed = False
        self._chunks = _ChunkLog()
        self.schemas: list[fmt.SchemaInfo] = []
        self.channels: list[fmt.ChannelInfo] = []
        self._metadata: list[tuple[str, dict[str, str]]] = []
        self._pending: dict[int, _Pending] = {}  # open chunks: _SHARED, or a channel id ('topic' chunking)
        self.counts: dict[int, int] = {}
        self.start_ns = 2**63 - 1
        self.end_ns = 0
        self._queue: queue.Queue[_ChunkJob | bytes | None] | None = None
        self._thread: threading.Thread | None = None
        self._emit(fmt.MAGIC + fmt.header_record("ros2", library))
        if threaded:
            self._queue = queue.Queue(maxsize=_QUEUE_CHUNKS)
            self._thread = threading.Thread(target=self._work, name=f"mcap-writer {self.path.name}", daemon=True)
            self._thread.start()

    # --- definitions ------------------------------------------------------------

    def add_schema(self, name: str, encoding: str, data: str) -> int:
        """Register a message type; returns its schema id. Written to the file at once."""
        schema = fmt.SchemaInfo(len(self.schemas) + 1, name, encoding, data)
        self.schemas.append(schema)
        self._submit(fmt.schema_record(schema))
        return schema.id

    def add_channel(self, topic: str, schema_id: int, message_encoding: str = "cdr",
                    metadata: Mapping[str, str] | None = None) -> int:
        """Register a channel; returns its id (1, 2, ...). Written to the file at once."""
        channel = fmt.ChannelInfo(len(self.channels) + 1, schema_id, topic, message_encoding, dict(metadata or {}))
        self.channels.append(channel)
        self.counts[channel.id] = 0
        self._submit(fmt.channel_record(channel))
        return channel.id

    def add_topic(self, topic: str, msgtype: str, msgdef_encoding: str, msgdef: str, digest: str,
                  qos_text: str) -> int:
        """Schema (once per type) and channel of a rosbag2 topic; returns the channel id."""
        schema_id = next((s.id for s in self.schemas if s.name == msgtype), 0)
        if not schema_id:
            schema_id = self.add_schema(msgtype, msgdef_encoding, msgdef)
        return self.add_channel(topic, schema_id, "cdr", {"offered_qos_profiles": qos_text,
                                                          "topic_type_hash": digest})

    def set_metadata(self, name: str, entries: Mapping[str, str]) -> None:
        """A Metadata record written at close (replaces an earlier one of the same name)."""
        self._metadata = [(n, e) for n, e in self._metadata if n != name] + [(name, dict(entries))]

    # --- messages ---------------------------------------------------------------

    def write_messages(self, channels: NDArray[np.integer], log_ns: NDArray[np.integer],
                       payloads: Sequence[bytes]) -> None:
        """Write messages of any channels in the order given (log times in ns, >= 0)."""
        self._check_open()
        cids = np.asarray(channels, dtype=np.int64)
        stamps = np.asarray(log_ns, dtype=np.int64)
        n = len(payloads)
        if cids.shape != (n,) or stamps.shape != (n,):
            raise ValueError(f"write_messages: {cids.shape} channels, {stamps.shape} times, {n} payloads")
        if n == 0:
            return
        if self.chunking == "time":
            buf, offsets, sizes = _variable_records(cids, stamps, payloads)
            self._append(_SHARED, memoryview(buf), offsets, sizes, cids, stamps)
        else:
            for c in np.unique(cids).tolist():
                sel = np.flatnonzero(cids == c)
                mine = payloads if sel.size == n else [payloads[i] for i in sel.tolist()]
                buf, offsets, sizes = _variable_records(cids[sel], stamps[sel], mine)
                self._append(int(c), memoryview(buf), offsets, sizes, int(c), stamps[sel])
        self._account(cids, stamps)
        self._flush_if_due()

    def _append(self, key: int, view: memoryview, offsets: NDArray[np.int64], sizes: NDArray[np.int64],
                cids: NDArray[np.int64] | int, stamps: NDArray[np.int64]) -> None:
        """Records (``view``, at ``offsets``) into the open chunk ``key``, closing it each time it is full."""
        open_size = self._pending[key].size if key in self._pending else 0
        chunk_no = (open_size + offsets) // self.chunk_size
        bounds = np.searchsorted(chunk_no, np.arange(int(chunk_no[-1]) + 2))
        for k in range(len(bounds) - 1):
            a, b = int(bounds[k]), int(bounds[k + 1])
            if b > a:
                lo = int(offsets[a])
                hi = int(offsets[b - 1] + sizes[b - 1])
                self._add_segment(key, view[lo:hi], offsets[a:b] - lo,
                                  cids if isinstance(cids, int) else cids[a:b], stamps[a:b])
            if k < len(bounds) - 2:
                self._close_chunk(key)

    def write_blocks(self, blocks: Sequence[Block]) -> None:
        """Write one time-sorted block per channel, all covering the same time span.

        With ``'time'`` (and ``'auto'``) chunking the messages are cut into
        MCAP chunks by log time (messages of equal time: in block order), so
        the chunks do not overlap in time and a reader sorting within each
        chunk sees the global time order; with ``'topic'`` chunking each
        block goes into its channel's own chunks.
        """
        self._check_open()
        built = []
        for cid, log_ns, payloads in blocks:
            stamps = np.asarray(log_ns, dtype=np.int64)
            if stamps.size == 0:
                continue
            if isinstance(payloads, np.ndarray):
                arr, offsets, sizes = _fixed_records(int(cid), stamps, payloads)
                view = arr.data
            else:
                buf, offsets, sizes = _variable_records(np.full(stamps.size, cid), stamps, payloads)
                view = memoryview(buf)
            built.append((int(cid), stamps, view, offsets, sizes))
        if not built:
            return
        if self.chunking == "topic":
            for cid, stamps, view, offsets, sizes in built:
                self._append(cid, view, offsets, sizes, cid, stamps)
                self._account(np.full(1, cid), stamps)
            self._flush_if_due()
            return
        open_size = self._pending[_SHARED].size if _SHARED in self._pending else 0
        t_all = np.concatenate([b[1] for b in built])
        s_all = np.concatenate([b[4] for b in built])
        order = np.argsort(t_all, kind="stable")
        before = np.empty_like(s_all)
        before[order] = open_size + np.cumsum(s_all[order]) - s_all[order]
        chunk_all = before // self.chunk_size
        n_chunks = int(chunk_all.max()) + 1
        pieces = []
        pos = 0
        for cid, stamps, view, offsets, sizes in built:
            chunk_no = chunk_all[pos:pos + stamps.size]
            pos += stamps.size
            pieces.append((cid, stamps, view, offsets, sizes, np.searchsorted(chunk_no, np.arange(n_chunks + 1))))
        for k in range(n_chunks):
            for cid, stamps, view, offsets, sizes, bounds in pieces:
                a, b = int(bounds[k]), int(bounds[k + 1])
                if b > a:
                    lo = int(offsets[a])
                    hi = int(offsets[b - 1] + sizes[b - 1])
                    self._add_segment(_SHARED, view[lo:hi], offsets[a:b] - lo, cid, stamps[a:b])
            if k < n_chunks - 1:
                self._close_chunk(_SHARED)
        for cid, stamps, *_ in built:
            self._account(np.full(1, cid), stamps)
        self._flush_if_due()

    def _account(self, cids: NDArray[np.int64], stamps: NDArray[np.int64]) -> None:
        if cids.size == 1:
            self.counts[int(cids[0])] += stamps.size
        else:
            uniq, counts = np.unique(cids, return_counts=True)
            for c, k in zip(uniq.tolist(), counts.tolist(), strict=True):
                self.counts[c] += k
        self.start_ns = min(self.start_ns, int(stamps.min()))
        self.end_ns = max(self.end_ns, int(stamps.max()))

    def _add_segment(self, key: int, data: memoryview, rel_offsets: NDArray[np.int64],
                     cids: NDArray[np.int64] | int, stamps: NDArray[np.int64]) -> None:
        p = self._pending.setdefault(key, _Pending())
        if not p.parts:
            p.since = time.monotonic()
        entries = np.empty((stamps.size, 2), dtype=np.uint64)
        entries[:, 0] = stamps
        entries[:, 1] = p.size + rel_offsets
        if isinstance(cids, int):
            p.index.setdefault(cids, []).append(entries)
        else:
            for c in np.unique(cids).tolist():
                p.index.setdefault(int(c), []).append(entries[cids == c])
        p.parts.append(data)
        p.size += len(data)
        p.start = min(p.start, int(stamps.min()))
        p.end = max(p.end, int(stamps.max()))

    def _close_chunk(self, key: int) -> None:
        """Close the open chunk ``key``."""
        p = self._pending.pop(key, None)
        if p is not None and p.parts:
            self._submit_chunk(p)

    def _close_all(self) -> None:
        """Close every open chunk; with 'topic' chunking the quiet channels share one."""
        open_ = [p for p in self._pending.values() if p.parts]
        self._pending = {}
        own = self.chunk_size // _OWN_CHUNK_FRACTION
        shared: _Pending | None = None
        for p in open_:
            if self.chunking == "time" or p.size >= own or len(open_) == 1:
                self._submit_chunk(p)
            elif shared is None:
                shared = p
            else:
                shared.absorb(p)
        if shared is not None:
            self._submit_chunk(shared)

    def _submit_chunk(self, p: _Pending) -> None:
        index = {cid: (np.concatenate(parts) if len(parts) > 1 else parts[0]) for cid, parts in p.index.items()}
        cids = tuple(index)
        job = _ChunkJob(b"".join(p.parts), p.start, p.end, cids,
                        tuple(fmt.message_index_records(cids, [index[c] for c in cids])),
                        {c: int(e.shape[0]) for c, e in index.items()})
        self._submit(job)

    def _flush_if_due(self) -> None:
        since = min((p.since for p in self._pending.values() if p.parts), default=None)
        if since is not None and time.monotonic() - since >= self.flush_period:
            self._close_all()

    def flush(self) -> None:
        """Close the open chunk and wait until every chunk is in the file (then it survives a kill)."""
        self._check_open()
        self._close_all()
        if self._queue is not None:
            self._queue.join()
        if self._error is not None:
            self._fail()

    def flush_if_due(self) -> None:
        """Close the open chunk if its first message waited ``flush_period`` (call it from an idle timer)."""
        self._check_open()
        self._flush_if_due()

    # --- output -----------------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"{self.path}: the MCAP writer is closed")
        if self._error is not None:
            self._fail()

    def _submit(self, item: _ChunkJob | bytes) -> None:
        if self._queue is None:
            self._process(item)
            if self._error is not None:
                self._fail()
            return
        while True:
            if self._error is not None:
                self._fail()
            try:
                self._queue.put(item, timeout=0.1)
                return
            except queue.Full:
                if self._thread is not None and not self._thread.is_alive():
                    raise RuntimeError(f"{self.path}: the MCAP writer thread died") from None

    def _work(self) -> None:
        assert self._queue is not None
        while True:
            item = self._queue.get()
            try:
                if item is None:
                    return
                if self._error is None:
                    self._process(item)
            except Exception as err:  # a bug must not leave the producer waiting on a full queue
                self._error = OSError(errno.EIO, f"MCAP writer thread failed: {err!r}")
            finally:
                self._queue.task_done()

    def _process(self, item: _ChunkJob | bytes) -> None:
        try:
            if isinstance(item, bytes):
                self._emit(item)
            else:
                self._emit_chunk(item)
        except OSError as err:
            self._error = err
            with contextlib.suppress(OSError):
                self._cut()  # give the partial record's space back

    def _cut(self) -> None:
        """Truncate the file to the end of its last complete record and write on from there."""
        os.ftruncate(self._fd, self._good_end)
        os.lseek(self._fd, self._good_end, os.SEEK_SET)
        self._pos = self._good_end

    def _emit(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            n = _os_write(self._fd, view)
            view = view[n:]
            self._pos += n
        self._good_end = self._pos

    def _emit_chunk(self, job: _ChunkJob) -> None:
        """Compress, checksum and write one chunk with its message indices (the GIL is free for the first two)."""
        raw = job.records
        packed = self._compress(raw)
        head = fmt.chunk_record_head(job.start, job.end, len(raw), zlib.crc32(raw), self.compression, len(packed))
        offset = self._pos
        length = len(head) + len(packed)
        offsets = {}
        at = offset + length
        for cid, rec in zip(job.channels, job.index_records, strict=True):
            offsets[cid] = at
            at += len(rec)
        self._emit(b"".join((head, packed, *job.index_records)))
        if self._fsync:
            os.fsync(self._fd)
        self._chunks.append(fmt.ChunkInfo(job.start, job.end, offset, length, offsets, at - offset - length,
                                          self.compression, len(packed), len(raw), job.counts))

    def _stop_thread(self) -> None:
        if self._thread is not None and self._queue is not None:
            while self._thread.is_alive():
                try:
                    self._queue.put(None, timeout=0.1)
                    break
                except queue.Full:
                    continue
            self._thread.join()
            self._thread = None

    def _finish(self) -> None:
        """Metadata, Data End, summary and footer at the current end of the file."""
        data = bytearray()
        meta_index = []
        for name, entries in self._metadata:
            rec = fmt.metadata_record(name, entries)
            meta_index.append((self._pos + len(data), len(rec), name))
            data += rec
        data += fmt.data_end_record()
        data += fmt.summary_and_footer(self._pos + len(data), self.schemas, self.channels,
                                       (self._chunks.index_records(), len(self._chunks)),
                                     meta_index, self.statistics)
        self._emit(bytes(data))
        if self._fsync:
            os.fsync(self._fd)

    def _fail(self) -> None:
        """After a failed write: finish the file at its last complete chunk, close, raise StorageFullError."""
        cause = self._error
        assert cause is not None
        self._closed = True
        self._stop_thread()
        finished = False
        dropped = 0
        while not finished:
            try:
                self._cut()
                self._finish()
                finished = True
            except OSError:
                if self._metadata:  # the rosbag2 metadata record is optional: make room without it
                    self._metadata = []
                elif self._chunks:  # then give up the newest chunks until the summary fits
                    self._good_end = self._chunks.pop()
                    dropped += 1
                else:
                    break
        if not finished:
            with contextlib.suppress(OSError):
                self._cut()
        os.close(self._fd)
        stats = self._chunks.statistics()
        raise StorageFullError(self.path, cause, finished, stats.message_count, stats.end, dropped)

    def close(self, serialized_metadata: str | None = None) -> None:
        """Write the open chunk, the metadata and the summary; close the file.

        ``serialized_metadata`` (the bag's metadata YAML) goes into the
        ``rosbag2`` Metadata record, with ``ROS_DISTRO`` as rosbag2 writes it.
        """
        if self._closed:
            return
        if serialized_metadata is not None:
            self.set_metadata("rosbag2", {"ROS_DISTRO": ROS_DISTRO, "serialized_metadata": serialized_metadata})
        if self._error is None:
            self._close_all()
        self._stop_thread()
        if self._error is not None:
            self._fail()
        self._closed = True
        try:
            self._finish()
        except OSError as err:
            self._error = err
            self._closed = False
            self._fail()
        os.close(self._fd)

    def abort(self) -> None:
        """Stop without finishing the file (what was written stays: recoverable)."""
        if self._closed:
            return
        self._closed = True
        self._stop_thread()
        os.close(self._fd)

    @property
    def chunk_count(self) -> int:
        """Chunks written so far (complete only after close)."""
        return len(self._chunks)

    @property
    def statistics(self) -> fmt.Statistics:
        """Messages per channel and time range of the chunks in the file (exact after close)."""
        stats = self._chunks.statistics()
        return fmt.Statistics(stats.message_count, stats.start, stats.end,
                            {c.id: stats.channel_counts.get(c.id, 0) for c in self.channels})

    @property
    def bytes_written(self) -> int:
        """Bytes in the file so far."""
        return self._pos


def _fixed_records(cid: int, stamps: NDArray[np.int64], payloads: NDArray[np.uint8]
                   ) -> tuple[NDArray[np.uint8], NDArray[np.int64], NDArray[np.int64]]:
    """Message records of ``n`` equal-size payloads (an (n, size) uint8 array) as one buffer.

    Built as 2-D byte slices (constant head, the two time stamps, the payload), which numpy
    copies row-block by row-block: about the cost of one memcpy of the records.
    """
    n, size = payloads.shape
    step = _HEAD_SIZE + size
    head = np.zeros(1, dtype=_MESSAGE_HEAD)
    head["op"] = fmt.OP.MESSAGE
    head["length"] = 22 + size
    head["channel"] = cid
    rec = np.empty((n, step), dtype=np.uint8)
    rec[:, :15] = head.view(np.uint8)[:15]  # op, length, channel, sequence 0
    t = np.ascontiguousarray(stamps, dtype="<u8").view(np.uint8).reshape(n, 8)
    rec[:, 15:23] = t  # log time
    rec[:, 23:31] = t  # publish time (= log time, as rosbag2 writes)
    rec[:, _HEAD_SIZE:] = payloads
    return rec.reshape(-1), np.arange(n, dtype=np.int64) * step, np.full(n, step, dtype=np.int64)


def _variable_records(cids: NDArray[np.int64], stamps: NDArray[np.int64], payloads: Sequence[bytes]
                      ) -> tuple[bytes, NDArray[np.int64], NDArray[np.int64]]:
    """Message records of payloads of any size, in order, as one buffer."""
    n = len(payloads)
    lengths = np.fromiter(map(len, payloads), dtype=np.int64, count=n)
    head = np.empty(n, dtype=_MESSAGE_HEAD)
    head["op"] = fmt.OP.MESSAGE
    head["length"] = 22 + lengths
    head["channel"] = cids
    head["sequence"] = 0
    head["log_time"] = stamps
    head["publish_time"] = stamps
    hbuf = head.tobytes()
    parts: list[bytes] = [b""] * (2 * n)
    parts[0::2] = [hbuf[i:i + _HEAD_SIZE] for i in range(0, n * _HEAD_SIZE, _HEAD_SIZE)]
    parts[1::2] = payloads
    sizes = _HEAD_SIZE + lengths
    offsets = np.cumsum(sizes) - sizes
    return b"".join(parts), offsets, sizes
