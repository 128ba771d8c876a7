"""``shear-cell analyze``: every statistic of the study from a rosbag2 bag, with a report.

Every input is checked before the analysis starts (options, joint names, the
output directory), and the output directory is created only once the
analysis has succeeded: a failed run leaves no empty ``--out`` behind.
"""
from __future__ import annotations

import argparse
import math
import shutil
import sys
from pathlib import Path
from typing import Any

from shear_cell.errors import ParameterError
from shear_cell.progress import Heartbeat

__all__ = ["load_options", "make_out_dir", "parse_joints", "register", "run"]


def register(subparsers: Any) -> None:
    """Add the ``analyze`` verb."""
    parser = subparsers.add_parser(
        "analyze", help="analyse a rosbag2 bag (torque PDFs, friction law, spectrum, slip events)",
        description="Stream the encoder samples of BAGDIR (MCAP or sqlite3), estimate the torque "
                    "tau = kappa (theta_D - phi) - I phi'' with the torque_estimator's code, and write "
                    "DIR/results.json (dotted keys, SI units), one PNG per figure and a self-contained "
                    "DIR/report.html. kappa, I and the encoder resolution come from the scene the bag "
                    "carries, or from --config / --set (e.g. --set kappa=0.36 --set inertia=0.01 "
                    "--set resolution=3e-5 for a bag without a scene).",
    )
    parser.add_argument("bag", metavar="BAGDIR", help="rosbag2 bag directory")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="output directory (created when the analysis succeeds; may exist)")
    parser.add_argument("--config", metavar="analysis.yaml",
                        help="analysis options (YAML mapping; defaults: config/analysis.yaml)")
    parser.add_argument("--encoder-topic", default="encoder/joint_states", metavar="TOPIC",
                        help="sensor_msgs/JointState topic with [motor, plate] angles (rad); a relative name "
                             "resolves under the bag's namespace (a bag of 'bringup --namespace cell2': "
                             "/cell2/encoder/joint_states), an absolute one is used as it is "
                             "(default: encoder/joint_states)")
    parser.add_argument("--torque-topic", default=None, metavar="TOPIC",
                        help="geometry_msgs/WrenchStamped torque topic to summarize as recorded_torque.* "
                             "(e.g. torque/estimate, resolved as --encoder-topic); used alone when the bag has "
                             "no encoder topic")
    parser.add_argument("--joints", default="motor,plate", metavar="MOTOR,PLATE",
                        help="joint names of the motor and plate angles (default: motor,plate)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override an analysis option, e.g. --set window=31 (repeatable)")
    parser.add_argument("--no-report", action="store_true", help="write results.json only (no figures)")
    bar = parser.add_mutually_exclusive_group()
    bar.add_argument("--progress", dest="progress", action="store_true", default=None,
                     help="always show the progress bar (default: a bar on a terminal, a line every "
                          "few seconds otherwise)")
    bar.add_argument("--no-progress", dest="progress", action="store_false", help="never show progress")
    parser.add_argument("--progress-interval", type=float, default=None, metavar="SECONDS",
                        help="seconds between progress lines when stderr is not a terminal (default: 5)")
    parser.set_defaults(func=run)


def load_options(path: str | None, overrides: list[str] | tuple[str, ...]) -> Any:
    """Analysis options from a YAML file and ``OPTION=VALUE`` items (items win).

    Returns
    -------
    shear_cell.analysis.options.AnalysisOptions

    Raises
    ------
    ParameterError
        Missing, unreadable or non-mapping ``--config``; a malformed item, an
        unknown option or a value of the wrong type or range (named).
    """
    # Deferred: yaml and the analysis package load only when the verb runs.
    import yaml  # noqa: PLC0415

    from shear_cell.analysis.options import options_from_mapping, parse_option_items  # noqa: PLC0415

    data: dict[str, Any] = {}
    if path is not None:
        p = Path(path)
        if not p.is_file():
            raise ParameterError("--config", path, "an existing YAML file")
        try:
            loaded = yaml.safe_load(p.read_text(encoding="utf-8")) or {}
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
            raise ParameterError("--config", path, f"a readable UTF-8 YAML file ({err})") from err
        if not isinstance(loaded, dict):
            raise ParameterError("--config", path, "a YAML mapping of analysis options")
        data.update(loaded)
    items = parse_option_items(list(overrides))
    data.update(items)
    try:
        return options_from_mapping(data)
    except ParameterError:
        raise
    except (TypeError, ValueError) as err:
        # a value of the wrong type that the options' own checks did not name: name the items
        given = [f"{k}={v!r}" for k, v in items.items()] or [f"--config {path}"]
        raise ParameterError("--set", ", ".join(given), f"values of each option's type ({err})") from err


