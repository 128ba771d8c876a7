"""``shear-cell sweep``: one scene, one parameter varied, in parallel."""
from __future__ import annotations

import argparse

from shear_cell.sweep import build_points, open_executor, parse_vary, run_sweep, write_sweep


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="run a scene for several values of one parameter and fit trends",
                       description="Simulate SCENE for each value of --vary (and each seed) in parallel, "
                                   "analyse each bag, and write sweep.csv, sweep.json and sweep.png. "
                                   "Default: the paper's inertia sweep.")
    p.add_argument("scene", help="scene name (see `shear-cell scenes`) or YAML path")
    p.add_argument("--vary", default="plate.inertia=0.0025,0.005,0.01,0.02,0.04",
                   help="section.key=v1,v2,... (default: %(default)s)")
    p.add_argument("--duration", type=float, required=True, help="simulated time per run (s)")
    p.add_argument("--seeds", default="1", help="comma-separated seeds (default: %(default)s)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene parameter for every run (repeatable)")
    p.add_argument("--analysis-set", dest="analysis", action="append", default=[], metavar="OPTION=VALUE",
                   help="analysis option for every run, e.g. window=11 (repeatable; see config/analysis.yaml). "
                        "Sweeps delimit slip events at velocity_threshold=0.01 rad/s unless this sets it "
                        "(null: the encoder noise floor); see shear_cell/sweep.py")
    p.add_argument("--executor", default="local",
                   help="'local' (process pool) or dask://HOST:PORT (default: %(default)s)")
    p.add_argument("--workers", type=int, default=None, help="local pool size (default: cores)")
    p.add_argument("--out", required=True, help="output directory")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    key, values = parse_vary(args.vary)
    seeds = [int(s) for s in str(args.seeds).split(",") if s.strip()]
    points = build_points(args.scene, key, values, seeds, args.duration, args.overrides, args.analysis)
    with open_executor(args.executor, workers=args.workers) as ex:
        result = run_sweep(points, ex)
    paths = write_sweep(result, args.out)
    for q, f in result.fits.items():
        if "exponent" in f:
            print(f"{q} ~ {key}^{f['exponent']:.3f} (+- {f['exponent_err']:.3f})")
        else:
            print(f"{q}: mean {f['mean']:.3f}, spread {f['spread']:.3f} across {key}")
    for kind, path in paths.items():
        print(f"{kind}: {path}")
    return 0
