"""Savitzky-Golay torque estimator, offline and streaming (one implementation).

The granular reaction torque is estimated from the two encoder angles as

    tau = kappa (theta_D - phi) - I phi''

(minus sign: Newton's law with tau the resisting torque, see
``../shared/physics.md``; the source paper prints ``+ I phi''``). The spring
stretch ``theta_D - phi`` is formed sample by sample, then smoothed; ``phi'``
and ``phi''`` are Savitzky-Golay derivatives of ``phi`` over ``window``
samples assumed uniformly spaced at ``1/rate`` seconds.

Interior samples (``window//2`` or more from both ends) are computed by a
dot product of the same coefficient vectors in :func:`estimate_torque` and
:class:`StreamingTorqueEstimator`, so both give the same values there. End
samples are a polynomial fit to the first (last) ``window`` samples, as
``scipy.signal.savgol_filter(mode='interp')`` does.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.signal import savgol_coeffs

from shear_cell.errors import ParameterError

__all__ = ["StreamingTorqueEstimator", "TorqueEstimate", "estimate_torque", "savgol_noise_gain"]


@dataclass(frozen=True)
class TorqueEstimate:
    """Smoothed plate kinematics and torque at the sample times.

    Attributes
    ----------
    t : ndarray
        Sample times (s).
    tau : ndarray
        Reaction torque kappa (theta_D - phi) - I phi'' (N m).
    phi : ndarray
        Smoothed plate angle (rad).
    v : ndarray
        Plate angular velocity phi' (rad/s).
    acc : ndarray
        Plate angular acceleration phi'' (rad/s^2).
    stretch : ndarray
        Smoothed spring stretch theta_D - phi (rad).
    """

    t: np.ndarray
    tau: np.ndarray
    phi: np.ndarray
    v: np.ndarray
    acc: np.ndarray
    stretch: np.ndarray

    def __len__(self) -> int:
        return int(self.t.size)

    @staticmethod
    def empty() -> TorqueEstimate:
        """Return an estimate with no samples."""
        z = np.empty(0)
        return TorqueEstimate(z, z, z, z, z, z)

    @staticmethod
    def concat(parts: list[TorqueEstimate]) -> TorqueEstimate:
        """Concatenate estimates in time order."""
        if not parts:
            return TorqueEstimate.empty()
        return TorqueEstimate(*(np.concatenate([getattr(p, f) for p in parts])
                                for f in ("t", "tau", "phi", "v", "acc", "stretch")))


def _validate_options(kappa: float, inertia: float, window: int, polyorder: int) -> None:
    if not np.isfinite(kappa) or kappa <= 0:
        raise ParameterError("estimator.kappa", kappa, "a finite stiffness > 0 (N m/rad)")
    if not np.isfinite(inertia) or inertia < 0:
        raise ParameterError("estimator.inertia", inertia, "a finite moment of inertia >= 0 (kg m^2)")
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 5 or window % 2 == 0:
        raise ParameterError("estimator.window", window, "an odd integer >= 5 (samples)")
    if isinstance(polyorder, bool) or not isinstance(polyorder, (int, np.integer)) or not 2 <= polyorder < window:
        raise ParameterError("estimator.polyorder", polyorder, f"an integer in [2, window={window})")


@lru_cache(maxsize=32)
def sg_coefficients(window: int, polyorder: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Dot-product Savitzky-Golay coefficients for derivatives 0, 1, 2 at unit sample spacing.

    Divide derivative ``d`` by ``dt**d`` (s) for a sample period ``dt``.
    """
    c0, c1, c2 = (np.asarray(savgol_coeffs(window, polyorder, deriv=d, delta=1.0, use="dot"), dtype=float)
                  for d in (0, 1, 2))
    return c0, c1, c2


def savgol_noise_gain(window: int, polyorder: int, deriv: int) -> float:
    """Root-sum-square of the SG coefficients at unit spacing.

    White noise of standard deviation ``s`` on the input gives noise of
    standard deviation ``s * gain / dt**deriv`` on the output.
    """
    _validate_options(1.0, 0.0, window, polyorder)
    return float(np.sqrt(np.sum(sg_coefficients(window, polyorder)[deriv] ** 2)))


