"""MCAP records: encoding and parsing of the pieces a rosbag2 MCAP file is made of.

The MCAP format (https://mcap.dev/spec): a magic, a Header record, a data
section (Schema, Channel, Chunk and Message Index records, Metadata), a
Data End record, a summary section (Schemas, Channels, Chunk Indexes,
Metadata Indexes, Statistics, Summary Offsets), a Footer and the magic
again. Every record is ``opcode (u8) | length (u64) | body``; integers
are little endian, strings ``u32 length + UTF-8``, maps ``u32 byte length +
entries``.

Used by :mod:`shear_cell.recording.mcap_writer` (writing) and
:mod:`shear_cell.recording.recover` (rebuilding the summary of a file
whose writer died). CRC fields of the data section and the summary are
written as 0 ("not available", allowed by the specification); chunks
carry the CRC32 of their uncompressed records.
"""
from __future__ import annotations

import mmap
import struct
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "MAGIC",
    "OP",
    "ChannelInfo",
    "ChunkInfo",
    "RecordError",
    "SchemaInfo",
    "Statistics",
    "channel_record",
    "chunk_index",
    "chunk_record_head",
    "data_end_record",
    "header_record",
    "iter_records",
    "message_index_records",
    "metadata_record",
    "parse_channel",
    "parse_chunk",
    "parse_map",
    "parse_metadata",
    "parse_schema",
    "record",
    "schema_record",
    "summary_and_footer",
]

MAGIC = b"\x89MCAP0\r\n"


#: Anything records are parsed from: bytes, a memoryview or a memory-mapped file.
Buffer = bytes | memoryview | mmap.mmap


class OP:
    """Record opcodes."""

    HEADER = 0x01
    FOOTER = 0x02
    SCHEMA = 0x03
    CHANNEL = 0x04
    MESSAGE = 0x05
    CHUNK = 0x06
    MESSAGE_INDEX = 0x07
    CHUNK_INDEX = 0x08
    ATTACHMENT = 0x09
    ATTACHMENT_INDEX = 0x0A
    STATISTICS = 0x0B
    METADATA = 0x0C
    METADATA_INDEX = 0x0D
    SUMMARY_OFFSET = 0x0E
    DATA_END = 0x0F


#: A record's head: opcode and body length.
RECORD_HEAD = 9
#: Footer record including its head, then the trailing magic.
FOOTER_SIZE = RECORD_HEAD + 20
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_HEAD = struct.Struct("<BQ")
_CHUNK_FIXED = struct.Struct("<QQQI")  # start, end, uncompressed size, uncompressed crc


class RecordError(ValueError):
    """A record is truncated or malformed (its file offset in the message)."""


# --- encoding -------------------------------------------------------------------

def record(op: int, body: bytes) -> bytes:
    """One record: ``op``, the body length (u64), the body."""
    return _HEAD.pack(op, len(body)) + body


def _string(text: str) -> bytes:
    data = text.encode("utf8")
    return _U32.pack(len(data)) + data


def _map(entries: Mapping[str, str]) -> bytes:
    body = b"".join(_string(k) + _string(v) for k, v in entries.items())
    return _U32.pack(len(body)) + body


def header_record(profile: str, library: str) -> bytes:
    """Header record (first record of a file)."""
    return record(OP.HEADER, _string(profile) + _string(library))


def schema_record(schema: SchemaInfo) -> bytes:
    """Schema record."""
    data = schema.data.encode("utf8")
    return record(OP.SCHEMA, _U16.pack(schema.id) + _string(schema.name) + _string(schema.encoding)
                  + _U32.pack(len(data)) + data)


def channel_record(channel: ChannelInfo) -> bytes:
    """Channel record."""
    return record(OP.CHANNEL, _U16.pack(channel.id) + _U16.pack(channel.schema_id) + _string(channel.topic)
                  + _string(channel.message_encoding) + _map(channel.metadata))


def metadata_record(name: str, entries: Mapping[str, str]) -> bytes:
    """Metadata record (key/value strings under a name, e.g. 'rosbag2')."""
    return record(OP.METADATA, _string(name) + _map(entries))


def data_end_record() -> bytes:
    """Data End record (data section CRC not available: 0)."""
    return record(OP.DATA_END, _U32.pack(0))


