"""The parameter table of every node, and the checks of a planned graph (pure: no rclpy).

Each node declares its parameters from its table here (``ShearCellNode.PARAMS``,
plus :data:`~shear_cell.nodes.params.COMMON_PARAMS`) and checks the values
together with its cross-parameter check (:data:`CHECKS`). Because the tables
need no ROS, ``shear-cell bringup`` and the launch file check a whole
:func:`~shear_cell.graph.plan` against them before any node starts
(:func:`check_launches`): an unknown node or parameter name (with the known
names), a value of the wrong type, out of range, or refused by the node's
own check is a :class:`~shear_cell.errors.ParameterError`, never a node that
exits after the graph started (or, for an unknown name, silently ignores it,
as rclpy does).
"""
from __future__ import annotations

import difflib
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from shear_cell.errors import ParameterError
from shear_cell.graph import NODE_NAMES, NodeLaunch, ParamValue
from shear_cell.nodes.params import COMMON_PARAMS, Param, polling_params
from shear_cell.scenes.drive_rules import MOTOR_KEYS, PROFILES, check_drive

__all__ = ["CHECKS", "ENCODER", "ENCODER_BACKENDS", "FROM_SCENE", "MAX_SPEED", "MOTOR", "PLATE_SIM",
           "RECORDER", "ROS_PARAMS", "STATISTICS", "TABLES", "TORQUE_ESTIMATOR", "check_launches",
           "check_values", "coerce", "known_params", "unknown_parameter"]

MAX_SPEED = 60.0
"""Largest motor speed of the apparatus (rad/s), physics.md."""

FROM_SCENE = "scene"
"""Motor ``profile`` value: the drive section of the latched scene."""

ENCODER_BACKENDS: tuple[str, ...] = ("sim",)
"""Names of the encoder backends (``shear_cell.nodes.encoder.BACKENDS`` has one class per name)."""

ROS_PARAMS: tuple[Param, ...] = (
    Param("use_sim_time", False, "follow /clock (declared by rclpy itself)"),
)
"""Parameters every rclpy node has without declaring them."""


#: defaults of the motor's command latency and of plate_sim's largest lead over the motor's clock (s);
#: the lead must stay below the latency for every command to reach the simulation before it applies
COMMAND_LATENCY_S = 1.0
MOTOR_LEAD_S = 0.9

MOTOR: tuple[Param, ...] = (
    Param("profile", FROM_SCENE, "drive profile: 'scene' = the latched scene's drive section; "
          "constant, steps, ramps = from speed, times, speeds", choices=(FROM_SCENE, *PROFILES),
          read_only=True),
    Param("speed", 0.005, "motor angular velocity omega_D (rad/s): initial value of the profile "
          "(with profile 'scene': set to the scene's drive.omega); a live change overrides the "
          "profile from now + command_latency", low=0.0, high=MAX_SPEED),
    Param("times", [0.0], "profile breakpoint times (s of simulated time), strictly increasing "
          "(steps, ramps)", read_only=True),
    Param("speeds", [0.005], "profile speeds at the breakpoints (rad/s)", read_only=True),
    Param("ramp_step", 0.1, "time between commands along a ramp (s)", low=1e-3, high=100.0,
          read_only=True),
    Param("max_speed", MAX_SPEED, "largest accepted speed (rad/s)", low=0.0, high=MAX_SPEED,
          read_only=True),
    Param("command_latency", COMMAND_LATENCY_S, "a command applies this long after it is sent (s of "
          f"simulated time); must exceed plate_sim's motor_lead (default {MOTOR_LEAD_S:g} s)", low=0.0,
          high=60.0, read_only=True),
    Param("keepalive_period", 1.0, "repeat the latest command this often (s of simulated time)",
          low=0.01, high=3600.0, read_only=True),
)


