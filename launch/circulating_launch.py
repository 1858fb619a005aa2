"""The circulating demo with ros2launch: ros2 launch agv_graph_control circulating_launch.py.

Starts the two vehicles and the supervisor of the bundled params file
config/circulating.yaml (or of the one given as ``config:=PATH``, with nodes
vehicle_x, vehicle_y and supervisor), under ``namespace:=NS`` if given; ``autostart:=false``
starts them unconfigured, for ``ros2 lifecycle set``. Works with a
full ROS 2 install and with the pip route once launch and launch_ros are installed
beside the package; ``agv run`` needs neither. ``agv_launch.py`` starts any config.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from agv_graph_control.nodes.run_config import launch_nodes


def _nodes(context):
    specs = launch_nodes(LaunchConfiguration("config").perform(context),
                         LaunchConfiguration("namespace").perform(context),
                         LaunchConfiguration("autostart").perform(context))
    return [Node(package="agv_graph_control", executable=kind, name=name, namespace=ns,
                 parameters=[params], output="screen", emulate_tty=True)
            for name, kind, params, ns in specs]


def generate_launch_description():
    default = os.path.join(get_package_share_directory("agv_graph_control"), "config",
                           "circulating.yaml")
    return LaunchDescription([
        DeclareLaunchArgument("config", default_value=default,
                              description="ROS params file with vehicle_x, vehicle_y, supervisor"),
        DeclareLaunchArgument("namespace", default_value="",
                              description="ROS namespace of every node and topic (default: none)"),
        DeclareLaunchArgument("autostart", default_value="true",
                              description="false: the managed nodes (vehicles, supervisor) start "
                              "unconfigured, for ros2 lifecycle set"),
        OpaqueFunction(function=_nodes),
    ])
