"""Tell a finished bag from one whose writer died, and recover the latter.

A bag is *unfinished* when its ``metadata.yaml`` is missing or still
carries the writer's "unfinished" mark, when an MCAP file has no footer
(the end magic is missing: killed writer, truncated copy), or when an
sqlite3 database still has a ``-wal``/``-journal`` file next to it.
:func:`bag_state` says which (cheap: a few bytes read);
:func:`recover_bag` (``shear-cell bag recover DIR``) makes it finished:

- MCAP: the data section is scanned record by record; every complete chunk
  whose records decompress to the announced size with a matching CRC is
  kept, with its message indices (rebuilt from the chunk if they were cut);
  the file is cut after the last good record and a summary (schemas,
  channels, chunk indices, statistics) and footer are appended. Nothing
  before the cut is rewritten, so the recovered messages are those the
  writer wrote, byte for byte. A chunk that was being written when the
  writer died is incomplete and dropped (with an MCAP writer that closes
  chunks every ``flush_period``, that is at most that much recording).
- sqlite3: the database is opened normally, which rolls back a transaction
  interrupted by the writer's death (or replays the WAL of a database
  written in WAL mode, e.g. rosbag2's "resilient" preset, folded in and
  switched back to a rollback journal); the metadata row is added.
- both: ``metadata.yaml`` is written from what the storage file holds, with
  the custom data (scene, seed) of the writer's early ``metadata.yaml``.

A bag still being written (its storage file locked by a live writer) is
refused.
"""
from __future__ import annotations

import contextlib
import fcntl
import mmap
import os
import sqlite3
import zlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from shear_cell.errors import BagError
from shear_cell.recording import compression as comp
from shear_cell.recording import mcap_format as fmt
from shear_cell.recording.bag_metadata import (
    METADATA_FILE,
    ROS_DISTRO,
    UNFINISHED_KEY,
    TopicEntry,
    metadata_dict,
    read_metadata,
    topic_qos,
    write_metadata,
)
from shear_cell.recording.messages import typestore
from shear_cell.recording.sqlite_writer import table_statistics

__all__ = ["BagState", "RecoveryReport", "bag_state", "describe", "lock_storage", "recover_bag", "storage_files"]


@dataclass(frozen=True)
class BagState:
    """Whether a bag is finished; if not, why, and whether :func:`recover_bag` can help."""

    finished: bool
    reason: str = ""
    recoverable: bool = True


@dataclass(frozen=True)
class RecoveryReport:
    """What :func:`recover_bag` found and kept.

    Attributes
    ----------
    path : Path
        Bag directory (or storage file).
    storage : str
        'mcap' or 'sqlite3'.
    was_finished : bool
        The bag needed nothing but (possibly) its metadata.yaml.
    counts : dict of str to int
        Messages kept per topic.
    start_ns, end_ns : int
        Log-time range kept (ns).
    chunks : int
        MCAP chunks kept (0 for sqlite3).
    dropped_bytes : int
        Bytes cut from the end of the MCAP file (the incomplete tail).
    notes : tuple of str
        What was done, in words.
    """

    path: Path
    storage: str
    was_finished: bool
    counts: dict[str, int] = field(default_factory=dict)
    start_ns: int = 0
    end_ns: int = 0
    chunks: int = 0
    dropped_bytes: int = 0
    notes: tuple[str, ...] = ()

    @property
    def message_count(self) -> int:
        """Messages kept in total."""
        return sum(self.counts.values())


_STORAGE_SUFFIXES = (".mcap", ".db3")
_FILE_COMPRESSED = (".mcap.zstd", ".db3.zstd")  # rosbag2 'file' compression: checked only by the reader


def storage_files(path: Path) -> list[Path]:
    """The storage files of a bag directory (or the bare file itself), file-compressed ones included."""
    path = Path(path)
    if path.is_file():
        return [path]
    return sorted(p for p in path.iterdir()
                  if p.is_file() and (p.suffix in _STORAGE_SUFFIXES or p.name.endswith(_FILE_COMPRESSED)))


