"""Work-precision measurement of the slip integrators (used by tests and benchmarks).

:func:`work_precision` runs a noiseless scene with several schemes and
steps, and compares each run with an independent reference: scipy's
``solve_ivp`` (DOP853, rtol 1e-12) on the same equations of motion, started
at the closed-form detachment of the initial stick. :func:`observed_order`
fits the slope of log(error) against log(dt).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np
from scipy.integrate import solve_ivp

from shear_cell.errors import AnalysisError, ParameterError
from shear_cell.plate.friction import friction_params, static_threshold, tau_d
from shear_cell.plate.simulator import GroundTruth, Simulator
from shear_cell.scenes.spec import IntegratorSpec, Scene


@dataclass(frozen=True)
class WorkPrecision:
    """Errors and costs of one scheme over a list of steps.

    Attributes
    ----------
    scheme : str
    dts : ndarray
        Time steps (s).
    errors : ndarray
        Max over the samples of |phi - phi_ref| (rad).
    v_errors : ndarray
        Max over the samples of |v - v_ref| (rad/s).
    wall : ndarray
        Wall-clock time of each run (s), compilation excluded.
    """

    scheme: str
    dts: np.ndarray
    errors: np.ndarray
    v_errors: np.ndarray
    wall: np.ndarray


def reference_slip(scene: Scene, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """phi(t), v(t) of the first slip by ``solve_ivp`` (DOP853); and the detachment time.

    Requires a noiseless scene (landscape none or D = 0), inertia > 0 and a
    constant drive; the plate starts stuck with a relaxed spring and detaches
    at ``t0 = threshold / (kappa omega_D)``. Samples before ``t0`` are at rest.
    """
    if scene.landscape.law != "none" and scene.landscape.D != 0.0:
        raise ParameterError("landscape.D", scene.landscape.D, "0 (or law none) for the reference")
    if scene.drive.profile != "constant" or scene.drive.omega <= 0.0:
        raise ParameterError("drive.profile", scene.drive.profile, "'constant' with omega > 0")
    if scene.plate.inertia <= 0.0:
        raise ParameterError("plate.inertia", scene.plate.inertia, "> 0 for the reference")
    law, p = friction_params(scene.friction)
    kappa, inertia, omega = scene.spring.kappa, scene.plate.inertia, scene.drive.omega
    thr = static_threshold(law, p)
    t0 = thr / (kappa * omega)

    def rhs(_t: float, y: np.ndarray) -> list[float]:
        s, _phi, v = y
        return [omega - v, v, (kappa * s - tau_d(law, p, v)) / inertia]

    m = t > t0
    phi = np.zeros(t.size)
    v = np.zeros(t.size)
    if np.any(m):
        sol = solve_ivp(rhs, (t0, float(t[m][-1])), [thr / kappa, 0.0, 0.0], method="DOP853",
                        t_eval=t[m], rtol=1e-12, atol=1e-15)
        if not sol.success:  # pragma: no cover - solver failure
            raise AnalysisError(f"reference solve_ivp failed: {sol.message}")
        phi[m] = sol.y[1]
        v[m] = sol.y[2]
    return phi, v, t0


def work_precision(scene: Scene, schemes: tuple[str, ...] | list[str], dts: np.ndarray | list[float],
                   *, t_end: float) -> list[WorkPrecision]:
    """Error and wall time of each scheme at each dt on the scene's first slip.

    Parameters
    ----------
    scene : Scene
        Noiseless scene with constant drive and a smooth first slip (no stop
        before ``t_end``).
    schemes : sequence of str
        Scheme names (``euler``, ``rk2``, ``rk4``).
    dts : sequence of float
        Time steps (s).
    t_end : float
        Duration of each run (s).

    Raises
    ------
    AnalysisError
        If the plate stops again before ``t_end`` (the slip is not smooth).
    """
    dts = np.asarray(dts, dtype=np.float64)
    results = []
    ref: tuple[np.ndarray, np.ndarray, float] | None = None
    for scheme in schemes:
        errs, verrs, walls = [], [], []
        for dt in dts:
            sc = replace(scene, integrator=IntegratorSpec(scheme=scheme, dt=float(dt)))
            Simulator(sc, seed=0).run(min(t_end, 1e-3))  # compile outside the timing
            sim = Simulator(sc, seed=0)
            t1 = time.perf_counter()
            gt: GroundTruth = sim.run(t_end)
            walls.append(time.perf_counter() - t1)
            if ref is None:
                ref = reference_slip(scene, gt.t)
            phi_ref, v_ref, t0 = ref
            if np.any(gt.stuck[gt.t > t0]):
                raise AnalysisError("the plate stopped during the measured slip; shorten t_end")
            errs.append(float(np.max(np.abs(gt.phi - phi_ref))))
            verrs.append(float(np.max(np.abs(gt.v - v_ref))))
        results.append(WorkPrecision(scheme, dts.copy(), np.array(errs), np.array(verrs),
                                     np.array(walls)))
    return results


def observed_order(wp: WorkPrecision) -> float:
    """Least-squares slope of log(error) vs log(dt)."""
    ok = wp.errors > 0
    if np.count_nonzero(ok) < 2:
        raise AnalysisError("fewer than two non-zero errors")
    if not np.all(np.isfinite(wp.errors[ok])):
        return math.nan
    return float(np.polyfit(np.log(wp.dts[ok]), np.log(wp.errors[ok]), 1)[0])
