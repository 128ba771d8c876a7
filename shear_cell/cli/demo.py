"""``shear-cell demo``: the main job, end to end, with numbers that mean something.

Two records of the same scene, analysed with the same code:

1. **the node graph** (``shear-cell bringup``: motor, plate_sim, encoder,
   torque_estimator, statistics, recorder as separate processes) for
   ``--duration`` simulated seconds -> a rosbag2 bag -> the offline analysis.
   It shows that the graph works and that the live statistics agree with
   the offline ones on the same bag (same torque estimate, same slip events,
   same rolling moments: :func:`live_vs_offline`). A few correlation angles
   long, its landscape statistics are reported as not resolved.
2. **a long offline record** (``shear_cell.offline.simulate_encoder``: the
   same simulator and encoder model, in memory, no bag) for
   ``--long-duration`` simulated seconds, analysed as it is simulated
   (memory flat), in a worker process that runs alongside stage 1. Its
   encoder and ground truth are sampled at ``--long-rate`` (200 Hz by
   default; the experiment resamples to 10 ms, physics.md), with the torque
   estimator's window scaled to the same smoothing time as the graph's
   (:func:`window_for`). At the default 20 000 s the ``paper`` scene sweeps
   100 rad, 100 correlation angles: it supports the landscape and
   correlation statistics.

What each record supports is read off its validity records
(:func:`supports`) and said in the report and on stdout. Writes
``DIR/bag/`` (the graph's bag) and ``DIR/report/``: ``results.json``
(``{"records": {"graph": ..., "long": ...}, "demo": ...}``, each record the
flat results of ``shear-cell analyze``), ``report.html`` and the PNGs; a
line every few seconds while it runs, and the summary, go to stdout.
"""
from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from shear_cell.errors import ParameterError
from shear_cell.progress import Heartbeat

if TYPE_CHECKING:
    import numpy as np

    from shear_cell.analysis.pipeline import AnalysisResults
    from shear_cell.analysis.report import Table, Trace

__all__ = ["DEFAULT_ANALYSIS", "DEFAULT_GRAPH_DURATION", "DEFAULT_LONG_DURATION", "DEFAULT_LONG_RATE",
           "SMOOTHING_TIME", "live_vs_offline", "register", "run", "supports", "window_for"]

#: Simulated seconds of the node-graph record: about 1.2 rad and 65-90 slips on ``paper``.
DEFAULT_GRAPH_DURATION = 300.0
#: Simulated seconds of the long offline record: 100 rad at omega_D = 0.005 rad/s (paper).
DEFAULT_LONG_DURATION = 20_000.0
#: Encoder and ground-truth rate of the long record (Hz).
DEFAULT_LONG_RATE = 200.0
#: Smoothing time of the torque estimator (s): the graph's 51 samples at 1 kHz.
SMOOTHING_TIME = 0.051
#: Seconds of each record kept in time for the velocity-vs-time figure.
TRACE_SECONDS = 300.0
#: Analysis options of the demo before the caller's ``--analysis-set`` items (which win): the friction
#: likelihood's bootstrap bias correction costs one more simulation of each record (the long record's
#: doubles its cost) and is off; ``--analysis-set friction_bias_correction=bootstrap`` switches it on.
DEFAULT_ANALYSIS: tuple[str, ...] = ("friction_bias_correction=none",)


