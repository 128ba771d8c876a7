"""Closed-form sticks against an independent fixed-step C loop (bench/c_reference/stickslip.c).

The simulator never steps through a stick: the detachment time comes from
the closed-form integral of the drive (``reach_time``). The C loop steps the
stick on a fixed grid like any other phase and finds the detachment by
bisection on the stretch. Over one simulated day at omega_D = 1e-5 rad/s
(sticks of ~1.5 h, the stuck fraction > 99.9 %), with constant and ramped
drives, the two give the same detachment and stop times.
"""
from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest
from c_build import build_c

from shear_cell.plate import Simulator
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

DAY = 86400.0
KAPPA, INERTIA, TAU0, DTAU = 0.36, 0.01, 0.1, 0.01
DT = 1e-3


@pytest.fixture(scope="module")
def stickslip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_c(tmp_path_factory, "stickslip.c")


def _c_transitions(exe: Path, w0: float, slope: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    out = subprocess.run([str(exe), repr(DAY), repr(DT), repr(KAPPA), repr(INERTIA), repr(TAU0), repr(DTAU),
                          repr(w0), repr(slope)], check=True, capture_output=True, text=True, timeout=120).stdout
    rows = [line.split() for line in out.splitlines() if line.startswith(("detach", "stop"))]
    kind = np.array([r[0] == "detach" for r in rows])
    t = np.array([float(r[1]) for r in rows])
    phi = np.array([float(r[2]) for r in rows])
    return kind, t, phi


@pytest.mark.parametrize(("w0", "w1"), [(1e-5, 1e-5), (0.5e-5, 2e-5)])
def test_detachments_match_a_fixed_step_loop(stickslip: Path, w0: float, w1: float) -> None:
    drive = DriveSpec(omega=w0) if w0 == w1 else DriveSpec(profile="ramps", omega=w0, times=(0.0, DAY),
                                                           omegas=(w0, w1))
    scene = Scene(drive=drive, spring=SpringSpec(kappa=KAPPA), plate=PlateSpec(inertia=INERTIA),
                  friction=FrictionSpec(law="coulomb", tau0=TAU0, gamma=0.0, static_excess=DTAU),
                  landscape=LandscapeSpec(law="none", D=0.0), integrator=IntegratorSpec("rk4", DT),
                  output=OutputSpec(rate=0.01))
    sim = Simulator(scene, seed=0, record_transitions=True)
    gt = sim.run(DAY)
    tr = sim.pop_transitions()
    kind, t_c, phi_c = _c_transitions(stickslip, w0, (w1 - w0) / DAY)
    assert np.mean(gt.stuck) > 0.999
    assert tr.detach.sum() >= 10
    assert np.array_equal(tr.detach, kind)
    # detachment times: the stick is exact in both, the slips agree to RK4's accuracy at dt
    np.testing.assert_allclose(tr.t, t_c, rtol=0, atol=1e-8)  # measured: 5e-10 s
    np.testing.assert_allclose(tr.phi, phi_c, rtol=0, atol=1e-12)
    # the first detachment has the closed form (tau0 + dtau) / (kappa omega_D) for a constant drive
    if w0 == w1:
        assert tr.t[0] == pytest.approx((TAU0 + DTAU) / (KAPPA * w0), rel=1e-12)
