"""Motor side of the cell: the drive profile omega_D(t) and its integral theta_D(t)."""
from __future__ import annotations

from shear_cell.motor.drive import DriveProfile, drive_from_spec

__all__ = ["DriveProfile", "drive_from_spec"]
