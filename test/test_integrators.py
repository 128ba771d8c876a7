"""Schemes: convergence order, reproducibility, chunking, drive overrides, validation."""
from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
import pytest

from shear_cell.errors import ParameterError
from shear_cell.plate import GroundTruth, Simulator, max_dt
from shear_cell.plate.convergence import observed_order, work_precision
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


def _equal(a: GroundTruth, b: GroundTruth) -> bool:
    return all(np.array_equal(getattr(a, f.name), getattr(b, f.name)) for f in fields(GroundTruth))


PAPER = Scene(integrator=IntegratorSpec("rk4", 1e-3), output=OutputSpec(rate=100.0),
              drive=DriveSpec(omega=0.05))


@pytest.mark.parametrize("scheme,order", [("euler", 1), ("rk2", 2), ("rk4", 4)])
def test_convergence_order(scheme, order):
    # smooth slip: log law above omega0, strong enough damping that v stays > 0
    sc = Scene(drive=DriveSpec(omega=1.0), spring=SpringSpec(kappa=0.36),
               plate=PlateSpec(inertia=0.01),
               friction=FrictionSpec(law="log", tau0=0.1, gamma=0.03, omega0=0.1),
               landscape=LandscapeSpec(law="none", D=0.0), output=OutputSpec(rate=50.0))
    dts = {1: [4e-3, 2e-3, 1e-3, 5e-4], 2: [8e-3, 4e-3, 2e-3, 1e-3],
           4: [1.6e-2, 8e-3, 4e-3, 2e-3]}[order]
    (wp,) = work_precision(sc, [scheme], dts, t_end=2.0)
    assert abs(observed_order(wp) - order) < 0.3
    assert np.all(np.diff(wp.errors) < 0)


@pytest.mark.parametrize("scheme", ["euler", "rk2", "rk4"])
def test_same_seed_bitwise_and_chunking(scheme):
    sc = replace(PAPER, integrator=IntegratorSpec(scheme, 1e-3))
    whole = Simulator(sc, seed=7).run(40.0)
    sim = Simulator(sc, seed=7)
    parts = [sim.run(t) for t in (0.0, 3.3337, 10.0, 10.0, 25.00001, 40.0)]
    assert _equal(whole, GroundTruth.concat(parts))
    assert _equal(whole, Simulator(sc, seed=7).run(40.0))
    other = Simulator(sc, seed=8).run(40.0)
    assert not np.array_equal(whole.tau_s, other.tau_s)
    assert whole.t[0] == 0.0 and np.array_equal(whole.t, np.arange(whole.t.size) * 0.01)
    assert np.all(whole.v >= 0.0)


def test_drive_override_reproducible_and_chunk_independent():
    a = Simulator(PAPER, seed=1)
    a.run(10.0)
    a.set_drive_speed(0.2, 12.345)
    ga = GroundTruth.concat([a.run(20.0), a.run(30.0)])
    b = Simulator(PAPER, seed=1)
    b.run(5.0)
    b.set_drive_speed(0.2, 12.345)
    gb = b.run(30.0)
    keep = gb.t > 10.0
    gb = GroundTruth(**{f.name: getattr(gb, f.name)[keep] for f in fields(GroundTruth)})
    assert _equal(ga, gb)
    m = ga.t >= 12.345
    assert np.all(ga.omega_d[m] == 0.2) and np.all(ga.omega_d[~m] == 0.05)
    # motor angle is the exact integral of the drive
    np.testing.assert_allclose(ga.theta_d, np.where(m, 0.05 * 12.345 + 0.2 * (ga.t - 12.345),
                                                    0.05 * ga.t), rtol=1e-13)
    with pytest.raises(ParameterError, match="t_from"):
        a.set_drive_speed(0.1, 1.0)


def test_no_noise_draws_nothing_and_matches_zero_d():
    sc = replace(PAPER, landscape=LandscapeSpec(law="none"))
    sim = Simulator(sc, seed=1)
    g1 = sim.run(20.0)
    assert sim._land.base.size == 0 and np.all(g1.tau_s == 0.0)
    g2 = Simulator(replace(PAPER, landscape=LandscapeSpec(law="ou", D=0.0)), seed=99).run(20.0)
    assert _equal(g1, g2)


def test_ground_truth_consistency():
    gt = Simulator(PAPER, seed=2).run(60.0)
    np.testing.assert_allclose(gt.stretch, gt.theta_d - gt.phi, atol=1e-12)
    st = gt.stuck
    assert np.all(gt.v[st] == 0.0)
    np.testing.assert_allclose(gt.tau[st], PAPER.spring.kappa * gt.stretch[st], atol=1e-15)
    # phi constant during each stick
    same = st[1:] & st[:-1]
    assert np.all(np.diff(gt.phi)[same] == 0.0)