PLATE_SIM: tuple[Param, ...] = (
    Param("scene", "paper", "scene name (shipped) or path of a scene YAML file", read_only=True),
    Param("scene_overrides", [""], "scene overrides 'section.key=value' ([''] = none)",
          read_only=True),
    Param("seed", 0, "seed of every random stream of the simulation", low=0, high=2**63 - 1,
          read_only=True),
    Param("real_time_factor", 1.0, "simulated seconds per wall second; 0 = as fast as the "
          "graph keeps up", low=0.0, high=1000.0),
    Param("duration", 0.0, "stop at this simulated time and exit when the graph is idle (s); "
          "0 = run until stopped", low=0.0, high=1e9, read_only=True),
    Param("tick_period", 0.01, "wall-clock period of simulation steps (s)",
          low=0.001, high=1.0, read_only=True),
    Param("clock_rate", 100.0, "largest rate of /clock (Hz of simulated time): one message "
          "per step, skipped when less than 1/clock_rate of simulated time passed since the "
          "last one (the final time of a run is always sent)", low=0.1, high=1e6,
          read_only=True),
    Param("min_step", 0.05, "smallest simulated time per step triggered by a progress report "
          "(real_time_factor 0, or held back by max_lead) (s), so steps are batches, not "
          "single samples (capped at max_lead / 2)", low=0.0, high=10.0, read_only=True),
    Param("max_step", 0.2, "largest simulated time per step (s): bounds the bursts of "
          "ground truth (2 messages per sample) the DDS transport must absorb at once",
          low=0.001, high=60.0, read_only=True),
    Param("max_lead", 0.8, "largest lead of simulated time over the slowest paced node (s); "
          "capped so that no topic queue (depth 1000) can fill", low=0.001, high=60.0,
          read_only=True),
    Param("motor_lead", MOTOR_LEAD_S, "largest lead of simulated time over the motor's clock (s): the motor "
          f"stamps its commands command_latency (default {COMMAND_LATENCY_S:g} s) ahead of its clock, so any "
          "lead below that keeps every command ahead of the simulation", low=0.001, high=60.0, read_only=True),
    Param("pace_on", ["motor", "encoder", "torque_estimator", "statistics", "recorder"],
          "nodes (under this node's namespace) whose progress bounds the simulation; those not "
          "in graph_nodes are ignored", read_only=True),
    Param("settle", 1.0, "idle time of the graph before exiting after duration (s of wall "
          "time)", low=0.0, high=60.0, read_only=True),
    Param("startup_wait", 5.0, "if none of the paced nodes is on the ROS graph after this long "
          "(s of wall time), run alone in real time", low=0.0, high=3600.0, read_only=True),
    Param("peer_timeout", 5.0, "a paced node silent for this long (s of wall time; nodes report "
          "at least every 0.5 s) is lost", low=0.5, high=3600.0, read_only=True),
    Param("on_peer_loss", "stop", "what a lost peer does: 'stop' ends the run cleanly (exit "
          "code 3), 'wait' holds the simulation until the peer reports again",
          choices=("stop", "wait"), read_only=True),
    Param("hung_timeout", 60.0, "with on_peer_loss 'stop': a lost peer still on the ROS graph (hung, or "
          "starved of CPU on a loaded machine) holds the simulation this long (s of wall time) before "
          "the run ends; a peer gone from the graph (dead) ends it at once", low=0.0, high=86400.0,
          read_only=True),
)


ENCODER: tuple[Param, ...] = (
    Param("backend", "sim", "source of the samples", choices=ENCODER_BACKENDS, read_only=True),
    Param("joint_names", ["motor", "plate"], "names of the two joints in encoder/joint_states: "
          "[motor joint (theta_D), plate joint (phi)]", read_only=True),
    Param("rate", 0.0, "sample rate (Hz); 0 = the scene's encoder.rate", low=0.0, high=1e6,
          read_only=True),
    Param("resolution", -1.0, "quantization step (rad); 0 = ideal; < 0 = the scene's "
          "encoder.resolution", low=-1.0, high=1.0, read_only=True),
    Param("jitter", -1.0, "sample-time jitter std (s); < 0 = the scene's encoder.jitter",
          low=-1.0, high=1.0, read_only=True),
    Param("seed", -1, "jitter seed; -1 = the scene's seed", low=-1, high=2**63 - 1,
          read_only=True),
    *polling_params("ground-truth messages"),
)


