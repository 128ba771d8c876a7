"""Fast extraction of one topic from MCAP files through their message indices.

The rosbags MCAP reader parses every record of every chunk in Python, so
reading one topic of a bag costs as much as reading all of them. MCAP
chunks carry a Message Index per channel (log time and offset of each of
its records inside the decompressed chunk); this module uses those
indices and numpy to pull out only the wanted records (measured: the
encoder topic of a 4-topic offline bag, 100k messages, 0.20 s instead of
0.49 s of CPU).

It reuses the index rosbags has already parsed when opening the bag
(``McapReader.chunks`` and ``.channels``, rosbags 0.11) and yields the
messages in exactly the order the rosbags reader would (log time, then
file order). Whenever an assumption does not hold (other storage, file or
message compression, a topic on several channels, chunks overlapping in
time, a missing index) :func:`topic_messages` returns None and the caller
uses the rosbags reader instead; test_bag.py checks both paths agree.
"""
from __future__ import annotations

import itertools
from binascii import crc32
from collections.abc import Iterator
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shear_cell.recording.compression import decompress

__all__ = ["topic_messages"]

_MESSAGE_OP = 0x05
_INDEX_OP = 0x07
_RECORD_HEAD = 1 + 8  # opcode + record length
_MESSAGE_HEAD = 2 + 4 + 8 + 8  # channel, sequence, log_time, publish_time


def _storages(reader: Any) -> list[Any] | None:
    """The rosbags McapReader objects behind an open rosbags Reader, or None."""
    storage = reader.storage
    inner = getattr(storage, "storages", None)
    if inner is not None:  # a bag directory
        meta = getattr(storage, "metadata", None)
        if getattr(meta, "compression_mode", None):  # 'file' or 'message' compression
            return None
        candidates = list(inner)
    else:
        candidates = [storage]
    if not candidates or any(type(s).__name__ != "McapReader" for s in candidates):
        return None
    if not all(hasattr(s, a) for s in candidates for a in ("chunks", "channels", "bio")):
        return None
    return candidates


def _plan(storage: Any, topic: str) -> tuple[Any, int, list[Any]] | None:
    """(storage, channel id, its chunks in file order), or None when the fast path does not apply."""
    cids = [cid for cid, ch in storage.channels.items() if ch.topic == topic]
    if not cids:
        return storage, 0, []  # topic absent from this file
    if len(cids) != 1:
        return None
    cid = cids[0]
    chunks = sorted((c for c in storage.chunks if cid in c.message_index_offsets),
                    key=lambda c: c.chunk_start_offset)
    for a, b in itertools.pairwise(chunks):
        if a.message_end_time > b.message_start_time:
            return None  # overlapping chunks: rosbags merges them by time
    if any(c.compression not in ("", "zstd", "lz4") for c in chunks):
        return None
    return storage, cid, chunks


def _read_exact(bio: Any, offset: int, size: int) -> bytes:
    bio.seek(offset)
    data = bio.read(size)
    if len(data) != size:
        raise ValueError(f"truncated MCAP record at offset {offset}")
    return bytes(data)


def _chunk_messages(storage: Any, cid: int, chunk: Any) -> tuple[NDArray[np.int64], list[bytes]]:
    bio = storage.bio
    # message index record of this channel: op, length, channel, u32 byte length, (log_time, offset)*
    index_at = chunk.message_index_offsets[cid]
    head = _read_exact(bio, index_at, _RECORD_HEAD + 2 + 4)
    if head[0] != _INDEX_OP:
        raise ValueError(f"no message index at offset {index_at}")
    nbytes = int.from_bytes(head[11:15], "little")
    entries = np.frombuffer(_read_exact(bio, index_at + 15, nbytes), dtype="<u8").reshape(-1, 2)
    crc = int.from_bytes(_read_exact(bio, chunk.chunk_start_offset + 9 + 24, 4), "little")
    data = _read_exact(bio, chunk.chunk_start_offset + 9 + 40 + len(chunk.compression), chunk.compressed_size)
    raw = decompress(data, chunk.compression, chunk.uncompressed_size)
    if len(raw) != chunk.uncompressed_size or (crc and crc32(raw) != crc):
        raise ValueError(f"bad MCAP chunk at offset {chunk.chunk_start_offset}")
    order = np.lexsort((entries[:, 1], entries[:, 0]))  # log time, then position in the chunk
    log_time = entries[order, 0].astype(np.int64)
    offsets = entries[order, 1].astype(np.int64)
    u8 = np.frombuffer(raw, dtype=np.uint8)
    if offsets.size and (offsets.max() + _RECORD_HEAD + _MESSAGE_HEAD > u8.size
                         or np.any(u8[offsets] != _MESSAGE_OP)):
        raise ValueError(f"message index does not match MCAP chunk at {chunk.chunk_start_offset}")
    lengths = u8[offsets[:, None] + 1 + np.arange(8)].copy().view("<u8").reshape(-1).astype(np.int64)
    starts = offsets + _RECORD_HEAD + _MESSAGE_HEAD
    ends = offsets + _RECORD_HEAD + lengths
    return log_time, [raw[s:e] for s, e in zip(starts.tolist(), ends.tolist(), strict=True)]


def topic_messages(reader: Any, topic: str) -> Iterator[tuple[NDArray[np.int64], list[bytes]]] | None:
    """Messages of ``topic`` chunk by chunk as (log times in ns, CDR bytes), or None.

    Parameters
    ----------
    reader : rosbags.rosbag2.Reader
        An open reader.
    topic : str
        Topic name.

    Returns
    -------
    iterator or None
        None when the fast path does not apply (use the rosbags reader).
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

    def generate() -> Iterator[tuple[NDArray[np.int64], list[bytes]]]:
        for storage, cid, chunks in plans:
            for chunk in chunks:
                yield _chunk_messages(storage, cid, chunk)

    return generate()
