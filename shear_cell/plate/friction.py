"""Deterministic friction laws tau_d(v) (N m) of the plate on the beads.

A small registry of interchangeable laws behind one protocol
(:class:`FrictionLaw`). Each law is described to the compiled loop by an
integer id and a parameter array ``p = [tau0, gamma, omega0, static_excess]``
(N m, N m s/rad, rad/s, N m), evaluated by :func:`tau_d`, :func:`dtau_d` and
:func:`static_threshold`.

Laws (physics.md):

- ``log``: ``tau0 + gamma (v - 2 omega0 ln(1 + v/omega0))``, slope ``-gamma``
  at ``v = 0`` (velocity weakening), minimum at ``v = omega0``.
- ``linear``: ``tau0 + gamma v`` (monotone; the ABBM limit).
- ``coulomb``: ``tau0`` while sliding; a stuck plate detaches only above
  ``tau0 + static_excess``. ``gamma`` and ``omega0`` are ignored.

The static threshold of every law is ``tau_d(0) + static_excess``
(continuous with the dynamic law when ``static_excess = 0``).

Domain: physical velocities are ``v >= 0``. Trial stages of a Runge-Kutta
step may probe ``v < 0`` just before a stop is located; there the log law is
replaced by its C1 continuation ``tau_d(0) + tau_d'(0) v = tau0 - gamma v``,
so the logarithm is never evaluated at ``v <= -omega0`` (nor at any v < 0).
The linear and Coulomb laws are continued by their own formula.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from shear_cell.errors import ParameterError
from shear_cell.jit import kernel
from shear_cell.scenes.spec import FrictionSpec

LOG, LINEAR, COULOMB = 0, 1, 2


class FrictionLaw(Protocol):
    """What a friction law provides to the simulator (attributes read-only)."""

    @property
    def name(self) -> str:
        """Registry name (``friction.law``)."""

    @property
    def law_id(self) -> int:
        """Integer id for the compiled kernels."""

    @property
    def monotone(self) -> bool:
        """True if tau_d is non-decreasing in v (the overdamped limit is defined)."""

    def validate(self, spec: FrictionSpec) -> None:
        """Raise :class:`ParameterError` if ``spec`` is outside the law's domain."""

    def max_slope(self, spec: FrictionSpec) -> float:
        """Largest ``|d tau_d / d v|`` over v >= 0 (N m s/rad), for dt limits."""


def _check_common(spec: FrictionSpec) -> None:
    for key in ("tau0", "gamma", "static_excess"):
        val = getattr(spec, key)
        if not (isinstance(val, (int, float)) and math.isfinite(val) and val >= 0.0):
            raise ParameterError(f"friction.{key}", val, "a finite number >= 0")


@dataclass(frozen=True)
class _LogLaw:
    name: str = "log"
    law_id: int = LOG
    monotone: bool = False

    def validate(self, spec: FrictionSpec) -> None:
        _check_common(spec)
        if not (math.isfinite(spec.omega0) and spec.omega0 > 0.0):
            raise ParameterError("friction.omega0", spec.omega0, "a finite number > 0 rad/s")

    def max_slope(self, spec: FrictionSpec) -> float:
        return float(spec.gamma)


@dataclass(frozen=True)
class _LinearLaw:
    name: str = "linear"
    law_id: int = LINEAR
    monotone: bool = True

    def validate(self, spec: FrictionSpec) -> None:
        _check_common(spec)

    def max_slope(self, spec: FrictionSpec) -> float:
        return float(spec.gamma)


@dataclass(frozen=True)
class _CoulombLaw:
    name: str = "coulomb"
    law_id: int = COULOMB
    monotone: bool = False  # flat: no viscous term to define an overdamped limit

    def validate(self, spec: FrictionSpec) -> None:
        _check_common(spec)

    def max_slope(self, spec: FrictionSpec) -> float:
        return 0.0


FRICTION_LAWS: dict[str, FrictionLaw] = {
    "log": _LogLaw(),
    "linear": _LinearLaw(),
    "coulomb": _CoulombLaw(),
}


def friction_law(spec: FrictionSpec) -> FrictionLaw:
    """Look up and validate the law of ``spec``.

    Raises
    ------
    ParameterError
        Unknown ``friction.law`` or a parameter outside its range.
    """
    law = FRICTION_LAWS.get(spec.law)
    if law is None:
        raise ParameterError("friction.law", spec.law, f"one of {sorted(FRICTION_LAWS)}")
    law.validate(spec)
    return law


def friction_params(spec: FrictionSpec) -> tuple[int, np.ndarray]:
    """Law id and parameter array ``[tau0, gamma, omega0, static_excess]`` for the kernels."""
    law = friction_law(spec)
    p = np.array([spec.tau0, spec.gamma, spec.omega0, spec.static_excess], dtype=np.float64)
    return law.law_id, p


def friction_torque(spec: FrictionSpec, v: np.ndarray | float) -> np.ndarray:
    """tau_d(v) (N m) of ``spec`` at plate velocities ``v >= 0`` (rad/s).

    Raises
    ------
    ParameterError
        If any ``v`` is negative or not finite (outside the law's domain).
    """
    law_id, p = friction_params(spec)
    v = np.asarray(v, dtype=np.float64)
    if not np.all(np.isfinite(v) & (v >= 0.0)):
        raise ParameterError("v", v, "finite plate velocities >= 0 rad/s")
    out = np.empty(v.shape)
    flat_v, flat_o = v.reshape(-1), out.reshape(-1)
    for i in range(flat_v.size):
        flat_o[i] = tau_d(law_id, p, flat_v[i])
    return out


# ---------------------------------------------------------------- compiled evaluation


@kernel()
def tau_d(law: int, p: np.ndarray, v: float) -> float:
    """Dynamic friction torque (N m) at velocity v (rad/s); C1-continued for v < 0."""
    tau0 = float(p[0])
    gam = float(p[1])
    if law == LOG:
        if v >= 0.0:
            w0 = float(p[2])
            return tau0 + gam * (v - 2.0 * w0 * math.log1p(v / w0))
        return tau0 - gam * v
    if law == LINEAR:
        return tau0 + gam * v
    return tau0


@kernel()
def dtau_d(law: int, p: np.ndarray, v: float) -> float:
    """Slope d tau_d / d v (N m s/rad) at v; that of the continuation for v < 0."""
    gam = float(p[1])
    if law == LOG:
        if v >= 0.0:
            w0 = float(p[2])
            return gam * (v - w0) / (v + w0)
        return -gam
    if law == LINEAR:
        return gam
    return 0.0


@kernel()
def static_threshold(law: int, p: np.ndarray) -> float:
    """Static friction threshold tau_d(0) + static_excess (N m), without tau_s."""
    return float(tau_d(law, p, 0.0) + p[3])
