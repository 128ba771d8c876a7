"""The node graph of one shear cell for full ROS 2 installs.

    ros2 launch shear_cell shear_cell.launch.py scene:=paper duration:=60 \
        real_time_factor:=1 seed:=0 bag:=/tmp/shear_bag storage:=mcap namespace:=/cell1

The nodes come from :func:`shear_cell.graph.plan`, the function
``shear-cell bringup`` starts its processes from, so the same arguments run
the same experiment: the same parameter files (share/shear_cell/config),
parameters, namespace and remappings. ``motor_speed`` ('' = the scene's
drive) becomes the scene override ``drive.omega``, so the recorded scene
says what ran; ``overrides`` takes further scene overrides separated by
spaces. plate_sim owns the cell's /clock; under a ``namespace`` every node
remaps /clock into it, so two cells launched side by side keep their own
time. With ``duration`` > 0 plate_sim exits at that simulated time once the
graph is idle; when any node exits (plate_sim at the end, or a node that
dies) the launch shuts the whole graph down (SIGINT to every node at once;
each drains its input until its producers have exited, so the estimator's
last samples still reach the recorder, which then finalizes the bag).
Every parameter is checked against the nodes' tables before any node
starts (``shear_cell.nodes.tables.check_launches``), and each node gets the
launch process's pid in ``$SHEAR_CELL_PARENT_PID``: should ``ros2 launch``
be killed (even with SIGKILL), the nodes stop by themselves, the recorder
finalizing its bag.
"""
from __future__ import annotations

import os

from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription
from shear_cell.graph import Experiment, plan
from shear_cell.nodes.stopping import PARENT_ENV
from shear_cell.nodes.tables import check_launches
from shear_cell.share import share_path

ARGUMENTS = {
    "scene": ("paper", "scene name or YAML path"),
    "overrides": ("", "scene overrides section.key=value, separated by spaces"),
    "seed": ("0", "simulation seed"),
    "duration": ("0.0", "simulated seconds before plate_sim stops (0 = run until stopped)"),
    "real_time_factor": ("1.0", "simulated seconds per wall second (0 = as fast as the graph keeps up)"),
    "bag": ("", "bag directory for the recorder ('' = ./shear_cell_<UTC time>)"),
    "storage": ("mcap", "bag storage: mcap or sqlite3"),
    "namespace": ("/", "ROS namespace of the cell, e.g. /cell2"),
    "motor_speed": ("", "motor speed omega_D (rad/s); '' = the scene's drive"),
}


def experiment(values: dict[str, str]) -> Experiment:
    """The experiment of the launch arguments (strings, as ros2 launch gives them)."""
    speed = values["motor_speed"].strip()
    return Experiment(scene=values["scene"], overrides=tuple(values["overrides"].split()),
                      seed=int(values["seed"]), duration=float(values["duration"]),
                      real_time_factor=float(values["real_time_factor"]), bag=values["bag"],
                      storage=values["storage"], namespace=values["namespace"],
                      motor_speed=float(speed) if speed else None)


def _nodes(context: object) -> list[object]:
    values = {k: LaunchConfiguration(k).perform(context) for k in ARGUMENTS}
    config = share_path("config")
    actions: list[object] = []
    for launch in check_launches(plan(experiment(values)), config):
        node = Node(package="shear_cell", executable=launch.name, name=launch.name,
                    namespace="" if launch.namespace == "/" else launch.namespace, output="screen",
                    parameters=[str(config / launch.config), launch.parameter_dict()],
                    remappings=list(launch.remaps), sigterm_timeout="30",
                    additional_env={PARENT_ENV: str(os.getpid())})
        actions.append(node)
        # any node exiting (plate_sim at the end of the run, or a node that died) stops the graph
        actions.append(RegisterEventHandler(OnProcessExit(
            target_action=node, on_exit=[EmitEvent(event=Shutdown(reason=f"{launch.fqn} exited"))])))
    return actions


def generate_launch_description() -> LaunchDescription:
    """Declare the arguments; the nodes are planned once their values are known."""
    declared = [DeclareLaunchArgument(k, default_value=v, description=d) for k, (v, d) in ARGUMENTS.items()]
    return LaunchDescription([*declared, OpaqueFunction(function=_nodes)])