def register(subparsers: Any) -> None:
    """Add the ``demo`` verb."""
    p = subparsers.add_parser(
        "demo", help="run the main job: node graph -> bag -> analysis, plus a long offline record",
        description="Bring up the node graph on a scene and record a bag (the graph works, live vs offline "
                    "statistics, event statistics), simulate a long record of the same scene offline "
                    "(landscape and correlation statistics), analyse both and write one report.")
    p.add_argument("--scene", default="paper", help="scene name or YAML path (default: %(default)s)")
    p.add_argument("--duration", type=float, default=DEFAULT_GRAPH_DURATION, metavar="SIM_SECONDS",
                   help="simulated time of the node-graph record (s) (default: %(default)s)")
    p.add_argument("--long-duration", type=float, default=DEFAULT_LONG_DURATION, metavar="SIM_SECONDS",
                   help="simulated time of the long offline record (s); 0 = none (default: %(default)s)")
    p.add_argument("--long-rate", type=float, default=DEFAULT_LONG_RATE, metavar="HZ",
                   help="encoder and ground-truth rate of the long record (default: %(default)s)")
    p.add_argument("--real-time-factor", type=float, default=0.0, metavar="R",
                   help="simulated seconds per wall second of the graph; 0 = as fast as the graph keeps up "
                        "without losing messages (default: %(default)s)")
    p.add_argument("--seed", type=int, default=1, help="simulation seed of both records (default: %(default)s)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="scene override for both records (repeatable)")
    p.add_argument("--analysis-set", dest="analysis", action="append", default=[], metavar="OPTION=VALUE",
                   help="analysis option for both records, e.g. friction_bias_correction=none (repeatable)")
    p.add_argument("--progress-interval", type=float, default=5.0, metavar="WALL_SECONDS",
                   help="seconds between progress lines (default: %(default)s)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output directory (default: out/demo_<UTC time>); holds bag/ and report/")
    p.set_defaults(func=run)


def window_for(rate: float) -> int:
    """Savitzky-Golay window (odd, >= 5 samples) of :data:`SMOOTHING_TIME` at ``rate`` Hz."""
    n = round(SMOOTHING_TIME * rate)
    return max(5, n if n % 2 == 1 else n + 1)


# --------------------------------------------------------------------------- progress lines
def _dir_megabytes(path: Path) -> float:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file()) / 1e6 if path.exists() else 0.0


# --------------------------------------------------------------------------- the records
@dataclass(frozen=True)
class Record:
    """One analysed record of the demo."""

    name: str
    title: str
    results: AnalysisResults
    trace: Trace | None
    supports: tuple[str, ...]
    tables: tuple[Table, ...] = ()


def _analysis_options(items: list[str], rate: float) -> Any:
    from shear_cell.analysis.options import options_from_mapping, parse_option_items  # noqa: PLC0415

    data = {"window": window_for(rate)}
    data.update(parse_option_items([*DEFAULT_ANALYSIS, *items], flag="--analysis-set"))
    return options_from_mapping(data)


def _graph_record(bag: Path, opts: Any, interval: float) -> Record:
    """Analyse the graph's bag and compare the live statistics with the offline ones."""
    from shear_cell.analysis.pipeline import ENCODER_TOPIC, analyze_bag  # noqa: PLC0415
    from shear_cell.analysis.report import trace_from_samples  # noqa: PLC0415
    from shear_cell.offline import simulate_encoder  # noqa: PLC0415
    from shear_cell.recording.reader import BagReader  # noqa: PLC0415

    done = [0, 1]

    def progress(n: int, total: int) -> None:
        done[:] = [n, max(total, 1)]

    with Heartbeat("analysis of the graph record", interval,
                   lambda: f"{done[0]} / {done[1]} encoder samples"):
        res = analyze_bag(bag, options=opts, progress=progress, simulate=simulate_encoder)
        with BagReader(bag) as reader:
            enc = reader.read_all(reader.resolve(ENCODER_TOPIC))
            names = tuple(enc.get("names", ()))
            i_m, i_p = (names.index("motor"), names.index("plate")) if {"motor", "plate"} <= set(names) else (0, 1)
            t, theta_d, phi = enc["t"], enc["position"][:, i_m], enc["position"][:, i_p]
            live = live_vs_offline(reader, res, opts, (t, theta_d, phi))
        first = t < t[0] + TRACE_SECONDS if t.size else t.astype(bool)
        trace = trace_from_samples(t[first], theta_d[first], phi[first], kappa=res.kappa, inertia=res.inertia,
                                   rate=res.rate, window=opts.window, polyorder=opts.polyorder)
    return Record("graph", "Record 1: the ROS 2 node graph (bringup -> bag)", res, trace,
                  supports("graph", res), live)


