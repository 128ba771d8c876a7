"""``shear-cell``: the command-line tool, a thin layer over the core.

Each verb lives in its own module ``shear_cell.cli.<verb>`` exposing
``register(subparsers)`` (adds its parser, with ``--help``, and sets
``func``) so adding a verb touches one file and this list.
"""
from __future__ import annotations

import argparse
import contextlib
import functools
import importlib
import os
import sys
import warnings
from collections.abc import Sequence
from typing import TextIO

from shear_cell.errors import ShearCellError
from shear_cell.scenes import SceneWarning

VERBS = ("scenes", "simulate", "analyze", "bringup", "sweep", "demo", "bag")


def build_parser() -> argparse.ArgumentParser:
    """Return the ``shear-cell`` argument parser with every available verb."""
    parser = argparse.ArgumentParser(
        prog="shear-cell",
        description="Granular shear-cell simulation, ROS 2 node graph and rosbag2 analysis.",
    )
    sub = parser.add_subparsers(dest="verb", metavar="VERB", required=True)
    for verb in VERBS:
        importlib.import_module(f"shear_cell.cli.{verb}").register(sub)
    return parser


#: exit code of a run stopped by Ctrl-C (128 + SIGINT), as a shell reports it
EXIT_INTERRUPTED = 130


def _show_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                  file: TextIO | None = None, line: str | None = None, *, verb: str) -> None:
    """Warnings of the package as one plain line (``shear-cell VERB: warning: ...``), others as Python prints them."""
    if issubclass(category, SceneWarning):
        print(f"shear-cell {verb}: warning: {message}", file=file or sys.stderr)
    else:
        _python_showwarning(message, category, filename, lineno, file, line)


_python_showwarning = warnings.showwarning


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the process exit code (2 on bad input, 130 on Ctrl-C)."""
    args = build_parser().parse_args(argv)
    warnings.showwarning = functools.partial(_show_warning, verb=args.verb)
    try:
        return int(args.func(args) or 0)
    except ShearCellError as err:
        print(f"shear-cell {args.verb}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"shear-cell {args.verb}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # the reader of our stdout went away (`shear-cell bag info X | head`): not an error of ours
        with contextlib.suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