TORQUE_ESTIMATOR: tuple[Param, ...] = (
    Param("joint_names", ["motor", "plate"], "joints of encoder/joint_states to use: [motor joint "
          "(theta_D), plate joint (phi)], found by name in any order", read_only=True),
    Param("window", 51, "Savitzky-Golay window (samples, odd)", low=5, high=10001, read_only=True),
    Param("polyorder", 3, "Savitzky-Golay polynomial order", low=2, high=10, read_only=True),
    Param("kappa", -1.0, "spring stiffness (N m/rad); < 0 = the scene's spring.kappa",
          low=-1.0, high=1e3, read_only=True),
    Param("inertia", -1.0, "moment of inertia (kg m^2); < 0 = the scene's plate.inertia",
          low=-1.0, high=1e3, read_only=True),
    Param("rate", 0.0, "encoder sample rate (Hz); 0 = the scene's encoder.rate, or measured from "
          "the stamps when there is no scene", low=0.0, high=1e6, read_only=True),
    Param("angle_grid", True, "also publish tau on the uniform plate-angle grid", read_only=True),
    Param("grid_step", 1e-3, "plate-angle grid step (rad)", low=1e-6, high=1.0, read_only=True),
    *polling_params("encoder messages"),
)


STATISTICS: tuple[Param, ...] = (
    Param("window", 100_000, "torque samples in the rolling PDF and moments", low=10,
          high=10_000_000, read_only=True),
    Param("torque_min", 0.0, "lowest torque bin edge (N m)", low=-1e3, high=1e3, read_only=True),
    Param("torque_max", 0.3, "highest torque bin edge (N m)", low=-1e3, high=1e3, read_only=True),
    Param("bins", 60, "torque bins", low=1, high=10_000, read_only=True),
    Param("publish_period", 1.0, "period of statistics/torque_pdf (s of simulated time)",
          low=1e-3, high=1e6, read_only=True),
    Param("velocity_threshold", -1.0, "slipping means estimated plate velocity above this (rad/s); "
          "< 0 = the encoder's noise floor (shear_cell.statistics.threshold.velocity_noise_floor of "
          "encoder_resolution, encoder_rate, estimator_window, estimator_polyorder), as the analysis",
          low=-1.0, high=100.0, read_only=True),
    Param("encoder_resolution", -1.0, "encoder resolution (rad) for the noise floor; < 0 = the "
          "scene's encoder.resolution", low=-1.0, high=1.0, read_only=True),
    Param("encoder_rate", 0.0, "encoder sample rate (Hz) for the noise floor; 0 = the scene's "
          "encoder.rate, or measured from the stamps when there is no scene", low=0.0, high=1e6,
          read_only=True),
    Param("estimator_window", 51, "Savitzky-Golay window of the torque estimator (samples): the "
          "noise floor depends on it", low=5, high=10001, read_only=True),
    Param("estimator_polyorder", 3, "Savitzky-Golay order of the torque estimator", low=2, high=10,
          read_only=True),
    Param("event_window", 1000, "slip events in the rolling duration PDF", low=1,
          high=1_000_000, read_only=True),
    Param("duration_min", 1e-3, "lowest duration bin edge (s)", low=1e-9, high=1e6, read_only=True),
    Param("duration_max", 100.0, "highest duration bin edge (s)", low=1e-9, high=1e9,
          read_only=True),
    Param("duration_bins", 50, "log-spaced duration bins", low=1, high=10_000, read_only=True),
    *polling_params("messages"),
)


RECORDER: tuple[Param, ...] = (
    Param("path", "", "output bag directory (must not exist); '' = ./shear_cell_<UTC time>",
          read_only=True),
    Param("storage", "mcap", "rosbag2 storage plugin", choices=("mcap", "sqlite3"), read_only=True),
    Param("compression", "auto", "MCAP chunk compression; auto = zstd for mcap, none for sqlite3 (which "
          "takes none only)", choices=("auto", "zstd", "lz4", "none"), read_only=True),
    Param("flush_period", 0.5, "longest wall time a written message waits before it is in the file "
          "(MCAP chunk closed, sqlite3 commit): what a SIGKILL of the recorder can lose (s)",
          low=0.05, high=60.0, read_only=True),
    Param("topics", [""], "topics to record (contract names, e.g. encoder/joint_states); [''] = "
          "every topic of msg_docs/topics.yaml", read_only=True),
    Param("batch", 300, "messages buffered before one bulk write (larger = cheaper, later)",
          low=1, high=100_000, read_only=True),
    Param("process_period", 0.005, "wall-clock period of polling and bulk writes (s)",
          low=0.0005, high=1.0, read_only=True),
    Param("write_period", 0.02, "longest wall time between bulk writes when fewer than batch "
          "messages are buffered (s); bounds the recorder's progress latency", low=0.0,
          high=10.0, read_only=True),
    Param("poll", True, "take the 1 kHz topics in batches (no executor callback per "
          "message) rather than by callbacks", read_only=True),
)


