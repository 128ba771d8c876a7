"""Plate model: friction laws, quenched landscape, compiled stepper, simulator."""
from __future__ import annotations

from shear_cell.plate.simulator import GroundTruth, Simulator, check_integrable, max_dt

__all__ = ["GroundTruth", "Simulator", "check_integrable", "max_dt"]
