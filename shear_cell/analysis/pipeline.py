"""The offline analysis: encoder angles (arrays or a rosbag2 bag) -> every statistic, with uncertainties.

A thin orchestrator of the stages in :mod:`shear_cell.analysis.stages`:

1. record (:mod:`~shear_cell.analysis.stages.record`): encoder chunks ->
   torque estimate (the ``torque_estimator`` node's code), plate-angle grid,
   slip events, stationary points, per-block sums; bounded memory per sample;
2. correlation: phi_c of the grid torque, which sizes the plate-angle blocks
   of every uncertainty (:func:`shear_cell.analysis.uncertainty.plan_for`);
3. torque, sum variable, friction, landscape (tau_s), events, velocity:
   each a typed result with its estimates (:mod:`shear_cell.analysis.results`
   documents the naming scheme ``X``, ``X_err``, ``X_ci``, ``validity.X``).

:meth:`AnalysisResults.to_flat` gives the results.json keys.
"""
from __future__ import annotations

import itertools
import json
import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field, is_dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from shear_cell.analysis.autocorrelation import AutocorrelationFit
from shear_cell.analysis.bootstrap import BiasCorrection, BootstrapCorrector, GridFit, Simulate, corrector_for
from shear_cell.analysis.friction_fit import FrictionFit, LikelihoodFit
from shear_cell.analysis.heap import release_free_heap
from shear_cell.analysis.options import AnalysisOptions
from shear_cell.analysis.spectrum import SpectrumFit
from shear_cell.analysis.stages.correlation import CorrelationResult, correlation_point, run_correlation
from shear_cell.analysis.stages.events import EventsResult, EventStatistics, run_events
from shear_cell.analysis.stages.friction import (
    FrictionResult,
    LikelihoodData,
    fit_likelihood_grid,
    friction_point,
    run_friction,
    smoothing_multiple,
)
from shear_cell.analysis.stages.landscape import LandscapeResult, run_landscape
from shear_cell.analysis.stages.record import Accumulator, AngleSeries, RecordInfo, slip_threshold
from shear_cell.analysis.stages.recorded import TorqueSummary, summarize_torque_chunks
from shear_cell.analysis.stages.sum_variable import SumVariableResult, run_sum_variable
from shear_cell.analysis.stages.torque import TorqueResult, run_torque
from shear_cell.analysis.stages.velocity import VelocityResult, mean_velocity_events, run_velocity
from shear_cell.analysis.sum_variable import SumVariable
from shear_cell.analysis.torque_pdf import TorquePDF
from shear_cell.analysis.uncertainty import BlockPlan, plan_for
from shear_cell.analysis.velocity import VelocityPDF
from shear_cell.errors import AnalysisError, ParameterError
from shear_cell.recording import messages as msgs
from shear_cell.recording.reader import BagReader
from shear_cell.scenes.spec import Scene
from shear_cell.statistics import SlipEvents

__all__ = [
    "ENCODER_TOPIC",
    "AnalysisResults",
    "EventStatistics",
    "Stages",
    "analyze_arrays",
    "analyze_bag",
    "analyze_chunks",
    "analyze_simulated",
    "flatten_scene",
    "write_results_json",
]

#: the encoder's contract topic, relative: resolved under the bag's namespace (``BagReader.resolve``)
ENCODER_TOPIC = "encoder/joint_states"
Chunks = Iterable[tuple[np.ndarray, np.ndarray, np.ndarray]]
BootstrapAnalyse = Callable[[Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]], int, float, dict[str, float]],
                            GridFit]


@dataclass(frozen=True)
class Stages:
    """One typed result per stage."""

    correlation: CorrelationResult
    torque: TorqueResult
    sum_variable: SumVariableResult
    friction: FrictionResult
    landscape: LandscapeResult
    events: EventsResult
    velocity: VelocityResult


