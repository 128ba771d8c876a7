"""Exceptions of shear_cell, one per concern.

Every message names the offending parameter, its value and the allowed
range, so a lab user can fix the input without reading the code.
"""
from __future__ import annotations

from typing import Any


class ShearCellError(Exception):
    """Base class of every error raised by shear_cell."""


class ParameterError(ShearCellError, ValueError):
    """A parameter is unknown, of the wrong type, or out of range.

    Parameters
    ----------
    key : str
        Dotted name of the parameter (``section.key``).
    value : Any
        The rejected value.
    allowed : str
        Human-readable description of the allowed values or range.
    """

    def __init__(self, key: str, value: Any, allowed: str) -> None:
        self.key = key
        self.value = value
        self.allowed = allowed
        super().__init__(f"{key}={value!r} is not allowed: expected {allowed}")


class SceneError(ShearCellError):
    """A scene file cannot be found or parsed."""


class SimulationError(ShearCellError):
    """The integrator cannot proceed (e.g. a step that would leave the model's domain)."""


class BagError(ShearCellError):
    """A rosbag2 bag cannot be written or read (names the path)."""


class AnalysisError(ShearCellError):
    """An analysis cannot be computed from the data given (e.g. too few events)."""
