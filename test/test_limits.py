"""Exact limits of physics.md: harmonic oscillator, Coulomb slip, long runs, ABBM."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from shear_cell.plate import Simulator
from shear_cell.scenes.physics_checks import SceneWarning
from shear_cell.scenes.spec import (
    DriveSpec,
    FrictionSpec,
    IntegratorSpec,
    LandscapeSpec,
    OutputSpec,
    PlateSpec,
    Scene,
    SpringSpec,
)

NO_NOISE = LandscapeSpec(law="none", D=0.0)


def _scene(**kw) -> Scene:
    base = Scene()
    return replace(base, **kw)


def test_damped_oscillator_closed_form_rk4():
    # linear friction, no noise, constant drive: after the closed-form
    # detachment at t0 = tau0/(kappa omega), y = v - omega solves
    # I y'' + gamma y' + kappa y = 0 with y(0) = -omega, y'(0) = 0.
    inertia, kappa, gam, omega, tau0 = 0.01, 0.36, 0.02, 0.5, 0.1
    sc = _scene(drive=DriveSpec(omega=omega), spring=SpringSpec(kappa=kappa),
                plate=PlateSpec(inertia=inertia),
                friction=FrictionSpec(law="linear", tau0=tau0, gamma=gam),
                landscape=NO_NOISE, integrator=IntegratorSpec("rk4", 1e-3),
                output=OutputSpec(rate=100.0))
    gt = Simulator(sc, seed=0).run(6.0)
    t0 = tau0 / (kappa * omega)
    beta = gam / (2 * inertia)
    wd = math.sqrt(kappa / inertia - beta**2)
    lam = complex(-beta, wd)
    c = complex(-omega, omega * beta / wd)
    tau = gt.t - t0
    m = tau > 0
    e = np.exp(lam * tau[m])
    v_ref = omega + (c * e).real
    int_y = (c * (e - 1.0) / lam).real
    phi_ref = omega * tau[m] + int_y
    s_ref = tau0 / kappa - int_y
    assert np.all(gt.stuck[~m]) and not np.any(gt.stuck[m])
    assert np.max(np.abs(gt.v[m] - v_ref)) < 1e-8
    assert np.max(np.abs(gt.phi[m] - phi_ref)) < 1e-8
    assert np.max(np.abs(gt.stretch[m] - s_ref)) < 1e-8
    np.testing.assert_allclose(gt.stretch[~m], omega * gt.t[~m], rtol=0, atol=1e-15)


def test_undamped_oscillator_before_first_stop():
    # Coulomb law without static excess: v = omega (1 - cos w tau) exactly.
    inertia, kappa, omega, tau0 = 0.01, 0.36, 0.2, 0.1
    sc = _scene(drive=DriveSpec(omega=omega), spring=SpringSpec(kappa=kappa),
                plate=PlateSpec(inertia=inertia),
                friction=FrictionSpec(law="coulomb", tau0=tau0, gamma=0.0),
                landscape=NO_NOISE, integrator=IntegratorSpec("rk4", 5e-4),
                output=OutputSpec(rate=200.0))
    gt = Simulator(sc, seed=0).run(2.0)
    w = math.sqrt(kappa / inertia)
    tau = gt.t - tau0 / (kappa * omega)
    m = (tau > 0) & (tau < 0.95 * 2 * math.pi / w)
    assert np.max(np.abs(gt.v[m] - omega * (1 - np.cos(w * tau[m])))) < 1e-9


def _zero_crossing(t: np.ndarray, v: np.ndarray) -> float:
    """Time where the cubic through (t, v) (4 samples) reaches v = 0."""
    p = np.polynomial.Polynomial.fit(t, v, 3)
    roots = [r.real for r in p.roots() if abs(r.imag) < 1e-12]
    mid = 0.5 * (t[0] + t[-1])
    return min(roots, key=lambda r: abs(r - mid))


def test_coulomb_slip_duration():
    inertia, kappa, omega, tau0, dtau = 0.01, 0.36, 0.1, 0.1, 0.05
    sc = _scene(drive=DriveSpec(omega=omega), spring=SpringSpec(kappa=kappa),
                plate=PlateSpec(inertia=inertia),
                friction=FrictionSpec(law="coulomb", tau0=tau0, gamma=0.0, static_excess=dtau),
                landscape=NO_NOISE, integrator=IntegratorSpec("rk4", 1e-4),
                output=OutputSpec(rate=1e4))
    gt = Simulator(sc, seed=0).run(11.5)
    w = math.sqrt(kappa / inertia)
    t_ref = 2 * math.pi / w - (2 / w) * math.atan(dtau * w / (kappa * omega))
    moving = ~gt.stuck
    starts = np.flatnonzero(moving[1:] & ~moving[:-1]) + 1
    ends = np.flatnonzero(~moving[1:] & moving[:-1]) + 1
    assert starts.size >= 2 and ends.size >= 2
    durations = []
    for i0 in starts[starts < ends[-1]]:
        i1 = ends[ends > i0][0]
        # detachment: v(t) ~ (dtau / I) (t - t_det); stop: last slipping samples
        t_det = _zero_crossing(gt.t[i0:i0 + 4], gt.v[i0:i0 + 4])
        t_stop = _zero_crossing(gt.t[i1 - 4:i1], gt.v[i1 - 4:i1])
        durations.append(t_stop - t_det)
    np.testing.assert_allclose(durations, t_ref, rtol=1e-6)
    # slip size -> 2 dtau / kappa for omega -> 0: here the exact size is
    # omega t_slip - (x(t_slip) - dtau)/kappa, x = dtau cos + (kappa omega/w) sin
    x_end = dtau * math.cos(w * t_ref) + kappa * omega / w * math.sin(w * t_ref)
    size_ref = omega * t_ref - (x_end - dtau) / kappa
    stuck_phi = gt.phi[gt.stuck]
    sizes = np.diff(np.unique(stuck_phi))
    np.testing.assert_allclose(sizes, size_ref, rtol=1e-9)


def test_long_run_mean_velocity_equals_drive():
    omega = 0.05
    sc = _scene(drive=DriveSpec(omega=omega), integrator=IntegratorSpec("rk4", 1e-3),
                output=OutputSpec(rate=100.0))
    gt = Simulator(sc, seed=3).run(800.0)
    assert 0.05 < np.mean(gt.stuck) < 0.95  # genuinely stick-slip
    assert abs(np.mean(gt.v) / omega - 1.0) < 0.01


def test_log_law_slip_matches_solve_ivp():
    # one slip with the log law and D = 0 against scipy's DOP853
    inertia, kappa, gam, w0, tau0, omega = 0.01, 0.36, 0.01, 0.1, 0.1, 0.005
    fr = FrictionSpec(law="log", tau0=tau0, gamma=gam, omega0=w0)
    sc = _scene(drive=DriveSpec(omega=omega), spring=SpringSpec(kappa=kappa),
                plate=PlateSpec(inertia=inertia), friction=fr, landscape=NO_NOISE,
                integrator=IntegratorSpec("rk4", 1e-4), output=OutputSpec(rate=1000.0))
    t0 = tau0 / (kappa * omega)
    gt = Simulator(sc, seed=0).run(t0 + 0.4)

    def rhs(t, y):
        s, _phi, v = y
        td = tau0 + gam * (v - 2 * w0 * math.log1p(v / w0)) if v >= 0 else tau0 - gam * v
        return [omega - v, v, (kappa * s - td) / inertia]

    m = gt.t > t0
    sol = solve_ivp(rhs, (t0, gt.t[-1]), [tau0 / kappa, 0.0, 0.0], method="DOP853",
                    t_eval=gt.t[m], rtol=1e-12, atol=1e-14)
    assert not np.any(gt.stuck[m])
    np.testing.assert_allclose(gt.v[m], sol.y[2], rtol=0, atol=1e-8)
    np.testing.assert_allclose(gt.phi[m], sol.y[1], rtol=0, atol=1e-9)


def _half_moment_shape(v: np.ndarray) -> float:
    """Gamma shape c from E[sqrt v]^2 / E[v] = Gamma(c + 1/2)^2 / (Gamma(c)^2 c).

    Robust to exact zeros (unlike the likelihood) and less tail-sensitive
    than mean^2/variance.
    """
    from scipy import optimize, special

    r = np.mean(np.sqrt(v)) ** 2 / np.mean(v)

    def f(c: float) -> float:
        return 2 * special.gammaln(c + 0.5) - 2 * special.gammaln(c) - math.log(c) - math.log(r)

    return optimize.brentq(f, 1e-3, 1e3)


@pytest.mark.parametrize("c", [0.5, 2.0])
def test_abbm_velocity_is_gamma(c):
    # I = 0, linear friction, a << kappa^2/D: velocity sampled in time is
    # Gamma(shape c = gamma kappa omega / D, scale D / (gamma kappa)).
    gam, kappa, D = 1.0, 1.0, 1.0
    omega = c * D / (gam * kappa)
    sc = Scene(drive=DriveSpec(omega=omega), spring=SpringSpec(kappa=kappa),
               plate=PlateSpec(inertia=0.0),
               friction=FrictionSpec(law="linear", tau0=0.0, gamma=gam),
               landscape=LandscapeSpec(law="ou", D=D, a=1e-4),
               integrator=IntegratorSpec("overdamped", 0.005 * gam / kappa),
               output=OutputSpec(rate=2.0))
    # tau0 = 0 (ABBM's offset is irrelevant): the landscape (sd 100 N m) makes the
    # reaction torque negative half the time, which the simulator must say
    with pytest.warns(SceneWarning, match=r"negative on about 50 %"):
        sim = Simulator(sc, seed=0)
    gt = sim.run(6000.0)
    v = gt.v[gt.t > 200.0]
    assert np.all(v >= 0.0)
    shape = _half_moment_shape(v)
    assert abs(shape / c - 1.0) < 0.05
    scale = np.mean(v) / shape
    assert abs(scale / (D / (gam * kappa)) - 1.0) < 0.1
