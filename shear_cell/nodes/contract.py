"""The topic contract, node parameter tables and time conversions (pure, no rclpy).

Read by every node (through :mod:`shear_cell.nodes.common`), by the tests
and by ``shear-cell bringup``; importable without ROS.
"""
from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import yaml

NODE_NAMES = ("motor", "plate_sim", "encoder", "torque_estimator", "statistics", "recorder")
"""Node names of the graph (= executable names = names in msg_docs/topics.yaml)."""

PROGRESS_TOPIC = "/shear_cell/progress"
READY_NS = -1_000_000_000
"""Progress stamp (ns) meaning "ready, nothing processed yet"."""


# --------------------------------------------------------------------------- contract
def contract_path() -> Path:
    """Path of ``msg_docs/topics.yaml``: ``$SHEAR_CELL_TOPICS``, the checkout, or the ament share."""
    env = os.environ.get("SHEAR_CELL_TOPICS")
    if env:
        return Path(env)
    here = Path(__file__).resolve().parents[2] / "msg_docs" / "topics.yaml"
    if here.is_file():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory("shear_cell")) / "msg_docs" / "topics.yaml"
    except Exception:
        return here


@lru_cache(maxsize=4)
def _load_contract_cached(path: str) -> dict[str, Any]:
    with open(path, encoding="utf-8") as fh:
        return yaml.safe_load(fh)


def load_contract(path: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """Return the parsed topic contract (``qos_profiles``, ``topics``, ...)."""
    return _load_contract_cached(str(path or contract_path()))


def config_dir() -> Path:
    """Directory of the node parameter files (checkout ``config/`` or ament share)."""
    here = Path(__file__).resolve().parents[2] / "config"
    if here.is_dir():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory("shear_cell")) / "config"
    except Exception:
        return here


def topics_of(node: str, role: str, contract: dict[str, Any] | None = None) -> list[str]:
    """Topics ``node`` publishes (``role='producers'``) or subscribes to (``'consumers'``)."""
    c = contract or load_contract()
    return [name for name, t in c["topics"].items() if node in t.get(role, [])]


def expected_peers(node: str, topic: str, role: str, graph: Sequence[str],
                   contract: dict[str, Any] | None = None) -> int:
    """Number of other graph nodes in ``role`` (producers/consumers) of ``topic``."""
    c = contract or load_contract()
    return len([n for n in c["topics"][topic].get(role, []) if n in graph and n != node])


def ns_to_s(t_ns: int) -> float:
    """Nanoseconds to seconds (``t_ns / 1e9``, the one conversion used everywhere)."""
    return t_ns / 1e9


def s_to_ns(t: float) -> int:
    """Seconds to integer nanoseconds (rounded to nearest)."""
    return int(round(t * 1e9))


