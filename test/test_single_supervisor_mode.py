"""The supervisor's ``single`` mode object, without ROS: motions, events, status, refusals."""

import math

import pytest

from agv_graph_control.graph import load_graph
from agv_graph_control.control.kinematics import Motion
from agv_graph_control.control.modes import ModeError
from agv_graph_control.control.single_mode import SingleModeController, make_single_controller
from agv_graph_control.nodes.topics import goal_topic


def test_step_status_and_events():
    g = load_graph("demo")
    c = make_single_controller({"graph": g, "goal": "spur_n,top,right,spur_e,b,a",
                                "max_speed": 2.0, "dock_tol": 1e-3, "agv_ids": ["x"]})
    assert c.n_agvs == 1 and goal_topic(c.goal_kind) == "/agv/pattern"
    assert c.separation([("a", 1.0)]) == math.inf
    out = c.step(0.0, [("spur_w", 0.3)])
    # spur_w (level 2): its goal is the midpoint 1.0, ahead toward the head
    assert out.motions == [Motion("spur_w", 2.0)] and out.events == []
    assert out.separation == math.inf
    out = c.step(0.5, [("spur_w", 0.5)])  # capture ball reached: switch to d's field
    assert out.motions == [Motion("spur_w", -2.0, "d", -2.0)]
    assert [(e.symbol, e.index, e.t) for e in out.events] == [("goal spur_w@1", -1, 0.5)]
    st = c.status([("spur_w", 0.5)])
    assert st["state"] == ["d", -1] and st["level"] == 1
    assert st["observed"] == st["expected"] == ["spur_w"] and st["match"] is True
    assert st["goal"] == {"edge": "d", "dist": 1.5}
    out = c.step(1.0, [("d", 3.0)])  # at west, arrived on d
    assert out.motions == [Motion("d", -2.0)]
    assert c.status([("d", 3.0)])["observed"] == ["spur_w", "d"]


def test_refusals_and_run_time_block():
    g = load_graph("demo")
    with pytest.raises(ModeError, match=r"mode single needs a block: set the supervisor parameter 'goal'"):
        SingleModeController(g, "")
    with pytest.raises(ModeError, match=r"block 'a,spur_e': edges 'a' and 'spur_e' do not meet"):
        SingleModeController(g, "a,spur_e")
    c = SingleModeController(g, "a,c")
    with pytest.raises(ModeError, match=r"unknown edge 'zz'"):
        c.set_goal("a,zz")
    assert c.pattern == "a,c"
    c.set_goal("c,bottom,left,d")
    c.step(0.0, [("a", 1.0)])
    assert c.status([("a", 1.0)])["block"] == ["c", "bottom", "left", "d"]


def test_unreachable_start_is_a_mode_error(tmp_path):
    p = tmp_path / "two.yaml"
    p.write_text("vertices: {A: [0, 0], B: [1, 0], C: [5, 0], D: [6, 0]}\n"
                 "edges: {ab: [A, B], cd: [C, D]}\n")
    c = SingleModeController(load_graph(str(p), allow_disconnected=True), "ab")
    with pytest.raises(ModeError, match=r"block cannot be reached"):
        c.step(0.0, [("cd", 0.5)])
