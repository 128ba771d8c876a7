"""``shear-cell simulate``: run a scene offline and record a rosbag2 bag."""
from __future__ import annotations

import argparse
from typing import Any

from shear_cell.offline import DEFAULT_CHUNK, simulate_to_bag
from shear_cell.scenes import load_scene


def register(subparsers: Any) -> None:
    """Add the ``simulate`` verb."""
    parser = subparsers.add_parser(
        "simulate", help="simulate a scene offline into a rosbag2 bag",
        description="Simulate SCENE for --duration seconds of simulated time and write a rosbag2 "
                    "bag (format version 9) with the topics of msg_docs/topics.yaml: /clock, "
                    "/shear_cell/scene, /motor/command, /ground_truth/joint_states, "
                    "/ground_truth/friction, /encoder/joint_states.",
    )
    parser.add_argument("scene", metavar="SCENE", help="shipped scene name (see 'shear-cell scenes') or YAML path")
    parser.add_argument("--duration", type=float, required=True, metavar="SECONDS",
                        help="simulated time (s), > 0")
    parser.add_argument("--seed", type=int, required=True, metavar="N", help="random seed (integer >= 0), recorded")
    parser.add_argument("--out", required=True, metavar="BAGDIR", help="bag directory to create (must not exist)")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap",
                        help="rosbag2 storage plugin (default: mcap)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help="override a scene parameter, e.g. --set plate.inertia=0.02 (repeatable)")
    parser.add_argument("--chunk", type=float, default=DEFAULT_CHUNK, metavar="SECONDS",
                        help=f"simulated seconds per chunk (memory bound; default {DEFAULT_CHUNK:g})")
    bar = parser.add_mutually_exclusive_group()
    bar.add_argument("--progress", dest="progress", action="store_true", default=None,
                     help="always show the progress bar (default: when stderr is a terminal)")
    bar.add_argument("--no-progress", dest="progress", action="store_false", help="never show the progress bar")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Validate, simulate, record, print a summary; returns the exit code."""
    scene = load_scene(args.scene, args.overrides)
    result = simulate_to_bag(scene, args.seed, args.duration, args.out, storage=args.storage,
                             chunk_duration=args.chunk, progress=args.progress)
    print(f"bag: {result.path} ({result.storage}), scene {scene.name!r}, seed {result.seed}, "
          f"{result.duration:g} s simulated in {result.wall_time:.1f} s")
    for topic, count in result.counts.items():
        print(f"  {topic}: {count} messages")
    print(f"  mean plate velocity {result.mean_velocity:.6g} rad/s (omega_D {scene.drive.omega:g} rad/s), "
          f"stuck {100 * result.stuck_fraction:.1f}% of the time")
    return 0
