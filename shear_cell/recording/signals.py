"""Hold SIGINT/SIGTERM back while a bag is being finished, then deliver them.

A second Ctrl-C (or a SIGTERM from a supervisor) arriving while the writer
writes the last chunk and the summary would otherwise stop it half way and
leave a file without footer. :func:`deferred_signals` replaces the
Python-level handlers of these signals for the duration of a block with
one that only notes the signal, and re-raises the first noted signal
after the block with the original handlers back in place. Handlers that
were not installed from Python (``signal.getsignal`` is None, e.g. set by
an extension) are left alone; outside the main thread it does nothing
(Python runs signal handlers in the main thread only).
"""
from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

__all__ = ["deferred_signals"]

_DEFERRED = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def deferred_signals() -> Iterator[list[int]]:
    """Context manager: SIGINT/SIGTERM noted (yielded list) during the block, raised after it."""
    caught: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield caught
        return

    def note(signum: int, frame: FrameType | None) -> None:
        caught.append(signum)

    previous = {}
    for sig in _DEFERRED:
        handler = signal.getsignal(sig)
        if handler is not None:
            previous[sig] = handler
            signal.signal(sig, note)
    try:
        yield caught
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if caught:
            signal.raise_signal(caught[0])
