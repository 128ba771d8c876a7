"""Analysis speed and memory: bags of 1 kHz encoder data of growing length, analysed by ``analyze_bag``.

For each duration the ``paper`` scene is simulated into an MCAP bag (every
topic recorded, ``offline.RECORD_ALL``: the analysis reads the encoder topic
out of the others, as from a graph bag; not timed), then analysed in a
fresh process (so that its peak RSS is its own): CPU seconds of the whole
``analyze_bag`` (bag decoding, torque estimator, grid, events, every stage
and its uncertainties) without the likelihood's bootstrap bias correction,
samples per CPU second, and the peak resident memory. Memory is compared
between the 1 h bag and the longest (both long enough for every
block-bootstrap uncertainty to run, so that they do the same work; a record
too short for them skips the bootstrap replicates and uses less): flat
means that the peak resident memory over the imports, and every stage's
own peak (``_StagePeaks``), grow by at most FLAT_TOLERANCE of the 1 h
bag's peak; the growth is stated per rad of plate travel (what the analysis
keeps grows with the plate angle: the angle-grid series, the base-block
sums, the events) and per simulated second. The bias
correction (one more simulation and analysis of a record of the same
length) is timed separately, on a bag of the ``recovery`` scene (on ``paper`` its fit does
not reach omega0 and the correction is refused before simulating: nothing
to time). Target (issue 11, item 6): a 1 h, 1 kHz bag in <= 30 s of
compute, memory flat in bag length.

Usage::

    nice -n 10 python bench/bench_analysis.py [--durations 900 3600 14400 28800] [--scene paper]
        [--correction-scene recovery] [--correction-duration 3600] [--smoke] [--report DIR]
    python bench/bench_analysis.py --from-json OUT/bench_analysis.json --report DIR   # report only
"""
from __future__ import annotations

import argparse
import itertools
import json
import multiprocessing as mp
import tempfile
import time
from pathlib import Path
from typing import Any

import benchlib

BENCH_PROTOCOL = 1
#: memory is flat when the longest bag's peak over the imports, and each stage's own peak, grow by at most this
#: fraction of the 1 h bag's peak
FLAT_TOLERANCE = 0.10


#: the analysis stages (functions of shear_cell.analysis.pipeline) whose own peak memory is measured, in call order
STAGES = ("_point_phi_c", "friction_point", "run_friction", "run_velocity", "run_landscape", "run_correlation",
          "run_torque", "run_sum_variable", "run_events")


class _StagePeaks:
    """Peak resident memory of each stage of one analysis (Linux: VmHWM, reset at every stage boundary).

    The stage functions the pipeline calls are wrapped (measurement only:
    arguments and results pass through): at each entry and exit the peak
    since the last boundary is booked to the segment that ends there
    (``record``: reading the bag and the per-sample work, up to the first
    stage; ``between``: the pipeline's own code between stages) and the
    peak counter is reset (``/proc/self/clear_refs``). The process's peak is
    the largest segment's.
    """

    def __init__(self) -> None:
        import shear_cell.analysis.pipeline as pipeline

        self.peaks: dict[str, float] = {}
        self._label = "record"
        self.ok = self._reset()
        if not self.ok:
            return
        for name in STAGES:
            setattr(pipeline, name, self._wrap(name, getattr(pipeline, name)))

    @staticmethod
    def _reset() -> bool:
        try:
            with open("/proc/self/clear_refs", "w") as f:
                f.write("5")
        except OSError:
            return False
        return True

    def _mark(self, label: str) -> None:
        peak = benchlib.peak_rss_mb()
        self.peaks[self._label] = max(self.peaks.get(self._label, 0.0), peak)
        self._reset()
        self._label = label

    def _wrap(self, name: str, f: Any) -> Any:
        def stage(*args: Any, **kwargs: Any) -> Any:
            self._mark(name)
            try:
                return f(*args, **kwargs)
            finally:
                self._mark("between")
        return stage

    def finish(self) -> dict[str, float]:
        """Each segment's peak RSS (MB); also books the last segment."""
        self._mark("between")
        return self.peaks


def _analyse(path: str, correction: bool, queue: Any) -> None:
    """Child process: analyse ``path``, put (CPU s, wall s, peak RSS MB, samples, events, angle span rad,
    whether the bias correction ran, whether the block plan resolved, each stage's peak RSS MB)."""
    from shear_cell.analysis.options import AnalysisOptions
    from shear_cell.analysis.pipeline import analyze_bag
    from shear_cell.offline import simulate_encoder

    opts = AnalysisOptions(friction_bias_correction="bootstrap" if correction else "none")
    peaks = _StagePeaks()
    c0, w0 = time.process_time(), time.perf_counter()
    res = analyze_bag(path, options=opts, simulate=simulate_encoder)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    stages = peaks.finish() if peaks.ok else {}
    rss = max(stages.values()) if stages else benchlib.peak_rss_mb()
    queue.put((cpu, wall, rss, res.n_samples, len(res.events), res.record.angle_span,
               res.bias_correction is not None, res.plan.resolved, stages))


