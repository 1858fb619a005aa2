"""The fleet's run config, its plan of processes and its launch file (no ROS started)."""

from __future__ import annotations

import subprocess
import sys
import types
from pathlib import Path

import pytest
import yaml

from agv_graph_control.cli.run_fleet import FleetConfigError, is_fleet_config, read_fleet_config
from agv_graph_control.nodes.fleet_runner import plan

REPO = Path(__file__).resolve().parents[1]
DEMO = REPO / "config" / "fleet_demo.yaml"


def _write(tmp_path, data) -> Path:
    p = tmp_path / "fleet.yaml"
    p.write_text(yaml.safe_dump(data), encoding="utf-8")
    return p


def test_the_demo_is_a_fleet_of_at_least_eight_on_the_warehouse():
    assert is_fleet_config(DEMO)
    assert not is_fleet_config(REPO / "config" / "circulating.yaml")
    spec = read_fleet_config(DEMO)
    assert len(spec["ids"]) >= 8 and spec["layout"] == "warehouse"
    assert spec["orders"]["stream"].startswith("random:")
    assert len(set(spec["starts"])) == len(spec["ids"])


@pytest.mark.parametrize("fleet, orders, match", [
    ({"agvs": 60}, {}, "stations"),
    ({"agvs": 8, "max_sped": 1.0}, {}, "fleet.max_sped' is not a setting; did you mean 'max_speed'"),
    ({"agvs": 8, "min_separation": 2.0}, {}, "min_separation 2 must be in"),
    ({"agvs": 8, "vehicles_per_process": 0}, {}, "vehicles_per_process"),
    ({"agvs": 8}, {"list": [["dock0", "dock0"]]}, "same station"),
    ({"agvs": 8}, {"list": [["dock0", "nowhere"]]}, "nowhere"),
    ({"agvs": 8}, {"stream": "poisson:3"}, "random:SEED"),
    ({"agvs": 8, "regions": 0}, {}, "fleet.regions: 0 regions: give 1 to 34"),
    ({"agvs": 8, "regions": "two"}, {}, "fleet.regions: give a number of regions"),
    ({"agvs": 8, "regions": [["dock0"], ["nowhere"]]}, {}, "'nowhere' is not a vertex"),
    ({"agvs": 8, "regions": 2, "method": "zones"}, {}, "method 'zones' cannot run in regions"),
    ({"agvs": 8, "vehicle_kind": "mqtt"}, {}, "fleet.vehicle_kind 'mqtt': give one of node, vda5050"),
    ({"agvs": 8, "real_time_factor": 0}, {}, r"fleet.real_time_factor = 0: give a number in \[0.01, 100\]"),
    ({"agvs": 8, "real_time_factor": "fast"}, {}, "real_time_factor = 'fast'"),
    ({"agvs": 8, "real_time_factor": 2, "vehicle_kind": "vda5050"}, {}, "real_time_factor needs vehicle_kind node"),
    ({"agvs": 8, "seed": 1.5}, {}, r"fleet.seed = 1.5: give a whole number >= 0"),
    ({"agvs": 8, "vehicle_min_separation": 0}, {}, r"vehicle_min_separation 0 would turn the vehicles' own "
     r"protective stop off .* give a positive distance, at most min_separation 0.8"),
    ({"agvs": 8, "vehicle_min_separation": 0.9}, {}, r"vehicle_min_separation 0.9 must be at most min_separation 0.8"),
    ({"agvs": 8, "separation": 5.0, "min_separation": 4.0, "vehicle_min_separation": 0.5}, {},
     r"use a smaller fleet.separation or longer edges"),
    ({"agvs": 8}, {"stream": "", "in_flight": 5}, r"orders.in_flight 5 keeps generated orders .* no orders.stream"),
    ({"agvs": 8}, {"in_flight": 2.5}, r"orders.in_flight 2.5: give a whole number of orders, 0 or more"),
    ({"agvs": 8}, {"in_flight": True}, r"orders.in_flight True: give a whole number"),
    ({"agvs": ["a0", True]}, {}, r"fleet.agvs: True reads as a boolean in YAML .* quote the id"),
    ({"agvs": ["a0", None]}, {}, r"fleet.agvs: None reads as null in YAML"),
])
def test_bad_fleet_configs_are_refused_with_the_reason(tmp_path, fleet, orders, match):
    with pytest.raises(FleetConfigError, match=match):
        read_fleet_config(_write(tmp_path, {"fleet": fleet, "orders": orders}))


@pytest.mark.parametrize("duration", ["abc", -5, 0, True, float("inf")])
def test_a_bad_run_duration_is_refused_before_anything_starts(tmp_path, duration):
    """run.duration 'abc' started the fleet, then the runner died on a TypeError; -5 ran for 0.1 s."""
    with pytest.raises(FleetConfigError, match=r"run.duration = .*: give a positive number of seconds"):
        read_fleet_config(_write(tmp_path, {"fleet": {"agvs": 2}, "run": {"duration": duration}}))


