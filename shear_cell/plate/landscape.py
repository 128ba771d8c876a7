"""Quenched stochastic torque landscape tau_s(phi) (N m) in the plate angle.

The value at an angle is a pure function of (seed, angle): it does not
depend on which other angles were queried before, nor in which order, so
the integrator may step over the landscape with any step sequence
(bitwise-equal values). Construction, for each of ``n`` independent
Ornstein-Uhlenbeck components X (rate ``b``, stationary standard deviation
``sigma``):

1. *Base grid* (level 0): nodes at ``phi_i = origin + i h0`` with
   ``h0 = min(1e-2/a, 100)`` rad, generated sequentially by the exact OU
   update ``X_{i+1} = rho X_i + sigma sqrt(1 - rho^2) N_i``,
   ``rho = exp(-b h0)``, ``X_0 ~ N(0, sigma^2)``. Nodes are generated once,
   in order, into a ring buffer of :data:`RING` nodes, so memory does not
   grow with the run length; queries may go back at most ``RING - 2``
   cells behind the furthest node (the plate never moves backwards).
2. *Dyadic refinement*: inside a cell the midpoint is drawn from the exact
   OU bridge given the cell's two end values, ``X_m ~ N(rho (X_l + X_r) /
   (1 + rho^2), sigma^2 (1 - rho^2)/(1 + rho^2))`` with ``rho = exp(-b h/2)``
   for a cell of length h, down to ``L`` levels such that
   ``h0 / 2^L <= 1e-12`` rad (L <= 52). Below that, the finest cell is
   interpolated linearly (an error of order sqrt(2 D 1e-12), i.e. 1e-7
   sqrt(D) N m, far below any physical scale).
3. Every normal deviate comes from a counter-based hash, splitmix64 of
   (seed, component, level, base index, index in the cell), turned into a
   53-bit uniform and then a normal by the inverse CDF (Acklam's rational
   approximation, relative error < 1.2e-9), so a value is
   reproducible without storing it. The descent path of the last query is
   cached (per level), so nearby queries -- the integrator moves forward by
   small steps -- only redo the last levels.

Laws (registry :data:`LANDSCAPE_LAWS`):

- ``ou``: one component, ``b = a``, ``sigma^2 = D/a``; tau_s = X: power
  spectrum ``2D/(a^2 + k^2)``, variance D/a, correlation exp(-a |dphi|).
- ``gamma``: ``n = 2 r`` components (``r = landscape.shape``, a multiple of
  0.5), ``b = a/2``, ``sigma = 1``; ``Y = sum X_i^2`` is a squared Bessel
  (CIR) process with a Gamma(r, 2) marginal and correlation
  ``rho_X^2 = exp(-a |dphi|)``; ``tau_s = sqrt(D/a) (Y - n)/sqrt(2 n)`` has
  mean 0, variance D/a, skewness 2/sqrt(r) (a centred Gamma(r) marginal).
  Sampling each component exactly keeps the bridge property, which the
  noncentral-chi-square CIR transition alone would not give.
- ``none`` (or D = 0): tau_s = 0 and no random number is drawn.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from shear_cell.errors import ParameterError, SimulationError
from shear_cell.scenes.spec import LandscapeSpec

RING = 4096
FINEST = 1e-12  # rad, finest dyadic cell
MAX_LEVELS = 52
NONE, OU, GAMMA = 0, 1, 2

# indices of the integer state/parameter vector ``li``
LI_LAW, LI_NCOMP, LI_DEPTH, LI_HI, LI_CI, LI_CJ = 0, 1, 2, 3, 4, 5
# indices of the float parameter vector ``lf``
LF_H0, LF_ORIGIN, LF_RHO0, LF_SD0, LF_SIGMA, LF_SCALE, LF_OFFSET = 0, 1, 2, 3, 4, 5, 6

_M64 = (1 << 64) - 1
_GOLD = np.uint64(0x9E3779B97F4A7C15)
_C1 = np.uint64(0xBF58476D1CE4E5B9)
_C2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_TWO53 = 1.0 / 9007199254740992.0


@dataclass
class LandscapeState:
    """Arrays describing one landscape realisation to the compiled code.

    Mutable on purpose: ``base``, ``li`` (generation counter, cache keys)
    and the cache arrays are updated by every query. Values never depend
    on that state, only the cost of a query does.
    """

    seed: np.ndarray  # uint64[1 + n]: the seed, then hash prefixes of the cached base cell
    li: np.ndarray  # int64[6]
    lf: np.ndarray  # float64[7]
    base: np.ndarray  # (n, RING) ring buffer of base nodes
    cxl: np.ndarray  # (n, L + 1) left value of the cached cell per level
    cxr: np.ndarray  # (n, L + 1) right value
    mc: np.ndarray  # (L + 1,) bridge mean coefficient rho/(1 + rho^2)
    sdl: np.ndarray  # (L + 1,) bridge standard deviation


def _seed64(seed: int, ncomp: int) -> np.ndarray:
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool):
        raise ParameterError("seed", seed, "an integer")
    out = np.zeros(1 + ncomp, dtype=np.uint64)
    out[0] = int(seed) & _M64
    return out


def make_landscape(spec: LandscapeSpec, seed: int) -> LandscapeState:
    """Build the landscape of a scene's ``landscape`` section.

    Parameters
    ----------
    spec : LandscapeSpec
        Law, D (N^2 m^2/rad), a (1/rad), shape (gamma law).
    seed : int
        Seed of the counter-based hash (recorded by the caller).

    Raises
    ------
    ParameterError
        Unknown law, D < 0, a <= 0, or a gamma shape that is not a positive
        multiple of 0.5.
    """
    if spec.law not in LANDSCAPE_LAWS:
        raise ParameterError("landscape.law", spec.law, f"one of {sorted(LANDSCAPE_LAWS)}")
    if not (math.isfinite(spec.D) and spec.D >= 0.0):
        raise ParameterError("landscape.D", spec.D, "a finite number >= 0 N^2 m^2/rad")
    law = spec.law if spec.D > 0.0 else "none"
    if law == "none":
        seed_arr = _seed64(seed, 0)
        li = np.array([NONE, 0, 0, -1, -1, 0], dtype=np.int64)
        z2 = np.zeros((0, 1))
        return LandscapeState(seed_arr, li, np.zeros(7), np.zeros((0, 1)), z2, z2.copy(),
                              np.zeros(1), np.zeros(1))
    if not (math.isfinite(spec.a) and spec.a > 0.0):
        raise ParameterError("landscape.a", spec.a, "a finite number > 0 1/rad")
    var = spec.D / spec.a
    if law == "ou":
        ncomp, b, sigma, scale, offset, law_id = 1, spec.a, math.sqrt(var), 1.0, 0.0, OU
    else:
        n2 = 2.0 * spec.shape
        if not (math.isfinite(n2) and n2 >= 1.0 and abs(n2 - round(n2)) < 1e-9 and n2 <= 512):
            raise ParameterError("landscape.shape", spec.shape,
                                 "a multiple of 0.5 in [0.5, 256] (sum of 2*shape squared OU processes)")
        ncomp = int(round(n2))
        b, sigma, law_id = 0.5 * spec.a, 1.0, GAMMA
        scale = math.sqrt(var / (2.0 * ncomp))
        offset = float(ncomp)
    h0 = min(1e-2 / spec.a, 100.0)
    depth = min(MAX_LEVELS, max(0, math.ceil(math.log2(h0 / FINEST))))
    rho0 = math.exp(-b * h0)
    sd0 = sigma * math.sqrt(-math.expm1(-2.0 * b * h0))
    lf = np.array([h0, -2.0 * h0, rho0, sd0, sigma, scale, offset], dtype=np.float64)
    mc = np.zeros(depth + 1)
    sdl = np.zeros(depth + 1)
    for lev in range(1, depth + 1):
        half = h0 / 2.0 ** lev  # distance from the midpoint to each end
        rho = math.exp(-b * half)
        one_m = -math.expm1(-2.0 * b * half)  # 1 - rho^2
        mc[lev] = rho / (1.0 + rho * rho)
        sdl[lev] = sigma * math.sqrt(one_m / (1.0 + rho * rho))
    li = np.array([law_id, ncomp, depth, -1, -1, 0], dtype=np.int64)
    seed_arr = _seed64(seed, ncomp)
    base = np.zeros((ncomp, RING))
    return LandscapeState(seed_arr, li, lf, base, np.zeros((ncomp, depth + 1)),
                          np.zeros((ncomp, depth + 1)), mc, sdl)


LANDSCAPE_LAWS: dict[str, str] = {
    "ou": "Ornstein-Uhlenbeck in phi, variance D/a, correlation exp(-a|dphi|)",
    "gamma": "centred Gamma(shape) marginal, variance D/a, correlation exp(-a|dphi|)",
    "none": "tau_s = 0, no random numbers",
}


class Landscape:
    """tau_s(phi) of one seeded realisation, evaluable from Python.

    Parameters
    ----------
    spec : LandscapeSpec
        The scene's ``landscape`` section.
    seed : int
        Seed; equal seeds give equal landscapes.

    Examples
    --------
    >>> from shear_cell.scenes.spec import LandscapeSpec
    >>> ls = Landscape(LandscapeSpec(law="ou", D=1e-3, a=1.0), seed=1)
    >>> ls([0.0, 0.5]).shape
    (2,)
    """

    def __init__(self, spec: LandscapeSpec, seed: int) -> None:
        self.spec = spec
        self.seed = int(seed)
        self.state = make_landscape(spec, seed)

    def __call__(self, phi: np.ndarray | float) -> np.ndarray:
        """tau_s (N m) at plate angles ``phi`` (rad), evaluated in the given order.

        Raises
        ------
        SimulationError
            If an angle lies more than the ring buffer behind the furthest
            angle queried so far (or below the origin).
        """
        phi = np.ascontiguousarray(phi, dtype=np.float64)
        out = np.empty(phi.size)
        st = self.state
        ok = eval_many(st.seed, st.li, st.lf, st.base, st.cxl, st.cxr, st.mc, st.sdl,
                       phi.reshape(-1), out)
        if not ok:
            raise SimulationError(
                "landscape query outside the stored window (angle too far behind the "
                f"furthest angle reached, or below {st.lf[LF_ORIGIN]} rad)")
        return out.reshape(phi.shape)


# ---------------------------------------------------------------- compiled core


@njit(cache=True, inline="always")
def _mix(z: np.uint64) -> np.uint64:
    z = z + _GOLD
    z = (z ^ (z >> _S30)) * _C1
    z = (z ^ (z >> _S27)) * _C2
    return z ^ (z >> _S31)


@njit(cache=True)
def hash_key(seed: np.uint64, comp: int, i: int) -> np.uint64:
    """Hash prefix of (seed, component, base index)."""
    return _mix(_mix(seed ^ _mix(np.uint64(comp))) ^ np.uint64(i))


@njit(cache=True, inline="always")
def _ndtri(p: float) -> float:
    """Inverse standard normal CDF, Acklam's rational approximation.

    Relative error < 1.2e-9 over (0, 1) (checked against scipy.special.ndtri
    in test_landscape); the central 95 % needs no transcendental function.
    """
    if p < 0.02425:
        q = math.sqrt(-2.0 * math.log(p))
        return ((((((-7.784894002430293e-03 * q - 3.223964580411365e-01) * q - 2.400758277161838e+00) * q
                   - 2.549732539343734e+00) * q + 4.374664141464968e+00) * q + 2.938163982698783e+00)
                / ((((7.784695709041462e-03 * q + 3.224671290700398e-01) * q + 2.445134137142996e+00) * q
                    + 3.754408661907416e+00) * q + 1.0))
    if p > 0.97575:
        q = math.sqrt(-2.0 * math.log1p(-p))
        return -((((((-7.784894002430293e-03 * q - 3.223964580411365e-01) * q - 2.400758277161838e+00) * q
                    - 2.549732539343734e+00) * q + 4.374664141464968e+00) * q + 2.938163982698783e+00)
                 / ((((7.784695709041462e-03 * q + 3.224671290700398e-01) * q + 2.445134137142996e+00) * q
                     + 3.754408661907416e+00) * q + 1.0))
    q = p - 0.5
    r = q * q
    return ((((((-3.969683028665376e+01 * r + 2.209460984245205e+02) * r - 2.759285104469687e+02) * r
               + 1.383577518672690e+02) * r - 3.066479806614716e+01) * r + 2.506628277459239e+00) * q
            / (((((-5.447609879822406e+01 * r + 1.615858368580409e+02) * r - 1.556989798598866e+02) * r
                 + 6.680131188771972e+01) * r - 1.328068155288572e+01) * r + 1.0))


@njit(cache=True)
def key_normal(key: np.uint64, level: int, j: int) -> float:
    """Standard normal deviate keyed by (key, level, j): splitmix64 -> 53-bit uniform -> ndtri."""
    h = _mix(_mix(key ^ np.uint64(level)) ^ np.uint64(j))
    u = (float(h >> _S11) + 0.5) * _TWO53  # (0, 1), never 0 or 1
    return _ndtri(u)


@njit(cache=True)
def hash_normal(seed: np.uint64, comp: int, level: int, i: int, j: int) -> float:
    """Standard normal deviate keyed by (seed, comp, level, i, j)."""
    return key_normal(hash_key(seed, comp, i), level, j)


@njit(cache=True)
def _ensure_base(seed: np.ndarray, li: np.ndarray, lf: np.ndarray, base: np.ndarray, upto: int) -> None:
    ncomp = li[LI_NCOMP]
    rho0 = lf[LF_RHO0]
    sd0 = lf[LF_SD0]
    sig = lf[LF_SIGMA]
    s = seed[0]
    cap = base.shape[1]
    while li[LI_HI] < upto:
        j = li[LI_HI] + 1
        for c in range(ncomp):
            if j == 0:
                base[c, 0] = sig * hash_normal(s, c, 0, 0, 0)
            else:
                base[c, j % cap] = rho0 * base[c, (j - 1) % cap] + sd0 * hash_normal(s, c, 0, j, 0)
        li[LI_HI] = j


@njit(cache=True)
def evaluate(seed: np.ndarray, li: np.ndarray, lf: np.ndarray, base: np.ndarray,
             cxl: np.ndarray, cxr: np.ndarray, mc: np.ndarray, sdl: np.ndarray,
             phi: float) -> float:
    """tau_s(phi) (N m); NaN if ``phi`` is outside the stored window."""
    law = li[LI_LAW]
    if law == NONE:
        return 0.0
    ncomp = li[LI_NCOMP]
    depth = li[LI_DEPTH]
    h0 = lf[LF_H0]
    u = (phi - lf[LF_ORIGIN]) / h0
    if not (u >= 0.0):
        return np.nan
    fi = math.floor(u)
    i = np.int64(fi)
    frac = u - fi
    scaled = frac * (2.0 ** depth)
    fj = math.floor(scaled)
    jl = np.int64(fj)
    rem = scaled - fj
    top = np.int64(1) << np.int64(depth)
    if jl >= top:
        jl = top - 1
        rem = 1.0
    start = 0
    if i == li[LI_CI]:
        diff = jl ^ li[LI_CJ]
        nb = 0
        while diff > 0:
            diff >>= 1
            nb += 1
        start = depth - nb
    else:
        cap = base.shape[1]
        if i + 1 > li[LI_HI]:
            _ensure_base(seed, li, lf, base, i + 1)
        if i < li[LI_HI] - cap + 1:
            return np.nan
        for c in range(ncomp):
            cxl[c, 0] = base[c, i % cap]
            cxr[c, 0] = base[c, (i + 1) % cap]
    if start == 0:  # new base cell: refresh the per-component hash prefixes
        for c in range(ncomp):
            seed[1 + c] = hash_key(seed[0], c, i)
    for lev in range(start + 1, depth + 1):
        parent = jl >> np.int64(depth - lev + 1)
        right = (jl >> np.int64(depth - lev)) & np.int64(1)
        m_c = mc[lev]
        s_d = sdl[lev]
        for c in range(ncomp):
            xl = cxl[c, lev - 1]
            xr = cxr[c, lev - 1]
            xm = m_c * (xl + xr) + s_d * key_normal(seed[1 + c], lev, parent)
            if right == 1:
                cxl[c, lev] = xm
                cxr[c, lev] = xr
            else:
                cxl[c, lev] = xl
                cxr[c, lev] = xm
    li[LI_CI] = i
    li[LI_CJ] = jl
    if law == OU:
        xl = cxl[0, depth]
        return xl + rem * (cxr[0, depth] - xl)
    acc = 0.0
    for c in range(ncomp):
        xl = cxl[c, depth]
        x = xl + rem * (cxr[c, depth] - xl)
        acc += x * x
    return lf[LF_SCALE] * (acc - lf[LF_OFFSET])


@njit(cache=True)
def eval_many(seed: np.ndarray, li: np.ndarray, lf: np.ndarray, base: np.ndarray,
              cxl: np.ndarray, cxr: np.ndarray, mc: np.ndarray, sdl: np.ndarray,
              phi: np.ndarray, out: np.ndarray) -> bool:
    """Evaluate tau_s at each ``phi[k]`` in order into ``out``; False if one is out of window."""
    ok = True
    for k in range(phi.size):
        out[k] = evaluate(seed, li, lf, base, cxl, cxr, mc, sdl, phi[k])
        if math.isnan(out[k]):
            ok = False
    return ok