def _baseline(queue: Any) -> None:
    """Child process: the RSS of the imports alone (MB)."""
    from shear_cell.analysis.pipeline import analyze_bag  # noqa: F401
    from shear_cell.offline import simulate_encoder  # noqa: F401

    queue.put(benchlib.peak_rss_mb())


def _in_child(target: Any, *args: Any) -> Any:
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=target, args=(*args, q))
    p.start()
    out = q.get()
    p.join()
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    benchlib.add_report_args(ap)
    ap.add_argument("--durations", type=float, nargs="+", default=[900.0, 3600.0, 14400.0, 28800.0],
                    help="simulated seconds of the bags (1 kHz encoder, increasing); memory is compared between the "
                         "3600 s bag (else the second longest) and the longest")
    ap.add_argument("--scene", default="paper")
    ap.add_argument("--no-correction", action="store_true", help="skip timing the bootstrap bias correction")
    ap.add_argument("--correction-scene", default="recovery",
                    help="scene of the bag the bias correction is timed on (it needs slips past omega0)")
    ap.add_argument("--correction-duration", type=float, default=3600.0, help="simulated seconds of that bag")
    ap.add_argument("--out", type=Path, default=Path("bench/out"))
    ap.add_argument("--from-json", type=Path, default=None,
                    help="write the report from a bench_analysis.json of an earlier run (no measurement)")
    args = ap.parse_args(argv)
    if args.smoke:
        args.durations, args.correction_duration = [20.0, 40.0], 60.0
    if args.from_json is not None:
        res = json.loads(args.from_json.read_text())
        return _report(args, res["scene"], res["rows"], res["bootstrap_correction"], res["imports_rss_MB"])
    from shear_cell.offline import simulate_to_bag
    from shear_cell.scenes import load_scene

    scene = load_scene(args.scene)
    rows: list[dict[str, Any]] = []
    base_rss = _in_child(_baseline)
    with tempfile.TemporaryDirectory() as tmp:
        for d in args.durations:
            bag = Path(tmp) / f"bag_{d:g}"
            t0 = time.perf_counter()
            simulate_to_bag(scene, 1, d, bag, progress=False)
            sim = time.perf_counter() - t0
            size = sum(f.stat().st_size for f in bag.iterdir()) / 1e6
            cpu, wall, rss, n, events, span, _, resolved, stages = _in_child(_analyse, str(bag), False)
            rows.append({"stage_rss_over_imports_MB": {k: v - base_rss for k, v in stages.items()},
                         "duration_s": d, "samples": n, "events": events, "angle_rad": span, "bag_MB": size,
                         "simulate_s": sim, "cpu_s": cpu, "wall_s": wall, "samples_per_cpu_s": n / cpu,
                         "peak_rss_MB": rss, "rss_over_imports_MB": rss - base_rss, "blocks_resolved": resolved})
            print(f"{d:7.0f} s: {n} samples, {events} events, {span:.1f} rad; analysis {cpu:.1f} s CPU "
                  f"({n / cpu:.3g} samples/s), peak RSS {rss:.0f} MB ({rss - base_rss:.0f} over the imports), "
                  f"block bootstrap {'ran' if resolved else 'skipped (short record)'}", flush=True)
            bag_files = list(bag.iterdir())
            for f in bag_files:       # the bags of long runs are large: keep only what the next step needs
                f.unlink()
        corr = None
        if not args.no_correction:
            cbag = Path(tmp) / "correction_bag"
            simulate_to_bag(load_scene(args.correction_scene, ["integrator.dt=0.001"]), 1,
                            args.correction_duration, cbag, progress=False)
            off = _in_child(_analyse, str(cbag), False)
            on = _in_child(_analyse, str(cbag), True)
            corr = {"scene": args.correction_scene, "duration_s": args.correction_duration, "samples": on[3],
                    "cpu_without_s": off[0], "cpu_with_s": on[0], "correction_cpu_s": on[0] - off[0],
                    "ran": on[6], "peak_rss_MB": on[2]}
            print(f"bias correction on {args.correction_scene} {args.correction_duration:g} s: analysis "
                  f"{off[0]:.1f} s CPU without, {on[0]:.1f} s with ({'ran' if on[6] else 'did not run'})", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_analysis.json").write_text(json.dumps({"scene": args.scene, "rows": rows,
                                                               "bootstrap_correction": corr,
                                                               "imports_rss_MB": base_rss}, indent=1) + "\n")
    return _report(args, args.scene, rows, corr, base_rss)


