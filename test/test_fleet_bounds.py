"""Upper bounds on fleet throughput and the lower bound on an order's time, on cases done by hand."""

import math

import numpy as np
import pytest

from agv_graph_control.fleet.bounds import (dead_end_branch, order_time_lower_bound, rest_to_rest_time,
                                            throughput_bound, uniform_pairs)
from agv_graph_control.graph import GuidePathGraph, load_graph, ygraph


def test_rest_to_rest_time_with_and_without_acceleration_limit():
    assert rest_to_rest_time(10.0, 1.0) == pytest.approx(10.0)
    assert rest_to_rest_time(10.0, 1.0, 0.5) == pytest.approx(12.0)  # d/v + v/a
    assert rest_to_rest_time(1.0, 1.0, 0.5) == pytest.approx(2 * math.sqrt(2))  # never reaches v
    np.testing.assert_allclose(rest_to_rest_time(np.array([0.0, 2.0]), 1.0, 0.5), [0.0, 4.0])


def test_order_time_lower_bound_on_the_y_graph():
    g = ygraph()
    # From e1:0.5 to v2 (1.5), dwell, v2 to v3 (2), dwell: 1.5 + 0.5 + 2 + 0.5.
    assert order_time_lower_bound(g, ("e1", 0.5), "v2", "v3", 1.0, 0.5) == pytest.approx(4.5)
    assert order_time_lower_bound(g, ("e2", 1.0), "v2", "v3", 2.0, 0.0) == pytest.approx(1.0)


def test_one_way_edge_lengthens_the_order_bound():
    g = GuidePathGraph({"a": (0, 0), "b": (3, 0), "c": (3, 4)},
                       [("ab", "a", "b"), ("bc", "b", "c"), ("ca", "c", "a")])
    assert order_time_lower_bound(g, ("ab", 0.0), "b", "a", 1.0, 0.0) == pytest.approx(6.0)
    g.one_way = frozenset({"ab"})
    # b -> a now goes round by c: 4 + 5; the AGV at a reaches b along ab (3).
    assert order_time_lower_bound(g, ("ab", 0.0), "b", "a", 1.0, 0.0) == pytest.approx(12.0)


def test_single_edge_one_agv_is_bounded_by_its_own_cycle():
    g = GuidePathGraph({"A": (0, 0), "B": (10, 0)}, [("ab", "A", "B")])
    b = throughput_bound(g, ["A", "B"], 1, speed=1.0, separation=1.0, dwell=1.0)
    # Each order: 10 of travel and 2 of dwell.
    assert b.no_interaction == pytest.approx(1 / 12)
    assert b.flow == pytest.approx(1 / 12, rel=1e-6)
    assert b.upper_bound == pytest.approx(1 / 12)
    assert b.mean_order_time == pytest.approx(12.0)


def test_single_edge_many_agvs_is_bounded_by_the_stations():
    g = GuidePathGraph({"A": (0, 0), "B": (10, 0)}, [("ab", "A", "B")])
    b = throughput_bound(g, ["A", "B"], 100, speed=1.0, separation=1.0, dwell=1.0)
    # Each station is visited once per order, for tau + delta / v = 2.
    assert b.stations == pytest.approx(0.5)
    assert b.flow == pytest.approx(0.5, rel=1e-6)
    assert b.upper_bound == pytest.approx(0.5) and b.binding in ("stations", "flow")


def test_y_graph_dead_end_branches_bind_at_high_fleet_size():
    g = ygraph()
    assert dead_end_branch(g, "v1") == (1.0, g.edge_index("e1"))
    assert dead_end_branch(g, "v0") is None
    b = throughput_bound(g, ["v1", "v2", "v3"], 50, speed=1.0, separation=0.1, dwell=0.5)
    # Each station: 2/3 lambda dwells; at best one entry per two dwells (a drop followed by a
    # pick at the same dock), each entry holding the 1-long branch for 2 * 1 + 0.1:
    # lambda (1/3 * 2.1 + 2/3 * 0.5) <= 1.
    assert b.flow == pytest.approx(3 / 3.1, rel=1e-6)
    assert b.binding == "flow"
    assert b.stations == pytest.approx(1 / ((2 / 3) * 0.6))
    assert b.no_interaction == pytest.approx(50 / 3)


