"""Torque estimation from encoder angles and resampling on a plate-angle grid.

Shared by the ``torque_estimator`` node and the offline analysis (one
implementation): :func:`estimate_torque`, :class:`StreamingTorqueEstimator`,
:func:`resample_on_angle`, :class:`StreamingAngleResampler`.
"""
from __future__ import annotations

from shear_cell.estimator.resample import AngleGrid, StreamingAngleResampler, resample_on_angle
from shear_cell.estimator.savgol import StreamingTorqueEstimator, TorqueEstimate, estimate_torque, savgol_noise_gain

__all__ = ["AngleGrid", "StreamingAngleResampler", "StreamingTorqueEstimator", "TorqueEstimate",
           "estimate_torque", "resample_on_angle", "savgol_noise_gain"]