def _mcap_has_footer(path: Path) -> bool:
    with open(path, "rb") as fh:
        size = fh.seek(0, os.SEEK_END)
        if size < 2 * len(fmt.MAGIC) + fmt.FOOTER_SIZE:
            return False
        fh.seek(size - len(fmt.MAGIC))
        return fh.read(len(fmt.MAGIC)) == fmt.MAGIC


def _sqlite_pending(path: Path) -> str:
    for suffix in ("-wal", "-journal"):
        side = path.with_name(path.name + suffix)
        if side.exists() and side.stat().st_size > 0:
            return side.name
    return ""


def bag_state(path: str | Path) -> BagState:
    """Whether the bag at ``path`` (directory or bare storage file) was finished by its writer."""
    path = Path(path)
    if not path.exists():
        return BagState(False, "it does not exist", recoverable=False)
    files = storage_files(path)
    if not files:
        return BagState(False, "it has no .mcap or .db3 storage file", recoverable=False)
    for f in files:
        if f.suffix == ".mcap" and not _mcap_has_footer(f):
            return BagState(False, f"{f.name} has no MCAP footer (its writer died or the file was cut)")
        if f.suffix == ".db3" and (side := _sqlite_pending(f)):
            return BagState(False, f"{f.name} has an unmerged {side} (its writer died or is still running)")
    if path.is_dir():
        info = read_metadata(path)
        if info is None:
            return BagState(False, f"{METADATA_FILE} is missing or unreadable (its writer died before closing it)")
        custom = info.get("custom_data") or {}
        if isinstance(custom, dict) and UNFINISHED_KEY in custom:
            return BagState(False, f"{METADATA_FILE} marks it unfinished (its writer died or is still running)")
    return BagState(True)


@contextlib.contextmanager
def lock_storage(path: Path) -> Iterator[int]:
    """Hold an exclusive ``flock`` on a storage file; BagError if a live writer holds it."""
    fd = os.open(path, os.O_RDWR)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise BagError(f"{path} is being written by a running process; stop it first "
                           "(a running writer finishes its bag when it stops)") from None
        yield fd
    finally:
        os.close(fd)


# --- MCAP ---------------------------------------------------------------------------

@dataclass
class _Scan:
    schemas: dict[int, fmt.SchemaInfo] = field(default_factory=dict)
    channels: dict[int, fmt.ChannelInfo] = field(default_factory=dict)
    chunks: list[fmt.ChunkInfo] = field(default_factory=list)
    metadata: list[tuple[int, int, str]] = field(default_factory=list)
    rosbag2: dict[str, str] = field(default_factory=dict)
    good_end: int = 0
    rebuilt_index: bytes = b""  # message indices of the last chunk, rebuilt (its own were cut)
    loose_messages: int = 0
    stopped: str = ""


def _chunk_records(buf: mmap.mmap, head: fmt.ChunkHead, offset: int) -> bytes:
    """Decompress one chunk's records and check their size and CRC (RecordError if bad)."""
    data = bytes(buf[head.data_offset:head.data_offset + head.compressed_size])
    try:
        raw = comp.decompress(data, head.compression, head.uncompressed_size)
    except Exception as err:  # each codec raises its own error type for corrupt data
        raise fmt.RecordError(f"chunk at {offset}: cannot decompress ({head.compression}): {err}") from err
    if len(raw) != head.uncompressed_size:
        raise fmt.RecordError(f"chunk at {offset}: {len(raw)} bytes, announced {head.uncompressed_size}")
    if head.crc and zlib.crc32(raw) != head.crc:
        raise fmt.RecordError(f"chunk at {offset}: CRC mismatch")
    return raw