def _long_record(scene_name: str, overrides: list[str], seed: int, duration: float, rate: float,
                 items: list[str], interval: float) -> Record:
    """Simulate the long record in memory and analyse it as it is simulated."""
    import numpy as np  # noqa: PLC0415

    from shear_cell.analysis.report import trace_from_samples  # noqa: PLC0415
    from shear_cell.offline import simulate_encoder  # noqa: PLC0415
    from shear_cell.scenes import load_scene  # noqa: PLC0415

    scene = load_scene(scene_name, [*overrides, f"output.rate={rate!r}", f"encoder.rate={rate!r}"])
    opts = _analysis_options(items, rate)
    kept: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    state = {"t": 0.0, "stage": "simulating"}

    def chunks() -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        for _gt, enc in simulate_encoder(scene, seed, duration, chunk_duration=100.0):
            if enc.t.size and enc.t[0] < TRACE_SECONDS:
                kept.append((enc.t, enc.theta_d, enc.phi))
            state["t"] = float(enc.t[-1]) if enc.t.size else state["t"]
            yield enc.t, enc.theta_d, enc.phi
        state["stage"] = "fits and uncertainties" + (
            " and the bootstrap bias correction" if opts.friction_bias_correction == "bootstrap" else "")

    def detail() -> str:
        if state["stage"] == "simulating":
            return f"simulated and analysed {state['t']:.0f} / {duration:g} s"
        return str(state["stage"])

    with Heartbeat("long offline record", interval, detail):
        res = _analyze_scene_chunks(chunks(), scene, seed, opts)
        t, th, ph = (np.concatenate(c) for c in zip(*kept, strict=True))
        keep = t < TRACE_SECONDS
        trace = trace_from_samples(t[keep], th[keep], ph[keep], kappa=res.kappa, inertia=res.inertia,
                                   rate=res.rate, window=opts.window, polyorder=opts.polyorder)
    how = (f"Simulated offline in memory (the simulator, encoder model and seed of the graph's plate_sim and "
           f"encoder), sampled at {rate:g} Hz (the experiment resamples to 10 ms); torque-estimator window "
           f"{opts.window} samples, the smoothing time of the graph's 51 samples at 1 kHz.")
    return Record("long", f"Record 2: a long offline record of the same scene ({duration:g} s at {rate:g} Hz)",
                  res, trace, (how, *supports("long", res)))


def _analyze_scene_chunks(chunks: Iterator[Any], scene: Any, seed: int, opts: Any) -> AnalysisResults:
    """``analyze_chunks`` on a simulated record of ``scene``: its constants, scene entries and bootstrap."""
    from shear_cell.analysis import pipeline as pl  # noqa: PLC0415
    from shear_cell.analysis.bootstrap import corrector_for  # noqa: PLC0415
    from shear_cell.offline import simulate_encoder  # noqa: PLC0415

    corrector = corrector_for(scene, seed, opts, simulate_encoder)
    entries = pl.flatten_scene(scene, seed)
    res: AnalysisResults = pl.analyze_chunks(chunks, kappa=scene.spring.kappa, inertia=scene.plate.inertia,
                                             rate=scene.encoder.rate, options=opts,
                                             resolution=scene.encoder.resolution, scene=entries,
                                             bias_corrector=corrector, seed=seed)
    return res


# --------------------------------------------------------------------------- live vs offline
def _live_threshold(reader: Any) -> float:
    """The statistics node's slip threshold (rad/s) as it reported it on /diagnostics; NaN if absent."""
    found = math.nan
    if "/diagnostics" not in reader.topics:
        return found
    for chunk in reader.iter_chunks("/diagnostics"):
        for msg in chunk.get("messages", []):
            for status in msg.status:
                for kv in status.values:
                    if kv.key == "velocity threshold (rad/s)" and "statistics" in status.name:
                        try:   # "0.0033 (encoder noise floor: ...)"; a word ("waiting") before the scene
                            found = float(kv.value.split()[0])
                        except (ValueError, IndexError):
                            continue
    return found


def _moments(x: np.ndarray) -> tuple[float, float, float]:
    """Mean, population std and (biased) skewness, as the statistics node defines them."""
    m = float(x.mean())
    s = float(x.std())
    return m, s, float(((x - m) ** 3).mean() / s ** 3) if s > 0 else math.nan