def parse_joints(text: str) -> tuple[str, str]:
    """``MOTOR,PLATE`` -> the two joint names (non-empty, distinct).

    Raises
    ------
    ParameterError
        Not two non-empty distinct names.
    """
    names = tuple(j.strip() for j in text.split(","))
    if len(names) != 2 or not all(names) or names[0] == names[1]:
        raise ParameterError("--joints", text, "two different comma-separated joint names, e.g. motor,plate")
    return names[0], names[1]


def make_out_dir(path: str | Path) -> Path | None:
    """Create the output directory ``path`` (and missing parents) before any work.

    Returns
    -------
    Path or None
        The topmost directory this call created (remove it to undo), None
        if ``path`` existed already.

    Raises
    ------
    ParameterError
        ``path`` is an existing file, or cannot be created or written.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ParameterError("--out", str(path), "a directory (new or existing), not an existing file")
    top = None
    for d in (p, *p.absolute().parents):
        if d.exists():
            break
        top = d
    try:
        p.mkdir(parents=True, exist_ok=True)
        probe = p / ".shear_cell_write_test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        if top is not None:
            shutil.rmtree(top, ignore_errors=True)
        raise ParameterError("--out", str(path), f"a directory that can be created and written ({err})") from err
    return top


def run(args: argparse.Namespace) -> int:
    """Analyse, write results.json and the report, print a summary; returns the exit code."""
    opts = load_options(args.config, args.overrides)
    joints = parse_joints(args.joints)
    interval = args.progress_interval
    if interval is not None and not (math.isfinite(interval) and interval > 0):
        raise ParameterError("--progress-interval", interval, "a number of seconds > 0")
    out = Path(args.out)
    created = make_out_dir(out)
    try:
        return _analyze(args, opts, joints, out)
    except BaseException:
        # nothing half-made is left behind: a directory this run created goes with its failure
        if created is not None:
            shutil.rmtree(created, ignore_errors=True)
        raise


def _analyze(args: argparse.Namespace, opts: Any, joints: tuple[str, str], out: Path) -> int:
    # Deferred: the analysis loads scipy and numba (seconds); `shear-cell --help` must not.
    from shear_cell.analysis.pipeline import analyze_bag, write_results_json  # noqa: PLC0415
    from shear_cell.analysis.report import summary_lines, write_report  # noqa: PLC0415
    from shear_cell.offline import simulate_encoder  # noqa: PLC0415
    from shear_cell.progress import LOG_INTERVAL, Progress  # noqa: PLC0415

    bar: Progress | None = None
    every = LOG_INTERVAL if args.progress_interval is None else float(args.progress_interval)
    fits = Heartbeat("fits and uncertainties" + (" (the bootstrap bias correction simulates the record once more)"
                                                if opts.friction_bias_correction == "bootstrap" else ""),
                     0.0 if args.progress is False else every, prefix="analyze", stream=sys.stderr)

    def progress(done: int, total: int) -> None:
        nonlocal bar
        if bar is None:
            bar = Progress(max(total, 1), "analyze", unit="samples", enabled=args.progress, log_interval=every)
        bar.update(done)
        if done >= total and not fits.started:   # every sample read: the rest has no sample count
            bar.close()
            fits.__enter__()

    try:
        # the bootstrap bias correction re-simulates the bag's scene: the analysis is given the simulator
        res = analyze_bag(args.bag, options=opts, encoder_topic=args.encoder_topic, joints=joints,
                          torque_topic=args.torque_topic, progress=progress, simulate=simulate_encoder)
    finally:
        if bar is not None:
            bar.close()
        fits.__exit__(None, None, None)
    report: Path | None = None
    try:
        results = write_results_json(res, out / "results.json")
        if not args.no_report:
            report = write_report(res, out, title=f"shear_cell analysis of {args.bag}")
    except OSError as err:
        raise ParameterError("--out", str(out), f"a directory with room for the results ({err})") from err
    print(f"analysed {res.n_samples} samples ({res.duration:g} s, {len(res.grid)} grid points)")
    for line in summary_lines(res):
        print(f"  {line}")
    print(f"results: {results}")
    if report is not None:
        print(f"report: {report}")
    return 0
