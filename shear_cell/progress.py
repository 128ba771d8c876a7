"""A tiny progress bar on stderr (no dependency).

Shown only when stderr is a terminal (or ``enabled=True``); redraws at most
every ``min_interval`` seconds of wall time, so it costs nothing in loops.
"""
from __future__ import annotations

import sys
import time
from types import TracebackType
from typing import TextIO

__all__ = ["Progress"]


class Progress:
    """Progress bar for a task of known size.

    Parameters
    ----------
    total : float
        Size of the task (any unit, e.g. simulated seconds).
    label : str
        Text before the bar.
    unit : str
        Unit printed after the counts.
    stream : file, optional
        Where to draw (default ``sys.stderr``).
    enabled : bool, optional
        Force on/off; default: on if ``stream`` is a terminal.
    min_interval : float
        Minimum wall time between redraws (s).

    Examples
    --------
    >>> with Progress(10.0, "simulate", unit="s", enabled=False) as bar:
    ...     bar.update(5.0)
    """

    def __init__(self, total: float, label: str = "", *, unit: str = "", stream: TextIO | None = None,
                 enabled: bool | None = None, min_interval: float = 0.2, width: int = 30) -> None:
        self.total = float(total)
        self.label = label
        self.unit = unit
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = bool(enabled if enabled is not None else getattr(self.stream, "isatty", lambda: False)())
        self.min_interval = min_interval
        self.width = width
        self.done = 0.0
        self._start = time.monotonic()
        self._last_draw = -float("inf")

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def update(self, done: float) -> None:
        """Set the amount done (same unit as ``total``) and redraw if due."""
        self.done = float(done)
        now = time.monotonic()
        if self.enabled and now - self._last_draw >= self.min_interval:
            self._last_draw = now
            self._draw(now)

    def _draw(self, now: float) -> None:
        frac = min(max(self.done / self.total, 0.0), 1.0) if self.total > 0 else 1.0
        filled = int(round(frac * self.width))
        elapsed = now - self._start
        eta = f" eta {elapsed * (1 - frac) / frac:5.0f} s" if 0 < frac < 1 else ""
        self.stream.write(f"\r{self.label} [{'#' * filled}{'.' * (self.width - filled)}] "
                          f"{frac * 100:5.1f}% {self.done:g}/{self.total:g} {self.unit} "
                          f"{elapsed:5.0f} s{eta}   ")
        self.stream.flush()

    def close(self) -> None:
        """Draw the final state and end the line."""
        if self.enabled:
            self._draw(time.monotonic())
            self.stream.write("\n")
            self.stream.flush()
