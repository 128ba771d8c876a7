"""rosbag2 sqlite3 storage (schema version 4, as rosbag2 Jazzy and rosbags write it), crash-safe.

The writer commits every ``flush_period`` of wall time (rollback journal,
``synchronous=OFF``: a commit is in the kernel's hands at once, so it
survives any death of the process; ``fsync=True`` gives FULL, which also
survives power loss), so a writer killed by any signal keeps every
transaction committed before: at most ``flush_period`` seconds are lost.
A writer killed *during* a commit leaves a hot ``-journal`` next to the
database; readers that open it read-only and immutable (rosbags) would
not roll it back, so such a bag counts as unfinished until
:func:`shear_cell.recording.recover.recover_bag` opens it normally (which
rolls the interrupted transaction back) and writes ``metadata.yaml``. A
full disk or a file size limit (SQLITE_FULL, SQLITE_IOERR) ends the open
transaction (SQLite rolls it back) and keeps the committed ones. WAL mode
is not used: its newest commits would live in the ``-wal`` file, which
immutable readers ignore and which is lost with an I/O error.
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import sqlite3
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from shear_cell.recording.mcap_format import Statistics
from shear_cell.recording.storage import Block, StorageFullError

__all__ = ["SCHEMA_SQL", "Sqlite3FileWriter", "table_statistics"]

SCHEMA_SQL = """
CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);
CREATE TABLE metadata(id INTEGER PRIMARY KEY, metadata_version INTEGER NOT NULL, metadata TEXT NOT NULL);
CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
                    serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL,
                    type_description_hash TEXT NOT NULL);
CREATE TABLE message_definitions(id INTEGER PRIMARY KEY, topic_type TEXT NOT NULL, encoding TEXT NOT NULL,
                                 encoded_message_definition TEXT NOT NULL, type_description_hash TEXT NOT NULL);
CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, timestamp INTEGER NOT NULL,
                      data BLOB NOT NULL);