def test_lane_capacity_binds_on_a_long_bridge():
    # Two stars joined by a 1-long bridge; all orders cross it one way or the other. Docks on
    # 0.5-long spurs (their branches allow 4 / (2 * 0.5 + 0.5) = 2.67 orders per unit time).
    verts = {"l": (0, 0), "r": (1, 0), "l1": (-0.3, 0.4), "l2": (-0.3, -0.4), "r1": (1.3, 0.4),
             "r2": (1.3, -0.4)}
    edges = [("bridge", "l", "r"), ("a", "l", "l1"), ("b", "l", "l2"), ("c", "r", "r1"), ("d", "r", "r2")]
    g = GuidePathGraph(verts, edges)
    pairs = np.zeros((4, 4))
    pairs[0, 2] = pairs[1, 3] = pairs[2, 0] = pairs[3, 1] = 0.25  # always across
    b = throughput_bound(g, ["l1", "l2", "r1", "r2"], 1000, speed=1.0, separation=0.5, dwell=0.0,
                         pairs=pairs)
    # Each order crosses the bridge once (empty trips need not): lambda * 0.5 <= 1.
    assert b.flow == pytest.approx(2.0, rel=1e-6)
    assert b.binding == "flow"


@pytest.mark.slow
def test_bounds_are_monotone_in_fleet_size_and_flow_never_above_the_others():
    g = load_graph("warehouse")
    st = [v for v in g.vertices if g.degree(v) == 1]
    last = 0.0
    for n in (1, 4, 16, 64, 512):
        b = throughput_bound(g, st, n, 1.0, 1.0, 2.0, acceleration=0.5)
        assert b.flow <= min(b.no_interaction, b.stations) * (1 + 1e-6)
        assert b.upper_bound >= last - 1e-9
        last = b.upper_bound
    # At 512 AGVs the network binds: below what the loading docks' 3 m branches allow (2/54
    # lambda dwells of 2 and at least 1/54 lambda entries of 2 * 3 + 1 at each: 54 / 11).
    assert b.binding == "flow" and b.upper_bound < 54 / 11 < b.stations


def test_refuses_bad_input():
    g = ygraph()
    with pytest.raises(ValueError, match="two stations"):
        uniform_pairs(1)
    with pytest.raises(ValueError, match="probability matrix"):
        throughput_bound(g, ["v1", "v2"], 2, 1.0, 0.1, 0.5, pairs=np.ones((2, 2)))
    with pytest.raises(ValueError, match="speed > 0"):
        throughput_bound(g, ["v1", "v2"], 0, 1.0, 0.1, 0.5)


def test_empty_trips_from_the_last_drop_tighten_the_bound_exactly_as_computed_by_hand():
    g = GuidePathGraph({"A": (0, 0), "B": (10, 0)}, [("ab", "A", "B")])
    free = throughput_bound(g, ["A", "B"], 1, speed=1.0, separation=1.0, dwell=1.0)
    b = throughput_bound(g, ["A", "B"], 1, speed=1.0, separation=1.0, dwell=1.0,
                         empty_trips="from_drop")
    # After a drop at A the next pick is A or B with probability 1/2: an empty trip of 10 half
    # of the time, so an order keeps the AGV busy for 12 + 5.
    assert b.mean_cycle_time == pytest.approx(17.0) and free.mean_cycle_time == pytest.approx(12.0)
    assert b.no_interaction == pytest.approx(1 / 17)
    assert b.flow == pytest.approx(1 / 17, rel=1e-6)
    assert b.upper_bound < free.upper_bound
    with pytest.raises(ValueError, match="empty_trips"):
        throughput_bound(g, ["A", "B"], 1, 1.0, 1.0, 1.0, empty_trips="nearest")


def test_empty_trips_from_the_last_drop_bound_a_simulated_run():
    from agv_graph_control.fleet.layout import FleetLayout
    from agv_graph_control.fleet.simulator import simulate

    lay = FleetLayout("demo")
    b = throughput_bound(lay.graph, lay.station_names, 1, 1.0, 1.0, 2.0, 0.5, empty_trips="from_drop")
    r = simulate(lay, "field", 1, orders="random:3", duration=400.0)
    # One AGV alone: it realizes its own cycle, at most the bound (a few orders of slack).
    assert 0 < r.throughput <= b.upper_bound * 1.25
    assert b.upper_bound < throughput_bound(lay.graph, lay.station_names, 1, 1.0, 1.0, 2.0,
                                            0.5).upper_bound


def test_a_short_window_may_read_above_the_rate_bound_by_its_boundary_term_only():
    # In a window of length W each AGV may complete one order begun before it, so a run's
    # throughput can exceed the long-run rate bound by up to N / W (2 AGVs, W = 200 s: 0.01
    # orders/s) without a bug; above that the row is flagged.
    from agv_graph_control.fleet.benchmark import summarize_runs

    def runs(thr):
        return [{"layout": "x", "method": "field", "agvs": 2, "throughput": t, "duration": 400.0,
                 "warmup": 200.0, "orders_completed": 5, "mean_order_time": 80.0,
                 "max_order_time": 90.0, "min_separation": 1.0, "max_wait": 1.0,
                 "protective_stops": 0, "collisions": 0, "deadlock": False, "livelock": False,
                 "warmup_reached": True, "wall_time": 1.0} for t in thr]

    near = summarize_runs(runs([0.025, 0.030]), 0.0229)
    assert near["window_allowance"] == pytest.approx(0.01)
    assert near["throughput"] > 0.0229 and not near["over_bound"]
    assert summarize_runs(runs([0.035, 0.036]), 0.0229)["over_bound"]
    assert not summarize_runs(runs([0.02, 0.021]), 0.0229)["over_bound"]