@dataclass(frozen=True)
class AnalysisResults:
    """Everything the analysis computes; :meth:`to_flat` gives the results.json keys.

    Attributes
    ----------
    options : AnalysisOptions
    record : RecordInfo
        Constants, sample counts and spans of the record.
    grid : AngleSeries
        Torque and velocity on the plate-angle grid.
    plan : BlockPlan
        The plate-angle blocks of every uncertainty.
    stages : Stages
        The stages' results (estimates with uncertainties and validity).
    stationary_phi, stationary_tau : ndarray
        Plate angle (rad) and torque (N m) at the stationary points of velocity.
    scene : dict
        Flat ``scene.*`` entries of the bag's scene.
    notes : tuple of str
        What was skipped or adjusted, in words.
    recorded_torque : TorqueSummary or None
        Summary of a recorded torque topic.

    The remaining properties (``torque``, ``friction``, ``spectrum``, ...) are
    views of the raw fits and histograms for figures; the reported numbers,
    with their uncertainties, are in ``stages`` and :meth:`to_flat`.
    """

    options: AnalysisOptions
    record: RecordInfo
    grid: AngleSeries
    plan: BlockPlan
    stages: Stages
    stationary_phi: np.ndarray
    stationary_tau: np.ndarray
    scene: dict[str, Any] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    recorded_torque: TorqueSummary | None = None

    # ---- results.json -----------------------------------------------------------------------------------

    def to_flat(self) -> dict[str, Any]:
        """Dotted keys (SI units) as written to results.json; NaN where not computable (written null)."""
        st = self.stages
        out: dict[str, Any] = {}
        for part in (st.torque, st.correlation, st.sum_variable, st.friction, st.landscape, st.events, st.velocity):
            out.update(part.flat())
        rec, plan = self.record, self.plan
        out.update({"analysis.kappa": rec.kappa, "analysis.inertia": rec.inertia, "analysis.rate": rec.rate,
                    "analysis.samples": rec.n_samples, "analysis.duration": rec.duration,
                    "analysis.grid_points": len(self.grid),
                    "record.angle_span": rec.angle_span, "record.phi_c": plan.phi_c,
                    "record.correlation_angles": plan.correlation_angles, "record.blocks": plan.count,
                    "record.block_length": plan.length, "validity.record": plan.validity.as_dict(),
                    "uncertainty.seed": plan.seed, "uncertainty.replicates": plan.replicates,
                    "uncertainty.confidence": plan.confidence})
        for k, v in asdict(self.options).items():
            out[f"options.{k}"] = list(v) if isinstance(v, tuple) else v
        rt = self.recorded_torque
        if rt is not None:
            out.update(rt.flat())
        out.update(self.scene)
        out["notes"] = list(self.notes)
        return out

    # ---- views for figures (raw fits and series) --------------------------------------------------------

    @property
    def kappa(self) -> float:
        """Spring stiffness used (N m/rad)."""
        return self.record.kappa

    @property
    def inertia(self) -> float:
        """Moment of inertia used (kg m^2)."""
        return self.record.inertia

    @property
    def rate(self) -> float:
        """Encoder rate (Hz)."""
        return self.record.rate

    @property
    def velocity_threshold(self) -> float:
        """Slip threshold (rad/s)."""
        return self.record.velocity_threshold

    @property
    def n_samples(self) -> int:
        """Encoder samples analysed."""
        return self.record.n_samples

    @property
    def duration(self) -> float:
        """Record duration (s)."""
        return self.record.duration

    @property
    def grid_phi(self) -> np.ndarray:
        """Grid angles (rad), computed at each call (``AngleSeries.phi``)."""
        return self.grid.phi

    @property
    def grid_tau(self) -> np.ndarray:
        """Torque on the grid (N m)."""
        return self.grid.tau

    @property
    def grid_v(self) -> np.ndarray:
        """Velocity on the grid (rad/s)."""
        return self.grid.v

    @property
    def grid_tau_s(self) -> np.ndarray | None:
        """tau_s on the grid (N m)."""
        return self.stages.landscape.tau_s

    @property
    def torque(self) -> TorquePDF | None:
        """Histogram and raw Gamma fit of the grid torque."""
        return self.stages.torque.global_.pdf

    @property
    def at_detachment(self) -> TorquePDF | None:
        """Histogram and raw Gamma fit of the torque at detachment."""
        return self.stages.torque.at_detachment.pdf

    @property
    def at_stationary(self) -> TorquePDF | None:
        """Histogram and raw Gamma fit of the torque at stationary points."""
        return self.stages.torque.at_stationary.pdf

    @property
    def autocorrelation(self) -> AutocorrelationFit | None:
        """The grid torque's autocorrelation and exponential fit."""
        return self.stages.correlation.fit

    @property
    def tau_s_autocorrelation(self) -> AutocorrelationFit | None:
        """tau_s's autocorrelation fit."""
        return self.stages.landscape.autocorrelation

    @property
    def sum_variable(self) -> SumVariable | None:
        """Standardized Z_M samples and shapes."""
        return self.stages.sum_variable.data

    @property
    def friction(self) -> FrictionFit | None:
        """The friction fit tau_s was formed with (raw)."""
        return self.stages.friction.tau_d_fit

    @property
    def friction_binned(self) -> FrictionFit | None:
        """The raw binned fit."""
        return self.stages.friction.binned_fit

    @property
    def likelihood(self) -> LikelihoodFit | None:
        """The raw likelihood fit (bias-corrected when the correction ran)."""
        return self.stages.friction.likelihood_fit

    @property
    def bias_correction(self) -> BiasCorrection | None:
        """The bootstrap bias correction, when it ran."""
        return self.stages.friction.bias_correction

    @property
    def spectrum(self) -> SpectrumFit | None:
        """tau_s spectrum and its raw fit."""
        return self.stages.landscape.spectrum

    @property
    def events(self) -> SlipEvents:
        """Slip events."""
        return self.stages.events.events

    @property
    def durations(self) -> EventStatistics | None:
        """Duration statistics (s); None without events."""
        d = self.stages.events.durations
        return d if d.edges.size else None

    @property
    def sizes(self) -> EventStatistics | None:
        """Size statistics (rad); None without events."""
        d = self.stages.events.sizes
        return d if d.edges.size else None

    @property
    def velocity(self) -> VelocityPDF | None:
        """Velocity histogram of the moving samples."""
        return self.stages.velocity.pdf

    @property
    def velocity_mean(self) -> float:
        """Mean plate velocity (rad/s), plate travel / duration of the whole record (see velocity.mean for
        the estimate with its uncertainty)."""
        rec = self.record
        return rec.angle_span / rec.duration if rec.duration > 0 else math.nan