def _stage_table(rows: list[dict[str, Any]], a: dict[str, Any], b: dict[str, Any]) -> str:
    """Each stage's own peak over the imports at every length, and its growth from bag ``a`` to bag ``b``."""
    names = ["record", *STAGES, "between"]
    have = [r for r in rows if r.get("stage_rss_over_imports_MB")]
    if not have or not a.get("stage_rss_over_imports_MB") or not b.get("stage_rss_over_imports_MB"):
        return ""
    d_rad = b["angle_rad"] - a["angle_rad"]
    out = []
    for name in names:
        va, vb = a["stage_rss_over_imports_MB"].get(name), b["stage_rss_over_imports_MB"].get(name)
        if va is None or vb is None:
            continue
        per_rad = (vb - va) * 1e3 / d_rad if d_rad > 0 else float("nan")
        out.append([name, *[r["stage_rss_over_imports_MB"].get(name, float("nan")) for r in have],
                    vb - va, per_rad])
    head = ["stage (its own peak RSS over the imports, MB)", *[f"{r['duration_s']:g} s" for r in have],
            f"growth {a['duration_s']:g} -> {b['duration_s']:g} s (MB)", "kB per rad"]
    return ("\n\nPeak resident memory of each stage (`_StagePeaks`: the peak counter reset at every stage "
            "boundary; a stage's peak includes what earlier stages hold; `record` is the bag's reading and the "
            "per-sample work):\n\n" + benchlib.md_table(head, out) + "\n")


