"""Schemes: convergence order, reproducibility, chunking, drive overrides, validation."""
from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
import pytest

from shear_cell.errors import ParameterError
from shear_cell.plate import GroundTruth, Simulator, max_dt
from shear_cell.plate.convergence import observed_order, work_precision
from shear_cell.scenes.spec import (DriveSpec, FrictionSpec, IntegratorSpec, LandscapeSpec,
                                    OutputSpec, PlateSpec, Scene, SpringSpec)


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
