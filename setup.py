"""ament_python package ``agv_graph_control`` (colcon build, or pip install)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "agv_graph_control"
#: Node executables: ``ros2 run agv_graph_control <name>``.
NODES = ("vehicle", "supervisor", "monitor", "scheduler", "traffic", "dispatcher", "vda5050_bridge",
         "clock")


def files(pattern):
    """Return the files (not folders) matching ``pattern``, sorted."""
    from os.path import isfile
    return sorted(p for p in glob(pattern) if isfile(p))


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "benchmarks", "benchmarks.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/launch", files("launch/*_launch.py")),
        ("share/" + PACKAGE + "/config", files("config/*.yaml")),
        ("share/" + PACKAGE + "/config/graphs", files("config/graphs/*")),
        # The node executables of `ros2 run agv_graph_control <name>`: small wrappers in
        # lib/<package>/, on both routes (pip ignores setup.cfg's install_scripts, so
        # console scripts would land in bin/ there). Only `agv` is a console script.
        ("lib/" + PACKAGE, ["resource/lib/" + name for name in NODES]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="agv_graph_control maintainers",
    maintainer_email="agv-graph-control@example.org",
    description="Safe cooperative AGV traffic control on guide-path graphs "
    "(Ghrist & Koditschek): math core, simulators and ROS 2 nodes.",
    license="Apache-2.0",
    python_requires=">=3.10",
    entry_points={
        "console_scripts": ["agv = agv_graph_control.cli.main:main"],
        # The fixture agv_system and the markers ros/slow in every pytest session
        # (agv_graph_control.testing, docs/testing.md).
        "pytest11": ["agv_graph_control = agv_graph_control.testing.pytest_plugin"],
    },
)
