"""Bad input to the ROS system is refused with a reason, and run-time errors do not kill a node.

Config checks of ``agv run``, the vehicle's state file, start-up versus run-time errors of
``main_for``, the supervisor's protective stop on a failing controller, start-up checks of the
word modes, run-time parameter changes refused by the node's own reason, and malformed blocks
of mode ``single``. Fast: nodes run in this process (their own Context) or exit at start-up.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from agv_graph_control.cli.run import ConfigError, read_config, run_settings
from agv_graph_control.control.kinematics import Motion, check_state_file
from agv_graph_control.control.modes import ModeError, make_controller
from agv_graph_control.graph import load_graph
from agv_graph_control.single.language import BlockError, parse_block

pytestmark = pytest.mark.timeout(120)

SUPERVISOR = "supervisor:\n  ros__parameters: {%s}\n"


def _agv(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "agv_graph_control.cli.main", *args],
                          capture_output=True, text=True, timeout=timeout)


# ---------------------------------------------------------------------- B5: agv run configs
@pytest.mark.parametrize("params, words", [
    ("graph: nope.yaml", r"node 'supervisor': graph 'nope.yaml'"),
    ("agv_ids: ['x-1']", r"node 'supervisor': agv_ids: agv_id 'x-1': must start with a letter"),
    ("agv_ids: [x, x]", r"agv_ids: \['x', 'x'\]: give distinct ids"),
    ("agv_ids: x", r"agv_ids 'x': give a list"),
    ("min_separation: abc", r"node 'supervisor': min_separation 'abc': give a non-negative number"),
    ("min_separation: -1.0", r"min_separation -1.0: give a non-negative number"),
])
def test_run_config_checks_the_supervisor_parameters(tmp_path, params, words):
    bad = tmp_path / "bad.yaml"
    bad.write_text(SUPERVISOR % params)
    with pytest.raises(ConfigError, match=words):
        read_config(bad)


def test_run_settings_take_the_common_parameters(tmp_path):
    cfg = tmp_path / "ok.yaml"
    cfg.write_text("/**:\n  ros__parameters: {graph: Y, min_separation: 1}\n" + SUPERVISOR % "agv_ids: [a, b]")
    nodes, common = read_config(cfg)
    s = run_settings(nodes, common, cfg)
    assert s == {"node": "supervisor", "agv_ids": ["a", "b"], "graph": "Y", "min_separation": 1.0}


@pytest.mark.parametrize("params", ["graph: nope.yaml", "agv_ids: ['x-1']", "min_separation: abc"])
def test_agv_run_refuses_a_bad_config_without_a_traceback(tmp_path, params):
    bad = tmp_path / "bad.yaml"
    bad.write_text(SUPERVISOR % params)
    res = _agv("run", str(bad), "--duration", "1")
    assert res.returncode == 2, res.stderr
    assert res.stderr.startswith("agv run: error: config ") and "Traceback" not in res.stderr, res.stderr


def test_agv_run_refuses_a_negative_duration_with_its_prefix():
    res = _agv("run", "--duration", "-2")
    assert res.returncode == 2
    assert res.stderr.startswith("agv run: error: --duration -2.0: give a positive number"), res.stderr


def test_agv_run_reports_a_value_error_of_the_run_as_a_refusal(monkeypatch, capsys):
    pytest.importorskip("rclpy")
    import argparse

    from agv_graph_control.cli import run as cli_run
    from agv_graph_control.nodes import runner

    def refuse(*args, **kwargs):
        raise ValueError("graph 'Q': no such graph")

    monkeypatch.setattr(runner, "run_system", refuse)
    monkeypatch.setenv("ROS_DOMAIN_ID", "0")  # no domain_coordinator lock needed
    args = argparse.Namespace(config="circulating", duration=1.0, no_monitor=True, json=True,
                              record=None, log_dir=None)
    assert cli_run._handler(args) == 2
    assert capsys.readouterr().err == "agv run: error: graph 'Q': no such graph\n"


# ---------------------------------------------------------------------- B10: blocks of mode single
@pytest.mark.parametrize("block, words", [
    ("e1@", r"block letter 'e1@': no goal after '@'"),
    ("e1,,e2", r"block letter 2 of 3 is empty"),
    ("e1,e2,", r"block letter 3 of 3 is empty"),
])
def test_block_parser_refuses_a_missing_goal_and_an_empty_letter(block, words):
    with pytest.raises(BlockError, match=words):
        parse_block(load_graph("Y"), block)


def test_mode_single_refuses_a_malformed_block():
    with pytest.raises(ModeError, match=r"block 'e1,,e2': block letter 2 of 3 is empty"):
        make_controller("single", {"graph": load_graph("Y"), "dock_tol": 1e-3, "goal": "e1,,e2"})
    c = make_controller("single", {"graph": load_graph("Y"), "dock_tol": 1e-3, "goal": "e1,e2"})
    with pytest.raises(ModeError, match="no goal after '@'"):
        c.set_goal("e1@,e2")
    assert c.pattern == "e1,e2"  # the running block is kept


# ---------------------------------------------------------------------- B8: word modes at start-up
def _word_params(**kw):
    p = {"graph": load_graph("Y"), "dock_tol": 1e-3, "goal": "", "max_speed": 1.0, "dwell": 1.0,
         "dock_min_hold": 0.05, "junction_radius": 0.1, "min_separation": 0.05}
    p.update(kw)
    return p


def test_blocking_zones_refuses_a_junction_radius_below_min_separation_at_start_up():
    with pytest.raises(ModeError, match=r"junction_radius 0.05 is below min_separation 0.1"):
        make_controller("blocking_zones", _word_params(junction_radius=0.05, min_separation=0.1))


@pytest.mark.parametrize("mode", ["pattern", "blocking_zones"])
def test_word_modes_refuse_a_dock_min_hold_not_below_dwell(mode):
    with pytest.raises(ModeError, match=r"dock_min_hold 0.5 is not below dwell 0.5.*lower dock_min_hold "
                                        r"or raise dwell"):
        make_controller(mode, _word_params(dwell=0.5, dock_min_hold=0.5))
    assert make_controller(mode, _word_params(dwell=0.5, dock_min_hold=0.0)).field is None


def test_supervisor_process_refuses_a_bad_junction_radius(ros_env):
    res = subprocess.run([sys.executable, "-m", "agv_graph_control.nodes.supervisor", "--ros-args",
                          "-p", "mode:=blocking_zones", "-p", "junction_radius:=0.05",
                          "-p", "min_separation:=0.1"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stderr
    assert "SupervisorNode: refused to start: mode 'blocking_zones': junction_radius 0.05" in res.stderr


# ---------------------------------------------------------------------- B6: state file
def test_check_state_file(tmp_path):
    check_state_file("")
    check_state_file(str(tmp_path / "s.json"))
    assert list(tmp_path.iterdir()) == []  # the probe file is removed
    with pytest.raises(ValueError, match=r"folder /nonexistent/dir does not exist"):
        check_state_file("/nonexistent/dir/s.json")
    with pytest.raises(ValueError, match="is a folder"):
        check_state_file(str(tmp_path))


def test_vehicle_process_refuses_an_unwritable_state_file(ros_env):
    res = subprocess.run([sys.executable, "-m", "agv_graph_control.nodes.vehicle", "--ros-args",
                          "-p", "state_file:=/nonexistent/dir/s.json"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stderr
    assert "refused to start: state_file /nonexistent/dir/s.json: folder /nonexistent/dir does not " \
           "exist" in res.stderr
    assert "Traceback" not in res.stderr


@pytest.fixture
def ctx(ros_env):
    rclpy = pytest.importorskip("rclpy")
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    nodes = []
    try:
        yield context, nodes
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=context)


def _vehicle(ctx, **params):
    from rclpy.parameter import Parameter

    from agv_graph_control.nodes.vehicle import VehicleNode

    context, nodes = ctx
    node = VehicleNode(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    nodes.append(node)
    return node


def _move(node, until, timeout=30.0):
    """Tick the moving vehicle until ``until()`` (a deadline, not a fixed time: a busy machine
    ticks less often); return the number of ticks."""
    # The vehicle moves only on a movement authority (issue 10): one along e1, valid for a minute.
    from agv_graph_control.control.movement_authority import MovementAuthority, Segment

    here = node.kin.position
    assert node.kin.offer(MovementAuthority((Segment("e1", here, 1.0),), node.clock(), 60.0), [0.5],
                          node.clock(), node.deceleration) is None
    node._last_cmd = time.monotonic() + 60.0
    end = time.monotonic() + timeout
    ticks = 0
    while not until():
        assert time.monotonic() < end, f"not within {timeout:g} s of ticking ({ticks} ticks)"
        node.tick()
        ticks += 1
        time.sleep(0.002)
    return ticks


def test_vehicle_saves_on_change_at_most_every_50_ms(ctx, tmp_path, monkeypatch):
    from agv_graph_control.nodes import vehicle

    path = tmp_path / "x.json"
    node = _vehicle(ctx, state_file=str(path), initial_position=0.1, rate_hz=2000.0)
    writes = []
    real = vehicle.save_state
    # Each write's time on the vehicle's own clock (it sets the next due time just before writing).
    monkeypatch.setattr(vehicle, "save_state",
                        lambda *a: (writes.append(node._next_save - vehicle.SAVE_PERIOD), real(*a)))
    ticks = _move(node, lambda: len(writes) >= 4)
    # Moving, the position changes on every tick: still no two writes closer than 50 ms (a busy
    # machine only makes them further apart), so not one per tick.
    gaps = [b - a for a, b in zip(writes, writes[1:])]
    assert min(gaps) >= vehicle.SAVE_PERIOD - 1e-9, gaps
    assert ticks > len(writes), (ticks, len(writes))
    n = len(writes)
    node.kin.stop()
    for _ in range(20):
        node.tick()
    assert len(writes) <= n + 1  # standing still: nothing new to write
    node.close()
    saved = json.loads(path.read_text())
    assert (saved["edge"], saved["position"]) == (node.kin.edge, node.kin.position)


def test_vehicle_keeps_running_when_the_state_file_cannot_be_written(ctx, tmp_path, monkeypatch):
    from agv_graph_control.nodes import vehicle

    node = _vehicle(ctx, state_file=str(tmp_path / "x.json"), initial_position=0.1)

    def full(*args):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(vehicle, "save_state", full)
    start = node.kin.position
    _move(node, lambda: node.save_errors >= 2)
    assert node.kin.position > start
    assert node.save_errors >= 2 and "No space left" in node.last_save_error
    assert node.status()["state_file_errors"] == node.save_errors
    node.close()  # the final save fails too, without raising


# ---------------------------------------------------------------------- B9: run-time parameter changes
@pytest.mark.parametrize("kind, name, value", [("vehicle", "max_speed", 2.0), ("vehicle", "agv_id", "z"),
                                               ("supervisor", "min_separation", 0.2),
                                               ("scheduler", "status_period", 2.0)])
def test_run_time_parameter_change_is_refused_with_the_nodes_reason(ctx, kind, name, value):
    import importlib

    from rclpy.parameter import Parameter

    cls = {"vehicle": "VehicleNode", "supervisor": "SupervisorNode", "scheduler": "SchedulerNode"}[kind]
    context, nodes = ctx
    node = getattr(importlib.import_module(f"agv_graph_control.nodes.{kind}"), cls)(context=context)
    nodes.append(node)
    before = node.get_parameter(name).value
    res = node.set_parameters([Parameter(name, value=value)])
    assert len(res) == 1 and not res[0].successful
    assert res[0].reason.startswith(f"{name}: read at start-up only; restart the node"), res[0].reason
    assert node.get_parameter(name).value == before


def test_integer_override_of_a_double_parameter_is_stored_as_a_double(ctx):
    from rclpy.parameter import Parameter

    node = _vehicle(ctx, rate_hz=100, max_speed=2)
    assert node.rate_hz == 100.0 and node.max_speed == 2.0
    p = node.get_parameter("rate_hz")
    assert p.type_ == Parameter.Type.DOUBLE and p.value == 100.0


@pytest.mark.parametrize("value, words", [(0, r"rate_hz out of range: 0 is not in \[1, 2000\]"),
                                          ("fast", r"rate_hz: expecting a number \(double\), got 'fast'")])
def test_bad_override_of_a_double_parameter_is_refused(ctx, value, words):
    with pytest.raises(ValueError, match=words):
        _vehicle(ctx, rate_hz=value)


# ---------------------------------------------------------------------- B7: start-up vs run time
def test_supervisor_turns_a_failing_controller_into_a_protective_stop(ctx):
    from agv_graph_control.nodes.supervisor import SupervisorNode

    context, nodes = ctx
    from builtin_interfaces.msg import Time

    from agv_graph_control.control.stamped_state import StampedState

    node = SupervisorNode(context=context)
    nodes.append(node)
    now, stamp = time.monotonic(), node.clock()
    header = Time(sec=int(stamp), nanosec=int((stamp % 1) * 1e9))
    node.latest = {"x": (StampedState("x", "e1", 0.5, 0.0, stamp), 0.0, header, now),
                   "y": (StampedState("y", "e2", 0.25, 0.0, stamp), 0.0, header, now)}
    real = node.controller.step
    for exc in (ValueError("no field here"), AssertionError("broken invariant"), ModeError("bad goal")):
        def fail(t, positions, velocities=None, exc=exc):
            raise exc

        node.controller.step = fail
        node.control("x")  # does not raise
        assert str(exc) in node.stop_reason
    assert node.stop_reason == "bad goal"
    assert node.stops == 1  # one stop, still active
    node.controller.step = real
    node.control("x")
    assert node.stop_reason is None


def _node_class(fail_at):
    """A stand-in node for main_for: fails at start-up, or in a timer callback at run time."""
    from rclpy.node import Node

    class Boom(Node):
        def __init__(self):
            super().__init__("boom")
            if fail_at == "start":
                raise ValueError("bad parameter")
            self.create_timer(0.01, self.tick)

        def tick(self):
            raise ValueError("a callback bug")

    return Boom


def test_main_for_separates_start_up_errors_from_run_time_errors(ros_env, capsys):
    pytest.importorskip("rclpy")
    from agv_graph_control.nodes.common import main_for

    assert main_for(_node_class("start"), "help", ["boom"]) == 2
    assert "Boom: refused to start: bad parameter" in capsys.readouterr().err
    with pytest.raises(ValueError, match="a callback bug"):
        main_for(_node_class("run"), "help", ["boom"])
    assert "refused to start" not in capsys.readouterr().err


# ---------------------------------------------------------------------- stamps from the future
def _joint(names, positions, stamp, velocity=(0.0,), effort=(), frame=""):
    from builtin_interfaces.msg import Time
    from sensor_msgs.msg import JointState

    msg = JointState(name=list(names), position=list(positions), velocity=list(velocity), effort=list(effort))
    msg.header.stamp = Time(sec=int(stamp), nanosec=int((stamp % 1) * 1e9))
    msg.header.frame_id = frame
    return msg


def test_offer_refuses_an_authority_stamped_ahead_of_the_vehicles_clock():
    """Taken, it would make every true authority after it read as outdated (a frozen vehicle)."""
    from agv_graph_control.control.kinematics import VehicleKinematics
    from agv_graph_control.control.movement_authority import MovementAuthority, Segment

    kin = VehicleKinematics(load_graph("Y"), "e1", 0.2, 1.0)
    forged = MovementAuthority((Segment("e1", 0.2, 1.0),), 1000.0 + 0.01, 0.5)
    assert kin.offer(forged, [0.0], 1000.0, 8.0, clock_bound=0.005) == "future"
    assert kin.authority is None
    within = MovementAuthority((Segment("e1", 0.2, 1.0),), 1000.004, 0.5)   # within the clock bound
    assert kin.offer(within, [0.0], 1000.0, 8.0, clock_bound=0.005) is None
    true = MovementAuthority((Segment("e1", 0.2, 1.0),), 1000.02, 0.5)
    assert kin.offer(true, [0.0], 1000.03, 8.0) is None and kin.authority is true


def test_supervisor_refuses_a_state_from_the_future_and_keeps_taking_the_true_ones(ctx):
    from agv_graph_control.nodes.supervisor import SupervisorNode

    context, nodes = ctx
    node = SupervisorNode(context=context)
    nodes.append(node)
    now = node.clock()
    node.on_state("x", _joint(["e1"], [0.5], now + 1000.0, frame="x"))   # forged: 1000 s ahead
    assert node.refused_states == 1 and node.latest["x"] is None
    node.on_state("x", _joint(["e1"], [0.5], now, frame="y"))            # y's state on x's topic
    assert node.refused_states == 2 and node.latest["x"] is None
    node.on_state("x", _joint(["e1"], [0.5], node.clock(), frame="x"))   # the true one is taken
    assert node.refused_states == 2 and node.latest["x"][0].position == 0.5
    node.on_state("x", _joint(["e1"], [0.6], node.clock()))             # no frame_id: taken too
    assert node.latest["x"][0].position == 0.6


def test_vehicle_refuses_a_command_from_the_future_and_takes_the_true_ones_after_it(ctx):
    node = _vehicle(ctx)
    here = node.kin.position
    node.take_command(_joint(["e1"], [here, 1.0], node.clock() + 1000.0, velocity=[0.0], effort=[0.5]))
    assert node.refused == 1 and node.accepted == 0 and "ahead of the vehicle's clock" in node.last_refusal
    node.take_command(_joint(["e1"], [here, 1.0], node.clock(), velocity=[0.0], effort=[0.5]))
    assert node.accepted == 1 and node.outdated == 0


def test_vehicle_refuses_a_peer_state_from_the_future(ctx):
    node = _vehicle(ctx)
    node.on_peer_state("z", _joint(["e2"], [0.5], node.clock() + 1000.0, frame="z"))
    assert node.peer_states.get("z") is None
    node.on_peer_state("z", _joint(["e2"], [0.5], node.clock(), frame="z"))
    assert node.peer_states["z"].position == 0.5


def test_supervisor_refuses_a_huge_goal_unread_and_keeps_its_echo_small(ctx):
    from agv_graph_control.nodes.supervisor import MAX_GOAL_CHARS, MAX_REASON_CHARS, SupervisorNode

    context, nodes = ctx
    node = SupervisorNode(context=context)
    nodes.append(node)
    node._set_goal("x" * (MAX_GOAL_CHARS + 1))
    assert node.goal_refusals == 1 and "refused unread" in node.last_refusal["reason"]
    assert len(json.dumps(node.goal_status())) < 3000
    node._set_goal("(x1)" * (MAX_GOAL_CHARS // 4))   # read, refused, its reason quoting it cut short
    assert node.goal_refusals == 2
    assert len(node.last_refusal["reason"]) <= MAX_REASON_CHARS and len(node.last_goal_error) <= MAX_REASON_CHARS
    assert len(json.dumps(node.goal_status())) < 4000


def test_a_peer_silent_past_its_timeout_is_still_an_obstacle_and_the_stop_says_so(ctx):
    """A vehicle that stops publishing is still there (a crashed node's AGV): its last state
    stays an obstacle, and the reason of the stop names the silence (a ghost id shows as one)."""
    from agv_graph_control.control.movement_authority import MovementAuthority, Segment

    node = _vehicle(ctx)
    here = node.kin.position
    assert node.kin.edge == "e1" and here < 0.9
    assert node.kin.offer(MovementAuthority((Segment("e1", here, 1.0),), node.clock(), 60.0), [0.5],
                          node.clock(), node.deceleration) is None
    node.on_peer_state("z", _joint(["e1"], [here + 0.05], node.clock() - 5.0, frame="z"))
    why = node.peer_hazard(node.clock(), 0.02, True)
    assert why is not None and why.startswith("peer z too close")
    assert "silent for more than peer_timeout 1 s" in why


def test_the_monitors_take_the_true_states_and_judge_none_from_the_future(ctx):
    from agv_graph_control.nodes.fleet_monitor import FleetMonitor
    from agv_graph_control.nodes.monitor import MonitorNode

    context, nodes = ctx
    pair = MonitorNode(context=context)
    nodes.append(pair)
    now = pair.get_clock().now().nanoseconds * 1e-9
    pair.on_state("x", _joint(["e1"], [0.5], now + 1000.0, frame="x"))
    assert pair.states["x"] is None
    pair.on_state("x", _joint(["e1"], [0.5], now, frame="x"))
    assert pair.states["x"] == ("e1", 0.5, 0.0)
    fleet = FleetMonitor(["x"], load_graph("Y"))   # in its own context
    try:
        fleet._on_state("x", _joint(["e1"], [0.5], now + 1000.0))
        assert "x" not in fleet.states
        fleet._on_state("x", _joint(["e1"], [0.4], now))
        assert fleet.states["x"].position == 0.4
    finally:
        fleet.close()


def test_the_monitor_counts_no_event_of_an_unknown_docking_symbol(ctx):
    """Forged events `{"symbol": "(zz)"}` made the summary's word `(x1)(y2)(zz)(zz)(zz)`."""
    from std_msgs.msg import String

    from agv_graph_control.nodes.monitor import MonitorNode

    context, nodes = ctx
    mon = MonitorNode(context=context)
    nodes.append(mon)
    mon.cspace = {"mode": "circulating"}
    for data in ('{"symbol": "(x1)", "index": 0}', '{"symbol": "(zz)"}', '{"symbol": 5}',
                 '{"symbol": "hello"}', '{"symbol": ""}'):
        mon.on_event(String(data=data))
    assert [e["symbol"] for e in mon.events] == ["(x1)"]
    assert mon.malformed["/agv/events"] == 4
    mon.cspace = {"mode": "single"}   # mode single: goal visits name edges
    mon.on_event(String(data='{"symbol": "spur_n"}'))
    mon.on_event(String(data='{"symbol": "%s"}' % ("z" * 1000)))
    assert [e["symbol"] for e in mon.events] == ["(x1)", "spur_n"] and mon.malformed["/agv/events"] == 5


def test_a_status_whose_reason_alone_changes_is_published_at_most_every_reason_period(ctx, monkeypatch):
    """A peer stop's reason holds a predicted separation that changes every tick: 50 statuses a
    second at 50 Hz. A new state or stop kind is published at once, a new reason alone at most
    every REASON_PERIOD, and the last one held back is sent then (by the tick)."""
    from agv_graph_control.control.stops import VehicleState, VehicleStop
    from agv_graph_control.nodes import vehicle

    node = _vehicle(ctx)
    sent = []
    monkeypatch.setattr(node.status_pub, "publish", lambda m: sent.append(json.loads(m.data)["reason"]))
    clock = [1000.0]   # the node's own seconds, stepped here (not the machine's: it may be busy)
    monkeypatch.setattr(node, "seconds", lambda: clock[0])
    node._set_mode(VehicleState.PROTECTIVE_STOP, "peer y too close: predicted separation 0.05", VehicleStop.PEER)
    for k in range(20):
        clock[0] += vehicle.REASON_PERIOD / 40
        node._set_mode(VehicleState.PROTECTIVE_STOP, f"peer y too close: predicted separation 0.0{k}",
                       VehicleStop.PEER)
        node.publish_held_reason(node.seconds())
    assert len(sent) == 1 and node.reason.endswith("0.019")   # within REASON_PERIOD of the first
    clock[0] += vehicle.REASON_PERIOD
    node.publish_held_reason(node.seconds())                  # the held reason, sent by the next tick
    assert sent[-1].endswith("0.019") and len(sent) == 2
    node._set_mode(VehicleState.PROTECTIVE_STOP, "no valid command for 0.5 s", VehicleStop.COMMAND_TIMEOUT)
    assert len(sent) == 3 and node.protective_stops == 1   # a new kind: at once, the same stop


def test_braking_to_rest_before_exit_is_no_protective_stop_in_the_count(ctx):
    """`agv monitor --fleet` counted 8 stops at the end of a run whose summary said 0: the
    vehicles' halt on SIGINT (stop_kind halt) raised their protective_stops counter."""
    import json

    node = _vehicle(ctx, initial_position=0.1, rate_hz=200.0)
    sent = []
    node.status_pub.publish = lambda m: sent.append(json.loads(m.data))
    _move(node, lambda: node.kin.velocity > 0.2)
    node.halt("SIGINT received")
    end = time.monotonic() + 30.0
    while not node.halted() and time.monotonic() < end:
        node.tick()
        time.sleep(0.002)
    assert node.halted() and node.kin.velocity == 0.0
    halts = [s for s in sent if s.get("stop_kind") == "halt"]
    assert halts and halts[-1]["state"] == "protective_stop" and "SIGINT received" in halts[-1]["reason"]
    assert node.protective_stops == 0 and all(s["protective_stops"] == 0 for s in sent)


def test_two_writers_of_one_state_topic_stop_the_supervisor_and_the_vehicles(ctx):
    """Forged states beside the true ones (no forged command) drove x into y (helper A, 2026-12-17):
    the supervisor took the forged ones, stamped ahead, as the newest. Two writers on one state
    topic are now a protective stop of the supervisor, a peer hazard of the vehicles and a hold of
    the traffic supervisor: over a real subscription, the states of the two writers interleave."""
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from agv_graph_control.control.stops import StopKind
    from agv_graph_control.nodes.common import QOS
    from agv_graph_control.nodes.supervisor import SupervisorNode

    context, nodes = ctx
    sup = SupervisorNode(context=context)
    veh = _vehicle(ctx, agv_id="y", peers=["x"], initial_edge="e2")
    src = Node("writers", context=context)
    nodes += [sup, src]
    true_pub = src.create_publisher(JointState, "/agv/x/state", QOS["sensor"])
    forged_pub = src.create_publisher(JointState, "/agv/x/state", QOS["sensor"])
    ex = rclpy.executors.SingleThreadedExecutor(context=context)
    for n in (sup, veh, src):
        ex.add_node(n)

    def send(pubs, until, timeout=30.0):
        end = time.monotonic() + timeout
        while not until():
            assert time.monotonic() < end, "not within the time"
            for p in pubs:
                if p is true_pub:
                    p.publish(_joint(["e1"], [0.3], sup.clock(), frame="x"))
                else:   # forged: elsewhere, stamped 0.2 s ahead (within state_timeout)
                    p.publish(_joint(["e3"], [0.9], sup.clock() + 0.2, frame="x"))
                ex.spin_once(timeout_sec=0.005)

    send([true_pub], lambda: sup.latest["x"] is not None and veh.peer_states.get("x") is not None)
    end = time.monotonic() + 0.5
    while time.monotonic() < end:   # the true writer alone for a while: no conflict
        send([true_pub], lambda: True)
        true_pub.publish(_joint(["e1"], [0.3], sup.clock(), frame="x"))
        ex.spin_once(timeout_sec=0.01)
    assert sup._cause(sup.seconds()) is None or sup._cause(sup.seconds())[0] != StopKind.CONFLICTING_STATES
    assert veh.peer_conflict() is None
    send([forged_pub, true_pub], lambda: sup.writers.conflicts(time.monotonic()) and veh.peer_conflict())
    kind, why = sup._cause(sup.seconds())
    assert kind == StopKind.CONFLICTING_STATES and "two writers publish /agv/x/state" in why
    assert "/agv/x/state" in veh.peer_hazard(veh.clock(), 0.02, True)
    ex.shutdown()


def test_a_burst_of_jobs_is_queued_whole(ctx):
    """30 jobs sent at once kept 10 (the jobs subscription was keep-last 10): the rest vanished
    without a refusal. Its depth is now 1000; a publisher as deep loses none either."""
    import rclpy
    from rclpy.node import Node
    from std_msgs.msg import String

    from agv_graph_control.nodes import topics
    from agv_graph_control.nodes.common import QOS
    from agv_graph_control.nodes.scheduler import SchedulerNode

    context, nodes = ctx
    sched = SchedulerNode(context=context)
    src = Node("jobs_burst", context=context)
    nodes += [sched, src]
    pub = src.create_publisher(String, topics.SCHEDULER_JOBS, QOS["input_queue"])
    ex = rclpy.executors.SingleThreadedExecutor(context=context)
    for n in (sched, src):
        ex.add_node(n)
    end = time.monotonic() + 30.0
    while pub.get_subscription_count() == 0:
        assert time.monotonic() < end
        ex.spin_once(timeout_sec=0.05)
    for _ in range(30):
        pub.publish(String(data="(x1)(y1)"))
    end = time.monotonic() + 30.0
    while len(sched.queue.pending) + (sched.queue.current is not None) < 30:
        assert time.monotonic() < end, f"{len(sched.queue.pending)} pending"
        ex.spin_once(timeout_sec=0.05)
    assert sched.queue.refused == 0
    ex.shutdown()


@pytest.mark.parametrize("judge", ["monitor", "supervisor", "fleet_monitor"])
def test_a_judge_starved_of_cpu_hears_every_state_late_and_sees_no_false_meeting(ctx, judge):
    """At load 11 the fleet monitor judged 0.718 m against a floor of 0.8 (helper D, session 20):
    starved for 0.5-1 s, it had lost every AGV's states of that time (keep last 5), and across the
    hole it took an AGV driving at 2 m/s as standing where it was before. The judges now read the
    states with a deep queue (QoS sensor_record) and wait for the counterpart of a state instead of
    taking the other AGV as standing. Here y drives 0.3 ahead of x up e1 for 2 s while the judge
    is not spun at all; then it is, and hears x's and y's queued states in whatever order."""
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from agv_graph_control.nodes.common import QOS

    context, nodes = ctx
    executors = [rclpy.executors.SingleThreadedExecutor(context=context)]
    if judge == "monitor":
        from agv_graph_control.nodes.monitor import MonitorNode

        node = MonitorNode(context=context)
        least = lambda: node.min_separation  # noqa: E731
        executors[0].add_node(node)
    elif judge == "supervisor":
        from agv_graph_control.nodes.supervisor import SupervisorNode

        node = SupervisorNode(context=context)
        least = lambda: node.min_sep_seen  # noqa: E731
        executors[0].add_node(node)
    else:
        from agv_graph_control.nodes.fleet_monitor import FleetMonitor

        # It spins in its own thread: holding its lock starves it (its state callback waits).
        node = FleetMonitor(["x", "y"], load_graph("Y"), node_name="starved_fleet_monitor")
        least = lambda: node.watch.least  # noqa: E731
    if judge != "fleet_monitor":
        nodes.append(node)
    src = Node("states_source", context=context)
    nodes.append(src)
    pubs = {i: src.create_publisher(JointState, f"/agv/{i}/state", QOS["sensor"]) for i in "xy"}

    def spin(seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            for ex in executors:
                ex.spin_once(timeout_sec=0.002)

    end = time.monotonic() + 30.0
    while not all(p.get_subscription_count() >= 1 for p in pubs.values()):
        assert time.monotonic() < end, "the judge's state subscriptions were not matched"
        spin(0.05)
    spin(0.5)
    speed, k = 0.2, 0

    def publish(k):
        t = time.time()
        tau = k / 50.0
        for i, start in (("x", 0.1), ("y", 0.4)):
            pubs[i].publish(_joint(["e1"], [start + speed * tau], t, velocity=(speed,), frame=i))

    while k < 10:   # heard as they come
        publish(k)
        k += 1
        spin(0.02)
    starve = node._lock if judge == "fleet_monitor" else None
    try:
        if starve is not None:
            starve.acquire()
        while k <= 110:   # 2 s, the judge starved: nothing of it runs
            publish(k)
            k += 1
            time.sleep(0.02)
    finally:
        if starve is not None:
            starve.release()
    spin(3.0)
    try:
        assert least() == pytest.approx(0.3, abs=1e-6), least()
    finally:
        for ex in executors:
            ex.shutdown()
        if judge == "fleet_monitor":
            node.close()
