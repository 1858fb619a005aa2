"""The blocking-zones peer's deadlock avoidance and fairness (fleet/zones.py, docs/fleet_peers.md).

Zones had the field method's old rules after that method was fixed (docs/fleet_design.md 4.3):
the layout's girth bound capped the AGVs in flight on every strongly connected set of reserved
lanes, an overdue request froze every other grant, and a requester whose goal was held by a
docked AGV went to a free station itself (away from its goal). Now zones has its own per-set
cycle capacity (its hold bound h against the set's shortest directed cycle), the fairness rule
and the evictions of the field method; these tests fail on the old code.
"""

import math

import numpy as np
import pytest

import agv_graph_control.fleet.benchmark  # noqa: F401  (registers zones_oneway)
from agv_graph_control.fleet import FleetLayout, FleetSettings, Simulator, make_method
from agv_graph_control.fleet.layout import least_directed_cycle
from agv_graph_control.fleet.simulator import FleetState, docked_positions
from agv_graph_control.fleet.field_method import FAIRNESS
from agv_graph_control.fleet.zones import ZonesMethod, hold_bound
from test_fleet_fairness import one_way_ring


def _index(lay):
    return {name: k for k, name in enumerate(lay.vertex_names)}


def _start(lay, m, names, goals):
    vi = _index(lay)
    idx = [int(np.flatnonzero(lay.stations == vi[v])[0]) for v in names]
    s = FleetSettings()
    st = FleetState(lay, s, *docked_positions(lay, np.array(idx)))
    st.goal[:] = [vi[g] for g in goals]
    m.reset(lay, st, s)
    return st, vi


def test_least_directed_cycle():
    # A 4-cycle 0->1->2->3->0 (weight 4) with a chord 1->3 (weight 0.5): least cycle 0->1->3->0.
    src, dst = np.array([0, 1, 2, 3, 1]), np.array([1, 2, 3, 0, 3])
    assert least_directed_cycle(src, dst, np.ones(5) * [1, 1, 1, 1, 0.5], 4) == pytest.approx(2.5)
    assert least_directed_cycle(src[:4], dst[:4], np.ones(4), 4) == pytest.approx(4.0)
    assert math.isinf(least_directed_cycle([], [], [], 3))


def test_hold_bound_counts_the_waited_block_and_chains_of_junction_blocks():
    # The triangle's 2 m edges (two cells, junctions at both ends) chain three junction blocks.
    lay = one_way_ring(20, triangle=True)
    m = ZonesMethod()
    _start(lay, m, ["s0", "s1"], ["s1", "s0"])
    c = m.dg.max_cell
    assert m.hold_max == pytest.approx(hold_bound(lay, m.dg, m.half, m.reach))
    assert m.hold_max == pytest.approx(m.half + m.reach + 2 * c + 2 * (2 * c * 3))
    plain = FleetLayout("loop_spurs")
    mp = ZonesMethod()
    mp.reset(plain, FleetState(plain, FleetSettings(), *docked_positions(plain, np.arange(2))), FleetSettings())
    assert mp.hold_max == pytest.approx(mp.half + mp.reach + 6 * mp.dg.max_cell)


