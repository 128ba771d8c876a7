"""Fast reading of one topic from MCAP files: only the chunks that hold it, payloads as arrays.

The rosbags MCAP reader parses every record of every chunk in Python, and
it merges chunks that overlap in time by decompressing all of them first
(a recorder bag whose every chunk holds one message stamped 0 is read
whole into memory for any topic). MCAP chunks carry a Message Index per
channel, stored uncompressed after the chunk: the log time and the offset
of each of the channel's records inside the decompressed chunk. This
module reads those indices (rosbags has already parsed the Chunk Index
records of the summary when it opened the bag), decompresses only the
chunks that hold the topic, and cuts the payloads out with numpy: when
all of a chunk's messages of the topic have the same size (fixed-layout
messages, e.g. every JointState of our writer) they come out as one
(n, size) uint8 array, never as a Python object per message: a strided
view into the decompressed chunk when the records lie evenly spaced (a
run of one topic's records, as our writer puts them), else copied out run
by run.

Messages come out in exactly the order the rosbags reader gives them:
by log time, ties by the chunk's file offset, then by position in the
chunk (within a chunk rosbags sorts stably by log time; across chunks it
merges by (log time, chunk offset)), files one after the other. Chunks
whose time ranges overlap are merged: a chunk's messages are held until
no chunk still unread can hold an earlier one (the earliest log time of
the topic in every chunk is read from the indices beforehand), so memory
stays bounded by the overlap of the topic's own times, not by the bag.
Where an assumption does not hold (another storage, file or message
compression, a file without chunk indices, an unknown chunk compression)
:func:`topic_batches` returns None and the caller uses the rosbags reader;
test_bag.py checks both paths agree message for message.
"""
from __future__ import annotations

import itertools
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.lib.stride_tricks import as_strided, sliding_window_view
from numpy.typing import NDArray

from shear_cell.recording.chunk_table import ChunkTable, compact_chunk_index
from shear_cell.recording.compression import decompress

__all__ = ["Batch", "compact_chunk_indices", "concat_batches", "topic_batches", "topic_messages"]

_MESSAGE_OP = 0x05
_INDEX_OP = 0x07
_RECORD_HEAD = 1 + 8  # opcode + record length
_MESSAGE_HEAD = 2 + 4 + 8 + 8  # channel, sequence, log_time, publish_time
_PAYLOAD_AT = _RECORD_HEAD + _MESSAGE_HEAD  # 31: payload offset inside a Message record
_CHUNK_CRC_AT = _RECORD_HEAD + 24  # uncompressed CRC32 inside a Chunk record
_NEVER = 2**63
#: Runs of evenly spaced records are read in place (views) when they average at least this many rows;
#: shorter runs are gathered at once (a view per run costs ~10 us).
_VIEW_ROWS = 256
#: The head of a Message record up to its channel id (opcode, record length, channel), read in place.
_HEAD = np.dtype([("op", "u1"), ("length", "<u8"), ("channel", "<u2")])

#: Payloads of a batch: an (n, size) uint8 array when all have the same size, else a list of bytes.
Payloads = NDArray[np.uint8] | list[bytes]


@dataclass(frozen=True)
class Batch:
    """Messages of one topic in read order.

    Attributes
    ----------
    log_ns : ndarray of int64, shape (n,)
        Log times (ns).
    payloads : ndarray of uint8, shape (n, size), or list of bytes
        The CDR payloads; an array when all have the same size.
    """

    log_ns: NDArray[np.int64]
    payloads: Payloads

    def __len__(self) -> int:
        return int(self.log_ns.shape[0])

    def split(self, k: int) -> tuple[Batch, Batch]:
        """The first ``k`` messages and the rest (views where possible)."""
        return Batch(self.log_ns[:k], self.payloads[:k]), Batch(self.log_ns[k:], self.payloads[k:])

    def take(self, order: NDArray[np.int64]) -> Batch:
        """The messages at positions ``order``."""
        if isinstance(self.payloads, np.ndarray):
            return Batch(self.log_ns[order], self.payloads[order])
        return Batch(self.log_ns[order], [self.payloads[i] for i in order.tolist()])


def as_bytes(payloads: Payloads) -> list[bytes]:
    """The payloads as a list of bytes (one object per message)."""
    if isinstance(payloads, list):
        return payloads
    buf = payloads.tobytes()
    size = payloads.shape[1] if payloads.ndim == 2 else 0
    return [buf[i:i + size] for i in range(0, len(buf), size)] if size else [b""] * payloads.shape[0]


