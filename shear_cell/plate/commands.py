"""Zero-order-hold following of stamped motor commands (pure, no rclpy).

:class:`CommandFollower` is the one place that turns a command history
into :class:`~shear_cell.plate.simulator.Simulator` calls. The
``plate_sim`` node uses it live; tests and offline tools replay a recorded
``motor/command`` history through it and get the node's trajectory bit for
bit (the simulator's results do not depend on how ``run`` is chunked).

Rules: a command ``(stamp, omega)`` applies from ``stamp`` on
(``run(stamp)`` then ``set_drive_speed(omega, stamp)``); an exact repeat
of the previous command (the motor's keep-alive) is ignored; a command
whose stamp is already in the simulated past is applied at the current
time and counted in :attr:`late`.
"""
from __future__ import annotations

import bisect
from collections.abc import Iterable
from typing import Protocol, TypeVar

from shear_cell.stamps import ns_to_s

__all__ = ["CommandFollower", "Steppable", "replay"]

Part = TypeVar("Part")
Part_co = TypeVar("Part_co", covariant=True)


class Steppable(Protocol[Part_co]):
    """What a follower drives: :class:`~shear_cell.plate.simulator.Simulator` (``Part`` = GroundTruth)."""

    @property
    def t(self) -> float:
        """Current simulated time (s)."""

    def run(self, t_end: float) -> Part_co:
        """Advance to ``t_end`` (s); return what was simulated."""

    def set_drive_speed(self, omega: float, t_from: float | None = None) -> None:
        """Zero-order hold ``omega_D = omega`` (rad/s) from ``t_from`` (s) on."""


class CommandFollower:
    """Queue of pending motor commands applied to a simulator at their stamps.

    Attributes
    ----------
    late : int
        Commands that arrived after their stamp (applied at the time of arrival).
    applied : list of (int, float)
        ``(stamp ns, omega rad/s)`` of every command applied, in order.
    """

    def __init__(self) -> None:
        self._pending: list[tuple[int, float]] = []
        self._last: tuple[int, float] | None = None
        self.late = 0
        self.applied: list[tuple[int, float]] = []

    def add(self, stamp_ns: int, omega: float) -> bool:
        """Queue a command; return False for an exact repeat (ignored)."""
        cmd = (int(stamp_ns), float(omega))
        if cmd == self._last or cmd in self._pending:
            return False
        self._last = cmd
        bisect.insort(self._pending, cmd)
        return True

    def pending(self) -> int:
        """Number of commands not applied yet."""
        return len(self._pending)

    def next_stamp_ns(self) -> int | None:
        """Stamp (ns) of the next pending command, None when none is pending."""
        return self._pending[0][0] if self._pending else None

    def advance(self, sim: Steppable[Part], t_end: float) -> list[Part]:
        """Run ``sim`` to ``t_end`` (s), applying due commands; return the simulated parts."""
        parts = []
        while self._pending and ns_to_s(self._pending[0][0]) <= t_end:
            stamp_ns, omega = self._pending.pop(0)
            ts = ns_to_s(stamp_ns)
            if ts > sim.t:
                parts.append(sim.run(ts))
            elif ts < sim.t:
                self.late += 1
                ts = sim.t
            sim.set_drive_speed(omega, ts)
            self.applied.append((stamp_ns, omega))
        parts.append(sim.run(t_end))
        return parts


def replay(sim: Steppable[Part], commands: Iterable[tuple[int, float]], t_end: float) -> list[Part]:
    """Replay a recorded command history ``[(stamp ns, omega), ...]`` up to ``t_end`` (s).

    Gives the same trajectory as ``plate_sim`` when no command was late.
    """
    follower = CommandFollower()
    for stamp_ns, omega in commands:
        follower.add(stamp_ns, omega)
    return follower.advance(sim, t_end)
