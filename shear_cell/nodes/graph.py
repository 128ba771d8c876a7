"""The node graph of shear_cell (pure, no rclpy): who runs, with what, in which order.

Used by ``shear-cell bringup``, ``launch/shear_cell.launch.py`` (which keeps
its own copy of this table, as launch files must not import the package)
and the tests.
"""
from __future__ import annotations

from dataclasses import dataclass

from shear_cell.nodes.contract import NODE_NAMES


@dataclass(frozen=True)
class NodeSpec:
    """One node of the graph.

    Attributes
    ----------
    name : str
        Node name = executable name (``ros2 run shear_cell <name>``).
    config : str
        Parameter file under ``config/`` (ROS 2 params YAML, ``/**: ros__parameters``).
    use_sim_time : bool
        Whether the node follows /clock (every node but plate_sim, which publishes it).
    """

    name: str
    config: str
    use_sim_time: bool = True

    @property
    def module(self) -> str:
        """Python module of the node (``python -m`` fallback)."""
        return f"shear_cell.nodes.{self.name}"


GRAPH: tuple[NodeSpec, ...] = tuple(
    NodeSpec(name, f"{name}.yaml", use_sim_time=(name != "plate_sim")) for name in NODE_NAMES)
"""Every node, in start order (the recorder first so it sees everything)."""

START_ORDER = ("recorder", "statistics", "torque_estimator", "encoder", "motor", "plate_sim")
"""Consumers first: plate_sim waits for all of them anyway (start-up readiness)."""

STOP_ORDER = ("motor", "plate_sim", "encoder", "torque_estimator", "statistics", "recorder")
"""SIGINT order at the end of a bringup: producers first, the recorder last (bag finalized)."""


def node(name: str) -> NodeSpec:
    """The :class:`NodeSpec` called ``name``."""
    for spec in GRAPH:
        if spec.name == name:
            return spec
    raise KeyError(f"no node {name!r} in the graph (nodes: {', '.join(NODE_NAMES)})")
