"""``shear-cell bag``: inspect a rosbag2 bag, recover one whose writer died."""
from __future__ import annotations

import argparse
from typing import Any

from shear_cell.errors import BagError
from shear_cell.recording.reader import BagReader
from shear_cell.recording.recover import bag_state, recover_bag


def register(subparsers: Any) -> None:
    """Add the ``bag`` verb (``bag recover DIR``, ``bag info DIR``)."""
    parser = subparsers.add_parser(
        "bag", help="inspect a bag, or recover one whose writer died",
        description="Bags whose writer was killed, ran out of disk or was cut short have no MCAP footer "
                    "(or a hot sqlite3 journal) and a missing or provisional metadata.yaml; readers refuse "
                    "them. 'recover' keeps every complete chunk (MCAP) or committed transaction (sqlite3) and "
                    "finishes the bag in place; 'info' says whether a bag is finished and what it holds.",
    )
    sub = parser.add_subparsers(dest="bag_command", metavar="COMMAND", required=True)
    rec = sub.add_parser("recover", help="finish a bag whose writer died (in place)",
                         description="Scan the storage file, keep every complete chunk / committed "
                                     "transaction, cut the incomplete tail, write the summary, footer and "
                                     "metadata.yaml (with the scene and seed the writer stored at its start).")
    rec.add_argument("bag", metavar="BAGDIR", help="bag directory (or a bare .mcap / .db3 file)")
    rec.set_defaults(func=run_recover)
    info = sub.add_parser("info", help="whether a bag is finished, its topics and message counts")
    info.add_argument("bag", metavar="BAGDIR", help="bag directory (or a bare .mcap / .db3 file)")
    info.set_defaults(func=run_info)


def run_recover(args: argparse.Namespace) -> int:
    """Recover, print what was kept; returns the exit code."""
    report = recover_bag(args.bag)
    what = "was finished already" if report.was_finished else "recovered"
    span = f"{report.start_ns / 1e9:.9g} .. {report.end_ns / 1e9:.9g} s" if report.message_count else "no messages"
    print(f"bag {report.path} ({report.storage}) {what}: {report.message_count} messages, log time {span}")
    for topic, count in report.counts.items():
        print(f"  {topic}: {count} messages")
    for note in report.notes:
        print(f"  note: {note}")
    return 0


def run_info(args: argparse.Namespace) -> int:
    """Print the state, topics and counts of a bag; returns the exit code (1: unfinished)."""
    state = bag_state(args.bag)
    if not state.recoverable:
        raise BagError(f"{args.bag}: not a bag: {state.reason}")
    if not state.finished:
        print(f"bag {args.bag}: unfinished: {state.reason}")
        print(f"  recover it with: shear-cell bag recover {args.bag}")
        return 1
    with BagReader(args.bag) as bag:
        meta = bag.metadata
        print(f"bag {args.bag} ({meta['storage']}): finished, {meta['message_count']} messages, "
              f"{meta['duration_ns'] / 1e9:.9g} s from {meta['start_ns'] / 1e9:.9g} s")
        for topic, msgtype in bag.topics.items():
            print(f"  {topic}: {bag.message_count(topic)} x {msgtype}")
        if bag.seed is not None:
            print(f"  seed {bag.seed}" + (f", scene {bag.scene.name!r}" if bag.scene is not None else ""))
    return 0
