"""``shear-cell sweep``: one scene, one parameter varied, in parallel."""
from __future__ import annotations

import argparse
from typing import Any

from shear_cell.errors import ParameterError


def register(sub: Any) -> None:
    """Add the ``sweep`` verb."""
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
    """Run the sweep, write sweep.csv / sweep.json / sweep.png, print the fits; returns the exit code."""
    # Deferred: the sweep loads the analysis (scipy, numba) and the figure matplotlib; `shear-cell
    # --help` and the other verbs must not pay for that.
    from shear_cell.analysis.sweep_plot import plot_sweep  # noqa: PLC0415
    from shear_cell.sweep import build_points, open_executor, parse_vary, run_sweep, write_sweep  # noqa: PLC0415

    key, values = parse_vary(args.vary)
    try:
        seeds = [int(s) for s in str(args.seeds).split(",") if s.strip()]
    except ValueError as err:
        raise ParameterError("--seeds", args.seeds, "comma-separated integer seeds") from err
    points = build_points(args.scene, key, values, seeds, args.duration, args.overrides, args.analysis)
    with open_executor(args.executor, workers=args.workers) as ex:
        result = run_sweep(points, ex)
    paths = write_sweep(result, args.out)
    paths["png"] = plot_sweep(result.key, result.rows, result.fits, paths["csv"].parent / "sweep.png")
    for q, f in result.fits.items():
        if "exponent" in f:
            print(f"{q} ~ {key}^{f['exponent']:.3f} (+- {f['exponent_err']:.3f})")
        else:
            print(f"{q}: mean {f['mean']:.3f}, spread {f['spread']:.3f} across {key}")
    for kind, path in paths.items():
        print(f"{kind}: {path}")
    return 0
