"""launch/shear_cell.launch.py and ``shear-cell bringup`` run the same experiment.

``launch``/``launch_ros`` are not installed here, so the launch file's
``generate_launch_description`` runs against a minimal fake of the launch API
that only records what it is given (the nodes' executables, namespaces,
parameter files and values, remappings, event handlers). The bringup side is
the real command line ``shear-cell bringup`` would run, parsed back as ROS
parses ``--ros-args``. What this cannot show: that ros2 launch itself starts
these nodes (it is the same launch_ros API the ROS 2 docs describe).
"""
from __future__ import annotations

import argparse
import importlib.util
import sys
import types
from pathlib import Path

import pytest
import yaml

from shear_cell.cli import bringup
from shear_cell.graph import START_ORDER, Experiment, plan

ROOT = Path(__file__).resolve().parents[1]


class _Recorded:
    """Stands for any launch class: keeps its arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _Declare(_Recorded):
    def __init__(self, name, default_value="", description=""):
        super().__init__(name, default_value=default_value, description=description)
        self.name, self.default_value = name, default_value


class _Config:
    def __init__(self, name):
        self.name = name

    def perform(self, context):
        return context[self.name]


class _Node(_Recorded):
    pass


class _Opaque(_Recorded):
    pass


@pytest.fixture
def launch_file(monkeypatch):
    fakes = {
        "launch": {"LaunchDescription": _Recorded},
        "launch.actions": {"DeclareLaunchArgument": _Declare, "EmitEvent": _Recorded, "OpaqueFunction": _Opaque,
                           "RegisterEventHandler": _Recorded},
        "launch.event_handlers": {"OnProcessExit": _Recorded},
        "launch.events": {"Shutdown": _Recorded},
        "launch.substitutions": {"LaunchConfiguration": _Config},
        "launch_ros": {},
        "launch_ros.actions": {"Node": _Node},
    }
    for name, attrs in fakes.items():
        mod = types.ModuleType(name)
        for k, v in attrs.items():
            setattr(mod, k, v)
        monkeypatch.setitem(sys.modules, name, mod)
    spec = importlib.util.spec_from_file_location("shear_cell_launch", ROOT / "launch" / "shear_cell.launch.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _launch_nodes(mod, **arguments):
    """Run the launch description with ``name:=value`` arguments; return nodes and exit handlers."""
    desc = mod.generate_launch_description()
    entities = desc.args[0]
    context = {e.name: e.default_value for e in entities if isinstance(e, _Declare)}
    unknown = set(arguments) - set(context)
    assert not unknown, unknown
    context.update(arguments)
    (opaque,) = [e for e in entities if isinstance(e, _Opaque)]
    actions = opaque.kwargs["function"](context)
    nodes = [a for a in actions if isinstance(a, _Node)]
    handlers = [a.args[0] for a in actions if not isinstance(a, _Node)]
    return nodes, handlers


def _parse_ros_args(cmd):
    """(executable, namespace, params file, parameters, remaps) of a node command line."""
    i = cmd.index("--ros-args")
    exe = Path(cmd[0]).name if i == 1 else cmd[i - 1].rsplit(".", 1)[-1]
    out = {"ns": "", "file": None, "params": {}, "remaps": []}
    args = cmd[i + 1:]
    for flag, value in zip(args[::2], args[1::2], strict=True):
        if flag == "--params-file":
            out["file"] = value
        elif flag == "-r" and value.startswith("__ns:="):
            out["ns"] = value.split(":=", 1)[1]
        elif flag == "-r":
            out["remaps"].append(tuple(value.split(":=", 1)))
        elif flag == "-p":
            key, text = value.split(":=", 1)
            out["params"][key] = yaml.safe_load(text)
        else:
            raise AssertionError(f"unexpected {flag} {value}")
    return exe, out


def _bringup_commands(argv):
    from shear_cell.cli.main import build_parser
    ns: argparse.Namespace = build_parser().parse_args(["bringup", *argv])
    exp = bringup.experiment(ns, Path(ns.bag))
    return [bringup.command(launch) for launch in plan(exp)]


CASES = [
    ({"bag": "/tmp/same_bag"}, ["--duration", "0", "--bag", "/tmp/same_bag"]),  # the defaults otherwise
    ({"scene": "sliding", "seed": "3", "duration": "5.0", "real_time_factor": "0", "bag": "/tmp/x/bag",
      "storage": "sqlite3", "namespace": "/cell2", "motor_speed": "0.3",
      "overrides": "plate.inertia=0.02 landscape.D=1e-4"},
     ["--scene", "sliding", "--seed", "3", "--duration", "5.0", "--real-time-factor", "0", "--bag", "/tmp/x/bag",
      "--storage", "sqlite3", "--namespace", "/cell2", "--motor-speed", "0.3", "--set", "plate.inertia=0.02",
      "--set", "landscape.D=1e-4"]),
]


@pytest.mark.parametrize(("launch_args", "bringup_args"), CASES)
def test_launch_and_bringup_start_the_same_nodes(launch_file, launch_args, bringup_args):
    nodes, handlers = _launch_nodes(launch_file, **launch_args)
    commands = _bringup_commands(bringup_args)
    assert [n.kwargs["executable"] for n in nodes] == list(START_ORDER)
    for node, cmd in zip(nodes, commands, strict=True):
        exe, got = _parse_ros_args(cmd)
        kw = node.kwargs
        assert exe == kw["executable"] == kw["name"]
        assert got["ns"] == (kw["namespace"] or "")
        assert got["file"] == kw["parameters"][0]
        assert got["params"] == kw["parameters"][1], kw["name"]
        assert got["remaps"] == kw["remappings"]
    # every node's exit shuts the launch down (as bringup stops the graph when any node exits)
    assert len(handlers) == len(nodes)
    for h, node in zip(handlers, nodes, strict=True):
        assert h.kwargs["target_action"] is node
        (emit,) = h.kwargs["on_exit"]
        assert type(emit.kwargs["event"]).__name__ == "_Recorded" and "reason" in emit.kwargs["event"].kwargs


def test_launch_defaults_follow_the_scene_drive(launch_file):
    """No motor_speed: nothing overrides the scene's drive (the motor takes it from the scene)."""
    nodes, _ = _launch_nodes(launch_file, scene="sliding")
    by_name = {n.kwargs["name"]: n.kwargs["parameters"][1] for n in nodes}
    assert by_name["plate_sim"]["scene_overrides"] == [""]
    assert "speed" not in by_name["motor"] and "profile" not in by_name["motor"]
    nodes, _ = _launch_nodes(launch_file, scene="sliding", motor_speed="0.005")
    sim = {n.kwargs["name"]: n.kwargs["parameters"][1] for n in nodes}["plate_sim"]
    assert sim["scene_overrides"] == ["drive.omega=0.005"]
    assert plan(Experiment(scene="sliding", motor_speed=0.005))[-1].parameter_dict() == sim