def concat_batches(batches: Sequence[Batch]) -> Batch:
    """One batch of ``batches`` in order (an array if every part is an array of one width)."""
    if len(batches) == 1:
        return batches[0]
    log = np.concatenate([b.log_ns for b in batches]) if batches else np.empty(0, dtype=np.int64)
    arrays = [b.payloads for b in batches if isinstance(b.payloads, np.ndarray)]
    if len(arrays) == len(batches) and len({a.shape[1] for a in arrays}) <= 1:
        return Batch(log, np.concatenate(arrays) if arrays else np.empty((0, 0), dtype=np.uint8))
    return Batch(log, [p for b in batches for p in as_bytes(b.payloads)])


# --- the plan: which chunks hold the topic, and the earliest time of the topic in each -------------

@dataclass(frozen=True)
class _ChunkRef:
    """A chunk holding the topic: where it is and bounds of the topic's log times in it (ns)."""

    storage: Any  # rosbags McapReader
    table: ChunkTable
    row: int
    cids: tuple[int, ...]
    first: int  # no message of the topic in the chunk is earlier (ns)

    @property
    def chunk(self) -> Any:
        """The rosbags ChunkInfo (built from the table)."""
        return self.table[self.row]

    @property
    def offset(self) -> int:
        """The chunk's file offset."""
        return int(self.table.column("chunk_start_offset")[self.row])


def _candidates(reader: Any) -> list[Any]:
    """The storages behind an open rosbags Reader (one per file of a bag directory)."""
    storage = reader.storage
    inner = getattr(storage, "storages", None)
    return list(inner) if inner is not None else [storage]


def compact_chunk_indices(reader: Any) -> int:
    """Hold the chunk index of every MCAP file of an open rosbags Reader in arrays (:class:`ChunkTable`).

    Returns the number of files whose index was replaced.
    """
    return sum(compact_chunk_index(s) for s in _candidates(reader) if type(s).__name__ == "McapReader")


def _storages(reader: Any) -> list[Any] | None:
    """The rosbags McapReader objects behind an open rosbags Reader, or None."""
    meta = getattr(reader.storage, "metadata", None)
    if getattr(reader.storage, "storages", None) is not None and getattr(meta, "compression_mode", None):
        return None  # a bag directory with 'file' or 'message' compression
    candidates = _candidates(reader)
    if not candidates or any(type(s).__name__ != "McapReader" for s in candidates):
        return None
    if not all(hasattr(s, a) for s in candidates for a in ("chunks", "channels", "bio")):
        return None
    return candidates


def _read_exact(bio: Any, offset: int, size: int) -> bytes:
    bio.seek(offset)
    data = bio.read(size)
    if len(data) != size:
        raise ValueError(f"truncated MCAP record at offset {offset}")
    return bytes(data)


def _index_entries(bio: Any, chunk: Any, cids: tuple[int, ...]) -> NDArray[np.int64]:
    """(log time, offset) of the channels' records in ``chunk``, in record order, as rosbags keeps them.

    rosbags yields only the records whose log time lies in the chunk's
    declared range; so do we.
    """
    parts = []
    for cid in cids:
        at = chunk.message_index_offsets.get(cid)
        if at is None:
            continue
        # message index record: op, length, channel, u32 byte length, (log_time, offset)*
        head = _read_exact(bio, at, _RECORD_HEAD + 2 + 4)
        if head[0] != _INDEX_OP or int.from_bytes(head[9:11], "little") != cid:
            raise ValueError(f"no message index of channel {cid} at offset {at}")
        nbytes = int.from_bytes(head[11:15], "little")
        parts.append(np.frombuffer(_read_exact(bio, at + 15, nbytes), dtype="<u8").reshape(-1, 2))
    if not parts:
        return np.empty((0, 2), dtype=np.int64)
    entries = (np.concatenate(parts) if len(parts) > 1 else parts[0]).astype(np.int64)
    if len(parts) > 1 or np.any(np.diff(entries[:, 1]) < 0):
        entries = entries[np.argsort(entries[:, 1], kind="stable")]
    log = entries[:, 0]
    keep = (log >= chunk.message_start_time) & (log <= chunk.message_end_time)
    return entries if keep.all() else entries[keep]