def live_vs_offline(reader: Any, res: AnalysisResults, opts: Any,
                    encoder: tuple[np.ndarray, np.ndarray, np.ndarray]) -> tuple[Table, ...]:
    """The graph's live outputs against the same computations done offline on the same bag.

    - torque_estimator: ``/torque/estimate`` and ``/torque/plate_velocity``
      against the offline torque estimator run on the recorded encoder
      samples ``encoder`` = (t, theta_D, phi) (same code, same window),
      matched by stamp;
    - statistics, slip events: ``/statistics/slip_event`` against the slip
      detector re-run offline on the recorded live estimate at the node's
      threshold (from ``/diagnostics``), and the analysis' own event count at
      its threshold;
    - statistics, rolling moments: the last ``/statistics/torque_pdf``
      summary against the moments of the same window of the recorded estimate.
    """
    import numpy as np  # noqa: PLC0415

    from shear_cell.analysis.report import Table  # noqa: PLC0415
    from shear_cell.estimator import StreamingTorqueEstimator  # noqa: PLC0415
    from shear_cell.statistics import StreamingSlipDetector  # noqa: PLC0415
    from shear_cell.statistics.rolling import gamma_shape_from_log_ratio  # noqa: PLC0415

    topics = reader.topics
    t_est, t_vel, t_ev, t_pdf = (reader.resolve(n) for n in ("torque/estimate", "torque/plate_velocity",
                                                             "statistics/slip_event", "statistics/torque_pdf"))
    need = (t_est, t_vel)
    if not all(t in topics for t in need):
        return (Table("Live vs offline", ("check", "result"), (("topics", "the bag lacks " + ", ".join(
            t for t in need if t not in topics)),)),)
    est = StreamingTorqueEstimator(res.kappa, res.inertia, opts.window, opts.polyorder, res.rate)
    a = est.push(*encoder)
    b = est.flush()
    off_ns = np.rint(np.concatenate([a.t, b.t]) * 1e9).astype(np.int64)
    off_tau, off_v = np.concatenate([a.tau, b.tau]), np.concatenate([a.v, b.v])
    tq, vel = reader.read_all(t_est), reader.read_all(t_vel)
    _, i_live, i_off = np.intersect1d(tq["t_ns"], off_ns, return_indices=True)
    rows: list[tuple[str, str, str]] = []
    if i_live.size:
        dtau = float(np.abs(tq["torque_z"][i_live] - off_tau[i_off]).max())
        rows.append(("torque estimate tau (torque_estimator node vs offline estimator on the encoder)",
                     f"{i_live.size} of {tq['t_ns'].size} live / {off_ns.size} offline samples matched by stamp",
                     f"max |difference| {dtau:.2g} N m"))
    _, j_live, j_off = np.intersect1d(vel["t_ns"], off_ns, return_indices=True)
    if j_live.size:
        dv = float(np.abs(vel["angular_z"][j_live] - off_v[j_off]).max())
        rows.append(("plate velocity phi' (same)", f"{j_live.size} samples matched",
                     f"max |difference| {dv:.2g} rad/s"))
    live_ev = np.array([d[:5] for c in reader.iter_chunks(t_ev) for d in c["data"]]) \
        if t_ev in topics else np.empty((0, 5))
    thr = _live_threshold(reader)
    if math.isfinite(thr) and tq["t_ns"].size == vel["t_ns"].size and np.array_equal(tq["t_ns"], vel["t_ns"]):
        redo = StreamingSlipDetector(thr).push(tq["t"], vel["angular_x"], vel["angular_z"], tq["torque_z"])
        n = min(len(redo), len(live_ev))
        diff = (f"max |t_start difference| {float(np.abs(redo.t_start[:n] - live_ev[:n, 0]).max()):.2g} s, "
                f"max |duration difference| {float(np.abs(redo.duration[:n] - live_ev[:n, 1]).max()):.2g} s"
                if n else "no events to compare")
        what = f"slip events (statistics node vs the detector re-run on the recorded estimate, {thr:.3g} rad/s)"
        rows.append((what, f"{len(live_ev)} live, {len(redo)} offline", diff))
    rows.append(("slip events of the analysis (encoder, its own threshold)",
                 f"{len(res.events)} at {res.velocity_threshold:.3g} rad/s",
                 f"live node: {len(live_ev)} at {thr:.3g} rad/s" if math.isfinite(thr) else "live threshold unknown"))
    pdfs = [d for c in reader.iter_chunks(t_pdf) for d in c["data"]] \
        if t_pdf in topics else []
    if pdfs and tq["t_ns"].size:
        count, mean, std, skew, shape = (float(x) for x in pdfs[-1][-5:])
        period = 1_000_000_000  # statistics.publish_period (config/statistics.yaml): 1 s of simulated time
        mark = (int(tq["t_ns"][0]) // period + len(pdfs)) * period
        x = tq["torque_z"][tq["t_ns"] < mark][-int(count):]
        if x.size:
            m, s, k = _moments(x)
            r = float(gamma_shape_from_log_ratio(math.log(m) - float(np.log(x).mean()))) if (x > 0).all() else math.nan
            rows.append(("rolling torque moments (last /statistics/torque_pdf vs the same window offline)",
                         f"{int(count)} samples: mean {mean:.6g} / {m:.6g} N m, std {std:.4g} / {s:.4g} N m",
                         f"skewness {skew:.4g} / {k:.4g}, Gamma shape {shape:.4g} / {r:.4g}"))
    return (Table("Live statistics vs offline, on the same bag", ("what", "compared", "agreement"), tuple(rows),
                  "Live = what the nodes published during the run (recorded in the bag); offline = the same core "
                  "code run after the run on the recorded inputs."),)


# --------------------------------------------------------------------------- what each record supports
#: The landscape and correlation statistics (need many correlation angles), by results.json key.
LANDSCAPE_KEYS = {"torque.gamma_shape": "torque Gamma shape", "torque.skewness": "torque skewness",
                  "autocorrelation.phi_c": "phi_c", "sum_variable.measured_r": "r(M) of Z_M",
                  "stochastic_torque.D": "D (spectrum)", "stochastic_torque.a": "a (spectrum)",
                  "friction.tau0": "tau0", "friction.gamma": "gamma", "friction.omega0": "omega0"}
#: Event statistics, by results.json key.
EVENT_KEYS = {"events.duration.median": "median slip duration", "events.duration.peak_mode": "duration peak",
              "events.size.median": "median slip size", "events.duration.exponent": "duration power law"}


def _span(res: AnalysisResults) -> tuple[float, float]:
    """(angle swept in rad, correlation angles) of a record (as its report's record table says)."""
    from shear_cell.analysis.report import record_span  # noqa: PLC0415

    _, span, corr = record_span(res.to_flat())
    return span, corr


def _resolved(res: AnalysisResults, keys: dict[str, str]) -> tuple[list[str], list[str]]:
    """Names of the ``keys`` the results resolve, and of those they do not (with the validity code)."""
    from shear_cell.analysis.report import resolution  # noqa: PLC0415

    flat = res.to_flat()
    yes: list[str] = []
    no: list[str] = []
    for key, name in keys.items():
        if key not in flat:
            continue
        ok, code = resolution(flat, key)
        (yes if ok else no).append(name if ok else f"{name} ({code})")
    return yes, no


def _verdict(res: AnalysisResults, keys: dict[str, str], what: str) -> str:
    yes, no = _resolved(res, keys)
    if not no:
        return f"{what}: all resolved ({', '.join(yes)})."
    if not yes:
        return f"{what}: none resolved ({', '.join(no)})."
    return f"{what}: resolved {', '.join(yes)}; not resolved {', '.join(no)}."


def supports(name: str, res: AnalysisResults) -> tuple[str, ...]:
    """What a demo record supports, in sentences, from its results' validity records.

    The graph record (``name == "graph"``) shows that the graph works and
    that its live statistics agree with the offline ones; any record
    supports the landscape and event statistics its validity records
    resolve (physics.md: at least ~10 correlation angles).
    """
    span, corr = _span(res)
    length = f"{span:.3g} rad of plate angle = {corr:.3g} correlation angles, {len(res.events)} slip events"
    out = []
    if name == "graph":
        out.append("This record shows that the node graph works (six processes, every documented topic recorded "
                   "into the bag) and that the live torque estimate, slip events and rolling torque moments agree "
                   "with the same computations done offline (table 'Live statistics vs offline').")
    out.append(f"Length: {length} (most landscape statistics need at least ~10 correlation angles).")
    out.append(_verdict(res, LANDSCAPE_KEYS, "Landscape and correlation statistics"))
    out.append(_verdict(res, EVENT_KEYS, "Event statistics"))
    if getattr(res.options, "friction_bias_correction", None) == "none":
        out.append("The friction likelihood (friction.*, stochastic_torque.likelihood.*) is not bias-corrected "
                   "here: the bootstrap correction costs one more simulation of the record (--analysis-set "
                   "friction_bias_correction=bootstrap turns it on; its size: bench/README.md, recovery).")
    return tuple(out)


# --------------------------------------------------------------------------- the verb
def _check(args: argparse.Namespace) -> None:
    from shear_cell.seeds import check_seed  # noqa: PLC0415

    if not (math.isfinite(args.duration) and args.duration > 0):
        raise ParameterError("--duration", args.duration, "a simulated time > 0 (s)")
    if not (math.isfinite(args.long_duration) and args.long_duration >= 0):
        raise ParameterError("--long-duration", args.long_duration, "a simulated time >= 0 (s; 0 = no long record)")
    if not (math.isfinite(args.long_rate) and 10.0 <= args.long_rate <= 10_000.0):
        raise ParameterError("--long-rate", args.long_rate, "a sample rate in [10, 10000] Hz")
    if not (math.isfinite(args.progress_interval) and args.progress_interval >= 0):
        raise ParameterError("--progress-interval", args.progress_interval, "seconds >= 0 (0 = no progress lines)")
    check_seed(args.seed, "--seed")


def _print_record(rec: Record) -> None:
    from shear_cell.analysis.report import summary_lines  # noqa: PLC0415

    print(f"== {rec.title}")
    for s in rec.supports:
        print(f"  {s}")
    for t in rec.tables:
        print(f"  {t.title}:")
        for row in t.rows:
            print("    " + " | ".join(row))
    for line in summary_lines(rec.results):
        print(f"  {line}")


def _long_child(scene_name: str, overrides: list[str], seed: int, duration: float, rate: float,
                items: list[str], interval: float) -> tuple[Record, float]:
    """:func:`_long_record` in a worker process; returns the record and its wall time (s).

    Errors come back as AnalysisError with the message (an exception with
    its own constructor, like ParameterError, does not survive pickling).
    """
    from shear_cell.errors import AnalysisError, ShearCellError  # noqa: PLC0415

    t0 = time.monotonic()
    try:
        rec = _long_record(scene_name, overrides, seed, duration, rate, items, interval)
    except ShearCellError as err:
        raise AnalysisError(f"long offline record: {err}") from None
    return rec, time.monotonic() - t0


def run(args: argparse.Namespace) -> int:
    """Bring up and record, simulate the long record alongside, analyse both, write the report.

    The long offline record runs in a worker process from the start, in
    parallel with the node graph and the analysis of its bag (the graph
    leaves part of the 2 cores idle); returns the exit code.
    """
    import multiprocessing  # noqa: PLC0415

    from shear_cell.cli.main import build_parser  # noqa: PLC0415
    from shear_cell.scenes import load_scene  # noqa: PLC0415

    _check(args)
    # every input is checked before any work: the scene and overrides of both records, the analysis options
    scene = load_scene(args.scene, args.overrides)
    graph_opts = _analysis_options(args.analysis, scene.encoder.rate)
    if args.long_duration > 0:
        rate = repr(float(args.long_rate))
        load_scene(args.scene, [*args.overrides, f"output.rate={rate}", f"encoder.rate={rate}"])
        _analysis_options(args.analysis, args.long_rate)
    out = Path(args.out or Path("out") / time.strftime("demo_%Y%m%d_%H%M%S", time.gmtime())).resolve()
    bag = out / "bag"
    if bag.exists():
        raise ParameterError("--out", str(out), "a directory without a bag/ from an earlier run")
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.monotonic()
    timing: dict[str, float] = {}
    pool = multiprocessing.get_context("spawn").Pool(1) if args.long_duration > 0 else None
    try:
        pending = None
        if pool is not None:
            print(f"demo: long offline record ({args.long_duration:g} s of {args.scene!r} at {args.long_rate:g} Hz, "
                  "simulated and analysed in memory) runs in parallel with stages 1-2", flush=True)
            pending = pool.apply_async(_long_child, (args.scene, list(args.overrides), args.seed,
                                                     args.long_duration, args.long_rate, list(args.analysis),
                                                     args.progress_interval))
        bring = ["bringup", "--scene", args.scene, "--duration", repr(args.duration),
                 "--real-time-factor", repr(args.real_time_factor), "--seed", str(args.seed), "--bag", str(bag)]
        for o in args.overrides:
            bring += ["--set", o]
        print("demo: 1/3 node graph -> bag: shear-cell " + " ".join(bring), flush=True)
        ns = build_parser().parse_args(bring)
        with Heartbeat("node graph", args.progress_interval, lambda: f"bag {_dir_megabytes(bag):.1f} MB") as hb:
            code = int(ns.func(ns) or 0)
        timing["1. node graph (bringup -> bag)"] = hb.elapsed
        if code != 0:
            print(f"demo: bringup failed (exit {code}); bag and logs under {out}")
            return code
        print("demo: 2/3 offline analysis of the graph's bag", flush=True)
        t0 = time.monotonic()
        records = [_graph_record(bag, graph_opts, args.progress_interval)]
        timing["2. analysis of the graph record"] = time.monotonic() - t0
        if pending is not None:
            t0 = time.monotonic()
            with Heartbeat("waiting for the long offline record", args.progress_interval):
                long_rec, wall = pending.get()
            records.append(long_rec)
            timing["long offline record (in parallel with 1-2)"] = wall
            timing["waiting for it after 2"] = time.monotonic() - t0
    finally:
        if pool is not None:
            pool.terminate()
            pool.join()
    print("demo: 3/3 report", flush=True)
    t0 = time.monotonic()
    with Heartbeat("report", args.progress_interval):
        paths = _write(records, out / "report", args, timing, time.monotonic() - t_start)
    timing["3. report"] = time.monotonic() - t0
    for rec in records:
        _print_record(rec)
    print("== wall time per stage")
    for k, v in timing.items():
        print(f"  {k}: {v:.1f} s")
    print(f"  total: {time.monotonic() - t_start:.1f} s")
    print(f"results: {paths['results']}")
    print(f"report: {paths['report']}")
    print(f"demo: done; everything is under {out}")
    return 0


def _write(records: list[Record], out: Path, args: argparse.Namespace, timing: dict[str, float],
           elapsed: float) -> dict[str, Path]:
    """results.json (both records) and report.html."""
    from shear_cell.analysis.pipeline import write_results_json  # noqa: PLC0415
    from shear_cell.analysis.report import Section, Table, write_report  # noqa: PLC0415

    out.mkdir(parents=True, exist_ok=True)
    flat: dict[str, Any] = {}
    for rec in records:
        d = out / rec.name
        d.mkdir(exist_ok=True)
        flat[rec.name] = json.loads(write_results_json(rec.results, d / "results.json").read_text())
    demo = {"scene": args.scene, "seed": args.seed, "graph_duration": args.duration,
            "long_duration": args.long_duration, "long_rate": args.long_rate,
            "supports": {rec.name: list(rec.supports) for rec in records},
            "tables": {rec.name: [{"title": t.title, "rows": [dict(zip(t.header, row, strict=True)) for row in t.rows]}
                                  for t in rec.tables] for rec in records},
            "wall_time": {**timing, "total_before_report": elapsed}}
    results = out / "results.json"
    results.write_text(json.dumps({"records": flat, "demo": demo}, indent=1, sort_keys=True) + "\n")
    stage_rows = (*((k, f"{v:.1f} s") for k, v in timing.items()), ("total before the report", f"{elapsed:.1f} s"))
    preamble = (f"The main job on the {args.scene!r} scene, seed {args.seed}: two records of the same scene, "
                "analysed by the same code. Each section says which numbers its record supports.")
    report = write_report([Section(r.name, r.title, r.results, r.trace, r.supports, r.tables) for r in records],
                          out, title=f"shear_cell demo: {args.scene}", preamble=(preamble,),
                          tables=(Table("Wall time per stage (this machine)", ("stage", "wall time"), stage_rows),))
    return {"results": results, "report": report}