def _walk(raw: bytes, scan: _Scan, start: int, stop: int, messages: bool) -> dict[int, list[tuple[int, int]]] | None:
    """Records of ``raw[start:stop]`` one by one: schemas/channels into ``scan``; message (log, offset) per channel.

    With ``messages=False`` a message record means the index was incomplete: returns None.
    """
    entries: dict[int, list[tuple[int, int]]] = {}
    end = start
    for op, pos, body in fmt.iter_records(raw, start, stop):
        end = body + int.from_bytes(raw[pos + 1:pos + 9], "little")
        if op == fmt.OP.MESSAGE:
            if not messages:
                return None
            entries.setdefault(int.from_bytes(raw[body:body + 2], "little"), []).append(
                (int.from_bytes(raw[body + 6:body + 14], "little"), pos))
        elif op == fmt.OP.SCHEMA:
            sch = fmt.parse_schema(raw[body:end])
            scan.schemas.setdefault(sch.id, sch)
        elif op == fmt.OP.CHANNEL:
            ch = fmt.parse_channel(raw[body:end])
            scan.channels.setdefault(ch.id, ch)
    if end != stop:
        raise fmt.RecordError(f"chunk records end at {end}, expected {stop}")
    return entries


def _entries_from_index(raw: bytes, index: dict[int, np.ndarray], scan: _Scan) -> dict[int, np.ndarray] | None:
    """Per-channel (log, offset) entries of a chunk from its message indices, checked against the records.

    Every indexed offset must hold a message record of that channel and log
    time; the records must tile the chunk, the gaps holding only schema and
    channel records (walked). None if anything disagrees (then walk it all).
    """
    if not index:
        return None
    cids = np.concatenate([np.full(e.shape[0], c, dtype=np.int64) for c, e in index.items()])
    table = np.concatenate(list(index.values())).astype(np.int64)
    order = np.argsort(table[:, 1], kind="stable")
    off, log, cids = table[order, 1], table[order, 0], cids[order]
    u8 = np.frombuffer(raw, dtype=np.uint8)
    if off.size == 0 or off[0] < 0 or off[-1] + 9 + 22 > u8.size:
        return None
    if np.any(u8[off] != fmt.OP.MESSAGE):
        return None
    field = off[:, None] + np.arange(8)
    lengths = u8[field + 1].copy().view("<u8").reshape(-1).astype(np.int64)
    ends = off + 9 + lengths
    chan = u8[off[:, None] + 9 + np.arange(2)].copy().view("<u2").reshape(-1)
    stamps = u8[field + 15].copy().view("<u8").reshape(-1).astype(np.int64)
    if ends[-1] > u8.size or np.any(chan != cids) or np.any(stamps != log) or np.any(off[1:] < ends[:-1]):
        return None
    gap_starts = np.concatenate(([0], ends))
    gap_ends = np.concatenate((off, [u8.size]))
    for a, b in zip(gap_starts.tolist(), gap_ends.tolist(), strict=True):
        if b > a and _walk(raw, scan, a, b, messages=False) is None:
            return None
    return {int(c): np.ascontiguousarray(index[c]).astype(np.uint64) for c in index}


def _chunk_entries(raw: bytes, index: dict[int, np.ndarray], scan: _Scan) -> dict[int, np.ndarray]:
    entries = _entries_from_index(raw, index, scan)
    if entries is not None:
        return entries
    walked = _walk(raw, scan, 0, len(raw), messages=True)
    assert walked is not None
    return {cid: np.array(e, dtype=np.uint64).reshape(-1, 2) for cid, e in walked.items()}