# ---- orchestration -----------------------------------------------------------------------------------------

def _accumulator(kappa: float, inertia: float, rate: float, thr: float, opts: AnalysisOptions) -> Accumulator:
    edges = np.geomspace(max(thr, 1e-9), opts.friction_v_max, opts.friction_bins + 1)
    fstep = opts.friction_grid_step if opts.friction_method == "likelihood" else None
    return Accumulator(kappa, inertia, rate, thr, opts, fstep, edges,
                       stretch_events=mean_velocity_events(opts.min_events))


def _point_phi_c(x: np.ndarray, step: float, opts: AnalysisOptions) -> tuple[AutocorrelationFit | None, str]:
    """The correlation fit of ``x`` and, when there is none, why."""
    try:
        return correlation_point(x, step, opts), ""
    except AnalysisError as err:
        return None, str(err)


def _bootstrap_analysis(rec: RecordInfo, opts: AnalysisOptions) -> BootstrapAnalyse:
    """The record stage and the likelihood on a bootstrap record (same constants, threshold, grid multiple)."""

    def analyse(chunks: Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]], m: int, factor: float,
                start: dict[str, float]) -> GridFit:
        b = _accumulator(rec.kappa, rec.inertia, rec.rate, rec.velocity_threshold, opts)
        for t, theta_d, phi in chunks:
            b.push(np.asarray(t, dtype=float), np.asarray(theta_d, dtype=float), np.asarray(phi, dtype=float))
        b.finish()
        n = math.ceil(factor * opts.friction_max_points)
        bt, bv, bphi = b.friction_grid(m, n)    # the points the fit reads: every m-th, the first n
        data = LikelihoodData(bt, bv, bphi, opts.friction_grid_step, stride=m, max_points=n,
                              v_max_all=b.friction_v_max)
        b.release_friction_grid()
        if bt.size == 0:
            raise AnalysisError("bootstrap record: no grid points")
        return fit_likelihood_grid(data, inertia=rec.inertia, threshold=rec.velocity_threshold, opts=opts, m=m,
                                   max_points=n, start=start)

    return analyse


