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
  ahead). The ABBM velocity statistics are reproduced (test_limits); the
  remaining bias is first order in dt: for c = 0.5 the fitted Gamma shape
  is about 3 % low at dt = 0.01 gamma/kappa, 1.5 % at 0.005, < 1 % at
  0.0025 (measured, 6000 s runs).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from shear_cell.motor.drive import integral, reach_time, seg_index, seg_integral, seg_omega, theta_at
from shear_cell.plate.friction import LINEAR, LOG, static_threshold, tau_d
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


@njit(cache=True, inline="always")
def _tau_s(lseed, li, lf, base, cxl, cxr, mc, sdl, phi):
    """tau_s(phi), skipping the call entirely without a landscape."""
    if li[0] == 0:
        return 0.0
    return evaluate(lseed, li, lf, base, cxl, cxr, mc, sdl, phi)


@njit(cache=True, inline="always")
def _td(law, tau0, gam, w0, v):
    """tau_d(v) on scalars (same formulas as friction.tau_d, no array argument)."""
    if law == LOG:
        if v >= 0.0:
            return tau0 + gam * (v - 2.0 * w0 * math.log1p(v / w0))
        return tau0 - gam * v
    if law == LINEAR:
        return tau0 + gam * v
    return tau0


@njit(cache=True, inline="always")
def slip_step(scheme, h, t, s, phi, v, kseg, tk, wk, sk, law, fp, inertia, kappa,
              lseed, li, lf, base, cxl, cxr, mc, sdl):
    """One step of length ``h`` (s) from (t, s, phi, v) inside drive segment ``kseg``.

    Returns ``(s1, phi1, v1)``; ``v1`` may be negative (the caller then
    locates the stop). For ``overdamped`` the incoming ``v`` is ignored and
    ``v1 = (kappa s1 - tau0 - tau_s(phi1)) / gamma``.

    Written flat on purpose: the landscape is called only inside ``if`` on
    its law and the drive/friction are evaluated on scalars, because every
    call with array arguments costs reference counting (measured 3x slower).
    """
    tau0 = fp[0]
    gam = fp[1]
    w0 = fp[2]
    noisy = li[0] != 0
    t0k = tk[kseg]
    wseg = wk[kseg]
    sig = sk[kseg]
    w_a = wseg + sig * (t - t0k)
    # drive integral over [t, t + h] inside the segment
    dth = h * (wseg + 0.5 * sig * ((t - t0k) + (t + h - t0k)))
    if scheme == OVERDAMPED:
        ts0 = 0.0
        if noisy:
            ts0 = evaluate(lseed, li, lf, base, cxl, cxr, mc, sdl, phi)
        f0 = kappa * s - tau0 - ts0
        lam = kappa / gam
        x = lam * h
        # F(h) = F0 e^{-x} + kappa int_0^h e^{-lam (h-u)} (w_a + sig u) du
        f1 = f0 * math.exp(-x) + kappa * (w_a * h * _phi1(x) + sig * h * h * _phi2(x))
        s1 = s + (f1 - f0) / kappa
        phi1 = phi + (dth - (s1 - s))
        ts1 = 0.0
        if noisy:
            ts1 = evaluate(lseed, li, lf, base, cxl, cxr, mc, sdl, phi1)
        v1 = (kappa * s1 - tau0 - ts1) / gam
        return s1, phi1, v1
    inv_i = 1.0 / inertia
    ts = 0.0
    if noisy:
        ts = evaluate(lseed, li, lf, base, cxl, cxr, mc, sdl, phi)
    if scheme == EULER:
        acc = (kappa * s - _td(law, tau0, gam, w0, v) - ts) * inv_i
        if law == LOG:
            jac = (gam * (v - w0) / (v + w0) if v >= 0.0 else -gam) * inv_i
        elif law == LINEAR:
            jac = gam * inv_i
        else:
            jac = 0.0
        v1 = v + h * acc / (1.0 + h * jac)
        phi1 = phi + h * v1
        s1 = s + dth - h * v1
        return s1, phi1, v1
    # explicit Runge-Kutta on y = (s, phi, v); a trial stage with v < 0 (only
    # possible just before a located stop) does not move the plate backwards:
    # its position rate is max(v, 0) (and the stretch rate omega_D - max(v, 0)),
    # its friction the C1 continuation. Identical to classical RK while v >= 0.
    w_m = wseg + sig * (t + 0.5 * h - t0k)
    k1p = max(v, 0.0)
    k1s = w_a - k1p
    k1v = (kappa * s - _td(law, tau0, gam, w0, v) - ts) * inv_i
    s2 = s + 0.5 * h * k1s
    p2 = phi + 0.5 * h * k1p
    v2 = v + 0.5 * h * k1v
    k2p = max(v2, 0.0)
    k2s = w_m - k2p
    if noisy:
        ts = evaluate(lseed, li, lf, base, cxl, cxr, mc, sdl, p2)
    k2v = (kappa * s2 - _td(law, tau0, gam, w0, v2) - ts) * inv_i
    if scheme == RK2:
        return s + h * k2s, phi + h * k2p, v + h * k2v
    w_b = wseg + sig * (t + h - t0k)
    s3 = s + 0.5 * h * k2s
    p3 = phi + 0.5 * h * k2p
    v3 = v + 0.5 * h * k2v
    k3p = max(v3, 0.0)
    k3s = w_m - k3p
    if noisy:
        ts = evaluate(lseed, li, lf, base, cxl, cxr, mc, sdl, p3)
    k3v = (kappa * s3 - _td(law, tau0, gam, w0, v3) - ts) * inv_i
    s4 = s + h * k3s
    p4 = phi + h * k3p
    v4 = v + h * k3v
    k4p = max(v4, 0.0)
    k4s = w_b - k4p
    if noisy:
        ts = evaluate(lseed, li, lf, base, cxl, cxr, mc, sdl, p4)
    k4v = (kappa * s4 - _td(law, tau0, gam, w0, v4) - ts) * inv_i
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
    t = st[ST_T]
    s = st[ST_S]
    phi = st[ST_PHI]
    v = st[ST_V]
    stuck = st[ST_STUCK] != 0.0
    t_ref = st[ST_TREF]
    s_ref = st[ST_SREF]
    kseg = seg_index(tk, t)
    nseg = tk.size
    status = 0
    while k <= k1:
        t_s = k * period
        if stuck:
            ts = _tau_s(lseed, li, lf, base, cxl, cxr, mc, sdl, phi)
            if math.isnan(ts):
                status = 1
                break
            need = (tau_thr + ts) / kappa - s_ref
            t_det = reach_time(tk, wk, sk, t_ref, need)
            if t_det < t:
                t_det = t
            if t_det >= t_s:
                s = s_ref + integral(tk, wk, sk, t_ref, t_s)
                t = t_s
                _emit(out, n, t, s, phi, 0.0, True, ts, tk, wk, sk, thk, law, fp, kappa)
                n += 1
                k += 1
                continue
            s = s_ref + integral(tk, wk, sk, t_ref, t_det)
            t = t_det
            v = 0.0
            stuck = False
            kseg = seg_index(tk, t)
            continue
        if t == t_s:
            ts = _tau_s(lseed, li, lf, base, cxl, cxr, mc, sdl, phi)
            _emit(out, n, t, s, phi, v, False, ts, tk, wk, sk, thk, law, fp, kappa)
            n += 1
            k += 1
            continue
        while kseg + 1 < nseg and tk[kseg + 1] <= t:
            kseg += 1
        t_end = t + dt
        if kseg + 1 < nseg and tk[kseg + 1] < t_end:
            t_end = tk[kseg + 1]
        if t_s <= t_end:
            t_end = t_s
        h = t_end - t
        s1, p1, v1 = slip_step(scheme, h, t, s, phi, v, kseg, tk, wk, sk, law, fp, inertia, kappa,
                               lseed, li, lf, base, cxl, cxr, mc, sdl)
        if not (v1 >= 0.0):
            if math.isnan(v1) or math.isnan(s1) or math.isnan(p1):
                status = 2
                if math.isnan(_tau_s(lseed, li, lf, base, cxl, cxr, mc, sdl, phi)):
                    status = 1
                break
            v_start = v
            if scheme == OVERDAMPED:
                ts0 = _tau_s(lseed, li, lf, base, cxl, cxr, mc, sdl, phi)
                v_start = (kappa * s - fp[0] - ts0) / fp[1]
            x, s1, p1, v1 = _locate_stop(scheme, h, t, s, phi, v, kseg, tk, wk, sk, law, fp,
                                         inertia, kappa, lseed, li, lf, base, cxl, cxr, mc, sdl,
                                         v_start, v1)
            if x <= 0.0:
                # no forward progress possible before the stop (a barrier right
                # ahead): the plate stays stuck for this step.
                s = s + seg_integral(tk, wk, sk, kseg, t, t_end)
                t = t_end
            else:
                t_stop = t + x
                if t_stop >= t_end:  # the stop coincides with the step end
                    t_stop = t_end
                t = t_stop
                s = s1
                phi = p1
            v = 0.0
            stuck = True
            t_ref = t
            s_ref = s
            continue
        if not (math.isfinite(s1) and math.isfinite(p1) and v1 < np.inf):
            status = 2
            break
        t = t_end
        s = s1
        phi = p1
        v = v1
    st[ST_T] = t
    st[ST_S] = s
    st[ST_PHI] = phi
    st[ST_V] = v
    st[ST_STUCK] = 1.0 if stuck else 0.0
    st[ST_TREF] = t_ref
    st[ST_SREF] = s_ref
    return status
