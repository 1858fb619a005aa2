"""``agv monitor --fleet``: the live view's figures and line (pure), and its refusals."""

from __future__ import annotations

import io

import pytest

from agv_graph_control.control.stamped_state import StampedState
from agv_graph_control.nodes.fleet_view import FleetView, render


def _snap(done, agvs, regions=None, own=None):
    tr = {"started": True, "agvs": agvs, "control_rate_hz": 10.0}
    if regions:
        tr["regions"] = regions
    return {"orders_completed": done, "orders": {"assigned": 2, "carrying": 1, "done": done},
            "protective_stops": 3, "min_separation": 2.25, "agvs_seen": ["a0", "a1", "a2"],
            "traffic": tr, "ownership": own or {}}


def test_the_view_counts_orders_per_hour_waits_and_regions():
    agvs = {"a0": {"order": "o1", "dwelling": False}, "a1": {"order": "o2", "dwelling": True},
            "a2": {"order": None, "dwelling": False}}
    states = {a: StampedState(a, "e", 1.0, 0.0, 0.0) for a in agvs}
    v = FleetView(t0=0.0)
    first = v.update(_snap(4, agvs), states, t=1.0)
    assert first["waiting"] == ["a0"]           # a1 dwells, a2 has no order
    regions = {"0": {"owned": {"a0": 0, "a2": 1}, "started": True, "handovers_in": 1, "disagreements": 2,
                     "resyncs": 1},
               "1": {"owned": {"a1": 2}, "started": True, "handovers_in": 2}}
    states["a0"] = StampedState("a0", "e", 1.5, 0.8, 10.0)   # a0 moves again
    later = v.update(_snap(6, agvs, regions, {"two_commanders": [], "no_owner": [(1, "a1", {})]}),
                     states, t=11.0)
    assert later["orders_per_hour"] == pytest.approx(3600 * 2 / 10.0, abs=0.1)  # 2 done since the first status
    assert later["waiting"] == [] and later["waited_agv_s"] == pytest.approx(10.0)
    assert later["handovers"] == 3 and later["replica_disagreements"] == 2 and later["replica_resyncs"] == 1
    line = render(later)
    assert "done 6 (720/h)" in line and "assigned 2, carrying 1" in line and "stops 3" in line
    assert "least sep 2.250 m" in line and "regions r0:2 r1:1 hand-overs 3 replica disagreements 2 (1 resynced)" in line and "NO OWNER 1" in line
    assert "TWO COMMANDERS" not in line


def test_orders_per_hour_count_from_the_dispatchers_first_status():
    """A view that starts before the dispatcher's order status is heard does not take its 0 as the
    start: a resumed queue's 500 orders done are not orders of the view's first seconds."""
    agvs = {"a0": {"order": None, "dwelling": False}}
    states = {"a0": StampedState("a0", "e", 1.0, 0.0, 0.0)}
    v = FleetView(t0=0.0)
    early = v.update({**_snap(0, agvs), "orders_heard": False, "orders_completed": 0, "orders": {}}, states, t=1.0)
    assert early["orders_per_hour"] is None and not early["orders_heard"]
    assert v.update(_snap(500, agvs), states, t=5.0)["orders_per_hour"] is None   # heard now: the start
    later = v.update(_snap(503, agvs), states, t=65.0)
    assert later["orders_per_hour"] == pytest.approx(180.0) and later["orders_heard"]


def test_agv_monitor_fleet_refuses_a_config_that_is_not_a_fleet(tmp_path, capsys):
    from agv_graph_control.cli.main import main

    bad = tmp_path / "fleet.yaml"
    bad.write_text("fleet: {agvs: 8, max_sped: 1.0}\n")
    assert main(["monitor", "--fleet", str(bad), "--once"]) == 2
    assert "max_sped" in capsys.readouterr().err
    assert main(["monitor", "--fleet", str(bad), "--refresh", "0"]) == 2


def test_agv_monitor_fleet_refuses_a_recording_in_a_missing_folder(tmp_path, capsys):
    from agv_graph_control.cli.main import main

    cfg = tmp_path / "fleet.yaml"
    cfg.write_text("fleet: {agvs: 2}\n")
    assert main(["monitor", "--fleet", str(cfg), "--once", "--record", str(tmp_path / "nowhere" / "r.jsonl")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_agv_monitor_refuses_a_namespace_for_a_fleet_and_a_bad_one(tmp_path, capsys):
    from agv_graph_control.cli.main import main

    cfg = tmp_path / "fleet.yaml"
    cfg.write_text("fleet: {agvs: 2}\n")
    assert main(["monitor", "--fleet", str(cfg), "--once", "--namespace", "fleet_a"]) == 2
    assert "a fleet runs on the global names" in capsys.readouterr().err
    assert main(["run", str(cfg), "--namespace", "fleet_a"]) == 2   # agv run does not start it either
    assert "run a second fleet on another ROS_DOMAIN_ID" in capsys.readouterr().err
    assert main(["monitor", "--namespace", "9bad", "--once"]) == 2
    assert "--namespace '9bad': give ROS name tokens" in capsys.readouterr().err


def test_a_supervisor_whose_status_stopped_is_shown_silent_not_running():
    """A frozen (SIGSTOP) or killed traffic supervisor showed `running ... loop 9.965 Hz`, the rate
    of its last status, for as long as it was gone."""
    agvs = {"a0": {"order": "o1", "dwelling": False}}
    states = {"a0": StampedState("a0", "e", 1.0, 0.0, 0.0)}
    v = FleetView(t0=0.0)
    fresh = v.update({**_snap(1, agvs), "traffic_status_age": 0.4}, states, t=1.0)
    assert "running" in render(fresh) and "SILENT" not in render(fresh)
    stale = v.update({**_snap(1, agvs), "traffic_status_age": 12.0}, states, t=13.0)
    assert "SUPERVISOR SILENT 12 s" in render(stale) and stale["traffic_status_age"] == 12.0
