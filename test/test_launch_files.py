"""The launch files, checked without launch_ros (not on PyPI): stand-in modules record what they build."""

from __future__ import annotations

import importlib.util
import sys
import types
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


class _Recorder:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


@pytest.fixture
def fake_launch(monkeypatch):
    launch = types.ModuleType("launch")
    launch.LaunchDescription = _Recorder
    actions = types.ModuleType("launch.actions")
    actions.DeclareLaunchArgument = _Recorder
    actions.OpaqueFunction = _Recorder
    subs = types.ModuleType("launch.substitutions")

    class LaunchConfiguration(_Recorder):
        def perform(self, context):
            return context[self.args[0]]
    subs.LaunchConfiguration = LaunchConfiguration
    launch_ros = types.ModuleType("launch_ros")
    ros_actions = types.ModuleType("launch_ros.actions")
    ros_actions.Node = _Recorder
    for name, mod in {"launch": launch, "launch.actions": actions, "launch.substitutions": subs,
                      "launch_ros": launch_ros, "launch_ros.actions": ros_actions}.items():
        monkeypatch.setitem(sys.modules, name, mod)
    return launch


def _load(name):
    spec = importlib.util.spec_from_file_location(name, REPO / "launch" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("config, nodes", [
    ("circulating", [("vehicle", "vehicle_x"), ("vehicle", "vehicle_y"), ("supervisor", "supervisor")]),
    ("pattern_demo", [("vehicle", "vehicle_x"), ("vehicle", "vehicle_y"), ("supervisor", "supervisor"),
                      ("scheduler", "scheduler")]),
    ("single_demo", [("vehicle", "vehicle_x"), ("supervisor", "supervisor")]),
])
def test_agv_launch_starts_the_nodes_of_a_config(fake_launch, config, nodes):
    mod = _load("agv_launch")
    ld = mod.generate_launch_description()
    opaque = ld.args[0][1]
    built = opaque.kwargs["function"]({"config": config})
    assert [(n.kwargs["executable"], n.kwargs["name"]) for n in built] == nodes
    params = built[0].kwargs["parameters"][0]
    assert params.endswith(f"{config}.yaml") and Path(params).is_file()


def test_circulating_launch_builds(fake_launch, monkeypatch):
    aip = pytest.importorskip("ament_index_python.packages")
    monkeypatch.setattr(aip, "get_package_share_directory", lambda pkg: str(REPO))
    ld = _load("circulating_launch").generate_launch_description()
    names = [a.kwargs.get("name") for a in ld.args[0] if "executable" in a.kwargs]
    assert names == ["vehicle_x", "vehicle_y", "supervisor"]
