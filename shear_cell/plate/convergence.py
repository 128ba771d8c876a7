"""Accuracy of the slip integrators against independent references (tests and benchmarks).

:func:`reference_stick_slip` integrates a whole stick-slip run with scipy's
``solve_ivp`` (default DOP853, rtol 1e-12) and event detection: each slip
ends at the event ``v = 0`` located by the solver, each stick is the closed
form ``t_det = t_stop + ((tau_d(0) + static_excess + tau_s(phi))/kappa -
s_stop) / omega_D`` of a constant drive. It is also what a user would write
without this package, so it is timed as the alternative in the benchmarks.
:func:`simulate_stick_slip` runs the package's simulator on the same scene
and returns the same record. :func:`stick_slip_errors` compares two
records slip by slip (duration, size) and along the trajectory.

:func:`work_precision` and :func:`observed_order` measure the order of a
scheme on a smooth first slip.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.integrate import solve_ivp

from shear_cell.errors import AnalysisError, ParameterError
from shear_cell.plate.friction import friction_params, static_threshold, tau_d
from shear_cell.plate.simulator import GroundTruth, Simulator
from shear_cell.scenes.spec import IntegratorSpec, OutputSpec, Scene, SchemeName

__all__ = [
    "StickSlipRun",
    "WorkPrecision",
    "observed_order",
    "reference_slip",
    "reference_stick_slip",
    "simulate_stick_slip",
    "stick_slip_errors",
    "work_precision",
]

Landscape = Callable[[float], float]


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


@dataclass(frozen=True)
class StickSlipRun:
    """The slips of one stick-slip run, and its plate angle at the sample times (SI units).

    Attributes
    ----------
    t_detach, t_stop : ndarray
        Start and end (s) of every slip that ended before the run's end.
    phi_detach, phi_stop : ndarray
        Plate angle (rad) at those times; ``phi_stop - phi_detach`` is the slip size.
    t, phi : ndarray
        Sample times (s) and the plate angle there (rad).
    cpu : float
        Process CPU time of the integration (s).
    evaluations : int
        Right-hand-side evaluations (``solve_ivp``: its ``nfev`` summed over
        the slips); -1 where they are not counted (the package's simulator).
    """

    t_detach: np.ndarray
    t_stop: np.ndarray
    phi_detach: np.ndarray
    phi_stop: np.ndarray
    t: np.ndarray
    phi: np.ndarray
    cpu: float
    evaluations: int = -1

    @property
    def durations(self) -> np.ndarray:
        """Slip durations (s)."""
        out: np.ndarray = self.t_stop - self.t_detach
        return out

    @property
    def sizes(self) -> np.ndarray:
        """Slip sizes (rad)."""
        out: np.ndarray = self.phi_stop - self.phi_detach
        return out


def _check_reference_scene(scene: Scene) -> float:
    if scene.drive.profile != "constant" or not scene.drive.omega > 0.0:
        raise ParameterError("drive.profile", scene.drive.profile, "'constant' with drive.omega > 0")
    if not scene.plate.inertia > 0.0:
        raise ParameterError("plate.inertia", scene.plate.inertia, "> 0 for the solve_ivp reference")
    return float(scene.drive.omega)


def reference_stick_slip(scene: Scene, t_end: float, *, landscape: Landscape | None = None,
                         method: str = "DOP853", rtol: float = 1e-12, atol: float = 1e-15,
                         sample_rate: float | None = None, dense_output: bool = True) -> StickSlipRun:
    """Stick-slip run of ``scene`` by ``solve_ivp`` with event detection (closed-form sticks).

    Parameters
    ----------
    scene : Scene
        Constant drive, inertia > 0; its landscape is ignored unless
        ``landscape`` is given.
    t_end : float
        Duration (s); the plate starts stuck with a relaxed spring at t = 0.
    landscape : callable, optional
        ``tau_s(phi)`` (N m), e.g. a :class:`~shear_cell.plate.landscape.Landscape`
        called on one angle at a time; None: no stochastic torque.
    method, rtol, atol
        Passed to :func:`scipy.integrate.solve_ivp`.
    sample_rate : float, optional
        Rate (Hz) of the returned angle samples (default ``output.rate``).
    dense_output : bool
        False: the slip events only, as a user who needs no trajectory would
        run it (no dense output; the returned ``t`` and ``phi`` are empty).
        solve_ivp locates the stop event on its own step interpolant either
        way, so the slips are those of the dense run.

    Raises
    ------
    ParameterError
        If the drive is not constant or the inertia is 0.
    AnalysisError
        If the solver fails.
    """
    omega = _check_reference_scene(scene)
    law, p = friction_params(scene.friction)
    kappa, inertia = float(scene.spring.kappa), float(scene.plate.inertia)
    thr = static_threshold(law, p)
    rate = scene.output.rate if sample_rate is None else sample_rate
    period = 1.0 / rate  # sample k at k * period, as the simulator
    t_samples = np.arange(math.floor(t_end / period) + 1) * period if dense_output else np.zeros(0)
    t_samples = t_samples[t_samples <= t_end]
    phi_samples = np.zeros(t_samples.size)
    ts = (lambda _phi: 0.0) if landscape is None else landscape

    def rhs(_t: float, y: np.ndarray) -> list[float]:
        s, phi, v = y
        return [omega - v, v, (kappa * s - tau_d(law, p, v) - ts(phi)) / inertia]

    def stopped(_t: float, y: np.ndarray) -> float:
        return float(y[2])

    stopped.terminal = True  # type: ignore[attr-defined]
    stopped.direction = -1.0  # type: ignore[attr-defined]

    det_t, det_phi, stop_t, stop_phi = [], [], [], []
    nfev = 0
    cpu0 = time.process_time()
    t, s, phi = 0.0, 0.0, 0.0
    while True:
        t_det = max(t + ((thr + ts(phi)) / kappa - s) / omega, t)
        m = (t_samples >= t) & (t_samples <= min(t_det, t_end))
        phi_samples[m] = phi
        if t_det >= t_end:
            break
        s = s + omega * (t_det - t)
        sol = solve_ivp(rhs, (t_det, t_end), [s, phi, 0.0], method=method, rtol=rtol, atol=atol,
                        events=stopped, dense_output=dense_output)
        if sol.status == -1:
            raise AnalysisError(f"reference solve_ivp failed at t = {t_det} s: {sol.message}")
        nfev += int(sol.nfev)
        t_stop = float(sol.t[-1])
        m = (t_samples > t_det) & (t_samples <= t_stop)
        if dense_output and np.any(m):
            phi_samples[m] = sol.sol(t_samples[m])[1]
        if sol.status != 1:  # reached t_end while slipping
            break
        det_t.append(t_det)
        det_phi.append(phi)
        s, phi = float(sol.y_events[0][0][0]), float(sol.y_events[0][0][1])
        t = t_stop
        stop_t.append(t)
        stop_phi.append(phi)
    cpu = time.process_time() - cpu0
    return StickSlipRun(np.array(det_t), np.array(stop_t), np.array(det_phi), np.array(stop_phi),
                        t_samples, phi_samples, cpu, nfev)


def simulate_stick_slip(scene: Scene, t_end: float, *, seed: int = 0, scheme: SchemeName | None = None,
                        dt: float | None = None, sample_rate: float | None = None) -> StickSlipRun:
    """The same record as :func:`reference_stick_slip`, by the package's :class:`Simulator`.

    ``scheme``, ``dt`` and ``sample_rate`` override the scene's; the run is
    timed (process CPU time) after the kernels are compiled.
    """
    integ = IntegratorSpec(scheme=scheme or scene.integrator.scheme, dt=dt or scene.integrator.dt)
    sc = replace(scene, integrator=integ,
                 output=OutputSpec(rate=sample_rate) if sample_rate else scene.output)
    Simulator(sc, seed).run(min(t_end, 1.0))  # compile outside the timing
    sim = Simulator(sc, seed, record_transitions=True)
    cpu0 = time.process_time()
    gt = sim.run(t_end)
    cpu = time.process_time() - cpu0
    tr = sim.pop_transitions()
    det = np.flatnonzero(tr.detach)
    det = det[det + 1 < tr.t.size]  # slips that ended before t_end
    return StickSlipRun(tr.t[det], tr.t[det + 1], tr.phi[det], tr.phi[det + 1], gt.t, gt.phi, cpu)


def stick_slip_errors(run: StickSlipRun, ref: StickSlipRun, n_slips: int | None = None) -> dict[str, float]:
    """Largest differences of ``run`` from ``ref``: slip durations (s), sizes (rad), trajectory (rad).

    Slips are compared by index (the first ``n_slips``, default all that
    both have); the trajectory over the samples both have.
    """
    n = min(run.t_stop.size, ref.t_stop.size)
    if n_slips is not None:
        n = min(n, n_slips)
    if n == 0:
        raise AnalysisError("no completed slip to compare")
    m = min(run.t.size, ref.t.size)
    if m and not np.array_equal(run.t[:m], ref.t[:m]):
        raise AnalysisError("the two runs have different sample times")
    return {
        "duration_s": float(np.max(np.abs(run.durations[:n] - ref.durations[:n]))),
        "size_rad": float(np.max(np.abs(run.sizes[:n] - ref.sizes[:n]))),
        "trajectory_rad": float(np.max(np.abs(run.phi[:m] - ref.phi[:m]))),
        "slips": float(n),
    }


def reference_slip(scene: Scene, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """phi(t), v(t) of the first slip by ``solve_ivp`` (DOP853); and the detachment time.

    Requires a noiseless scene (landscape none or D = 0), inertia > 0 and a
    constant drive; the plate starts stuck with a relaxed spring and detaches
    at ``t0 = threshold / (kappa omega_D)``. Samples before ``t0`` are at rest.
    """
    if scene.landscape.law != "none" and scene.landscape.D != 0.0:
        raise ParameterError("landscape.D", scene.landscape.D, "0 (or law none) for the reference")
    omega = _check_reference_scene(scene)
    law, p = friction_params(scene.friction)
    kappa, inertia = scene.spring.kappa, scene.plate.inertia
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


def work_precision(scene: Scene, schemes: Sequence[SchemeName], dts: np.ndarray | list[float],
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
