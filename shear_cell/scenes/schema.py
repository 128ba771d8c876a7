"""Validation of scene parameters: types, ranges and cross-field rules.

Everything here runs before any simulation work. Each rejection is a
:class:`~shear_cell.errors.ParameterError` naming the dotted key
(``section.key``), the rejected value and the allowed range; an unknown key
suggests the closest valid one (:mod:`difflib`).

The sections and keys are those of the dataclasses in
:mod:`shear_cell.scenes.spec` (read with :func:`dataclasses.fields`, so a
field added there is accepted here automatically, with a type check); the
numeric ranges are the table :data:`RANGES`.
"""
from __future__ import annotations

import dataclasses
import difflib
import importlib
import math
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from decimal import ROUND_FLOOR, Decimal
from typing import Any

import shear_cell.scenes.spec as _spec
from shear_cell.errors import ParameterError
from shear_cell.scenes.drive_rules import check_drive
from shear_cell.scenes.spec import Scene

#: Section name -> dataclass of that section (attribute names of Scene).
SECTIONS: dict[str, type] = {
    f.name: f.default_factory  # type: ignore[misc]
    for f in dataclasses.fields(Scene)
    if f.default_factory is not dataclasses.MISSING
}
#: Top-level scalar keys of a scene file besides the sections.
TOP_LEVEL_KEYS: tuple[str, ...] = ("name", "description")


@dataclass(frozen=True)
class Range:
    """Allowed numeric interval ``lo <(=) x <(=) hi`` (None = unbounded)."""

    lo: float | None = None
    lo_open: bool = False
    hi: float | None = None
    hi_open: bool = False

    def contains(self, x: float) -> bool:
        """Return True if ``x`` is finite and inside the interval."""
        if not math.isfinite(x):
            return False
        if self.lo is not None and (x <= self.lo if self.lo_open else x < self.lo):
            return False
        return not (self.hi is not None and (x >= self.hi if self.hi_open else x > self.hi))

    def describe(self, unit: str) -> str:
        """Human-readable form, e.g. ``a finite number > 0 (N m/rad)``."""
        parts = []
        if self.lo is not None:
            parts.append(f"{'>' if self.lo_open else '>='} {self.lo:g}")
        if self.hi is not None:
            parts.append(f"{'<' if self.hi_open else '<='} {self.hi:g}")
        text = "a finite number" + (" " + " and ".join(parts) if parts else "")
        return f"{text} ({unit})" if unit else text


def _ge0() -> Range:
    return Range(lo=0.0)


def _gt0() -> Range:
    return Range(lo=0.0, lo_open=True)


#: Largest sample rate (Hz) of the ground truth and the encoders: 1e-5 s between
#: samples (the apparatus' encoders resolve 2e-5 s); also bounds a chunk's memory.
MAX_RATE = 1e5


def _rate() -> Range:
    return Range(lo=0.0, lo_open=True, hi=MAX_RATE)


#: Dotted key -> (allowed range, SI unit). Applies to scalars and to every
#: element of a tuple-valued key.
RANGES: dict[str, tuple[Range, str]] = {
    "drive.omega": (_ge0(), "rad/s"),
    "drive.times": (_ge0(), "s"),
    "drive.omegas": (_ge0(), "rad/s"),
    "spring.kappa": (_gt0(), "N m/rad"),
    "plate.inertia": (_ge0(), "kg m^2"),
    "friction.tau0": (_ge0(), "N m"),
    "friction.gamma": (_ge0(), "N m s/rad"),
    "friction.omega0": (_ge0(), "rad/s"),  # > 0 for the log law: see _cross_checks
    "friction.static_excess": (_ge0(), "N m"),
    "landscape.D": (_ge0(), "N^2 m^2/rad"),
    "landscape.a": (_gt0(), "1/rad"),
    "landscape.shape": (_gt0(), "dimensionless"),
    "encoder.resolution": (_ge0(), "rad"),
    "encoder.rate": (_rate(), "Hz"),
    "encoder.jitter": (_ge0(), "s"),
    "integrator.dt": (_gt0(), "s"),
    "output.rate": (_rate(), "Hz"),
}

#: Largest dt as a fraction of the oscillator period T = 2 pi sqrt(I/kappa),
#: used only when the model package offers no check of its own.
DT_MAX_PERIOD_FRACTION = 0.25


def printable_at_most(x: float, digits: int = 6) -> str:
    """``x`` written with ``digits`` significant digits, rounded down: the printed value never exceeds ``x``.

    Used for upper limits in messages, so that a user who copies the printed
    limit gets a value that is accepted.
    """
    if not (math.isfinite(x) and x > 0.0):
        return repr(x)
    exp = math.floor(math.log10(x)) - digits + 1
    q = Decimal(x).quantize(Decimal(1).scaleb(exp), rounding=ROUND_FLOOR)
    text = f"{float(q):.{digits}g}"
    return text if float(text) <= x else repr(x)


