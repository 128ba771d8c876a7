"""``shear-cell demo``: the main job, end to end.

Simulated cell -> ROS 2 node graph (``shear-cell bringup``: motor,
plate_sim, encoder, torque_estimator, statistics, recorder as separate
processes) -> rosbag2 bag -> offline analysis (``shear-cell analyze``:
results.json, report.html, figures). Prints the analysis summary and the
report path. The README's main command runs this verb.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any


def register(subparsers: Any) -> None:
    """Add the ``demo`` verb."""
    p = subparsers.add_parser(
        "demo", help="run the main job: node graph -> bag -> analysis report",
        description="Bring up the node graph on a scene, record a bag, analyse it and write the report.")
    p.add_argument("--scene", default="paper", help="scene name or YAML path (default: %(default)s)")
    p.add_argument("--duration", type=float, default=600.0, metavar="SIM_SECONDS",
                   help="simulated time (s) (default: %(default)s)")
    p.add_argument("--real-time-factor", type=float, default=0.0, metavar="R",
                   help="simulated seconds per wall second; 0 = as fast as the graph keeps up "
                        "without losing messages (default: %(default)s)")
    p.add_argument("--seed", type=int, default=1, help="simulation seed (default: %(default)s)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="scene override (repeatable)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output directory (default: out/demo_<UTC time>); holds bag/ and report/")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Bring up, record, analyse; returns the exit code."""
    from shear_cell.cli.main import build_parser

    out = Path(args.out or Path("out") / time.strftime("demo_%Y%m%d_%H%M%S", time.gmtime())).resolve()
    out.mkdir(parents=True, exist_ok=True)
    bag = out / "bag"
    parser = build_parser()
    bring = ["bringup", "--scene", args.scene, "--duration", repr(args.duration),
             "--real-time-factor", repr(args.real_time_factor), "--seed", str(args.seed),
             "--bag", str(bag)]
    for o in args.overrides:
        bring += ["--set", o]
    print("== 1/2 node graph -> bag:", " ".join(bring), flush=True)
    ns = parser.parse_args(bring)
    code = int(ns.func(ns) or 0)
    if code != 0:
        print(f"demo: bringup failed (exit {code}); bag and logs under {out}")
        return code
    ana = ["analyze", str(bag), "--out", str(out / "report")]
    print("== 2/2 offline analysis:", " ".join(ana), flush=True)
    ns = parser.parse_args(ana)
    code = int(ns.func(ns) or 0)
    print(f"demo: {'done' if code == 0 else 'analysis failed'}; everything is under {out}")
    return code
