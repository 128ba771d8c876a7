"""Compiled (numba) simulation loop: slip steps, stop location, closed-form sticks.

State vector ``st`` (float64):

    ST_T     time t (s)
    ST_S     spring stretch theta_D - phi (rad), integrated as a state
    ST_PHI   plate angle phi (rad)
    ST_V     plate velocity phi' (rad/s), >= 0 at the end of every step
    ST_STUCK 1.0 while stuck
    ST_TREF  time at which the current stick began (s)
    ST_SREF  stretch at that time (rad)
    ST_FRESH 1.0 from a detachment until the first step that moves the plate

Equations (physics.md): ``I v' = kappa s - tau_d(v) - tau_s(phi)``,
``s' = omega_D(t) - v``, ``phi' = v``. The motor angle theta_D(t) is the
exact integral of the piecewise-linear drive (never differenced with phi).

The kernels take three records: :class:`Model` (friction law and its
parameters, inertia, stiffness, scheme, dt), :class:`DriveArrays` (the
piecewise-linear drive) and the landscape's
:class:`~shear_cell.plate.landscape.LandscapeState`.

Step sequence: a slip starts at its detachment time and advances by
``min(dt, next drive breakpoint - t)``; a step whose end velocity is
negative is shortened to the stop. The output samples ``k * period`` do
not enter the step sequence: a sample inside a step is the scheme's own
step from the step's start to the sample time (rk8: the step's order-7
dense output, 4 more stages per step with samples instead of 12 per
sample), computed for output only
(the state sequence, hence the trajectory, does not depend on
``output.rate``). A run that ends inside a step keeps the state at the
step's start, so a run split into chunks takes the same steps
(bitwise-equal results). Stops (inertial schemes) are located inside the
step by root finding (Illinois regula falsi on the step length,
safeguarded by bisection) until ``|v| < 1e-13`` rad/s; the plate then
sticks with v = 0.

A stick costs O(1): the detachment time, at which ``kappa s`` first exceeds
``tau_d(0) + static_excess + tau_s(phi)``, is computed in closed form from
the drive (:func:`shear_cell.motor.drive.reach_time`); samples inside the
stick are evaluated in closed form, not stepped.

Schemes (``SCHEMES``):

- ``euler`` (order 1): semi-implicit Euler, linearly implicit in the
  friction slope: ``v1 = v + h a(v)/(1 + h tau_d'(v)/I)``, then
  ``phi1 = phi + h v1``, ``s1 = s + int omega_D - h v1``. Stable for stiff
  positive damping; on the weakening branch needs ``h gamma / I < 1``.
- ``rk2`` (order 2): explicit midpoint rule.
- ``rk4`` (order 4): classical Runge-Kutta.
- ``rk8`` (order 8): the 12-stage order-8 formula of Dormand and Prince's
  DOP853 (Hairer, Norsett and Wanner, *Solving ODEs I*, II.10; the
  coefficients are scipy's, ``scipy.integrate._ivp.dop853_coefficients``)
  at the fixed step, without its error estimate. It pays on smooth slips
  (deterministic friction, no landscape: bench/work_precision.py); on the
  OU landscape, which is not differentiable, it is no better than rk4 at
  three times the cost. Its stages and dense output live in ``Model.work``.
- ``overdamped`` (I = 0, monotone linear friction, order 1): with tau_s
  frozen at the step's start angle (an Ito, left-point rule in the
  landscape; a midpoint/Heun rule would be the Stratonovich reading that
  shifts the ABBM exponent), the remaining linear ODE
  ``gamma phi' = kappa (theta_D - phi) - tau0 - tau_s`` is solved exactly
  (exponential integrator, exact for any ``dt kappa/gamma``); the velocity
  at the step's end is ``v1 = (kappa s1 - tau0 - tau_s(phi1)) / gamma``
  with the landscape at the new angle. If it is negative the plate sticks
  there (the left-point rule's stop: the frozen velocity inside the step is
  never negative) until the spring exceeds ``tau0 + tau_s(phi1)``, which
  the closed-form stick finds. Every step costs two landscape evaluations,
  whatever the landscape's roughness (bench_kernels measures it against
  rk4; test_limits checks the ABBM velocity statistics).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.integrate._ivp import dop853_coefficients as _dop853

from shear_cell.jit import kernel
from shear_cell.motor.drive import integral, reach_time, seg_index, seg_integral, seg_omega
from shear_cell.plate.friction import LINEAR, LOG, static_threshold
from shear_cell.plate.landscape import LI_FULL, LI_LAW, NONE, LandscapeState, evaluate_slot, keep_from

__all__ = [
    "N_OUT",
    "N_STATE",
    "N_WORK",
    "ORDERS",
    "SCHEMES",
    "STAGES",
    "DriveArrays",
    "Model",
    "advance",
    "slip_step",
]

EULER, RK2, RK4, OVERDAMPED, RK8 = 0, 1, 2, 3, 4
SCHEMES = {"euler": EULER, "rk2": RK2, "rk4": RK4, "overdamped": OVERDAMPED, "rk8": RK8}
ORDERS = {"euler": 1, "rk2": 2, "rk4": 4, "overdamped": 1, "rk8": 8}
#: stages (right-hand-side evaluations) per step of each scheme
STAGES = {"euler": 1, "rk2": 2, "rk4": 4, "overdamped": 1, "rk8": _dop853.N_STAGES}

# rk8: DOP853's order-8 Butcher tableau (nodes C8, matrix A8, weights B8), extended by
# the stage at the step's end (row N8) and the three stages of its order-7 dense output
N8 = _dop853.N_STAGES
N8X = _dop853.N_STAGES_EXTENDED
C8 = np.ascontiguousarray(_dop853.C, dtype=np.float64)
A8 = np.ascontiguousarray(_dop853.A, dtype=np.float64)
B8 = np.ascontiguousarray(_dop853.B, dtype=np.float64)
D8 = np.ascontiguousarray(_dop853.D, dtype=np.float64)
N8F = _dop853.INTERPOLATOR_POWER
#: length of ``Model.work``: the rk8 stages of s, phi and v (extended), then the
#: dense output's coefficients (N8F per component)
N_WORK = 3 * N8X + 3 * N8F

ST_T, ST_S, ST_PHI, ST_V, ST_STUCK, ST_TREF, ST_SREF, ST_FRESH = 0, 1, 2, 3, 4, 5, 6, 7
N_STATE = 8
# output columns
O_T, O_TH, O_S, O_PHI, O_W, O_V, O_TD, O_TS, O_STUCK = 0, 1, 2, 3, 4, 5, 6, 7, 8
N_OUT = 9
# transition records (detachments and stops): time (s), kind, phi (rad), stretch (rad)
E_T, E_KIND, E_PHI, E_S = 0, 1, 2, 3
N_EV = 4
KIND_STOP, KIND_DETACH = 0.0, 1.0
# advance() status codes
OK, LEFT_WINDOW, NOT_FINITE, EVENTS_FULL, RING_FULL = 0, 1, 2, 3, 4

V_TOL = 1e-13  # rad/s, |v| at a located stop
MAX_ROOT_IT = 200


class Model(NamedTuple):
    """The deterministic part of a scene, for the kernels (SI units).

    Attributes
    ----------
    law : int
        Friction law id (:mod:`shear_cell.plate.friction`).
    fp : ndarray
        ``[tau0, gamma, omega0, static_excess]`` (N m, N m s/rad, rad/s, N m).
    inertia : float
        Moment of inertia I (kg m^2); 0 for the overdamped scheme.
    kappa : float
        Spring stiffness (N m/rad).
    scheme : int
        Scheme id (:data:`SCHEMES`).
    dt : float
        Time step (s).
    work : ndarray
        Scratch of ``rk8`` (float64, ``N_WORK`` long; the kernels allocate
        nothing): the stages of the current step and the coefficients of its
        dense output, written by every rk8 step.
    """

    law: int
    fp: np.ndarray
    inertia: float
    kappa: float
    scheme: int
    dt: float
    work: np.ndarray


class DriveArrays(NamedTuple):
    """The piecewise-linear drive: segment start times (s), omega_D at the starts
    (rad/s), slopes (rad/s^2) and motor angles at the starts (rad)."""

    tk: np.ndarray
    wk: np.ndarray
    sk: np.ndarray
    thk: np.ndarray


@kernel()
def _phi1(x: float) -> float:
    """(1 - exp(-x)) / x, accurate for small x."""
    if x < 1e-3:
        return 1.0 - x / 2.0 + x * x / 6.0 - x * x * x / 24.0
    return -math.expm1(-x) / x


@kernel()
def _phi2(x: float) -> float:
    """(x - 1 + exp(-x)) / x^2, accurate for small x."""
    if x < 1e-2:
        return 0.5 - x / 6.0 + x * x / 24.0 - x * x * x / 120.0 + x * x * x * x / 720.0
    return (x + math.expm1(-x)) / (x * x)


@kernel(inline=True)
def _tau_s(land: LandscapeState, phi: float, slot: int) -> float:
    """tau_s(phi) on descent path ``slot``, skipping the call entirely without a landscape."""
    if land.li[LI_LAW] == NONE:
        return 0.0
    return evaluate_slot(land, phi, slot)


@kernel(inline=True)
def _td(law: int, tau0: float, gam: float, w0: float, v: float) -> float:
    """tau_d(v) on scalars (same formulas as friction.tau_d, no array argument)."""
    if law == LOG:
        if v >= 0.0:
            return tau0 + gam * (v - 2.0 * w0 * math.log1p(v / w0))
        return tau0 - gam * v
    if law == LINEAR:
        return tau0 + gam * v
    return tau0


@kernel(inline=True)
def _rates(m: Model, drv: DriveArrays, kseg: int, tt: float, si: float, vi: float,
           ts: float) -> tuple[float, float, float]:
    """(s', phi', v') of a Runge-Kutta stage at time ``tt`` in drive segment ``kseg``, with tau_s = ``ts``.

    A trial stage with v < 0 (only possible just before a located stop) does
    not move the plate backwards: its position rate is max(v, 0) (and the
    stretch rate omega_D - max(v, 0)), its friction the C1 continuation.
    Identical to the plain right-hand side while v >= 0.
    """
    rate = max(vi, 0.0)
    w = drv.wk[kseg] + drv.sk[kseg] * (tt - drv.tk[kseg])
    return (w - rate, rate,
            (m.kappa * si - _td(m.law, m.fp[0], m.fp[1], m.fp[2], vi) - ts) * (1.0 / m.inertia))


@kernel(inline=True)
def _rk8_stages(m: Model, drv: DriveArrays, land: LandscapeState, h: float, t: float, s: float,
                phi: float, v: float, kseg: int, ts0: float, slot: int, first: int, last: int) -> None:
    """Stages ``first .. last - 1`` of the extended rk8 tableau into ``m.work`` (the
    earlier ones must be there); stage 0's tau_s is ``ts0``.

    DOP853 has negative coefficients, so a stage's angle can fall below the
    step's start when the plate barely moves (a detachment, a stop): its
    landscape is then queried at the start angle, as the plate never moves
    backwards (and the landscape is not kept below it: ``keep_from``).
    """
    noisy = land.li[LI_LAW] != NONE
    w = m.work
    for i in range(first, last):
        si = s
        pi = phi
        vi = v
        for j in range(i):
            a = A8[i, j] * h
            if a != 0.0:
                si += a * w[j]
                pi += a * w[N8X + j]
                vi += a * w[2 * N8X + j]
        ts = ts0
        if noisy and i > 0:
            ts = evaluate_slot(land, max(pi, phi), slot)
        rs, rp, rv = _rates(m, drv, kseg, t + C8[i] * h, si, vi, ts)
        w[i] = rs
        w[N8X + i] = rp
        w[2 * N8X + i] = rv


@kernel()
def _rk8_step(m: Model, drv: DriveArrays, land: LandscapeState, h: float, t: float, s: float,
              phi: float, v: float, kseg: int, ts0: float, slot: int) -> tuple[float, float, float]:
    """One rk8 step (see :func:`slip_step`); its stages stay in ``m.work`` (for :func:`_rk8_dense`)."""
    _rk8_stages(m, drv, land, h, t, s, phi, v, kseg, ts0, slot, 0, N8)
    w = m.work
    ds = 0.0
    dp = 0.0
    dv = 0.0
    for i in range(N8):
        b = B8[i] * h
        ds += b * w[i]
        dp += b * w[N8X + i]
        dv += b * w[2 * N8X + i]
    return s + ds, phi + dp, v + dv


@kernel()
def _rk8_dense(m: Model, drv: DriveArrays, land: LandscapeState, h: float, t: float, s: float, phi: float,
               v: float, kseg: int, ts0: float, s1: float, p1: float, v1: float, slot: int) -> None:
    """DOP853's order-7 dense output of the rk8 step of length ``h`` from (s, phi, v) to
    (s1, phi1, v1), whose 12 stages are in ``m.work``: 4 more stages (the step's end
    and three inside), then the interpolant's coefficients (scipy's
    ``DOP853._dense_output_impl``), for :func:`_rk8_sample`."""
    _rk8_stages(m, drv, land, h, t, s, phi, v, kseg, ts0, slot, N8, N8X)
    w = m.work
    y0 = (s, phi, v)
    y1 = (s1, p1, v1)
    for c in range(3):
        k = c * N8X
        f = 3 * N8X + c * N8F
        dy = y1[c] - y0[c]
        w[f] = dy
        w[f + 1] = h * w[k] - dy
        w[f + 2] = 2.0 * dy - h * (w[k + N8] + w[k])
        for r in range(N8F - 3):
            acc = 0.0
            for j in range(N8X):
                acc += D8[r, j] * w[k + j]
            w[f + 3 + r] = h * acc


@kernel(inline=True)
def _dense_poly(w: np.ndarray, f: int, x: float) -> float:
    """One component's interpolant (coefficients ``w[f:f + N8F]``) at the fraction ``x``, less its start value."""
    y = 0.0
    for i in range(N8F):
        y += w[f + N8F - 1 - i]
        y *= x if i % 2 == 0 else 1.0 - x
    return y


