"""MCAP chunk compression: zstd (default) and lz4, the two formats every MCAP reader knows.

rosbag2_storage_mcap (``ros2 bag``), the ``mcap`` Python library and rosbags
all read zstd and lz4 chunks. zstd comes from the standard library on
Python >= 3.14 (``compression.zstd``) and from ``backports.zstd`` before
(the implementation rosbags itself uses); lz4 from the ``lz4`` package
(a dependency of rosbags). Both release the GIL while they work, so a
writer thread compresses on a second core.
"""
from __future__ import annotations

import sys
from collections.abc import Callable

import lz4.frame  # type: ignore[import-untyped]

from shear_cell.errors import ParameterError

if sys.version_info >= (3, 14):
    from compression import zstd
else:
    from backports import zstd

__all__ = ["COMPRESSIONS", "DEFAULT_LEVEL", "compressor", "decompress"]

#: Chunk compression names as MCAP writes them ('' = none).
COMPRESSIONS: tuple[str, ...] = ("zstd", "lz4", "")
#: zstd level used by default (1: fastest; level 3 gains ~1 % on these records and costs more CPU).
DEFAULT_LEVEL = 1


def compressor(name: str, level: int | None = None) -> Callable[[bytes], bytes]:
    """The function compressing one chunk's records with ``name`` ('zstd', 'lz4' or '')."""
    if name not in COMPRESSIONS:
        raise ParameterError("compression", name, "one of 'zstd', 'lz4', '' (none)")
    if name == "zstd":
        lvl = DEFAULT_LEVEL if level is None else int(level)
        if not 1 <= lvl <= 22:
            raise ParameterError("compression level", level, "an integer in [1, 22] for zstd")
        return lambda data: zstd.compress(data, level=lvl)
    if name == "lz4":
        return lambda data: bytes(lz4.frame.compress(data))
    return bytes


def decompress(data: bytes, name: str, size: int) -> bytes:
    """Decompress one chunk's records (``size``: the uncompressed size, bytes)."""
    if name == "":
        return data
    if name == "zstd":
        return zstd.decompress(data)
    if name == "lz4":
        return bytes(lz4.frame.decompress(data))
    raise ValueError(f"unsupported chunk compression {name!r} (expected zstd, lz4 or none)")
