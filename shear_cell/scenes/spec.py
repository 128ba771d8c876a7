"""Scene specification: what effects a simulation asks for, in SI units.

A scene is a YAML file with the sections below; each attribute mirrors the
YAML key ``section.key`` exactly (``scene.friction.tau0`` is
``friction.tau0``). Loading and validation live in :mod:`shear_cell.scenes`
(``load_scene``); these dataclasses are plain, frozen values.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

DriveProfile = Literal["constant", "steps", "ramps"]
FrictionLawName = Literal["log", "linear", "coulomb"]
LandscapeLawName = Literal["ou", "gamma", "none"]
SchemeName = Literal["euler", "rk2", "rk4", "rk8", "overdamped"]


@dataclass(frozen=True)
class DriveSpec:
    """Motor drive omega_D(t).

    Attributes
    ----------
    profile : {'constant', 'steps', 'ramps'}
        ``constant``: omega_D = ``omega``. ``steps``: ``omega`` until
        ``times[0]``, then ``omegas[i]`` from ``times[i]`` (zero-order hold).
        ``ramps``: ``omega`` until ``times[0]``, then linear interpolation
        through the points (``times[i]``, ``omegas[i]``), constant after the
        last one.
    omega : float
        Initial (or constant) motor angular velocity (rad/s), >= 0.
    times : tuple of float
        Breakpoint times (s), strictly increasing, >= 0.
    omegas : tuple of float
        Angular velocities at the breakpoints (rad/s), >= 0.
    """

    profile: DriveProfile = "constant"
    omega: float = 0.005
    times: tuple[float, ...] = ()
    omegas: tuple[float, ...] = ()


@dataclass(frozen=True)
class SpringSpec:
    """Torsion spring. ``kappa``: stiffness (N m/rad), > 0."""

    kappa: float = 0.36


@dataclass(frozen=True)
class PlateSpec:
    """Plate. ``inertia``: moment of inertia I (kg m^2), >= 0; 0 = overdamped."""

    inertia: float = 0.01


@dataclass(frozen=True)
class FrictionSpec:
    """Deterministic friction law tau_d(v) (see ../shared/physics.md).

    Attributes
    ----------
    law : {'log', 'linear', 'coulomb'}
        ``log``: tau0 + gamma (v - 2 omega0 ln(1 + v/omega0));
        ``linear``: tau0 + gamma v; ``coulomb``: tau0 (kinetic), static
        threshold tau0 + static_excess.
    tau0 : float
        Friction torque at v = 0 (N m), >= 0.
    gamma : float
        Velocity coefficient (N m s/rad), >= 0.
    omega0 : float
        Velocity of the log law's minimum (rad/s), > 0 (log law only).
    static_excess : float
        Static threshold minus kinetic friction at v = 0 (N m), >= 0
        (coulomb law; 0 for the others, whose threshold is tau_d(0)).
    """

    law: FrictionLawName = "log"
    tau0: float = 0.1
    gamma: float = 0.01
    omega0: float = 0.1
    static_excess: float = 0.0


@dataclass(frozen=True)
class LandscapeSpec:
    """Quenched stochastic torque tau_s(phi) (see ../shared/physics.md).

    Attributes
    ----------
    law : {'ou', 'gamma', 'none'}
        ``ou``: Ornstein-Uhlenbeck in phi, variance D/a, correlation
        exp(-a |dphi|). ``gamma``: centred Gamma(shape) marginal with the
        same variance D/a and correlation. ``none``: tau_s = 0, no random
        numbers drawn.
    D : float
        Diffusion coefficient (N^2 m^2 / rad), >= 0.
    a : float
        Inverse correlation angle (1/rad), > 0; phi_c = 1/a.
    shape : float
        Gamma shape r of the marginal (gamma law), > 0.
    """

    law: LandscapeLawName = "ou"
    D: float = 0.001
    a: float = 1.0
    shape: float = 10.0


@dataclass(frozen=True)
class EncoderSpec:
    """Optical encoders of motor and plate angle.

    Attributes
    ----------
    resolution : float
        Quantization step (rad), >= 0; 0 = ideal (no quantization).
    rate : float
        Sample rate (Hz), > 0.
    jitter : float
        Standard deviation of the sample-time jitter (s), >= 0; 0 = none.
    """

    resolution: float = 3e-5
    rate: float = 1000.0
    jitter: float = 0.0


@dataclass(frozen=True)
class IntegratorSpec:
    """Time integration. ``scheme``: euler | rk2 | rk4 | rk8 | overdamped; ``dt`` (s) > 0."""

    scheme: SchemeName = "rk4"
    dt: float = 1e-4


@dataclass(frozen=True)
class OutputSpec:
    """What is recorded. ``rate``: ground-truth sample rate (Hz), > 0."""

    rate: float = 1000.0


@dataclass(frozen=True)
class Scene:
    """A fully resolved scene: the effects switched on and their parameters."""

    name: str = "custom"
    description: str = ""
    drive: DriveSpec = field(default_factory=DriveSpec)
    spring: SpringSpec = field(default_factory=SpringSpec)
    plate: PlateSpec = field(default_factory=PlateSpec)
    friction: FrictionSpec = field(default_factory=FrictionSpec)
    landscape: LandscapeSpec = field(default_factory=LandscapeSpec)
    encoder: EncoderSpec = field(default_factory=EncoderSpec)
    integrator: IntegratorSpec = field(default_factory=IntegratorSpec)
    output: OutputSpec = field(default_factory=OutputSpec)