def stamp_to_ns(stamp: Any) -> int:
    """``builtin_interfaces/Time`` to integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def raw_stamp_ns(cdr: bytes) -> int:
    """Header stamp (ns) of a serialized message whose first field is a ``std_msgs/Header``
    (or ``rosgraph_msgs/Clock``): little-endian int32 sec, uint32 nanosec after the
    4-byte CDR encapsulation header."""
    sec = int.from_bytes(cdr[4:8], "little", signed=True)
    nsec = int.from_bytes(cdr[8:12], "little", signed=False)
    return sec * 1_000_000_000 + nsec


# --------------------------------------------------------------------------- parameters
@dataclass(frozen=True)
class Param:
    """One node parameter: name, default, meaning (with unit), allowed range.

    Attributes
    ----------
    name : str
        Parameter name.
    default : bool, int, float, str or list
        Default value; its Python type fixes the ROS parameter type.
    description : str
        Meaning and SI unit, shown by ``ros2 param describe`` and ``-h``.
    low, high : float or None
        Inclusive range for numeric parameters (``FloatingPointRange`` /
        ``IntegerRange`` in the descriptor).
    read_only : bool
        True where a live change makes no sense (set at start-up only).
    choices : tuple of str
        Allowed values of a string parameter.
    """

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    read_only: bool = False
    choices: tuple[str, ...] = ()

    def check(self, value: Any) -> str | None:
        """Return ``None`` if ``value`` is allowed, else the rejection reason."""
        if self.choices and value not in self.choices:
            return f"{self.name}={value!r} is not allowed: expected one of {list(self.choices)}"
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            lo = -float("inf") if self.low is None else self.low
            hi = float("inf") if self.high is None else self.high
            if not (lo <= value <= hi):  # also rejects NaN
                return f"{self.name}={value!r} is not allowed: expected {lo} <= {self.name} <= {hi}"
        return None

    def descriptor(self) -> Any:
        """The ``rcl_interfaces/ParameterDescriptor`` of this parameter."""
        from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
        types = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
                 float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}
        if isinstance(self.default, list):
            inner = type(self.default[0]) if self.default else str
            ptype = {str: ParameterType.PARAMETER_STRING_ARRAY,
                     float: ParameterType.PARAMETER_DOUBLE_ARRAY,
                     int: ParameterType.PARAMETER_INTEGER_ARRAY,
                     bool: ParameterType.PARAMETER_BOOL_ARRAY}[inner]
        else:
            ptype = types[type(self.default)]
        d = ParameterDescriptor(name=self.name, type=ptype, description=self.description,
                                read_only=self.read_only)
        if self.choices:
            d.additional_constraints = f"one of {list(self.choices)}"
        if self.low is not None or self.high is not None:
            if isinstance(self.default, bool):
                pass
            elif isinstance(self.default, int):
                d.integer_range = [IntegerRange(from_value=int(self.low if self.low is not None else -2**63),
                                                to_value=int(self.high if self.high is not None else 2**63 - 1),
                                                step=0)]
            elif isinstance(self.default, float):
                d.floating_point_range = [FloatingPointRange(
                    from_value=float(self.low if self.low is not None else -sys.float_info.max),
                    to_value=float(self.high if self.high is not None else sys.float_info.max), step=0.0)]
        return d


COMMON_PARAMS: tuple[Param, ...] = (
    Param("graph_nodes", list(NODE_NAMES),
          "nodes of the running graph; start-up waits until every publisher/subscription of a "
          "documented topic is matched with these nodes", read_only=True),
    Param("progress_period", 0.01, "wall-clock period of progress (flow-control) reports (s)",
          low=0.001, high=1.0, read_only=True),
    Param("diagnostics_period", 1.0, "wall-clock period of /diagnostics (s)",
          low=0.1, high=60.0, read_only=True),
)


def help_text(node: str, params: Sequence[Param], summary: str) -> str:
    """``-h`` text of a node: summary, topics from the contract, parameter table."""
    c = load_contract()
    lines = [f"usage: ros2 run shear_cell {node} [--ros-args -p NAME:=VALUE ... "
             "--params-file FILE]", "", summary.strip(), "", "topics (msg_docs/topics.yaml):"]
    for role, label in (("producers", "publishes"), ("consumers", "subscribes")):
        for t in topics_of(node, role, c):
            lines.append(f"  {label:10s} {t}  [{c['topics'][t]['type']}, qos {c['topics'][t]['qos']}]")
    lines += ["", "parameters:"]
    for p in list(params) + list(COMMON_PARAMS):
        rng = ""
        if p.low is not None or p.high is not None:
            rng = f" [{p.low}, {p.high}]"
        if p.choices:
            rng = f" {list(p.choices)}"
        ro = " (read-only)" if p.read_only else ""
        lines.append(f"  {p.name} = {p.default!r}{rng}{ro}\n      {p.description}")
    return "\n".join(lines)


def polling_params(what: str) -> tuple[Param, ...]:
    """The batch-polling parameters shared by the high-rate consumers.

    Parameters
    ----------
    what : str
        What one batch holds, for the description (e.g. "encoder messages").
    """
    return (
        Param("batch", 50, f"{what} decoded per batch (larger = faster, later)", low=1, high=1000,
              read_only=True),
        Param("process_period", 0.005, "wall-clock period of batch processing (s)",
              low=0.0005, high=1.0, read_only=True),
        Param("poll", True, "take the input in batches from the reader (no executor callback "
              "per message) every process_period, rather than by callbacks", read_only=True),
    )
