"""How a node process learns that it must stop: signals, a vanished parent (no rclpy).

:class:`StopRequest` is the one SIGINT/SIGTERM handler of a node process
(:func:`shear_cell.nodes.entry.run` installs it):

1. the first signal asks the spin loop to stop; the node then drains its
   input and delivers what it still holds (``ShearCellNode.on_stop``);
2. a second one *hurries* the stop: draining and acknowledgement waits end
   at once, the node shuts down now (the recorder still writes what it has
   taken and finalizes its bag); nothing is interrupted half way;
3. a third one raises ``KeyboardInterrupt`` (the bag writer still holds
   signals back while it finishes a file).

SIGHUP (:data:`PARENT_DEATH_SIGNAL`: the supervisor died, or the terminal of
a node started by hand was closed) asks for the same clean stop as a first
signal, however often it comes: the kernel sends the parent-death signal
once per exiting thread of a multi-threaded parent, and those repeats must
not hurry the stop.

:class:`ParentWatch`: a node started by ``shear-cell bringup`` or the launch
file gets the pid of its parent in ``$SHEAR_CELL_PARENT_PID``
(:data:`PARENT_ENV`); when that parent is gone (the node was re-parented:
the parent was killed, even with SIGKILL), the node stops as on SIGTERM.
Such a node also asks the kernel for a SIGHUP when its parent dies
(``PR_SET_PDEATHSIG``, :func:`set_parent_death_signal`, set by the node
itself at start-up, so the parent needs no ``preexec_fn``, which is unsafe
in a process with threads). A node started by hand has no such variable and
runs until it is stopped.
"""
from __future__ import annotations

import ctypes
import os
import signal
from collections.abc import Mapping, Sequence
from types import FrameType

__all__ = ["PARENT_DEATH_SIGNAL", "PARENT_ENV", "PEER_LOST_EXIT", "RECORDING_FAILED_EXIT", "ParentWatch",
           "StopRequest", "cli_parameters", "set_parent_death_signal"]

PEER_LOST_EXIT = 3
"""Exit code of plate_sim when it ended the run because a paced peer was lost (read by bringup)."""

RECORDING_FAILED_EXIT = 4
"""Exit code of the recorder when it could not write: disk full, file size limit (read by bringup)."""

PARENT_ENV = "SHEAR_CELL_PARENT_PID"
"""Environment variable: pid of the process that started the node and supervises it."""

PARENT_DEATH_SIGNAL = signal.SIGHUP
"""The signal the kernel sends a supervised node when its supervisor dies (a clean stop)."""


class StopRequest:
    """SIGINT/SIGTERM/SIGHUP handler of a node process (see the module docstring).

    Parameters
    ----------
    hangup : str
        The reason a SIGHUP gives (e.g. which supervisor is gone).

    Attributes
    ----------
    signum : int or None
        The first stop signal (or :meth:`request`), None while running.
    count : int
        Stop signals received so far.
    reason : str
        Why the node stops, for its log.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, hangup: str = "SIGHUP") -> None:
        self.signum: int | None = None
        self.count = 0
        self.reason = ""
        self.shutting_down = False
        """Set once the node is being destroyed: further signals are only counted."""
        self._hangup = hangup
        self._previous = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        self._previous[PARENT_DEATH_SIGNAL] = signal.signal(PARENT_DEATH_SIGNAL, self._on_hangup)

    def _on_hangup(self, signum: int, frame: FrameType | None) -> None:
        self.request(self._hangup, signum)

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.count += 1
        if self.count >= 3 and not self.shutting_down:
            raise KeyboardInterrupt
        if self.signum is None:
            self.signum = signum
            self.reason = signal.Signals(signum).name
        else:
            self.reason += f", then {signal.Signals(signum).name} (hurrying)"

    def request(self, reason: str, signum: int = signal.SIGTERM) -> None:
        """Stop as on a first signal (e.g. the parent is gone)."""
        if self.signum is None:
            self.count += 1
            self.signum, self.reason = signum, reason

    @property
    def hurry(self) -> bool:
        """A second signal came: stop waiting, shut down now."""
        return self.count >= 2

    def restore(self) -> None:
        """Put the previous handlers back."""
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


class ParentWatch:
    """Notices that the process named by ``$SHEAR_CELL_PARENT_PID`` is no longer the parent.

    Parameters
    ----------
    environ : mapping, optional
        Where to read :data:`PARENT_ENV` (default ``os.environ``).
    """

    def __init__(self, environ: Mapping[str, str] | None = None) -> None:
        text = (os.environ if environ is None else environ).get(PARENT_ENV, "").strip()
        try:
            self.pid: int | None = int(text) if text else None
        except ValueError:
            self.pid = None

    def arm(self) -> None:
        """With a named parent: :data:`PARENT_DEATH_SIGNAL` from the kernel when it dies (install the
        handler first, :class:`StopRequest`; see :meth:`gone` for a death before this call)."""
        if self.pid is not None:
            set_parent_death_signal(PARENT_DEATH_SIGNAL)

    def gone(self) -> bool:
        """True when a parent was named and the process is no longer its child."""
        return self.pid is not None and os.getppid() != self.pid


_PR_SET_PDEATHSIG = 1


def set_parent_death_signal(signum: int = PARENT_DEATH_SIGNAL) -> None:
    """Ask Linux to send ``signum`` to this process when its parent dies (``prctl``; else nothing).

    The kernel sends it when the thread that started this process ends; a
    parent that died before this call is noticed by :meth:`ParentWatch.gone`.
    """
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, int(signum), 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the parent watch still works
        return


def cli_parameters(argv: Sequence[str], node: str) -> dict[str, str]:
    """Parameters given on the command line (``--ros-args -p NAME:=VALUE``) for ``node``.

    ``-p NODE:NAME:=VALUE`` counts only for that node; ``--params-file`` entries
    are not command-line parameters.
    """
    out: dict[str, str] = {}
    args = list(argv)
    in_ros = False
    for k, arg in enumerate(args):
        if arg == "--ros-args":
            in_ros = True
        elif arg == "--":
            in_ros = False
        elif in_ros and arg in ("-p", "--param") and k + 1 < len(args):
            name, sep, value = args[k + 1].partition(":=")
            if not sep:
                continue
            target, colon, rest = name.rpartition(":")
            if colon and target.lstrip("/").rsplit("/", 1)[-1] != node:
                continue
            out[rest if colon else name] = value
    return out
