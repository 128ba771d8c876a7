"""Plate model: friction laws, quenched landscape, compiled stepper, simulator."""
from __future__ import annotations

from shear_cell.plate.simulator import GroundTruth, Simulator, Transitions, check_integrable, max_dt

__all__ = ["GroundTruth", "Simulator", "Transitions", "check_integrable", "max_dt"]