def _plan(storage: Any, topic: str) -> list[_ChunkRef] | None:
    """The chunks of ``storage`` holding ``topic``, or None when the fast path does not apply."""
    cids = tuple(sorted(cid for cid, ch in storage.channels.items() if ch.topic == topic))
    if not cids:
        return []
    if not storage.chunks:
        return None  # rosbags scans an unindexed file record by record
    table = storage.chunks if isinstance(storage.chunks, ChunkTable) else ChunkTable(storage.chunks)
    rows = table.rows_with(cids)
    rows = rows[np.argsort(table.column("chunk_start_offset")[rows], kind="stable")]   # in file order
    start, end = table.column("message_start_time")[rows], table.column("message_end_time")[rows]
    known = [table.compressions.index(c) for c in ("", "zstd", "lz4") if c in table.compressions]
    if not np.isin(table.compression[rows], known).all():
        return None
    if bool(np.all(end[:-1] <= start[1:])):
        # chunks in time order (our writer's): their declared start times bound the topic's well enough
        return [_ChunkRef(storage, table, r, cids, t) for r, t in zip(rows.tolist(), start.tolist(), strict=True)]
    refs = []
    for r in rows.tolist():  # overlapping chunks: the topic's own earliest time in each, from its index
        log = _index_entries(storage.bio, table[r], cids)[:, 0]
        if log.size:
            refs.append(_ChunkRef(storage, table, r, cids, int(log.min())))
    return refs


# --- one chunk ------------------------------------------------------------------------------

def _runs(starts: NDArray[np.int64]) -> list[tuple[int, int, int]]:
    """Runs ``[a, b)`` of evenly spaced (increasing) starts, with their spacing (0 for a run of one)."""
    n = starts.size
    if n < 2:
        return [(0, n, 0)] if n else []
    steps = np.diff(starts)
    # a new run starts at element k + 2 where the spacing changes between k -> k+1 and k+1 -> k+2
    bounds = [0, *(np.flatnonzero(steps[1:] != steps[:-1]) + 2).tolist(), n]
    return [(a, b, int(steps[a]) if b - a > 1 else 0) for a, b in itertools.pairwise(bounds)]


def _strided(u8: NDArray[np.uint8], at: int, rows: int, step: int, dtype: np.dtype[Any] | None = None,
             size: int = 0) -> NDArray[Any]:
    """A read-only view of ``rows`` items ``step`` bytes apart from ``u8[at]``: records of ``dtype``, or
    (rows, size) bytes. Exact whatever the spacing (rows may overlap: the bytes are those of each record)."""
    if dtype is not None:
        return as_strided(u8[at:at + dtype.itemsize].view(dtype), shape=(rows,), strides=(step,), writeable=False)
    return as_strided(u8[at:], shape=(rows, size), strides=(step, 1), writeable=False)