@pytest.mark.slow
def test_agv_run_refuses_a_bad_fleet_config_before_starting_anything(tmp_path):
    bad = _write(tmp_path, {"fleet": {"agvs": 60}})
    res = subprocess.run([sys.executable, "-m", "agv_graph_control.cli.main", "run", str(bad)],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "stations" in res.stderr, res.stderr
    res = subprocess.run([sys.executable, "-m", "agv_graph_control.cli.main", "run", "circulating",
                          "--vehicles-per-process", "2"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "fleet configs" in res.stderr, res.stderr


def test_plan_hosts_k_vehicles_per_process_and_writes_a_params_file_rcl_can_read(tmp_path):
    spec = read_fleet_config(DEMO, {"vehicles_per_process": 3})
    params, procs = plan(spec, tmp_path)
    names = [n for n, _ in procs]
    assert names[:2] == ["traffic", "dispatcher"]
    hosts = [args for n, args in procs if n.startswith("vehicles_")]
    assert len(hosts) == 3  # 8 vehicles, 3 per process
    hosted = [v for args in hosts for v in args[args.index("--nodes") + 1].split(",")]
    assert hosted == [f"vehicle_{a}" for a in spec["ids"]]
    text = params.read_text()
    assert "&" not in text and "*id" not in text  # no YAML aliases: rcl refuses them
    data = yaml.safe_load(text)
    v = data["vehicle_a0"]["ros__parameters"]
    assert v["state_file"].startswith(str(tmp_path)) and v["agv_id"] == "a0"
    # Each vehicle watches the fleet's other AGVs by name, not whatever state topic appears.
    assert v["peers"] == [a for a in spec["ids"] if a != "a0"]
    for a in spec["ids"]:
        assert sorted(data[f"vehicle_{a}"]["ros__parameters"]["peers"] + [a]) == sorted(spec["ids"])
    lone = yaml.safe_load(plan(read_fleet_config(DEMO, {"agvs": 1}), tmp_path / "lone")[0].read_text())
    assert lone["vehicle_a0"]["ros__parameters"]["discover_peers"] is False   # a fleet of one: none
    assert data["traffic"]["ros__parameters"]["agv_ids"] == spec["ids"]
    one = plan(read_fleet_config(DEMO, {"vehicles_per_process": 1}), tmp_path / "one")[1]
    assert sum(1 for n, _ in one if n.startswith("vehicle_")) == len(spec["ids"])


def test_a_vda5050_fleet_plans_no_vehicle_node_and_one_simulated_agv_each(tmp_path, monkeypatch):
    """fleet.vehicle_kind vda5050: the traffic supervisor and the dispatcher as always, and instead of
    the vehicle nodes one simulated VDA 5050 AGV per AGV, docked at its start, and one bridge with
    the fleet's speed and deceleration (the broker is not started here)."""
    from agv_graph_control.nodes import fleet_runner, runner

    spec = read_fleet_config(DEMO, {"vehicle_kind": "vda5050", "vehicles_per_process": 1})
    _, procs = plan(spec, tmp_path)
    assert [n for n, _ in procs] == ["traffic", "dispatcher"]
    seen = {}

    def fake_start(agvs, graph, log_dir, pipe, bridge_params=None):
        seen.update(agvs=agvs, graph=graph, bridge=bridge_params)
        return None, []
    monkeypatch.setattr(runner, "start_vda5050", fake_start)
    fleet_runner.start_vda_fleet(spec, tmp_path, None)
    assert [n for n, _, _ in seen["agvs"]] == [f"vda5050agv_{a}" for a in spec["ids"]]
    assert all(k == "vda5050agv" for _, k, _ in seen["agvs"]) and seen["graph"] == "warehouse"
    assert seen["bridge"] == {"max_speed": spec["fleet"]["max_speed"], "deceleration": spec["fleet"]["deceleration"]}
    first = seen["agvs"][0][2]
    from agv_graph_control.graph import load_graph

    e = load_graph("warehouse").edges[first["initial_edge"]]
    assert spec["starts"][0] == (e.tail if first["initial_position"] == 0.0 else e.head)


class _Recorder:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def test_fleet_launch_starts_traffic_dispatcher_and_every_vehicle(monkeypatch, tmp_path):
    import importlib.util

    mods = {n: types.ModuleType(n) for n in ("launch", "launch.actions", "launch.substitutions",
                                             "launch_ros", "launch_ros.actions")}
    mods["launch"].LaunchDescription = _Recorder
    mods["launch.actions"].DeclareLaunchArgument = _Recorder
    mods["launch.actions"].OpaqueFunction = _Recorder

    class LaunchConfiguration(_Recorder):
        def perform(self, context):
            return context[self.args[0]]
    mods["launch.substitutions"].LaunchConfiguration = LaunchConfiguration
    mods["launch_ros.actions"].Node = _Recorder
    for n, m in mods.items():
        monkeypatch.setitem(sys.modules, n, m)
    aip = pytest.importorskip("ament_index_python.packages")
    monkeypatch.setattr(aip, "get_package_share_directory", lambda pkg: str(REPO))
    spec = importlib.util.spec_from_file_location("fleet_launch", REPO / "launch" / "fleet_launch.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    ld = mod.generate_launch_description()
    opaque = ld.args[0][-1]
    built = opaque.kwargs["function"]({"config": str(DEMO), "workdir": str(tmp_path), "autostart": "true"})
    exes = [(n.kwargs["executable"], n.kwargs["name"]) for n in built]
    assert exes[:2] == [("traffic", "traffic"), ("dispatcher", "dispatcher")]
    assert [e for e, _ in exes[2:]] == ["vehicle"] * 8
    params = Path(built[0].kwargs["parameters"][0])
    assert "autostart" not in params.read_text()
    # autostart:=false: every node section (ROS params-file form: NAME: {ros__parameters: ...})
    # starts its managed node unconfigured; the /** section stays as it was.
    built = opaque.kwargs["function"]({"config": str(DEMO), "workdir": str(tmp_path / "off"), "autostart": "false"})
    data = yaml.safe_load(Path(built[0].kwargs["parameters"][0]).read_text())
    assert {n.kwargs["name"] for n in built} == set(data) - {"/**"}
    assert all(data[n.kwargs["name"]]["ros__parameters"]["autostart"] is False for n in built)
    assert "autostart" not in data["/**"]["ros__parameters"]
    # A fleet of simulated VDA 5050 AGVs needs a broker and the bridge (agv run): refused, saying so.
    vda = _write(tmp_path, {"fleet": {"agvs": 2, "graph": "loop_spurs", "vehicle_kind": "vda5050"}})
    with pytest.raises(FleetConfigError, match="which this launch file does not start: run agv run"):
        opaque.kwargs["function"]({"config": str(vda), "workdir": str(tmp_path / "vda"), "autostart": "true"})
    # On simulated time the clock node starts first (executable clock), not managed.
    sim = _write(tmp_path, {"fleet": {"agvs": 2, "graph": "loop_spurs", "real_time_factor": 4}})
    built = opaque.kwargs["function"]({"config": str(sim), "workdir": str(tmp_path / "sim"), "autostart": "false"})
    assert (built[0].kwargs["executable"], built[0].kwargs["name"]) == ("clock", "clock")
    # A value a node would refuse at start-up is refused before any starts, as agv run does.
    bad = _write(tmp_path, {"fleet": {"agvs": 2, "graph": "loop_spurs", "method": "teleport"}})
    with pytest.raises(FleetConfigError, match="teleport"):
        opaque.kwargs["function"]({"config": str(bad), "workdir": str(tmp_path / "bad"), "autostart": "true"})
    assert not (tmp_path / "bad").exists()


def test_plan_runs_one_traffic_supervisor_per_region_with_its_own_state_file(tmp_path):
    spec = read_fleet_config(_write(tmp_path, {"fleet": {"agvs": 4, "regions": 2}}))
    params, procs = plan(spec, tmp_path / "run")
    names = [n for n, _ in procs]
    assert names[:3] == ["traffic_r0", "traffic_r1", "dispatcher"]
    data = yaml.safe_load(params.read_text())
    assert "traffic" not in data
    r0, r1 = data["traffic_r0"]["ros__parameters"], data["traffic_r1"]["ros__parameters"]
    assert (r0["regions"], r0["region"], r1["region"]) == (2, 0, 1)
    assert r0["partition"] == r1["partition"] and len(r0["partition"]) == 90
    assert r0["state_file"] != r1["state_file"]
    one = read_fleet_config(_write(tmp_path, {"fleet": {"agvs": 4}}))
    assert [n for n, _ in plan(one, tmp_path / "one")[1]][:1] == ["traffic"]


def test_a_fleet_on_simulated_time_plans_a_clock_first_and_every_node_on_use_sim_time(tmp_path):
    spec = read_fleet_config(_write(tmp_path, {"fleet": {"agvs": 8, "real_time_factor": 4}}))
    params, procs = plan(spec, tmp_path / "run", autostart=False)
    assert [n for n, _ in procs][:3] == ["clock", "traffic", "dispatcher"]
    data = yaml.safe_load(params.read_text())
    assert data["/**"]["ros__parameters"]["use_sim_time"] is True
    assert data["clock"]["ros__parameters"] == {"real_time_factor": 4.0}  # the clock is not managed
    assert all(d["ros__parameters"]["autostart"] is False for n, d in data.items() if n not in ("/**", "clock"))
    # Wall time (the default): no clock, no use_sim_time.
    params, procs = plan(read_fleet_config(_write(tmp_path, {"fleet": {"agvs": 8}})), tmp_path / "wall")
    assert "clock" not in [n for n, _ in procs] and "use_sim_time" not in params.read_text()