def _finalize(acc: Accumulator, opts: AnalysisOptions, scene: dict[str, Any], seed: int | None,
              bias_corrector: BootstrapCorrector | None) -> AnalysisResults:
    """Point estimates that size the blocks first (phi_c of tau and of tau_s), then every stage."""
    notes: list[str] = []
    release_free_heap()   # what the record's chunks freed (shear_cell.analysis.heap); again once buffers are dropped
    rec, grid, events = acc.record(), acc.series(), acc.slip_events()
    landscape_law, friction_law = scene.get("scene.landscape.law"), scene.get("scene.friction.law")
    # 1. point estimates: correlation of the torque, friction fits (values), tau_s and its correlation
    point, why = _point_phi_c(grid.tau, grid.step, opts)
    release_free_heap()   # after every stage: what its temporaries freed would stay resident under the next
    if point is None:
        notes.append(f"autocorrelation: {why} (plate moved {rec.angle_span:.3g} rad)")
    bins = acc.binned(opts.friction_min_count)
    # the likelihood fits every m-th point of its grid, the first friction_max_points: only those are read back
    fstride = smoothing_multiple(grid.v, opts.friction_grid_step, rate=rec.rate, window=opts.window)
    ftau, fv, fphi0 = acc.friction_grid(fstride, opts.friction_max_points)
    lik_data = LikelihoodData(ftau, fv, fphi0, opts.friction_grid_step, stride=fstride,
                              max_points=opts.friction_max_points, v_max_all=acc.friction_v_max) if ftau.size else None
    fpoint = friction_point(bins, grid.v, lik_data, n_events=len(events), inertia=rec.inertia, rate=rec.rate,
                            threshold=rec.velocity_threshold, window=opts.window, opts=opts,
                            landscape_law=landscape_law, bias_corrector=bias_corrector, duration=rec.duration,
                            bootstrap_analyse=_bootstrap_analysis(rec, opts))
    release_free_heap()
    tau_d = fpoint.tau_d_fit(bins, lik_data.v_max if lik_data is not None else 0.0, landscape_law)
    point_s = _point_phi_c(grid.tau - tau_d.tau_d(grid.v), grid.step, opts)[0] if tau_d is not None else None
    release_free_heap()
    # 2. the blocks: several of the longest correlation angle measured
    phis = [p.phi_c for p in (point, point_s) if p is not None and p.phi_c > 0]
    lo, hi = (grid.angle(0), grid.angle(-1)) if len(grid) else (rec.phi_first, rec.phi_first)
    useed = opts.uncertainty_seed if opts.uncertainty_seed is not None else (seed if seed is not None else 0)
    plan = plan_for(lo, hi, max(phis) if phis else math.nan, opts, int(useed))
    if not plan.resolved and plan.validity.reason:
        notes.append(f"uncertainties: {plan.validity.reason}")
    # 3. every stage with its uncertainties; first the two that use the likelihood grid and the base-block
    # sums (the stages are independent: the bootstrap weights are the plan's), so that those buffers are
    # freed before the correlation's and the spectrum's lag sums
    base = acc.base_blocks()
    fric = run_friction(fpoint, bins, base, plan, grid_tau=grid.tau, grid_v=grid.v, lik_data=lik_data,
                        inertia=rec.inertia, opts=opts, landscape_law=landscape_law, friction_law=friction_law)
    release_free_heap()
    try:
        vpdf: VelocityPDF | None = acc.velocity_pdf()
    except AnalysisError as err:
        vpdf = None
        notes.append(f"velocity: {err}")
    vel = run_velocity(vpdf, grid, acc.stretch_series(), events, base, plan, kappa=rec.kappa,
                       confidence=opts.confidence, min_events=opts.min_events)
    del lik_data, ftau, fv, base
    acc.release_friction_grid()
    acc.release_base_blocks()
    acc.release_stretch_series()
    release_free_heap()
    # then the landscape, the stage with the largest working set (the spectrum's replicate batches), before
    # the others' results (the correlation's replicate tables, the torque PDFs) are held
    land = run_landscape(grid.tau, grid.v, grid.step, fric.tau_d_fit, plan, opts, opts, rate=rec.rate,
                         window=opts.window, polyorder=opts.polyorder)
    release_free_heap()
    corr = run_correlation(grid.tau, grid.step, plan, opts, point) if point is not None else \
        CorrelationResult.failed("fit_failed", f"autocorrelation: {why}")
    release_free_heap()
    st_phi, st_tau = acc.stationary()
    torque = run_torque(grid.phi, grid.tau, events.phi_start, events.tau_start, st_phi, st_tau, plan, opts)
    release_free_heap()
    sumvar = run_sum_variable(grid.tau, grid.step, plan, corr, opts)
    release_free_heap()
    ev = run_events(events, plan, opts, release_threshold=rec.release_threshold,
                    sample_period=1.0 / rec.rate if rec.rate > 0 else math.nan)
    notes += ([sumvar.note] if sumvar.note else []) + list(fric.notes) + list(land.notes)
    stages = Stages(corr, torque, sumvar, fric, land, ev, vel)
    return AnalysisResults(opts, rec, grid, plan, stages, st_phi, st_tau, scene, tuple(notes))


