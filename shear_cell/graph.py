"""The node graph of one shear cell (pure, no rclpy): who runs, with what, in which order.

:func:`plan` is the one description of an experiment on the graph: the six
nodes with their namespace, parameter file, parameters and remappings. Both
``shear-cell bringup`` (processes started with ``--ros-args``, see
:meth:`NodeLaunch.ros_arguments`) and ``launch/shear_cell.launch.py``
(``launch_ros`` ``Node`` actions) build their nodes from it, so the same
arguments run the same experiment.

A cell lives in one ROS namespace (``/`` by default): every topic of the
contract but ``/diagnostics`` is resolved under it, and under a namespace
other than ``/`` every node also remaps ``/clock`` to ``<namespace>/clock``,
so each simulated cell keeps its own simulated time (two cells on one ROS
graph run at their own pace, each paced by its own plate_sim).
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from shear_cell.errors import ParameterError
from shear_cell.recording.topics import normalize_namespace

__all__ = [
    "CLOCK_OWNER",
    "GRAPH",
    "NODE_NAMES",
    "START_ORDER",
    "STOP_ORDER",
    "Experiment",
    "NodeLaunch",
    "NodeSpec",
    "ParamValue",
    "fqn",
    "node",
    "param_text",
    "parse_param_text",
    "plan",
]

NODE_NAMES = ("motor", "plate_sim", "encoder", "torque_estimator", "statistics", "recorder")
"""Node names of the graph (= executable names = names in msg_docs/topics.yaml)."""

CLOCK_OWNER = "plate_sim"
"""The node that publishes the cell's simulated time (every other node follows it)."""

START_ORDER = ("recorder", "statistics", "torque_estimator", "encoder", "motor", "plate_sim")
"""Consumers first, the clock owner last (it waits for the others anyway: start-up readiness)."""

STOP_ORDER = ("motor", "plate_sim", "encoder", "torque_estimator", "statistics", "recorder")
"""SIGINT order at the end of a run: producers first, the recorder last (bag finalized)."""

ParamValue = bool | int | float | str | list[str] | list[float] | list[int] | list[bool]
"""A ROS parameter value as the nodes declare them."""


@dataclass(frozen=True)
class NodeSpec:
    """One node of the graph.

    Attributes
    ----------
    name : str
        Node name = executable name (``ros2 run shear_cell <name>``).
    config : str
        Parameter file under ``config/`` (ROS 2 params YAML, ``/**: ros__parameters``).
    use_sim_time : bool
        Whether the node follows the cell's /clock (every node but the clock owner).
    """

    name: str
    config: str
    use_sim_time: bool = True

    @property
    def module(self) -> str:
        """Python module of the node (``python -m`` fallback)."""
        return f"shear_cell.nodes.{self.name}"


GRAPH: tuple[NodeSpec, ...] = tuple(
    NodeSpec(name, f"{name}.yaml", use_sim_time=(name != CLOCK_OWNER)) for name in NODE_NAMES)
"""Every node of a cell."""


def node(name: str) -> NodeSpec:
    """The :class:`NodeSpec` called ``name`` (ParameterError if there is none)."""
    for spec in GRAPH:
        if spec.name == name:
            return spec
    raise ParameterError("node", name, f"one of {', '.join(NODE_NAMES)}")


def fqn(namespace: str, name: str) -> str:
    """Fully qualified node name, e.g. ``fqn('/cell2', 'encoder') == '/cell2/encoder'``."""
    return f"{normalize_namespace(namespace).rstrip('/')}/{name}"