def _read_chunk(ref: _ChunkRef) -> tuple[NDArray[np.int64], NDArray[np.int64], list[Batch]]:
    """(log times, record offsets, batches) of the topic's messages in one chunk, in record order.

    The batches are consecutive runs of the messages: per long run of evenly
    spaced fixed-size records a strided view into the decompressed chunk
    (no copy), else one copied array, else (messages of several sizes) bytes.
    """
    chunk = ref.chunk
    bio = ref.storage.bio
    entries = _index_entries(bio, chunk, ref.cids)
    crc = int.from_bytes(_read_exact(bio, chunk.chunk_start_offset + _CHUNK_CRC_AT, 4), "little")
    data = _read_exact(bio, chunk.chunk_start_offset + _RECORD_HEAD + 40 + len(chunk.compression),
                       chunk.compressed_size)
    raw = decompress(data, chunk.compression, chunk.uncompressed_size)
    if len(raw) != chunk.uncompressed_size or (crc and zlib.crc32(raw) != crc):
        raise ValueError(f"bad MCAP chunk at offset {chunk.chunk_start_offset}")
    log_time, offsets = entries[:, 0], entries[:, 1]
    u8 = np.frombuffer(raw, dtype=np.uint8)
    n = offsets.size
    where = f"message index does not match MCAP chunk at {chunk.chunk_start_offset}"
    if n and (offsets[0] < 0 or offsets[-1] + _PAYLOAD_AT > u8.size):
        raise ValueError(where)
    runs = _runs(offsets)
    few = len(runs) <= max(1, n // _VIEW_ROWS)  # long runs (one topic's records written together): views
    if few:  # record heads read in place, run by run
        heads = [_strided(u8, int(offsets[a]), b - a, step, _HEAD) for a, b, step in runs]
        ops = np.concatenate([h["op"] for h in heads]) if heads else np.empty(0, dtype=np.uint8)
        lengths = np.concatenate([h["length"] for h in heads]).astype(np.int64) if heads else offsets.copy()
        channels = np.concatenate([h["channel"] for h in heads]) if heads else np.empty(0, dtype=np.uint16)
    else:  # short runs or scattered records: one gather (cheaper than a view per run)
        ops = u8[offsets]
        head_bytes = sliding_window_view(u8, 10)[offsets + 1]
        lengths = head_bytes[:, :8].copy().view("<u8").reshape(-1).astype(np.int64)
        channels = head_bytes[:, 8:10].copy().view("<u2").reshape(-1)
    mine = channels == ref.cids[0] if len(ref.cids) == 1 else np.isin(channels, ref.cids)
    if np.any(ops != _MESSAGE_OP) or np.any(lengths < _MESSAGE_HEAD) \
            or np.any(offsets + _RECORD_HEAD + lengths > u8.size) or not mine.all():
        raise ValueError(where)
    sizes = lengths - _MESSAGE_HEAD
    starts = offsets + _PAYLOAD_AT
    if not n or sizes.min() != sizes.max():
        return log_time, offsets, [Batch(log_time, [raw[s:s + k] for s, k in zip(starts.tolist(), sizes.tolist(),
                                                                                 strict=True)])]
    size = int(sizes[0])
    if not few:
        return log_time, offsets, [Batch(log_time, sliding_window_view(u8, size)[starts])]  # a copy
    views = [_strided(u8, int(starts[a]), b - a, step, size=size) for a, b, step in runs]
    if 2 * n * size < u8.nbytes:  # views would keep the whole decompressed chunk alive for a few rows
        return log_time, offsets, [Batch(log_time, np.concatenate(views))]  # a copy
    return log_time, offsets, [Batch(log_time[a:b], v) for (a, b, _), v in zip(runs, views, strict=True)]


# --- merging chunks in the rosbags order --------------------------------------------------------

@dataclass
class _Held:
    """Messages read but not yet given out, with their sort keys."""

    log: NDArray[np.int64]
    chunk_at: NDArray[np.int64]
    offset: NDArray[np.int64]
    batch: Batch


def _merge(refs: list[_ChunkRef]) -> Iterator[Batch]:
    """Batches of the topic in rosbags order, reading the chunks by their earliest time of the topic."""
    todo = sorted(refs, key=lambda r: (r.first, r.offset))
    held: list[_Held] = []
    held_min = _NEVER
    for j, ref in enumerate(todo):
        log, offsets, runs = _read_chunk(ref)
        upcoming = todo[j + 1].first if j + 1 < len(todo) else _NEVER
        in_order = log.size < 2 or bool(np.all(log[1:] >= log[:-1]))
        if not held and in_order and (log.size == 0 or log[-1] < upcoming):
            yield from runs  # the usual case: nothing overlaps, nothing to sort
            continue
        at = np.full(log.size, ref.offset, dtype=np.int64)
        held.append(_Held(log, at, offsets, concat_batches(runs)))
        held_min = min(held_min, int(log.min()) if log.size else _NEVER)
        if held_min >= upcoming:
            continue  # an unread chunk may still hold earlier messages
        yield from _release(held, upcoming)  # after the last chunk (upcoming = never): everything
        held_min = min((int(h.log.min()) for h in held if h.log.size), default=_NEVER)


def _release(held: list[_Held], before: int) -> Iterator[Batch]:
    """Give out the held messages with log time < ``before``, in order; keep the rest in ``held``."""
    log = np.concatenate([h.log for h in held])
    chunk_at = np.concatenate([h.chunk_at for h in held])
    offset = np.concatenate([h.offset for h in held])
    batch = concat_batches([h.batch for h in held])
    order = np.lexsort((offset, chunk_at, log))
    n_out = int(np.searchsorted(log[order], before, side="left"))
    held.clear()
    if n_out < order.size:
        rest = order[n_out:]
        held.append(_Held(log[rest], chunk_at[rest], offset[rest], batch.take(rest)))
    if n_out:
        yield batch.take(order[:n_out])


def topic_batches(reader: Any, topic: str) -> Iterator[Batch] | None:
    """Messages of ``topic`` as batches in rosbags order, or None when the fast path does not apply.

    Parameters
    ----------
    reader : rosbags.rosbag2.Reader
        An open reader.
    topic : str
        Topic name.

    Returns
    -------
    iterator of Batch or None
        None: use the rosbags reader (another storage, file or message
        compression, an unindexed file, an unknown chunk compression).

    Raises
    ------
    ValueError
        (while iterating) A chunk or message index that does not match its records.
    """
    storages = _storages(reader)
    if storages is None:
        return None
    plans = []
    for storage in storages:
        plan = _plan(storage, topic)
        if plan is None:
            return None
        plans.append(plan)

    def generate() -> Iterator[Batch]:
        for refs in plans:  # files one after the other, as rosbags reads them
            yield from _merge(refs)

    return generate()


def topic_messages(reader: Any, topic: str) -> Iterator[tuple[NDArray[np.int64], list[bytes]]] | None:
    """Messages of ``topic`` batch by batch as (log times in ns, list of CDR bytes), or None.

    The form of :func:`topic_batches` with one bytes object per message.
    """
    batches = topic_batches(reader, topic)
    if batches is None:
        return None
    return ((b.log_ns, as_bytes(b.payloads)) for b in batches)