def analyze_chunks(chunks: Chunks, *, kappa: float, inertia: float, rate: float,
                   options: AnalysisOptions | None = None, resolution: float | None = None,
                   scene: dict[str, Any] | None = None, progress: Callable[[int], None] | None = None,
                   bias_corrector: BootstrapCorrector | None = None, seed: int | None = None) -> AnalysisResults:
    """Analyse encoder samples given as chunks ``(t, theta_d, phi)`` (s, rad, rad).

    Parameters
    ----------
    chunks : iterable of (t, theta_d, phi)
        Encoder samples in time order.
    kappa : float
        Spring stiffness (N m/rad).
    inertia : float
        Moment of inertia (kg m^2).
    rate : float
        Encoder sample rate (Hz).
    options : AnalysisOptions, optional
    resolution : float, optional
        Encoder resolution (rad), for the automatic velocity threshold.
    scene : dict, optional
        Flat ``scene.*`` entries copied into the results (``scene.landscape.law``
        and ``scene.friction.law`` gate the likelihood, ``scene.seed`` seeds the bootstrap).
    progress : callable, optional
        Called with the number of samples processed so far.
    bias_corrector : BootstrapCorrector, optional
        Corrects the likelihood fit by a parametric bootstrap of the
        generative model (``shear_cell.analysis.bootstrap``); None: no correction.
    seed : int, optional
        Seed of the uncertainty bootstrap (default ``options.uncertainty_seed``,
        else ``scene.seed``, else 0).

    Raises
    ------
    ParameterError
        No velocity threshold and no resolution to derive it.
    AnalysisError
        Fewer samples than the estimator window.
    """
    opts = options or AnalysisOptions()
    thr = slip_threshold(opts, resolution, rate)
    acc = _accumulator(kappa, inertia, rate, thr, opts)
    for t, theta_d, phi in chunks:
        acc.push(np.asarray(t, dtype=float), np.asarray(theta_d, dtype=float), np.asarray(phi, dtype=float))
        if progress is not None:
            progress(acc.n)
    if acc.n < opts.window:
        raise AnalysisError(f"{acc.n} encoder samples, fewer than the estimator window ({opts.window})")
    acc.finish()
    sc = scene or {}
    s = seed if seed is not None else sc.get("scene.seed")
    return _finalize(acc, opts, sc, s if isinstance(s, int) else None, bias_corrector)


