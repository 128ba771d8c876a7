"""``shear-cell analyze``: every statistic of the study from a rosbag2 bag, with a report."""
from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from shear_cell.errors import ParameterError


def register(subparsers: Any) -> None:
    """Add the ``analyze`` verb."""
    parser = subparsers.add_parser(
        "analyze", help="analyse a rosbag2 bag (torque PDFs, friction law, spectrum, slip events)",
        description="Stream the encoder samples of BAGDIR (MCAP or sqlite3), estimate the torque "
                    "tau = kappa (theta_D - phi) - I phi'' with the torque_estimator's code, and write "
                    "DIR/results.json (dotted keys, SI units), one PNG per figure and a self-contained "
                    "DIR/report.html. kappa and I come from the scene the bag carries, or --config.",
    )
    parser.add_argument("bag", metavar="BAGDIR", help="rosbag2 bag directory")
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory (created)")
    parser.add_argument("--config", metavar="analysis.yaml",
                        help="analysis options (YAML mapping; defaults: config/analysis.yaml)")
    parser.add_argument("--encoder-topic", default="/encoder/joint_states", metavar="TOPIC",
                        help="sensor_msgs/JointState topic with [motor, plate] angles (rad)")
    parser.add_argument("--torque-topic", default=None, metavar="TOPIC",
                        help="geometry_msgs/WrenchStamped torque topic to summarize as recorded_torque.* "
                             "(e.g. /torque/estimate); used alone when the bag has no encoder topic")
    parser.add_argument("--joints", default="motor,plate", metavar="MOTOR,PLATE",
                        help="joint names of the motor and plate angles (default: motor,plate)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override an analysis option, e.g. --set window=31 (repeatable)")
    parser.add_argument("--no-report", action="store_true", help="write results.json only (no figures)")
    bar = parser.add_mutually_exclusive_group()
    bar.add_argument("--progress", dest="progress", action="store_true", default=None,
                     help="always show the progress bar (default: when stderr is a terminal)")
    bar.add_argument("--no-progress", dest="progress", action="store_false", help="never show the progress bar")
    parser.set_defaults(func=run)


def _load_options(path: str | None, overrides: list[str]) -> Any:
    import yaml

    from shear_cell.analysis.options import options_from_mapping, parse_option_items

    data: dict[str, Any] = {}
    if path is not None:
        p = Path(path)
        if not p.is_file():
            raise ParameterError("--config", path, "an existing YAML file")
        loaded = yaml.safe_load(p.read_text()) or {}
        if not isinstance(loaded, dict):
            raise ParameterError("--config", path, "a YAML mapping of analysis options")
        data.update(loaded)
    data.update(parse_option_items(overrides))
    return options_from_mapping(data)


def run(args: argparse.Namespace) -> int:
    """Analyse, write results.json and the report, print a summary; returns the exit code."""
    from shear_cell.analysis.pipeline import analyze_bag, write_results_json
    from shear_cell.progress import Progress

    opts = _load_options(args.config, args.overrides)
    joints = tuple(j.strip() for j in args.joints.split(","))
    if len(joints) != 2:
        raise ParameterError("--joints", args.joints, "two comma-separated joint names")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    bar: Progress | None = None

    def progress(done: int, total: int) -> None:
        nonlocal bar
        if bar is None:
            bar = Progress(max(total, 1), "analyze", unit="samples", enabled=args.progress)
        bar.update(done)

    try:
        res = analyze_bag(args.bag, options=opts, encoder_topic=args.encoder_topic,
                          joints=(joints[0], joints[1]), torque_topic=args.torque_topic, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    write_results_json(res, out / "results.json")
    flat = res.to_flat()
    if not args.no_report:
        from shear_cell.analysis.report import write_report

        report = write_report(res, out, title=f"shear_cell analysis of {args.bag}")
    print(f"analysed {res.n_samples} samples ({res.duration:g} s, {res.grid_phi.size} grid points)")
    for key in ("torque.mean", "torque.std", "torque.skewness", "torque.gamma_shape", "autocorrelation.phi_c",
                "friction.tau0", "friction.gamma", "friction.omega0", "stochastic_torque.D", "stochastic_torque.a",
                "events.count", "events.velocity_threshold", "events.duration.exponent",
                "events.duration.peak_mode", "velocity.mean", "recorded_torque.mean", "recorded_torque.std"):
        if key not in flat:
            continue
        v = flat[key]
        print(f"  {key} = {v:.6g}" if isinstance(v, float) and math.isfinite(v) else f"  {key} = {v}")
    for note in res.notes:
        print(f"  note: {note}")
    print(f"results: {out / 'results.json'}")
    if not args.no_report:
        print(f"report: {report}")
    return 0