def chunk_record_head(start: int, end: int, uncompressed_size: int, crc: int, compression: str,
                      compressed_size: int) -> bytes:
    """Everything of a Chunk record before its (compressed) records."""
    body_len = _CHUNK_FIXED.size + 4 + len(compression.encode()) + 8 + compressed_size
    return (_HEAD.pack(OP.CHUNK, body_len) + _CHUNK_FIXED.pack(start, end, uncompressed_size, crc)
            + _string(compression) + _U64.pack(compressed_size))


def message_index_records(channels: Sequence[int], entries: Sequence[NDArray[np.uint64]]) -> list[bytes]:
    """One Message Index record per channel; ``entries[k]`` is an (n, 2) array of (log time, offset)."""
    out = []
    for cid, e in zip(channels, entries, strict=True):
        data = np.ascontiguousarray(e, dtype="<u8").tobytes()
        out.append(_HEAD.pack(OP.MESSAGE_INDEX, 2 + 4 + len(data)) + _U16.pack(cid) + _U32.pack(len(data)) + data)
    return out


# --- the pieces the summary describes -----------------------------------------------

@dataclass(frozen=True)
class SchemaInfo:
    """A schema: id (>= 1), type name, encoding ('ros2msg'), definition text."""

    id: int
    name: str
    encoding: str
    data: str