def analyze_arrays(t: np.ndarray, theta_d: np.ndarray, phi: np.ndarray, *, kappa: float, inertia: float,
                   rate: float | None = None, options: AnalysisOptions | None = None,
                   resolution: float | None = None, chunk_size: int = 100_000,
                   bias_corrector: BootstrapCorrector | None = None, seed: int | None = None) -> AnalysisResults:
    """Analyse encoder arrays (s, rad, rad) in memory; same code path as :func:`analyze_bag`.

    ``rate`` defaults to ``(n - 1) / (t[-1] - t[0])``. Arrays carry no scene:
    pass ``bias_corrector=BootstrapCorrector(scene, seed, simulate=...)`` for
    the bootstrap bias correction of the likelihood fit (see :func:`analyze_chunks`).
    """
    t = np.asarray(t, dtype=float)
    theta_d = np.asarray(theta_d, dtype=float)
    phi = np.asarray(phi, dtype=float)
    if not (t.ndim == 1 and t.shape == theta_d.shape == phi.shape):
        raise ParameterError("t/theta_d/phi", (t.shape, theta_d.shape, phi.shape), "1-D arrays of equal length")
    if t.size < 2:
        raise AnalysisError("need at least 2 samples")
    if rate is None:
        span = float(t[-1] - t[0])
        if not span > 0:
            raise ParameterError("t", f"time span {span} s", "increasing sample times (or pass rate)")
        rate = (t.size - 1) / span

    def gen() -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        for i in range(0, t.size, chunk_size):
            yield t[i:i + chunk_size], theta_d[i:i + chunk_size], phi[i:i + chunk_size]

    return analyze_chunks(gen(), kappa=kappa, inertia=inertia, rate=float(rate), options=options,
                          resolution=resolution, bias_corrector=bias_corrector, seed=seed)


def _joint_columns(names: tuple[str, ...], joints: tuple[str, str], topic: str) -> tuple[int, int]:
    """Columns of the motor and plate joints, by name.

    Raises
    ------
    ParameterError
        A joint name the topic does not have (naming the joints found), or fewer than 2 joints.
    """
    if len(names) < 2:
        raise ParameterError("analysis.joints", ",".join(joints),
                             f"a JointState with a motor and a plate joint; {topic} has {len(names)} joint(s) "
                             f"{list(names)}")
    missing = [j for j in joints if j not in names]
    if missing:
        raise ParameterError("analysis.joints", ",".join(joints),
                             f"joint names of {topic}: {', '.join(names)} (e.g. --joints {names[0]},{names[1]})")
    return names.index(joints[0]), names.index(joints[1])


def _missing_constants(opts: AnalysisOptions, scene: Any) -> list[str]:
    """The constants neither in the options nor in the bag's scene, as ``--set`` items to give."""
    need = []
    if opts.kappa is None and scene is None:
        need.append("kappa=0.36")
    if opts.inertia is None and scene is None:
        need.append("inertia=0.01")
    if opts.velocity_threshold is None and opts.resolution is None and scene is None:
        need.append("resolution=3e-5")
    return need