def suggest(word: str, choices: typing.Iterable[str]) -> str:
    """Return ``" (did you mean 'x'?)"`` for the closest choice, or ``""``."""
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.5)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _field_types(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls, vars(_spec))


def field_names(section: str) -> tuple[str, ...]:
    """Keys of one section, in declaration order."""
    return tuple(f.name for f in dataclasses.fields(SECTIONS[section]))


_UNKNOWN = "<unknown>"


def check_section(section: str, value: Any = _UNKNOWN) -> type:
    """Return the dataclass of ``section`` or raise ParameterError with a suggestion."""
    try:
        return SECTIONS[section]
    except KeyError:
        allowed = "one of the sections " + ", ".join(SECTIONS) + suggest(section, SECTIONS)
        raise ParameterError(section, value, allowed) from None


def check_key(section: str, key: str, value: Any = _UNKNOWN) -> None:
    """Raise ParameterError if ``section.key`` is not a scene parameter.

    ``value`` (the value given for it) only goes into the error message.
    """
    if section not in SECTIONS:
        everything = [f"{s}.{n}" for s in SECTIONS for n in field_names(s)]
        hint = suggest(f"{section}.{key}", everything) or suggest(section, SECTIONS)
        raise ParameterError(f"{section}.{key}", value,
                             "a key of one of the sections " + ", ".join(SECTIONS) + hint)
    names = field_names(section)
    if key not in names:
        dotted = [f"{section}.{n}" for n in names]
        everything = [f"{s}.{n}" for s in SECTIONS for n in field_names(s)]
        hint = suggest(f"{section}.{key}", dotted) or suggest(f"{section}.{key}", everything)
        raise ParameterError(
            f"{section}.{key}", value,
            f"a key of section {section!r}: {', '.join(names)}{hint}",
        )


