"""Quenched stochastic torque landscape tau_s(phi) (N m) in the plate angle.

The value at an angle is a pure function of (seed, angle): it does not
depend on which other angles were queried before, nor in which order, so
the integrator may step over the landscape with any step sequence
(bitwise-equal values).

Construction of the ``ou`` law (one Ornstein-Uhlenbeck process X of rate
``b = a`` and stationary standard deviation ``sigma = sqrt(D/a)``):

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
   interpolated linearly (an error of order sqrt(2 D 1e-12), i.e. 1e-6
   sqrt(D) N m, far below any physical scale).
3. Every random deviate comes from a counter-based hash, splitmix64 of
   (seed, level, base index, index in the cell[, draw]), turned into a
   53-bit uniform and, for normals, by the inverse CDF (Acklam's rational
   approximation, relative error < 1.2e-9), so a value is reproducible
   without storing it. The descent path of the last query is cached (per
   level), so nearby queries -- the integrator moves forward by small
   steps -- only redo the levels below the cell the two share. There are
   two such paths (*slots*): the integrator's steps use slot 0 and its
   output samples slot 1, so a sample does not undo the step's path. The
   hash prefix of every level of the current base cell is kept too, so a
   level costs one splitmix64 round per deviate.

The ``gamma`` law is ``Y = |X|^2`` for an n-dimensional isotropic OU vector
X (``n = 2 r`` unit-variance components of rate ``b = a/2``, ``r =
landscape.shape``, a multiple of 0.5): a squared Bessel (CIR) process with a
Gamma(r, 2) marginal and correlation ``rho_X^2 = exp(-a |dphi|)``;
``tau_s = sqrt(D/a) (Y - n)/sqrt(2 n)`` has mean 0, variance D/a and
skewness 2/sqrt(r). The same base grid and dyadic bridge are used for the
vector, but by rotation invariance only the geometry of the two end
vectors of the current cell matters: the cell is stored as ``(p, q1, q2)``,
the left end ``(p, 0)`` and the right end ``(q1, q2)`` in an orthonormal
frame of their span (``p = |X_l|``, ``q2 >= 0``). The bridge midpoint
``mc (X_l + X_r) + sd Z`` needs the two components of Z in that plane
(two normals) and the length of its orthogonal part (a chi-square with
``n - 2`` degrees of freedom, Marsaglia-Tsang from hashed deviates); the
base chain needs one normal and a chi-square with ``n - 1`` degrees of
freedom per node. This is exact in law (the joint law of Y at all
dyadic points equals that of the n independent components) and costs the
same for every shape. Below the finest level the vector is interpolated
linearly and Y is its squared length, as for n separate components.

``none`` (or D = 0): tau_s = 0 and no random number is drawn.
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from shear_cell.errors import ParameterError, SimulationError
from shear_cell.jit import kernel
from shear_cell.scenes.spec import LandscapeSpec
from shear_cell.seeds import check_seed

__all__ = ["LANDSCAPE_LAWS", "RING", "SLOTS", "Landscape", "LandscapeState", "evaluate", "evaluate_slot", "grow_ring",
           "keep_from", "make_landscape"]

RING = 4096
FINEST = 1e-12  # rad, finest dyadic cell
MAX_LEVELS = 52
NONE, OU, GAMMA = 0, 1, 2
#: largest Gamma shape accepted (n = 2 shape components of the OU vector)
MAX_SHAPE = 1e6

# indices of the integer state/parameter vector ``li``
LI_LAW, LI_NCOMP, LI_DEPTH, LI_HI, LI_CI, LI_CJ, LI_KEEP, LI_FULL = 0, 1, 2, 3, 4, 5, 6, 7
N_LI = 10
#: number of cached descent paths (slot 0: the integrator's steps, slot 1: output samples)
SLOTS = 2
#: offset of a slot's (cached base cell, cached dyadic index) pair in ``li``: LI_CI + 4 * slot
_SLOT_STRIDE = 4
# indices of the float parameter vector ``lf``
LF_H0, LF_ORIGIN, LF_RHO0, LF_SD0, LF_SIGMA, LF_SCALE, LF_OFFSET = 0, 1, 2, 3, 4, 5, 6
# degrees of freedom of the chi-square draws of the gamma law: first node, base step, refinement
LF_DOF0, LF_DOFB, LF_DOFR = 7, 8, 9
# 2**depth (dyadic cells per base cell)
LF_CELLS = 10
# Marsaglia-Tsang constants (d, c) of the three chi-square draws
LF_MT0, LF_MTB, LF_MTR = 11, 13, 15
N_LF = 17
# sub-stream indices of the gamma law's draws per (level, index)
_SUB_Z1, _SUB_Z2, _SUB_CHI = 1, 2, 3

_M64 = (1 << 64) - 1
_GOLD = np.uint64(0x9E3779B97F4A7C15)
_C1 = np.uint64(0xBF58476D1CE4E5B9)
_C2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_TWO53 = 1.0 / 9007199254740992.0

#: integer arguments of the compiled helpers (Python ints or numpy int64)
Int = int | np.integer[Any]


class LandscapeState(NamedTuple):
    """One landscape realisation, as one record for the compiled code.

    The tuple is immutable; its arrays are updated by every query (the
    generation counter and cache keys in ``li``, the ring buffer ``base``,
    the descent caches ``cache`` and ``keys``). Values never depend on that
    state, only the cost of a query does.

    Attributes
    ----------
    seed : ndarray of uint64, shape (1 + SLOTS,)
        The seed, then the hash prefix of each slot's cached base cell.
    li : ndarray of int64, shape (N_LI,)
        Law, number of components n, depth L, furthest base node, slot 0's
        cached base cell and dyadic index, the oldest base node a caller
        still needs (-1: none), a flag set when keeping it would overflow
        the ring (``LI_*``; the caller then grows the ring,
        :func:`grow_ring`), then slot 1's cached base cell and dyadic index.
    lf : ndarray of float64, shape (N_LF,)
        h0 (rad), origin (rad), rho and sd of the base step, sigma, the
        output scale (N m) and offset, chi-square degrees of freedom (``LF_*``).
    base : ndarray, shape (1, RING) (ou) or (3, RING) (gamma)
        Ring buffer of base nodes: X_i (ou); ``|X_i|`` and the coordinates
        of X_{i+1} in the frame of X_i (gamma).
    cache : ndarray, shape (SLOTS, L + 1, 3)
        Per slot, the cell of its last query at every level: ``(X_l, X_r,
        -)`` (ou) or ``(p, q1, q2)`` (gamma).
    mc : ndarray, shape (L + 1,)
        Bridge mean coefficient ``rho / (1 + rho^2)`` per level.
    sdl : ndarray, shape (L + 1,)
        Bridge standard deviation per level.
    keys : ndarray of uint64, shape (SLOTS, L + 1)
        Per slot, the hash prefix of every level of its cached base cell.
    """

    seed: np.ndarray
    li: np.ndarray
    lf: np.ndarray
    base: np.ndarray
    cache: np.ndarray
    mc: np.ndarray
    sdl: np.ndarray
    keys: np.ndarray


def _initial_li(law_id: int, ncomp: int, depth: int) -> np.ndarray:
    li = np.zeros(N_LI, dtype=np.int64)
    li[[LI_LAW, LI_NCOMP, LI_DEPTH]] = law_id, ncomp, depth
    li[[LI_HI, LI_KEEP]] = -1
    li[[LI_CI + _SLOT_STRIDE * k for k in range(SLOTS)]] = -1
    return li


def _none_state(seed: int) -> LandscapeState:
    return LandscapeState(np.array([seed] + [0] * SLOTS, dtype=np.uint64), _initial_li(NONE, 0, 0),
                          np.zeros(N_LF), np.zeros((0, 1)), np.zeros((SLOTS, 1, 3)), np.zeros(1), np.zeros(1),
                          np.zeros((SLOTS, 1), dtype=np.uint64))


def make_landscape(spec: LandscapeSpec, seed: int) -> LandscapeState:
    """Build the landscape of a scene's ``landscape`` section.

    Parameters
    ----------
    spec : LandscapeSpec
        Law, D (N^2 m^2/rad), a (1/rad), shape (gamma law).
    seed : int
        Seed of the counter-based hash (recorded by the caller), in
        ``[0, 2**63 - 1]``.

    Raises
    ------
    ParameterError
        Unknown law, D < 0, a <= 0, a gamma shape that is not a positive
        multiple of 0.5, or a seed outside the seed range.
    """
    seed = check_seed(seed)
    if spec.law not in LANDSCAPE_LAWS:
        raise ParameterError("landscape.law", spec.law, f"one of {sorted(LANDSCAPE_LAWS)}")
    if not (math.isfinite(spec.D) and spec.D >= 0.0):
        raise ParameterError("landscape.D", spec.D, "a finite number >= 0 N^2 m^2/rad")
    law = spec.law if spec.D > 0.0 else "none"
    if law == "none":
        return _none_state(seed)
    if not (math.isfinite(spec.a) and spec.a > 0.0):
        raise ParameterError("landscape.a", spec.a, "a finite number > 0 1/rad")
    var = spec.D / spec.a
    lf = np.zeros(N_LF)
    if law == "ou":
        ncomp, b, sigma, scale, offset, law_id, rows = 1, spec.a, math.sqrt(var), 1.0, 0.0, OU, 1
    else:
        n2 = 2.0 * spec.shape
        if not (math.isfinite(n2) and n2 >= 1.0 and abs(n2 - round(n2)) < 1e-9 and spec.shape <= MAX_SHAPE):
            raise ParameterError("landscape.shape", spec.shape,
                                 f"a multiple of 0.5 in [0.5, {MAX_SHAPE:g}] (a sum of 2*shape squared OU processes)")
        ncomp = round(n2)
        b, sigma, law_id, rows = 0.5 * spec.a, 1.0, GAMMA, 3
        scale = math.sqrt(var / (2.0 * ncomp))
        offset = float(ncomp)
        lf[LF_DOF0], lf[LF_DOFB], lf[LF_DOFR] = ncomp, ncomp - 1, max(ncomp - 2, 0)
        for dof_at, mt_at in ((LF_DOF0, LF_MT0), (LF_DOFB, LF_MTB), (LF_DOFR, LF_MTR)):
            lf[mt_at], lf[mt_at + 1] = _mt_constants(lf[dof_at])
    h0 = min(1e-2 / spec.a, 100.0)
    depth = min(MAX_LEVELS, max(0, math.ceil(math.log2(h0 / FINEST))))
    rho0 = math.exp(-b * h0)
    sd0 = sigma * math.sqrt(-math.expm1(-2.0 * b * h0))
    lf[:7] = [h0, -2.0 * h0, rho0, sd0, sigma, scale, offset]
    lf[LF_CELLS] = 2.0 ** depth
    mc = np.zeros(depth + 1)
    sdl = np.zeros(depth + 1)
    for lev in range(1, depth + 1):
        half = h0 / 2.0 ** lev  # distance from the midpoint to each end
        rho = math.exp(-b * half)
        one_m = -math.expm1(-2.0 * b * half)  # 1 - rho^2
        mc[lev] = rho / (1.0 + rho * rho)
        sdl[lev] = sigma * math.sqrt(one_m / (1.0 + rho * rho))
    seed_arr = np.array([seed] + [0] * SLOTS, dtype=np.uint64)
    return LandscapeState(seed_arr, _initial_li(law_id, ncomp, depth), lf, np.zeros((rows, RING)),
                          np.zeros((SLOTS, depth + 1, 3)), mc, sdl, np.zeros((SLOTS, depth + 1), dtype=np.uint64))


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
        self.seed = check_seed(seed)
        self.state = make_landscape(spec, seed)

    def __call__(self, phi: np.ndarray | float | list[float]) -> np.ndarray:
        """tau_s (N m) at plate angles ``phi`` (rad), evaluated in the given order.

        Raises
        ------
        SimulationError
            If an angle lies more than the ring buffer behind the furthest
            angle queried so far (or below the origin).
        """
        arr = np.asarray(phi, dtype=np.float64)
        out = np.empty(arr.size)
        if not eval_many(self.state, np.ascontiguousarray(arr.reshape(-1)), out):
            raise SimulationError(
                "landscape query outside the stored window (angle too far behind the "
                f"furthest angle reached, or below {self.state.lf[LF_ORIGIN]} rad)")
        return out.reshape(arr.shape)


# ---------------------------------------------------------------- compiled core


@kernel(inline=True)
def _mix(z: np.uint64) -> np.uint64:
    z = z + _GOLD
    z = (z ^ (z >> _S30)) * _C1
    z = (z ^ (z >> _S27)) * _C2
    return z ^ (z >> _S31)


@kernel()
def hash_key(seed: np.uint64, comp: int, i: Int) -> np.uint64:
    """Hash prefix of (seed, component, base index)."""
    return _mix(_mix(seed ^ _mix(np.uint64(comp))) ^ np.uint64(i))


@kernel(inline=True)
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


@kernel(inline=True)
def _unit(h: np.uint64) -> float:
    """53-bit uniform in (0, 1), never 0 or 1."""
    return (float(h >> _S11) + 0.5) * _TWO53


@kernel(inline=True)
def _level_key(key: np.uint64, level: int) -> np.uint64:
    """Hash prefix of (key, level): the part of every deviate of a level that its index does not change."""
    return _mix(key ^ np.uint64(level))


@kernel(inline=True)
def _cell_key(level_key: np.uint64, j: Int) -> np.uint64:
    """Hash prefix of (key, level, j) from the level's prefix (:func:`_level_key`)."""
    return _mix(level_key ^ np.uint64(j))