def analyze_bag(path: str | Path, *, options: AnalysisOptions | None = None, encoder_topic: str = ENCODER_TOPIC,
                joints: tuple[str, str] = ("motor", "plate"), torque_topic: str | None = None,
                progress: Callable[[int, int], None] | None = None,
                simulate: Simulate | None = None) -> AnalysisResults:
    """Analyse a rosbag2 bag (MCAP or sqlite3) from its encoder JointState topic.

    Parameters
    ----------
    path : str or Path
        Bag directory.
    options : AnalysisOptions, optional
        kappa, inertia, rate and resolution default to the bag's scene.
    encoder_topic : str
        sensor_msgs/JointState topic with motor and plate angles (rad). A
        relative name (the default ``encoder/joint_states``) resolves under
        the bag's namespace (``BagReader.namespace``: a bag recorded from
        ``bringup --namespace cell2`` gives ``/cell2/encoder/joint_states``);
        an absolute name is used as it is.
    joints : (str, str)
        Joint names of the motor and plate angle.
    torque_topic : str, optional
        geometry_msgs/WrenchStamped topic of a recorded torque (e.g. the
        torque_estimator node's ``torque/estimate``; a relative name resolves
        as ``encoder_topic``): summarized as ``recorded_torque.*``. A bag with this topic and no encoder topic
        gives the torque summary only.
    progress : callable, optional
        ``progress(done, total)`` in messages.
    simulate : callable, optional
        ``simulate(scene, seed, duration)`` -> (ground truth, encoder samples)
        chunks for the likelihood's bootstrap bias correction
        (``shear_cell.offline.simulate_encoder``; the analysis does not import
        the simulator). Without it the friction likelihood is not
        bias-corrected and ``notes`` says so, as for a bag without a scene.

    Raises
    ------
    BagError
        Unreadable bag or missing topic.
    ParameterError
        Constants neither in the options nor in the bag's scene (all of them
        named at once, with ``--set`` examples); unknown joint names; a topic
        of another message type; sample times that do not increase.
    """
    opts = options or AnalysisOptions()
    with BagReader(path) as bag:
        scene = bag.scene
        flat_scene = flatten_scene(scene, bag.seed)
        recorded = None
        encoder_topic = bag.resolve(encoder_topic)
        if torque_topic is not None:
            torque_topic = bag.resolve(torque_topic)
            recorded = summarize_torque_chunks(
                (ch["torque_z"] for ch in bag.iter_chunks(torque_topic, chunk_size=opts.chunk_size)), torque_topic)
            if encoder_topic not in bag.topics:
                return _torque_only(opts, recorded, flat_scene, encoder_topic, bag.seed)
        kind = bag.topics.get(encoder_topic)
        if kind is not None and kind != msgs.JOINT_STATE:
            raise ParameterError("analysis.encoder_topic", encoder_topic,
                                 f"a {msgs.JOINT_STATE} topic; {encoder_topic} carries {kind}")
        need = _missing_constants(opts, scene)
        if need:
            raise ParameterError("analysis." + "/".join(n.split("=")[0] for n in need), None,
                                 "values the bag does not carry (it has no scene): give them all, e.g. "
                                 + " ".join(f"--set {n}" for n in need))
        kappa = opts.kappa if opts.kappa is not None else scene.spring.kappa  # type: ignore[union-attr]
        inertia = opts.inertia if opts.inertia is not None else scene.plate.inertia  # type: ignore[union-attr]
        resolution = opts.resolution if opts.resolution is not None else (
            scene.encoder.resolution if scene else None)
        total = bag.message_count(encoder_topic)
        chunks = bag.iter_chunks(encoder_topic, chunk_size=opts.chunk_size)
        first = next(chunks, None)
        if first is None:
            raise AnalysisError(f"{path}: topic {encoder_topic} has no messages")
        rate = opts.rate if opts.rate is not None else (scene.encoder.rate if scene else None)
        if rate is None:
            dt = float(np.median(np.diff(first["t"]))) if len(first["t"]) > 1 else 0.0
            if not dt > 0:
                raise ParameterError("analysis.rate", None,
                                     f"the encoder rate (Hz): the stamps of {encoder_topic} do not increase "
                                     "(duplicated messages?); give it with --set rate=1000")
            rate = 1.0 / dt
        i_m, i_p = _joint_columns(tuple(first.get("names", ())), joints, encoder_topic)
        head = [first]   # handed over to gen(), so that the first chunk is not held for the whole analysis
        del first

        def gen() -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
            # chain, not (first, *chunks): unpacking would decode the whole topic into memory before the first
            # chunk is analysed (memory growing with the bag's length)
            for ch in itertools.chain((head.pop(),), chunks):
                yield ch["t"], ch["position"][:, i_m], ch["position"][:, i_p]
            # every sample read: close the bag now, not after the stages (the reader's index of the bag's
            # chunks grows with its length)
            bag.close()

        cb = (lambda n: progress(n, total)) if progress is not None else None
        no_simulate = opts.friction_bias_correction == "bootstrap" and scene is not None and simulate is None
        corrector = corrector_for(scene, bag.seed, opts, simulate)
        res = analyze_chunks(gen(), kappa=float(kappa), inertia=float(inertia), rate=float(rate), options=opts,
                             resolution=resolution, scene=flat_scene, progress=cb, bias_corrector=corrector,
                             seed=bag.seed)
        if opts.friction_bias_correction == "bootstrap" and scene is None and res.likelihood is not None:
            note = "friction likelihood: no bias correction (the bag carries no scene to simulate the bootstrap from)"
            res = replace(res, notes=(*res.notes, note))
        if no_simulate and res.likelihood is not None:
            note = ("friction likelihood: no bias correction (no simulate callable given: "
                    "analyze_bag(..., simulate=shear_cell.offline.simulate_encoder))")
            res = replace(res, notes=(*res.notes, note))
        return replace(res, recorded_torque=recorded) if recorded is not None else res


