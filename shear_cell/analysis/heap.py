"""Give the malloc heap's free pages back to the system between analysis stages (glibc's ``malloc_trim``).

glibc serves an allocation below its mmap threshold from the heap, and it
raises that threshold (up to 32 MB) each time it frees a larger block of
its own mapping: after the first chunks of a bag, the per-chunk and
per-stage working arrays of a few MB come from the heap. Freed there, their
pages stay resident in holes between live blocks (``free`` returns only the
top of the heap). How much is held that way depends on how the record's
chunks happened to fragment the heap, and it grew with the bag: about 10 MB
more after the record stage of an 8 h bag than of a 1 h bag, with the same
live data (mallinfo2: 23 MB free in the heap against 13 MB).
:func:`release_free_heap` returns every whole free page (``malloc_trim(0)``
walks the heap; a few ms). It cannot keep out the holes that a stage's own
temporaries touch again (bench/README.md, "Analysis speed and memory"). A
fixed mmap threshold (``mallopt``) does as much for the memory but cost 20 %
more CPU on a 1 h bag (each large array a fresh mapping, its pages faulted
in anew), so it is not used.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import functools
from collections.abc import Callable

__all__ = ["release_free_heap"]


@functools.cache
def _malloc_trim() -> Callable[[int], int] | None:
    """glibc's ``malloc_trim``, or None where the C library has none (musl, macOS, Windows)."""
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        trim = ctypes.CDLL(name).malloc_trim
    except (OSError, AttributeError):
        return None
    trim.argtypes = (ctypes.c_size_t,)
    trim.restype = ctypes.c_int
    return trim


def release_free_heap() -> bool:
    """Return the heap's free pages to the system; False where there is no ``malloc_trim`` (nothing done) or
    nothing was returned."""
    trim = _malloc_trim()
    return bool(trim(0)) if trim is not None else False