def param_text(value: ParamValue) -> str:
    """A parameter value as ``--ros-args -p NAME:=VALUE`` text (YAML, which ROS parses back)."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ParameterError("parameter", value, "a finite number")
    text: str = yaml.safe_dump(value, default_flow_style=True, width=1_000_000)
    return text.removesuffix("\n").removesuffix("\n...").strip()


def parse_param_text(text: str) -> ParamValue:
    """The value ROS reads from ``-p NAME:=TEXT`` (YAML scalar or flow sequence)."""
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        return text
    if value is None:
        return text
    if isinstance(value, (bool, int, float, str, list)):
        return value
    return text


@dataclass(frozen=True)
class Experiment:
    """What to run: a scene on the graph of one cell, for how long, into which bag.

    Attributes
    ----------
    scene : str
        Shipped scene name or scene YAML path.
    overrides : tuple of str
        Scene overrides ``section.key=value``.
    seed : int
        Simulation seed.
    duration : float
        Simulated time after which plate_sim stops (s); 0 = until stopped.
    real_time_factor : float
        Simulated seconds per wall second; 0 = as fast as the graph keeps up.
    bag : str
        Recorder output directory ('' = the recorder's default).
    storage : str
        Bag storage, ``mcap`` or ``sqlite3``.
    namespace : str
        ROS namespace of the cell (``/`` = none).
    motor_speed : float or None
        omega_D (rad/s) instead of the scene's ``drive.omega`` (becomes the
        scene override ``drive.omega=...``, so the recorded scene says what ran);
        None = the scene's drive.
    params : tuple of (node, name, value)
        Further node parameters (``value`` as command-line text, parsed like ROS does).
    """

    scene: str = "paper"
    overrides: tuple[str, ...] = ()
    seed: int = 0
    duration: float = 0.0
    real_time_factor: float = 1.0
    bag: str = ""
    storage: str = "mcap"
    namespace: str = "/"
    motor_speed: float | None = None
    params: tuple[tuple[str, str, str], ...] = field(default=())

    def scene_overrides(self) -> tuple[str, ...]:
        """The overrides plate_sim applies (``motor_speed`` last, so it wins)."""
        extra = () if self.motor_speed is None else (f"drive.omega={float(self.motor_speed)!r}",)
        return tuple(self.overrides) + extra


@dataclass(frozen=True)
class NodeLaunch:
    """One node as :func:`plan` starts it.

    Attributes
    ----------
    name : str
        Node name = executable.
    namespace : str
        Normalized ROS namespace (``/`` = root).
    config : str
        Parameter file name under ``config/`` (loaded first).
    parameters : tuple of (str, value)
        Parameters set after the file (they win).
    remaps : tuple of (str, str)
        Topic remappings ``from -> to``.
    """

    name: str
    namespace: str
    config: str
    parameters: tuple[tuple[str, ParamValue], ...]
    remaps: tuple[tuple[str, str], ...] = ()

    @property
    def fqn(self) -> str:
        """Fully qualified node name."""
        return fqn(self.namespace, self.name)

    def parameter_dict(self) -> dict[str, ParamValue]:
        """``parameters`` as a dict (what ``launch_ros`` takes)."""
        return dict(self.parameters)

    def ros_arguments(self, config_dir: Path) -> list[str]:
        """``--ros-args`` of the process: params file, namespace, remappings, parameters."""
        out = ["--ros-args", "--params-file", str(Path(config_dir) / self.config)]
        if self.namespace != "/":
            out += ["-r", f"__ns:={self.namespace}"]
        for src, dst in self.remaps:
            out += ["-r", f"{src}:={dst}"]
        for name, value in self.parameters:
            out += ["-p", f"{name}:={param_text(value)}"]
        return out


def _user_params(exp: Experiment) -> dict[str, dict[str, ParamValue]]:
    out: dict[str, dict[str, ParamValue]] = {}
    for name, key, text in exp.params:
        node(name)
        if not key:
            raise ParameterError("--param", f"{name}:{key}={text}", "NODE:NAME=VALUE with a parameter NAME")
        out.setdefault(name, {})[key] = parse_param_text(text)
    return out


# Parameters of one node that another node must agree with: (from node, name) -> [(to node, name)].
_SHARED: Mapping[tuple[str, str], Sequence[tuple[str, str]]] = {
    ("torque_estimator", "window"): [("statistics", "estimator_window")],
    ("torque_estimator", "polyorder"): [("statistics", "estimator_polyorder")],
    ("encoder", "resolution"): [("statistics", "encoder_resolution")],
    ("encoder", "rate"): [("torque_estimator", "rate"), ("statistics", "encoder_rate")],
}


def plan(exp: Experiment) -> tuple[NodeLaunch, ...]:
    """The nodes of one cell running ``exp``, in :data:`START_ORDER`.

    Every node gets its ``config/<node>.yaml``, ``use_sim_time`` (true but for
    plate_sim), the namespace and, under a namespace, the remapping of
    ``/clock`` into it. plate_sim gets the scene, overrides (with
    ``motor_speed``), seed, duration and real-time factor; the recorder the
    bag and storage; the motor nothing (it takes the drive from the scene).
    User parameters come last; an encoder ``rate``/``resolution`` or estimator
    ``window``/``polyorder`` given by the user is passed on to the nodes that
    must agree with it (torque_estimator, statistics).

    Raises
    ------
    ParameterError
        Unknown node in ``params``, invalid namespace, non-finite number.
    """
    ns = normalize_namespace(exp.namespace)
    user = _user_params(exp)
    for (src, key), targets in _SHARED.items():
        if key in user.get(src, {}):
            for dst, dst_key in targets:
                user.setdefault(dst, {}).setdefault(dst_key, user[src][key])
    remaps = (("/clock", "clock"),) if ns != "/" else ()
    out = []
    for name in START_ORDER:
        spec = node(name)
        params: dict[str, ParamValue] = {"use_sim_time": spec.use_sim_time}
        if name == CLOCK_OWNER:
            params.update(scene=exp.scene, seed=int(exp.seed), duration=float(exp.duration),
                          real_time_factor=float(exp.real_time_factor),
                          scene_overrides=list(exp.scene_overrides()) or [""])
        elif name == "recorder":
            params.update(path=exp.bag, storage=exp.storage)
        params.update(user.get(name, {}))
        out.append(NodeLaunch(name, ns, spec.config, tuple(params.items()), remaps))
    return tuple(out)

