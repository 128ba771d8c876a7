"""The storage-file writers behind :class:`~shear_cell.recording.writer.BagWriter`: one protocol, two plugins.

:class:`~shear_cell.recording.mcap_writer.McapFileWriter` (``mcap``) and
:class:`~shear_cell.recording.sqlite_writer.Sqlite3FileWriter` (``sqlite3``)
both keep what they were given readable after the writing process dies
(MCAP: chunks flushed by size and time; sqlite3: a commit every
``flush_period``), and both turn a failed write into :class:`StorageFullError`
after keeping what fitted.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from shear_cell.recording.mcap_format import Statistics

__all__ = ["Block", "StorageFullError", "StorageWriter"]

#: One time-sorted block of one connection: (connection id, log times (ns), payloads as an
#: (n, size) uint8 array of fixed-size messages or a sequence of bytes).
Block = tuple[int, NDArray[np.int64], "NDArray[np.uint8] | Sequence[bytes]"]


class StorageFullError(OSError):
    """A write failed (ENOSPC, EFBIG, EIO ...); the storage kept what was complete before it.

    Attributes
    ----------
    cause : OSError
        The failed write.
    finished : bool
        True if the storage file could be finished (a valid file); False if
        not even that fitted (``shear-cell bag recover`` after freeing space).
    messages : int
        Messages kept.
    end_ns : int
        Latest log time kept (ns; 0 if none).
    dropped_chunks : int
        Complete chunks given up to make room for the summary (MCAP on a full disk).
    """

    def __init__(self, path: Path, cause: OSError, finished: bool, messages: int, end_ns: int,
                 dropped_chunks: int = 0) -> None:
        self.cause, self.finished, self.messages, self.end_ns = cause, finished, messages, end_ns
        self.dropped_chunks = dropped_chunks
        super().__init__(cause.errno, f"{path}: {cause.strerror or cause}")


class StorageWriter(Protocol):
    """What BagWriter needs from a storage plugin."""

    path: Path

    def add_topic(self, topic: str, msgtype: str, msgdef_encoding: str, msgdef: str, digest: str,
                  qos_text: str) -> int:
        """Register a topic; returns its connection id (1, 2, ...)."""
        ...

    def write_messages(self, ids: NDArray[np.integer], log_ns: NDArray[np.integer],
                       payloads: Sequence[bytes]) -> None:
        """Messages of any topics in the order given."""
        ...

    def write_blocks(self, blocks: Sequence[Block]) -> None:
        """One time-sorted block per topic, all covering the same time span."""
        ...

    def flush(self) -> None:
        """Make everything written so far survive the death of the process."""
        ...

    def flush_if_due(self) -> None:
        """:meth:`flush` if the oldest unflushed message waited ``flush_period``."""
        ...

    def close(self, serialized_metadata: str) -> None:
        """Finish the file (``serialized_metadata``: the bag's metadata YAML, stored inside)."""
        ...

    def abort(self) -> None:
        """Stop without finishing (what was flushed stays, recoverable)."""
        ...

    @property
    def statistics(self) -> Statistics:
        """Messages per connection id and log-time range of what the file holds."""
        ...
