"""The fault campaign's own pieces (no ROS process): run configs, the forged commands, the results file."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("rclpy")

from agv_graph_control import faults as fm  # noqa: E402
from agv_graph_control.control.kinematics import VehicleKinematics  # noqa: E402
from agv_graph_control.control.movement_authority import authority_from_lists  # noqa: E402
from agv_graph_control.graph import load_graph  # noqa: E402
from agv_graph_control.nodes import fault_campaign as fc  # noqa: E402


def test_every_mode_of_the_issue_has_a_run_config():
    assert set(fc.MODES) == {"circulating", "pattern", "blocking_zones", "navigate", "single"}
    assert fc.agv_ids("single") == ("x",) and fc.agv_ids("navigate") == ("x", "y")
    single = fc.cell_config("single")
    assert "graph: 'demo'" in single and "vehicle_y" not in single and 'agv_ids: ["x"]' in single
    assert "min_separation" not in single
    nav = fc.cell_config("navigate")
    assert f'goal: "{fc.NAV_GOALS[0]}"' in nav and "min_separation: 0.05" in nav
    assert fc.remap_args(("x",)) == ["--remap", "supervisor:/agv/x/cmd:=/agv/x/cmd_raw",
                                     "--remap", "vehicle_x:/agv/x/state:=/agv/x/state_raw"]


@pytest.mark.parametrize("here, target", [(("e1", 0.3), ("e2", 0.4)), (("e2", 0.6), ("e2", 0.2)),
                                          (("e3", 0.4), None)])
def test_the_forged_command_is_an_authority_a_vehicle_takes(here, target):
    """The flood must test the vehicle's own protective stop: its forgeries are well formed."""
    from builtin_interfaces.msg import Time

    g = load_graph("Y")
    m = fc.spoofed_command(g, Time(sec=100), here, target)
    a = authority_from_lists(m.name, m.position, m.effort, 100.0, g)
    assert a.validity == fc.SPOOF_VALIDITY
    kin = VehicleKinematics(g, *here, 1.0)
    assert kin.offer(a, list(m.velocity), 100.01, 8.0) is None
    end = (m.name[-1], m.position[-1])
    assert end == (target if target is not None else ("e3", 1.0))


def test_the_results_keep_every_run_of_a_cell(tmp_path):
    path = tmp_path / "faults.json"
    run = {"mode": "pattern", "fault": "none", "min_separation": 0.05, "error": None, "least_separation": 0.3,
           "violations": 0, "protective_stops": 0, "time_to_stop": None, "time_to_recover": 1.0,
           "events_after": 6, "event_rate": 0.5}
    rows = {("pattern", "none"): {"mode": "pattern", "fault": "none", "min_separation": 0.05,
                                  "samples": [run, dict(run, least_separation=0.2, event_rate=0.4)]}}
    fc._save(rows, path)
    data = json.loads(path.read_text())
    assert data[0]["runs"] == 2 and data[0]["least_separation"] == 0.2 and data[0]["throughput_loss"] == 0.0
    back = fc.load_results(path)
    assert len(back[("pattern", "none")]["samples"]) == 2
    # an older file, one run per row, reads as one sample per cell
    path.write_text(json.dumps([dict(run, runs=1, throughput_loss=0.0)]))
    old = fc.load_results(path)[("pattern", "none")]
    assert len(old["samples"]) == 1 and "runs" not in old["samples"][0]
    assert [f.name for f in fm.FAULTS][-1] == "perturb"
