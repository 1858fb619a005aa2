"""The field method's fairness rule and per-set cycle capacity (docs/fleet_design.md 4.3).

Regression tests for the starvation the safety campaign found (instance 960: a 194-edge ring,
83 AGVs; one AGV waited 2828 s > W): the layout's girth bound c (13 there, set by one short
chord loop) capped the AGVs in flight on the whole ring, and once one leg was overdue the old
freeze served one leg at a time for the rest of the run.
"""

import math
from dataclasses import replace

import numpy as np
import pytest

from agv_graph_control.fleet import FleetLayout, FleetSettings, Simulator
from agv_graph_control.fleet.field_method import FieldMethod
from agv_graph_control.fleet.simulator import FleetState, default_window, docked_positions
from agv_graph_control.graph import graph_from_dict


def one_way_ring(k, side=4.0, spur=2.0, triangle=False):
    """A one-way ring of ``k`` vertices (edges ``side``) with a station spur at every vertex;
    with ``triangle`` also a two-way triangle of 2 m edges with two more stations, whose cycle
    weight 0 makes the layout's girth bound c = 0."""
    verts, edges = {}, {}
    rad = k * side / (2 * math.pi)
    for i in range(k):
        a = 2 * math.pi * i / k
        verts[f"r{i}"] = [rad * math.cos(a), rad * math.sin(a)]
        verts[f"s{i}"] = [(rad + spur) * math.cos(a), (rad + spur) * math.sin(a)]
        edges[f"ring{i}"] = [f"r{i}", f"r{(i + 1) % k}"]
        edges[f"p{i}"] = [f"r{i}", f"s{i}"]
    if triangle:
        verts.update({"x": [-rad - 2, 1.0], "y": [-rad - 2, -1.0], "sx": [-rad - 4, 1.0],
                      "sy": [-rad - 4, -1.0]})
        hub = f"r{k // 2}"
        edges.update({"tx": [hub, "x"], "xy": ["x", "y"], "yt": ["y", hub], "px": ["x", "sx"],
                      "py": ["y", "sy"]})
    return FleetLayout(graph_from_dict({"vertices": verts, "edges": edges,
                                        "one_way": [f"ring{i}" for i in range(k)]}))


def test_a_strongly_connected_set_holds_up_to_its_own_least_cycle_weight():
    lay = one_way_ring(10, triangle=True)
    assert lay.cycle_capacity(1.0) == 0  # the triangle: weight 0
    m = FieldMethod(orientation="none")
    st = FleetState(lay, FleetSettings(), *docked_positions(lay, np.arange(3)))
    m.reset(lay, st, FleetSettings())
    vi = {name: k for k, name in enumerate(lay.vertex_names)}
    ring = np.array([lay.arc_between(vi[f"r{i}"], vi[f"r{(i + 1) % 10}"]) for i in range(10)])
    # The ring: 10 edges of weight 4 - 2 (both ends are junctions) = 20, so 19 AGVs.
    assert m._set_capacity(ring) == 19
    # Two routes that close the ring form one strongly connected set; the girth bound c = 0
    # refused the second, the ring's own capacity admits it.
    m.arc_count[ring[:6]] += 1
    m.in_flight[0] = True
    m.route_a[0, :6] = ring[:6]
    m.route_len[0] = 6
    assert m._consistent(ring[5:])
    assert not m._consistent(np.concatenate([ring[5:], ring[:1] ^ 1]))  # head-on: refused


def test_an_overdue_leg_protects_its_next_grant_and_the_rest_of_the_fleet_goes_on():
    # AGVs docked at s0, s1, s4, s5 of an 8-vertex one-way ring. AGV 0 (overdue) wants s1,
    # held by AGV 1 (dwell over), whose own goal s5 is held by AGV 3: AGV 1 is evicted to a free
    # station and that grant is protected. AGV 2 wants s6, on a part of the ring the protected
    # route does not touch: the old freeze refused it (only the oldest leg and its eviction),
    # the fairness rule grants it. AGV 3 wants s1, the overdue leg's goal: never granted, and
    # no AGV is sent there.
    lay = one_way_ring(8)
    vi = {name: k for k, name in enumerate(lay.vertex_names)}
    st_index = [int(np.flatnonzero(lay.stations == vi[f"s{k}"])[0]) for k in (0, 1, 4, 5)]
    s = FleetSettings()
    st = FleetState(lay, s, *docked_positions(lay, np.array(st_index)))
    st.goal[:] = [vi["s1"], vi["s5"], vi["s6"], vi["s1"]]
    m = FieldMethod()
    m.reset(lay, st, s)
    st.t = 5.0
    m.leg_time[0] = st.t - 2.0 * m.fair_wait  # AGV 0's leg is overdue; the others are young
    m.leg_time[1:] = st.t - 1.0
    for _ in range(3):  # the AGVs stand still: only the reservations change
        m.command(st.t, st)
        st.t = round(st.t + s.time_step, 12)
    assert m.in_flight[2], "the rest of the fleet is frozen"
    assert m.in_flight[1] and m.override[1] not in (vi["s1"], -1)  # the protected eviction
    assert not m.in_flight[0] and not m.in_flight[3]  # s1 is still held by AGV 1 (on its spur)
    assert m._frozen and m.invariant_violations() == []
    assert np.all(m.override[m.override >= 0] != vi["s1"])


