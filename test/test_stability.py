"""Hard cases stay stable: finite values, v >= 0, no warnings; or dt refused.

Run under ``-W error`` semantics (the module turns every warning into an
error): the only warning allowed is the SceneWarning of a landscape that
makes the reaction torque negative, and it must come exactly for the cases
where the landscape's marginal law says so. Grid corners of physics.md:
kappa 0.12..0.99, omega_D 1e-5..60, I 1e-4..1, gamma^2/(I kappa) up to 1e4,
large D, a -> 0, dt up to T/4.
"""
from __future__ import annotations

import contextlib
import math

import numpy as np
import pytest
from scipy import stats

from shear_cell.errors import ParameterError
from shear_cell.plate import Simulator, max_dt
from shear_cell.plate.friction import friction_torque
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

pytestmark = pytest.mark.filterwarnings("error")

# (kappa, omega_D, I, friction, landscape)
CASES = [
    (0.12, 1e-5, 0.01, FrictionSpec("log", 0.1, 0.01, 0.1), LandscapeSpec("ou", 1e-3, 1.0)),
    (0.99, 60.0, 1e-4, FrictionSpec("linear", 0.1, 100 * math.sqrt(0.99e-4)),
     LandscapeSpec("ou", 0.1, 1e-3)),
    (0.36, 1.0, 1.0, FrictionSpec("log", 0.2, 0.5, 0.1), LandscapeSpec("ou", 1.0, 1e-6)),
    (0.99, 0.005, 1e-4, FrictionSpec("log", 0.1, 100 * math.sqrt(0.99e-4), 0.1),
     LandscapeSpec("ou", 1e-3, 1.0)),
    (0.12, 60.0, 1.0, FrictionSpec("coulomb", 0.1, 0.0, 0.1, 0.05), LandscapeSpec("gamma", 1e-2, 10.0, 2.5)),
    (0.5, 0.01, 1e-3, FrictionSpec("log", 0.1, 0.01, 0.01), LandscapeSpec("ou", 1e-2, 0.01)),
    (0.36, 0.005, 0.01, FrictionSpec("log", 0.1, 0.01, 0.1), LandscapeSpec("gamma", 1e-3, 1.0, 10.0)),
]


def _scene(kappa, omega, inertia, fr, ls, scheme, dt):
    period = 2 * math.pi * math.sqrt(inertia / kappa)
    t_load = (fr.tau0 + fr.static_excess) / (kappa * omega)
    duration = min(t_load + 6 * period, 2e5)
    rate = 1500.0 / duration
    sc = Scene(drive=DriveSpec(omega=omega), spring=SpringSpec(kappa=kappa),
               plate=PlateSpec(inertia=inertia), friction=fr, landscape=ls,
               integrator=IntegratorSpec(scheme, dt), output=OutputSpec(rate=rate))
    return sc, duration


def _negative_torque_expected(fr: FrictionSpec, ls: LandscapeSpec) -> bool:
    """More than 1 % of the plate angle with min tau_d + tau_s < 0, from the marginal law."""
    if ls.law == "none" or ls.D == 0:
        return False
    floor = float(np.min(friction_torque(fr, np.linspace(0.0, 10.0, 200001))))
    sd = math.sqrt(ls.D / ls.a)
    if ls.law == "ou":
        p = stats.norm.cdf(-floor / sd)
    else:  # tau_s = theta (G - r), G ~ Gamma(r), theta = sd / sqrt(r)
        p = stats.gamma(ls.shape).cdf(ls.shape - floor * math.sqrt(ls.shape) / sd)
    return bool(p > 0.01)


@pytest.mark.parametrize("case", range(len(CASES)))
@pytest.mark.parametrize("scheme", ["euler", "rk2", "rk4", "rk8"])
def test_hard_cases(case, scheme):
    kappa, omega, inertia, fr, ls = CASES[case]
    period = 2 * math.pi * math.sqrt(inertia / kappa)
    probe, _ = _scene(kappa, omega, inertia, fr, ls, scheme, 1e-9)
    bound = max_dt(probe, scheme)
    for dt in (period / 4, period / 20, bound):
        sc, duration = _scene(kappa, omega, inertia, fr, ls, scheme, dt)
        if dt > bound:
            with pytest.raises(ParameterError, match=r"integrator\.dt"):
                Simulator(sc, seed=1)
            continue
        warns = pytest.warns(SceneWarning, match=r"negative on about") if _negative_torque_expected(fr, ls) \
            else contextlib.nullcontext()
        with warns:
            sim = Simulator(sc, seed=1)
        gt = sim.run(duration)
        for name in ("t", "theta_d", "stretch", "phi", "omega_d", "v", "tau_d", "tau_s"):
            assert np.all(np.isfinite(getattr(gt, name))), name
        assert np.all(gt.v >= 0.0)
        assert np.all(np.diff(gt.phi) >= -1e-12 * (1 + np.abs(gt.phi[1:])))
        # converges: without the landscape (not chaotic), halving dt changes
        # the end angle by little compared with the angle travelled
        det, _ = _scene(kappa, omega, inertia, fr, LandscapeSpec("none", 0.0), scheme, dt)
        half, _ = _scene(kappa, omega, inertia, fr, LandscapeSpec("none", 0.0), scheme, dt / 2)
        g1 = Simulator(det, seed=1).run(duration)
        g2 = Simulator(half, seed=1).run(duration)
        travel = g2.phi[-1] - g2.phi[0]
        assert abs(g2.phi[-1] - g1.phi[-1]) <= 0.05 * travel + 1e-9


def test_step_bounds_lie_inside_each_schemes_stability_region():
    # the stability function R(z) = 1 + z b^T (I - z A)^-1 1 of each explicit tableau (rk4 written out here,
    # rk8 the kernels' DOP853 tableau): |R| <= 1 at the largest omega dt (imaginary axis, T/PERIOD_STEPS) and at
    # the largest damping step (negative real axis, SLOPE_BOUND) the simulator accepts, with a margin
    from shear_cell.plate.kernels import A8, B8, N8
    from shear_cell.plate.simulator import PERIOD_STEPS, SLOPE_BOUND

    tableaux = {"rk4": (np.array([[0, 0, 0, 0], [0.5, 0, 0, 0], [0, 0.5, 0, 0], [0, 0, 1.0, 0]]),
                        np.array([1.0, 2.0, 2.0, 1.0]) / 6),
                "rk8": (A8[:N8, :N8], B8)}
    for scheme, (a, b) in tableaux.items():
        def amp(z, a=a, b=b):
            return abs(1 + z * b @ np.linalg.solve(np.eye(b.size) - z * a, np.ones(b.size)))
        w_dt = 2 * math.pi / PERIOD_STEPS[scheme]
        for y in np.linspace(0.0, 3.0 * w_dt, 61):  # 3x the accepted omega dt stays stable
            assert amp(1j * y) <= 1.0 + 1e-12, (scheme, y)
        for x in np.linspace(0.0, 1.3 * SLOPE_BOUND[scheme], 53):  # and 1.3x the accepted damping step
            assert amp(-x) <= 1.0 + 1e-12, (scheme, x)
        assert amp(-1.0) < 1.0 and amp(0.1j) <= 1.0
    assert amp(-1.75 * SLOPE_BOUND["rk8"]) > 1.0  # rk8 past its interval (6.39): the bound is not vacuous