def analyze_simulated(scene: Scene, seed: int, duration: float, *, simulate: Simulate,
                      options: AnalysisOptions | None = None,
                      progress: Callable[[int], None] | None = None) -> AnalysisResults:
    """Simulate ``scene`` in memory and analyse its encoder samples as :func:`analyze_bag` would its bag.

    ``simulate(scene, seed, duration)`` yields (ground truth, encoder
    samples) chunks, e.g. ``shear_cell.offline.simulate_encoder`` (the
    samples the bag would record, without the bag). The scene is known, so
    it gates the likelihood and seeds the bias correction and the bootstrap
    as for a bag that carries it.
    """
    opts = options or AnalysisOptions()
    samples: Chunks = ((s.t, s.theta_d, s.phi) for _, s in simulate(scene, seed, duration))
    return analyze_chunks(samples, kappa=scene.spring.kappa, inertia=scene.plate.inertia, rate=scene.encoder.rate,
                          options=opts, resolution=scene.encoder.resolution, scene=flatten_scene(scene, seed),
                          progress=progress, bias_corrector=corrector_for(scene, seed, opts, simulate), seed=seed)


def _torque_only(opts: AnalysisOptions, recorded: TorqueSummary, scene: dict[str, Any], encoder_topic: str,
                 seed: int | None) -> AnalysisResults:
    """Results of a bag with a torque topic and no encoder topic: every estimate ``no_data``."""
    acc = _accumulator(1.0, 0.0, 1.0, 1.0, opts)
    res = _finalize(acc, opts, scene, seed, None)
    nan = math.nan
    rec = RecordInfo(nan, nan, nan, nan, nan, recorded.n, nan, nan, nan)
    return replace(res, record=rec, recorded_torque=recorded,
                   notes=(f"no encoder topic {encoder_topic}: only the recorded torque is summarized",))


def flatten_scene(scene: Any, seed: int | None) -> dict[str, Any]:
    """``scene.<section>.<key>`` entries of a scene (and ``scene.seed``); {} for None."""
    if scene is None:
        return {}
    out: dict[str, Any] = {}

    def walk(prefix: str, obj: Any) -> None:
        if is_dataclass(obj) and not isinstance(obj, type):
            for k, v in asdict(obj).items():
                walk(f"{prefix}.{k}", v)
        elif isinstance(obj, dict):
            for k, v in obj.items():
                walk(f"{prefix}.{k}", v)
        else:
            out[prefix] = list(obj) if isinstance(obj, tuple) else obj

    walk("scene", scene)
    out["scene.seed"] = seed
    return out


#: old private name, still used by cli/demo.py (A2): remove once it calls flatten_scene
_flatten_scene = flatten_scene


def _jsonable(x: Any) -> Any:
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return _jsonable(x.item())
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    return x


def write_results_json(results: AnalysisResults, path: str | Path) -> Path:
    """Write the flat dotted-key results (NaN written as null) and return the path."""
    p = Path(path)
    p.write_text(json.dumps(_jsonable(results.to_flat()), indent=1, sort_keys=True) + "\n")
    return p
