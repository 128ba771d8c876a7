"""Benchmark: a long soak of the ROS 2 node graph at 1 kHz: zero loss, memory of every node over time.

Run: ``nice -n 10 python bench/bench_soak.py [--duration 1800] [--real-time-factor 1] [--sample 5]
[--smoke] [--report DIR]``.

It runs ``shear-cell bringup`` (six node processes, ground truth and
encoder at 1 kHz) for ``--duration`` seconds of simulated time (default 30
minutes at R = 1) and samples the resident memory (``VmRSS`` of
``/proc/PID/status``) of every node process every ``--sample`` seconds of
wall time. Afterwards:

- zero loss, checked in the bag (``bench_graph.check_bag``): ground truth,
  friction and encoder hold ``duration * 1000 + 1`` messages on contiguous
  1 ms stamps from t = 0, one torque estimate per encoder sample;
- memory: per node, the RSS once the graph is warm (the first sample at
  least ``--warmup`` s of wall time after the simulation started: imports,
  compiled kernels, DDS pools and the first bag chunks are in place by then)
  and at the end, the growth between the two (target: < 10 MB per node)
  and the least-squares slope over the warm part (MB per hour);
- the statistics node's own memory: it publishes on /diagnostics how many
  torque samples its rolling window holds and how many samples wait for a
  partner (recorded in the bag); bounded means the window count stops at
  the node's ``window`` parameter (100 000 samples = 100 s at 1 kHz) and the
  unpaired count stays small.

``--smoke`` does not start the graph (its start-up alone takes longer than a
smoke run may): it checks the memory sampling on this process and writes
the section.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import benchlib
from bench_graph import SCENE_ARGS, check_bag

BENCH_PROTOCOL = 1

NODES = ("motor", "plate_sim", "encoder", "torque_estimator", "statistics", "recorder")
GROWTH_TARGET_MB = 10.0


def soak(duration: float, rtf: float, work: Path, domain: int, sample: float,
         extra: Sequence[str] = ()) -> dict[str, object]:
    """Run bringup and sample every node's RSS; returns the raw record of the run."""
    bag = work / f"soak_{time.monotonic_ns()}"
    cmd = [sys.executable, "-m", "shear_cell", "bringup", *SCENE_ARGS, "--duration", str(duration),
           "--real-time-factor", str(rtf), "--bag", str(bag), "--domain-id", str(domain), *extra]
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in [env.get("PYTHONPATH")] if p])
    out_file = work / f"{bag.name}.out"
    t0 = time.monotonic()
    with open(out_file, "w") as out:
        proc = subprocess.Popen(cmd, env=env, cwd=work, stdout=out, stderr=subprocess.STDOUT, text=True)
        samples: list[tuple[float, dict[str, float]]] = []
        started: float | None = None
        sim_log = Path(f"{bag}.logs") / "plate_sim.log"
        while proc.poll() is None:
            now = time.monotonic() - t0
            pids = benchlib.node_pids(proc.pid, NODES)
            row = {name: mb for name, pid in pids.items() if (mb := benchlib.rss_mb(pid)) is not None}
            if row:
                samples.append((now, row))
            if started is None and sim_log.is_file() and "simulation started" in sim_log.read_text(errors="replace"):
                started = now
            time.sleep(sample)
        proc.wait()
    text = out_file.read_text(errors="replace")
    return {"cmd": cmd, "rc": proc.returncode, "out": text, "bag": bag, "wall": time.monotonic() - t0,
            "started": started, "samples": samples}


def memory_table(samples: Sequence[tuple[float, dict[str, float]]], started: float, warmup: float
                 ) -> dict[str, dict[str, float]]:
    """Per node: RSS once warm, at the end, growth, peak, slope (MB/h) over the warm part."""
    out = {}
    for name in NODES:
        pts = [(t, row[name]) for t, row in samples if name in row]
        warm = [(t, mb) for t, mb in pts if t >= started + warmup]
        if len(warm) < 2:
            continue
        t = np.array([p[0] for p in warm])
        mb = np.array([p[1] for p in warm])
        slope = float(np.polyfit(t, mb, 1)[0]) * 3600.0 if t.size > 2 and np.ptp(t) > 0 else float("nan")
        out[name] = {"warm_at_s": float(t[0]), "warm_mb": float(mb[0]), "end_mb": float(mb[-1]),
                     "growth_mb": float(mb[-1] - mb[0]), "peak_mb": float(max(p[1] for p in pts)),
                     "slope_mb_per_h": slope}
    return out


def statistics_memory(bag: Path) -> dict[str, float]:
    """Largest 'torque samples in window' and 'unpaired samples' the statistics node reported."""
    from rosbags.rosbag2 import Reader

    from shear_cell.recording.messages import deserialize

    held = unpaired = 0
    reports = 0
    with Reader(bag) as raw:
        conns = [c for c in raw.connections if c.topic == "/diagnostics"]
        for conn, _, data in raw.messages(connections=conns):
            for st in deserialize(data, conn.msgtype).status:
                if st.hardware_id != "statistics":
                    continue
                values = {kv.key: kv.value for kv in st.values}
                reports += 1
                held = max(held, int(values.get("torque samples in window", 0)))
                unpaired = max(unpaired, int(values.get("unpaired samples", 0)))
    return {"reports": reports, "window_samples_max": held, "unpaired_max": unpaired}


