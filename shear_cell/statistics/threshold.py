"""The velocity threshold that delimits slip events, derived from the encoder.

One definition, used by the offline analysis and the live ``statistics``
node, so that both count the same events.
"""
from __future__ import annotations

import math

import numpy as np

from shear_cell.errors import ParameterError
from shear_cell.estimator.savgol import savgol_noise_gain, sg_coefficients

__all__ = ["velocity_noise_floor"]

#: the floor never goes below this (rad/s), so that an ideal encoder still gives a positive threshold
MIN_THRESHOLD = 1e-9


def velocity_noise_floor(resolution: float, rate: float, window: int, polyorder: int) -> float:
    """Slip threshold that encoder quantization alone cannot cross (rad/s).

    The larger of (a) 6 standard deviations of white quantization noise
    through the Savitzky-Golay first-derivative filter,
    ``6 q / sqrt(12) * gain * rate``, and (b) twice the peak response of the
    velocity estimate to a single quantum step of the plate angle,
    ``2 q max_k |sum_{j<=k} c1_j| rate``: a slowly creeping plate moves one
    quantum at a time, and each step alone must not start an event. (b)
    dominates for the usual windows. Never below ``MIN_THRESHOLD``.

    Parameters
    ----------
    resolution : float
        Encoder resolution q (rad per tick), >= 0.
    rate : float
        Encoder sample rate (Hz), > 0.
    window : int
        Savitzky-Golay window of the torque estimator (samples, odd).
    polyorder : int
        Savitzky-Golay polynomial order.

    Returns
    -------
    float
        Threshold on the estimated plate velocity (rad/s).
    """
    if not (math.isfinite(resolution) and resolution >= 0):
        raise ParameterError("encoder.resolution", resolution, "a finite resolution >= 0 (rad)")
    if not (math.isfinite(rate) and rate > 0):
        raise ParameterError("encoder.rate", rate, "a finite sample rate > 0 (Hz)")
    c1 = sg_coefficients(window, polyorder)[1]
    white = 6.0 * resolution / math.sqrt(12) * savgol_noise_gain(window, polyorder, 1) * rate
    step = 2.0 * resolution * float(np.max(np.abs(np.cumsum(c1)))) * rate
    return max(white, step, MIN_THRESHOLD)