@dataclass(frozen=True)
class ChannelInfo:
    """A channel: id, schema id, topic, message encoding ('cdr'), metadata strings."""

    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: Mapping[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class ChunkInfo:
    """What a Chunk Index record says about one chunk and its message indices.

    Attributes
    ----------
    start, end : int
        Earliest and latest message log time in the chunk (ns).
    offset, length : int
        File offset and length of the chunk record (bytes, head included).
    index_offsets : dict of int to int
        Channel id -> file offset of its Message Index record.
    index_length : int
        Total length of the chunk's Message Index records (bytes).
    compression : str
        '', 'zstd' or 'lz4'.
    compressed_size, uncompressed_size : int
        Sizes of the chunk's records field (bytes).
    counts : dict of int to int
        Channel id -> messages in the chunk.
    """

    start: int
    end: int
    offset: int
    length: int
    index_offsets: Mapping[int, int]
    index_length: int
    compression: str
    compressed_size: int
    uncompressed_size: int
    counts: Mapping[int, int]

    def index_record(self) -> bytes:
        """The Chunk Index record."""
        offsets = b"".join(_U16.pack(c) + _U64.pack(o) for c, o in self.index_offsets.items())
        return record(OP.CHUNK_INDEX, struct.pack("<QQQQ", self.start, self.end, self.offset, self.length)
                      + _U32.pack(len(offsets)) + offsets + _U64.pack(self.index_length)
                      + _string(self.compression) + _U64.pack(self.compressed_size)
                      + _U64.pack(self.uncompressed_size))


@dataclass(frozen=True)
class Statistics:
    """Message counts and time range of a file (ns)."""

    message_count: int
    start: int
    end: int
    channel_counts: Mapping[int, int]

    @staticmethod
    def of(chunks: Sequence[ChunkInfo]) -> Statistics:
        """Totals over ``chunks``."""
        counts: dict[int, int] = {}
        for c in chunks:
            for cid, n in c.counts.items():
                counts[cid] = counts.get(cid, 0) + n
        total = sum(counts.values())
        with_messages = [c for c in chunks if sum(c.counts.values())]
        start = min((c.start for c in with_messages), default=0)
        end = max((c.end for c in with_messages), default=0)
        return Statistics(total, start, end, counts)


def chunk_index(chunks: Sequence[ChunkInfo]) -> tuple[bytes, int]:
    """The Chunk Index records of ``chunks`` and their number (for :func:`summary_and_footer`)."""
    return b"".join(c.index_record() for c in chunks), len(chunks)


def summary_and_footer(summary_start: int, schemas: Sequence[SchemaInfo], channels: Sequence[ChannelInfo],
                       chunk_index: tuple[bytes, int], metadata: Sequence[tuple[int, int, str]],
                       stats: Statistics) -> bytes:
    """Summary section, summary offsets, footer and trailing magic.

    Parameters
    ----------
    summary_start : int
        File offset where the returned bytes will be written (right after
        the Data End record).
    chunk_index : (bytes, int)
        The Chunk Index records of the file's chunks, concatenated, and how
        many there are (:func:`chunk_index` builds it from ChunkInfo).
    metadata : sequence of (offset, length, name)
        Metadata records of the data section (for Metadata Index records).
    """
    groups: list[tuple[int, bytes]] = [
        (OP.SCHEMA, b"".join(schema_record(s) for s in schemas)),
        (OP.CHANNEL, b"".join(channel_record(c) for c in channels)),
        (OP.CHUNK_INDEX, chunk_index[0]),
        (OP.METADATA_INDEX, b"".join(record(OP.METADATA_INDEX, struct.pack("<QQ", off, length) + _string(name))
                                     for off, length, name in metadata)),
    ]
    counts = b"".join(_U16.pack(cid) + _U64.pack(n) for cid, n in sorted(stats.channel_counts.items()))
    groups.append((OP.STATISTICS, record(OP.STATISTICS, struct.pack(
        "<QHIIII", stats.message_count, len(schemas), len(channels), 0, len(metadata), chunk_index[1])
        + _U64.pack(stats.start) + _U64.pack(stats.end) + _U32.pack(len(counts)) + counts)))
    parts: list[bytes] = []
    offsets: list[bytes] = []
    pos = summary_start
    for op, data in groups:
        if data:
            offsets.append(record(OP.SUMMARY_OFFSET, struct.pack("<BQQ", op, pos, len(data))))
            parts.append(data)
            pos += len(data)
    summary_offset_start = pos
    footer = record(OP.FOOTER, struct.pack("<QQI", summary_start, summary_offset_start, 0))
    return b"".join(parts) + b"".join(offsets) + footer + MAGIC


# --- parsing --------------------------------------------------------------------

def iter_records(buf: Buffer, start: int = 0, end: int | None = None) -> Iterator[tuple[int, int, int]]:
    """``(opcode, record offset, body offset)`` of each complete record in ``buf[start:end]``.

    Stops before a record whose head or body does not fit (a truncated file).
    """
    stop = len(buf) if end is None else end
    pos = start
    while pos + RECORD_HEAD <= stop:
        op, length = _HEAD.unpack_from(buf, pos)
        body = pos + RECORD_HEAD
        if body + length > stop:
            return
        yield op, pos, body
        pos = body + length


def _read_string(buf: Buffer, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise RecordError(f"string of {n} bytes at {pos} runs past its record")
    return bytes(buf[pos + 4:end]).decode("utf8"), end


def parse_map(buf: Buffer, pos: int) -> tuple[dict[str, str], int]:
    """A Map<string, string> at ``pos``; returns it and the position after it."""
    (n,) = _U32.unpack_from(buf, pos)
    end = pos + 4 + n
    out: dict[str, str] = {}
    p = pos + 4
    while p < end:
        key, p = _read_string(buf, p)
        value, p = _read_string(buf, p)
        out[key] = value
    return out, end


def parse_schema(body: Buffer) -> SchemaInfo:
    """A Schema record's body."""
    (sid,) = _U16.unpack_from(body, 0)
    name, p = _read_string(body, 2)
    encoding, p = _read_string(body, p)
    (n,) = _U32.unpack_from(body, p)
    return SchemaInfo(sid, name, encoding, bytes(body[p + 4:p + 4 + n]).decode("utf8"))


def parse_channel(body: Buffer) -> ChannelInfo:
    """A Channel record's body."""
    cid, sid = struct.unpack_from("<HH", body, 0)
    topic, p = _read_string(body, 4)
    encoding, p = _read_string(body, p)
    meta, _ = parse_map(body, p)
    return ChannelInfo(cid, sid, topic, encoding, meta)


def parse_metadata(body: Buffer) -> tuple[str, dict[str, str]]:
    """A Metadata record's body: (name, entries)."""
    name, p = _read_string(body, 0)
    entries, _ = parse_map(body, p)
    return name, entries


@dataclass(frozen=True)
class ChunkHead:
    """The fixed fields of a Chunk record and where its records field lies in the file."""

    start: int
    end: int
    uncompressed_size: int
    crc: int
    compression: str
    data_offset: int
    compressed_size: int


def parse_chunk(buf: Buffer, body: int, record_end: int) -> ChunkHead:
    """A Chunk record whose body starts at ``body`` and whose record ends at ``record_end``."""
    start, end, usize, crc = _CHUNK_FIXED.unpack_from(buf, body)
    compression, p = _read_string(buf, body + _CHUNK_FIXED.size)
    (csize,) = _U64.unpack_from(buf, p)
    if p + 8 + csize != record_end:
        raise RecordError(f"chunk at {body - RECORD_HEAD}: records field of {csize} bytes does not fill the record")
    return ChunkHead(start, end, usize, crc, compression, p + 8, csize)
