"""Parametric-bootstrap bias correction and error of the friction/landscape likelihood fit.

The likelihood of :func:`shear_cell.analysis.friction_fit.fit_friction_likelihood`
is consistent for the true torque and velocity on the angle grid, but the
analysis feeds it the torque estimator's output: angles quantized by the
encoder and smoothed in *time* by the Savitzky-Golay window, so tau and v
at a grid point are averages over an angle that varies with the velocity.
That error is not modelled, and it biases the fit (measured sizes:
bench/README.md, ``recovery.py``); the likelihood on exact data has a small
bias of its own (it conditions on a velocity the landscape drives).

The correction is a parametric bootstrap of the whole estimator (Efron &
Tibshirani, *An Introduction to the Bootstrap*, ch. 10): simulate the
apparatus described by the bag's scene ``records`` times (m), record j with
parameters theta_j drawn from N(theta_hat, C) -- C the fit's inverse
observed information, so that the records' parameters scatter as the
estimate does -- through the same encoder model, estimator and likelihood,
and take the estimator's error on each, e_j = theta_enc,j - theta_j (tau0;
the log ratio for gamma, omega0, D and a, which are > 0):

    theta_corrected = theta_hat - mean_j e_j                     (tau0)
    theta_corrected = theta_hat exp(-mean_j e_j)                 (gamma, omega0, D, a)
    err             = sd_j(e_j) sqrt(factor + 1/m)               (times theta_corrected for the logs)

The spread of the e_j is the estimator's own scatter on records of the
data's length, and, because the theta_j scatter as theta_hat does, it also
holds the part of the correction that follows theta_hat (the bias of gamma
depends on the landscape's fitted a and D, which a record of tens of
correlation angles determines to ~10 %). The block sandwich of one record
misses both (measured on ``recovery``: bench/README.md, calibration); the
records' spread is an estimate with m - 1 degrees of freedom, so the
intervals use Student t with m - 1.

Before anything is simulated, the values to simulate are checked against
physical ranges derived from the record they were fitted to
(:class:`FitRanges`): a fit that ran to an absurd corner (omega0 far above
the fastest slip, a correlation angle shorter than the grid step or longer
than the record, a landscape stronger than the whole torque's scatter) is
refused with :class:`CorrectionRefusedError` naming the parameters, instead of
simulating a scene nobody measured (which may not even finish). A draw
outside those ranges is drawn again.

The simulation is passed in (``simulate``, e.g.
``shear_cell.offline.simulate_encoder``), so the analysis does not import
the simulator.

Needs the generative model: the bag's scene (spring, inertia, drive, encoder
resolution, rate and jitter, integrator). A bag without a scene, or a scene
whose landscape is not an OU process (the likelihood's model), is not
corrected (the pipeline says so in the notes).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np

from shear_cell.analysis.friction_fit import COVARIANCE_COORDINATES, LikelihoodFit
from shear_cell.errors import AnalysisError, ParameterError
from shear_cell.scenes import validate_scene
from shear_cell.scenes.spec import Scene

__all__ = ["CORRECTED", "DEPTH_FACTOR", "MAX_BIAS_FACTOR", "MAX_LANDSCAPE_TO_TORQUE_STD", "MAX_TAU0_BIAS",
           "MIN_FIT_CORRELATION_ANGLES", "Analyse", "BiasCorrection", "BootstrapCorrector", "CorrectionOptions",
           "CorrectionRefusedError", "FitRanges", "GridFit", "Simulate", "bootstrap_seed", "correct", "corrector_for",
           "deviation", "fitted_scene", "record_seed"]


class CorrectionOptions(Protocol):
    """The options :func:`corrector_for` reads (``shear_cell.analysis.stages.friction.FrictionOptions``)."""

    @property
    def friction_bias_correction(self) -> str: ...
    @property
    def bootstrap_seed(self) -> int | None: ...
    @property
    def bootstrap_factor(self) -> float: ...
    @property
    def bootstrap_iterations(self) -> int: ...
    @property
    def bootstrap_records(self) -> int: ...


#: ``simulate(scene, seed, duration)`` -> chunks (ground truth, encoder samples), e.g.
#: ``shear_cell.offline.simulate_encoder``
Simulate = Callable[[Scene, int, float], Iterable[tuple[Any, Any]]]

#: Parameters corrected, and whether each is corrected in log (positive parameters) or linearly.
CORRECTED: dict[str, bool] = {"tau0": False, "gamma": True, "omega0": True, "D": True, "a": True}
#: A bootstrap whose estimated bias of a positive parameter exceeds this factor (either way), or whose tau0
#: bias exceeds MAX_TAU0_BIAS x tau0, is refused: a fit on the degenerate a -> 0 ridge, not a bias (the
#: estimator's real biases are ~10 %; a on a short record scatters by tens of %).
MAX_BIAS_FACTOR = 3.0
MAX_TAU0_BIAS = 0.5
#: draws of a record's parameters: at most this many tries per record for one inside the record's ranges
MAX_DRAW_TRIES = 100
#: mixed into the bootstrap seed for the stream of the records' parameter draws
_DRAW_STREAM = 0xD4A75
#: a likelihood fit whose correlation angle 1/a exceeds the grid's span / this has run to the a -> 0 ridge
#: (tau0 trades against the landscape's level)
MIN_FIT_CORRELATION_ANGLES = 2.0
#: (2 ln 2 - 1): the weakening depth of tau_d is this times gamma omega0
DEPTH_FACTOR = 2 * math.log(2) - 1
#: the landscape's std sqrt(D/a) can exceed the torque's own std (tau_d(v) + tau_s + estimator noise) by at
#: most this factor (the torque's variance is var tau_d(v) + D/a + noise^2)
MAX_LANDSCAPE_TO_TORQUE_STD = 3.0
#: the friction law's static threshold tau0 is at most this times the largest torque on the grid
MAX_TAU0_TO_TORQUE = 2.0


class CorrectionRefusedError(AnalysisError):
    """The fitted values are outside the physical ranges of the record (:class:`FitRanges`): nothing simulated.

    Attributes
    ----------
    violations : dict
        Parameter name -> the sentence saying which range it left.
    """

    def __init__(self, violations: dict[str, str]) -> None:
        self.violations = dict(violations)
        super().__init__("bootstrap refused: the fit is outside the record's physical ranges: "
                         + "; ".join(violations.values()))


@dataclass(frozen=True)
class FitRanges:
    """Physical ranges of the likelihood's parameters, from the record they were fitted to.

    A value outside them is a fit that ran to a bound or beyond the data, not
    a measurement: the bootstrap refuses to simulate it and the friction stage
    reports it ``at_bound``.

    ===========  ====================================================================================
    tau0         0 < tau0 <= MAX_TAU0_TO_TORQUE x the largest torque on the grid (N m)
    gamma        gamma > 0 (the log law's weakening) and the weakening depth
                 (2 ln 2 - 1) gamma min(omega0, v_max) < tau0 (tau_d stays positive)
    omega0       0 < omega0 <= v_max, the fastest velocity on the grid (rad/s)
    a            MIN_FIT_CORRELATION_ANGLES / angle_span <= a <= 1 / step (1/rad): at least that many
                 correlation angles in the record, and a correlation angle no shorter than a grid step
    D            D > 0 and the landscape's std sqrt(D/a) <= MAX_LANDSCAPE_TO_TORQUE_STD x the torque's std
    ===========  ====================================================================================

    Attributes
    ----------
    tau_max : float
        Largest torque on the grid (N m).
    tau_std : float
        Standard deviation of the torque on the grid (N m).
    v_max : float
        Fastest velocity on the grid (rad/s).
    angle_span : float
        Plate travel covered by the grid (rad).
    step : float
        Grid step (rad).
    """

    tau_max: float
    tau_std: float
    v_max: float
    angle_span: float
    step: float

    @staticmethod
    def of_record(tau: np.ndarray, v: np.ndarray, *, step: float, angle_span: float) -> FitRanges:
        """The ranges of a record given as torque (N m) and velocity (rad/s) on its likelihood grid."""
        tau = np.asarray(tau, dtype=float)
        v = np.asarray(v, dtype=float)
        if tau.size == 0 or v.size == 0:
            return FitRanges(math.nan, math.nan, math.nan, float(angle_span), float(step))
        return FitRanges(float(np.nanmax(np.abs(tau))), float(np.nanstd(tau)), float(np.nanmax(v)),
                         float(angle_span), float(step))

    def violations(self, values: dict[str, float]) -> dict[str, str]:
        """Parameter -> why it is outside its range (empty: every value is physical); ``values`` holds
        tau0, gamma, omega0, D and a."""
        out: dict[str, str] = {}
        for k in CORRECTED:
            x = float(values.get(k, math.nan))
            if not math.isfinite(x):
                out[k] = f"{k} = {x} is not a finite number"
        tau0, gamma, omega0 = (float(values.get(k, math.nan)) for k in ("tau0", "gamma", "omega0"))
        D, a = float(values.get("D", math.nan)), float(values.get("a", math.nan))
        if "tau0" not in out and not 0 < tau0 <= MAX_TAU0_TO_TORQUE * self.tau_max:
            out["tau0"] = (f"tau0 = {tau0:.4g} N m outside (0, {MAX_TAU0_TO_TORQUE:g} x the largest torque "
                           f"{self.tau_max:.4g} N m]")
        if "gamma" not in out:
            depth = DEPTH_FACTOR * gamma * min(omega0, self.v_max) if math.isfinite(omega0) else math.nan
            if not gamma > 0:
                out["gamma"] = f"gamma = {gamma:.4g} N m s/rad is not > 0 (no velocity weakening resolved)"
            elif not depth < tau0:
                out["gamma"] = (f"the weakening depth (2 ln 2 - 1) gamma min(omega0, v_max) = {depth:.4g} N m is "
                                f"not below tau0 = {tau0:.4g} N m (tau_d would turn negative)")
        if "omega0" not in out and not 0 < omega0 <= self.v_max:
            out["omega0"] = (f"omega0 = {omega0:.4g} rad/s outside (0, {self.v_max:.4g}], the fastest velocity "
                             "on the grid: slips do not reach the minimum of tau_d")
        a_lo, a_hi = MIN_FIT_CORRELATION_ANGLES / self.angle_span, 1.0 / self.step
        if "a" not in out and not a_lo <= a <= a_hi:
            out["a"] = (f"a = {a:.4g} 1/rad outside [{a_lo:.4g}, {a_hi:.4g}]: a correlation angle longer than "
                        f"the record / {MIN_FIT_CORRELATION_ANGLES:g} or shorter than the grid step")
        if "D" not in out and "a" not in out:
            sd = math.sqrt(D / a) if D > 0 else math.nan
            if not D > 0:
                out["D"] = f"D = {D:.4g} N^2 m^2/rad is not > 0"
            elif not sd <= MAX_LANDSCAPE_TO_TORQUE_STD * self.tau_std:
                out["D"] = (f"the landscape's std sqrt(D/a) = {sd:.4g} N m exceeds {MAX_LANDSCAPE_TO_TORQUE_STD:g} x "
                            f"the torque's std {self.tau_std:.4g} N m")
        return out


@dataclass(frozen=True)
class GridFit:
    """A likelihood fit with the grid data it was fitted to: torque (N m) and velocity (rad/s) every
    ``fit.step`` rad from the angle ``phi0`` (rad)."""

    fit: LikelihoodFit
    tau: np.ndarray
    v: np.ndarray
    phi0: float


#: ``analyse(chunks) -> GridFit``: the record stage and the likelihood on encoder chunks (t, theta_d, phi)
Analyse = Callable[[Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]], GridFit]


@dataclass(frozen=True)
class BiasCorrection:
    """One parametric-bootstrap correction.

    Attributes
    ----------
    fitted : dict
        theta_hat: the likelihood fit of the data (tau0 N m, gamma N m s/rad,
        omega0 rad/s, D N^2 m^2/rad, a 1/rad).
    draws : tuple of dict
        theta_j: the parameters each bootstrap record was simulated with.
    fits : tuple of dict
        theta_enc,j: the same likelihood fit of each record, from its encoder angles.
    corrected : dict
        The bias-corrected values.
    errors : dict
        Standard errors of the corrected values (:meth:`combine`).
    factor : float
        Bootstrap record length / data record length.
    duration : float
        Simulated time of each bootstrap record (s).
    seed : int
        Seed of the bootstrap (each record's seed is :func:`record_seed` of it; the draws' stream too).
    """

    fitted: dict[str, float]
    draws: tuple[dict[str, float], ...]
    fits: tuple[dict[str, float], ...]
    corrected: dict[str, float]
    errors: dict[str, float]
    factor: float
    duration: float
    seed: int

    @property
    def records(self) -> int:
        """Number of bootstrap records m."""
        return len(self.fits)

    @property
    def dof(self) -> int:
        """Degrees of freedom of the errors: m - 1."""
        return self.records - 1

    @property
    def deviations(self) -> dict[str, np.ndarray]:
        """The estimator's error on each record, e_j (:func:`deviation`)."""
        return {k: np.array([deviation(k, f[k], d[k]) for f, d in zip(self.fits, self.draws, strict=True)])
                for k in CORRECTED}

    @property
    def bias(self) -> dict[str, float]:
        """Mean of the e_j: tau0 in N m, the others of the log of the parameter."""
        return {k: float(np.mean(v)) for k, v in self.deviations.items()}

    @property
    def spread(self) -> dict[str, float]:
        """Standard deviation of the e_j (ddof 1; NaN for one record)."""
        return {k: float(np.std(v, ddof=1)) if v.size > 1 else math.nan for k, v in self.deviations.items()}

    def combine(self, errors: dict[str, float]) -> dict[str, float]:
        """``errors`` with those of the corrected parameters replaced by the records' spread:
        sd_j(e_j) sqrt(factor + 1/m) (the data estimate's scatter plus the mean bias's), times the corrected
        value for the parameters corrected in log."""
        out = dict(errors)
        m = self.records
        for k, log in CORRECTED.items():
            e = self.spread[k] * math.sqrt(self.factor + 1.0 / m)
            out[k] = e * self.corrected[k] if log else e
        return out


def bootstrap_seed(data_seed: int | None, requested: int | None = None) -> int:
    """The bootstrap run's seed: ``requested``, else one derived from the data's seed (never equal to it).

    A bootstrap that reused the data's landscape would share its statistical
    error and hide it; the derived seed is a SeedSequence child, so it is
    reproducible and independent.
    """
    if requested is not None:
        if int(requested) < 0:
            raise ParameterError("analysis.bootstrap_seed", requested, "null or an integer >= 0")
        return int(requested)
    base = 0 if data_seed is None else int(data_seed)
    seed = int(np.random.SeedSequence([base, 0xB0075]).generate_state(1, dtype=np.uint32)[0])
    return seed + 1 if seed == base else seed


def corrector_for(scene: Scene | None, data_seed: int | None, options: CorrectionOptions,
                  simulate: Simulate | None) -> BootstrapCorrector | None:
    """The corrector that ``options`` ask for on a record of ``scene`` made with ``data_seed``.

    ``simulate(scene, seed, duration)`` yields (ground truth, encoder samples)
    chunks (``shear_cell.offline.simulate_encoder``). None when
    ``options.friction_bias_correction`` is ``none``, or there is no scene or
    no simulator.
    """
    if options.friction_bias_correction != "bootstrap" or scene is None or simulate is None:
        return None
    return BootstrapCorrector(scene, bootstrap_seed(data_seed, options.bootstrap_seed), options.bootstrap_factor,
                              options.bootstrap_iterations, options.bootstrap_records, simulate=simulate)


def fitted_scene(scene: Scene, values: dict[str, float]) -> Scene:
    """``scene`` with its friction law (log) and OU landscape replaced by the fitted ``values``.

    Raises
    ------
    AnalysisError
        The scene's friction law is not ``log`` or its landscape not ``ou``
        (the likelihood's model: a bootstrap at other laws would not
        describe the fitted model), or the fitted values are outside the
        scene's ranges (e.g. gamma < 0 on a record where the weakening is
        not resolved).
    """
    if scene.friction.law != "log":
        raise AnalysisError(f"bootstrap: scene friction law {scene.friction.law!r} is not the fitted log law")
    if scene.landscape.law != "ou":
        raise AnalysisError(f"bootstrap: scene landscape law {scene.landscape.law!r} is not the fitted OU process")
    fr = replace(scene.friction, tau0=float(values["tau0"]), gamma=float(values["gamma"]),
                 omega0=float(values["omega0"]))
    ls = replace(scene.landscape, D=float(values["D"]), a=float(values["a"]))
    out = replace(scene, friction=fr, landscape=ls)
    try:
        validate_scene(out)
    except ParameterError as err:
        raise AnalysisError(f"bootstrap: the fitted parameters are not a valid scene ({err})") from err
    return out


def deviation(key: str, fitted: float, simulated: float) -> float:
    """The estimator's error on one record: fitted - simulated (tau0, N m), ln(fitted / simulated) (the others).

    Raises
    ------
    AnalysisError
        A non-positive value of a parameter corrected in log, or an error so large that the record's fit is
        degenerate (a factor beyond MAX_BIAS_FACTOR, a tau0 shift beyond MAX_TAU0_BIAS x tau0): the a -> 0
        ridge, not a bias.
    """
    if not CORRECTED[key]:
        e = float(fitted) - float(simulated)
        if not abs(e) <= MAX_TAU0_BIAS * abs(float(simulated)):
            raise AnalysisError(f"bootstrap: {key} bias {e:.4g} (fit {fitted:.4g} of a record simulated at "
                                f"{simulated:.4g}) beyond {MAX_TAU0_BIAS:.0%}: a degenerate bootstrap fit, not a bias")
        return e
    if not (fitted > 0 and simulated > 0):
        raise AnalysisError(f"bootstrap: {key} fitted {fitted:.4g} on a record simulated at {simulated:.4g}: "
                            "not both > 0")
    r = float(fitted) / float(simulated)
    if not 1 / MAX_BIAS_FACTOR <= r <= MAX_BIAS_FACTOR:
        raise AnalysisError(f"bootstrap: {key} bias factor {r:.4g} (fit {fitted:.4g} of a record simulated at "
                            f"{simulated:.4g}) outside [1/{MAX_BIAS_FACTOR}, {MAX_BIAS_FACTOR}]: a degenerate "
                            "bootstrap fit, not a bias")
    return math.log(r)


def correct(fitted: dict[str, float], deviations: dict[str, np.ndarray]) -> dict[str, float]:
    """Subtract the mean estimator error of the records from ``fitted`` (tau0 linearly, the others in log)."""
    out = {}
    for k, log in CORRECTED.items():
        b = float(np.mean(deviations[k]))
        out[k] = float(fitted[k]) * math.exp(-b) if log else float(fitted[k]) - b
    return out


def record_seed(seed: int, j: int) -> int:
    """Seed of bootstrap record ``j`` (a SeedSequence child of the bootstrap seed; record 0 uses it as is)."""
    if j == 0:
        return int(seed)
    return int(np.random.SeedSequence([int(seed), j]).generate_state(1, dtype=np.uint32)[0])


#: the likelihood's fit coordinates of :data:`COVARIANCE_COORDINATES` that are logs (tau0 and gamma are linear)
_LOG_COORDINATES = frozenset({"omega0", "a", "D"})


def _coordinates(values: dict[str, float]) -> np.ndarray:
    return np.array([math.log(values[k]) if k in _LOG_COORDINATES else values[k] for k in COVARIANCE_COORDINATES])


def _values(x: np.ndarray) -> dict[str, float]:
    return {k: math.exp(float(x[i])) if k in _LOG_COORDINATES else float(x[i])
            for i, k in enumerate(COVARIANCE_COORDINATES)}


class BootstrapCorrector:
    """Callable used by the pipeline: ``corrector(fit, duration, analyse, ranges, covariance) -> BiasCorrection``.

    Parameters
    ----------
    scene : Scene
        The generative model of the record (from the bag).
    seed : int
        Bootstrap seed (see :func:`bootstrap_seed`).
    factor : float
        Bootstrap record length / data record length, >= 1.
    iterations : int
        1: the records are drawn about the fitted values. n > 1: drawn again about the previous corrected
        values (same seeds), for a bias that depends on the parameters; each iteration is m more simulations.
    records : int
        Bootstrap records m >= 2 (the errors have m - 1 degrees of freedom).
    simulate : callable
        ``simulate(scene, seed, duration)`` -> iterable of (ground truth, encoder samples) chunks, e.g.
        ``shear_cell.offline.simulate_encoder``.
    """

    def __init__(self, scene: Scene, seed: int, factor: float = 1.0, iterations: int = 1, records: int = 5, *,
                 simulate: Simulate) -> None:
        if not (math.isfinite(factor) and factor >= 1.0):
            raise ParameterError("analysis.bootstrap_factor", factor, "a length ratio >= 1")
        if not (isinstance(iterations, int) and iterations >= 1):
            raise ParameterError("analysis.bootstrap_iterations", iterations, "an integer >= 1")
        if not (isinstance(records, int) and records >= 2):
            raise ParameterError("analysis.bootstrap_records", records, "an integer >= 2")
        self.scene = scene
        self.seed = int(seed)
        self.factor = float(factor)
        self.iterations = iterations
        self.records = records
        self.simulate = simulate

    def draw(self, center: dict[str, float], covariance: np.ndarray | None,
             ranges: FitRanges | None) -> list[dict[str, float]]:
        """m parameter sets drawn from N(center, covariance) in the coordinates of
        :data:`~shear_cell.analysis.friction_fit.COVARIANCE_COORDINATES` (a draw outside ``ranges`` or not a
        valid scene is drawn again); all at ``center`` without a covariance.

        Raises
        ------
        AnalysisError
            No valid draw in MAX_DRAW_TRIES tries.
        """
        if covariance is None:
            return [dict(center) for _ in range(self.records)]
        x0 = _coordinates(center)
        cov = np.asarray(covariance, dtype=float)
        w, V = np.linalg.eigh(0.5 * (cov + cov.T))
        L = V * np.sqrt(np.clip(w, 0.0, None))
        rng = np.random.default_rng([self.seed, _DRAW_STREAM])
        out: list[dict[str, float]] = []
        for j in range(self.records):
            for _ in range(MAX_DRAW_TRIES):
                vals = {**center, **_values(x0 + L @ rng.standard_normal(x0.size))}
                if ranges is not None and ranges.violations(vals):
                    continue
                try:
                    fitted_scene(self.scene, vals)
                except AnalysisError:
                    continue
                out.append(vals)
                break
            else:
                raise AnalysisError(f"bootstrap: no parameter draw {j} inside the record's ranges in "
                                    f"{MAX_DRAW_TRIES} tries (the fit's information is too flat)")
        return out

    def record_fit(self, values: dict[str, float], seed: int, duration: float, analyse: Analyse) -> dict[str, float]:
        """Simulate the scene at ``values`` for ``duration`` s with ``seed``; the likelihood fit of its encoder
        samples (``analyse``)."""
        scene = fitted_scene(self.scene, values)
        star = analyse((s.t, s.theta_d, s.phi) for _, s in self.simulate(scene, seed, duration))
        return {k: float(getattr(star.fit, k)) for k in CORRECTED}

    def __call__(self, fit: LikelihoodFit, duration: float, analyse: Analyse, ranges: FitRanges | None = None,
                 covariance: np.ndarray | None = None) -> BiasCorrection:
        """Correct ``fit`` (of a record ``duration`` s long).

        ``analyse(chunks) -> GridFit`` runs the same analysis (estimator,
        grid, likelihood) on encoder chunks ``(t, theta_d, phi)``;
        ``covariance`` is the fit's inverse information
        (:func:`~shear_cell.analysis.friction_fit.information_covariance`).

        Raises
        ------
        CorrectionRefusedError
            The values to simulate about (the fit, or an iteration's corrected
            values) are outside ``ranges``: nothing is simulated.
        AnalysisError
            The fitted scene is not valid, no valid draw, or a bootstrap fit is degenerate.
        """
        fitted = {k: float(getattr(fit, k)) for k in CORRECTED}
        if not (math.isfinite(duration) and duration > 0):
            raise AnalysisError(f"bootstrap: record duration {duration} s is not a positive number")
        boot_duration = self.factor * float(duration)
        current = fitted
        draws: list[dict[str, float]] = []
        fits: list[dict[str, float]] = []
        for _ in range(self.iterations):
            bad = ranges.violations(current) if ranges is not None else {}
            if bad:
                raise CorrectionRefusedError(bad)
            draws = self.draw(current, covariance, ranges)
            fits = [self.record_fit(d, record_seed(self.seed, j), boot_duration, analyse)
                    for j, d in enumerate(draws)]
            devs = {k: np.array([deviation(k, f[k], d[k]) for f, d in zip(fits, draws, strict=True)])
                    for k in CORRECTED}
            current = correct(fitted, devs)
        bc = BiasCorrection(fitted, tuple(draws), tuple(fits), current, {}, self.factor, boot_duration, self.seed)
        return replace(bc, errors=bc.combine(dict(fit.errors)))
