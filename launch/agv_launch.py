"""Any agv_graph_control system from a params file, with ros2launch (ros2 launch).

    ros2 launch agv_graph_control agv_launch.py config:=pattern_demo
    ros2 launch agv_graph_control agv_launch.py config:=/path/to/my_system.yaml namespace:=fleet_a

Starts one node per top-level key of the file, exactly as ``agv run`` does: the part
of the key before the first '_' names the executable (vehicle_x -> vehicle,
supervisor, scheduler, monitor), the key is the node's name, and the file (checked as
``agv run`` checks it) is its params file. ``config`` is a path or the name of a bundled
config (circulating, pattern_demo, navigate_demo, single_demo, blocking_zones_demo).
``namespace`` (default none) puts every node and its topics under /NAMESPACE, so
that several systems share one ROS_DOMAIN_ID. ``autostart:=false`` starts the managed
nodes (vehicles, supervisor, scheduler) unconfigured, for ``ros2 lifecycle set`` (default: they configure
and activate themselves). A config with simulated VDA 5050 AGVs (``vda5050agv_*`` sections) is
refused: their broker and bridge are started by ``agv run``. Works with a full ROS 2 install and
with the pip route once launch and launch_ros are installed beside the package
(they are not on PyPI: build them from source); ``agv run`` needs neither.
"""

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
    return LaunchDescription([
        DeclareLaunchArgument("config", default_value="circulating",
                              description="params file path, or the name of a bundled config"),
        DeclareLaunchArgument("namespace", default_value="",
                              description="ROS namespace of every node and topic (default: none)"),
        DeclareLaunchArgument("autostart", default_value="true",
                              description="false: the managed nodes (vehicles, supervisor, scheduler) start "
                              "unconfigured, for ros2 lifecycle set"),
        OpaqueFunction(function=_nodes),
    ])