def test_dt_validation():
    with pytest.raises(ParameterError, match="integrator.dt"):
        Simulator(replace(PAPER, integrator=IntegratorSpec("rk4", 0.0)), 0)
    bound = max_dt(PAPER, "rk4")
    with pytest.raises(ParameterError, match="integrator.dt") as err:
        Simulator(replace(PAPER, integrator=IntegratorSpec("rk4", 1.01 * bound)), 0)
    assert f"{bound:.6g}" in str(err.value)
    Simulator(replace(PAPER, integrator=IntegratorSpec("rk4", bound)), 0)
    with pytest.raises(ParameterError, match="integrator.scheme"):
        Simulator(replace(PAPER, integrator=IntegratorSpec("overdamped", 1e-3)), 0)
    od = replace(PAPER, plate=PlateSpec(inertia=0.0))
    with pytest.raises(ParameterError, match="friction.law"):
        Simulator(od, 0)  # log law at I = 0
    with pytest.raises(ParameterError, match="friction.law"):
        Simulator(replace(od, friction=FrictionSpec(law="coulomb")), 0)
    sim = Simulator(replace(od, friction=FrictionSpec(law="linear", tau0=0.1, gamma=0.5)), 0)
    assert sim.scheme == "overdamped"


@pytest.mark.parametrize("scheme", ["euler", "rk2", "rk4"])
def test_stop_located_inside_step(scheme):
    # a decelerating Coulomb slip (kappa s < tau0): the step overshoots v = 0,
    # the root finder must put the stop where |v| < 1e-13, and its time must
    # match the closed form v(t) = v0 - (tau0 - kappa s0) t / I + O(t^2) root.
    from shear_cell.plate.kernels import EULER, RK2, RK4, V_TOL, _locate_stop, slip_step
    from shear_cell.plate.landscape import make_landscape

    sid = {"euler": EULER, "rk2": RK2, "rk4": RK4}[scheme]
    law, p = 2, np.array([0.1, 0.0, 0.1, 0.0])
    ls = make_landscape(LandscapeSpec(law="none"), 0)
    tk, wk, sk = np.array([0.0]), np.array([0.0]), np.array([0.0])  # motor at rest
    inertia, kappa, s0, v0, h = 0.01, 0.36, 0.1, 0.05, 0.02
    args = (tk, wk, sk, law, p, inertia, kappa, ls.seed, ls.li, ls.lf, ls.base, ls.cxl, ls.cxr,
            ls.mc, ls.sdl)
    s1, p1, v1 = slip_step(sid, h, 0.0, s0, 0.0, v0, 0, *args)
    assert v1 < 0
    x, s_stop, p_stop, v_stop = _locate_stop(sid, h, 0.0, s0, 0.0, v0, 0, *args, v0, v1)
    assert abs(v_stop) < V_TOL == 1e-13
    # exact: I v'' = -kappa v -> v = v0 cos(w t) - (tau0 - kappa s0)/(I w) sin(w t)
    w = np.sqrt(kappa / inertia)
    t_exact = np.arctan2(v0 * inertia * w, 0.1 - kappa * s0) / w
    tol = {"euler": 2e-3, "rk2": 1e-4, "rk4": 1e-7}[scheme]
    assert abs(x - t_exact) < tol


def test_frequent_drive_commands_keep_memory_bounded():
    # a motor node commanding at 100 Hz: the drive profile must not grow
    rng = np.random.default_rng(4)
    sim = Simulator(PAPER, seed=5)
    ref = Simulator(PAPER, seed=5)
    parts, t = [], 0.0
    omegas = rng.uniform(0.0, 0.2, 3000)
    for i, w in enumerate(omegas):
        t = 0.01 * (i + 1)
        sim.set_drive_speed(float(w), t)
        parts.append(sim.run(t))
    gt = GroundTruth.concat(parts)
    assert sim.drive.tk.size < 20
    # theta_D is the exact integral of the commanded zero-order hold
    # (the scene's 0.05 rad/s holds until the first command at 0.01 s)
    expected = np.concatenate(([0.0], 0.05 * 0.01 + np.concatenate(([0.0], np.cumsum(omegas) * 0.01))))
    expected = expected[: gt.t.size]
    np.testing.assert_allclose(gt.theta_d, expected, rtol=1e-10, atol=1e-13)
    # same commands given in one go (unpruned profile) -> same samples
    for i, w in enumerate(omegas):
        ref.set_drive_speed(float(w), 0.01 * (i + 1))
    assert _equal(gt, ref.run(t))