def _report(args: argparse.Namespace, scene: str, rows: list[dict[str, Any]], corr: dict[str, Any] | None,
            base_rss: float) -> int:
    """The report section (tables, text, target) from the measured rows."""
    table = benchlib.md_table(
        ["simulated s", "samples", "plate travel (rad)", "slip events", "bag MB", "analysis CPU s", "samples / CPU s",
         "peak RSS MB", "RSS over imports MB", "block bootstrap"],
        [[round(r["duration_s"]), r["samples"], r["angle_rad"], r["events"], round(r["bag_MB"]), r["cpu_s"],
          r["samples_per_cpu_s"], r["peak_rss_MB"], r["rss_over_imports_MB"],
          "ran" if r["blocks_resolved"] else "short record"] for r in rows])
    hours = [r for r in rows if abs(r["duration_s"] - 3600.0) < 1]
    hour = hours[0] if hours else None
    b = rows[-1]
    a = hour if hour is not None and hour is not b else (rows[-2] if len(rows) >= 2 else b)
    growth = b["rss_over_imports_MB"] - a["rss_over_imports_MB"]
    rel = growth / max(a["rss_over_imports_MB"], 1.0)
    d_rad, d_s = b["angle_rad"] - a["angle_rad"], b["duration_s"] - a["duration_s"]
    per_rad = growth * 1e3 / d_rad if d_rad > 0 else float("nan")
    per_ks = growth * 1e3 / d_s if d_s > 0 else float("nan")
    # flat: the process's peak, and every stage's own peak, grow by at most FLAT_TOLERANCE of the 1 h bag's
    # peak (the process's peak alone hides a stage that grows faster but is still below it at these lengths)
    sa, sb = a.get("stage_rss_over_imports_MB") or {}, b.get("stage_rss_over_imports_MB") or {}
    stage_growth = {k: sb[k] - sa[k] for k in sa.keys() & sb.keys() if k != "between"}
    worst = max(stage_growth.items(), key=lambda kv: kv[1]) if stage_growth else None
    limit = FLAT_TOLERANCE * max(a["rss_over_imports_MB"], 1.0)
    stages_flat = worst is None or worst[1] <= limit
    flat = (a is not b and rel <= FLAT_TOLERANCE and stages_flat and a["blocks_resolved"]
            and b["blocks_resolved"])
    worst_text = (f"; the stage growing most, `{worst[0]}`, {worst[1]:+.0f} MB "
                  f"({'within' if stages_flat else 'more than'} {limit:.0f} MB)" if worst else
                  "; stage peaks not measured")
    met = (hour["cpu_s"] <= 30.0 and flat) if hour is not None and len(rows) >= 2 else None
    steps = "; ".join(f"{r0['duration_s']:g} -> {r1['duration_s']:g} s: "
                      f"{r1['rss_over_imports_MB'] - r0['rss_over_imports_MB']:+.0f} MB"
                      for r0, r1 in itertools.pairwise(rows))
    both = ("both with the block bootstrap running" if a["blocks_resolved"] and b["blocks_resolved"] else
            "NOT comparable: a bag too short for the block bootstrap skipped it")
    mem_text = (f" Memory from the {a['duration_s']:g} s bag ({a['rss_over_imports_MB']:.0f} MB over the imports) to "
                f"the {b['duration_s']:g} s bag ({b['rss_over_imports_MB']:.0f} MB): {growth:+.0f} MB "
                f"({100 * rel:+.0f} %), "
                f"{per_rad:.0f} kB per rad of plate travel, {per_ks:.2f} MB per 1000 simulated s: "
                f"{'flat' if flat else 'NOT flat'} (flat: the process's peak and every stage's own peak grow by "
                f"at most {100 * FLAT_TOLERANCE:.0f} % of the {a['duration_s']:g} s bag's peak{worst_text}; "
                f"{both}). Step by step: {steps}. "
                "Where the memory goes, stage by stage (second table): the peak is the landscape stage's "
                "spectrum bootstrap, whose replicate batches (three buffers of 2^20 values) are the same at every "
                "length. What grows, in every stage, is what the analysis holds whole, which grows with the plate "
                "travel, not with the samples: the torque and velocity on the 1 mrad grid (16 B per grid step), "
                "from the landscape stage on tau_s (8 B), the slip events and stationary points; up to the friction "
                "stage also the base-block sums (`shear_cell/analysis/stages/record.py` lists them: the likelihood "
                "grid goes to a temporary file and is read back thinned to what the fit uses); while the bag is "
                "read also the bag reader's index of its chunks (about 150 B per MCAP chunk). The spectrum's segment "
                "grows with the record up to `welch_nperseg` grid steps and its FFTs with it. The stages' "
                "temporaries are at most a few copies of a grid series (test/test_analysis_memory.py), and the "
                "heap's free pages are returned to the system after every stage (`shear_cell/analysis/heap.py`).")
    corr_text = (f" The bootstrap bias correction of the likelihood (one more simulation and analysis of a record "
                 f"of the same length) is timed on a {corr['duration_s']:g} s bag of "
                 f"`{corr['scene']}` ({corr['samples']} "
                 f"samples): the analysis takes {corr['cpu_without_s']:.1f} s CPU without it and "
                 f"{corr['cpu_with_s']:.1f} s with it ({'ran' if corr['ran'] else 'did not run'}), i.e. the "
                 f"correction costs {corr['correction_cpu_s']:.1f} s." if corr else "")
    body = (f"`analyze_bag` on MCAP bags of the `{scene}` scene (1 kHz encoder among every recorded topic), "
            f"each in a fresh process, without the likelihood's bootstrap bias correction; CPU seconds "
            f"(`time.process_time`) and peak resident memory (`VmHWM` of the child's own process image: "
            f"`ru_maxrss` would keep the parent's memory at the fork; the imports alone take "
            f"{base_rss:.0f} MB).{mem_text}{corr_text}\n\n{table}\n{_stage_table(rows, a, b)}")
    ref = hour or b
    measured = (f"{ref['cpu_s']:.1f} s CPU for {ref['duration_s']:g} s ({ref['samples_per_cpu_s']:.3g} samples/s); "
                f"peak RSS over the imports {a['rss_over_imports_MB']:.0f} MB at {a['duration_s']:g} s, "
                f"{b['rss_over_imports_MB']:.0f} MB at {b['duration_s']:g} s ({growth:+.0f} MB, {100 * rel:+.0f} %, "
                f"{per_rad:.0f} kB/rad)" + (f"; stage `{worst[0]}` {worst[1]:+.0f} MB "
                                            f"({worst[1] * 1e3 / d_rad:.0f} kB/rad)" if worst and d_rad > 0 else ""))
    targets = [benchlib.Target(11, 6, "analysis of a 1 h, 1 kHz bag", "<= 30 s of compute, memory flat in bag length",
                               measured, met, "bootstrap bias correction timed separately")]
    # a report written from an earlier run's JSON names the command that measured it
    command = benchlib.rerun_command(__file__, ["--out", "PATH", "--report", "DIR"]) if args.from_json else None
    benchlib.write_section(args.report, __file__, "Analysis speed and memory (bench_analysis)", body,
                           command=command, targets=targets)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
