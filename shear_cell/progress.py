"""Progress of long tasks (no dependency): a bar on a terminal, log lines elsewhere, a heartbeat.

:class:`Progress` is for a task of known size: on a terminal the bar is
redrawn at most every ``min_interval`` seconds of wall time; when the
stream is not a terminal (a log file, a batch job, a pipe) a plain line is
printed every ``log_interval`` seconds instead, so long runs still say
where they are; short tasks print nothing.

:class:`Heartbeat` is for a phase without a count (fits, a bootstrap, a
node graph): a background thread prints one flushed line every
``interval`` seconds, on a terminal or not.
"""
from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from types import TracebackType
from typing import TextIO

__all__ = ["LOG_INTERVAL", "Heartbeat", "Progress"]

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


class Heartbeat:
    """A line ``<prefix>: <stage>: <elapsed> s[, <detail>]`` every ``interval`` wall seconds, from a thread.

    For a phase of a run whose length is not known in samples (fits, the
    bootstrap correction, a node graph): one flushed line each time,
    whatever the stream is (a terminal, a pipe, a log file), plus a first
    line ``<prefix>: <stage> ...`` when it starts.

    Parameters
    ----------
    stage : str
        What is running (printed on every line).
    interval : float
        Wall time between two lines (s); 0 (or less) prints nothing.
    detail : callable, optional
        Called from the thread for the current state (e.g. ``"12 / 40 MB"``);
        an exception it raises is printed as its class name, never ends the run.
    prefix : str
        First word of every line (the command, e.g. ``"analyze"``).
    stream : file, optional
        Where to write (default: ``sys.stdout`` at the time of each line).

    Examples
    --------
    >>> import io
    >>> out = io.StringIO()
    >>> with Heartbeat("fits", 0.0, stream=out) as hb:  # interval 0: silent
    ...     pass
    >>> out.getvalue(), hb.started
    ('', True)
    """

    def __init__(self, stage: str, interval: float, detail: Callable[[], str] = lambda: "", *,
                 prefix: str = "demo", stream: TextIO | None = None) -> None:
        self.stage, self.interval, self.detail, self.prefix = stage, float(interval), detail, prefix
        self.stream = stream
        self._stop = threading.Event()
        self._t0 = time.monotonic()
        self._started = False
        self._thread = threading.Thread(target=self._loop, name=f"heartbeat-{stage}", daemon=True)

    def _say(self, text: str) -> None:
        print(f"{self.prefix}: {self.stage}{text}", file=self.stream or sys.stdout, flush=True)

    def _loop(self) -> None:
        while not self._stop.wait(self.interval):
            try:
                extra = self.detail()
            except Exception as err:  # a detail that cannot be read (yet) must not end the run
                extra = f"({type(err).__name__})"
            self._say(f": {self.elapsed:.0f} s{', ' + extra if extra else ''}")

    @property
    def elapsed(self) -> float:
        """Wall seconds since the stage started (s)."""
        return time.monotonic() - self._t0

    @property
    def started(self) -> bool:
        """True once started."""
        return self._started

    def start(self) -> Heartbeat:
        """Start the stage (the clock of ``elapsed`` restarts) and the lines; a second call does nothing."""
        if self._started:
            return self
        self._started = True
        self._t0 = time.monotonic()
        if self.interval > 0:
            self._say(" ...")
            self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the lines (waits for the thread; safe to call more than once, or before start)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()

    def __enter__(self) -> Heartbeat:
        return self.start()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()