def _scan_mcap(buf: mmap.mmap) -> _Scan:
    scan = _Scan()
    if bytes(buf[:len(fmt.MAGIC)]) != fmt.MAGIC:
        raise fmt.RecordError("not an MCAP file (the magic at its start is missing)")
    records = fmt.iter_records(buf, len(fmt.MAGIC))
    first = next(records, None)
    if first is None or first[0] != fmt.OP.HEADER:
        raise fmt.RecordError("no MCAP Header record after the magic")
    op, pos, body = first
    scan.good_end = body + int.from_bytes(buf[pos + 1:pos + 9], "little")
    # the chunk whose message indices are being read: head, offset, length, records, index entries, index offsets
    pending: tuple[fmt.ChunkHead, int, int, bytes, dict[int, np.ndarray], dict[int, int]] | None = None

    def settle(at_end: bool) -> None:
        nonlocal pending
        if pending is None:
            return
        head, offset, length, raw, index, offsets = pending
        pending = None
        try:
            entries = _chunk_entries(raw, index, scan)
        except (fmt.RecordError, ValueError, UnicodeDecodeError):
            scan.good_end = offset  # a bad chunk ends the good part of the file
            raise
        index_length = scan.good_end - (offset + length)
        if at_end and not set(offsets) >= set(entries):  # the last chunk's message indices were cut: rebuild
            cids = sorted(entries)
            recs = fmt.message_index_records(cids, [entries[c] for c in cids])
            scan.good_end = offset + length
            offsets, at = {}, scan.good_end
            for cid, rec in zip(cids, recs, strict=True):
                offsets[cid] = at
                at += len(rec)
            scan.rebuilt_index = b"".join(recs)
            index_length = len(scan.rebuilt_index)
        counts = {cid: int(e.shape[0]) for cid, e in entries.items()}
        logs = [e[:, 0] for e in entries.values() if e.size]
        start = int(min(x.min() for x in logs)) if logs else 0
        end = int(max(x.max() for x in logs)) if logs else 0
        scan.chunks.append(fmt.ChunkInfo(start, end, offset, length, offsets, index_length, head.compression,
                                         head.compressed_size, head.uncompressed_size, counts))

    for op, pos, body in records:
        end = body + int.from_bytes(buf[pos + 1:pos + 9], "little")
        try:
            if pending is not None:
                if op == fmt.OP.MESSAGE_INDEX:
                    cid = int.from_bytes(buf[body:body + 2], "little")
                    n = int.from_bytes(buf[body + 2:body + 6], "little")
                    if body + 6 + n > end or n % 16:
                        raise fmt.RecordError(f"message index at {pos}: bad length {n}")
                    pending[4][cid] = np.frombuffer(buf[body + 6:body + 6 + n], dtype="<u8").reshape(-1, 2)
                    pending[5][cid] = pos
                    scan.good_end = end
                    continue
                settle(at_end=False)
            if op == fmt.OP.CHUNK:
                head = fmt.parse_chunk(buf, body, end)
                pending = (head, pos, end - pos, _chunk_records(buf, head, pos), {}, {})
            elif op == fmt.OP.SCHEMA:
                sch = fmt.parse_schema(buf[body:end])
                scan.schemas.setdefault(sch.id, sch)
            elif op == fmt.OP.CHANNEL:
                ch = fmt.parse_channel(buf[body:end])
                scan.channels.setdefault(ch.id, ch)
            elif op == fmt.OP.METADATA:
                name, entries_md = fmt.parse_metadata(buf[body:end])
                scan.metadata.append((pos, end - pos, name))
                if name == "rosbag2":
                    scan.rosbag2 = entries_md
            elif op == fmt.OP.MESSAGE:
                scan.loose_messages += 1
            elif op == fmt.OP.DATA_END:
                scan.stopped = "data end"
                break
            elif op not in (fmt.OP.ATTACHMENT, fmt.OP.MESSAGE_INDEX):
                scan.stopped = f"unexpected record 0x{op:02x} at {pos}"
                break
        except (fmt.RecordError, ValueError, UnicodeDecodeError) as err:
            scan.stopped = str(err)
            pending = None
            break
        scan.good_end = end
    try:
        settle(at_end=True)
    except (fmt.RecordError, ValueError, UnicodeDecodeError) as err:  # the last chunk is bad after all
        scan.stopped = str(err)
    return scan


