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

What is not corrected is the likelihood's own bias on exact data. The
standard errors are those of the data fit (rescaled with the corrected
value); the correction's own noise is small (paired) and not added (its
effect on coverage is measured by bench/bench_calibration.py).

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

from shear_cell.analysis.friction_fit import LikelihoodFit, fit_friction_likelihood
from shear_cell.errors import AnalysisError, ParameterError
from shear_cell.estimator.resample import StreamingAngleResampler
from shear_cell.scenes import validate_scene
from shear_cell.scenes.spec import Scene

__all__ = ["CORRECTED", "MAX_BIAS_FACTOR", "MAX_TAU0_BIAS", "BiasCorrection", "BootstrapCorrector",
           "CorrectionOptions", "Simulate", "bootstrap_seed", "correct", "corrector_for", "fitted_scene"]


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
        Standard errors of the corrected values.
    factor : float
        Bootstrap record length / data record length.
    duration : float
        Simulated bootstrap time (s).
    seed : int
        Seed of the bootstrap run (landscape and encoder jitter).
    """

    fitted: dict[str, float]
    bootstrap: dict[str, float]
    bootstrap_truth: dict[str, float]
    corrected: dict[str, float]
    errors: dict[str, float]
    factor: float
    duration: float
    seed: int

    @property
    def bias(self) -> dict[str, float]:
        """The estimator's bias: theta_enc / theta_true - 1 (positive parameters), theta_enc - theta_true (tau0)."""
        b, t = self.bootstrap, self.bootstrap_truth
        return {k: (b[k] - t[k]) if not log else b[k] / t[k] - 1.0 for k, log in CORRECTED.items()}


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
            errors: dict[str, float]) -> tuple[dict[str, float], dict[str, float]]:
    """Subtract the paired bias ``boot - truth`` from ``fitted``; returns (corrected values, standard errors)."""
    out, err = {}, {}
    for k, log in CORRECTED.items():
        th, tb, tt = float(fitted[k]), float(boot[k]), float(truth[k])
        if log:
            if not (th > 0 and tb > 0 and tt > 0):
                raise AnalysisError(f"bootstrap: {k} fitted {th:.4g}, bootstrap {tb:.4g} (encoder) and "
                                    f"{tt:.4g} (truth): not all > 0")
            if not 1 / MAX_BIAS_FACTOR <= tb / tt <= MAX_BIAS_FACTOR:
                raise AnalysisError(f"bootstrap: {k} bias factor {tb / tt:.4g} (encoder {tb:.4g} / truth "
                                    f"{tt:.4g}) outside [1/{MAX_BIAS_FACTOR}, {MAX_BIAS_FACTOR}]: a degenerate "
                                    "bootstrap fit, not a bias")
            out[k] = th * tt / tb
            err[k] = float(errors.get(k, math.nan)) * out[k] / th
        else:
            if not abs(tb - tt) <= MAX_TAU0_BIAS * abs(th):
                raise AnalysisError(f"bootstrap: {k} bias {tb - tt:.4g} (encoder {tb:.4g} - truth {tt:.4g}) "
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

    def paired_fits(self, values: dict[str, float], fit: LikelihoodFit, duration: float,
                    analyse: Callable[[Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]], LikelihoodFit]
                    ) -> tuple[dict[str, float], dict[str, float]]:
        """Simulate the scene at ``values`` for ``duration`` s; return (encoder fit, ground-truth fit) values."""
        scene = fitted_scene(self.scene, values)
        grid = StreamingAngleResampler(fit.step, 2)
        true_tau: list[np.ndarray] = []
        true_v: list[np.ndarray] = []

        def chunks() -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
            chunk: tuple[_Truth, _Samples]
            for chunk in self.simulate(scene, self.seed, duration):
                gt, s = chunk
                g = grid.push(gt.phi, gt.t, gt.tau, gt.v)
                true_tau.append(g.values[0])
                true_v.append(g.values[1])
                yield s.t, s.theta_d, s.phi

        star = analyse(chunks())
        n = round(star.angle_span / fit.step) + 1      # the same stretch of plate angle as the encoder fit
        truth = fit_friction_likelihood(np.concatenate(true_tau)[:n], np.concatenate(true_v)[:n], step=fit.step,
                                        inertia=scene.plate.inertia, velocity_threshold=fit.velocity_threshold,
                                        start=values, noise=False, errors=False)
        return {k: float(getattr(star, k)) for k in CORRECTED}, {k: float(getattr(truth, k)) for k in CORRECTED}

    def __call__(self, fit: LikelihoodFit, duration: float,
                 analyse: Callable[[Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]], LikelihoodFit]
                 ) -> BiasCorrection:
        """Correct ``fit`` (of a record ``duration`` s long).

        ``analyse(chunks) -> LikelihoodFit`` runs the same analysis
        (estimator, grid, likelihood) on encoder chunks ``(t, theta_d, phi)``.
        """
        fitted = {k: float(getattr(fit, k)) for k in CORRECTED}
        boot_duration = self.factor * float(duration)
        current = fitted
        for _ in range(self.iterations):
            boot, true = self.paired_fits(current, fit, boot_duration, analyse)
            corrected, errors = correct(fitted, boot, true, fit.errors)
            current = corrected
        return BiasCorrection(fitted, boot, true, corrected, errors, self.factor, boot_duration, self.seed)
