"""``shear-cell scenes``: list the shipped scenes (or print one, resolved)."""
from __future__ import annotations

import argparse
from typing import Any

from shear_cell.scenes import list_scenes, load_scene, scene_to_yaml


def register(subparsers: Any) -> None:
    """Add the ``scenes`` verb."""
    parser = subparsers.add_parser(
        "scenes", help="list the shipped scenes",
        description="List the shipped scenes with their descriptions, or print one scene "
                    "fully resolved (every parameter, SI units) with --show.",
    )
    parser.add_argument("--show", metavar="SCENE", help="print this scene (name or YAML path) fully resolved")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help="override a parameter of the --show scene (repeatable)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """List the scenes, or print one resolved; returns the exit code."""
    if args.show:
        print(scene_to_yaml(load_scene(args.show, args.overrides)), end="")
        return 0
    scenes = list_scenes()
    width = max((len(n) for n in scenes), default=0)
    for name, description in scenes.items():
        print(f"{name:<{width}}  {description}")
    return 0