def _recover_mcap(path: Path) -> tuple[_Scan, int, bool]:
    """Scan, cut and finish one MCAP file; returns the scan, the bytes cut and whether it had a footer."""
    finished = _mcap_has_footer(path)
    with lock_storage(path) as fd:
        size = os.fstat(fd).st_size
        if size == 0:
            raise BagError(f"{path} is empty: nothing to recover")
        with mmap.mmap(fd, size, access=mmap.ACCESS_READ) as buf:
            try:
                scan = _scan_mcap(buf)
            except fmt.RecordError as err:
                raise BagError(f"{path}: cannot recover: {err}") from err
        if finished:
            return scan, 0, True
        dropped = size - scan.good_end
        os.ftruncate(fd, scan.good_end)
        os.lseek(fd, scan.good_end, os.SEEK_SET)
        pos = scan.good_end
        tail = bytearray(scan.rebuilt_index)
        pos += len(tail)
        if not any(name == "rosbag2" for _, _, name in scan.metadata):
            rec = fmt.metadata_record("rosbag2", {"ROS_DISTRO": ROS_DISTRO})
            scan.metadata.append((pos, len(rec), "rosbag2"))
            tail += rec
            pos += len(rec)
        tail += fmt.data_end_record()
        pos += len(fmt.data_end_record())
        channels = sorted(scan.channels.values(), key=lambda c: c.id)
        stats = fmt.Statistics.of(scan.chunks)
        stats = fmt.Statistics(stats.message_count + scan.loose_messages, stats.start, stats.end,
                               {c.id: stats.channel_counts.get(c.id, 0) for c in channels})
        tail += fmt.summary_and_footer(pos, sorted(scan.schemas.values(), key=lambda s: s.id), channels,
                                       fmt.chunk_index(scan.chunks), scan.metadata, stats)
        view = memoryview(bytes(tail))
        while view:
            view = view[os.write(fd, view):]
        os.fsync(fd)
    return scan, dropped, False


def _custom_data(directory: Path, serialized: str | None) -> dict[str, str]:
    info = read_metadata(directory)
    custom: Any = (info or {}).get("custom_data")
    if not custom and serialized:
        with contextlib.suppress(yaml.YAMLError, AttributeError):
            custom = yaml.safe_load(serialized).get("custom_data")
    if not isinstance(custom, dict):
        return {}
    return {str(k): str(v) for k, v in custom.items() if k != UNFINISHED_KEY}


def _digest(channel: fmt.ChannelInfo, msgtype: str) -> str:
    digest = channel.metadata.get("topic_type_hash", "")
    if digest:
        return digest
    try:
        return str(typestore().hash_rihs01(msgtype))
    except KeyError:
        return ""


def _mcap_report(path: Path, directory: Path | None, scan: _Scan, dropped: int, was_finished: bool
                 ) -> RecoveryReport:
    stats = fmt.Statistics.of(scan.chunks)
    entries = []
    counts: dict[str, int] = {}
    for c in sorted(scan.channels.values(), key=lambda c: c.id):
        msgtype = scan.schemas[c.schema_id].name if c.schema_id in scan.schemas else ""
        n = stats.channel_counts.get(c.id, 0)
        entries.append(TopicEntry(c.topic, msgtype, topic_qos(c.metadata.get("offered_qos_profiles", "")),
                                  _digest(c, msgtype), n))
        counts[c.topic] = counts.get(c.topic, 0) + n
    if directory is not None:
        custom = _custom_data(directory, scan.rosbag2.get("serialized_metadata"))
        write_metadata(directory, metadata_dict("mcap", path.name, entries, stats.start, stats.end, custom))
    notes = []
    if was_finished:
        notes.append(f"the bag was finished; {METADATA_FILE} rewritten from {path.name}")
    else:
        notes.append(f"{path.name}: kept {len(scan.chunks)} complete chunk(s) with {stats.message_count} messages"
                     f", cut {int(dropped)} byte(s) of incomplete tail, appended summary and footer")
        if scan.stopped and scan.stopped != "data end":
            notes.append(f"scan stopped at a bad record: {scan.stopped}")
        if scan.rebuilt_index:
            notes.append("the message indices of the last chunk were cut: rebuilt from the chunk")
    if scan.loose_messages:
        notes.append(f"{scan.loose_messages} message(s) outside chunks (not indexed; readers may skip them)")
    return RecoveryReport(path, "mcap", was_finished, counts, stats.start, stats.end, len(scan.chunks),
                          int(dropped), tuple(notes))


