"""Stamped states: checks of a state message and the separation of states brought to one time."""

from __future__ import annotations

import math

import pytest

from agv_graph_control.control.stamped_state import (StampedState, StateError, bring_to_time,
                                                     separation_at_common_time, state_from_fields)
from agv_graph_control.graph import load_graph


@pytest.fixture(scope="module")
def Y():
    return load_graph("Y")


@pytest.mark.parametrize("position", [5.0, -3.0, 1e300, float("nan"), float("inf")])
def test_a_position_off_its_edge_is_refused(Y, position):
    with pytest.raises(StateError, match=r"off edge 'e1': it must lie in \[0, 1\]"):
        state_from_fields("x", ["e1"], [position], [0.0], 10.0, Y)


@pytest.mark.parametrize("names, positions, velocities, stamp, words", [
    (["e9"], [0.5], [0.0], 1.0, "unknown edge 'e9'"),
    (["e1", "e2"], [0.5], [0.0], 1.0, "a state names 1 edge"),
    (["e1"], [0.5], [float("nan")], 1.0, "velocity nan on 'e1' is not a finite number"),
    (["e1"], [0.5], [0.0], 0.0, "a state needs a positive, finite header.stamp"),
])
def test_malformed_states_are_refused_with_the_reason(Y, names, positions, velocities, stamp, words):
    with pytest.raises(StateError, match=words):
        state_from_fields("x", names, positions, velocities, stamp, Y)


def test_a_good_state_is_read_and_clipped_onto_its_edge(Y):
    s = state_from_fields("x", ["e2"], [1.0 + 1e-12], [], 3.5, Y)
    assert s == StampedState("x", "e2", 1.0, 0.0, 3.5)
    assert s.age(4.0) == pytest.approx(0.5)


def test_states_are_brought_to_the_newest_stamp(Y):
    # x stamped 0.2 s before y, moving towards y at 0.5: at y's stamp it is 0.1 closer.
    states = {"x": StampedState("x", "e1", 0.2, 0.5, 10.0), "y": StampedState("y", "e1", 0.6, 0.0, 10.2)}
    assert separation_at_common_time(states, Y) == pytest.approx(0.3)
    # The latest-state separation (0.4) would be wrong; at an explicit later time it is smaller still.
    assert separation_at_common_time(states, Y, t=10.4) == pytest.approx(0.2)


def test_extrapolation_past_a_vertex_is_conservative(Y):
    # x reaches v0 after 0.1 s and may go on onto any edge: at t+0.3 it is within 0.2 of v0.
    x = StampedState("x", "e1", 0.1, -1.0, 0.0)
    assert bring_to_time(x, Y, 0.3) == ("e1", 0.0, pytest.approx(0.2))
    y = StampedState("y", "e2", 0.5, 0.0, 0.3)
    assert separation_at_common_time({"x": x, "y": y}, Y) == pytest.approx(0.3)
    assert separation_at_common_time({"x": x, "y": StampedState("y", "e2", 0.1, 0.0, 0.3)}, Y) == 0.0


def test_clock_bound_widens_moving_states(Y):
    states = {"x": StampedState("x", "e1", 0.5, 1.0, 1.0), "y": StampedState("y", "e2", 0.5, 0.0, 1.0)}
    assert separation_at_common_time(states, Y) == pytest.approx(1.0)
    assert separation_at_common_time(states, Y, clock_bound=0.1) == pytest.approx(0.9)


def test_fewer_than_two_states_have_no_separation(Y):
    assert separation_at_common_time({}, Y) == math.inf
    assert separation_at_common_time({"x": StampedState("x", "e1", 0.5, 0.0, 1.0)}, Y) == math.inf


def test_three_states_give_the_least_pair(Y):
    states = {"a": StampedState("a", "e1", 0.5, 0.0, 1.0), "b": StampedState("b", "e2", 0.5, 0.0, 1.0),
              "c": StampedState("c", "e3", 0.2, 0.0, 1.0)}
    assert separation_at_common_time(states, Y) == pytest.approx(0.7)