@kernel(inline=True)
def _rk8_sample(m: Model, x: float, s: float, phi: float, v: float) -> tuple[float, float, float]:
    """The dense output at the fraction ``x`` of the step from (s, phi, v) (after :func:`_rk8_dense`)."""
    f = 3 * N8X
    return (s + _dense_poly(m.work, f, x), phi + _dense_poly(m.work, f + N8F, x),
            v + _dense_poly(m.work, f + 2 * N8F, x))


@kernel(inline=True)
def slip_step(m: Model, drv: DriveArrays, land: LandscapeState, h: float, t: float, s: float,
              phi: float, v: float, kseg: int, ts0: float, slot: int) -> tuple[float, float, float]:
    """One step of length ``h`` (s) from (t, s, phi, v) inside drive segment ``kseg``.

    ``ts0`` is tau_s(phi) (N m; the caller has it: every step, its retakes
    by the stop finder and its output samples start at the same angle);
    the other stages query the landscape on descent path ``slot``.
    Returns ``(s1, phi1, v1)``; ``v1`` may be negative (the caller then
    locates the stop, or, overdamped, sticks). For ``overdamped`` the
    incoming ``v`` is ignored and ``v1 = (kappa s1 - tau0 - tau_s(phi1)) / gamma``.

    Written flat on purpose: the landscape is called only when there is one
    and the drive/friction are evaluated on scalars.
    """
    fp = m.fp
    law = m.law
    kappa = m.kappa
    tau0 = fp[0]
    gam = fp[1]
    w0 = fp[2]
    noisy = land.li[LI_LAW] != NONE
    t0k = drv.tk[kseg]
    wseg = drv.wk[kseg]
    sig = drv.sk[kseg]
    w_a = wseg + sig * (t - t0k)
    # drive integral over [t, t + h] inside the segment
    dth = h * (wseg + 0.5 * sig * ((t - t0k) + (t + h - t0k)))
    if m.scheme == OVERDAMPED:
        f0 = kappa * s - tau0 - ts0
        lam = kappa / gam
        x = lam * h
        # F(h) = F0 e^{-x} + kappa int_0^h e^{-lam (h-u)} (w_a + sig u) du
        f1 = f0 * math.exp(-x) + kappa * (w_a * h * _phi1(x) + sig * h * h * _phi2(x))
        s1 = s + (f1 - f0) / kappa
        phi1 = phi + (dth - (s1 - s))
        ts1 = evaluate_slot(land, phi1, slot) if noisy else 0.0
        return s1, phi1, (kappa * s1 - tau0 - ts1) / gam
    inv_i = 1.0 / m.inertia
    ts = ts0
    if m.scheme == EULER:
        acc = (kappa * s - _td(law, tau0, gam, w0, v) - ts) * inv_i
        if law == LOG:
            jac = (gam * (v - w0) / (v + w0) if v >= 0.0 else -gam) * inv_i
        elif law == LINEAR:
            jac = gam * inv_i
        else:
            jac = 0.0
        v1 = v + h * acc / (1.0 + h * jac)
        return s + dth - h * v1, phi + h * v1, v1
    if m.scheme == RK8:
        return _rk8_step(m, drv, land, h, t, s, phi, v, kseg, ts0, slot)
    # explicit Runge-Kutta on y = (s, phi, v), the stage rates by _rates
    k1s, k1p, k1v = _rates(m, drv, kseg, t, s, v, ts)
    s2 = s + 0.5 * h * k1s
    p2 = phi + 0.5 * h * k1p
    v2 = v + 0.5 * h * k1v
    if noisy:
        ts = evaluate_slot(land, p2, slot)
    k2s, k2p, k2v = _rates(m, drv, kseg, t + 0.5 * h, s2, v2, ts)
    if m.scheme == RK2:
        return s + h * k2s, phi + h * k2p, v + h * k2v
    s3 = s + 0.5 * h * k2s
    p3 = phi + 0.5 * h * k2p
    v3 = v + 0.5 * h * k2v
    if noisy:
        ts = evaluate_slot(land, p3, slot)
    k3s, k3p, k3v = _rates(m, drv, kseg, t + 0.5 * h, s3, v3, ts)
    s4 = s + h * k3s
    p4 = phi + h * k3p
    v4 = v + h * k3v
    if noisy:
        ts = evaluate_slot(land, p4, slot)
    k4s, k4p, k4v = _rates(m, drv, kseg, t + h, s4, v4, ts)
    c = h / 6.0
    return (s + c * (k1s + 2.0 * k2s + 2.0 * k3s + k4s),
            phi + c * (k1p + 2.0 * k2p + 2.0 * k3p + k4p),
            v + c * (k1v + 2.0 * k2v + 2.0 * k3v + k4v))


