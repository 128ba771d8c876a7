"""Parametric-bootstrap bias correction of the friction/landscape likelihood fit.

The likelihood of :func:`shear_cell.analysis.friction_fit.fit_friction_likelihood`
is consistent for the true torque and velocity on the angle grid, but the
analysis feeds it the torque estimator's output: angles quantized by the
encoder and smoothed in *time* by the Savitzky-Golay window, so tau and v
at a grid point are averages over an angle that varies with the velocity.
That error is not modelled, and it biases the fit (measured sizes:
bench/README.md, ``recovery.py``).

The correction is a parametric bootstrap (Efron & Tibshirani, *An
Introduction to the Bootstrap*, ch. 10) with a paired control: simulate the
apparatus described by the bag's scene with the *fitted* parameters
theta_hat, and fit the bootstrap record twice on the same grid -- from its
encoder angles through the same estimator and likelihood (theta_enc), and
from its ground-truth torque and velocity (theta_true). Both fits see the
same landscape realization, so their difference is the estimator's bias at
theta_hat with the landscape's statistical error cancelled (the plain
bootstrap difference theta_enc - theta_hat carries it in full). Subtracting it:

    theta_corrected = theta_hat - (theta_enc - theta_true)          (tau0)
    theta_corrected = theta_hat * theta_true / theta_enc           (gamma, omega0, D, a: > 0, corrected in log)

The paired difference leaves the likelihood's own bias on exact data
(measured on ``recovery``: gamma +0.8 %, D -2.4 %). Where the exact fit is
precise -- its spread at most ``EXACT_FIT_SD_RATIO`` of the encoder fit's
on the bootstrap record (gamma and D there; not a, whose error is the
landscape's own) -- that bias is corrected too, with the plain bootstrap
difference against the simulated values (``theta_enc - values``) for
that parameter (:attr:`BiasCorrection.full`): its error is then the
encoder fit's spread, which includes the exact fit's. The correction has
its own statistical error (one bootstrap record): the fits' block
influences on the same plate-angle blocks
(:func:`~shear_cell.analysis.friction_fit.block_influence`, blocks of
``BLOCK_CORRELATION_ANGLES`` / a) give the spread of their difference
(paired) or of the encoder fit alone (full), which is added to the data
fit's errors (rescaled with the corrected value) in
:meth:`BiasCorrection.combine`.

Before anything is simulated, the values to simulate are checked against
physical ranges derived from the record they were fitted to
(:class:`FitRanges`): a fit that ran to an absurd corner (omega0 far above
the fastest slip, a correlation angle shorter than the grid step or longer
than the record, a landscape stronger than the whole torque's scatter) is
refused with :class:`CorrectionRefusedError` naming the parameters, instead of
simulating a scene nobody measured (which may not even finish).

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
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np

from shear_cell.analysis.friction_fit import LikelihoodFit, block_influence, fit_friction_likelihood
from shear_cell.errors import AnalysisError, ParameterError
from shear_cell.estimator.resample import StreamingAngleResampler
from shear_cell.scenes import validate_scene
from shear_cell.scenes.spec import Scene

__all__ = ["CORRECTED", "DEPTH_FACTOR", "EXACT_FIT_SD_RATIO", "MAX_BIAS_FACTOR", "MAX_LANDSCAPE_TO_TORQUE_STD",
           "MAX_TAU0_BIAS", "MIN_FIT_CORRELATION_ANGLES", "Analyse", "BiasCorrection", "BootstrapCorrector",
           "CorrectionOptions", "CorrectionRefusedError", "FitRanges", "GridFit", "Simulate", "bootstrap_seed",
           "correct", "correction_spreads", "corrector_for", "exact_bias_corrected", "fitted_scene"]


class _Truth(Protocol):
    """What the bootstrap reads of a ground-truth chunk (``shear_cell.plate.simulator.GroundTruth``)."""

    @property
    def t(self) -> np.ndarray: ...
    @property
    def phi(self) -> np.ndarray: ...
    @property
    def v(self) -> np.ndarray: ...
    @property
    def tau(self) -> np.ndarray: ...


class _Samples(Protocol):
    """What the bootstrap reads of an encoder chunk (``shear_cell.encoder.model.EncoderSamples``)."""

    @property
    def t(self) -> np.ndarray: ...
    @property
    def theta_d(self) -> np.ndarray: ...
    @property
    def phi(self) -> np.ndarray: ...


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
#: the likelihood's exact-data bias of a parameter is corrected too (plain bootstrap) where the exact fit's spread on
#: the bootstrap record is at most this fraction of the encoder fit's (the exact fit's error then adds little)
EXACT_FIT_SD_RATIO = 0.5
#: the correction's error: blocks of this many correlation angles 1/a of the bootstrap record, at most MAX_BLOCKS
BLOCK_CORRELATION_ANGLES = 5.0
MAX_BLOCKS = 100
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
    """One bootstrap correction.

    Attributes
    ----------
    fitted : dict
        theta_hat: the likelihood fit of the data (tau0 N m, gamma N m s/rad,
        omega0 rad/s, D N^2 m^2/rad, a 1/rad).
    bootstrap : dict
        theta_enc: the same fit of the bootstrap record (simulated at
        theta_hat) from its encoder angles.
    bootstrap_truth : dict
        theta_true: the fit of the same bootstrap record from its true
        torque and velocity on the same grid.
    corrected : dict
        The bias-corrected values.
    errors : dict
        Standard errors of the corrected values (the data fit's and the correction's, :meth:`combine`).
    correction_sd : dict
        Standard deviation of the correction (tau0: N m; the others: of its
        log): of the paired difference theta_enc vs theta_true, or, for the
        parameters in ``full``, of theta_enc alone.
    factor : float
        Bootstrap record length / data record length.
    duration : float
        Simulated bootstrap time (s).
    seed : int
        Seed of the bootstrap run (landscape and encoder jitter).
    full : tuple of str
        Parameters whose likelihood bias on exact data is corrected too
        (``theta_enc`` against the simulated values instead of ``theta_true``;
        see the module docstring).
    simulated : dict
        The values the bootstrap record was simulated at.
    """

    fitted: dict[str, float]
    bootstrap: dict[str, float]
    bootstrap_truth: dict[str, float]
    corrected: dict[str, float]
    errors: dict[str, float]
    factor: float
    duration: float
    seed: int
    correction_sd: dict[str, float] = field(default_factory=dict)
    full: tuple[str, ...] = ()
    simulated: dict[str, float] = field(default_factory=dict)

    def combine(self, errors: dict[str, float]) -> dict[str, float]:
        """Errors of the corrected values from the data fit's ``errors``: rescaled with the correction and
        added in quadrature to the correction's own error."""
        out = dict(errors)
        for k, log in CORRECTED.items():
            e = float(errors.get(k, math.nan))
            sd = float(self.correction_sd.get(k, 0.0))
            if log:
                c = self.corrected[k]
                out[k] = math.hypot(e * c / self.fitted[k], c * sd)
            else:
                out[k] = math.hypot(e, sd)
        return out

    @property
    def bias(self) -> dict[str, float]:
        """The bias corrected: theta_enc / reference - 1 (positive parameters), theta_enc - reference (tau0);
        the reference is theta_true, or the simulated value for the parameters in ``full``."""
        b = self.bootstrap
        ref = {k: self.simulated[k] if k in self.full else self.bootstrap_truth[k] for k in CORRECTED}
        return {k: (b[k] - ref[k]) if not log else b[k] / ref[k] - 1.0 for k, log in CORRECTED.items()}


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
                              options.bootstrap_iterations, simulate=simulate)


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