@kernel(inline=True)
def _pre_normal(pre: np.uint64) -> float:
    """Standard normal deviate of a (key, level, j) prefix (sub-stream 0)."""
    return _ndtri(_unit(pre))


@kernel(inline=True)
def _pre_uniform(pre: np.uint64, sub: int) -> float:
    """Uniform deviate of sub-stream ``sub >= 1`` of a (key, level, j) prefix."""
    return _unit(_mix(pre ^ np.uint64(sub)))


@kernel()
def key_normal(key: np.uint64, level: int, j: Int) -> float:
    """Standard normal deviate keyed by (key, level, j): splitmix64 -> 53-bit uniform -> ndtri."""
    return _pre_normal(_cell_key(_level_key(key, level), j))


@kernel(inline=True)
def _sub_uniform(key: np.uint64, level: int, j: Int, sub: int) -> float:
    """Uniform deviate keyed by (key, level, j, sub); sub >= 1 (sub 0 is :func:`key_normal`)."""
    return _pre_uniform(_cell_key(_level_key(key, level), j), sub)


@kernel()
def hash_normal(seed: np.uint64, comp: int, level: int, i: int, j: int) -> float:
    """Standard normal deviate keyed by (seed, comp, level, i, j)."""
    return key_normal(hash_key(seed, comp, i), level, j)