def test_separation_watch_judges_each_state_at_its_own_stamp(Y):
    from agv_graph_control.control.stamped_state import SeparationWatch

    w = SeparationWatch(Y)
    for k in range(5):  # x runs towards v0 on e1: 0.5 at t=1.0 ... 0.1 at t=1.4
        assert w.add(StampedState("x", "e1", 0.5 - 0.1 * k, -1.0, 1.0 + 0.1 * k)) == math.inf
    # y's state arrives late: it is judged against x interpolated at its stamp (0.45 at 1.05).
    assert w.add(StampedState("y", "e2", 0.3, 0.0, 1.05)) == pytest.approx(0.3 + 0.45)
    # x's next state is newer than everything y said: not judged yet (no extrapolation) ...
    assert w.add(StampedState("x", "e1", 0.05, -1.0, 1.45)) == math.inf
    # ... until y's next state: then every x state since y's previous one is judged against y.
    assert w.add(StampedState("y", "e2", 0.3, 0.0, 1.5)) == pytest.approx(0.35)
    assert w.least == pytest.approx(0.35)
    assert w.add(StampedState("y", "e2", 0.3, 0.0, 1.5)) == math.inf  # a duplicate is not counted


def test_separation_watch_interpolates_through_a_vertex(Y):
    from agv_graph_control.control.stamped_state import SeparationWatch, position_between

    a, b = StampedState("x", "e1", 0.02, -1.0, 2.0), StampedState("x", "e3", 0.02, 1.0, 2.04)
    assert position_between(a, b, 2.02, Y) == ("e1", pytest.approx(0.0), 0.0)
    assert position_between(a, b, 2.03, Y) == ("e3", pytest.approx(0.01), 0.0)
    w = SeparationWatch(Y)
    w.add(a)
    w.add(b)
    # y 0.1 up e2 when x is at v0: exactly 0.1 (extrapolating x's first state would say 0.08).
    assert w.add(StampedState("y", "e2", 0.1, 0.0, 2.02)) == pytest.approx(0.1)


def test_separation_watch_takes_a_silent_agv_where_it_was(Y):
    from agv_graph_control.control.stamped_state import SETTLED_AFTER, SILENT_AFTER, SeparationWatch

    w = SeparationWatch(Y)
    w.add(StampedState("y", "e1", 0.6, 0.5, 1.0))
    w.add(StampedState("x", "e1", 0.4, 0.0, 1.0 + SILENT_AFTER / 2))
    w.add(StampedState("x", "e1", 0.5, 0.0, 1.0 + SILENT_AFTER))
    # y may only be late: nothing is judged against where it was last heard of, yet.
    assert w.least == math.inf
    w.add(StampedState("x", "e1", 0.45, 0.0, 1.0 + SETTLED_AFTER))
    # Now its silence is real: x's states from SILENT_AFTER after y's last one on, against y at 0.6.
    assert w.least == pytest.approx(0.1)
    assert w.add(StampedState("x", "e1", 0.55, 0.0, 2.0 + SETTLED_AFTER)) == pytest.approx(0.05)


def test_separation_watch_is_not_fooled_by_a_watcher_starved_of_cpu(Y):
    # x follows y up e1 at 0.3 apart, both at 0.1/s, states at 50 Hz. A watcher that was starved
    # for 2 s hears x's queued states before y's: x at 0.5 at 12 s is 0.1 short of where y was at
    # 10 s, but y was at 0.8 by then. Judging x against y's last state heard would say 0.1.
    from agv_graph_control.control.stamped_state import SeparationWatch

    def states(agv, start):
        return [StampedState(agv, "e1", start + 0.1 * (k / 50), 0.1, 8.0 + k / 50) for k in range(201)]

    x, y = states("x", 0.1), states("y", 0.4)
    for order in (x[:101] + y[:101] + x[101:] + y[101:],  # starved at 10 s, x's queue first
                  y[:101] + x[:101] + x[101:] + y[101:],
                  sorted(x + y, key=lambda s: s.stamp)):
        w = SeparationWatch(Y)
        for st in order:
            w.add(st)
        w.settle()
        assert w.least == pytest.approx(0.3)
    # A watcher that hears nothing more of y, for good, judges x against where y stands.
    w = SeparationWatch(Y)
    for st in y[:101] + x:
        w.add(st)
    w.settle()
    assert w.least == pytest.approx(0.1)