def correct(fitted: dict[str, float], boot: dict[str, float], truth: dict[str, float],
            errors: dict[str, float], *, simulated: dict[str, float] | None = None,
            full: tuple[str, ...] = ()) -> tuple[dict[str, float], dict[str, float]]:
    """Subtract the paired bias ``boot - truth`` from ``fitted`` (for the parameters in ``full``: the bias
    ``boot - simulated``); returns (corrected values, the data fit's standard errors rescaled with them;
    :meth:`BiasCorrection.combine` adds the correction's own error)."""
    if full and simulated is None:
        raise ValueError("correct: full correction of " + ", ".join(full) + " needs the simulated values")
    out, err = {}, {}
    for k, log in CORRECTED.items():
        ref = simulated if k in full and simulated is not None else truth
        th, tb, tt = float(fitted[k]), float(boot[k]), float(ref[k])
        name = "simulated" if k in full else "truth"
        if log:
            if not (th > 0 and tb > 0 and tt > 0):
                raise AnalysisError(f"bootstrap: {k} fitted {th:.4g}, bootstrap {tb:.4g} (encoder) and "
                                    f"{tt:.4g} ({name}): not all > 0")
            if not 1 / MAX_BIAS_FACTOR <= tb / tt <= MAX_BIAS_FACTOR:
                raise AnalysisError(f"bootstrap: {k} bias factor {tb / tt:.4g} (encoder {tb:.4g} / {name} "
                                    f"{tt:.4g}) outside [1/{MAX_BIAS_FACTOR}, {MAX_BIAS_FACTOR}]: a degenerate "
                                    "bootstrap fit, not a bias")
            out[k] = th * tt / tb
            err[k] = float(errors.get(k, math.nan)) * out[k] / th
        else:
            if not abs(tb - tt) <= MAX_TAU0_BIAS * abs(th):
                raise AnalysisError(f"bootstrap: {k} bias {tb - tt:.4g} (encoder {tb:.4g} - {name} {tt:.4g}) "
                                    f"beyond {MAX_TAU0_BIAS:.0%} of the fit {th:.4g}: a degenerate "
                                    "bootstrap fit, not a bias")
            out[k] = th - (tb - tt)
            err[k] = float(errors.get(k, math.nan))
    return out, err


