"""What each effect costs, on and off, and how a run scales with its duration.

Simulate only what the scene calls for, with the numbers to choose by
(process CPU time, measured side by side in this one process; bytes on disk):

1. The model: the ``paper`` scene with one effect switched off or changed at
   a time (landscape none / gamma of several shapes, velocity weakening off,
   inertia off, drive steps every second, the ground-truth rate): CPU per
   simulated second of the simulator alone.
2. The encoder model: quantization and timing jitter on and off
   (``offline.simulate_encoder``, simulator included).
3. The recording: ``offline.simulate_to_bag`` with each recording choice
   (groups, ground-truth rate, compression): bytes and CPU per simulated second.
4. Scaling: ``simulate_to_bag`` with the default recording for 1x, 10x and
   100x the base duration, each in a fresh process: CPU, peak memory (RSS),
   bag size.

Run: ``python bench/bench_effects.py [--smoke] [--report DIR] [--base 20]``.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
import benchlib

from shear_cell import offline
from shear_cell.plate import Simulator
from shear_cell.scenes import SceneWarning, load_scene
from shear_cell.scenes.spec import Scene

BENCH_PROTOCOL = 1

MODEL_VARIANTS: list[tuple[str, list[str]]] = [
    ("paper (rk4, dt 1e-4 s, OU landscape, log law, ground truth 1 kHz)", []),
    ("landscape off (law none)", ["landscape.law=none"]),
    ("landscape gamma, shape 2", ["landscape.law=gamma", "landscape.shape=2"]),
    ("landscape gamma, shape 10 (paper_gamma)", ["landscape.law=gamma", "landscape.shape=10"]),
    ("landscape gamma, shape 50", ["landscape.law=gamma", "landscape.shape=50"]),
    ("velocity weakening off (linear law)", ["friction.law=linear"]),
    ("inertia off (I = 0, linear law, overdamped)", ["plate.inertia=0", "friction.law=linear",
                                                     "integrator.scheme=overdamped"]),
    ("drive steps every 1 s (0.004 / 0.006 rad/s)", ["drive.profile=steps"]),
    ("ground truth at 100 Hz", ["output.rate=100"]),
    ("ground truth at 10 Hz", ["output.rate=10"]),
    ("scheme euler (dt 1e-4 s)", ["integrator.scheme=euler"]),
    ("scheme rk2 (dt 1e-4 s)", ["integrator.scheme=rk2"]),
    ("scheme rk8 (dt 1e-4 s)", ["integrator.scheme=rk8"]),
]
ENCODER_VARIANTS: list[tuple[str, list[str]]] = [
    ("encoder: quantization 3e-5 rad, no jitter (paper)", []),
    ("encoder: ideal (no quantization)", ["encoder.resolution=0"]),
    ("encoder: quantization and 2e-5 s jitter", ["encoder.jitter=2e-5"]),
    ("encoder at 10 kHz", ["encoder.rate=10000"]),
]


def _scene(overrides: list[str], duration: float) -> Scene:
    if "drive.profile=steps" in overrides:
        n = int(duration) + 1
        times = ",".join(str(float(k)) for k in range(1, n))
        omegas = ",".join("0.004" if k % 2 else "0.006" for k in range(1, n))
        overrides = [*overrides, f"drive.times=[{times}]", f"drive.omegas=[{omegas}]"]
    return load_scene("paper", overrides)


def model_costs(duration: float) -> list[list[Any]]:
    rows = []
    base = None
    for label, ov in MODEL_VARIANTS:
        sc = _scene(ov, duration)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SceneWarning)
            Simulator(sc, 1).run(0.01)
            sim = Simulator(sc, 1)
        c0 = time.process_time()
        gt = sim.run(duration)
        cpu = time.process_time() - c0
        per = cpu / duration
        base = per if base is None else base
        rows.append([label, per * 1e3, per / base, float(gt.stuck.mean())])
        print(rows[-1], flush=True)
    return rows


def encoder_costs(duration: float) -> list[list[Any]]:
    rows = []
    base = None
    for label, ov in ENCODER_VARIANTS:
        sc = load_scene("paper", ov)
        list(offline.simulate_encoder(sc, 1, 1.0))  # compile
        c0 = time.process_time()
        n = sum(len(enc) for _, enc in offline.simulate_encoder(sc, 1, duration))
        cpu = time.process_time() - c0
        per = cpu / duration
        base = per if base is None else base
        rows.append([label, per * 1e3, per / base, n / duration])
        print(rows[-1], flush=True)
    return rows


def _recordings() -> list[tuple[str, Any]]:
    rec = getattr(offline, "Recording", None)
    if rec is None:
        return [("everything (the only choice of this offline module)", None)]
    return [
        ("everything at full rate, zstd (RECORD_ALL)", offline.RECORD_ALL),
        ("everything at full rate, no compression", rec(compression="none")),
        ("default: encoder + ground truth at 100 Hz, zstd (RECORD_DEFAULT)", offline.RECORD_DEFAULT),
        ("encoder only, zstd", rec(groups=("encoder",))),
        ("ground truth only at 1 kHz, zstd", rec(groups=("ground_truth",))),
        ("ground truth only at 100 Hz, zstd", rec(groups=("ground_truth",), ground_truth_rate=100.0)),
        ("clock only, zstd", rec(groups=("clock",))),
    ]


def _du(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def recording_costs(duration: float, tmp: Path) -> list[list[Any]]:
    rows = []
    scene = load_scene("paper")
    for i, (label, rec) in enumerate(_recordings()):
        out = tmp / f"bag{i}"
        kwargs = {} if rec is None else {"record": rec}
        c0 = time.process_time()
        w0 = time.perf_counter()
        try:
            res = offline.simulate_to_bag(scene, 1, duration, out, progress=False, **kwargs)
        except Exception as err:
            rows.append([label, "—", "—", "—", f"failed: {type(err).__name__}: {err}"])
            continue
        cpu = time.process_time() - c0
        wall = time.perf_counter() - w0
        size = _du(out)
        topics = ", ".join(f"{t} {c}" for t, c in res.counts.items())
        rows.append([label, size / duration / 1e3, cpu / duration * 1e3, wall / duration * 1e3, topics])
        print(rows[-1][:4], flush=True)
        shutil.rmtree(out, ignore_errors=True)
    return rows


CHILD = r"""
import json, sys, time, shutil
from pathlib import Path
sys.path.insert(0, {root!r})
sys.path.insert(0, {bench!r})
import benchlib
from shear_cell import offline
from shear_cell.scenes import load_scene
duration, out = float(sys.argv[1]), Path(sys.argv[2])
kw = {{"record": offline.RECORD_DEFAULT}} if hasattr(offline, "RECORD_DEFAULT") else {{}}
c0 = time.process_time()
res = offline.simulate_to_bag(load_scene("paper"), 1, duration, out, progress=False, **kw)
cpu = time.process_time() - c0
size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
shutil.rmtree(out, ignore_errors=True)
# VmHWM of this process image (ru_maxrss would keep the parent's memory across the fork and exec)
print(json.dumps({{"cpu": cpu, "rss_mib": benchlib.peak_rss_mb(), "bytes": size}}))
"""


def scaling(base: float, tmp: Path, factors: tuple[int, ...] = (1, 10, 100)) -> list[list[Any]]:
    rows = []
    code = CHILD.format(root=str(ROOT), bench=str(ROOT / "bench"))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    for factor in factors:
        duration = base * factor
        out = tmp / f"scale{factor}"
        proc = subprocess.run([sys.executable, "-c", code, repr(duration), str(out)], capture_output=True,
                              text=True, env=env, check=False)
        if proc.returncode != 0:
            rows.append([f"{factor}x", duration, "failed", proc.stderr.strip().splitlines()[-1:], "", ""])
            continue
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        rows.append([f"{factor}x", duration, r["cpu"], r["cpu"] / duration * 1e3, r["rss_mib"],
                     r["bytes"] / duration / 1e3])
        print(rows[-1], flush=True)
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    benchlib.add_report_args(ap)
    ap.add_argument("--model-duration", type=float, default=500.0, help="simulated s per model variant")
    ap.add_argument("--record-duration", type=float, default=100.0, help="simulated s per recording variant")
    ap.add_argument("--base", type=float, default=20.0, help="simulated s of the 1x scaling run")
    args = ap.parse_args()
    if args.smoke:
        args.model_duration, args.record_duration, args.base = 20.0, 2.0, 0.5
    model = model_costs(args.model_duration)
    enc = encoder_costs(min(args.model_duration, 200.0))
    with tempfile.TemporaryDirectory(prefix="bench_effects_") as tmp:
        rec = recording_costs(args.record_duration, Path(tmp))
        scale = scaling(args.base, Path(tmp), (1,) if args.smoke else (1, 10, 100))
    body = "\n".join([
        (f"1. The model, {args.model_duration:g} s of the `paper` scene per variant (seed 1; simulator only, "
        "ground truth in memory):"),
        "",
        benchlib.md_table(["variant", "CPU ms per simulated s", "/ paper", "stuck fraction"], model),
        "",
        ("The landscape is most of the cost of a slip step (exact queries at every stage), so the cost per "
        "simulated second follows the time spent slipping as much as the effect itself: compare variants "
        "with similar stuck fractions."),
        "",
        (f"2. The encoder model (quantization, jitter, rate), {min(args.model_duration, 200.0):g} s, "
        "simulator included:"),
        "",
        benchlib.md_table(["variant", "CPU ms per simulated s", "/ paper", "encoder samples per s"], enc),
        "",
        (f"3. The recording, `offline.simulate_to_bag` of `paper` for {args.record_duration:g} s per choice "
        "(MCAP):"),
        "",
        benchlib.md_table(["recording", "KB per simulated s", "CPU ms per simulated s", "wall ms per simulated s",
                           "messages"], rec),
        "",
        f"4. Scaling with the duration, default recording, each run in a fresh process (base {args.base:g} s):",
        "",
        benchlib.md_table(["duration", "simulated (s)", "CPU (s)", "CPU ms per simulated s", "peak RSS (MiB)",
                           "KB per simulated s"], scale),
        "",
        ("The run advances in chunks of 10 simulated seconds, so memory stays flat and the cost is linear "
        "in the duration (the peak RSS is the interpreter, numba and one chunk)."),
    ])
    benchlib.write_section(args.report, __file__, "What each effect costs, and scaling with duration", body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