def test_a_strongly_connected_set_holds_up_to_its_own_shortest_cycle():
    # 20-vertex one-way ring (80 m) with a two-way triangle (6 m): the layout's girth bound
    # ceil(6 / h) - 1 = 0 refused every route closing the ring; the ring's own cycle admits
    # ceil(80 / h) - 1 AGVs in flight on it.
    lay = one_way_ring(20, triangle=True)
    m = ZonesMethod()
    st, vi = _start(lay, m, ["s0", "s1", "s2", "s3", "s4"], ["s12", "s2", "s3", "s4", "s5"])
    assert m.cycle_cap == 0
    ring = np.array([lay.arc_between(vi[f"r{i}"], vi[f"r{(i + 1) % 20}"]) for i in range(20)])
    cap = int(math.ceil(80.0 / m.hold_max)) - 1
    start, goal = vi["s0"], vi["s12"]
    trip = m._build_trip(start, goal, lay.route(start, goal))
    m.trip[0] = trip
    m.docked_at[0] = -1
    for a, _ in trip.arcs:
        m.arc_count[a] += 1
    back = lay.route(vi["s11"], vi["s2"])  # r11 .. r19, r0 .. r2: closes the ring
    arcs = [lay.arc_between(a, b) for a, b in zip(back[:-1], back[1:])]
    arcs = [a for a in arcs if not lay.is_spur[a // 2]]
    assert m._capacity_ok(1, arcs)
    assert cap >= 2 and m._set_capacity(ring) == cap
    assert m.invariant_violations() == []
    # Up to the set's capacity, and not one more.
    for k in range(1, cap):
        extra = m._build_trip(vi["s11"], vi["s2"], back)
        m.trip[k] = extra
        for a, _ in extra.arcs:
            m.arc_count[a] += 1
    assert not m._capacity_ok(cap, arcs)


def test_an_overdue_leg_protects_its_next_grant_and_the_rest_of_the_fleet_goes_on():
    # AGVs docked at s0, s1, s4, s5 of an 8-vertex one-way ring. AGV 0 (overdue) wants s1,
    # held by AGV 1 (dwell over), whose own goal s5 is held by AGV 3: AGV 1 is evicted to a free
    # station, and that grant is protected. AGV 2 wants s6, on a part of the ring the protected
    # route does not touch: the old freeze refused it, the fairness rule grants it. AGV 3 wants
    # s1, the overdue leg's goal: not granted, and nobody is sent there.
    lay = one_way_ring(8)
    m = ZonesMethod()
    st, vi = _start(lay, m, ["s0", "s1", "s4", "s5"], ["s1", "s5", "s6", "s1"])
    st.t = 5.0
    m.leg_goal[:] = st.goal
    m.leg_time[0] = st.t - 2.0 * m.fair_wait
    m.leg_time[1:] = st.t - 1.0
    m.command(st.t, st)
    assert m.trip[1] is not None and m.trip[1].goal not in (vi["s1"], vi["s5"])  # evicted
    assert m.trip[2] is not None and m.trip[2].goal == vi["s6"]  # not frozen
    assert m.trip[0] is None and m.trip[3] is None  # s1: AGV 1 is still on its spur
    assert m.overdue and m.invariant_violations() == []
    assert all(tr is None or tr.goal != vi["s1"] for tr in m.trip)


@pytest.mark.parametrize("name, orientation", [("zones", "none"), ("zones_oneway", "circulate")])
def test_the_zones_peers_have_the_field_methods_fairness_time(name, orientation):
    # One default (field_method.FAIRNESS): the comparison of field and zones isolates the
    # junction only while both serve an overdue leg after the same time T_f, FAIRNESS longest
    # orders of the lanes they drive on.
    lay = FleetLayout("loop_spurs")
    s = FleetSettings()
    fair = {}
    field = make_method("field", orientation=orientation)
    for key, m in (("field", field), (name, make_method(name))):
        m.reset(lay, FleetState(lay, s, *docked_positions(lay, np.arange(4))), s)
        fair[key] = m.fair_wait
    assert fair[name] == pytest.approx(fair["field"])
    if orientation == "none":
        longest = float(np.max(lay.station_distances()[np.isfinite(lay.station_distances())]))
        assert fair[name] == pytest.approx(FAIRNESS * (2.0 * longest / s.max_speed + 2.0 * s.dwell))
    # A user's T_f reaches both alike, and a bad one is refused by both alike.
    assert make_method(name, fairness=3.0).fairness == make_method("field", fairness=3.0).fairness
    for method in ("field", name):
        with pytest.raises(ValueError, match=r"fairness=0: .*positive number \(default "):
            make_method(method, fairness=0)


def test_a_requester_waits_and_the_docked_agv_on_its_goal_is_evicted():
    # AGV 0 wants s1, held by AGV 1, which wants s0 (held by AGV 0): a swap. The old rule sent
    # the requester away to a free station; now the holder is evicted by way of its goal.
    lay = one_way_ring(6)
    m = ZonesMethod()
    st, vi = _start(lay, m, ["s0", "s1"], ["s1", "s0"])
    for k in range(3):
        st.t = 0.1 * k
        m.command(st.t, st)
    moved = [i for i in (0, 1) if m.trip[i] is not None]
    assert len(moved) == 1 and m.trip[moved[0]].goal not in (vi["s0"], vi["s1"])
    assert m.evictions == 1


def test_zones_at_the_loops_limit_serves_the_fleet():
    # loop_spurs at its limit (15 AGVs, 16 stations), 300 s: the old freeze and detours
    # completed no order at all in 200 s (seed 0; 0.004 orders/s over 400 s in docs/fleet.md).
    lay = FleetLayout("loop_spurs")
    sim = Simulator(lay, make_method("zones_oneway"), 15, "random:0", FleetSettings(duration=300.0, seed=0))
    m = sim.method
    for k in range(3000):
        sim.step()
        if k % 100 == 0:
            assert m.invariant_violations() == []
    r = sim.result()
    assert r.collisions == 0 and not r.deadlock and not r.livelock
    assert r.orders_completed >= 5


@pytest.mark.parametrize("in_flight", [True, False])
def test_on_one_way_lanes_zones_evicts_only_on_the_way_while_agvs_move(in_flight):
    # The scene of test_fleet_fairness: AGV 0 at s0 wants s1, held by AGV 1, whose goal s5 is held
    # by a dwelling AGV; s2-s4 are held, so the free stations s6-s8 are off AGV 1's way (a lap).
    # With AGV 6 in flight (s9 -> s8) AGV 1 waits (the old rule evicted it); with none, it goes.
    lay = one_way_ring(10)
    m = ZonesMethod()
    st, vi = _start(lay, m, ["s0", "s1", "s2", "s3", "s4", "s5", "s9"],
                    ["s1", "s5", "s2", "s3", "s4", "s5", "s8" if in_flight else "s9"])
    st.dwelling[2:6] = True
    st.dwelling[6] = not in_flight
    st.t = 5.0
    m.leg_goal[:] = st.goal
    m.leg_time[:] = st.t - 1.0
    m.leg_time[6] = st.t - 2.0
    for k in range(3):
        m.command(st.t, st)
        st.t = round(st.t + 0.1, 12)
    assert (m.trip[6] is not None) == in_flight
    assert m.evictions == (0 if in_flight else 1)
    assert (m.trip[1] is None) == in_flight
    assert m.invariant_violations() == []