def test_a_failed_flow_lp_leaves_the_other_bounds():
    # Lengths near 1e300 m: HiGHS refuses the model; the run still gets a (weaker) valid bound.
    g = GuidePathGraph({"h": (0, 0), "a": (1e300, 1e300), "b": (-1e300, 1e300)},
                       [("e1", "h", "a"), ("e2", "h", "b")])
    b = throughput_bound(g, ["a", "b"], 1, speed=1.0, separation=1.0, dwell=1.0)
    assert b.flow == math.inf and b.flow_failure
    assert b.upper_bound == min(b.no_interaction, b.stations) and b.binding != "flow"
    ok = throughput_bound(GuidePathGraph({"A": (0, 0), "B": (10, 0)}, [("ab", "A", "B")]),
                          ["A", "B"], 1, speed=1.0, separation=1.0, dwell=1.0)
    assert ok.flow_failure is None


_DEAD_END = """name: dead_end_corridor
vertices:
  a: [0, 0]
  b: [8, 0]
  c: [8, 8]
  d: [0, 8]
  m: [8, 4]
  e1: [12, 4]
  e2: [16, 4]
  e3: [20, 4]
  e4: [24, 4]
  t1: [12, 7]
  t2: [16, 7]
  t3: [20, 7]
  t4: [27, 4]
  u1: [12, 1]
  u2: [16, 1]
  x: [-3, 0]
  y: [-3, 8]
edges:
  ab: [a, b]
  bm: [b, m]
  mc: [m, c]
  cd: [c, d]
  da: [d, a]
  me1: [m, e1]
  e12: [e1, e2]
  e23: [e2, e3]
  e34: [e3, e4]
  st1: [e1, t1]
  st2: [e2, t2]
  st3: [e3, t3]
  st4: [e4, t4]
  su1: [e1, u1]
  su2: [e2, u2]
  sx: [a, x]
  sy: [d, y]
"""


def test_agvs_that_repeat_their_own_sequences_are_bounded_by_their_own_cycles(tmp_path):
    """`agvs: [[x, t4], [t1, u1]]` measured 0.0621 orders/s against a bound of 0.0435 (helper,
    session 22): the bound weighted the two orders equally, but the AGV of the short order
    completes it three times as often. Each AGV's own cycle bounds it now."""
    import json
    import subprocess
    import sys

    from agv_graph_control.fleet.bounds import cycle_bound
    from agv_graph_control.fleet.layout import FleetLayout

    graph = tmp_path / "dead_end.yaml"
    graph.write_text(_DEAD_END)
    orders = tmp_path / "seq.yaml"
    orders.write_text("agvs:\n  - [x, t4]\n  - [t1, u1]\n")
    lay = FleetLayout(str(graph))
    D = lay.station_distances()
    i = {n: k for k, n in enumerate(lay.station_names)}
    by_hand = sum(1.0 / (2 * rest_to_rest_time(D[i[p], i[q]], 1.0, 0.5) + 2 * 2.0)
                  for p, q in (("x", "t4"), ("t1", "u1")))
    assert cycle_bound(D, [[i["x"], i["t4"]], [i["t1"], i["u1"]]], 1.0, 2.0, 0.5) == pytest.approx(by_hand)
    # Two orders in one sequence: both legs and both empty legs of the cycle, four dwells.
    two = 2.0 / (sum(rest_to_rest_time(D[i[p], i[q]], 1.0, None) for p, q in
                     (("x", "t4"), ("t4", "t1"), ("t1", "u1"), ("u1", "x"))) + 4 * 2.0)
    assert cycle_bound(D, [[i["x"], i["t4"], i["t1"], i["u1"]]], 1.0, 2.0) == pytest.approx(two)
    for method in ("field", "pibt"):
        res = subprocess.run([sys.executable, "-m", "agv_graph_control.cli.main", "simulate", "fleet",
                              "--graph", str(graph), "--agvs", "2", "--orders", str(orders),
                              "--duration", "600", "--method", method, "--json"],
                             capture_output=True, text=True, timeout=300)
        out = json.loads(res.stdout)
        assert out["upper_bound_throughput"] == pytest.approx(by_hand)
        # Each AGV may complete one order it began before the measured span (duration - warm-up).
        assert 0 < out["throughput"] <= out["upper_bound_throughput"] + 2 / (out["duration"] - out["warmup"]), out