@kernel()
def _locate_stop(m: Model, drv: DriveArrays, land: LandscapeState, h: float, t: float, s: float,
                 phi: float, v: float, kseg: int, v_end: float, ts0: float) -> tuple[float, float, float, float]:
    """Step length x in [0, h] at which the step's end velocity is 0 (inertial schemes).

    Illinois regula falsi on g(x) = v1(x), with g(0) = v >= 0 and
    g(h) = v_end < 0, bisection every fourth iteration and whenever the
    secant leaves the bracket. Stops when ``0 <= g < V_TOL`` (the plate
    never ends a step moving backwards); if the bracket shrinks to rounding
    level first, returns its left end (g >= 0 side), which is x = 0 when
    the plate cannot move at all (a fresh detachment against a barrier).
    Returns (x, s1, phi1, v1).
    """
    lo = 0.0
    glo = v
    s_lo = s
    p_lo = phi
    hi = h
    ghi = v_end
    side = 0
    for it in range(MAX_ROOT_IT):
        if it % 4 == 3:
            x = 0.5 * (lo + hi)
        else:
            x = (lo * ghi - hi * glo) / (ghi - glo)
            if not (lo < x < hi):
                x = 0.5 * (lo + hi)
        if not (lo < x < hi):
            break
        s1, p1, g = slip_step(m, drv, land, x, t, s, phi, v, kseg, ts0, 0)
        if 0.0 <= g < V_TOL:
            return x, s1, p1, g
        if g > 0.0:
            lo = x
            glo = g
            s_lo = s1
            p_lo = p1
            if side == 1:
                ghi *= 0.5
            side = 1
        else:
            hi = x
            ghi = g
            if side == -1:
                glo *= 0.5
            side = -1
    return lo, s_lo, p_lo, glo