def _joint_names(values: Mapping[str, Any]) -> None:
    names = list(values["joint_names"])
    if len(names) != 2 or len(set(names)) != 2 or not all(names):
        raise ParameterError("joint_names", names, "two distinct names [motor joint, plate joint]")


def _check_motor(values: Mapping[str, Any]) -> None:
    if values["profile"] == FROM_SCENE:
        check_drive("constant", values["speed"], [], [], keys=MOTOR_KEYS, max_speed=values["max_speed"])
        return
    times = values["times"] if values["profile"] != "constant" else []
    speeds = values["speeds"] if values["profile"] != "constant" else []
    check_drive(values["profile"], values["speed"], list(times), list(speeds), keys=MOTOR_KEYS,
                max_speed=values["max_speed"])


def _check_torque_estimator(values: Mapping[str, Any]) -> None:
    if values["window"] % 2 == 0:
        raise ParameterError("window", values["window"], "an odd number of samples")
    if not values["polyorder"] < values["window"]:
        raise ParameterError("polyorder", values["polyorder"], f"polyorder < window = {values['window']}")
    _joint_names(values)


def _check_statistics(values: Mapping[str, Any]) -> None:
    if not values["torque_min"] < values["torque_max"]:
        raise ParameterError("torque_max", values["torque_max"], f"> torque_min = {values['torque_min']}")
    if not values["duration_min"] < values["duration_max"]:
        raise ParameterError("duration_max", values["duration_max"],
                             f"> duration_min = {values['duration_min']}")
    if values["estimator_window"] % 2 == 0 or not values["estimator_polyorder"] < values["estimator_window"]:
        raise ParameterError("estimator_window", values["estimator_window"],
                             f"an odd number of samples > estimator_polyorder = {values['estimator_polyorder']}")


def _no_check(values: Mapping[str, Any]) -> None:
    return None


def _check_recorder(values: Mapping[str, Any]) -> None:
    if values["storage"] == "sqlite3" and values["compression"] not in ("auto", "none"):
        raise ParameterError("compression", values["compression"], "auto or none with storage sqlite3")


TABLES: Mapping[str, tuple[Param, ...]] = {
    "motor": MOTOR, "plate_sim": PLATE_SIM, "encoder": ENCODER, "torque_estimator": TORQUE_ESTIMATOR,
    "statistics": STATISTICS, "recorder": RECORDER}
"""Parameter table of each node (its own parameters; COMMON_PARAMS come on top)."""

CHECKS: Mapping[str, Callable[[Mapping[str, Any]], None]] = {
    "motor": _check_motor, "plate_sim": _no_check, "encoder": _joint_names,
    "torque_estimator": _check_torque_estimator, "statistics": _check_statistics, "recorder": _check_recorder}
"""Cross-parameter check of each node (raises ParameterError), on the full set of values."""

assert set(TABLES) == set(CHECKS) == set(NODE_NAMES)


def known_params(node: str) -> dict[str, Param]:
    """Every parameter ``node`` accepts: its table, COMMON_PARAMS and rclpy's own."""
    if node not in TABLES:
        raise ParameterError("node", node, f"one of {', '.join(NODE_NAMES)}")
    return {p.name: p for p in TABLES[node] + COMMON_PARAMS + ROS_PARAMS}