def _as_float(dotted: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(dotted, value, "a number" + _range_text(dotted))
    return float(value)


def _range_text(dotted: str) -> str:
    if dotted in RANGES:
        rng, unit = RANGES[dotted]
        return ": " + rng.describe(unit)
    return ""


def _check_range(dotted: str, x: float) -> None:
    if dotted in RANGES:
        rng, unit = RANGES[dotted]
        if not rng.contains(x):
            raise ParameterError(dotted, x, rng.describe(unit))
    elif not math.isfinite(x):
        raise ParameterError(dotted, x, "a finite number")


def coerce_value(section: str, key: str, value: Any) -> Any:
    """Convert a raw YAML value to the field's type, checking type and range.

    Parameters
    ----------
    section, key : str
        The parameter (``section.key``); must exist.
    value : Any
        Value as parsed from YAML (int, float, str, list, ...).

    Returns
    -------
    Any
        ``float`` for numeric keys (ints accepted), ``tuple[float, ...]``
        for sequence keys, the string for choice and text keys.

    Raises
    ------
    ParameterError
        Wrong type, value out of range or not one of the choices.
    """
    check_key(section, key, value)
    dotted = f"{section}.{key}"
    hint = _field_types(SECTIONS[section])[key]
    origin = typing.get_origin(hint)
    if origin is typing.Literal:
        choices = typing.get_args(hint)
        if value not in choices:
            text = value if isinstance(value, str) else ""
            raise ParameterError(
                dotted, value,
                "one of " + ", ".join(repr(c) for c in choices) + suggest(str(text), choices),
            )
        return value
    if hint is float:
        x = _as_float(dotted, value)
        _check_range(dotted, x)
        return x
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(dotted, value, "an integer" + _range_text(dotted))
        _check_range(dotted, float(value))
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ParameterError(dotted, value, "a string")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ParameterError(dotted, value, "true or false")
        return value
    if origin is tuple:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            value = [value]
        if not isinstance(value, (list, tuple)):
            raise ParameterError(dotted, value, "a list of numbers" + _range_text(dotted))
        out = []
        for i, item in enumerate(value):
            x = _as_float(f"{dotted}[{i}]", item)
            if dotted in RANGES and not RANGES[dotted][0].contains(x):
                rng, unit = RANGES[dotted]
                raise ParameterError(f"{dotted}[{i}]", x, rng.describe(unit))
            out.append(x)
        return tuple(out)
    return value  # a field type this module does not know: accepted as is


def build_section(section: str, values: Mapping[str, Any]) -> Any:
    """Build the frozen dataclass of ``section`` from raw values (defaults from spec.py)."""
    cls = check_section(section)
    if not isinstance(values, Mapping):
        raise ParameterError(section, values, f"a mapping of the keys {', '.join(field_names(section))}")
    kwargs = {str(k): coerce_value(section, str(k), v) for k, v in values.items()}
    return cls(**kwargs)


def _cross_checks(scene: Scene) -> None:
    d, fr, ls, pl = scene.drive, scene.friction, scene.landscape, scene.plate
    check_drive(d.profile, d.omega, d.times, d.omegas)
    if fr.law == "log" and not fr.omega0 > 0:
        raise ParameterError("friction.omega0", fr.omega0, "a finite number > 0 (rad/s) for the log law")
    if fr.law != "coulomb" and fr.static_excess != 0:
        raise ParameterError("friction.static_excess", fr.static_excess,
                             "0 unless friction.law is 'coulomb' (the threshold is tau_d(0))")
    if pl.inertia == 0:
        if fr.law != "linear":
            raise ParameterError("friction.law", fr.law,
                                 "'linear' when plate.inertia = 0 (the overdamped limit needs monotone friction)")
        if not fr.gamma > 0:
            raise ParameterError("friction.gamma", fr.gamma,
                                 "a number > 0 (N m s/rad) when plate.inertia = 0")
        if scene.integrator.scheme != "overdamped":
            raise ParameterError("integrator.scheme", scene.integrator.scheme,
                                 "'overdamped' when plate.inertia = 0")
    elif scene.integrator.scheme == "overdamped":
        raise ParameterError("integrator.scheme", "overdamped",
                             f"one of 'euler', 'rk2', 'rk4', 'rk8' when plate.inertia = {pl.inertia!r} > 0 "
                             "(the overdamped scheme needs plate.inertia = 0)")
    if ls.law == "gamma" and not ls.shape > 0:
        raise ParameterError("landscape.shape", ls.shape, "a finite number > 0")


def _model_check() -> Callable[[Scene], None] | None:
    """The model package's own scene/dt check, if it offers one.

    ``shear_cell.plate.simulator.check_integrable(scene)`` is the check the
    Simulator itself runs (stepper choice, dt against the oscillator period
    and the friction slope), so a scene that validates here also constructs.
    """
    for modname in ("shear_cell.plate.simulator", "shear_cell.plate"):
        try:
            mod = importlib.import_module(modname)
        except ImportError:
            continue
        for attr in ("check_integrable", "check_scene", "check_dt"):
            func = getattr(mod, attr, None)
            if callable(func):
                return func  # type: ignore[no-any-return]
    return None


def check_dt(scene: Scene) -> None:
    """Check that integrator.dt resolves the oscillator (fallback rule).

    The oscillator period is ``T = 2 pi sqrt(I / kappa)``; ``dt`` must be at
    most ``T / 4`` (the coarsest step any scheme may accept; the model may
    refuse smaller ones for its own schemes). For ``I = 0`` the relaxation
    time ``gamma / kappa`` takes the place of T.
    """
    dt = scene.integrator.dt
    if scene.plate.inertia > 0:
        period = 2 * math.pi * math.sqrt(scene.plate.inertia / scene.spring.kappa)
        what = f"T = 2 pi sqrt(I/kappa) = {period:.6g} s"
    else:
        period = scene.friction.gamma / scene.spring.kappa
        what = f"the relaxation time gamma/kappa = {period:.6g} s"
    limit = DT_MAX_PERIOD_FRACTION * period
    if dt > limit:
        raise ParameterError("integrator.dt", dt,
                             f"a number > 0 and <= {printable_at_most(limit)} s ({DT_MAX_PERIOD_FRACTION:g} x {what})")


def validate_scene(scene: Scene) -> Scene:
    """Validate a complete scene and return it unchanged.

    Re-checks every field (so a Scene built by hand gets the same checks as
    a YAML file), then the cross-field rules (drive breakpoints, overdamped
    limit, log law domain) and the time step: the model's own check
    (``shear_cell.plate.simulator.check_integrable``) when the model package
    is importable, :func:`check_dt` (dt <= T/4) otherwise.

    Raises
    ------
    ParameterError
        Names the first offending key, its value and the allowed range.
    """
    if not isinstance(scene, Scene):
        raise ParameterError("scene", scene, "a shear_cell.scenes.spec.Scene")
    for section in SECTIONS:
        part = getattr(scene, section)
        for key in field_names(section):
            coerce_value(section, key, getattr(part, key))
    _cross_checks(scene)
    model_check = _model_check()
    if model_check is not None:
        model_check(scene)
    else:
        check_dt(scene)
    return scene
