"""Schemes: convergence order, reproducibility, chunking, drive overrides, validation."""
from __future__ import annotations

import re
from dataclasses import fields, replace

import numpy as np
import pytest

from shear_cell.errors import ParameterError, SimulationError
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


@pytest.mark.parametrize(("scheme", "order"), [("euler", 1), ("rk2", 2), ("rk4", 4)])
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


def test_rk8_order_on_slip_durations():
    # order 8 of rk8 on the deterministic scene's periodic stick-slip, against
    # solve_ivp DOP853 with the stop event at rtol 1e-12 (an adaptive, independent
    # integration), at T/10 (rk8's largest step) .. T/14, above the rounding floor
    from shear_cell.plate.convergence import reference_stick_slip, simulate_stick_slip, stick_slip_errors
    from shear_cell.scenes import load_scene

    sc = load_scene("deterministic", ["output.rate=10"])
    period = 2 * np.pi * np.sqrt(sc.plate.inertia / sc.spring.kappa)
    assert max_dt(sc, "rk8") == pytest.approx(period / 10) and max_dt(sc, "rk4") == pytest.approx(period / 20)
    ref = reference_stick_slip(sc, 120.0)  # first detachment at ~56 s, then a slip every ~1.3 s
    dts = period / np.array([10.0, 12.0, 14.0])
    errs = [stick_slip_errors(simulate_stick_slip(sc, 120.0, scheme="rk8", dt=dt), ref) for dt in dts]
    e = np.array([x["duration_s"] for x in errs])
    assert np.all(np.diff(e) < 0), e
    order = np.polyfit(np.log(dts), np.log(e), 1)[0]
    assert abs(order - 8.0) < 0.7, (order, e)
    assert e[0] < 1e-7  # rk4 at its own largest step, T/20: ~1e-4 s
    # the slip sizes' error changes sign along the ladder (no clean order): bounded
    assert max(x["size_rad"] for x in errs) < 1e-9  # rk4 at T/20: ~1e-7 rad
    # the samples (rk8: the step's order-7 dense output) against solve_ivp's dense output
    assert max(x["trajectory_rad"] for x in errs) < 1e-8  # rk4 at T/20: ~3e-5 rad


@pytest.mark.parametrize("scheme", ["euler", "rk2", "rk4", "rk8"])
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
    with pytest.raises(ParameterError, match=r"t_from"):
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
    with pytest.raises(ParameterError, match=r"integrator\.dt"):
        Simulator(replace(PAPER, integrator=IntegratorSpec("rk4", 0.0)), 0)
    bound = max_dt(PAPER, "rk4")
    with pytest.raises(ParameterError, match=r"integrator\.dt") as err:
        Simulator(replace(PAPER, integrator=IntegratorSpec("rk4", 1.01 * bound)), 0)
    # the printed limit is itself accepted, and close to the exact bound
    printed = float(re.search(r"<= ([0-9.e+-]+) s", str(err.value)).group(1))
    assert printed <= bound and printed == pytest.approx(bound, rel=1e-5)
    Simulator(replace(PAPER, integrator=IntegratorSpec("rk4", printed)), 0)
    Simulator(replace(PAPER, integrator=IntegratorSpec("rk4", bound)), 0)
    with pytest.raises(ParameterError, match=r"integrator\.scheme"):
        Simulator(replace(PAPER, integrator=IntegratorSpec("overdamped", 1e-3)), 0)
    od = replace(PAPER, plate=PlateSpec(inertia=0.0))
    with pytest.raises(ParameterError, match=r"friction\.law"):
        Simulator(od, 0)  # log law at I = 0
    with pytest.raises(ParameterError, match=r"friction\.law"):
        Simulator(replace(od, friction=FrictionSpec(law="coulomb")), 0)
    sim = Simulator(replace(od, friction=FrictionSpec(law="linear", tau0=0.1, gamma=0.5)), 0)
    assert sim.scheme == "overdamped"


@pytest.mark.parametrize("scheme", ["euler", "rk2", "rk4", "rk8"])
def test_stop_located_inside_step(scheme):
    # a decelerating Coulomb slip (kappa s < tau0): the step overshoots v = 0,
    # the root finder must put the stop where |v| < 1e-13, and its time must
    # match the closed form v(t) = v0 - (tau0 - kappa s0) t / I + O(t^2) root.
    from shear_cell.plate.kernels import N_WORK, SCHEMES, V_TOL, DriveArrays, Model, _locate_stop, slip_step
    from shear_cell.plate.landscape import make_landscape

    inertia, kappa, s0, v0, h = 0.01, 0.36, 0.1, 0.05, 0.02
    model = Model(2, np.array([0.1, 0.0, 0.1, 0.0]), inertia, kappa, SCHEMES[scheme], h,
                  np.zeros(N_WORK))  # Coulomb law
    land = make_landscape(LandscapeSpec(law="none"), 0)
    drv = DriveArrays(np.array([0.0]), np.array([0.0]), np.array([0.0]), np.array([0.0]))  # motor at rest
    ts0, slot = 0.0, 0  # tau_s at the step's start (no landscape), descent path of the stages
    _, _, v1 = slip_step(model, drv, land, h, 0.0, s0, 0.0, v0, 0, ts0, slot)
    assert v1 < 0
    x, _, _, v_stop = _locate_stop(model, drv, land, h, 0.0, s0, 0.0, v0, 0, v1, ts0)
    assert abs(v_stop) < V_TOL == 1e-13
    # exact: I v'' = -kappa v -> v = v0 cos(w t) - (tau0 - kappa s0)/(I w) sin(w t)
    w = np.sqrt(kappa / inertia)
    t_exact = np.arctan2(v0 * inertia * w, 0.1 - kappa * s0) / w
    tol = {"euler": 2e-3, "rk2": 1e-4, "rk4": 1e-7, "rk8": 1e-12}[scheme]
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