def coerce(spec: Param, value: object) -> ParamValue:
    """``value`` as the ROS type of ``spec`` (an integer for a double parameter becomes a float).

    Raises
    ------
    ParameterError
        A value of another type (ROS refuses it at start-up) or out of range.
    """
    default = spec.default
    want: type = type(default[0]) if isinstance(default, list) and default else type(default)
    is_list = isinstance(default, list)
    items = value if is_list and isinstance(value, list) else [value]
    if is_list != isinstance(value, list):
        kind = f"a list of {want.__name__}" if is_list else f"a {want.__name__}"
        raise ParameterError(spec.name, value, kind)
    out: list[Any] = []
    for item in items:
        got: Any = item
        if want is float and isinstance(got, int) and not isinstance(got, bool):
            got = float(got)
        if type(got) is not want:
            kind = f"a list of {want.__name__}" if is_list else f"a {want.__name__}"
            raise ParameterError(spec.name, value, kind)
        if isinstance(got, float) and not math.isfinite(got) and spec.low is None and spec.high is None:
            raise ParameterError(spec.name, value, "a finite number")
        out.append(got)
    result: ParamValue = out if is_list else out[0]
    if not is_list:
        spec.check(result)
    return result


def unknown_parameter(node: str, name: str, value: object, known: Sequence[str] | None = None,
                      where: str = "") -> ParameterError:
    """The error for a parameter ``node`` does not have: the known names, the closest first."""
    names = list(known_params(node) if known is None else known)
    close = difflib.get_close_matches(name, names, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    key = f"{where}{node}:{name}" if where else name
    return ParameterError(key, value, f"a parameter of {node}{hint}: {', '.join(names)}")


def check_values(node: str, values: Mapping[str, object], where: str = "") -> dict[str, ParamValue]:
    """Check parameters given to ``node`` (names, types, ranges, the node's own check).

    Parameters
    ----------
    node : str
        Node name.
    values : mapping
        Parameter name -> value (as ROS would read it from ``-p NAME:=VALUE``).
    where : str
        Prefix of the error key (e.g. ``'--param '``).

    Returns
    -------
    dict
        The values as the node's ROS types (integers for double parameters as floats).
    """
    table = known_params(node)
    out: dict[str, ParamValue] = {}
    for name, value in values.items():
        if name not in table:
            raise unknown_parameter(node, name, value, where=where)
        try:
            out[name] = coerce(table[name], value)
        except ParameterError as err:
            raise ParameterError(f"{where}{node}:{name}", value, err.allowed) from None
    return out


def _file_values(path: Path) -> dict[str, object]:
    """``/**: ros__parameters`` (or ``<node>: ros__parameters``) of a ROS params file."""
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except (OSError, yaml.YAMLError) as err:
        raise ParameterError("--params-file", str(path), f"a readable ROS params YAML file ({err})") from err
    out: dict[str, object] = {}
    for section in doc.values() if isinstance(doc, dict) else ():
        if isinstance(section, dict) and isinstance(section.get("ros__parameters"), dict):
            out.update(section["ros__parameters"])
    return out


def check_launches(launches: Sequence[NodeLaunch], config_dir: Path) -> tuple[NodeLaunch, ...]:
    """Check a planned graph as its nodes would at start-up, before any starts.

    For each node: its parameter file and the plan's parameters (names, types,
    ranges), then the node's cross-parameter check on defaults + file +
    parameters.

    Returns
    -------
    tuple of NodeLaunch
        The launches with their parameters as the nodes' ROS types.

    Raises
    ------
    ParameterError
        Naming the node, the parameter, the value and what is allowed.
    """
    out: dict[str, NodeLaunch] = {}
    # producers first (NODE_NAMES order): a value the plan passes on to the nodes downstream
    # (e.g. the estimator's window to statistics) is reported where the user gave it
    for launch in sorted(launches, key=lambda la: NODE_NAMES.index(la.name)):
        table = known_params(launch.name)
        from_file = check_values(launch.name, _file_values(Path(config_dir) / launch.config),
                                 f"{launch.config}: ")
        given = check_values(launch.name, dict(launch.parameters), "--param ")
        values: dict[str, object] = {name: spec.default for name, spec in table.items()}
        values.update(from_file)
        values.update(given)
        try:
            CHECKS[launch.name](values)
        except ParameterError as err:
            raise ParameterError(f"--param {launch.name}:{err.key}", err.value, err.allowed) from None
        out[launch.fqn] = NodeLaunch(launch.name, launch.namespace, launch.config, tuple(given.items()),
                                     launch.remaps)
    return tuple(out[launch.fqn] for launch in launches)
