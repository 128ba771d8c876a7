"""Progress of a long task on stderr (no dependency): a bar on a terminal, log lines elsewhere.

On a terminal the bar is redrawn at most every ``min_interval`` seconds of
wall time. When the stream is not a terminal (a log file, a batch job, a
pipe) a plain line is printed every ``log_interval`` seconds instead, so
long runs still say where they are; short tasks print nothing.
"""
from __future__ import annotations

import sys
import time
from types import TracebackType
from typing import TextIO

__all__ = ["LOG_INTERVAL", "Progress"]

#: Wall-clock seconds between two progress lines when the stream is not a terminal.
LOG_INTERVAL = 5.0


class Progress:
    """Progress of a task of known size.

    Parameters
    ----------
    total : float
        Size of the task (any unit, e.g. simulated seconds).
    label : str
        Text before the bar or line.
    unit : str
        Unit printed after the counts.
    stream : file, optional
        Where to write (default ``sys.stderr``).
    enabled : bool, optional
        True: always the bar; False: nothing; None (default): the bar on a
        terminal, else a line every ``log_interval`` seconds.
    min_interval : float
        Minimum wall time between redraws of the bar (s).
    width : int
        Bar width (characters).
    log_interval : float
        Wall time between progress lines when not drawing a bar (s).

    Examples
    --------
    >>> with Progress(10.0, "simulate", unit="s", enabled=False) as bar:
    ...     bar.update(5.0)
    """

    def __init__(self, total: float, label: str = "", *, unit: str = "", stream: TextIO | None = None,
                 enabled: bool | None = None, min_interval: float = 0.2, width: int = 30,
                 log_interval: float = LOG_INTERVAL) -> None:
        self.total = float(total)
        self.label = label
        self.unit = unit
        self.stream = stream if stream is not None else sys.stderr
        tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.mode = ("bar" if tty else "log") if enabled is None else ("bar" if enabled else "off")
        self.enabled = self.mode != "off"
        self.min_interval = min_interval
        self.log_interval = log_interval
        self.width = width
        self.done = 0.0
        self._start = time.monotonic()
        self._last_draw = -float("inf") if self.mode == "bar" else self._start
        self._lines = 0

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def update(self, done: float) -> None:
        """Set the amount done (same unit as ``total``) and redraw / print a line if due."""
        self.done = float(done)
        if self.mode == "off":
            return
        now = time.monotonic()
        interval = self.min_interval if self.mode == "bar" else self.log_interval
        if now - self._last_draw >= interval:
            self._last_draw = now
            if self.mode == "bar":
                self._draw(now)
            else:
                self._line(now)

    def _fraction(self) -> float:
        return min(max(self.done / self.total, 0.0), 1.0) if self.total > 0 else 1.0

    def _draw(self, now: float) -> None:
        frac = self._fraction()
        filled = round(frac * self.width)
        elapsed = now - self._start
        eta = f" eta {elapsed * (1 - frac) / frac:5.0f} s" if 0 < frac < 1 else ""
        self.stream.write(f"\r{self.label} [{'#' * filled}{'.' * (self.width - filled)}] "
                          f"{frac * 100:5.1f}% {self.done:g}/{self.total:g} {self.unit} "
                          f"{elapsed:5.0f} s{eta}   ")
        self.stream.flush()

    def _line(self, now: float, final: bool = False) -> None:
        frac = self._fraction()
        elapsed = now - self._start
        eta = f", eta {elapsed * (1 - frac) / frac:.0f} s" if 0 < frac < 1 and not final else ""
        state = "done" if final else f"{frac * 100:.1f}%"
        self.stream.write(f"{self.label}: {state} ({self.done:g}/{self.total:g} {self.unit}) "
                          f"after {elapsed:.0f} s{eta}\n")
        self.stream.flush()
        self._lines += 1

    def close(self) -> None:
        """Draw the final state and end the line (log mode: a last line if any was printed)."""
        if self.mode == "bar":
            self._draw(time.monotonic())
            self.stream.write("\n")
            self.stream.flush()
            self.mode = "off"
        elif self.mode == "log" and self._lines:
            self._line(time.monotonic(), final=True)
            self.mode = "off"