def _mt_constants(dof: float) -> tuple[float, float]:
    """Marsaglia-Tsang constants ``(d, c)`` of Gamma(dof/2) (``dof >= 2``; zeros otherwise)."""
    if dof < 1.5:
        return 0.0, 0.0
    d = 0.5 * dof - 1.0 / 3.0
    return d, 1.0 / math.sqrt(9.0 * d)


@kernel(inline=True)
def _pre_chi_square(dof: float, d: float, c: float, pre: np.uint64) -> float:
    """:func:`chi_square` from the (key, level, j) prefix of its draws."""
    if dof < 0.5:
        return 0.0
    if dof < 1.5:
        z = _ndtri(_pre_uniform(pre, _SUB_CHI))
        return z * z
    for attempt in range(64):
        sub = _SUB_CHI + 2 * attempt
        x = _ndtri(_pre_uniform(pre, sub))
        w = 1.0 + c * x
        if w <= 0.0:
            continue
        w = w * w * w
        u = _pre_uniform(pre, sub + 1)
        x2 = x * x
        if u < 1.0 - 0.0331 * x2 * x2 or math.log(u) < 0.5 * x2 + d * (1.0 - w + math.log(w)):
            return 2.0 * d * w
    return 2.0 * d  # pragma: no cover - 64 rejections in a row (probability < 1e-100)


