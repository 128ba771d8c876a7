"""Time stamps: seconds <-> integer nanoseconds, the one conversion used everywhere.

Every node, the recorder and the offline reader convert with these
(``ns / 1e9``, correctly rounded), so a bag read offline gives bit-identical
times. ``raw_stamp_ns`` reads the header stamp of a serialized message
without decoding it.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = ["NS_PER_S", "ns_to_s", "raw_stamp_ns", "raw_stamps_ns", "s_to_ns"]

NS_PER_S = 1_000_000_000


def ns_to_s(t_ns: int) -> float:
    """Nanoseconds to seconds (``t_ns / 1e9``)."""
    return t_ns / 1e9


def s_to_ns(t: float) -> int:
    """Seconds to integer nanoseconds (rounded to nearest)."""
    return round(t * 1e9)


def raw_stamp_ns(cdr: bytes) -> int:
    """Header stamp (ns) of a serialized message whose first field is a ``std_msgs/Header``
    (or ``rosgraph_msgs/Clock``): little-endian int32 sec, uint32 nanosec after the
    4-byte CDR encapsulation header."""
    sec = int.from_bytes(cdr[4:8], "little", signed=True)
    nsec = int.from_bytes(cdr[8:12], "little", signed=False)
    return sec * NS_PER_S + nsec


def raw_stamps_ns(cdrs: Sequence[bytes]) -> NDArray[np.int64]:
    """:func:`raw_stamp_ns` of many messages at once (int64 ns; messages shorter than 12 bytes give 0)."""
    heads = b"".join(c[4:12] if len(c) >= 12 else bytes(8) for c in cdrs)
    rec = np.frombuffer(heads, dtype=[("sec", "<i4"), ("nanosec", "<u4")])
    return rec["sec"].astype(np.int64) * NS_PER_S + rec["nanosec"].astype(np.int64)