@kernel(inline=True)
def _seg_at(tk: np.ndarray, k: int, t: float) -> int:
    """Segment containing ``t``, searching forward from segment ``k`` (amortized O(1): t never decreases)."""
    while k + 1 < tk.size and tk[k + 1] <= t:
        k += 1
    return k


@kernel(inline=True)
def _emit(out: np.ndarray, n: int, m: Model, drv: DriveArrays, k: int, t: float, s: float, phi: float,
          v: float, stuck: bool, ts: float) -> None:
    """Write sample row ``n`` at time ``t`` inside drive segment ``k``."""
    out[n, O_T] = t
    out[n, O_TH] = drv.thk[k] + seg_integral(drv.tk, drv.wk, drv.sk, k, drv.tk[k], t)
    out[n, O_S] = s
    out[n, O_PHI] = phi
    out[n, O_W] = seg_omega(drv.tk, drv.wk, drv.sk, k, t)
    out[n, O_V] = v
    if stuck:
        out[n, O_TD] = m.kappa * s - ts
        out[n, O_STUCK] = 1.0
    else:
        out[n, O_TD] = _td(m.law, m.fp[0], m.fp[1], m.fp[2], v)
        out[n, O_STUCK] = 0.0
    out[n, O_TS] = ts


@kernel(inline=True)
def _record(ev: np.ndarray, n_ev: int, t: float, kind: float, phi: float, s: float) -> None:
    ev[n_ev, E_T] = t
    ev[n_ev, E_KIND] = kind
    ev[n_ev, E_PHI] = phi
    ev[n_ev, E_S] = s


