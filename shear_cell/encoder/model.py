"""Optical encoder model: sample times, timing jitter, interpolation, quantization.

The encoders read the motor angle theta_D and the plate angle phi at the
nominal times ``k / rate`` (computed as ``k * (1 / rate)``, like the ground
truth), optionally displaced by a Gaussian timing jitter. Between two
ground-truth samples the angle is the cubic Hermite interpolant of the
positions and their derivatives (omega_D for theta_D, phi' for phi), which
is exact to third order in the ground-truth step. The interpolated angle is
then quantized by counting ticks.

Quantization convention (counting ticks): an incremental encoder reports
the number of whole ticks passed, ``floor(angle / resolution)``, so the
reading is ``floor(angle / resolution) * resolution``: always an integer
multiple of the resolution, never above the true angle, error in
``[0, resolution)`` (mean resolution/2, std resolution/sqrt(12)).

Jitter: sample ``k`` is taken at ``k / rate + j_k`` with
``j_k ~ N(0, jitter^2)`` clipped to ``+-0.49 / rate`` so sample times stay
strictly increasing (the clip is irrelevant for jitter << 1/rate, the
physical case: time resolution 2e-5 s against a 1e-3 s period). The first
sample is clipped to the first ground-truth time. ``j_k`` is a pure function
of (seed, k): blocks of :data:`JITTER_BLOCK` samples are drawn from a
``numpy.random.Generator`` keyed by ``SeedSequence([seed, stream, block])``,
so the samples do not depend on how the ground truth is pushed (one sample
at a time by the encoder node, or big arrays offline).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shear_cell.errors import ParameterError
from shear_cell.scenes.spec import EncoderSpec

__all__ = ["JITTER_BLOCK", "MAX_RATE", "EncoderModel", "EncoderSamples", "quantize"]

#: Samples per independently seeded block of jitter draws.
JITTER_BLOCK = 4096
#: Stream identifier mixed into the seed (keeps the encoder's random
#: numbers independent of the simulator's, which use the same seed).
_STREAM = 0x5EC0DE
#: Jitter clip as a fraction of the sample period.
_CLIP = 0.49
#: Highest sample rate (Hz): the encoders' time resolution is ~2e-5 s (50 kHz); 1 MHz leaves room.
MAX_RATE = 1e6

Array = NDArray[np.float64]


def quantize(angle: ArrayLike, resolution: float) -> Array:
    """Quantize angles by counting whole encoder ticks.

    Parameters
    ----------
    angle : array_like
        Angles (rad).
    resolution : float
        Tick size (rad), >= 0. 0 means an ideal encoder: the input is
        returned unchanged (as a float64 array, no copy if already one).

    Returns
    -------
    ndarray
        ``floor(angle / resolution) * resolution`` (rad): integer multiples
        of ``resolution`` with ``0 <= angle - result < resolution``.

    Raises
    ------
    ParameterError
        ``resolution`` negative or not finite.
    """
    x = np.asarray(angle, dtype=np.float64)
    if not (math.isfinite(resolution) and resolution >= 0):
        raise ParameterError("encoder.resolution", resolution, "a finite number >= 0 (rad)")
    if resolution == 0:
        return x
    n = np.floor(x / resolution)
    # x / resolution may round across an integer: fix the tick count so
    # that n * resolution <= x < (n + 1) * resolution holds in floating point.
    n -= n * resolution > x
    n += (n + 1) * resolution <= x
    return n * resolution


@dataclass(frozen=True)
class EncoderSamples:
    """Encoder readings.

    Attributes
    ----------
    t : ndarray
        Actual sample times (s), strictly increasing (jitter included).
    theta_d : ndarray
        Motor angle, quantized (rad).
    phi : ndarray
        Plate angle, quantized (rad).
    """

    t: Array
    theta_d: Array
    phi: Array

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @staticmethod
    def concat(parts: list[EncoderSamples]) -> EncoderSamples:
        """Concatenate consecutive sample blocks."""
        if not parts:
            empty = np.empty(0)
            return EncoderSamples(empty, empty.copy(), empty.copy())
        return EncoderSamples(
            np.concatenate([p.t for p in parts]),
            np.concatenate([p.theta_d for p in parts]),
            np.concatenate([p.phi for p in parts]),
        )


def _hermite(s: Array, t0: Array, t1: Array, x0: Array, x1: Array, d0: Array, d1: Array) -> Array:
    """Cubic Hermite interpolant through (t0, x0, d0) and (t1, x1, d1) at s."""
    h = t1 - t0
    u = (s - t0) / h
    u2 = u * u
    u3 = u2 * u
    return ((2 * u3 - 3 * u2 + 1) * x0 + (u3 - 2 * u2 + u) * h * d0
            + (-2 * u3 + 3 * u2) * x1 + (u3 - u2) * h * d1)


class EncoderModel:
    """Streaming encoder: ground-truth samples in, encoder samples out.

    Parameters
    ----------
    spec : EncoderSpec
        Resolution (rad), rate (Hz) and jitter std (s).
    seed : int
        Seed of the jitter stream (unused when jitter is 0).

    Notes
    -----
    State across :meth:`push` calls: the last ground-truth sample and the
    index of the next encoder sample. A sample is emitted as soon as the
    ground truth reaches its time, so pushing the same ground truth in any
    split gives bit-identical output.

    Examples
    --------
    >>> import numpy as np
    >>> from shear_cell.scenes.spec import EncoderSpec
    >>> enc = EncoderModel(EncoderSpec(resolution=1e-3, rate=100.0), seed=0)
    >>> t = np.arange(11) * 0.01
    >>> out = enc.push(t, 0.5 * t, 0.2 * t, np.full(11, 0.5), np.full(11, 0.2))
    >>> len(out), float(out.theta_d[-1])
    (11, 0.05)
    """

    def __init__(self, spec: EncoderSpec, seed: int) -> None:
        if not (math.isfinite(spec.rate) and 0 < spec.rate <= MAX_RATE):
            raise ParameterError("encoder.rate", spec.rate, f"a number of Hz in (0, {MAX_RATE:.0e}]")
        if not (math.isfinite(spec.jitter) and spec.jitter >= 0):
            raise ParameterError("encoder.jitter", spec.jitter, "a finite number >= 0 (s)")
        quantize(0.0, spec.resolution)  # validates the resolution
        self.spec = spec
        self.seed = int(seed)
        self.period = 1.0 / spec.rate
        self._k_next: int | None = None
        self._k_first = 0
        self._t_first = 0.0
        self._last: tuple[float, float, float, float, float] | None = None
        self._block_index = -1
        self._block: Array = np.empty(0)

    @property
    def samples_emitted(self) -> int:
        """Number of encoder samples emitted so far."""
        return 0 if self._k_next is None else self._k_next - self._k_first

    def _jitter_block(self, b: int) -> Array:
        if b != self._block_index:
            rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([self.seed, _STREAM, b])))
            lim = _CLIP * self.period
            self._block = np.clip(self.spec.jitter * rng.standard_normal(JITTER_BLOCK), -lim, lim)
            self._block_index = b
        return self._block

    def jitter(self, k0: int, k1: int) -> Array:
        """Timing jitter (s) of samples ``k0 <= k < k1`` (a pure function of seed and k)."""
        if self.spec.jitter == 0 or k1 <= k0:
            return np.zeros(max(k1 - k0, 0))
        out = np.empty(k1 - k0)
        k = k0
        while k < k1:
            b, off = divmod(k, JITTER_BLOCK)
            n = min(JITTER_BLOCK - off, k1 - k)
            out[k - k0:k - k0 + n] = self._jitter_block(b)[off:off + n]
            k += n
        return out

    def sample_times(self, k0: int, k1: int) -> Array:
        """Actual sample times (s) of samples ``k0 <= k < k1`` (nominal ``k / rate`` + jitter)."""
        s = np.arange(k0, k1, dtype=np.float64) * self.period
        if self.spec.jitter > 0:
            s = s + self.jitter(k0, k1)
        if k0 <= self._k_first < k1:
            i = self._k_first - k0
            s[i] = max(s[i], self._t_first)
        return s

    def push(self, t: ArrayLike, theta_d: ArrayLike, phi: ArrayLike,
             omega_d: ArrayLike, v: ArrayLike) -> EncoderSamples:
        """Feed ground-truth samples, get the encoder samples they complete.

        Parameters
        ----------
        t : array_like
            Ground-truth times (s), strictly increasing across calls.
        theta_d, phi : array_like
            Motor and plate angle (rad).
        omega_d, v : array_like
            Their time derivatives (rad/s), used by the Hermite interpolant.

        Returns
        -------
        EncoderSamples
            Samples with times in (previous last t, last t] (the first call
            also includes a sample at the first t when it falls on the grid).

        Raises
        ------
        ParameterError
            Arrays of unequal length, a NaN or infinite sample (naming its
            index and time), or times not strictly increasing.
        """
        arrays = [np.atleast_1d(np.asarray(a, dtype=np.float64)) for a in (t, theta_d, phi, omega_d, v)]
        n = arrays[0].shape[0]
        if any(a.ndim != 1 or a.shape[0] != n for a in arrays):
            raise ParameterError("encoder input", [a.shape for a in arrays], "1-D arrays of equal length")
        for name, a in zip(("t", "theta_d", "phi", "omega_d", "v"), arrays, strict=True):
            bad = np.flatnonzero(~np.isfinite(a))
            if bad.size:
                i = int(bad[0])
                raise ParameterError(f"encoder input {name}[{i}]", float(a[i]),
                                     f"a finite number (sample {i} of this push, t = {float(arrays[0][i])!r} s; "
                                     f"{bad.size} non-finite sample(s) in {name})")
        if n == 0:
            e = np.empty(0)
            return EncoderSamples(e, e.copy(), e.copy())
        if self._last is None:
            tt, x1, x2, d1, d2 = arrays
            self._t_first = float(tt[0])
            k = max(0, math.ceil(self._t_first * self.spec.rate))
            while k > 0 and (k - 1) * self.period >= self._t_first:
                k -= 1
            while k * self.period < self._t_first:
                k += 1
            self._k_first = self._k_next = k
        else:
            tt, x1, x2, d1, d2 = (np.concatenate(([p], a)) for p, a in zip(self._last, arrays, strict=True))
        if (n > 1 or self._last is not None) and not np.all(tt[1:] > tt[:-1]):
            k = int(np.argmin(tt[1:] > tt[:-1])) + 1
            raise ParameterError("t", float(tt[k]), f"strictly increasing times: > {float(tt[k - 1])!r} (s)")
        self._last = (float(tt[-1]), float(x1[-1]), float(x2[-1]), float(d1[-1]), float(d2[-1]))
        assert self._k_next is not None
        t_end = tt[-1]
        k_hi = math.floor((t_end + self.period) * self.spec.rate) + 2
        s = self.sample_times(self._k_next, max(k_hi, self._k_next))
        m = int(np.searchsorted(s, t_end, side="right"))
        s = s[:m]
        self._k_next += m
        if m == 0:
            e = np.empty(0)
            return EncoderSamples(e, e.copy(), e.copy())
        i1 = np.searchsorted(tt, s, side="left")
        exact = tt[i1] == s
        a1, a2 = x1[i1], x2[i1]  # exact hits are copies of the ground truth
        if not exact.all():
            ne = ~exact
            sn, j1 = s[ne], i1[ne]
            j0 = j1 - 1  # >= 0: only an exact hit can sit at the first time
            a1[ne] = _hermite(sn, tt[j0], tt[j1], x1[j0], x1[j1], d1[j0], d1[j1])
            a2[ne] = _hermite(sn, tt[j0], tt[j1], x2[j0], x2[j1], d2[j0], d2[j1])
        res = self.spec.resolution
        return EncoderSamples(s, quantize(a1, res), quantize(a2, res))