@pytest.mark.parametrize("scheme", ["euler", "rk4", "rk8"])
def test_output_rate_does_not_change_the_trajectory(scheme):
    # the step sequence does not depend on the sample times: runs at different
    # output rates agree bitwise at the times they share (stochastic scene,
    # where any change of steps would show: the rough landscape amplifies it)
    sc = replace(PAPER, integrator=IntegratorSpec(scheme, 1e-3))
    fine = Simulator(replace(sc, output=OutputSpec(rate=100.0)), seed=4).run(60.0)
    coarse_sim = Simulator(replace(sc, output=OutputSpec(rate=4.0)), seed=4)
    coarse = GroundTruth.concat([coarse_sim.run(t) for t in (7.3, 30.0, 60.0)])
    assert not np.all(fine.stuck) and not np.all(~fine.stuck)
    idx = np.round(coarse.t * 100.0).astype(int)
    assert np.array_equal(fine.t[idx], coarse.t)
    for f in fields(GroundTruth):
        assert np.array_equal(getattr(fine, f.name)[idx], getattr(coarse, f.name)), f.name
    # the transitions (exact detachment and stop times) are the same too
    a = Simulator(replace(sc, output=OutputSpec(rate=100.0)), seed=4, record_transitions=True)
    b = Simulator(replace(sc, output=OutputSpec(rate=3.0)), seed=4, record_transitions=True)
    a.run(60.0)
    b.run(20.0)
    b.run(60.0)
    ta, tb = a.pop_transitions(), b.pop_transitions()
    assert len(ta) > 10 and np.array_equal(ta.t, tb.t) and np.array_equal(ta.phi, tb.phi)
    assert np.array_equal(ta.detach[::2], np.ones(len(ta.t[::2]), bool))  # detach, stop, detach, ...
    assert not np.any(ta.detach[1::2]) and np.all(np.diff(ta.t) >= 0)


def test_transitions_match_the_samples():
    sim = Simulator(replace(PAPER, output=OutputSpec(rate=1000.0)), seed=2, record_transitions=True)
    gt = sim.run(30.0)
    tr = sim.pop_transitions()
    assert len(sim.pop_transitions()) == 0  # popped
    # every sample is stuck exactly when it lies between a stop and the next detachment
    t_det, t_stop = tr.t[tr.detach], tr.t[~tr.detach]
    inside = np.zeros(gt.t.size, bool)
    for a, b in zip(t_det, np.append(t_stop, np.inf)[: t_det.size], strict=True):
        inside |= (gt.t > a) & (gt.t < b)
    edge = np.isin(gt.t, tr.t)
    assert np.array_equal(~gt.stuck[~edge], inside[~edge])
    # stretch at the detachment: the static threshold tau0 + tau_s(phi) over kappa
    from shear_cell.plate.landscape import Landscape

    ts = Landscape(PAPER.landscape, 2)(tr.phi[tr.detach])
    np.testing.assert_allclose(PAPER.spring.kappa * tr.stretch[tr.detach], PAPER.friction.tau0 + ts,
                               rtol=0, atol=1e-14)
    with pytest.raises(SimulationError, match=r"record_transitions"):
        Simulator(PAPER, seed=2).pop_transitions()


def test_event_buffer_and_landscape_ring_grow():
    # a sliding scene with steps far longer than the landscape's ring buffer,
    # and more transitions than the first event buffer holds
    from shear_cell.plate.landscape import RING, Landscape

    sc = Scene(drive=DriveSpec(omega=60.0), spring=SpringSpec(kappa=0.12), plate=PlateSpec(inertia=1.0),
               friction=FrictionSpec("coulomb", 0.1, 0.0, 0.1, 0.05),
               landscape=LandscapeSpec("ou", 1e-2, 10.0), integrator=IntegratorSpec("rk4", 0.9),
               output=OutputSpec(rate=10.0))
    sim = Simulator(sc, seed=1, record_transitions=True)
    gt = sim.run(300.0)
    assert sim._land.base.shape[1] > RING  # grown: one step covers more than RING base cells
    np.testing.assert_array_equal(gt.tau_s, Landscape(sc.landscape, 1)(gt.phi))
    stop_go = Simulator(replace(PAPER, drive=DriveSpec(omega=0.5), output=OutputSpec(rate=10.0)), seed=3,
                        record_transitions=True)
    stop_go.run(1500.0)
    assert len(stop_go.pop_transitions()) > 1024


@pytest.mark.parametrize("overrides", [["integrator.scheme=euler", "integrator.dt=8e-4"], []])
def test_transitions_alternate_on_rough_landscapes(overrides):
    # detach, stop, detach, ...: also where a barrier holds the plate right after a detachment
    # (euler on the paper scene) and in the overdamped ABBM regime, which stops at many steps
    from shear_cell.scenes import load_scene

    scene = load_scene("abbm") if not overrides else load_scene("paper", ["drive.omega=0.05", *overrides])
    sim = Simulator(scene, seed=3, record_transitions=True)
    gt = sim.run(300.0 if overrides else 600.0)  # abbm: first detachment at tau0 / (kappa omega_D) = 333 s
    tr = sim.pop_transitions()
    assert len(tr) > 20
    assert np.all(tr.detach[0::2]) and not np.any(tr.detach[1::2]) and np.all(np.diff(tr.t) >= 0)
    assert np.all(np.diff(tr.phi) >= 0) and np.all(tr.phi[1::2] - tr.phi[0::2][: tr.phi[1::2].size] >= 0)
    assert np.all(gt.v >= 0)
