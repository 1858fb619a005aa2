"""`agv bench fleet --ros` rows: the ROS run counted over its running time, against the simulated
run of as many seconds and the perturbed simulated runs (nodes/fleet_bench.py).

The ROS run itself is replaced by a recorded summary, so that the arithmetic of a row is checked
without processes: start-up subtracted, the simulated runs as long as the running time, the spread
from real perturbed runs.
"""

from __future__ import annotations

import yaml

from agv_graph_control.fleet.simulator import FleetSettings, Perturbation, simulate
from agv_graph_control.nodes import fleet_bench, fleet_runner
from agv_graph_control.nodes.fleet_config import read_fleet_config


def _spec(tmp_path, agvs=4):
    cfg = tmp_path / "fleet.yaml"
    cfg.write_text(yaml.safe_dump({"fleet": {"graph": "warehouse", "agvs": agvs, "seed": 0,
                                             "vehicles_per_process": 2},
                                   "orders": {"stream": "random:1", "in_flight": agvs}}))
    return read_fleet_config(cfg)


def _fake_run(orders, duration, started_after):
    def run_fleet(spec, d, **_kw):
        return {"duration": duration, "started_after": started_after, "orders_completed": orders,
                "min_separation": 0.95, "min_separation_allowed": 0.8, "safety_violated": False,
                "protective_stops": 0, "failure": None,
                "control_loop": {"control_rate_hz": 10.0, "step_ms_p99": 5.0,
                                 "state_to_command_ms_p50": 30.0, "state_to_command_ms_p99": 60.0}}
    return run_fleet


def test_a_row_counts_the_running_time_and_the_perturbed_spread(tmp_path, monkeypatch):
    spec = _spec(tmp_path)
    # 72.5 s in all, of which 12.5 s of start-up: 60 s of traffic (the summary's duration, from the start).
    monkeypatch.setattr(fleet_runner, "run_fleet", _fake_run(orders=5, duration=60.0, started_after=12.5))
    (row,) = fleet_bench.bench_fleet_ros([spec], 72.5, seed=0, order_seed=1, spread=2)

    assert row["startup"] == 12.5 and row["running"] == 60.0
    base = FleetSettings(time_step=0.1, duration=60.0, seed=0)
    sim = simulate("warehouse", "field", agvs=4, orders="random:1", settings=base)
    assert row["sim_orders"] == sim.orders_completed
    # The ROS rate is per running second, as the simulated one is per simulated second.
    assert abs(row["ros_throughput"] - 5 / 60.0) < 1e-5
    assert abs(row["sim_throughput"] - sim.orders_completed / 60.0) < 1e-5
    # Two perturbed runs, holding AGVs 0 and 2 (evenly over the 4) for SPREAD_HOLD at SPREAD_AT.
    expected = [simulate("warehouse", "field", agvs=4, orders="random:1", settings=base,
                         perturbations=(Perturbation(agv=a, start=fleet_bench.SPREAD_AT,
                                                     duration=fleet_bench.SPREAD_HOLD, speed_factor=0.0),)
                         ).orders_completed for a in (0, 2)]
    assert row["sim_orders_perturbed"] == expected
    counts = [sim.orders_completed] + expected
    assert row["sim_orders_range"] == [min(counts), max(counts)]
    assert row["within_spread"] == (min(counts) <= 5 <= max(counts))
    assert abs(row["sim_orders_mean"] - sum(counts) / 3) < 0.01
    text = fleet_bench.format_rows([row])
    assert f"| 4 | 72.5 (12.5) | 5 / {sim.orders_completed} |" in text


def test_a_run_that_never_started_counts_no_running_time(tmp_path, monkeypatch):
    spec = _spec(tmp_path, agvs=2)
    monkeypatch.setattr(fleet_runner, "run_fleet", _fake_run(orders=0, duration=20.0, started_after=None))
    (row,) = fleet_bench.bench_fleet_ros([spec], 20.0, spread=0)
    assert row["running"] == 0.0 and row["ros_throughput"] == 0.0
    assert row["sim_orders_perturbed"] == [] and row["sim_orders_range"] == [row["sim_orders"]] * 2