class BootstrapCorrector:
    """Callable used by the pipeline: ``corrector(fit, duration, analyse) -> BiasCorrection``.

    Parameters
    ----------
    scene : Scene
        The generative model of the record (from the bag).
    seed : int
        Bootstrap seed (see :func:`bootstrap_seed`).
    factor : float
        Bootstrap record length / data record length, >= 1.
    iterations : int
        1: the bias is evaluated at the fitted values. n > 1: evaluated again
        at the previous corrected values (same seed each time), for a bias
        that depends on the parameters; each iteration is one more simulation.
    simulate : callable
        ``simulate(scene, seed, duration)`` -> iterable of (ground truth,
        encoder samples) chunks, e.g. ``shear_cell.offline.simulate_encoder``.
    """

    def __init__(self, scene: Scene, seed: int, factor: float = 1.0, iterations: int = 1, *,
                 simulate: Simulate) -> None:
        if not (math.isfinite(factor) and factor >= 1.0):
            raise ParameterError("analysis.bootstrap_factor", factor, "a length ratio >= 1")
        if not (isinstance(iterations, int) and iterations >= 1):
            raise ParameterError("analysis.bootstrap_iterations", iterations, "an integer >= 1")
        self.scene = scene
        self.seed = int(seed)
        self.factor = float(factor)
        self.iterations = iterations
        self.simulate = simulate

    def paired_fits(self, values: dict[str, float], fit: LikelihoodFit, duration: float, analyse: Analyse
                    ) -> tuple[dict[str, float], dict[str, float], dict[str, dict[str, float]]]:
        """Simulate the scene at ``values`` for ``duration`` s; return the encoder fit's and the ground-truth
        fit's values and the spreads of their difference and of each fit (:func:`correction_spreads`)."""
        scene = fitted_scene(self.scene, values)
        grid = StreamingAngleResampler(fit.step, 2)
        true_phi: list[np.ndarray] = []
        true_tau: list[np.ndarray] = []
        true_v: list[np.ndarray] = []

        def chunks() -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
            chunk: tuple[_Truth, _Samples]
            for chunk in self.simulate(scene, self.seed, duration):
                gt, s = chunk
                g = grid.push(gt.phi, gt.t, gt.tau, gt.v)
                true_phi.append(g.phi)
                true_tau.append(g.values[0])
                true_v.append(g.values[1])
                yield s.t, s.theta_d, s.phi

        star = analyse(chunks())
        n = round(star.fit.angle_span / fit.step) + 1      # the same stretch of plate angle as the encoder fit
        tphi, ttau, tv = (np.concatenate(x)[:n] for x in (true_phi, true_tau, true_v))
        truth = fit_friction_likelihood(ttau, tv, step=fit.step, inertia=scene.plate.inertia,
                                        velocity_threshold=fit.velocity_threshold, start=values, noise=False,
                                        errors=False)
        sd = correction_spreads(star, GridFit(truth, ttau, tv, float(tphi[0]) if tphi.size else 0.0),
                                inertia=scene.plate.inertia)
        return ({k: float(getattr(star.fit, k)) for k in CORRECTED}, {k: float(getattr(truth, k)) for k in CORRECTED},
                sd)

    def __call__(self, fit: LikelihoodFit, duration: float, analyse: Analyse,
                 ranges: FitRanges | None = None) -> BiasCorrection:
        """Correct ``fit`` (of a record ``duration`` s long).

        ``analyse(chunks) -> GridFit`` runs the same analysis (estimator,
        grid, likelihood) on encoder chunks ``(t, theta_d, phi)``.

        Raises
        ------
        CorrectionRefusedError
            The values to simulate (the fit, or an iteration's corrected
            values) are outside ``ranges``: nothing is simulated.
        AnalysisError
            The fitted scene is not valid, or the bootstrap fits are degenerate.
        """
        fitted = {k: float(getattr(fit, k)) for k in CORRECTED}
        if not (math.isfinite(duration) and duration > 0):
            raise AnalysisError(f"bootstrap: record duration {duration} s is not a positive number")
        boot_duration = self.factor * float(duration)
        current = fitted
        for _ in range(self.iterations):
            bad = ranges.violations(current) if ranges is not None else {}
            if bad:
                raise CorrectionRefusedError(bad)
            simulated = current
            boot, true, spreads = self.paired_fits(current, fit, boot_duration, analyse)
            full = exact_bias_corrected(spreads)
            corrected, errors = correct(fitted, boot, true, fit.errors, simulated=simulated, full=full)
            current = corrected
        sd = {k: spreads["encoder" if k in full else "paired"][k] for k in CORRECTED}
        bc = BiasCorrection(fitted, boot, true, corrected, errors, self.factor, boot_duration, self.seed, sd, full,
                            dict(simulated))
        return replace(bc, errors=bc.combine(fit.errors))


