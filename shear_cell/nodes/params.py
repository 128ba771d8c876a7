"""Node parameters: one table of :class:`Param` per node, descriptors, checks, ``-h`` text.

Each node declares its parameters from its table (``PARAMS``) plus
:data:`COMMON_PARAMS`, with a ``ParameterDescriptor`` (description with
unit, ``FloatingPointRange`` / ``IntegerRange``, ``read_only``). A value is
checked by :meth:`Param.check`, which raises
:class:`shear_cell.errors.ParameterError` naming the key, the value and the
allowed range; the node base turns it into the rejection reason of a live
change, or into exit code 2 at start-up.
"""
from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType

from shear_cell.errors import ParameterError
from shear_cell.graph import NODE_NAMES, ParamValue
from shear_cell.recording import topics

__all__ = ["COMMON_PARAMS", "Param", "help_text", "polling_params"]

_SCALAR_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
                 float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}
_ARRAY_TYPES = {str: ParameterType.PARAMETER_STRING_ARRAY, float: ParameterType.PARAMETER_DOUBLE_ARRAY,
                int: ParameterType.PARAMETER_INTEGER_ARRAY, bool: ParameterType.PARAMETER_BOOL_ARRAY}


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
    default: ParamValue
    description: str
    low: float | None = None
    high: float | None = None
    read_only: bool = False
    choices: tuple[str, ...] = ()

    def allowed(self) -> str:
        """The allowed values, as the rejection reason states them."""
        if self.choices:
            return f"one of {list(self.choices)}"
        lo = -math.inf if self.low is None else self.low
        hi = math.inf if self.high is None else self.high
        return f"{lo} <= {self.name} <= {hi}"

    def check(self, value: object) -> None:
        """Raise :class:`ParameterError` unless ``value`` is allowed."""
        if self.choices and value not in self.choices:
            raise ParameterError(self.name, value, self.allowed())
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            lo = -math.inf if self.low is None else self.low
            hi = math.inf if self.high is None else self.high
            if not (lo <= value <= hi):  # also rejects NaN
                raise ParameterError(self.name, value, self.allowed())

    def descriptor(self) -> ParameterDescriptor:
        """The ``rcl_interfaces/ParameterDescriptor`` of this parameter."""
        if isinstance(self.default, list):
            inner = type(self.default[0]) if self.default else str
            ptype = _ARRAY_TYPES[inner]
        else:
            ptype = _SCALAR_TYPES[type(self.default)]
        d = ParameterDescriptor(name=self.name, type=ptype, description=self.description,
                                read_only=self.read_only)
        if self.choices:
            d.additional_constraints = f"one of {list(self.choices)}"
        if (self.low is not None or self.high is not None) and not isinstance(self.default, bool):
            if isinstance(self.default, int):
                d.integer_range = [IntegerRange(
                    from_value=int(self.low if self.low is not None else -2**63),
                    to_value=int(self.high if self.high is not None else 2**63 - 1), step=0)]
            elif isinstance(self.default, float):
                d.floating_point_range = [FloatingPointRange(
                    from_value=float(self.low if self.low is not None else -sys.float_info.max),
                    to_value=float(self.high if self.high is not None else sys.float_info.max), step=0.0)]
        return d


COMMON_PARAMS: tuple[Param, ...] = (
    Param("graph_nodes", list(NODE_NAMES),
          "nodes of this cell (names under the node's namespace); start-up waits until every "
          "publisher/subscription of a documented topic is matched with these nodes", read_only=True),
    Param("progress_period", 0.01, "wall-clock period of progress (flow-control) reports (s)",
          low=0.001, high=1.0, read_only=True),
    Param("diagnostics_period", 1.0, "wall-clock period of /diagnostics (s)",
          low=0.1, high=60.0, read_only=True),
    Param("wait_log_period", 10.0, "while the node waits (peers, scene, clock), it says what for "
          "at start-up and again every this many seconds of wall time (s)",
          low=0.5, high=3600.0, read_only=True),
)


def help_text(node: str, params: Sequence[Param], summary: str) -> str:
    """``-h`` text of a node: summary, topics from the contract, parameter table."""
    usage = f"usage: ros2 run shear_cell {node} [--ros-args -p NAME:=VALUE ... --params-file FILE -r __ns:=/CELL]"
    lines = [usage, "", summary.strip(), "",
             "topics (msg_docs/topics.yaml; relative names are resolved under the node's namespace):"]
    for role, label in (("producers", "publishes"), ("consumers", "subscribes")):
        for t in topics.topics_of(node, role):
            lines.append(f"  {label:10s} {t.name}  [{t.type}, qos {t.qos}]")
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
