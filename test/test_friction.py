"""Friction laws and drive profiles: values, domain, continuation, closed-form stick times."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from shear_cell.errors import ParameterError
from shear_cell.motor.drive import drive_from_spec, integral, reach_time
from shear_cell.plate.friction import (
    COULOMB,
    LINEAR,
    LOG,
    dtau_d,
    friction_params,
    friction_torque,
    static_threshold,
    tau_d,
)
from shear_cell.scenes.spec import DriveSpec, FrictionSpec


def test_log_law_landmarks():
    tau0, gam, w0 = 0.1, 0.01, 0.1
    spec = FrictionSpec(law="log", tau0=tau0, gamma=gam, omega0=w0)
    # minimum at omega0 with depth (2 ln 2 - 1) gamma omega0; back to tau0 at 2.5129 omega0
    v = np.linspace(0.0, 1.0, 100001)
    td = friction_torque(spec, v)
    assert abs(v[np.argmin(td)] - w0) < 1e-4
    assert abs(td.min() - (tau0 - (2 * math.log(2) - 1) * gam * w0)) < 1e-12
    assert abs(friction_torque(spec, 2.51286 * w0) - tau0) < 1e-7
    with pytest.raises(ParameterError):
        friction_torque(spec, -1e-3)


def test_c1_continuation_below_zero():
    law, p = friction_params(FrictionSpec(law="log", tau0=0.1, gamma=0.01, omega0=0.1))
    eps = 1e-7
    # continuous value and slope at 0; finite even far below -omega0
    assert abs(tau_d(law, p, -eps) - tau_d(law, p, eps)) < 3e-9
    assert abs(dtau_d(law, p, -eps) - dtau_d(law, p, eps)) < 1e-7
    assert dtau_d(law, p, 0.0) == pytest.approx(-0.01)
    assert math.isfinite(tau_d(law, p, -5.0)) and tau_d(law, p, -5.0) == pytest.approx(0.1 + 0.05)


def test_linear_and_coulomb():
    law, p = friction_params(FrictionSpec(law="linear", tau0=0.2, gamma=0.5))
    assert law == LINEAR and tau_d(law, p, 2.0) == pytest.approx(1.2)
    law, p = friction_params(FrictionSpec(law="coulomb", tau0=0.2, gamma=0.5, static_excess=0.05))
    assert law == COULOMB and tau_d(law, p, 3.0) == 0.2
    assert static_threshold(law, p) == pytest.approx(0.25)
    with pytest.raises(ParameterError, match=r"friction\.law"):
        friction_params(FrictionSpec(law="viscous"))
    with pytest.raises(ParameterError, match=r"friction\.omega0"):
        friction_params(FrictionSpec(law="log", omega0=0.0))
    assert LOG == 0


def test_drive_profiles_and_closed_form_reach_time():
    spec = DriveSpec(profile="ramps", omega=0.1, times=(1.0, 3.0, 4.0), omegas=(0.2, 1.0, 0.0))
    d = drive_from_spec(spec)
    w = lambda t: float(d.omega(t))  # noqa: E731
    assert w(0.5) == 0.1 and w(2.0) == pytest.approx(0.6) and w(10.0) == 0.0
    th = quad(w, 0.0, 3.7, points=[1.0, 3.0], epsabs=1e-13)[0]
    assert d.theta(3.7) == pytest.approx(th, abs=1e-12)
    assert integral(d.tk, d.wk, d.sk, 0.3, 3.7) == pytest.approx(th - 0.03, abs=1e-12)
    for need in (0.05, 0.5, 1.2):
        t = reach_time(d.tk, d.wk, d.sk, 0.3, need)
        assert integral(d.tk, d.wk, d.sk, 0.3, t) == pytest.approx(need, rel=1e-12)
    assert reach_time(d.tk, d.wk, d.sk, 0.3, 100.0) == math.inf
    steps = drive_from_spec(DriveSpec(profile="steps", omega=0.0, times=(2.0,), omegas=(0.5,)))
    assert reach_time(steps.tk, steps.wk, steps.sk, 0.0, 1.0) == pytest.approx(4.0)
    o = steps.override(2.0, 3.0)
    assert float(o.omega(2.5)) == 0.5 and float(o.omega(3.0)) == 2.0
    assert float(o.theta(3.0)) == float(steps.theta(3.0))
    with pytest.raises(ParameterError, match=r"drive\.times"):
        drive_from_spec(DriveSpec(profile="steps", times=(2.0, 1.0), omegas=(1.0, 2.0)))