def test_separation_watch_draws_no_path_across_a_gap(Y):
    # The failure of test_vehicle_killed_restarted_and_supervisor_killed at 7b603d2 (0.0006 against
    # 0.1): y killed at e1:0.2, restarted, and first heard of 3 s later at e1:0.95, after driving
    # there; x crossed e1 meanwhile, away from where y stood. A straight line from y's last state to
    # its next one says they met; they never came nearer than x's states to y at rest.
    from agv_graph_control.control.stamped_state import SeparationWatch

    y_states = [StampedState("y", "e1", 0.2, 1.0, 10.0), StampedState("y", "e1", 0.95, 1.0, 13.0)]
    x_states = [StampedState("x", "e1", 0.9 - 0.1 * k, -0.2, 10.0 + 0.5 * k) for k in range(1, 6)]

    def least(order):
        w = SeparationWatch(Y)
        for st in order:
            w.add(st)
        return w.least

    arrived = sorted(y_states + x_states, key=lambda s: s.stamp)
    # x at e1:0.4 at 12.5 s is 0.2 from y where it stood; the line would put y at 0.825 then.
    assert least(arrived) == pytest.approx(0.2)
    # The same whatever the order: y's second state before x's, or after.
    assert least(y_states + x_states) == pytest.approx(0.2)
    assert least(x_states + y_states) == pytest.approx(0.2)
    # A short gap is still interpolated (y at 0.8 at 10.3 s between 0.2 at 10.0 s and 0.95 at 10.375 s).
    w = SeparationWatch(Y)
    for st in (StampedState("y", "e1", 0.2, 2.0, 10.0), StampedState("y", "e1", 0.95, 2.0, 10.375)):
        w.add(st)
    assert w.add(StampedState("x", "e1", 0.9, 0.0, 10.3)) == pytest.approx(0.1)


def _state_msg(names, positions, velocities=(), effort=(), sec=12, nanosec=500_000_000):
    JointState = pytest.importorskip("sensor_msgs.msg").JointState
    m = JointState()
    m.name, m.position, m.velocity, m.effort = list(names), list(positions), list(velocities), list(effort)
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec
    return m


def test_one_parser_reads_a_state_message_checked_or_as_seen(Y):
    pytest.importorskip("rclpy")
    from agv_graph_control.nodes.common import held_authority, state_from_message

    st = state_from_message("x", _state_msg(["e2"], [0.25], [-0.5]), Y)
    assert st == StampedState("x", "e2", 0.25, -0.5, 12.5)
    assert state_from_message("x", _state_msg(["e2"], [0.25]), Y).velocity == 0.0
    with pytest.raises(StateError, match="off edge 'e2'"):
        state_from_message("x", _state_msg(["e2"], [3.0]), Y)
    # an observer's view (no graph): the layout only, the values as sent
    assert state_from_message("y", _state_msg(["nowhere"], [3.0], [1.0])) == StampedState("y", "nowhere", 3.0, 1.0, 12.5)
    with pytest.raises(StateError, match="a state names 1 edge"):
        state_from_message("y", _state_msg(["e1", "e2"], [0.1]))
    assert held_authority(_state_msg(["e1"], [0.1], effort=[7.25])) == 7.25
    assert held_authority(_state_msg(["e1"], [0.1], effort=[float("nan")])) == 0.0
    assert held_authority(_state_msg(["e1"], [0.1], effort=[1.0, 2.0])) == 0.0


