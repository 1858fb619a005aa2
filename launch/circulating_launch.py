"""Circulating demo for users with a full ROS 2 install (ros2 launch agv_graph_control circulating_launch.py).

Starts the two vehicles and the supervisor with the bundled params file
config/circulating.yaml (or the one given as ``config:=PATH``). The pip route
has no launch package: use ``agv run`` there.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    default = os.path.join(get_package_share_directory("agv_graph_control"), "config",
                           "circulating.yaml")
    config = LaunchConfiguration("config")
    nodes = [
        Node(package="agv_graph_control", executable=exe, name=name, parameters=[config],
             output="screen", emulate_tty=True)
        for exe, name in (("vehicle", "vehicle_x"), ("vehicle", "vehicle_y"),
                          ("supervisor", "supervisor"))
    ]
    return LaunchDescription([
        DeclareLaunchArgument("config", default_value=default,
                              description="ROS params file with vehicle_x, vehicle_y, supervisor"),
        *nodes,
    ])