@kernel()
def chi_square(dof: float, d: float, c: float, key: np.uint64, level: int, j: Int) -> float:
    """Chi-square deviate with integer ``dof >= 0`` keyed by (key, level, j).

    ``dof`` 0: 0; 1: a squared normal; >= 2: twice a Gamma(dof/2) deviate by
    Marsaglia and Tsang's method (ACM TOMS 26, 2000; ``d``, ``c`` from
    :func:`_mt_constants`), each attempt keyed by its own sub-streams, so
    the value is a pure function of the key.
    """
    return _pre_chi_square(dof, d, c, _cell_key(_level_key(key, level), j))


@kernel()
def _ensure_base(land: LandscapeState, upto: Int) -> None:
    li = land.li
    lf = land.lf
    base = land.base
    s = land.seed[0]
    cap = base.shape[1]
    rho0 = lf[LF_RHO0]
    sd0 = lf[LF_SD0]
    keep = li[LI_KEEP]
    if li[LI_LAW] == OU:
        sig = lf[LF_SIGMA]
        while li[LI_HI] < upto:
            j = li[LI_HI] + 1
            if 0 <= keep <= j - cap:  # would overwrite a node still needed
                li[LI_FULL] = 1
                return
            if j == 0:
                base[0, 0] = sig * hash_normal(s, 0, 0, 0, 0)
            else:
                base[0, j % cap] = rho0 * base[0, (j - 1) % cap] + sd0 * hash_normal(s, 0, 0, j, 0)
            li[LI_HI] = j
        return
    # gamma: node j holds |X_j| (row 0) and, once node j + 1 exists, the
    # coordinates (q1, q2) of X_{j+1} in the frame of X_j (rows 1, 2)
    while li[LI_HI] < upto:
        j = li[LI_HI] + 1
        if 0 <= keep <= j - cap:
            li[LI_FULL] = 1
            return
        key = hash_key(s, 0, j)
        if j == 0:
            base[0, 0] = math.sqrt(chi_square(lf[LF_DOF0], lf[LF_MT0], lf[LF_MT0 + 1], key, 0, 0))
        else:
            r = base[0, (j - 1) % cap]
            q1 = rho0 * r + sd0 * _ndtri(_sub_uniform(key, 0, 0, _SUB_Z1))
            q2 = sd0 * math.sqrt(chi_square(lf[LF_DOFB], lf[LF_MTB], lf[LF_MTB + 1], key, 0, 0))
            base[1, (j - 1) % cap] = q1
            base[2, (j - 1) % cap] = q2
            base[0, j % cap] = math.sqrt(q1 * q1 + q2 * q2)
        li[LI_HI] = j


