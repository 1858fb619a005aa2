"""The fleet demo for users with a full ROS 2 install (ros2 launch agv_graph_control fleet_launch.py).

Reads the fleet config (default config/fleet_demo.yaml, or ``config:=PATH``), writes the
nodes' params file into ``workdir:=DIR`` (default a new temporary folder; the vehicles' state
files, the dispatcher's queue file and the region supervisors' state files go there too) and
starts the traffic supervisor (one per region with ``fleet.regions`` > 1), the dispatcher and
one vehicle process per AGV (and a ``clock`` node first with ``fleet.real_time_factor``: simulated
time). ``autostart:=false`` starts the managed ones unconfigured, for ``ros2 lifecycle set``
(docs/ros.md, "ros2 launch with autostart:=false"). A fleet of ``vehicle_kind: vda5050`` is refused
(its broker and bridge are started by ``agv run``). Works with a full ROS 2 install and with the
pip route once launch and launch_ros are installed beside the package (they are not on PyPI:
build them from source); ``agv run config/fleet_demo.yaml`` needs neither (and can also host K
vehicles per process).
"""

import os
import tempfile

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _nodes(context):
    from pathlib import Path

    from agv_graph_control.nodes.fleet_config import read_fleet_config
    from agv_graph_control.nodes.fleet_runner import check_parameters, plan
    from agv_graph_control.nodes.run_config import parse_bool

    spec = read_fleet_config(Path(LaunchConfiguration("config").perform(context)),
                             {"vehicles_per_process": 1})
    if spec["fleet"].get("vehicle_kind") == "vda5050":
        from agv_graph_control.nodes.fleet_config import FleetConfigError

        raise FleetConfigError(f"{spec['config']}: vehicle_kind vda5050 runs simulated VDA 5050 AGVs behind an "
                               "MQTT broker and the vda5050_bridge node, which this launch file does not start: "
                               f"run agv run {spec['config']}")
    check_parameters(spec)  # what a node would refuse at start-up, refused before any starts (as agv run)
    workdir = LaunchConfiguration("workdir").perform(context) or tempfile.mkdtemp(prefix="agv-fleet-")
    params, procs = plan(spec, Path(workdir), parse_bool(LaunchConfiguration("autostart").perform(context),
                                                          "autostart"))
    out = []
    for name, _ in procs:
        exe = "vehicle" if name.startswith("vehicle_") else "traffic" if name.startswith("traffic") else name
        out.append(Node(package="agv_graph_control", executable=exe, name=name, parameters=[str(params)],
                        output="screen", emulate_tty=True))
    return out


def generate_launch_description():
    default = os.path.join(get_package_share_directory("agv_graph_control"), "config", "fleet_demo.yaml")
    return LaunchDescription([
        DeclareLaunchArgument("config", default_value=default, description="fleet config (a 'fleet:' YAML)"),
        DeclareLaunchArgument("workdir", default_value="", description="folder for the params, state and "
                              "queue files (default: a new temporary folder)"),
        DeclareLaunchArgument("autostart", default_value="true",
                              description="false: the managed nodes (traffic, dispatcher, vehicles) start "
                              "unconfigured, for ros2 lifecycle set"),
        OpaqueFunction(function=_nodes),
    ])