def test_no_node_parses_the_state_layout_itself():
    """Every reader of /agv/<id>/state goes through nodes.common.state_from_message."""
    import os
    import re

    folder = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "agv_graph_control", "nodes")
    for f in sorted(os.listdir(folder)):
        if f.endswith(".py") and f != "common.py":
            text = open(os.path.join(folder, f), encoding="utf-8").read()
            assert not re.search(r"state_from_fields\(|StampedState\(|msg\.effort\[0\]", text), f


def test_check_not_ahead_refuses_only_a_stamp_beyond_the_bound():
    from agv_graph_control.control.stamped_state import StampedState, StateError, check_not_ahead

    st = StampedState("x", "e1", 0.5, 0.0, 100.5)
    assert check_not_ahead(st, 100.0, 0.5) is st          # at the bound
    with pytest.raises(StateError, match=r"stamp 0\.5 s ahead of this node's clock \(more than 0\.4 s\)"):
        check_not_ahead(st, 100.0, 0.4)
    assert check_not_ahead(st, 0.0, 0.1) is st            # no clock yet: not judged


def test_two_writers_on_one_state_topic_are_told_from_their_states(Y):
    from agv_graph_control.control.stamped_state import WriterWatch

    w = WriterWatch(Y, anomalies=3, window=5.0, hold=5.0)
    t = 0.0
    for k in range(1, 50):           # one vehicle at 0.5 speed along e1; losses leave gaps
        t += 0.02 * (1 + k % 3)
        w.observe(StampedState("y", "e1", min(0.05 + 0.5 * t, 1.0), 0.5, 1000.0 + t), t)
    w.observe(StampedState("y", "e2", 0.3, 0.0, 1000.0 + t + 0.02), t)   # displaced: once
    for k in range(1, 50):
        w.observe(StampedState("y", "e2", 0.3, 0.0, 1000.0 + t + 0.02 * (k + 1)), t + 0.02 * k)
    t += 1.0
    assert w.conflicts(t) == () and w.reason(t, str) is None
    # A forged stream beside the true one: states stamped ahead, elsewhere.
    for k in range(10):
        w.observe(StampedState("y", "e1", 1.0, 0.0, 1000.0 + t + 0.25), t)      # forged
        w.observe(StampedState("y", "e2", 0.3, 0.0, 1000.0 + t), t + 0.01)      # true: behind it
        t += 0.02
    assert w.conflicts(t) == ("y",)
    assert "two writers publish /agv/y/state" in w.reason(t, lambda a: f"/agv/{a}/state")
    assert w.conflicts(t + 4.9) == ("y",) and w.conflicts(t + 5.2) == ()
    # Stamped now, at once, both: every state is newer, but out of reach of the one before.
    v = WriterWatch(Y)
    for k in range(10):
        v.observe(StampedState("x", "e1", 1.0, 0.0, 2000.0 + 0.02 * k), 0.02 * k)
        v.observe(StampedState("x", "e2", 0.3, 0.0, 2000.0 + 0.02 * k + 0.001), 0.02 * k + 0.001)
    assert v.conflicts(0.3) == ("x",)


def test_a_forger_claiming_a_huge_velocity_breaks_the_rule_where_the_speed_limit_is_known(Y):
    from agv_graph_control.control.stamped_state import WriterWatch

    # Between every two true states (y standing at e2:0.3) a forged one at e1:1.0 claiming 1e6:
    # with the claimed velocity each is "within reach"; with the limit it is not.
    for limit, caught in ((None, ()), (1.0, ("y",))):
        w = WriterWatch(Y, max_speed=limit)
        t = 0.0
        for _ in range(10):
            w.observe(StampedState("y", "e2", 0.3, 0.0, 1000.0 + t), t)
            w.observe(StampedState("y", "e1", 1.0, 1e6, 1000.0 + t + 0.001), t + 0.001)
            t += 0.02
        assert w.conflicts(t) == caught
    w = WriterWatch(Y, max_speed=1.0)   # a true vehicle at its speed limit is no conflict
    for k in range(100):
        w.observe(StampedState("y", "e1", 0.01 * k, 1.0, 1000.0 + 0.01 * k), 0.01 * k)
    assert w.conflicts(1.0) == ()
