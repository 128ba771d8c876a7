"""Simulator of the shear cell: scene in, ground-truth samples out.

:class:`Simulator` builds the stepper from only the effects a scene switches
on (a scene without noise draws no random numbers; ``plate.inertia = 0``
selects the overdamped stepper) and advances it in chunks; the ground-truth
samples at ``k / output.rate`` come back as a :class:`GroundTruth`, and on
request the exact detachment and stop times as :class:`Transitions`.

Initial state (t = 0): spring relaxed (stretch 0), plate at phi = 0, at
rest and stuck; it detaches when the stick rule says so.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, fields

import numpy as np

from shear_cell.errors import ParameterError, SimulationError
from shear_cell.motor.drive import DriveProfile, drive_from_spec
from shear_cell.plate.friction import friction_law, friction_params
from shear_cell.plate.kernels import (
    E_KIND,
    E_PHI,
    E_S,
    E_T,
    EVENTS_FULL,
    LEFT_WINDOW,
    N_EV,
    N_OUT,
    N_STATE,
    N_WORK,
    O_PHI,
    O_S,
    O_STUCK,
    O_T,
    O_TD,
    O_TH,
    O_TS,
    O_V,
    O_W,
    OK,
    RING_FULL,
    SCHEMES,
    ST_STUCK,
    ST_T,
    ST_TREF,
    DriveArrays,
    Model,
    advance,
)
from shear_cell.plate.landscape import grow_ring, make_landscape
from shear_cell.scenes.physics_checks import SceneWarning, scene_warnings
from shear_cell.scenes.schema import printable_at_most
from shear_cell.scenes.spec import Scene
from shear_cell.seeds import check_seed

__all__ = ["GroundTruth", "Simulator", "Transitions", "check_integrable", "effective_scheme", "max_dt"]

#: largest dt * max|tau_d'| / I accepted per inertial scheme (stability of the
#: damping / weakening part; euler is linearly implicit in the friction slope).
#: rk4's 2.0 is 0.72 of its real stability interval (2.79); rk8's 4.0 is 0.63
#: of its own (6.39)
SLOPE_BOUND = {"euler": 0.5, "rk2": 1.0, "rk4": 2.0, "rk8": 4.0}
#: dt <= T / PERIOD_STEPS[scheme] with T = 2 pi sqrt(I / kappa). At T/20,
#: omega dt = 0.31 is a ninth of rk4's stability interval on the imaginary
#: axis (2.83); rk8's at T/10, omega dt = 0.63, is a tenth of its own (5.96),
#: and its phase error per step there (1e-9) is 4 orders below rk4's at T/20
PERIOD_STEPS = {"euler": 20.0, "rk2": 20.0, "rk4": 20.0, "rk8": 10.0}
#: overdamped: dt <= OVERDAMPED_RELAX * gamma / kappa
OVERDAMPED_RELAX = 1.0


@dataclass(frozen=True)
class GroundTruth:
    """Ground-truth samples, 1-D arrays of equal length n (SI units).

    Attributes
    ----------
    t : time (s), exactly ``k * (1 / output.rate)``.
    theta_d : motor angle theta_D (rad).
    stretch : spring stretch theta_D - phi (rad), integrated as a state.
    phi : plate angle (rad).
    omega_d : motor angular velocity (rad/s).
    v : plate angular velocity phi' (rad/s), >= 0.
    tau_d : deterministic friction torque (N m); while stuck the static
        friction ``kappa * stretch - tau_s``.
    tau_s : stochastic torque tau_s(phi) (N m).
    stuck : True while the plate sticks.
    """

    t: np.ndarray
    theta_d: np.ndarray
    stretch: np.ndarray
    phi: np.ndarray
    omega_d: np.ndarray
    v: np.ndarray
    tau_d: np.ndarray
    tau_s: np.ndarray
    stuck: np.ndarray

    @property
    def tau(self) -> np.ndarray:
        """Reaction torque of the beads tau = tau_d + tau_s = kappa stretch - I phi'' (N m)."""
        out: np.ndarray = self.tau_d + self.tau_s
        return out

    def __len__(self) -> int:
        return int(self.t.size)

    @staticmethod
    def concat(parts: list[GroundTruth] | tuple[GroundTruth, ...]) -> GroundTruth:
        """Concatenate chunks in order."""
        if len(parts) == 0:
            return _empty_truth()
        return GroundTruth(**{f.name: np.concatenate([getattr(p, f.name) for p in parts])
                              for f in fields(GroundTruth)})


def _empty_truth() -> GroundTruth:
    z = np.zeros(0)
    return GroundTruth(z, z, z, z, z, z, z, z, np.zeros(0, dtype=bool))


@dataclass(frozen=True)
class Transitions:
    """Exact detachment and stop times of the plate, in time order (SI units).

    Attributes
    ----------
    t : ndarray
        Time of the transition (s): the closed-form detachment, or the
        located stop.
    detach : ndarray of bool
        True for a detachment (a slip starts), False for a stop.
    phi : ndarray
        Plate angle at the transition (rad).
    stretch : ndarray
        Spring stretch at the transition (rad).
    """

    t: np.ndarray
    detach: np.ndarray
    phi: np.ndarray
    stretch: np.ndarray

    def __len__(self) -> int:
        return int(self.t.size)


def max_dt(scene: Scene, scheme: str | None = None) -> float:
    """Largest accepted ``integrator.dt`` (s) for ``scene`` (and ``scheme``).

    Inertial schemes: ``dt <= T / PERIOD_STEPS[scheme]`` (T/20; rk8 T/10)
    with ``T = 2 pi sqrt(I/kappa)`` and ``dt * max|tau_d'| / I <=
    SLOPE_BOUND[scheme]``. Overdamped:
    ``dt <= gamma / kappa``.
    """
    scheme = effective_scheme(scene) if scheme is None else scheme
    kappa = scene.spring.kappa
    inertia = scene.plate.inertia
    if scheme == "overdamped":
        return OVERDAMPED_RELAX * scene.friction.gamma / kappa
    law = friction_law(scene.friction)
    bound = 2.0 * math.pi * math.sqrt(inertia / kappa) / PERIOD_STEPS[scheme]
    slope = law.max_slope(scene.friction)
    if slope > 0.0:
        bound = min(bound, SLOPE_BOUND[scheme] * inertia / slope)
    return bound


def effective_scheme(scene: Scene) -> str:
    """The stepper a scene gets: ``overdamped`` when ``plate.inertia == 0``."""
    return "overdamped" if scene.plate.inertia == 0.0 else scene.integrator.scheme


def check_integrable(scene: Scene) -> str:
    """Validate what the simulator needs; return the effective scheme name.

    Raises
    ------
    ParameterError
        Naming the key, its value and the allowed range.
    """
    kappa = scene.spring.kappa
    if not (isinstance(kappa, (int, float)) and math.isfinite(kappa) and kappa > 0.0):
        raise ParameterError("spring.kappa", kappa, "a finite number > 0 N m/rad")
    inertia = scene.plate.inertia
    if not (isinstance(inertia, (int, float)) and math.isfinite(inertia) and inertia >= 0.0):
        raise ParameterError("plate.inertia", inertia, "a finite number >= 0 kg m^2")
    law = friction_law(scene.friction)
    rate = scene.output.rate
    if not (math.isfinite(rate) and rate > 0.0):
        raise ParameterError("output.rate", rate, "a finite number > 0 Hz")
    scheme = scene.integrator.scheme
    if scheme not in SCHEMES:
        raise ParameterError("integrator.scheme", scheme, f"one of {sorted(SCHEMES)}")
    if inertia > 0.0 and scheme == "overdamped":
        raise ParameterError("integrator.scheme", scheme,
                             "euler, rk2, rk4 or rk8 when plate.inertia > 0 (overdamped needs inertia 0)")
    eff = effective_scheme(scene)
    if eff == "overdamped" and (not law.monotone or scene.friction.gamma <= 0.0):
        raise ParameterError("friction.law", scene.friction.law,
                             "'linear' with friction.gamma > 0 when plate.inertia = 0 "
                             "(the overdamped limit needs monotone friction)")
    dt = scene.integrator.dt
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
        raise ParameterError("integrator.dt", dt, "a finite number > 0 s")
    bound = max_dt(scene, eff)
    if dt > bound:
        limit = printable_at_most(bound)
        if eff == "overdamped":
            why = f"<= {limit} s (gamma/kappa for the overdamped stepper)"
        else:
            why = (f"<= {limit} s for scheme {eff} (T/{PERIOD_STEPS[eff]:g} with "
                   f"T = 2 pi sqrt(I/kappa), and dt max|tau_d'|/I <= {SLOPE_BOUND[eff]:g})")
        raise ParameterError("integrator.dt", dt, why)
    return eff


class Simulator:
    """Stick-slip simulator of one scene and seed.

    Parameters
    ----------
    scene : Scene
        Fully resolved scene (SI units).
    seed : int
        Seed of the landscape, in ``[0, 2**63 - 1]`` (unused, but recorded,
        without noise).
    record_transitions : bool
        Also record the exact detachment and stop times
        (:meth:`pop_transitions`).

    Raises
    ------
    ParameterError
        If the scene cannot be integrated (bad stepper, dt too large, ...)
        or the seed is outside the seed range.

    Warns
    -----
    SceneWarning
        When the landscape is strong enough to make the reaction torque
        negative on a noticeable part of the plate angle
        (:func:`shear_cell.scenes.physics_checks.scene_warnings`).

    Examples
    --------
    >>> from shear_cell.scenes.spec import Scene
    >>> sim = Simulator(Scene(), seed=1)
    >>> gt = sim.run(0.01)
    >>> float(gt.t[0]), len(gt)
    (0.0, 11)
    """

    def __init__(self, scene: Scene, seed: int, *, record_transitions: bool = False) -> None:
        self.scene = scene
        self.seed = check_seed(seed)
        self.scheme = check_integrable(scene)
        for text in scene_warnings(scene):
            warnings.warn(text, SceneWarning, stacklevel=2)
        self._drive: DriveProfile = drive_from_spec(scene.drive)
        law, fp = friction_params(scene.friction)
        self._model = Model(law, fp, float(scene.plate.inertia), float(scene.spring.kappa),
                            SCHEMES[self.scheme], float(scene.integrator.dt), np.zeros(N_WORK))
        self._land = make_landscape(scene.landscape, self.seed)
        self._period = 1.0 / scene.output.rate
        self._state = np.zeros(N_STATE)
        self._state[ST_STUCK] = 1.0
        self._k_next = 0
        self._t = 0.0
        self._ev = np.empty((1024 if record_transitions else 0, N_EV))
        self._ev_parts: list[np.ndarray] = []

    @property
    def t(self) -> float:
        """Time (s) up to which :meth:`run` has advanced."""
        return self._t

    @property
    def drive(self) -> DriveProfile:
        """The drive profile in force (including overrides)."""
        return self._drive

    def set_drive_speed(self, omega: float, t_from: float | None = None) -> None:
        """Hold ``omega_D = omega`` (rad/s) from ``t_from`` (s; default: now) on.

        Raises
        ------
        ParameterError
            ``omega`` negative or not finite, or ``t_from`` before :attr:`t`.
        """
        t_from = self._t if t_from is None else float(t_from)
        if not (math.isfinite(t_from) and t_from >= self._t):
            raise ParameterError("t_from", t_from, f"a time >= the current time {self._t} s")
        # the kernel never looks before its state time or the current stick's start
        st = self._state
        t_keep = min(st[ST_T], st[ST_TREF]) if st[ST_STUCK] != 0.0 else st[ST_T]
        self._drive = self._drive.prune(t_keep).override(float(omega), t_from)

    def run(self, t_end: float) -> GroundTruth:
        """Advance to ``t_end`` (s); return the samples ``k / rate`` in ``(t_prev, t_end]``.

        The first call also returns t = 0. The integrator's steps do not
        depend on the sample times (a sample inside a step is the scheme's
        own step to it, for output only), and a run ending inside a step
        keeps that step's start, so ``run(1); run(2)`` equals ``run(2)``
        bitwise, and runs at different ``output.rate`` agree bitwise at the
        sample times they share.

        Raises
        ------
        ParameterError
            ``t_end`` before the current time or not finite.
        SimulationError
            If the landscape window is left or the state stops being finite.
        """
        t_end = float(t_end)
        if not (math.isfinite(t_end) and t_end >= self._t):
            raise ParameterError("t_end", t_end, f"a finite time >= the current time {self._t} s")
        k1 = math.floor(t_end / self._period)
        while (k1 + 1) * self._period <= t_end:
            k1 += 1
        while k1 >= 0 and k1 * self._period > t_end:
            k1 -= 1
        self._t = t_end
        n = k1 - self._k_next + 1
        if n <= 0:
            return _empty_truth()
        out = np.empty((n, N_OUT))
        d = self._drive
        drv = DriveArrays(d.tk, d.wk, d.sk, d.thk)
        done = 0
        while True:
            status, n_out, n_ev = advance(self._state, self._model, drv, self._land, self._period,
                                          self._k_next + done, k1, out[done:], self._ev)
            done += n_out
            if n_ev:
                self._ev_parts.append(self._ev[:n_ev].copy())
            if status == EVENTS_FULL:
                self._ev = np.empty((2 * self._ev.shape[0], N_EV))
            elif status == RING_FULL:
                self._land = grow_ring(self._land)
            else:
                break
        if status == LEFT_WINDOW:
            raise SimulationError("the plate angle left the landscape window (moved backwards "
                                  "by more than the ring buffer)")
        if status != OK:
            raise SimulationError(f"the state stopped being finite near t = {self._state[ST_T]} s "
                                  f"(scene {self.scene.name!r}); reduce integrator.dt")
        self._k_next = k1 + 1
        return GroundTruth(t=out[:, O_T].copy(), theta_d=out[:, O_TH].copy(),
                           stretch=out[:, O_S].copy(), phi=out[:, O_PHI].copy(),
                           omega_d=out[:, O_W].copy(), v=out[:, O_V].copy(),
                           tau_d=out[:, O_TD].copy(), tau_s=out[:, O_TS].copy(),
                           stuck=out[:, O_STUCK] != 0.0)

    def pop_transitions(self) -> Transitions:
        """Detachments and stops recorded since the last call (needs ``record_transitions=True``).

        Raises
        ------
        SimulationError
            If the simulator was built without ``record_transitions``.
        """
        if self._ev.shape[0] == 0:
            raise SimulationError("transitions are not recorded: build the Simulator with "
                                  "record_transitions=True")
        ev = np.concatenate(self._ev_parts) if self._ev_parts else np.empty((0, N_EV))
        self._ev_parts = []
        return Transitions(t=ev[:, E_T].copy(), detach=ev[:, E_KIND] != 0.0, phi=ev[:, E_PHI].copy(),
                           stretch=ev[:, E_S].copy())
