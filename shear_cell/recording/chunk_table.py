"""rosbags' index of an MCAP file's chunks, held in arrays instead of one Python object per chunk.

When it opens an MCAP file, rosbags parses the summary's Chunk Index
records into a list of ``ChunkInfo`` named tuples, each with two dicts
(message index offset and message count per channel): about 1 kB per
chunk, held as long as the bag is open. A bag's chunk count grows with its
length (the 8 h benchmark bag, every topic recorded, has 12 198 chunks:
13 MB). :class:`ChunkTable` keeps the same fields in integer arrays
(seven int64 per chunk, plus two per channel), about a fifth of that, and
stands in for the list in rosbags' reader (``len``, truth, iteration and
indexing give ``ChunkInfo`` tuples built on access; ``clear``).
:mod:`shear_cell.recording.mcap_index` queries the arrays directly.
"""
from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any, overload

import numpy as np
from numpy.typing import NDArray

__all__ = ["ChunkTable", "compact_chunk_index"]

#: the int64 fields of a ChunkInfo, in the order of the table's columns
_FIELDS = ("message_start_time", "message_end_time", "chunk_start_offset", "chunk_length", "message_index_length",
           "compressed_size", "uncompressed_size")
_ABSENT = -1


class ChunkTable(Sequence[Any]):
    """The chunks of one MCAP file as arrays (see the module docstring).

    Parameters
    ----------
    chunks : sequence of rosbags ``ChunkInfo``
        The list rosbags parsed.
    """

    def __init__(self, chunks: Sequence[Any]) -> None:
        self._type = type(chunks[0]) if len(chunks) else None
        n = len(chunks)
        self.ints: NDArray[np.int64] = np.array([[getattr(c, f) for f in _FIELDS] for c in chunks],
                                                dtype=np.int64).reshape(n, len(_FIELDS))
        names = sorted({c.compression for c in chunks})
        self.compressions: tuple[str, ...] = tuple(names)
        self.compression: NDArray[np.uint8] = np.array([names.index(c.compression) for c in chunks], dtype=np.uint8)
        channels = sorted({cid for c in chunks for cid in (*c.message_index_offsets, *c.channel_count)})
        self.channels: tuple[int, ...] = tuple(channels)
        col = {cid: j for j, cid in enumerate(channels)}
        self.index_offsets: NDArray[np.int64] = np.full((n, len(channels)), _ABSENT, dtype=np.int64)
        self.counts: NDArray[np.int64] = np.full((n, len(channels)), _ABSENT, dtype=np.int64)
        for i, c in enumerate(chunks):
            for cid, at in c.message_index_offsets.items():
                self.index_offsets[i, col[cid]] = at
            for cid, k in c.channel_count.items():
                self.counts[i, col[cid]] = k

    def column(self, field: str) -> NDArray[np.int64]:
        """One int64 field of every chunk (a ``ChunkInfo`` field name, e.g. ``chunk_start_offset``)."""
        return self.ints[:, _FIELDS.index(field)]

    def rows_with(self, cids: Sequence[int]) -> NDArray[np.intp]:
        """Rows of the chunks that hold a message of any of the channels ``cids``."""
        cols = [self.channels.index(c) for c in cids if c in self.channels]
        if not cols:
            return np.empty(0, dtype=np.intp)
        return np.flatnonzero((self.counts[:, cols] > 0).any(axis=1))

    def __len__(self) -> int:
        return int(self.ints.shape[0])

    @overload
    def __getitem__(self, i: int) -> Any: ...

    @overload
    def __getitem__(self, i: slice) -> list[Any]: ...

    def __getitem__(self, i: int | slice) -> Any:
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        if self._type is None:
            raise IndexError(i)
        row = self.ints[i].tolist()
        offsets = {self.channels[j]: int(self.index_offsets[i, j]) for j in np.flatnonzero(self.index_offsets[i] >= 0)}
        counts = {self.channels[j]: int(self.counts[i, j]) for j in np.flatnonzero(self.counts[i] >= 0)}
        # ChunkInfo's order: start, end, chunk offset, chunk length, index offsets, index length, compression,
        # compressed size, uncompressed size, channel counts
        return self._type(row[0], row[1], row[2], row[3], offsets, row[4], self.compressions[self.compression[i]],
                          row[5], row[6], counts)

    def __iter__(self) -> Iterator[Any]:
        for i in range(len(self)):
            yield self[i]

    def clear(self) -> None:
        """Drop every chunk (rosbags clears its list on close)."""
        self.ints = self.ints[:0]
        self.compression = self.compression[:0]
        self.index_offsets = self.index_offsets[:0]
        self.counts = self.counts[:0]

    @property
    def nbytes(self) -> int:
        """Bytes of the arrays."""
        return int(self.ints.nbytes + self.compression.nbytes + self.index_offsets.nbytes + self.counts.nbytes)


def compact_chunk_index(storage: Any) -> bool:
    """Replace an opened rosbags MCAP storage's ``chunks`` list by a :class:`ChunkTable`, in place.

    Returns whether it did: only a list of rosbags ``ChunkInfo`` tuples (the
    fields this module knows) is replaced.
    """
    chunks = getattr(storage, "chunks", None)
    if not isinstance(chunks, list) or not chunks:
        return False
    first = chunks[0]
    if getattr(type(first), "_fields", None) != (*_FIELDS[:4], "message_index_offsets", "message_index_length",
                                                  "compression", "compressed_size", "uncompressed_size",
                                                  "channel_count"):
        return False
    storage.chunks = ChunkTable(chunks)
    return True
