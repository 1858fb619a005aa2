"""Pure parts of the ROS system (no rclpy): kinematics, docking events, modes, run configs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agv_graph_control.graph import load_graph
from agv_graph_control.grammar.symbols import SYMBOLS
from agv_graph_control.control.docking import DockingDetector, segment_enters_box
from agv_graph_control.control.kinematics import (CommandError, Motion, VehicleKinematics, load_state,
                                                 motion_from_lists, save_state)
from agv_graph_control.control.modes import ModeError, YFieldController, make_controller
from agv_graph_control.nodes.topics import goal_topic
from agv_graph_control.ygraph.circulating_flow import CirculatingFlow, exact_solution


@pytest.fixture
def Y():
    return load_graph("Y")


# ---------------------------------------------------------------------- kinematics
def test_moves_and_saturates(Y):
    k = VehicleKinematics(Y, "e1", 0.5, max_speed=0.5)
    k.command(Motion("e1", 2.0))
    k.step(0.2)
    assert k.position == pytest.approx(0.6)
    assert k.velocity == pytest.approx(0.5)


def test_takes_the_next_edge_within_the_step(Y):
    k = VehicleKinematics(Y, "e1", 0.05, max_speed=1.0)
    k.command(Motion("e1", -1.0, "e3", 0.5))
    assert k.step(0.1) == "v0"
    assert (k.edge, k.previous_edge) == ("e3", "e1")
    assert k.position == pytest.approx(0.05 * 0.5)
    assert k.velocity == pytest.approx(0.5)


def test_stops_at_a_vertex_without_next_edge(Y):
    k = VehicleKinematics(Y, "e2", 0.95, max_speed=1.0)
    k.command(Motion("e2", 1.0))
    k.step(0.2)
    assert (k.position, k.velocity) == (1.0, 0.0)
    k2 = VehicleKinematics(Y, "e2", 0.05, max_speed=1.0)
    k2.command(Motion("e2", -1.0))
    k2.step(0.2)
    assert (k2.edge, k2.position, k2.velocity) == ("e2", 0.0, 0.0)


def test_leaves_a_vertex_on_an_incident_edge(Y):
    k = VehicleKinematics(Y, "e1", 0.0, max_speed=1.0)
    k.command(Motion("e2", 0.4))
    k.step(0.5)
    assert (k.edge, k.position) == ("e2", pytest.approx(0.2))


def test_stale_command_across_a_vertex_is_continued(Y):
    k = VehicleKinematics(Y, "e1", 0.01, max_speed=1.0)
    k.command(Motion("e1", -1.0, "e2", 1.0))
    k.step(0.02)
    assert k.edge == "e2"
    # Computed before the crossing: names e1 and, as next, e2.
    m = k.command(Motion("e1", -0.9, "e2", 0.8))
    assert m == Motion("e2", 0.8)


@pytest.mark.parametrize("names, vel, words", [
    (["e1"], [math.nan], "finite"),
    (["e1"], [math.inf], "finite"),
    (["e9"], [0.1], "unknown edge 'e9'"),
    (["e2"], [0.1], "not at a vertex"),
    (["e1", "e2"], [0.1], "one velocity per edge"),
    ([], [], "1 edge"),
    (["e1", "e2", "e3"], [0, 0, 0], "1 edge"),
    (["e1", "e2"], [0.5, 0.5], "does not touch vertex 'v1'"),
    (["e1", "e2"], [-0.5, -0.5], "positive speed"),
])
def test_malformed_commands_are_refused_with_a_reason(Y, names, vel, words):
    k = VehicleKinematics(Y, "e1", 0.5, max_speed=1.0)
    k.command(Motion("e1", 0.3))
    with pytest.raises(CommandError, match=words):
        k.command(motion_from_lists(names, vel))
    assert k.motion == Motion("e1", 0.3)  # the last valid motion is kept


def test_state_file_round_trip_and_errors(Y, tmp_path):
    p = tmp_path / "x.json"
    assert load_state(str(p), Y) is None
    save_state(str(p), "x", "e3", 0.25)
    assert load_state(str(p), Y) == ("e3", 0.25)
    p.write_text("{not json")
    with pytest.raises(ValueError, match="unreadable"):
        load_state(str(p), Y)
    save_state(str(p), "x", "e7", 0.25)
    with pytest.raises(ValueError, match="off the graph"):
        load_state(str(p), Y)


# ---------------------------------------------------------------------- docking
def test_segment_box():
    assert segment_enters_box((0.99, 0.5), (0.995, 1.0), 0.999) is None
    s = segment_enters_box((1.0, 0.9985), (0.9985, 1.0), 0.999)
    assert s is not None and 0.0 < s < 1.0
    assert segment_enters_box((1.0, 0.9995), (1.0, 1.0), 0.999) == 0.0


def _sampled_events(dt, duration, start=(1, 0.5, 2, 0.25), tol=1e-3, monotone=True):
    det = DockingDetector(tol, monotone)
    ix, a, iy, b = start
    out = []
    for t in np.arange(0.0, duration, dt):
        ix, a, iy, b = exact_solution(ix, a, iy, b, dt) if t > 0 else (ix, a, iy, b)
        out += det.update(float(t), int(ix), float(a), int(iy), float(b))
    return out


def test_sampled_limit_cycle_docks_the_twelve_symbols_in_order():
    # 20 ms samples are too coarse to catch the double docks as points.
    events = _sampled_events(0.02, 26.0)
    ks = [e.index for e in events]
    assert len(ks) >= 13
    assert all((k1 - k0) % 12 == 1 for k0, k1 in zip(ks, ks[1:])), [SYMBOLS[k] for k in ks]
    assert any(e.inferred for e in events)
    assert all(e.index % 2 == 1 for e in events if e.inferred)
    # Without the monotone-radius inference only the single docks are seen.
    plain = [e.index for e in _sampled_events(0.02, 26.0, monotone=False)]
    assert plain and all(k % 2 == 0 for k in plain)


# ---------------------------------------------------------------------- modes
def test_circulating_controller_is_the_field(Y):
    c = make_controller("circulating", {"graph": Y, "dock_tol": 1e-3})
    out = c.step(0.0, [("e1", 0.5), ("e2", 0.25)])
    v = CirculatingFlow().velocity(1, 0.5, 2, 0.25)
    assert out.motions[0] == Motion("e1", float(v.da))
    assert out.motions[1] == Motion("e2", float(v.db))


def test_inward_motion_names_the_exit_edge(Y):
    c = make_controller("circulating", {"graph": Y, "dock_tol": 1e-3})
    # Fin, |x| < |y|: x moves in at speed |y| and leaves v0 on e_{iota(y)+1} = e2.
    out = c.step(0.0, [("e1", 0.2), ("e1", 0.6)])
    assert out.motions[0] == Motion("e1", -0.6, "e2", 0.6)
    assert out.separation_rate > 0.0
    # x at v0 leaves on e2 at once.
    out = c.step(0.1, [("e1", 0.0), ("e1", 0.6)])
    assert out.motions[0] == Motion("e2", 0.6)


def test_status_and_separation(Y):
    c = make_controller("circulating", {"graph": Y, "dock_tol": 1e-3})
    st = c.status([("e1", 0.5), ("e2", 0.25)])
    assert st["cell"] == "D12" and not st["fin"]
    assert st["r"] == pytest.approx(0.5) and st["theta"] == pytest.approx(0.309098, abs=1e-6)
    assert st["Phi"] == pytest.approx(0.5) and st["separation"] == pytest.approx(0.75)
    st = c.status([("e3", 0.3), ("e3", 0.9)])
    assert st["fin"] and st["r"] is None and st["separation"] == pytest.approx(0.6)


def test_unknown_mode_and_wrong_graph_are_refused(Y, tmp_path):
    with pytest.raises(ModeError, match="known modes: .*circulating"):
        make_controller("dance", {"graph": Y, "dock_tol": 1e-3})
    g = tmp_path / "line.yaml"
    g.write_text("vertices: {a: [0, 0], b: [1, 0]}\nedges: [{name: ab, tail: a, head: b}]\n")
    with pytest.raises(ModeError, match="needs the Y-graph"):
        YFieldController(CirculatingFlow(), load_graph(str(g)), 1e-3)


def test_navigate_mode_needs_a_valid_goal(Y):
    with pytest.raises(ModeError, match="needs a goal"):
        make_controller("navigate", {"graph": Y, "dock_tol": 1e-3, "goal": ""})
    with pytest.raises(ModeError, match="navigation goal"):
        make_controller("navigate", {"graph": Y, "dock_tol": 1e-3, "goal": "x=e1:2"})
    c = make_controller("navigate", {"graph": Y, "dock_tol": 1e-3, "goal": "x=e1:0.6,y=e3:0.3"})
    out = c.step(0.0, [("e1", 0.5), ("e2", 0.25)])
    assert all(math.isfinite(m.speed) for m in out.motions)


# ---------------------------------------------------------------------- run configs
def test_run_config_reading(tmp_path):
    from agv_graph_control.cli.run import ConfigError, find_config, read_config

    nodes, common = read_config(find_config("circulating"))
    assert [k for _, k, _ in nodes] == ["vehicle", "vehicle", "supervisor"]
    assert common["graph"] == "Y"
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot_x:\n  ros__parameters: {agv_id: x}\nsupervisor:\n  ros__parameters: {}\n")
    with pytest.raises(ConfigError, match="must start with one of vehicle"):
        read_config(bad)
    bad.write_text("vehicle_x:\n  params: {}\n")
    with pytest.raises(ConfigError, match="ros__parameters"):
        read_config(bad)
    with pytest.raises(ConfigError, match="bundled configs: .*circulating"):
        find_config("no_such_config")


@pytest.mark.parametrize("mode, word", [("pattern", "(x1)(y2)(x3y2)"), ("blocking_zones", "(x1)(y1)")])
def test_word_modes_wait_for_a_word_and_refuse_bad_ones(Y, mode, word):
    c = make_controller(mode, {"graph": Y, "dock_tol": 1e-3, "goal": "", "max_speed": 1.0})
    assert goal_topic(c.goal_kind) == "/agv/word_goal"
    pos = [("e1", 0.5), ("e2", 0.25)]
    waiting = c.step(0.0, pos)  # zero motions and why: the supervisor waits, no protective stop
    assert waiting.waiting.startswith("waiting for a word goal") and all(m.speed == 0.0 for m in waiting.motions)
    with pytest.raises(ModeError, match=r"word '\(x1\)\(x1\)' refused by mode " + mode):
        c.set_goal("(x1)(x1)")
    c.set_goal(word)
    out = c.step(0.0, pos)
    assert len(out.motions) == 2 and all(math.isfinite(m.speed) for m in out.motions)
    assert out.separation == pytest.approx(0.75)


def test_single_mode_is_registered_lazily():
    from agv_graph_control.control.modes import MODES

    assert {"circulating", "navigate", "pattern", "blocking_zones", "single"} <= set(MODES)


def test_a_word_switch_in_a_dock_does_not_report_the_dock_again(Y):
    """Issue 17: the scheduler switches words when the last letter docks; the dock the AGVs
    sit in at the switch is not a new event (it was reported twice: (x3y2)(x3y2))."""
    c = make_controller("pattern", {"graph": Y, "dock_tol": 1e-3, "goal": "(x1)(y2)(x3y2)", "max_speed": 1.0})
    docked = [("e3", 0.9996), ("e2", 0.9996)]
    # a word mode reports a dock once held dock_min_hold (half the dwell, 0.5), with its entry time
    assert c.step(10.0, docked).events == []
    assert [(e.symbol, e.t) for e in c.step(10.5, docked).events] == [("(x3y2)", 10.0)]
    c.set_goal("(x1y2)(x2y1)")
    assert c.step(10.51, docked).events == []
    assert c.step(11.2, docked).events == []
    # Leaving and docking elsewhere is reported as before.
    assert c.step(11.5, [("e1", 0.9996), ("e2", 0.9996)]).events == []
    assert c.step(12.0, [("e1", 0.9996), ("e2", 0.9996)]).events[0].symbol == "(x1y2)"


def test_the_run_summary_cuts_the_word_between_symbols():
    import io

    from agv_graph_control.cli.run import _print_summary, tail_of_word

    word = "(x1)(y2)(x3y2)" * 20
    tail = tail_of_word(word)
    assert tail.startswith("...(") and word.endswith(tail[3:]) and len(tail) <= 96
    assert tail_of_word("(x1)(y2)") == "(x1)(y2)"
    single = " ".join(["goal spur_n@0.95", "goal top@0.5"] * 10)
    tail = tail_of_word(single, 40)
    assert tail.startswith("... goal ") and single.endswith(tail[4:]) and len(tail) <= 40
    out = io.StringIO()
    _print_summary({"config": "c", "duration": 1.0, "ended_by": "duration", "docking_events": 60,
                    "word": word, "min_separation": 0.1, "min_separation_allowed": 0.05,
                    "protective_stops": 0, "vehicle_protective_stops": 0, "refused_commands": {},
                    "logs": None, "domain_id": 3, "failure": None, "safety_violated": False,
                    "namespace": "/fleet_a"}, out)
    line = next(ln for ln in out.getvalue().splitlines() if "docking events" in ln)
    assert line.split()[-1].startswith("...(") and "namespace         /fleet_a" in out.getvalue()


def test_namespaces_are_checked_and_key_the_params_file():
    import yaml

    from agv_graph_control.cli.run import ConfigError, check_namespace, find_config, node_params_yaml, read_config

    assert check_namespace(None) == "" and check_namespace("/fleet_a/") == "/fleet_a"
    assert check_namespace("site1/fleet_a") == "/site1/fleet_a"
    for bad in ("1fleet", "fleet a", "a//b", "fleet-a"):
        with pytest.raises(ConfigError, match="ROS name tokens"):
            check_namespace(bad)
    nodes, common = read_config(find_config("circulating"))
    data = yaml.safe_load(node_params_yaml(nodes, common, "/fleet_a"))
    assert set(data) == {"/**", "/fleet_a/vehicle_x", "/fleet_a/vehicle_y", "/fleet_a/supervisor"}
    assert set(yaml.safe_load(node_params_yaml(nodes, common))) == {"/**", "vehicle_x", "vehicle_y", "supervisor"}
