"""Any agv_graph_control system from a params file, for users with a full ROS 2 install.

    ros2 launch agv_graph_control agv_launch.py config:=pattern_demo
    ros2 launch agv_graph_control agv_launch.py config:=/path/to/my_system.yaml

Starts one node per top-level key of the file, exactly as ``agv run`` does: the part
of the key before the first '_' names the executable (vehicle_x -> vehicle,
supervisor, scheduler, monitor), the key is the node's name, and the whole file is
its params file. ``config`` is a path or the name of a bundled config
(circulating, pattern_demo, single_demo, blocking_zones_demo).
"""

from pathlib import Path

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from agv_graph_control.cli.run import find_config, read_config


def _nodes(context):
    path = find_config(LaunchConfiguration("config").perform(context))
    nodes, _ = read_config(Path(path))
    return [Node(package="agv_graph_control", executable=kind, name=name, parameters=[str(path)],
                 output="screen", emulate_tty=True)
            for name, kind, _ in nodes]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("config", default_value="circulating",
                              description="params file path, or the name of a bundled config"),
        OpaqueFunction(function=_nodes),
    ])
