"""``shear-cell simulate``: run a scene offline and record a rosbag2 bag.

SIGINT (Ctrl-C) and SIGTERM (``timeout``, ``docker stop``, batch schedulers)
stop the run after the current chunk and finish the bag with everything
simulated so far; further signals while it is being finished are noted
and ignored (the bag is always finished). Exit codes: 0 done, 2 bad input
or a bag that could not be written (disk full: the bag keeps what fitted),
130 / 143 stopped by SIGINT / SIGTERM (bag finished).
"""
from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

from shear_cell.errors import ParameterError
from shear_cell.offline import DEFAULT_CHUNK, DEFAULT_SEED, GROUPS, RECORD_DEFAULT, Recording, simulate_to_bag
from shear_cell.scenes import load_scene

_DEFAULT_GROUPS = ",".join(RECORD_DEFAULT.groups)


def register(subparsers: Any) -> None:
    """Add the ``simulate`` verb."""
    parser = subparsers.add_parser(
        "simulate", help="simulate a scene offline into a rosbag2 bag",
        description="Simulate SCENE for --duration seconds of simulated time and write a rosbag2 "
                    "bag (format version 9, MCAP chunks zstd-compressed) with topics of msg_docs/topics.yaml: "
                    "always /shear_cell/scene and /motor/command, plus the --record groups: encoder "
                    "(/encoder/joint_states), ground_truth (/ground_truth/joint_states, /ground_truth/friction), "
                    "clock (/clock). Ctrl-C or SIGTERM stops the run and finishes the bag.",
    )
    parser.add_argument("scene", metavar="SCENE", help="shipped scene name (see 'shear-cell scenes') or YAML path")
    parser.add_argument("--duration", type=float, required=True, metavar="SECONDS",
                        help="simulated time (s), in (0, 2**31 - 1]")
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED, metavar="N",
                        help=f"random seed, in [0, 2**63 - 1], recorded in the bag (default: {DEFAULT_SEED})")
    parser.add_argument("--out", required=True, metavar="BAGDIR", help="bag directory to create (must not exist)")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap",
                        help="rosbag2 storage plugin (default: mcap)")
    parser.add_argument("--record", default=_DEFAULT_GROUPS, metavar="GROUPS",
                        help=f"comma-separated recording groups among {', '.join(GROUPS)}, or 'all' "
                             f"(default: {_DEFAULT_GROUPS})")
    parser.add_argument("--ground-truth-rate", default=None, metavar="HZ",
                        help="rate of the recorded ground truth and clock, output.rate / k "
                             f"(default: {RECORD_DEFAULT.ground_truth_rate:g} Hz, or output.rate if lower; "
                             "'full' = output.rate)")
    parser.add_argument("--compression", choices=("zstd", "lz4", "none"), default=None,
                        help="MCAP chunk compression (default: zstd; sqlite3: none)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help="override a scene parameter, e.g. --set plate.inertia=0.02 (repeatable)")
    parser.add_argument("--chunk", type=float, default=DEFAULT_CHUNK, metavar="SECONDS",
                        help=f"simulated seconds per chunk (memory bound; default {DEFAULT_CHUNK:g})")
    bar = parser.add_mutually_exclusive_group()
    bar.add_argument("--progress", dest="progress", action="store_true", default=None,
                     help="always show the progress bar (default: a bar on a terminal, else a line every few s)")
    bar.add_argument("--no-progress", dest="progress", action="store_false", help="never show progress")
    parser.set_defaults(func=run)


def recording_from_args(record: str, ground_truth_rate: str | None, compression: str | None,
                        output_rate: float) -> Recording:
    """The :class:`Recording` of the command-line options (ParameterError naming the option)."""
    groups = tuple(GROUPS) if record.strip() == "all" else tuple(g.strip() for g in record.split(",") if g.strip())
    unknown = [g for g in groups if g not in GROUPS]
    if unknown or not groups:
        raise ParameterError("--record", record, f"a comma-separated subset of {', '.join(GROUPS)}, or 'all'")
    if ground_truth_rate is None:
        default = RECORD_DEFAULT.ground_truth_rate
        rate = default if default is not None and output_rate % default == 0 and default < output_rate else None
    elif ground_truth_rate.strip() == "full":
        rate = None
    else:
        try:
            rate = float(ground_truth_rate)
        except ValueError:
            raise ParameterError("--ground-truth-rate", ground_truth_rate,
                                 "a rate in Hz that divides output.rate, or 'full'") from None
    rec = Recording(groups=groups, ground_truth_rate=rate, compression=compression)
    try:
        rec.check(output_rate)
    except ParameterError as err:
        raise ParameterError("--ground-truth-rate", ground_truth_rate, err.allowed) from None
    return rec


@contextmanager
def _stop_on_signals() -> Iterator[list[str]]:
    """SIGINT/SIGTERM: note the first (the run stops after its chunk), tell the user about later ones."""
    noted: list[str] = []

    def handler(signum: int, frame: FrameType | None) -> None:
        name = signal.Signals(signum).name
        if noted:
            print(f"shear-cell simulate: {name}: still finishing the bag (it is always finished; "
                  "SIGKILL would leave it to 'shear-cell bag recover')", file=sys.stderr, flush=True)
        else:
            print(f"shear-cell simulate: {name}: stopping after the current chunk and finishing the bag",
                  file=sys.stderr, flush=True)
        noted.append(name)

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield noted
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def run(args: argparse.Namespace) -> int:
    """Validate, simulate, record, print a summary; returns the exit code."""
    scene = load_scene(args.scene, args.overrides)
    record = recording_from_args(args.record, args.ground_truth_rate, args.compression, scene.output.rate)
    with _stop_on_signals() as noted:
        result = simulate_to_bag(scene, args.seed, args.duration, args.out, storage=args.storage,
                                 chunk_duration=args.chunk, progress=args.progress, record=record,
                                 stop=lambda: noted[0] if noted else "")
    size = result.bag_bytes
    print(f"bag: {result.path} ({result.storage}, {size / 1e6:.3g} MB, "
          f"{size / max(result.duration, 1e-300) / 1e3:.3g} kB per simulated second), scene {scene.name!r}, "
          f"seed {result.seed}, {result.duration:g} s simulated in {result.wall_time:.1f} s")
    for topic, count in result.counts.items():
        print(f"  {topic}: {count} messages")
    print(f"  mean plate velocity {result.mean_velocity:.6g} rad/s (omega_D {scene.drive.omega:g} rad/s), "
          f"stuck {100 * result.stuck_fraction:.1f}% of the time")
    if result.stopped:
        print(f"  stopped by {result.stopped} at {result.duration:g} of {args.duration:g} s: the bag is finished "
              "and holds everything simulated until then")
        return 128 + int(signal.Signals[result.stopped])
    return 0
