"""Warnings about scenes that validate but simulate something unphysical.

A scene can be valid (every parameter in range) and still ask for a regime
the model was not built for. :func:`scene_warnings` returns one sentence per
such problem, with the numbers; the :class:`~shear_cell.plate.simulator.Simulator`
issues them as :class:`SceneWarning` and the command line prints them.

Checked:

- *Landscape against friction.* The reaction torque of the beads is
  ``tau_d(v) + tau_s(phi)``; where ``tau_s < -min tau_d`` it is negative,
  the beads push the plate forward and it runs ahead of the motor (the
  static threshold ``tau_d(0) + tau_s`` is then negative too). The
  fraction of plate angle where this happens follows from the landscape's
  marginal law: Gaussian with variance ``D/a`` (ou), a centred Gamma of
  shape ``r`` with the same variance (gamma, bounded below by
  ``-sqrt(r D/a)``).
"""
from __future__ import annotations

import math

from shear_cell.scenes.spec import Scene

__all__ = ["NEGATIVE_TORQUE_FRACTION", "SceneWarning", "min_friction", "negative_torque_fraction",
           "scene_warnings"]

#: Warn when the reaction torque is negative on more than this fraction of the plate angle.
NEGATIVE_TORQUE_FRACTION = 0.01


class SceneWarning(UserWarning):
    """A valid scene that asks for an unphysical regime (the message has the numbers)."""


def min_friction(scene: Scene) -> float:
    """Smallest deterministic friction torque ``min_{v >= 0} tau_d(v)`` (N m).

    ``tau0 - (2 ln 2 - 1) gamma omega0`` for the log law (its minimum at
    ``v = omega0``), ``tau0`` for the linear and Coulomb laws.
    """
    fr = scene.friction
    if fr.law == "log":
        return float(fr.tau0 - (2.0 * math.log(2.0) - 1.0) * fr.gamma * fr.omega0)
    return float(fr.tau0)


def negative_torque_fraction(scene: Scene) -> float:
    """Fraction of plate angle on which ``min tau_d + tau_s < 0`` (stationary landscape law)."""
    ls = scene.landscape
    if ls.law == "none" or ls.D <= 0.0 or not ls.a > 0.0:
        return 0.0
    sigma = math.sqrt(ls.D / ls.a)
    floor = min_friction(scene)
    if ls.law == "ou":
        return float(0.5 * math.erfc(floor / (sigma * math.sqrt(2.0))))
    # gamma: tau_s = sigma (Y - n) / sqrt(2 n), Y ~ chi-square(n), n = 2 shape
    n = 2.0 * ls.shape
    y = n - floor * math.sqrt(2.0 * n) / sigma
    if y <= 0.0:
        return 0.0
    return _gamma_cdf_below_mean(0.5 * n, 0.5 * y)


def _gamma_cdf_below_mean(shape: float, x: float) -> float:
    """Regularized lower incomplete gamma P(shape, x) for ``0 < x < shape`` (its series converges fast there)."""
    term = 1.0 / shape
    total = term
    k = 1
    while term > 1e-17 * total and k < 10_000:
        term *= x / (shape + k)
        total += term
        k += 1
    return math.exp(shape * math.log(x) - x - math.lgamma(shape)) * total


def scene_warnings(scene: Scene) -> list[str]:
    """One sentence (with the numbers and a remedy) per unphysical regime of ``scene``."""
    out: list[str] = []
    frac = negative_torque_fraction(scene)
    if frac > NEGATIVE_TORQUE_FRACTION:
        ls = scene.landscape
        sigma = math.sqrt(ls.D / ls.a)
        out.append(
            f"landscape: its standard deviation sqrt(D/a) = {sigma:.3g} N m (landscape.D = {ls.D:g}, "
            f"landscape.a = {ls.a:g}) against the smallest friction torque {min_friction(scene):.3g} N m "
            f"(friction.tau0 = {scene.friction.tau0:g}): the reaction torque tau_d + tau_s is negative on "
            f"about {100.0 * frac:.2g} % of the plate angle, where the beads push the plate ahead of the "
            "motor; lower landscape.D, or raise landscape.a or friction.tau0")
    return out