@pytest.mark.slow
def test_crafted_ring_with_a_zero_weight_triangle_is_live():
    # 40-vertex one-way ring, 42 stations, 41 AGVs (the layout's limit): with the girth bound
    # c = 0 of the triangle the whole ring admitted only acyclic reservations, and the freeze
    # serialized the fleet; one AGV waited 1722 s > W = 1641 s (deadlock and livelock counted).
    lay = one_way_ring(40, triangle=True)
    s = FleetSettings(seed=2)
    s = replace(s, duration=1.2 * default_window(lay, s))
    m = FieldMethod()
    sim = Simulator(lay, m, 41, "random:2", s)
    for _ in range(int(round(s.duration / s.time_step))):
        sim.step()
    res = sim.result()
    assert res.collisions == 0
    assert not res.deadlock and not res.livelock, (res.max_wait, res.window)
    assert res.max_wait < res.window
    assert m.invariant_violations() == []


def _off_the_way_scene(h_wants_a_station):
    """A 10-vertex one-way ring: AGV 0 at s0 wants s1, held by AGV 1 (dwell over), whose goal s5
    is held by AGV 5 (dwelling); s2, s3, s4 are held by dwelling AGVs, so the free stations s6
    and s7 lie off AGV 1's way (a lap), s8 is free too. AGV 6 at s9 wants s8 when
    ``h_wants_a_station`` (granted at once: an AGV in flight), else it dwells."""
    lay = one_way_ring(10)
    vi = {name: k for k, name in enumerate(lay.vertex_names)}
    at = [int(np.flatnonzero(lay.stations == vi[f"s{k}"])[0]) for k in (0, 1, 2, 3, 4, 5, 9)]
    s = FleetSettings()
    st = FleetState(lay, s, *docked_positions(lay, np.array(at)))
    st.goal[:] = [vi["s1"], vi["s5"], -1, -1, -1, -1, vi["s8"] if h_wants_a_station else -1]
    st.dwelling[2:6] = True
    st.dwelling[6] = not h_wants_a_station
    m = FieldMethod(orientation="none")
    m.reset(lay, st, s)
    st.t = 5.0
    m.leg_time[:] = st.t - 1.0
    m.leg_time[6] = st.t - 2.0  # AGV 6 is served first
    for _ in range(3):  # the AGVs stand still: only the reservations change
        m.command(st.t, st)
        st.t = round(st.t + s.time_step, 12)
    return m, vi


def test_on_one_way_lanes_an_eviction_goes_only_to_a_station_on_the_way_while_agvs_move():
    # The eviction to s6 would send AGV 1 a lap round the ring (s1 -> s6 -> s5) and take a free
    # station; the old rule did so, the requester then went to s1. With an AGV in flight it
    # waits for its own goal instead.
    m, vi = _off_the_way_scene(h_wants_a_station=True)
    assert m.in_flight[6] and m.stats["evictions"] == 0
    assert m.override[1] == -1 and not m.in_flight[1] and not m.in_flight[0]
    assert m.invariant_violations() == [] and m.layout.one_way_lanes


def test_with_no_agv_in_flight_the_eviction_off_the_way_is_made():
    # Nothing moves, so nothing would free a station: AGV 1 is sent to a free station off its
    # way (s6, the least d(s1, f) + d(f, s5)), and AGV 0 follows to s1 once AGV 1 is off the spur.
    m, vi = _off_the_way_scene(h_wants_a_station=False)
    assert m.stats["evictions"] == 1 and m.override[1] == vi["s6"] and m.in_flight[1]
    assert m.invariant_violations() == []
