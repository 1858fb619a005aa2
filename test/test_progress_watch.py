"""The live fleet's deadlock and livelock checks (control/progress_watch.py): the simulator's
definitions on states, traffic statuses and progress events, as the fleet monitor feeds them."""

from __future__ import annotations

import pytest

from agv_graph_control.control.progress_watch import ProgressWatch
from agv_graph_control.graph import load_graph


@pytest.fixture
def graph():
    return load_graph("loop_spurs")


def _edge_pair(graph):
    """Two edges that share a vertex: (first, second, shared vertex)."""
    edges = list(graph.edges.values())
    for a in edges:
        for b in edges:
            if a.name != b.name and a.head == b.tail:
                return a, b
    raise AssertionError("no two consecutive edges")


def test_an_agv_standing_with_an_order_for_the_window_is_a_deadlock(graph):
    e = next(iter(graph.edges.values()))
    w = ProgressWatch(["a0", "a1"], graph, separation=1.0, window=10.0)
    w.on_agvs({"a0": True, "a1": False}, 0.0)
    for t in range(0, 10):
        w.on_state("a0", e.name, 0.2, float(t))     # stands
        w.on_state("a1", e.name, 0.1 * t, float(t))  # no order: never judged
    assert w.check(9.0) == [] and not w.deadlock
    assert w.longest.agv == "a0" and w.longest.seconds == pytest.approx(9.0)
    stalls = w.check(10.5)
    assert [(s.agv, s.kind) for s in stalls] == [("a0", "standstill")]
    assert w.deadlock and not w.livelock
    assert w.judged(10.5) and not w.judged(9.0)


def test_moving_without_progress_is_a_livelock_and_an_event_resets_it(graph):
    e = next(iter(graph.edges.values()))
    w = ProgressWatch(["a0"], graph, separation=1.0, window=10.0)
    w.on_agvs({"a0": True}, 0.0)
    x = 0.0
    for t in range(0, 12):
        x = (x + 1.5) % float(e.length)       # keeps moving (back to the tail now and then)
        w.on_state("a0", e.name, x if t % 2 else 0.0, float(t))
        if t == 5:
            w.on_progress("a0", float(t))     # arrived at its pick: progress
    assert w.check(12.0) == [] and not w.livelock
    for t in range(12, 17):
        w.on_state("a0", e.name, 0.0 if t % 2 else min(2.0, float(e.length)), float(t))
    stalls = w.check(16.5)
    assert [(s.agv, s.kind) for s in stalls] == [("a0", "no_progress")] and w.livelock and not w.deadlock


def test_dwelling_or_idle_agvs_are_never_stalled_and_their_clocks_restart(graph):
    e = next(iter(graph.edges.values()))
    w = ProgressWatch(["a0"], graph, separation=1.0, window=5.0)
    w.on_agvs({"a0": False}, 0.0)
    w.on_state("a0", e.name, 0.0, 0.0)
    assert w.check(100.0) == []
    w.on_agvs({"a0": True}, 100.0)            # an order now: its clocks start here
    assert w.check(104.0) == [] and w.longest.seconds == pytest.approx(4.0)
    w.on_agvs({"a0": False}, 104.5)           # dwelling: reset again
    w.on_agvs({"a0": True}, 108.0)
    assert w.check(112.0) == [] and not w.deadlock and not w.livelock


def test_advancing_across_a_vertex_counts_the_distance_over_it(graph):
    a, b = _edge_pair(graph)
    w = ProgressWatch(["a0"], graph, separation=1.0, window=5.0)
    w.on_agvs({"a0": True}, 0.0)
    w.on_state("a0", a.name, float(a.length) - 0.3, 0.0)
    w.on_state("a0", b.name, 0.3, 4.0)        # 0.6 m over the shared vertex: not yet delta
    assert w.check(5.5) and w.deadlock
    w2 = ProgressWatch(["a0"], graph, separation=1.0, window=5.0)
    w2.on_agvs({"a0": True}, 0.0)
    w2.on_state("a0", a.name, float(a.length) - 0.6, 0.0)
    w2.on_state("a0", b.name, 0.6, 4.0)       # 1.2 m: it advanced at 4 s
    assert w2.check(4.9) == []
    assert [s.kind for s in w2.check(9.5)] == ["standstill"]   # 5.5 s since it advanced


def test_unknown_agvs_and_edges_change_nothing_and_bad_settings_are_refused(graph):
    w = ProgressWatch(["a0"], graph, separation=1.0, window=5.0)
    w.on_agvs({"zz": True}, 0.0)
    w.on_state("zz", next(iter(graph.edges)), 0.0, 0.0)
    w.on_state("a0", "no such edge", 0.0, 0.0)
    w.on_progress("zz", 1.0)
    assert w.check(100.0) == [] and not w.judged(3.0)
    for bad in ((0.0, 5.0), (1.0, 0.0), (1.0, float("nan"))):
        with pytest.raises(ValueError, match="positive"):
            ProgressWatch(["a0"], graph, *bad)


def test_a_clock_that_goes_back_restarts_the_clocks_instead_of_measuring_across_the_jump(graph):
    e = next(iter(graph.edges.values()))
    w = ProgressWatch(["a0"], graph, separation=1.0, window=10.0)
    w.on_agvs({"a0": True}, 1000.0)
    w.on_state("a0", e.name, 0.2, 1000.0)
    w.on_agvs({"a0": True}, 5.0)               # a simulated clock restarted at 5
    assert w.check(12.0) == [] and not w.deadlock
    assert [s.kind for s in w.check(15.5)] == ["standstill"]
