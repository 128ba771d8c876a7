"""Slip events and rolling statistics (offline and streaming, one implementation)."""
from __future__ import annotations

from shear_cell.statistics.events import SlipEvents, StreamingSlipDetector, detect_slip_events
from shear_cell.statistics.rolling import RollingHistogram, RollingMoments, gamma_shape_from_log_ratio
from shear_cell.statistics.threshold import velocity_noise_floor

__all__ = ["RollingHistogram", "RollingMoments", "SlipEvents", "StreamingSlipDetector",
           "detect_slip_events", "gamma_shape_from_log_ratio", "velocity_noise_floor"]
