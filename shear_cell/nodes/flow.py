"""Flow control and supervision of a cell (pure, no rclpy).

Each consumer node reports on ``shear_cell/progress`` (a ``std_msgs/Header``
under the cell's namespace) the simulated time up to which it has processed
its input, keyed by its fully qualified node name (``frame_id``), at least
every :data:`HEARTBEAT` seconds of wall time even when nothing changed.
``plate_sim`` keeps a bounded lead over the slowest paced peer, so no
reliable queue (depth 1000) overflows, at any real-time factor. Its reader of
the reports keeps 100 of them (QoS ``reports`` of the contract), not only the
newest: reports of several peers arriving together all count (with depth 1
they overwrote one another before they were taken, and plate_sim waited for
those peers' next report, up to a heartbeat later).

:class:`PeerTable` is plate_sim's view of its paced peers: who reported,
how far, who is the slowest, and who went silent (no report for
``timeout`` s of wall time: dead, hung, or cut off).
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

__all__ = ["HEARTBEAT", "READY_NS", "PeerState", "PeerTable"]

READY_NS = -1_000_000_000
"""Progress stamp (ns) meaning "ready (every endpoint matched), nothing processed yet"."""

HEARTBEAT = 0.5
"""Wall seconds after which a node repeats an unchanged progress report."""


@dataclass
class PeerState:
    """What plate_sim knows of one paced peer."""

    progress_ns: int | None = None
    """Latest progress (ns of simulated time); None = never reported."""
    heard_at: float = -math.inf
    """Wall time (s, monotonic) of the latest report."""
    changed_at: float = -math.inf
    """Wall time (s, monotonic) at which the progress last changed."""


@dataclass
class PeerTable:
    """Progress reports of the paced peers of plate_sim, keyed by fully qualified node name.

    Parameters
    ----------
    peers : iterable of str
        Fully qualified names of the peers to pace on.
    timeout : float
        Wall seconds without a report after which a peer that did report
        counts as lost (:meth:`silent`).
    """

    peers: Iterable[str]
    timeout: float = 5.0
    state: dict[str, PeerState] = field(init=False)

    def __post_init__(self) -> None:
        self.state = {p: PeerState() for p in self.peers}

    def report(self, peer: str, t_ns: int, now: float) -> bool:
        """Record a report; return True when the peer's progress changed (reports of others are ignored)."""
        st = self.state.get(peer)
        if st is None:
            return False
        st.heard_at = now
        if st.progress_ns != t_ns:
            st.progress_ns = t_ns
            st.changed_at = now
            return True
        return False

    def never_reported(self) -> list[str]:
        """Peers that have not reported yet (start-up: not ready)."""
        return [p for p, st in self.state.items() if st.progress_ns is None]

    def silent(self, now: float) -> dict[str, float]:
        """Peers that reported once but not for ``timeout`` s: name -> seconds of silence."""
        return {p: now - st.heard_at for p, st in self.state.items()
                if st.progress_ns is not None and now - st.heard_at >= self.timeout}

    def slowest(self) -> tuple[str, float]:
        """The peer furthest behind and its progress (s of simulated time, >= 0); ('', inf) with no peers."""
        if not self.state:
            return "", math.inf
        def progress(peer: str) -> int:
            ns = self.state[peer].progress_ns
            return READY_NS - 1 if ns is None else ns

        name = min(self.state, key=progress)
        ns = self.state[name].progress_ns
        return name, max(ns if ns is not None else 0, 0) / 1e9

    def bound(self, lead: float, leads: Mapping[str, float] | None = None) -> float:
        """How far the simulation may run (s): the least progress + lead over the peers.

        Parameters
        ----------
        lead : float
            Lead over a peer's progress (s of simulated time).
        leads : mapping, optional
            Another lead for some peers (e.g. the motor: its commands are stamped
            ``command_latency`` ahead of its clock).
        """
        if not self.state:
            return math.inf
        extra = leads or {}
        return min(max(st.progress_ns or 0, 0) / 1e9 + extra.get(p, lead) for p, st in self.state.items())

    def last_change(self) -> float:
        """Wall time of the latest progress change of any peer (-inf with none)."""
        return max((st.changed_at for st in self.state.values()), default=-math.inf)