@kernel(inline=True)
def _refine_gamma(cache: np.ndarray, keys: np.ndarray, mcl: np.ndarray, sdl: np.ndarray, lf: np.ndarray,
                  ncomp: int, depth: int, start: int, jl: np.int64) -> None:
    """Descend one slot's cached (p, q1, q2) cell from level ``start`` to the depth for dyadic index ``jl``."""
    dofr = lf[LF_DOFR]
    mt_d = lf[LF_MTR]
    mt_c = lf[LF_MTR + 1]
    p = cache[start, 0]
    q1 = cache[start, 1]
    q2 = cache[start, 2]
    for lev in range(start + 1, depth + 1):
        parent = jl >> np.int64(depth - lev + 1)
        right = (jl >> np.int64(depth - lev)) & np.int64(1)
        mc = mcl[lev]
        sd = sdl[lev]
        pre = _cell_key(keys[lev], parent)
        z1 = _ndtri(_pre_uniform(pre, _SUB_Z1))
        z2 = _ndtri(_pre_uniform(pre, _SUB_Z2)) if ncomp >= 2 else 0.0
        m1 = mc * (p + q1) + sd * z1
        m2 = mc * q2 + sd * z2
        m3 = sd * math.sqrt(_pre_chi_square(dofr, mt_d, mt_c, pre))
        if right == 0:  # (X_l, X_m): X_l stays the first axis
            q1 = m1
            q2 = math.sqrt(m2 * m2 + m3 * m3)
        else:  # (X_m, X_r) in the frame of X_m; X_r = (q1, q2, 0)
            nm = math.sqrt(m1 * m1 + m2 * m2 + m3 * m3)
            if nm > 0.0:
                dot = (q1 * m1 + q2 * m2) / nm
                cr = q1 * m2 - q2 * m1
                cross = math.sqrt((q2 * m3) ** 2 + (q1 * m3) ** 2 + cr * cr) / nm
            else:  # pragma: no cover - probability zero
                dot = math.sqrt(q1 * q1 + q2 * q2)
                cross = 0.0
            p = nm
            q1 = dot
            q2 = cross
        cache[lev, 0] = p
        cache[lev, 1] = q1
        cache[lev, 2] = q2


@kernel(inline=True)
def _refine_ou(cache: np.ndarray, keys: np.ndarray, mc: np.ndarray, sdl: np.ndarray, depth: int, start: int,
               jl: np.int64) -> None:
    """Descend one slot's cached (X_l, X_r) cell from level ``start`` to the depth for dyadic index ``jl``."""
    xl = cache[start, 0]
    xr = cache[start, 1]
    for lev in range(start + 1, depth + 1):
        parent = jl >> np.int64(depth - lev + 1)
        right = (jl >> np.int64(depth - lev)) & np.int64(1)
        xm = mc[lev] * (xl + xr) + sdl[lev] * _pre_normal(_cell_key(keys[lev], parent))
        xl = xm if right == 1 else xl  # selects, not branches: the bit is random
        xr = xr if right == 1 else xm
        cache[lev, 0] = xl
        cache[lev, 1] = xr


