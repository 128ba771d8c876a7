"""The shear_cell node graph for full ROS 2 installs.

    ros2 launch shear_cell shear_cell.launch.py scene:=paper duration:=60 \
        real_time_factor:=1 seed:=0 bag:=/tmp/shear_bag storage:=mcap

The same graph, parameter files (share/shear_cell/config/<node>.yaml) and
use_sim_time as ``shear-cell bringup`` (which runs without ROS tooling).
plate_sim owns /clock (use_sim_time false); every other node follows it.
With duration > 0 plate_sim exits at that simulated time once the graph is
idle, and this launch then shuts the rest down (SIGINT; the recorder
finalizes its bag). The motor's drive profile comes from config/motor.yaml
(bringup copies it from the scene instead); set it with motor_speed:=...
"""
from __future__ import annotations

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from launch import LaunchDescription

# Same table as shear_cell.nodes.graph.GRAPH (launch files do not import the package).
NODES = ("recorder", "statistics", "torque_estimator", "encoder", "motor", "plate_sim")


def generate_launch_description() -> LaunchDescription:
    """Declare the arguments and the six nodes."""
    share = get_package_share_directory("shear_cell")
    config = os.path.join(share, "config")
    args = {
        "scene": ("paper", "scene name or YAML path"),
        "seed": ("0", "simulation seed"),
        "duration": ("0.0", "simulated seconds before plate_sim stops (0 = run until stopped)"),
        "real_time_factor": ("1.0", "simulated seconds per wall second (0 = as fast as possible)"),
        "bag": ("", "bag directory for the recorder ('' = ./shear_cell_<UTC time>)"),
        "storage": ("mcap", "bag storage: mcap or sqlite3"),
        "motor_speed": ("0.005", "motor speed omega_D (rad/s)"),
    }
    actions: list = [DeclareLaunchArgument(k, default_value=v, description=d) for k, (v, d) in args.items()]
    cfg = {k: LaunchConfiguration(k) for k in args}
    extra = {
        "plate_sim": {"scene": cfg["scene"],
                      "seed": ParameterValue(cfg["seed"], value_type=int),
                      "duration": ParameterValue(cfg["duration"], value_type=float),
                      "real_time_factor": ParameterValue(cfg["real_time_factor"], value_type=float)},
        "recorder": {"path": cfg["bag"], "storage": cfg["storage"]},
        "motor": {"speed": ParameterValue(cfg["motor_speed"], value_type=float)},
    }
    nodes = {}
    for name in NODES:
        params = [os.path.join(config, f"{name}.yaml"),
                  {"use_sim_time": name != "plate_sim"}, extra.get(name, {})]
        nodes[name] = Node(package="shear_cell", executable=name, name=name, output="screen",
                           parameters=params, sigterm_timeout="30")
        actions.append(nodes[name])
    # plate_sim exits by itself at `duration`: then stop the graph (recorder finalizes the bag).
    actions.append(RegisterEventHandler(OnProcessExit(
        target_action=nodes["plate_sim"], on_exit=[EmitEvent(event=Shutdown(reason="plate_sim finished"))])))
    return LaunchDescription(actions)
