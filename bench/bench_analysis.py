"""Analysis speed and memory: bags of 1 kHz encoder data of growing length, analysed by ``analyze_bag``.

For each duration the ``paper`` scene is simulated into an MCAP bag (the
default recording of ``shear-cell simulate``; not timed), then analysed in a
fresh process (so that its peak RSS is its own): CPU seconds of the whole
``analyze_bag`` (bag decoding, torque estimator, grid, events, every stage
and its uncertainties) without the likelihood's bootstrap bias correction,
samples per CPU second, and the peak resident memory. The bias correction
(one more simulation and analysis of the record's length) is timed
separately on the longest bag. Target (issue 11, item 6): a 1 h, 1 kHz bag
in <= 30 s of compute, memory flat in bag length.

Usage::

    nice -n 10 python bench/bench_analysis.py [--durations 900 1800 3600] [--scene paper] [--smoke] [--report DIR]
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import resource
import tempfile
import time
from pathlib import Path
from typing import Any

import benchlib

BENCH_PROTOCOL = 1


def _analyse(path: str, correction: bool, queue: Any) -> None:
    """Child process: analyse ``path``, put (CPU s, wall s, peak RSS MB, samples, events, notes)."""
    from shear_cell.analysis.options import AnalysisOptions
    from shear_cell.analysis.pipeline import analyze_bag
    from shear_cell.offline import simulate_encoder

    opts = AnalysisOptions(friction_bias_correction="bootstrap" if correction else "none")
    c0, w0 = time.process_time(), time.perf_counter()
    res = analyze_bag(path, options=opts, simulate=simulate_encoder)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    queue.put((cpu, wall, rss, res.n_samples, len(res.events), res.record.angle_span))


def _baseline(queue: Any) -> None:
    """Child process: the RSS of the imports alone (MB)."""
    from shear_cell.analysis.pipeline import analyze_bag  # noqa: F401
    from shear_cell.offline import simulate_encoder  # noqa: F401

    queue.put(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)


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
    ap.add_argument("--durations", type=float, nargs="+", default=[900.0, 1800.0, 3600.0],
                    help="simulated seconds of the bags (1 kHz encoder)")
    ap.add_argument("--scene", default="paper")
    ap.add_argument("--no-correction", action="store_true", help="skip timing the bootstrap bias correction")
    ap.add_argument("--out", type=Path, default=Path("bench/out"))
    args = ap.parse_args(argv)
    if args.smoke:
        args.durations = [20.0, 40.0]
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
            cpu, wall, rss, n, events, span = _in_child(_analyse, str(bag), False)
            rows.append({"duration_s": d, "samples": n, "events": events, "angle_rad": span, "bag_MB": size,
                         "simulate_s": sim, "cpu_s": cpu, "wall_s": wall, "samples_per_cpu_s": n / cpu,
                         "peak_rss_MB": rss, "rss_over_imports_MB": rss - base_rss})
            print(f"{d:7.0f} s: {n} samples, {events} events, {span:.1f} rad; analysis {cpu:.1f} s CPU "
                  f"({n / cpu:.3g} samples/s), peak RSS {rss:.0f} MB ({rss - base_rss:.0f} over the imports)",
                  flush=True)
        corr = None
        if not args.no_correction:
            cpu, wall, rss, n, events, span = _in_child(_analyse, str(Path(tmp) / f"bag_{args.durations[-1]:g}"),
                                                        True)
            corr = {"duration_s": args.durations[-1], "cpu_s": cpu, "wall_s": wall, "peak_rss_MB": rss}
            print(f"with the bootstrap bias correction: {cpu:.1f} s CPU", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_analysis.json").write_text(json.dumps({"scene": args.scene, "rows": rows,
                                                               "bootstrap_correction": corr,
                                                               "imports_rss_MB": base_rss}, indent=1) + "\n")
    table = benchlib.md_table(
        ["simulated s", "samples", "plate travel (rad)", "slip events", "bag MB", "analysis CPU s", "samples / CPU s",
         "peak RSS MB", "RSS over imports MB"],
        [[r["duration_s"], r["samples"], r["angle_rad"], r["events"], r["bag_MB"], r["cpu_s"],
          r["samples_per_cpu_s"], r["peak_rss_MB"], r["rss_over_imports_MB"]] for r in rows])
    last = rows[-1]
    hour = abs(last["duration_s"] - 3600.0) < 1
    growth = last["rss_over_imports_MB"] - rows[0]["rss_over_imports_MB"]
    met = (last["cpu_s"] <= 30.0 and growth < 0.2 * max(rows[0]["rss_over_imports_MB"], 1.0)) if hour else None
    corr_text = (f" The bootstrap bias correction of the likelihood (one more simulation and analysis of the same "
                 f"length) costs {corr['cpu_s']:.0f} s CPU on the {corr['duration_s']:g} s bag in all."
                 if corr else "")
    body = (f"`analyze_bag` on MCAP bags of the `{args.scene}` scene (1 kHz encoder, the default recording), "
            f"each in a fresh process, without the likelihood's bootstrap bias correction; CPU seconds "
            f"(`time.process_time`) and peak resident memory (`ru_maxrss`; the imports alone take "
            f"{base_rss:.0f} MB).{corr_text}\n\n{table}\n")
    measured = (f"{last['cpu_s']:.1f} s CPU for {last['duration_s']:g} s ({last['samples_per_cpu_s']:.3g} samples/s); "
                f"RSS over the imports {rows[0]['rss_over_imports_MB']:.0f} -> {last['rss_over_imports_MB']:.0f} MB")
    targets = [benchlib.Target(11, 6, "analysis of a 1 h, 1 kHz bag", "<= 30 s of compute, memory flat in bag length",
                               measured, met, "bootstrap bias correction timed separately")]
    benchlib.write_section(args.report, __file__, "Analysis speed and memory (bench_analysis)", body, targets=targets)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
