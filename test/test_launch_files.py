"""The launch files, checked without launch_ros (not on PyPI): stand-in modules record what they build."""

from __future__ import annotations

import importlib.util
import os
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
    import yaml

    mod = _load("agv_launch")
    ld = mod.generate_launch_description()
    opaque = ld.args[0][-1]
    built = opaque.kwargs["function"]({"config": config, "namespace": "", "autostart": "true"})
    assert [(n.kwargs["executable"], n.kwargs["name"]) for n in built] == nodes
    assert all(n.kwargs["namespace"] is None for n in built)
    params = Path(built[0].kwargs["parameters"][0])
    try:
        # Every node's section applies in any namespace (a bare name matches the root one only).
        data = yaml.safe_load(params.read_text())
        assert {f"/**/{name}" for _, name in nodes} <= set(data)
    finally:
        params.unlink()


def test_the_launch_files_take_a_namespace(fake_launch, monkeypatch):
    aip = pytest.importorskip("ament_index_python.packages")
    monkeypatch.setattr(aip, "get_package_share_directory", lambda pkg: str(REPO))
    for name in ("agv_launch", "circulating_launch"):
        ld = _load(name).generate_launch_description()
        declared = {a.args[0]: a.kwargs["default_value"] for a in ld.args[0][:-1]}
        assert declared["namespace"] == ""
        config = declared["config"]
        built = ld.args[0][-1].kwargs["function"]({"config": config, "namespace": "fleet_a", "autostart": "true"})
        for node in built:
            Path(node.kwargs["parameters"][0]).unlink(missing_ok=True)
        assert [n.kwargs["name"] for n in built] == ["vehicle_x", "vehicle_y", "supervisor"]
        assert {n.kwargs["namespace"] for n in built} == {"fleet_a"}
        with pytest.raises(ValueError, match="--namespace 'no way'"):
            ld.args[0][-1].kwargs["function"]({"config": config, "namespace": "no way", "autostart": "true"})


def test_the_launch_files_take_autostart(fake_launch, monkeypatch):
    """autostart:=false: the managed nodes (vehicles, supervisor, scheduler; traffic and dispatcher
    too) start unconfigured, for ros2 lifecycle set; the others keep their parameters."""
    import yaml

    aip = pytest.importorskip("ament_index_python.packages")
    monkeypatch.setattr(aip, "get_package_share_directory", lambda pkg: str(REPO))
    for name, config in (("agv_launch", "pattern_demo"), ("circulating_launch", None)):
        ld = _load(name).generate_launch_description()
        declared = {a.args[0]: a.kwargs["default_value"] for a in ld.args[0][:-1]}
        assert declared["autostart"] == "true"
        for value, expect in (("false", False), ("true", None)):
            built = ld.args[0][-1].kwargs["function"]({"config": config or declared["config"], "namespace": "",
                                                       "autostart": value})
            params = Path(built[0].kwargs["parameters"][0])
            try:
                data = yaml.safe_load(params.read_text())
            finally:
                params.unlink()
            for n in built:
                section = data[f"/**/{n.kwargs['name']}"]["ros__parameters"]
                managed = n.kwargs["executable"] in ("vehicle", "supervisor", "scheduler", "traffic", "dispatcher")
                assert section.get("autostart") == (expect if managed else None), (n.kwargs["name"], value)
        with pytest.raises(ValueError, match="autostart: 'maybe' is not a boolean"):
            ld.args[0][-1].kwargs["function"]({"config": declared["config"], "namespace": "", "autostart": "maybe"})


def test_ros2_launch_finds_every_launch_file_in_the_venv():
    """ros2launch looks a launch file up with os.walk under share/<pkg>, which does not enter a
    linked folder: `make venv` lays out share/<pkg>/launch as a real folder (of links to the files)."""
    share = Path(sys.prefix) / "share" / "agv_graph_control"
    if not (share / "package.xml").exists():
        pytest.skip("not the project venv (make venv)")
    assert (share / "launch").is_dir() and not (share / "launch").is_symlink()
    found = {f for _, _, files in os.walk(share) for f in files if f.endswith("_launch.py")}
    assert found == {p.name for p in (REPO / "launch").glob("*_launch.py")}


def test_agv_launch_refuses_a_config_of_simulated_vda5050_agvs(fake_launch):
    from agv_graph_control.nodes.run_config import ConfigError

    mod = _load("agv_launch")
    opaque = mod.generate_launch_description().args[0][-1]
    with pytest.raises(ConfigError, match=r"vda5050agv_x, vda5050agv_y are simulated VDA 5050 AGVs, not ROS nodes.*"
                                          r"run agv run circulating_vda5050"):
        opaque.kwargs["function"]({"config": "circulating_vda5050", "namespace": "", "autostart": "true"})