def figure(samples: Sequence[tuple[float, dict[str, float]]], started: float, report: Path | None) -> str:
    import matplotlib as mpl
    mpl.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for name in NODES:
        pts = [(t - started, row[name]) for t, row in samples if name in row]
        if pts:
            ax.plot([p[0] / 60 for p in pts], [p[1] for p in pts], label=name)
    ax.set_xlabel("wall time since the simulation started (min)")
    ax.set_ylabel("RSS (MB)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return benchlib.save_figure(fig, report, "bench_soak_rss.png", "RSS of each node over the soak")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    benchlib.add_report_args(ap)
    ap.add_argument("--duration", type=float, default=1800.0, help="simulated seconds (default 1800)")
    ap.add_argument("--real-time-factor", type=float, default=1.0, help="R (default 1; 0 = as fast as possible)")
    ap.add_argument("--sample", type=float, default=5.0, help="wall seconds between RSS samples (default 5)")
    ap.add_argument("--warmup", type=float, default=60.0,
                    help="wall seconds after the start of the simulation before the warm RSS (default 60)")
    ap.add_argument("--domain-id", type=int, default=110 + os.getpid() % 9)
    ap.add_argument("--keep", type=Path, default=None, help="keep the bag and logs in this directory")
    ap.add_argument("--json", type=Path, default=ROOT / "bench" / "out" / "bench_soak.json")
    args = ap.parse_args()
    if args.smoke:
        mb = benchlib.rss_mb(os.getpid())
        body = (f"Soak of the node graph: not run with --smoke (memory sampling checked on this process: "
                f"{mb:.1f} MB).")
        benchlib.write_section(args.report, __file__, "Soak of the node graph (bench_soak)", body)
        return 0 if mb else 1
    work = Path(tempfile.mkdtemp(prefix="bench_soak_")) if args.keep is None else args.keep
    work.mkdir(parents=True, exist_ok=True)
    print(f"soak: {args.duration:g} s simulated at R = {args.real_time_factor:g}; RSS every {args.sample:g} s; "
          f"work dir {work}", flush=True)
    res = soak(args.duration, args.real_time_factor, work, args.domain_id, args.sample)
    samples = res["samples"]
    started = res["started"] if res["started"] is not None else 0.0
    assert isinstance(samples, list) and isinstance(started, float)
    bag = Path(str(res["bag"]))
    loss = check_bag(bag, args.duration) if res["rc"] == 0 and bag.exists() else {
        "ok": False, "problems": [f"bringup exit code {res['rc']}: {str(res['out'])[-2000:]}"], "counts": {}}
    mem = memory_table(samples, started, args.warmup)
    stats = statistics_memory(bag) if bag.exists() else {}
    m = re.search(r"achieved rtf ([0-9.]+)", str(res["out"]))
    achieved = float(m.group(1)) if m else float("nan")
    size = sum(f.stat().st_size for f in bag.iterdir()) / 2**20 if bag.exists() else float("nan")
    print(f"rc {res['rc']}, wall {res['wall']:.0f} s, achieved R {achieved:.3f}, bag {size:.0f} MB, "
          f"loss: {'none' if loss['ok'] else loss['problems']}")
    for name, row in mem.items():
        print(f"  {name:17s} warm {row['warm_mb']:7.1f} MB (t {row['warm_at_s']:5.0f} s)  "
              f"end {row['end_mb']:7.1f} MB  growth {row['growth_mb']:+6.2f} MB  peak {row['peak_mb']:7.1f} MB  "
              f"slope {row['slope_mb_per_h']:+6.2f} MB/h")
    print(f"  statistics: {stats}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"args": vars(args) | {"json": str(args.json), "keep": str(args.keep),
                                                           "report": str(args.report)},
                                     "rc": res["rc"], "wall": res["wall"], "started": started, "achieved": achieved,
                                     "bag_mb": size, "loss": loss, "memory": mem, "statistics": stats,
                                     "samples": samples}, indent=1, default=str))
    worst = max((r["growth_mb"] for r in mem.values()), default=float("nan"))
    fig = figure(samples, started, args.report)
    body = "\n\n".join([
        (f"`shear-cell bringup` (six node processes, 1 kHz ground truth and encoder) for {args.duration:g} s of "
         f"simulated time at R = {args.real_time_factor:g} (achieved {achieved:.3f}), {res['wall']:.0f} s of wall "
         f"time, bag {size:.0f} MB. Loss: {'none' if loss['ok'] else '; '.join(loss['problems'])} (counts "
         f"{loss['counts']}). Resident memory (VmRSS) of each node every {args.sample:g} s; 'warm' is the first "
         f"sample {args.warmup:g} s after the simulation started. Target: growth < {GROWTH_TARGET_MB:g} MB per node "
         f"({'met' if worst < GROWTH_TARGET_MB else 'NOT met'}: largest {worst:+.2f} MB)."),
        benchlib.md_table(["node", "warm RSS (MB)", "end RSS (MB)", "growth (MB)", "peak (MB)", "slope (MB/h)"],
                          [(n, r["warm_mb"], r["end_mb"], r["growth_mb"], r["peak_mb"], r["slope_mb_per_h"])
                           for n, r in mem.items()]),
        (f"Statistics node (its /diagnostics, {stats.get('reports', 0)} reports): at most "
         f"{stats.get('window_samples_max', 'n/a')} torque samples held in its rolling window (bounded by its "
         f"`window` parameter, 100 000), at most {stats.get('unpaired_max', 'n/a')} samples waiting for a partner."),
        fig,
    ])
    benchlib.write_section(args.report, __file__, "Soak of the node graph (bench_soak)", body)
    return 0 if loss["ok"] and worst < GROWTH_TARGET_MB else 1


if __name__ == "__main__":
    raise SystemExit(main())