CREATE INDEX timestamp_idx ON messages (timestamp ASC);
INSERT INTO schema(schema_version, ros_distro) VALUES (4, 'jazzy');
"""


def table_statistics(conn: sqlite3.Connection) -> Statistics:
    """Messages per topic id and the log-time range of a rosbag2 sqlite3 database."""
    counts = {int(tid): int(n) for tid, n in conn.execute("SELECT topic_id, count(*) FROM messages GROUP BY topic_id")}
    for (tid,) in conn.execute("SELECT id FROM topics"):
        counts.setdefault(int(tid), 0)
    lo, hi = conn.execute("SELECT min(timestamp), max(timestamp) FROM messages").fetchone()
    return Statistics(sum(counts.values()), int(lo or 0), int(hi or 0), counts)


def _os_error(err: sqlite3.Error) -> OSError:
    """The OSError an sqlite3 write error stands for (SQLITE_FULL: ENOSPC; I/O errors: EIO)."""
    name = getattr(err, "sqlite_errorname", "")
    if name == "SQLITE_FULL":
        return OSError(errno.ENOSPC, f"{err} (SQLITE_FULL)")
    if name.startswith("SQLITE_IOERR"):
        return OSError(errno.EIO, f"{err} ({name}: a full disk or a file size limit)")
    return OSError(errno.EIO, f"{err} ({name or 'sqlite3 error'})")


class Sqlite3FileWriter:
    """Write one rosbag2 sqlite3 database, committing every ``flush_period`` seconds.

    Parameters
    ----------
    path : Path
        Database file to create (must not exist).
    flush_period : float
        Longest wall-clock time (s) between commits, >= 0 (0: commit every write call).
    fsync : bool
        ``synchronous=FULL`` instead of OFF (commits survive power loss, not only the process's death).
    commit_size : int
        Also commit once a transaction holds this many message bytes (what a full disk can cost).
    """

    def __init__(self, path: Path, *, flush_period: float = 0.5, fsync: bool = False,
                 commit_size: int = 2**20) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(errno.EEXIST, f"{self.path} exists")
        if not flush_period >= 0:
            raise ValueError(f"flush_period={flush_period!r}: expected >= 0 s")
        self.flush_period = float(flush_period)
        self.commit_size = int(commit_size)
        self._tx_bytes = 0
        self._conn = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False)
        self._lock = os.open(self.path, os.O_RDONLY)
        with contextlib.suppress(OSError):  # held while writing: recovery refuses a live file (if the fs locks)
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        self._conn.execute("PRAGMA journal_mode=DELETE")
        self._conn.execute(f"PRAGMA synchronous={'FULL' if fsync else 'OFF'}")
        self._conn.executescript(SCHEMA_SQL)
        self._types: set[str] = set()
        self._topics = 0
        self._in_tx = False
        self._tx_since = 0.0
        self._closed = False
        self._kept = Statistics(0, 0, 0, {})

    def add_topic(self, topic: str, msgtype: str, msgdef_encoding: str, msgdef: str, digest: str,
                  qos_text: str) -> int:
        """Register a topic (and its message definition once per type); returns its id. Committed at once."""
        self._commit()
        if msgtype not in self._types:
            self._conn.execute("INSERT INTO message_definitions (topic_type, encoding, encoded_message_definition, "
                               "type_description_hash) VALUES (?, ?, ?, ?)", (msgtype, msgdef_encoding, msgdef, digest))
            self._types.add(msgtype)
        self._topics += 1
        self._conn.execute("INSERT INTO topics VALUES (?, ?, ?, ?, ?, ?)",
                           (self._topics, topic, msgtype, "cdr", qos_text, digest))
        return self._topics

    def _begin(self) -> None:
        if not self._in_tx:
            self._conn.execute("BEGIN")
            self._in_tx = True
            self._tx_since = time.monotonic()
            self._tx_bytes = 0

    def _commit(self) -> None:
        if self._in_tx:
            self._in_tx = False
            self._conn.execute("COMMIT")

    def _insert(self, rows: object, nbytes: int) -> None:
        if self._closed:
            raise ValueError(f"{self.path}: the sqlite3 writer is closed")
        try:
            self._begin()
            self._conn.executemany("INSERT INTO messages (topic_id, timestamp, data) VALUES (?, ?, ?)",
                                   rows)  # type: ignore[arg-type]
            self._tx_bytes += nbytes
            if self._tx_bytes >= self.commit_size or time.monotonic() - self._tx_since >= self.flush_period:
                self._commit()
        except sqlite3.Error as err:
            self._fail(err)

    def write_messages(self, ids: NDArray[np.integer], log_ns: NDArray[np.integer],
                       payloads: Sequence[bytes]) -> None:
        """Messages of any topics, inserted in the order given."""
        self._insert(zip(np.asarray(ids).tolist(), np.asarray(log_ns).tolist(), payloads, strict=True),
                     sum(map(len, payloads)))

    def write_blocks(self, blocks: Sequence[Block]) -> None:
        """One time-sorted block per topic: inserted in global time order (ties: block order)."""
        ids: list[NDArray[np.int64]] = []
        stamps: list[NDArray[np.int64]] = []
        datas: list[bytes] = []
        for tid, t_ns, payloads in blocks:
            t = np.asarray(t_ns, dtype=np.int64)
            if not t.size:
                continue
            ids.append(np.full(t.size, tid, dtype=np.int64))
            stamps.append(t)
            if isinstance(payloads, np.ndarray):
                buf = np.ascontiguousarray(payloads).tobytes()
                size = payloads.shape[1]
                datas.extend(buf[i:i + size] for i in range(0, len(buf), size))
            else:
                datas.extend(payloads)
        if not stamps:
            return
        t_all = np.concatenate(stamps)
        order = np.argsort(t_all, kind="stable")
        self._insert(zip(np.concatenate(ids)[order].tolist(), t_all[order].tolist(),
                         [datas[i] for i in order.tolist()], strict=True), sum(map(len, datas)))

    def flush(self) -> None:
        """Commit now."""
        try:
            self._commit()
        except sqlite3.Error as err:
            self._fail(err)

    def flush_if_due(self) -> None:
        """Commit if the open transaction is older than ``flush_period``."""
        if self._in_tx and time.monotonic() - self._tx_since >= self.flush_period:
            self.flush()

    def _fail(self, err: sqlite3.Error) -> None:
        """Roll back the open transaction, keep the committed ones, raise StorageFullError."""
        self._closed = True
        finished = False
        self._in_tx = False
        try:
            if self._conn.in_transaction:  # SQLite rolls back by itself after an I/O error
                self._conn.execute("ROLLBACK")
            self._kept = table_statistics(self._conn)
            finished = True
        except sqlite3.Error:
            pass
        finally:
            self._conn.close()
            os.close(self._lock)
        raise StorageFullError(self.path, _os_error(err), finished, self._kept.message_count,
                               self._kept.end) from err

    def close(self, serialized_metadata: str) -> None:
        """Commit, store the metadata row, close."""
        if self._closed:
            return
        try:
            self._commit()
            self._conn.execute("INSERT INTO metadata (metadata_version, metadata) VALUES (?, ?)",
                               (9, serialized_metadata))
            self._kept = table_statistics(self._conn)
        except sqlite3.Error as err:
            self._fail(err)
        self._closed = True
        self._conn.close()
        os.close(self._lock)

    def abort(self) -> None:
        """Close without the final steps (committed transactions stay)."""
        if not self._closed:
            self._closed = True
            self._conn.close()
            os.close(self._lock)

    @property
    def statistics(self) -> Statistics:
        """Messages per topic id and log-time range committed (exact after close)."""
        if not self._closed:
            self._kept = table_statistics(self._conn)
        return self._kept