@kernel()
def evaluate_slot(land: LandscapeState, phi: float, slot: int) -> float:
    """tau_s(phi) (N m) using descent path ``slot`` (0 or 1); NaN if ``phi`` is outside the stored window.

    The value does not depend on the slot; a slot only keeps the path of its
    own previous query, so interleaved query sequences (steps and output
    samples) each stay cheap.
    """
    li = land.li
    law = li[LI_LAW]
    if law == NONE:
        return 0.0
    depth = li[LI_DEPTH]
    lf = land.lf
    u = (phi - lf[LF_ORIGIN]) / lf[LF_H0]
    if not (u >= 0.0):
        return np.nan
    fi = math.floor(u)
    i = np.int64(fi)
    frac = u - fi
    scaled = frac * lf[LF_CELLS]
    fj = math.floor(scaled)
    jl = np.int64(fj)
    rem = scaled - fj
    top = np.int64(1) << np.int64(depth)
    if jl >= top:
        jl = top - 1
        rem = 1.0
    cache = land.cache[slot]
    keys = land.keys[slot]
    ci = LI_CI + _SLOT_STRIDE * slot
    start = 0
    if i == li[ci]:
        # levels shared with the cached path: depth minus the bit length of the difference
        diff = jl ^ li[ci + 1]
        start = depth - math.frexp(float(diff))[1] if diff > 0 else depth
    else:
        base = land.base
        cap = base.shape[1]
        if i + 1 > li[LI_HI]:
            _ensure_base(land, i + 1)
            if i + 1 > li[LI_HI]:  # the ring is full (LI_FULL set)
                return np.nan
        if i < li[LI_HI] - cap + 1:
            return np.nan
        if law == OU:
            cache[0, 0] = base[0, i % cap]
            cache[0, 1] = base[0, (i + 1) % cap]
        else:
            cache[0, 0] = base[0, i % cap]
            cache[0, 1] = base[1, i % cap]
            cache[0, 2] = base[2, i % cap]
        key = hash_key(land.seed[0], 0, i)
        land.seed[1 + slot] = key
        for lev in range(1, depth + 1):
            keys[lev] = _level_key(key, lev)
    if law == OU:
        _refine_ou(cache, keys, land.mc, land.sdl, depth, start, jl)
    else:
        _refine_gamma(cache, keys, land.mc, land.sdl, lf, li[LI_NCOMP], depth, start, jl)
    li[ci] = i
    li[ci + 1] = jl
    if law == OU:
        xl = cache[depth, 0]
        return float(xl + rem * (cache[depth, 1] - xl))
    p = cache[depth, 0]
    x1 = p + rem * (cache[depth, 1] - p)
    x2 = rem * cache[depth, 2]
    return float(lf[LF_SCALE] * (x1 * x1 + x2 * x2 - lf[LF_OFFSET]))


@kernel()
def evaluate(land: LandscapeState, phi: float) -> float:
    """tau_s(phi) (N m); NaN if ``phi`` is outside the stored window (descent path 0)."""
    return evaluate_slot(land, phi, 0)


@kernel()
def keep_from(land: LandscapeState, phi: float) -> None:
    """Declare that no query will go below ``phi`` (rad) until the next call (protects its base cell)."""
    if land.li[LI_LAW] != NONE:
        land.li[LI_KEEP] = np.int64(math.floor((phi - land.lf[LF_ORIGIN]) / land.lf[LF_H0]))


def grow_ring(land: LandscapeState) -> LandscapeState:
    """The same landscape with a ring buffer twice as long (after ``LI_FULL`` was set).

    Every stored base node keeps its value; only the layout changes.
    """
    old = land.base
    cap = old.shape[1]
    base = np.zeros((old.shape[0], 2 * cap))
    hi = int(land.li[LI_HI])
    idx = np.arange(max(hi - cap + 1, 0), hi + 1)
    base[:, idx % (2 * cap)] = old[:, idx % cap]
    land.li[LI_FULL] = 0
    return land._replace(base=base)


@kernel()
def eval_many(land: LandscapeState, phi: np.ndarray, out: np.ndarray) -> bool:
    """Evaluate tau_s at each ``phi[k]`` in order into ``out``; False if one is out of window."""
    ok = True
    for k in range(phi.size):
        out[k] = evaluate_slot(land, phi[k], 0)
        if math.isnan(out[k]):
            ok = False
    return ok