# --- sqlite3 ------------------------------------------------------------------------

def _recover_sqlite(path: Path, directory: Path | None, was_finished: bool) -> RecoveryReport:
    pending = _sqlite_pending(path)
    with lock_storage(path):
        try:
            conn = sqlite3.connect(path, isolation_level=None)
            try:
                check = conn.execute("PRAGMA quick_check").fetchone()[0]
                if check != "ok":
                    raise BagError(f"{path}: the database is damaged ({check}); cannot recover it")
                conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
                conn.execute("PRAGMA journal_mode=DELETE")
                stats = table_statistics(conn)
                topics = conn.execute("SELECT id, name, type, offered_qos_profiles, type_description_hash "
                                      "FROM topics ORDER BY id").fetchall()
                meta_rows = conn.execute("SELECT metadata FROM metadata ORDER BY id").fetchall()
                serialized = meta_rows[-1][0] if meta_rows else None
                custom = _custom_data(directory, serialized) if directory is not None else {}
                entries = [TopicEntry(name, msgtype, topic_qos(qos), digest, stats.channel_counts.get(tid, 0))
                           for tid, name, msgtype, qos, digest in topics]
                info = metadata_dict("sqlite3", path.name, entries, stats.start, stats.end, custom)
                if not meta_rows:
                    conn.execute("INSERT INTO metadata (metadata_version, metadata) VALUES (?, ?)",
                                 (9, yaml.safe_dump(info, default_flow_style=False).strip()))
            finally:
                conn.close()
        except sqlite3.Error as err:
            raise BagError(f"{path}: cannot recover the database: {err}") from err
    if directory is not None:
        write_metadata(directory, info)
    counts: dict[str, int] = {}
    for e in entries:
        counts[e.name] = counts.get(e.name, 0) + e.count
    notes = [f"{path.name}: replayed and merged {pending}" if pending else f"{path.name}: database consistent",
             f"{stats.message_count} messages committed"]
    return RecoveryReport(path, "sqlite3", was_finished, counts, stats.start, stats.end, 0, 0, tuple(notes))


def recover_bag(path: str | Path) -> RecoveryReport:
    """Make the bag at ``path`` finished, keeping every complete chunk / committed transaction.

    Parameters
    ----------
    path : str or Path
        Bag directory (``metadata.yaml`` is (re)written there), or a bare
        ``.mcap`` / ``.db3`` file (fixed in place).

    Returns
    -------
    RecoveryReport

    Raises
    ------
    BagError
        No storage file, a file that is not MCAP/sqlite3 at all, a damaged
        database, or a bag still being written by a live process.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f"bag {str(path)!r} does not exist")
    files = storage_files(path)
    if len(files) != 1:
        found = ", ".join(f.name for f in files) or "none"
        raise BagError(f"{path}: expected one .mcap or .db3 storage file, found {found}")
    storage = files[0]
    directory = path if path.is_dir() else None
    finished = bag_state(path).finished
    if storage.suffix == ".db3":
        return _recover_sqlite(storage, directory, finished)
    scan, dropped, _ = _recover_mcap(storage)
    return _mcap_report(storage, directory, scan, dropped, finished)


def describe(report: RecoveryReport) -> Mapping[str, Any]:
    """The report as plain values (for printing or JSON)."""
    return {"path": str(report.path), "storage": report.storage, "was_finished": report.was_finished,
            "messages": report.message_count, "counts": dict(report.counts), "start_ns": report.start_ns,
            "end_ns": report.end_ns, "chunks": report.chunks, "dropped_bytes": report.dropped_bytes,
            "notes": list(report.notes)}
