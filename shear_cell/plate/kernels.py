"""Compiled (numba) simulation loop: slip steps, stop location, closed-form sticks.

State vector ``st`` (float64):

    ST_T     time t (s)
    ST_S     spring stretch theta_D - phi (rad), integrated as a state
    ST_PHI   plate angle phi (rad)
    ST_V     plate velocity phi' (rad/s), >= 0 at the end of every step
    ST_STUCK 1.0 while stuck
    ST_TREF  time at which the current stick began (s)
    ST_SREF  stretch at that time (rad)

Equations (physics.md): ``I v' = kappa s - tau_d(v) - tau_s(phi)``,
``s' = omega_D(t) - v``, ``phi' = v``. The motor angle theta_D(t) is the
exact integral of the piecewise-linear drive (never differenced with phi).

Steps are ``min(dt, next sample time - t, next drive breakpoint - t)`` so
the samples ``k * period`` are hit exactly and a run split into chunks at
sample times takes the same steps (bitwise-equal results). A step whose end
velocity is negative is shortened: the stop time inside the step is found
by root finding (Illinois regula falsi on the step length, safeguarded by
bisection) until ``|v| < 1e-13`` rad/s; the plate then sticks with v = 0.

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
- ``overdamped`` (I = 0, monotone linear friction, order 1): with tau_s
  frozen at the step's start angle (an Ito, left-point rule in the
  landscape; a midpoint/Heun rule would be the Stratonovich reading that
  shifts the ABBM exponent), the remaining linear ODE
  ``gamma phi' = kappa (theta_D - phi) - tau0 - tau_s`` is solved exactly
  (exponential integrator, exact for any ``dt kappa/gamma``); stops are
  located on ``v = (kappa s - tau0 - tau_s(phi)) / gamma``, by
  :data:`OD_BISECT` bisections of the step (the rough landscape makes
  regula falsi useless there): the plate stops at the last bisection point
  with v >= 0 (within dt/4096 of the stop), where it immediately
  re-detaches if the spring already exceeds the threshold. If no point of
  the step has v >= 0 the plate stays stuck for the step (a barrier right
  ahead). The ABBM velocity statistics are reproduced (test_limits).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from shear_cell.motor.drive import integral, reach_time, seg_end, seg_index, seg_integral, seg_omega, theta_at
from shear_cell.plate.friction import dtau_d, static_threshold, tau_d
from shear_cell.plate.landscape import evaluate

EULER, RK2, RK4, OVERDAMPED = 0, 1, 2, 3
SCHEMES = {"euler": EULER, "rk2": RK2, "rk4": RK4, "overdamped": OVERDAMPED}
ORDERS = {"euler": 1, "rk2": 2, "rk4": 4, "overdamped": 1}

ST_T, ST_S, ST_PHI, ST_V, ST_STUCK, ST_TREF, ST_SREF = 0, 1, 2, 3, 4, 5, 6
N_STATE = 7
# output columns
O_T, O_TH, O_S, O_PHI, O_W, O_V, O_TD, O_TS, O_STUCK = 0, 1, 2, 3, 4, 5, 6, 7, 8
N_OUT = 9

V_TOL = 1e-13  # rad/s, |v| at a located stop
MAX_ROOT_IT = 200
OD_BISECT = 12  # overdamped: bisections locating a stop (resolution dt / 4096)


@njit(cache=True)
def _phi1(x: float) -> float:
    """(1 - exp(-x)) / x, accurate for small x."""
    if x < 1e-3:
        return 1.0 - x / 2.0 + x * x / 6.0 - x * x * x / 24.0
    return -math.expm1(-x) / x


@njit(cache=True)
def _phi2(x: float) -> float:
    """(x - 1 + exp(-x)) / x^2, accurate for small x."""
    if x < 1e-2:
        return 0.5 - x / 6.0 + x * x / 24.0 - x * x * x / 120.0 + x * x * x * x / 720.0
    return (x + math.expm1(-x)) / (x * x)


@njit(cache=True)
def slip_step(scheme, h, t, s, phi, v, kseg, tk, wk, sk, law, fp, inertia, kappa,
              lseed, li, lf, base, cxl, cxr, mc, sdl):
    """One step of length ``h`` (s) from (t, s, phi, v) inside drive segment ``kseg``.

    Returns ``(s1, phi1, v1)``; ``v1`` may be negative (the caller then
    locates the stop). For ``overdamped`` the incoming ``v`` is ignored and
    ``v1 = (kappa s1 - tau0 - tau_s(phi1)) / gamma``.
    """
    if scheme == OVERDAMPED:
        tau0 = fp[0]
        gam = fp[1]
        ts0 = evaluate(lseed, li, lf, base, cxl, cxr, mc, sdl, phi)
        f0 = kappa * s - tau0 - ts0
        lam = kappa / gam
        x = lam * h
        w0 = seg_omega(tk, wk, sk, kseg, t)
        sig = sk[kseg]
        # F(h) = F0 e^{-x} + kappa int_0^h e^{-lam (h-u)} (w0 + sig u) du
        f1 = f0 * math.exp(-x) + kappa * (w0 * h * _phi1(x) + sig * h * h * _phi2(x))
        dth = seg_integral(tk, wk, sk, kseg, t, t + h)
        s1 = s + (f1 - f0) / kappa
        phi1 = phi + (dth - (s1 - s))
        ts1 = evaluate(lseed, li, lf, base, cxl, cxr, mc, sdl, phi1)
        v1 = (kappa * s1 - tau0 - ts1) / gam
        return s1, phi1, v1
    inv_i = 1.0 / inertia
    if scheme == EULER:
        ts0 = evaluate(lseed, li, lf, base, cxl, cxr, mc, sdl, phi)
        acc = (kappa * s - tau_d(law, fp, v) - ts0) * inv_i
        jac = dtau_d(law, fp, v) * inv_i
        v1 = v + h * acc / (1.0 + h * jac)
        phi1 = phi + h * v1
        s1 = s + seg_integral(tk, wk, sk, kseg, t, t + h) - h * v1
        return s1, phi1, v1
    # explicit Runge-Kutta on y = (s, phi, v)
    w_a = seg_omega(tk, wk, sk, kseg, t)
    w_m = seg_omega(tk, wk, sk, kseg, t + 0.5 * h)
    k1s = w_a - v
    k1p = v
    k1v = (kappa * s - tau_d(law, fp, v) - evaluate(lseed, li, lf, base, cxl, cxr, mc, sdl, phi)) * inv_i
    s2 = s + 0.5 * h * k1s
    p2 = phi + 0.5 * h * k1p
    v2 = v + 0.5 * h * k1v
    k2s = w_m - v2
    k2p = v2
    k2v = (kappa * s2 - tau_d(law, fp, v2) - evaluate(lseed, li, lf, base, cxl, cxr, mc, sdl, p2)) * inv_i
    if scheme == RK2:
        return s + h * k2s, phi + h * k2p, v + h * k2v
    w_b = seg_omega(tk, wk, sk, kseg, t + h)
    s3 = s + 0.5 * h * k2s
    p3 = phi + 0.5 * h * k2p
    v3 = v + 0.5 * h * k2v
    k3s = w_m - v3
    k3p = v3
    k3v = (kappa * s3 - tau_d(law, fp, v3) - evaluate(lseed, li, lf, base, cxl, cxr, mc, sdl, p3)) * inv_i
    s4 = s + h * k3s
    p4 = phi + h * k3p
    v4 = v + h * k3v
    k4s = w_b - v4
    k4p = v4
    k4v = (kappa * s4 - tau_d(law, fp, v4) - evaluate(lseed, li, lf, base, cxl, cxr, mc, sdl, p4)) * inv_i
    c = h / 6.0
    return (s + c * (k1s + 2.0 * k2s + 2.0 * k3s + k4s),
            phi + c * (k1p + 2.0 * k2p + 2.0 * k3p + k4p),
            v + c * (k1v + 2.0 * k2v + 2.0 * k3v + k4v))


@njit(cache=True)
def _locate_stop(scheme, h, t, s, phi, v, kseg, tk, wk, sk, law, fp, inertia, kappa,
                 lseed, li, lf, base, cxl, cxr, mc, sdl, v_start, v_end):
    """Step length x in [0, h] at which the step's end velocity is 0.

    Illinois regula falsi on g(x) = v1(x), with g(0) = v_start >= 0 and
    g(h) = v_end < 0, bisection every fourth iteration and whenever the
    secant leaves the bracket. Stops when ``|g| < V_TOL``; if the bracket
    shrinks to rounding level first, returns its left end (g >= 0 side).
    Returns (x, s1, phi1, v1).
    """
    lo = 0.0
    glo = v_start
    s_lo = s
    p_lo = phi
    hi = h
    ghi = v_end
    side = 0
    n_it = OD_BISECT if scheme == OVERDAMPED else MAX_ROOT_IT
    for it in range(n_it):
        if it % 4 == 3 or scheme == OVERDAMPED:
            x = 0.5 * (lo + hi)
        else:
            x = (lo * ghi - hi * glo) / (ghi - glo)
            if not (lo < x < hi):
                x = 0.5 * (lo + hi)
        if not (lo < x < hi):
            break
        s1, p1, g = slip_step(scheme, x, t, s, phi, v, kseg, tk, wk, sk, law, fp, inertia, kappa,
                              lseed, li, lf, base, cxl, cxr, mc, sdl)
        if abs(g) < V_TOL:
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


@njit(cache=True)
def _emit(out, n, t, s, phi, v, stuck, ts, tk, wk, sk, thk, law, fp, kappa):
    k = seg_index(tk, t)
    out[n, O_T] = t
    out[n, O_TH] = theta_at(tk, wk, sk, thk, t)
    out[n, O_S] = s
    out[n, O_PHI] = phi
    out[n, O_W] = seg_omega(tk, wk, sk, k, t)
    out[n, O_V] = v
    if stuck:
        out[n, O_TD] = kappa * s - ts
        out[n, O_STUCK] = 1.0
    else:
        out[n, O_TD] = tau_d(law, fp, v)
        out[n, O_STUCK] = 0.0
    out[n, O_TS] = ts


@njit(cache=True)
def advance(st, tk, wk, sk, thk, law, fp, inertia, kappa, scheme, dt,
            lseed, li, lf, base, cxl, cxr, mc, sdl, period, k0, k1, out):
    """Advance the state through the samples ``k0 .. k1`` (times ``k * period``).

    Writes one row of ``out`` (columns ``O_*``) per sample. A sample at the
    state's current time is emitted without stepping (the first call emits
    t = 0). Returns 0 on success, 1 if the landscape window was left,
    2 if the state stopped being finite.
    """
    n = 0
    k = k0
    tau_thr = static_threshold(law, fp)
    while k <= k1:
        t_s = k * period
        t = st[ST_T]
        if st[ST_STUCK] != 0.0:
            phi = st[ST_PHI]
            ts = evaluate(lseed, li, lf, base, cxl, cxr, mc, sdl, phi)
            if math.isnan(ts):
                return 1
            need = (tau_thr + ts) / kappa - st[ST_SREF]
            t_det = reach_time(tk, wk, sk, st[ST_TREF], need)
            if t_det < t:
                t_det = t
            if t_det >= t_s:
                s_k = st[ST_SREF] + integral(tk, wk, sk, st[ST_TREF], t_s)
                _emit(out, n, t_s, s_k, phi, 0.0, True, ts, tk, wk, sk, thk, law, fp, kappa)
                st[ST_T] = t_s
                st[ST_S] = s_k
                n += 1
                k += 1
                continue
            st[ST_S] = st[ST_SREF] + integral(tk, wk, sk, st[ST_TREF], t_det)
            st[ST_T] = t_det
            st[ST_V] = 0.0
            st[ST_STUCK] = 0.0
            continue
        if t == t_s:
            ts = evaluate(lseed, li, lf, base, cxl, cxr, mc, sdl, st[ST_PHI])
            _emit(out, n, t, st[ST_S], st[ST_PHI], st[ST_V], False, ts, tk, wk, sk, thk, law, fp, kappa)
            n += 1
            k += 1
            continue
        kseg = seg_index(tk, t)
        t_end = t + dt
        t_b = seg_end(tk, kseg)
        if t_b < t_end:
            t_end = t_b
        if t_s <= t_end:
            t_end = t_s
        h = t_end - t
        s = st[ST_S]
        phi = st[ST_PHI]
        v = st[ST_V]
        s1, p1, v1 = slip_step(scheme, h, t, s, phi, v, kseg, tk, wk, sk, law, fp, inertia, kappa,
                               lseed, li, lf, base, cxl, cxr, mc, sdl)
        if not (math.isfinite(s1) and math.isfinite(p1) and math.isfinite(v1)):
            if math.isnan(p1) or math.isnan(v1):
                return 1 if scheme == OVERDAMPED else 2
            return 2
        if v1 < 0.0:
            v_start = v
            if scheme == OVERDAMPED:
                ts0 = evaluate(lseed, li, lf, base, cxl, cxr, mc, sdl, phi)
                v_start = (kappa * s - fp[0] - ts0) / fp[1]
            x, s1, p1, v1 = _locate_stop(scheme, h, t, s, phi, v, kseg, tk, wk, sk, law, fp,
                                         inertia, kappa, lseed, li, lf, base, cxl, cxr, mc, sdl,
                                         v_start, v1)
            if x <= 0.0:
                # no forward progress possible before the stop (a barrier right
                # ahead): the plate stays stuck through this step.
                st[ST_S] = s + seg_integral(tk, wk, sk, kseg, t, t_end)
                st[ST_T] = t_end
                st[ST_V] = 0.0
                st[ST_STUCK] = 1.0
                st[ST_TREF] = t_end
                st[ST_SREF] = st[ST_S]
                continue
            t_stop = t + x
            if t_stop >= t_end:  # the stop coincides with the step end
                t_stop = t_end
            st[ST_T] = t_stop
            st[ST_S] = s1
            st[ST_PHI] = p1
            st[ST_V] = 0.0
            st[ST_STUCK] = 1.0
            st[ST_TREF] = t_stop
            st[ST_SREF] = s1
            continue
        st[ST_T] = t_end
        st[ST_S] = s1
        st[ST_PHI] = p1
        st[ST_V] = v1
    return 0
