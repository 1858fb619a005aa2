"""Over ROS: the supervisor's navigate mode reaches a goal pair set by parameter, then two
set at run time on the goal topic, the last one on a fin (isolated domain, bounded waits,
every process ended)."""

from __future__ import annotations

import pytest

from agv_graph_control.ygraph.navigation import parse_goal

pytestmark = pytest.mark.timeout(300)

GOAL_TOPIC = "/agv/nav_goal"


def _latest(probe, who):
    msgs = probe.get(f"/agv/{who}/state")
    return (msgs[-1][1].name[0], float(msgs[-1][1].position[0])) if msgs else None


def _goal_error(probe, text):
    """Product distance of the latest x and y states to the goal ``text``."""
    g = parse_goal(text)
    sx, sy = _latest(probe, "x"), _latest(probe, "y")
    if sx is None or sy is None:
        return float("inf")
    dx = abs(sx[1] - g.a) if sx[0] == f"e{g.ix}" else sx[1] + g.a
    dy = abs(sy[1] - g.b) if sy[0] == f"e{g.iy}" else sy[1] + g.b
    return max(dx, dy)


def _arrived(probe):
    """The latest cspace state if it reports the arrival (else None)."""
    got = probe.json("/agv/cspace")
    ok = bool(got) and got[-1].get("arrived") is True and got[-1].get("goal_distance", 1.0) < 2e-3
    return got[-1] if ok else None


def test_navigate_reaches_parameter_goal_then_topic_goals(ros_probe, processes):
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    probe = ros_probe
    for i in "xy":
        probe.subscribe(JointState, f"/agv/{i}/state", "sensor")
    probe.subscribe(String, "/agv/cspace", "latched")
    goal_a = "x=e1:0.6,y=e3:0.3"
    goal_b = "x=e2:0.5,y=e1:0.25"   # x must cross v0 and y change edge
    for i, (edge, pos) in (("x", ("e1", 0.2)), ("y", ("e2", 0.5))):
        processes.node("vehicle", f"vehicle_{i}", {"agv_id": i, "graph": "Y", "initial_edge": edge,
                                                   "initial_position": pos, "rate_hz": 50.0,
                                                   "command_timeout": 1.0, "min_separation": 0.02})
    processes.node("supervisor", "supervisor", {"mode": "navigate", "goal": goal_a, "rate_hz": 50.0,
                                                "min_separation": 0.02, "max_speed": 1.0})

    probe.wait_for(lambda: _goal_error(probe, goal_a) < 2e-3, 90.0, f"arrival at {goal_a}")
    # The report itself (a later cspace state may come before the assertions).
    status = probe.wait_for(lambda: _arrived(probe), 30.0, "the supervisor's arrival report")
    assert status["mode"] == "navigate" and status["stop"] is None
    assert status["Phi"] < 1e-4

    pub = probe.publisher(String, GOAL_TOPIC, "latched")
    probe.wait_for(lambda: pub.get_subscription_count() >= 1, 30.0, "the supervisor's goal subscription")
    pub.publish(String(data=goal_b))
    probe.wait_for(lambda: _arrived(probe) is None, 30.0, "the new goal to be taken (arrival cleared)")
    probe.wait_for(lambda: _goal_error(probe, goal_b) < 2e-3, 90.0, f"arrival at {goal_b}")
    probe.wait_for(lambda: _arrived(probe), 30.0, "the arrival report for the topic goal")

    # a goal on a fin: both AGVs on e2, x nearer v0 (x goes in, y follows onto e2, x re-enters)
    goal_c = "x=e2:0.3,y=e2:0.6"
    pub.publish(String(data=goal_c))
    probe.wait_for(lambda: _arrived(probe) is None, 30.0, "the fin goal to be taken")
    probe.wait_for(lambda: _goal_error(probe, goal_c) < 2e-3, 90.0, f"arrival at {goal_c}")
    probe.wait_for(lambda: _arrived(probe), 30.0, "the arrival report for the fin goal")

    seps = probe.separations()
    assert len(seps) > 100
    assert min(seps) > 0.02
    # No protective stop but the response to a late message (a starved process on a busy machine:
    # a stale state, a late command), never one of the navigation's.
    late = ("stale", "no valid command", "movement authority expired")
    assert not [s for s in probe.stops() if not any(w in s.reason for w in late)], probe.stops()
