"""Work-precision diagram: what accuracy costs in time, for every slip scheme.

For each scheme (euler, rk2, rk4) and a ladder of dt, the scene is simulated
for ``--duration`` seconds and compared with a reference run (rk4 at
``dt_ref``); the error is the maximum plate-angle difference over all
ground-truth samples (rad), the work is the median wall time of
``--repeat`` runs (s), measured side by side in this one process. The
measured order (slope of log error vs log dt) is printed per scheme.

Usage::

    python bench/work_precision.py [--scene deterministic] [--duration 20] [--out bench/out]

Writes ``work_precision.json`` and ``work_precision.png`` under ``--out``.
On the ``deterministic`` scene (smooth) the orders are 1, 2, 4; on the
``paper`` scene the rough landscape (Brownian in phi below phi_c) caps the
order of every scheme: the diagram shows what extra accuracy then costs.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from shear_cell.plate.simulator import Simulator, max_dt
from shear_cell.scenes import load_scene

SCHEMES = ("euler", "rk2", "rk4")


def run(scene, seed: int, duration: float) -> tuple[np.ndarray, float]:
    """Plate angle at every sample (rad) and the wall time of the run (s)."""
    t0 = time.perf_counter()
    gt = Simulator(scene, seed).run(duration)
    return gt.phi, time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default="deterministic")
    ap.add_argument("--duration", type=float, default=20.0, help="simulated time (s)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default="bench/out")
    ap.add_argument("--set", dest="overrides", action="append", default=[],
                    help="scene override (default: output.rate=10, since steps never cross a sample time)")
    args = ap.parse_args()
    if not args.overrides:
        args.overrides = ["output.rate=10"]

    base = load_scene(args.scene, args.overrides)
    dt_top = max_dt(base, "rk4")
    dts = [dt_top / 2 ** k for k in range(1, 8)]
    ref_scene = replace(base, integrator=replace(base.integrator, scheme="rk4", dt=dts[-1] / 8))
    run(ref_scene, args.seed, 1.0)  # JIT warm-up outside the timings
    phi_ref, t_ref = run(ref_scene, args.seed, args.duration)
    rows = []
    for scheme in SCHEMES:
        for dt in dts:
            if dt > max_dt(base, scheme):
                continue
            sc = replace(base, integrator=replace(base.integrator, scheme=scheme, dt=dt))
            times = []
            for _ in range(args.repeat):
                phi, wall = run(sc, args.seed, args.duration)
                times.append(wall)
            err = float(np.max(np.abs(phi - phi_ref)))
            rows.append({"scheme": scheme, "dt": dt, "error_rad": err, "wall_s": statistics.median(times)})
            print(f"{scheme:6s} dt={dt:.3e} s  error={err:.3e} rad  wall={rows[-1]['wall_s']:.4f} s")
    orders = {}
    for scheme in SCHEMES:
        r = [x for x in rows if x["scheme"] == scheme and x["error_rad"] > 1e-13]
        if len(r) >= 2:
            slope = np.polyfit(np.log([x["dt"] for x in r]), np.log([x["error_rad"] for x in r]), 1)[0]
            orders[scheme] = float(slope)
            print(f"{scheme}: measured order {slope:.2f}")
    # cost of a target accuracy, as ratios against rk4, measured in this run
    for target in (1e-4, 1e-6, 1e-8):
        best = {}
        for scheme in SCHEMES:
            ok = [x["wall_s"] for x in rows if x["scheme"] == scheme and x["error_rad"] <= target]
            if ok:
                best[scheme] = min(ok)
        if "rk4" in best:
            ratios = ", ".join(f"{s} {best[s] / best['rk4']:.2f}x" for s in best)
            print(f"error <= {target:g} rad: cheapest wall time relative to rk4: {ratios}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "work_precision.json").write_text(json.dumps(
        {"scene": args.scene, "duration": args.duration, "reference_wall_s": t_ref,
         "rows": rows, "orders": orders}, indent=2))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.5))
    for scheme in SCHEMES:
        r = [x for x in rows if x["scheme"] == scheme]
        ax.loglog([x["wall_s"] for x in r], [max(x["error_rad"], 1e-16) for x in r], "o-",
                  label=f"{scheme} (order {orders.get(scheme, float('nan')):.1f})")
    ax.set_xlabel("wall time (s)")
    ax.set_ylabel("max plate-angle error (rad)")
    ax.set_title(f"work-precision, scene {args.scene}, {args.duration:g} s simulated")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "work_precision.png", dpi=100)
    print(f"wrote {out / 'work_precision.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