@kernel()
def advance(st: np.ndarray, m: Model, drv: DriveArrays, land: LandscapeState, period: float,
            k0: int, k1: int, out: np.ndarray, ev: np.ndarray) -> tuple[int, int, int]:
    """Advance the state through the samples ``k0 .. k1`` (times ``k * period``).

    Writes one row of ``out`` (columns ``O_*``) per sample and, if ``ev``
    has rows, one row per detachment and stop (columns ``E_*``). A sample
    at the state's current time is emitted without stepping (the first call
    emits t = 0).

    Returns
    -------
    (status, n_samples, n_transitions)
        status ``OK``; ``LEFT_WINDOW`` if the landscape window was left;
        ``NOT_FINITE`` if the state stopped being finite; ``EVENTS_FULL``
        if ``ev`` filled up, ``RING_FULL`` if one step spans more than the
        landscape's ring buffer (in both cases the samples written so far are
        valid and the state is consistent: make room -- a longer ``ev``,
        :func:`~shear_cell.plate.landscape.grow_ring` -- and call again from
        sample ``k0 + n_samples``).
    """
    n = 0
    n_ev = 0
    recording = ev.shape[0] > 0
    k = k0
    kappa = m.kappa
    tau_thr = static_threshold(m.law, m.fp)
    tk, wk, sk = drv.tk, drv.wk, drv.sk
    t = st[ST_T]
    s = st[ST_S]
    phi = st[ST_PHI]
    v = st[ST_V]
    stuck = st[ST_STUCK] != 0.0
    t_ref = st[ST_TREF]
    s_ref = st[ST_SREF]
    fresh = st[ST_FRESH] != 0.0
    t_det = -1.0  # detachment time of the current stick, once known
    ts = 0.0
    kseg = seg_index(tk, t)
    nseg = tk.size
    status = OK
    overdamped = m.scheme == OVERDAMPED
    while k <= k1:
        t_s = k * period
        if stuck:
            if t_det < 0.0:  # once per stick (and per call): phi and the drive are fixed meanwhile
                ts = _tau_s(land, phi, 0)
                if math.isnan(ts):
                    status = LEFT_WINDOW
                    break
                t_det = max(reach_time(tk, wk, sk, t_ref, (tau_thr + ts) / kappa - s_ref), t)
            if t_det >= t_s:
                s = s_ref + integral(tk, wk, sk, t_ref, t_s)
                t = t_s
                kseg = _seg_at(tk, kseg, t)
                _emit(out, n, m, drv, kseg, t, s, phi, 0.0, True, ts)
                n += 1
                k += 1
                continue
            s = s_ref + integral(tk, wk, sk, t_ref, t_det)
            t = t_det
            t_det = -1.0
            v = 0.0
            stuck = False
            fresh = True
            kseg = _seg_at(tk, kseg, t)
            continue
        if t == t_s:
            ts = _tau_s(land, phi, 0)
            kseg = _seg_at(tk, kseg, t)
            _emit(out, n, m, drv, kseg, t, s, phi, v, False, ts)
            n += 1
            k += 1
            continue
        kseg = _seg_at(tk, kseg, t)
        t_end = t + m.dt
        if kseg + 1 < nseg and tk[kseg + 1] < t_end:
            t_end = tk[kseg + 1]
        h = t_end - t
        keep_from(land, phi)  # the step, its retake and its samples never look below phi
        ts0 = _tau_s(land, phi, 0)  # the first stage of the step, its retakes and its samples
        s1, p1, v1 = slip_step(m, drv, land, h, t, s, phi, v, kseg, ts0, 0)
        if land.li[LI_FULL] != 0:
            status = RING_FULL
            break
        stop = False
        held = False
        if not (v1 >= 0.0):
            if math.isnan(v1) or math.isnan(s1) or math.isnan(p1):
                status = NOT_FINITE
                if math.isnan(ts0):
                    status = LEFT_WINDOW
                break
            stop = True
            if not overdamped:
                x, s1, p1, v1 = _locate_stop(m, drv, land, h, t, s, phi, v, kseg, v1, ts0)
                if land.li[LI_FULL] != 0:
                    status = RING_FULL
                    break
                if x > 0.0:
                    t_end = t + x
                else:
                    # no forward progress possible before the stop (a barrier right
                    # ahead): the plate stays stuck for this step
                    held = True
                    s1 = s + seg_integral(tk, wk, sk, kseg, t, t_end)
                    p1 = phi
            v1 = 0.0
        elif not (math.isfinite(s1) and math.isfinite(p1) and v1 < np.inf):
            status = NOT_FINITE
            break
        # samples inside (t, t_end): the scheme's own step to the sample (rk8: its dense output), for
        # output only
        p_prev = phi
        dense = m.scheme == RK8 and not held and k <= k1 and k * period < t_end
        if dense:
            if stop:  # the stages of the located step (the stop finder's last retake may be another)
                s1r, p1r, v1r = _rk8_step(m, drv, land, t_end - t, t, s, phi, v, kseg, ts0, 1)
            else:
                s1r, p1r, v1r = s1, p1, v1
            _rk8_dense(m, drv, land, t_end - t, t, s, phi, v, kseg, ts0, s1r, p1r, v1r, 1)
            if land.li[LI_FULL] != 0:
                status = RING_FULL
                break
        while k <= k1 and k * period < t_end:
            t_s = k * period
            if held:
                ts = ts0
                _emit(out, n, m, drv, kseg, t_s, s + seg_integral(tk, wk, sk, kseg, t, t_s), phi, 0.0, True, ts)
            else:
                if dense:
                    sp, pp, vp = _rk8_sample(m, (t_s - t) / (t_end - t), s, phi, v)
                else:
                    sp, pp, vp = slip_step(m, drv, land, t_s - t, t, s, phi, v, kseg, ts0, 1)
                if not (vp >= 0.0):
                    vp = 0.0  # just before a stop, within the root finder's tolerance
                # the plate never moves backwards: keep the samples of a step
                # ordered between its ends (a correction within the scheme's local
                # error, active on huge steps only), the stretch on the same
                # invariant s + phi = theta_D + const
                pc = min(max(pp, p_prev), p1)
                sp += pp - pc
                pp = pc
                p_prev = pc
                ts = _tau_s(land, pp, 1)
                if land.li[LI_FULL] != 0:
                    status = RING_FULL
                    break
                _emit(out, n, m, drv, kseg, t_s, sp, pp, vp, False, ts)
            n += 1
            k += 1
        if status == RING_FULL:
            break
        if k > k1 and k1 * period < t_end:
            break  # the run ends inside this step: keep its start, retake it next time
        if recording:
            # a detachment is recorded with the first step that moves the plate,
            # so a detachment held by a barrier right ahead is no slip at all;
            # a slip held mid-way stops where it is
            rec_det = fresh and not held
            rec_stop = stop and not (held and fresh)
            if n_ev + int(rec_det) + int(rec_stop) > ev.shape[0]:
                status = EVENTS_FULL
                break
            if rec_det:
                _record(ev, n_ev, t, KIND_DETACH, phi, s)
                n_ev += 1
            if rec_stop:
                if held:
                    _record(ev, n_ev, t, KIND_STOP, phi, s)
                else:
                    _record(ev, n_ev, t_end, KIND_STOP, p1, s1)
                n_ev += 1
        t = t_end
        s = s1
        phi = p1
        v = v1
        fresh = False
        if stop:
            stuck = True
            t_ref = t
            s_ref = s
    st[ST_T] = t
    st[ST_S] = s
    st[ST_PHI] = phi
    st[ST_V] = v
    st[ST_STUCK] = 1.0 if stuck else 0.0
    st[ST_TREF] = t_ref
    st[ST_SREF] = s_ref
    st[ST_FRESH] = 1.0 if fresh else 0.0
    return status, n, n_ev