def correction_spreads(enc: GridFit, truth: GridFit, *, inertia: float) -> dict[str, dict[str, float]]:
    """Spreads of the corrected parameters on the bootstrap record: of the paired difference enc - truth
    (``paired``), of the ground-truth fit alone (``truth``) and of the encoder fit alone (``encoder``).

    Both fits see the same bootstrap record: their influences on the same
    plate-angle blocks (:func:`~shear_cell.analysis.friction_fit.block_influence`;
    blocks of ``BLOCK_CORRELATION_ANGLES`` / a, at most ``MAX_BLOCKS``)
    differ by the estimator's error alone; the spread of that difference
    over the blocks is the paired correction's error, the spread of one
    fit's influences that fit's own error. tau0 in N m, the others of the
    log of the parameter. NaNs when fewer than 2 blocks fit, or a Hessian
    is singular.
    """
    nan = dict.fromkeys(CORRECTED, math.nan)
    out = {"paired": dict(nan), "truth": dict(nan), "encoder": dict(nan)}
    step = enc.fit.step
    span = enc.fit.angle_span
    k = int(min(MAX_BLOCKS, span * enc.fit.a / BLOCK_CORRELATION_ANGLES)) if enc.fit.a > 0 else 0
    if k < 2 or enc.tau.size < 2 or truth.tau.size < 2:
        return out
    length = span / k

    def blocks(g: GridFit) -> np.ndarray:
        phi = g.phi0 + np.arange(g.tau.size) * step
        b: np.ndarray = np.clip(np.floor((phi - enc.phi0) / length), 0, k - 1).astype(np.intp)
        return b

    try:
        ie = block_influence(enc.fit, enc.tau, enc.v, inertia=inertia, block_index=blocks(enc), noise=True)
        it = block_influence(truth.fit, truth.tau, truth.v, inertia=inertia, block_index=blocks(truth), noise=False)
    except np.linalg.LinAlgError:
        return out
    m = min(ie.shape[0], it.shape[0])
    g = enc.fit.gamma

    def spread(d: np.ndarray) -> dict[str, float]:
        d = d - d.mean(axis=0)
        sd = np.sqrt(np.sum(d * d, axis=0) * (m / max(m - 1, 1)))
        # coordinates: tau0, gamma, ln omega0, ln a, ln D; gamma is corrected in log: d ln gamma = d gamma / gamma
        return {"tau0": float(sd[0]), "gamma": float(sd[1] / g) if g > 0 else math.nan, "omega0": float(sd[2]),
                "a": float(sd[3]), "D": float(sd[4])}

    return {"paired": spread(ie[:m, :5] - it[:m, :5]), "truth": spread(it[:m, :5]), "encoder": spread(ie[:m, :5])}


def exact_bias_corrected(spreads: dict[str, dict[str, float]]) -> tuple[str, ...]:
    """The parameters whose exact-data bias is corrected too: those whose ground-truth fit's spread is at most
    ``EXACT_FIT_SD_RATIO`` of the encoder fit's on the bootstrap record (none when a spread is not finite)."""
    return tuple(k for k in CORRECTED
                 if math.isfinite(spreads["truth"][k]) and math.isfinite(spreads["encoder"][k])
                 and spreads["truth"][k] <= EXACT_FIT_SD_RATIO * spreads["encoder"][k])