def _interior(stretch: np.ndarray, phi: np.ndarray, window: int, polyorder: int,
              dt: float, kappa: float, inertia: float) -> tuple[np.ndarray, ...]:
    """Centre-point SG values for every full window of the block (len - window + 1).

    Each output is the dot product of one window of samples with the
    coefficients (``numpy.correlate``, direct): it depends only on that
    window, so offline and streaming give the same values whatever the
    chunking. At large angles the rounding is ~1e-16 |phi| per sample,
    far below the encoder's quantum.
    """
    c0, c1, c2 = sg_coefficients(window, polyorder)
    if phi.size < window:
        z = phi[:0]
        return z, z, z, z, z
    phi_s = np.correlate(phi, c0, "valid")
    v = np.correlate(phi, c1, "valid") / dt
    acc = np.correlate(phi, c2, "valid") / (dt * dt)
    st = np.correlate(stretch, c0, "valid")
    tau = kappa * st - inertia * acc
    return tau, phi_s, v, acc, st


def _edge(stretch: np.ndarray, phi: np.ndarray, positions: np.ndarray, polyorder: int,
          dt: float, kappa: float, inertia: float) -> tuple[np.ndarray, ...]:
    """Polynomial fit over one whole window, evaluated at ``positions`` (sample offsets)."""
    x = np.arange(phi.size, dtype=float) - (phi.size // 2)
    p0 = phi[phi.size // 2]
    cp = np.polyfit(x, phi - p0, polyorder)
    cs = np.polyfit(x, stretch, polyorder)
    xp = positions - (phi.size // 2)
    phi_s = p0 + np.polyval(cp, xp)
    v = np.polyval(np.polyder(cp, 1), xp) / dt
    acc = np.polyval(np.polyder(cp, 2), xp) / (dt * dt)
    st = np.polyval(cs, xp)
    return kappa * st - inertia * acc, phi_s, v, acc, st


def _as_1d(name: str, x: object) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.ndim != 1:
        raise ParameterError(name, f"array of shape {arr.shape}", "a 1-D array")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(name, "array with NaN/inf", "finite values")
    return arr


def estimate_torque(t: np.ndarray, theta_d: np.ndarray, phi: np.ndarray, *, kappa: float,
                    inertia: float, window: int, polyorder: int = 3,
                    rate: float | None = None) -> TorqueEstimate:
    """Estimate plate velocity, acceleration and reaction torque from encoder angles.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times (s), strictly increasing, nominally uniform.
    theta_d, phi : array_like, shape (n,)
        Motor angle theta_D and plate angle phi (rad), e.g. quantized encoder samples.
    kappa : float
        Spring stiffness (N m/rad), > 0.
    inertia : float
        Moment of inertia I of plate and annexes (kg m^2), >= 0.
    window : int
        Savitzky-Golay window (samples), odd, >= 5, at most n.
    polyorder : int, optional
        Polynomial order, 2 <= polyorder < window (default 3).
    rate : float, optional
        Sample rate (Hz). Default: ``(n - 1) / (t[-1] - t[0])``.

    Returns
    -------
    TorqueEstimate
        One value per input sample (interior: centred SG; ends: window fit).

    Raises
    ------
    ParameterError
        On a bad option or array (names the key, the value and the allowed range).

    Notes
    -----
    tau = kappa (theta_D - phi) - I phi'' (minus sign, ``physics.md``). With
    quantization step q on phi (uniform error, std q/sqrt(12)) the noise on
    phi'' has std ``q/sqrt(12) * savgol_noise_gain(window, polyorder, 2) * rate**2``.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(1000) / 1000.0
    >>> est = estimate_torque(t, 0.1 * t, 0.5 * t**2, kappa=0.36, inertia=0.01, window=51)
    >>> round(float(est.acc[500]), 6)
    1.0
    """
    _validate_options(kappa, inertia, window, polyorder)
    t = _as_1d("t", t)
    theta_d = _as_1d("theta_d", theta_d)
    phi = _as_1d("phi", phi)
    n = t.size
    if theta_d.size != n or phi.size != n:
        raise ParameterError("theta_d/phi", (theta_d.size, phi.size), f"arrays of the length of t ({n})")
    if n < window:
        raise ParameterError("estimator.window", window, f"at most the number of samples ({n})")
    if np.any(np.diff(t) <= 0):
        raise ParameterError("t", "non-increasing times", "strictly increasing sample times (s)")
    if rate is None:
        rate = (n - 1) / (t[-1] - t[0])
    elif not np.isfinite(rate) or rate <= 0:
        raise ParameterError("estimator.rate", rate, "a sample rate > 0 (Hz)")
    dt = 1.0 / rate
    stretch = theta_d - phi
    h = window // 2
    mid = _interior(stretch, phi, window, polyorder, dt, kappa, inertia)
    head = _edge(stretch[:window], phi[:window], np.arange(h, dtype=float), polyorder, dt, kappa, inertia)
    tail = _edge(stretch[-window:], phi[-window:], np.arange(h + 1, window, dtype=float), polyorder, dt,
                 kappa, inertia)
    tau, phi_s, v, acc, st = (np.concatenate([a, b, c]) for a, b, c in zip(head, mid, tail, strict=True))
    return TorqueEstimate(t.copy(), tau, phi_s, v, acc, st)


class StreamingTorqueEstimator:
    """Streaming form of :func:`estimate_torque` (same coefficients, same values).

    Each sample is output once ``window // 2`` later samples have arrived
    (fixed delay); the first ``window // 2`` samples come out with the first
    full window (edge fit, as offline), the last ones on :meth:`flush`.
    Memory: ``window`` samples. Work: O(window) per sample.

    Parameters
    ----------
    kappa : float
        Spring stiffness (N m/rad), > 0.
    inertia : float
        Moment of inertia (kg m^2), >= 0.
    window : int
        Savitzky-Golay window (samples), odd, >= 5.
    polyorder : int
        Polynomial order, 2 <= polyorder < window.
    rate : float
        Nominal sample rate (Hz), > 0 (the spacing the derivatives assume).
    """

    def __init__(self, kappa: float, inertia: float, window: int, polyorder: int = 3,
                 rate: float = 1000.0) -> None:
        _validate_options(kappa, inertia, window, polyorder)
        if not np.isfinite(rate) or rate <= 0:
            raise ParameterError("estimator.rate", rate, "a sample rate > 0 (Hz)")
        self.kappa = float(kappa)
        self.inertia = float(inertia)
        self.window = int(window)
        self.polyorder = int(polyorder)
        self.rate = float(rate)
        self._dt = 1.0 / self.rate
        self._t = np.empty(0)
        self._stretch = np.empty(0)
        self._phi = np.empty(0)
        self._started = False  # head (first window//2 samples) already output
        self.count_in = 0
        self.count_out = 0

    @property
    def delay(self) -> int:
        """Output delay in samples (``window // 2``)."""
        return self.window // 2

    def push(self, t: np.ndarray | float, theta_d: np.ndarray | float, phi: np.ndarray | float) -> TorqueEstimate:
        """Add samples; return the estimates that became available (possibly none).

        Parameters
        ----------
        t, theta_d, phi : float or array_like
            New sample times (s), motor and plate angles (rad), in time order.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        theta_d = np.atleast_1d(np.asarray(theta_d, dtype=float))
        phi = np.atleast_1d(np.asarray(phi, dtype=float))
        if not (t.shape == theta_d.shape == phi.shape) or t.ndim != 1:
            raise ParameterError("push", (t.shape, theta_d.shape, phi.shape), "1-D arrays of equal length")
        if t.size == 0:
            return TorqueEstimate.empty()
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(theta_d)) and np.all(np.isfinite(phi))):
            raise ParameterError("push", "NaN/inf sample", "finite times and angles")
        prev = self._t[-1:] if self._t.size else t[:0]
        if np.any(np.diff(np.concatenate([prev, t])) <= 0):
            raise ParameterError("t", "non-increasing times", "strictly increasing sample times (s)")
        self.count_in += t.size
        ts = np.concatenate([self._t, t])
        st = np.concatenate([self._stretch, theta_d - phi])
        ph = np.concatenate([self._phi, phi])
        w, h = self.window, self.window // 2
        if ts.size < w:
            self._t, self._stretch, self._phi = ts, st, ph
            return TorqueEstimate.empty()
        parts = []
        if not self._started:
            head = _edge(st[:w], ph[:w], np.arange(h, dtype=float), self.polyorder, self._dt,
                         self.kappa, self.inertia)
            parts.append((ts[:h], *head))
            first = 0
            self._started = True
        else:
            first = 1  # the kept buffer's own window was output by the previous push
        mid = _interior(st[first:], ph[first:], w, self.polyorder, self._dt, self.kappa, self.inertia)
        parts.append((ts[first + h: ts.size - h], *mid))
        self._t, self._stretch, self._phi = ts[-w:], st[-w:], ph[-w:]
        out = TorqueEstimate(*(np.concatenate([p[i] for p in parts]) for i in range(6)))
        self.count_out += len(out)
        return out

    def flush(self) -> TorqueEstimate:
        """Output the last ``window // 2`` samples (edge fit, as offline) and reset.

        Samples pushed before a full window arrived (fewer than ``window``
        in all) are dropped.
        """
        w, h = self.window, self.window // 2
        out = TorqueEstimate.empty()
        if self._started:
            tail = _edge(self._stretch, self._phi, np.arange(h + 1, w, dtype=float), self.polyorder,
                         self._dt, self.kappa, self.inertia)
            out = TorqueEstimate(self._t[h + 1:], *tail)
        self.count_out += len(out)
        self._t = np.empty(0)
        self._stretch = np.empty(0)
        self._phi = np.empty(0)
        self._started = False
        return out
