"""The field method: barrier, Y-graph passage order, reservations, safety and liveness (docs/fleet_design.md 4)."""

import math

import numpy as np
import pytest

from agv_graph_control.fleet import FleetLayout, FleetSettings, Perturbation, Simulator
from agv_graph_control.fleet import junction as junction_module
from agv_graph_control.fleet.field_method import FieldMethod
from agv_graph_control.fleet.junction import (JunctionRegions, decision_table,
                                              passage_potentials, x_passes_first)
from agv_graph_control.fleet.lanes import barrier_speed, braking_distance, largest_speed_within
from agv_graph_control.fleet.orders import orders_from_dict
from agv_graph_control.ygraph import navigation

from test_fleet_layout import ring_with_spurs


def test_braking_distance_recursion_and_inverse():
    a, dt = 0.5, 0.1
    v = np.linspace(0.0, 2.0, 401)
    b = braking_distance(v, a, dt)
    assert np.allclose(braking_distance(v + a * dt, a, dt), v * dt + b)
    beta = np.linspace(0.0, 3.0, 301)
    w = largest_speed_within(beta, a, dt)
    assert np.all(braking_distance(w, a, dt) <= beta + 1e-12)
    assert np.all(braking_distance(w + 1e-6, a, dt) > beta)


def test_barrier_lemma_1_keeps_the_stopping_distance_inside_the_budget():
    rng = np.random.default_rng(1)
    a, dt, vmax = 0.5, 0.1, 1.0
    for _ in range(2000):
        v = rng.uniform(0, vmax)
        budget = braking_distance(v, a, dt) + rng.uniform(0, 2.0) * rng.integers(0, 2)
        v2 = float(barrier_speed(v, budget, vmax, a, dt))
        assert v - a * dt - 1e-9 <= v2 <= min(v + a * dt, vmax) + 1e-12
        assert v2 * dt + braking_distance(v2, a, dt) <= budget + 1e-9


def test_without_acceleration_limit_the_barrier_stops_within_one_step():
    assert barrier_speed(1.0, 0.05, 1.0, None, 0.1) == pytest.approx(0.5)
    assert barrier_speed(1.0, -0.3, 1.0, None, 0.1) == 0.0


def test_the_junction_order_comes_from_the_packages_navigation_function():
    assert junction_module.NavigationField is navigation.NavigationField
    a = np.array([0.2, 0.7, 0.45])
    b = np.array([0.6, 0.3, 0.5])
    px, py = passage_potentials(a, b)
    direct = navigation.NavigationField((3, 0.7), (3, 0.35))
    one = np.ones(3, dtype=int)
    assert np.allclose(px, direct.lyapunov(one, a, 2 * one, b) + direct.lyapunov(2 * one, a, one, b))
    assert np.array_equal(x_passes_first(a, b, 1.0), px <= py)


def test_the_closer_agv_passes_first_and_the_rule_is_symmetric():
    tab = decision_table()
    assert np.allclose(tab, -tab.T, atol=1e-12)
    d = np.linspace(0.05, 0.98, 20)
    for x in d:
        for y in d:
            if abs(x - y) > 0.05:
                assert bool(x_passes_first(x, y, 1.0)) == (x < y)
    # On the boundary of the star (Phi = 1 for both orders) the tie goes to x, admitted first.
    assert x_passes_first(1.0, 0.1, 1.0)


def test_regions_admit_two_and_order_the_pair():
    reg = JunctionRegions(n_vertices=3, agvs=4, radius=1.0)
    edge = np.array([10, 11, 12, 10])
    coord = {0: -0.9, 1: -0.3, 2: -0.5, 3: -0.95}
    agents = np.array([0, 1, 2])
    reg.request(agents, np.array([0, 0, 0]), t=0.0)
    got = reg.admit(agents, np.array([0, 0, 0]), lambda i, v: coord[i], edge)
    assert got == [0, 1]  # two slots, oldest requests (ties by index)
    assert reg.first[0] == 1 and reg.second[0] == 0  # AGV 1 is closer: it goes first
    assert reg.overtaken[0] and reg.y_decisions == 1
    reg.passed(1, 0)
    reg.release(1, 0)
    assert reg.first[0] == 0 and reg.second[0] == -1 and reg.occupancy(0) == 1


def run_checked(layout, agvs, orders="random:0", duration=120.0, seed=0, perturbations=(),
                **kw):
    """Run the field method, checking the reservation invariants of 4.3 at every step."""
    s = FleetSettings(duration=duration, seed=seed, **kw)
    m = FieldMethod()
    sim = Simulator(layout, m, agvs, orders, s, perturbations)
    for _ in range(int(round(duration / s.time_step))):
        sim.step()
        reserved = np.flatnonzero((m.arc_count > 0) & ~m.spur_arc)
        assert not np.any(m.arc_count[reserved ^ 1] > 0), "opposite arcs reserved"
        assert np.all(m.arc_count >= 0)
        assert np.all(m.regions.occupancy(np.arange(layout.n_vertices)) <= 2)
        held = m.holder[layout.stations]
        assert np.all(np.bincount(held[held >= 0], minlength=agvs) <= 2)
        docked = np.flatnonzero(~m.in_flight)
        assert np.all(m.holder[m.docked_at[docked]] == docked)
    return sim.result(), m


@pytest.mark.slow
@pytest.mark.parametrize("name,agvs", [("demo", 2), ("loop_spurs", 6), ("warehouse", 10)])
def test_shipped_layouts_safe_and_live(name, agvs):
    res, m = run_checked(FleetLayout(name), agvs, "random:3", duration=150.0)
    assert res.collisions == 0
    assert res.min_separation is None or res.min_separation >= 1.0 - 1e-9
    assert not res.deadlock and not res.livelock
    assert res.orders_completed >= 1
    assert m.stats["grants"] >= agvs


@pytest.mark.slow
def test_one_way_ring_with_full_fleet():
    lay = FleetLayout(ring_with_spurs(one_way=["ab", "bc", "cd", "da"]))
    res, m = run_checked(lay, 3, "random:1", duration=150.0)
    assert res.collisions == 0 and not res.deadlock
    assert res.orders_completed >= 5


def _first_arrival(staging: bool, goals, creep: bool = False, track=None, hold: bool = False):
    """loop_spurs, seed 0 (AGV 0 docked at dock_s2, AGV 1 at dock_n3), AGV 0 granted first:
    the time AGV 1 leaves its dock and the time it reaches its first goal, and the run.
    ``track(sim)`` is called after every step."""
    lay = FleetLayout("loop_spurs")
    spec = orders_from_dict({"agvs": [[goals[0], "dock_s7"], [goals[1], "dock_n7"]]}, lay, 2)
    sim = Simulator(lay, FieldMethod(staging=staging, creep=creep, hold=hold), 2, spec,
                    FleetSettings(duration=150.0, seed=0))
    start = lay.stations[lay.station_names.index("dock_n3")]
    goal = lay.stations[lay.station_names.index(goals[1])]
    left = arrived = None
    while arrived is None and sim.state.t < 150.0:
        sim.step()
        if track is not None:
            track(sim)
        here = sim.state.at_vertex()
        if left is None and here[1] != start:
            left = sim.state.t
        if sim.state.dwelling[1] and here[1] == goal:
            arrived = sim.state.t
    return left, arrived, sim


@pytest.mark.parametrize("goals, why", [
    (("dock_s0", "dock_s0"), "goal held"),    # AGV 0 is on its way to AGV 1's goal
    (("dock_n0", "dock_s1"), "head-on"),      # AGV 0 reserved the west side the other way
])
def test_creep_waits_at_the_spur_stop_line_and_arrives_earlier(goals, why):
    # 4.6: AGV 1's route cannot be granted at t = 0; without staging it waits docked. With creep
    # it drives up its own spur at once to the stop line delta before the spur's base, waits
    # there (off the station vertex, never nearer than delta to the base, no reservation), and
    # arrives earlier than from the station vertex (62.8 s against 64.8 s, goal held; 77.9 s
    # against 79.9 s, head-on: 2 m of the 3 m spur less from rest).
    lay = FleetLayout("loop_spurs")
    dock = lay.stations[lay.station_names.index("dock_n3")]
    spur = int(lay.station_edge[lay.station_of_vertex[dock]])
    ln = float(lay.length[spur])
    waited = []

    def track(sim):
        m, st = sim.method, sim.state
        if not m.in_flight[1] and st.goal[1] >= 0 and not st.dwelling[1]:
            assert st.edge[1] == spur
            out = st.dist[1] if lay.tail[spur] == dock else ln - st.dist[1]
            waited.append(out)
            assert out <= ln - sim.settings.separation + 1e-9   # delta from the spur's base
            # Staging's lower bound on the wait for a station held by a docked AGV (4.5) is the
            # rest of its spur from where it stands, not the whole spur.
            assert m._held_wait(st, 1, dock) == pytest.approx((ln - out) / sim.settings.max_speed)
        assert m.invariant_violations() == []

    left, arrived, sim = _first_arrival(False, goals, creep=True, track=track)
    left0, arrived0, sim0 = _first_arrival(False, goals, creep=False)
    assert sim.method.stats["creeps"] >= 1 and sim0.method.stats["creeps"] == 0
    assert left < 1.0 < left0, why
    assert max(waited) == pytest.approx(ln - sim.settings.separation, abs=1e-6), why
    assert arrived is not None and arrived0 is not None
    assert arrived < arrived0 - 0.5, why
    for s in (sim, sim0):
        r = s.result()
        assert r.collisions == 0 and not r.deadlock


@pytest.mark.parametrize("goals, why", [
    (("dock_s0", "dock_s0"), "goal held"),    # AGV 0 is on its way to AGV 1's goal
    (("dock_n0", "dock_s1"), "head-on"),      # AGV 0 reserved the west side the other way
])
def test_staging_waits_nearer_the_goal_and_arrives_earlier(goals, why):
    # 4.5: AGV 1's route cannot be granted at t = 0 (its goal is held, or it meets AGV 0's
    # reservation head-on); with staging it drives to a free station nearer its goal at once
    # and waits there, without it waits docked. Arrival times here: 51.3 s against 64.8 s
    # (goal held), 70.9 s against 79.9 s (head-on).
    left, arrived, sim = _first_arrival(True, goals)
    left0, arrived0, sim0 = _first_arrival(False, goals)
    assert sim.method.stats["stagings"] >= 1 and sim0.method.stats["stagings"] == 0
    assert left < 1.0 < left0, why
    assert arrived is not None and arrived0 is not None
    assert arrived < arrived0 - 5.0, why
    for s in (sim, sim0):
        r = s.result()
        assert r.collisions == 0 and not r.deadlock
        assert s.method.invariant_violations() == []


def test_holding_short_of_an_opposed_lane_arrives_earlier():
    # 4.7: AGV 1's shortest route meets AGV 0's reservation head-on at t = 0. Holding, it is
    # granted the lanes up to the junction before the opposed lane at once and claims the rest;
    # it stands at that junction's stop line (never nearer than delta, never admitted to it),
    # nobody else routes over its lanes, and the claim becomes a reservation only when no
    # reservation opposes it. It arrives at 64.4 s, against 68.9 s staging with creep (the
    # defaults without holding) and 79.9 s docked.
    lay = FleetLayout("loop_spurs")
    delta = FleetSettings().separation
    held, ends = [], []

    def track(sim):
        m, st = sim.method, sim.state
        assert m.invariant_violations() == []
        if m.hold_at[1] >= 0:
            k, h = int(m.k[1]), int(m.hold_at[1])
            v = int(m.route_v[1, h])
            assert m.in_flight[1] and k < h and m.regions.ahead[1] != v
            left = m.route_cum[1, h] - m._along(st, 1)
            assert left >= delta - 1e-9
            held.append(left)
            lanes = m.route_e[1, k:h]
            if m.in_flight[0]:
                assert not np.isin(m.route_e[0, m.k[0]:m.route_len[0]], lanes[~lay.is_spur[lanes]]).any()
        elif held and not ends:
            claim = m.route_a[1, m.k[1]:m.route_len[1]]
            claim = claim[~lay.is_spur[claim // 2]]
            ends.append(st.t)
            mine = np.zeros_like(m.arc_count)
            np.add.at(mine, claim, 1)
            assert np.all(m.arc_count[claim ^ 1] - mine[claim ^ 1] == 0)

    left, arrived, sim = _first_arrival(True, ("dock_n0", "dock_s1"), creep=True, track=track,
                                        hold=True)
    _, staged, _ = _first_arrival(True, ("dock_n0", "dock_s1"), creep=True)
    assert sim.method.stats["holds"] == 1 and sim.method.stats["stagings"] == 0
    assert left < 1.0 and held and ends
    assert min(held) == pytest.approx(delta, abs=1e-6)     # it drove up to the stop line
    assert arrived is not None and staged is not None and arrived < staged - 3.0
    r = sim.result()
    assert r.collisions == 0 and not r.deadlock


def test_holding_is_not_replicated_and_off_where_the_fleet_exceeds_the_cycle_capacity():
    from agv_graph_control.fleet.replica import ReplicaError, method_state, replicable

    m = FieldMethod()
    Simulator(FleetLayout("loop_spurs"), m, 2, "random:0", FleetSettings(duration=1.0))
    assert m.holding and not replicable(m)
    with pytest.raises(ReplicaError, match="hold=False"):
        method_state(m)
    m = FieldMethod(hold=False)
    Simulator(FleetLayout("loop_spurs"), m, 2, "random:0", FleetSettings(duration=1.0))
    assert replicable(m) and method_state(m)["arrays"]
    # Holding needs N <= c (4.7): a ring of 3 m sides has c = 3, one of 2.5 m sides c = 1.
    for side, cap, on in ((3.0, 3, True), (2.5, 1, False)):
        lay = FleetLayout(ring_with_spurs(side=side))
        assert lay.cycle_capacity(FleetSettings().separation) == cap
        m = FieldMethod()
        res = Simulator(lay, m, 2, "random:0", FleetSettings(duration=100.0)).run()
        assert m.holding is on and res.collisions == 0 and not res.deadlock


def test_a_claim_is_activated_without_counting_its_holder_twice():
    # 4.7, H5: with N = c condition 3 cannot refuse an activation. A ring of 3 m sides (c = 3),
    # 3 AGVs, all clockwise: two ordinary routes and a holder on sa-a-b claiming b-c-sc. The
    # holder is in flight with the claim in its remaining route; counted once more as a new
    # route, the set read 4 > c and the activation was refused (found in review).
    lay = FleetLayout(ring_with_spurs(side=3.0))
    assert lay.cycle_capacity(1.0) == 3
    names = {n: i for i, n in enumerate(lay.vertex_names)}
    spec = orders_from_dict({"agvs": [["sc", "sa"], ["sd", "sb"], ["sb", "sc"]]}, lay, 3)
    m = FieldMethod(orientation="none")
    Simulator(lay, m, 3, spec, FleetSettings(duration=1.0))
    at = {lay.vertex_names[v]: i for i, v in enumerate(m.docked_at)}
    m.holder[:] = -1

    def grant(agv, *path, hold=-1):
        verts = [names[x] for x in path]
        m._grant(at[agv], verts, m._route_arcs(verts), 0.0, hold=hold)

    grant("sb", "sb", "b", "c", "d", "sd")
    grant("sc", "sc", "c", "d", "a", "sa")
    grant("sa", "sa", "a", "b", "c", "sc", hold=2)
    assert m.invariant_violations() == []
    m._activate()
    assert m.hold_at[at["sa"]] == -1
    assert m.invariant_violations() == []


def _campaign_run_checked(k, monkeypatch, gain, value):
    """The campaign's instance k (benchmarks/fleet_campaign.py), 120 s of the field method with
    ``field_method.<gain> = value``, every invariant checked after every step."""
    import os
    import sys

    from agv_graph_control.fleet import field_method

    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    sys.path.insert(0, os.path.join(repo, "benchmarks"))
    import fleet_campaign

    monkeypatch.setattr(field_method, gain, value)
    layout, n, perturb = fleet_campaign.instance(k, 120.0)
    m = FieldMethod()
    sim = Simulator(layout, m, n, f"random:{k}", FleetSettings(duration=120.0, seed=k), perturb)
    while sim.state.t < 120.0 - 1e-9:
        sim.step()
        assert m.invariant_violations() == [], (k, sim.state.t)
    return m, sim.result()


@pytest.mark.parametrize("k", [15, 19, 25, 30, 41, 42, 47, 50])
def test_holding_at_every_chance_on_campaign_instances(k, monkeypatch):
    # The campaign's instance k (benchmarks/fleet_campaign.py: random layout, fleet, orders and
    # perturbations from seed k) with HOLD_GAIN = 0, so that AGVs hold whenever H1-H5 allow
    # (4.7): every invariant, the holds' included, after every step, no collision, and the
    # orders go on (each of these instances holds at least once in 120 s).
    m, r = _campaign_run_checked(k, monkeypatch, "HOLD_GAIN", 0.0)
    assert m.holding and m.stats["holds"] >= 1
    assert r.collisions == 0 and r.orders_completed >= 1


@pytest.mark.parametrize("bad", [0, -1.0, float("nan"), "2", True])
def test_a_bad_fairness_time_is_refused_with_the_default(bad):
    with pytest.raises(ValueError, match=r"fairness=.*positive number \(default 1\.0\)"):
        FieldMethod(fairness=bad)


def test_giving_way_lets_the_docked_agv_go_first():
    # 4.8: loop_spurs, seed 43 (AGV 0 docked at dock_s7, AGV 1 at dock_s2). AGV 0 is granted
    # first, west along the south side to dock_s0; AGV 1's route east to dock_s4 meets it head-on
    # on south3-south4, with nothing to hold short of or detour by. Giving way, AGV 0 becomes a
    # holder short of s4 (it cannot reach s4 before AGV 1 has passed: 15.5 m against 12 m), AGV 1
    # goes at once and arrives at 16.9 s instead of 41.4 s, AGV 0 at 39.4 s either way.
    lay = FleetLayout("loop_spurs")
    delta = FleetSettings().separation
    s4 = lay.vertex_names.index("s4")

    def run(give_way):
        spec = orders_from_dict({"agvs": [["dock_s0", "dock_s7"], ["dock_s4", "dock_s2"]]}, lay, 2)
        m = FieldMethod(give_way=give_way)
        sim = Simulator(lay, m, 2, spec, FleetSettings(duration=60.0, seed=43))
        assert [lay.station_names[s] for s in sim.starts] == ["dock_s7", "dock_s2"]
        goals = [lay.stations[lay.station_names.index(g)] for g in ("dock_s0", "dock_s4")]
        arrived, held = {}, []
        while sim.state.t < 60.0 - 1e-9 and len(arrived) < 2:
            sim.step()
            st = sim.state
            assert m.invariant_violations() == []
            if m.hold_at[0] >= 0:
                h = int(m.hold_at[0])
                assert int(m.route_v[0, h]) == s4 and m.regions.ahead[0] != s4
                held.append(float(m.route_cum[0, h]) - m._along(st, 0))
                assert held[-1] >= delta - 1e-9    # never past the stop line
            here = st.at_vertex()
            for a in (0, 1):
                if a not in arrived and st.dwelling[a] and here[a] == goals[a]:
                    arrived[a] = st.t
        r = sim.result()
        assert r.collisions == 0 and not r.deadlock
        return arrived, held, m

    arrived, held, m = run(True)
    arrived0, held0, m0 = run(False)
    assert m.stats["give_ways"] == 1 and m0.stats["give_ways"] == 0 and not held0
    assert held and min(held) > delta                 # AGV 1 was through before AGV 0 got there
    assert arrived[1] < 20.0 < 40.0 < arrived0[1]
    assert arrived[0] == pytest.approx(arrived0[0], abs=0.5)


def test_giving_way_keeps_the_fairness_guard():
    # 4.8, G5 for a holder that keeps holding (found in review): H holds short of s3 on dock_s1 ->
    # dock_s7, its claim opposed by X's reservation dock_n7 -> dock_s3; the protected route q
    # (dock_n6 -> dock_s6) needs s7 -> s6, which H's claim opposes, so the guard refuses every
    # other grant. A's route dock_s5 -> dock_s4 opposes H's claim too: giving way would have
    # passed the guard (H's claim lifted for the check) and delayed H, hence q. Without the guard
    # the same give-way is made.
    from agv_graph_control.fleet.simulator import FleetState, docked_positions

    lay = FleetLayout("loop_spurs")

    def station(name):
        return int(lay.stations[lay.station_names.index(name)])

    def scene():
        starts = np.array([lay.station_names.index(n) for n in ("dock_s1", "dock_n7", "dock_s5", "dock_n6")])
        s = FleetSettings().validated()
        state = FleetState(lay, s, *docked_positions(lay, starts))
        state.goal[:] = [station(g) for g in ("dock_s7", "dock_s3", "dock_s4", "dock_s6")]
        m = FieldMethod()
        m.reset(lay, state, s)
        for i, a, b, hold in ((1, "dock_n7", "dock_s3", -1), (0, "dock_s1", "dock_s7", 3)):
            verts = lay.route(station(a), station(b))
            m._grant(i, verts, m._route_arcs(verts), 0.0, hold=hold)
        assert m.holding and m.hold_at[0] == 3 and m.invariant_violations() == []
        m._detours_left = 1  # as `_reservations` sets it for each step's attempts
        return m, state

    m, state = scene()
    q = m._route_arcs(lay.route(station("dock_n6"), station("dock_s6")))
    assert not m._consistent(np.zeros(0, dtype=int), q) and m._why == "guard"
    assert not m._try(2, station("dock_s4"), 1.0, state, guard=q)
    assert m.stats["give_ways"] == 0 and not m.in_flight[2]
    m, state = scene()
    assert m._try(2, station("dock_s4"), 1.0, state)
    assert m.stats["give_ways"] == 1 and m.hold_at[0] == 3 and m.invariant_violations() == []


@pytest.mark.parametrize("k", [0, 1, 11, 25, 30, 45, 50])
def test_giving_way_at_every_chance_on_campaign_instances(k, monkeypatch):
    # The campaign's instance k with GIVE_WAY_GAIN = -1e9, so that AGVs give way whenever the
    # conditions of 4.8 allow, even where it costs time: every invariant after every step, no
    # collision, and the orders go on (each of these instances gives way at least once in 120 s).
    m, r = _campaign_run_checked(k, monkeypatch, "GIVE_WAY_GAIN", -1e9)
    assert m.holding and m.stats["give_ways"] >= 1
    assert r.collisions == 0 and r.orders_completed >= 1


@pytest.mark.slow
def test_swap_of_two_stations_completes():
    lay = FleetLayout(ring_with_spurs())
    spec = orders_from_dict({"agvs": [["sb", "sa"], ["sa", "sb"], ["sc", "sd"]]}, lay, 3)
    res, m = run_checked(lay, 3, spec, duration=150.0, seed=2)
    assert res.collisions == 0 and not res.deadlock
    assert res.orders_completed >= 3


@pytest.mark.slow
def test_perturbed_agvs_stay_separated_and_orders_still_complete():
    lay = FleetLayout("warehouse")
    rng = np.random.default_rng(4)
    pert = [Perturbation(int(rng.integers(8)), float(rng.uniform(0, 100)),
                         float(rng.uniform(1, 15)), float(rng.choice([0.0, 0.3])))
            for _ in range(15)]
    res, _ = run_checked(lay, 8, "random:5", duration=150.0, perturbations=pert)
    assert res.collisions == 0 and not res.deadlock
    assert res.orders_completed >= 1


def _completed_after(sim, t):
    return int(np.count_nonzero(np.asarray(sim.orders.completed_times) > t))


def _out_of_service_run(duration, length):
    """The field method on the warehouse, 8 AGVs, AGV 0 out of service from t = 100 s for ``length``."""
    m = FieldMethod()
    sim = Simulator(FleetLayout("warehouse"), m, 8, "random:0", FleetSettings(duration=duration, seed=0),
                    (Perturbation(0, 100.0, length, 0.0, out_of_service=True),))
    return m, sim


@pytest.mark.slow
def test_an_agv_out_of_service_in_flight_is_routed_around_and_not_waited_for():
    # AGV 0 stands for good from t = 100 s in mid-flight, the method told so (a vehicle gone
    # silent, 4.9): the others are routed around it and the fairness rule does not wait for it,
    # so orders go on being completed. Before, the fairness rule granted nothing once it had been
    # in flight for 2 T_f (it might be coming): no order was completed after t = 500 s.
    # 700 s: 6 orders completed after 100 + 2 T_f + 50 = 458 s (measured).
    m, sim = _out_of_service_run(700.0, 1e9)
    for step in range(7000):
        sim.step()
        if step % 100 == 0:
            assert m.invariant_violations() == []
    assert sim.collisions == 0 and m.in_flight[0]
    assert m._blocked is not None and m.stats["blocked_detours"] > 0
    assert _completed_after(sim, 100.0 + 2 * m.fair_wait + 50.0) >= 2


@pytest.mark.slow
def test_an_agv_back_in_service_finishes_its_route_and_the_fleet_recovers():
    m, sim = _out_of_service_run(1000.0, 250.0)
    res = sim.run()
    assert res.collisions == 0 and not res.deadlock and not res.livelock
    assert m._blocked is None and m.invariant_violations() == []
    assert _completed_after(sim, 600.0) >= 8


def test_without_acceleration_limit_safe_too():
    res, _ = run_checked(FleetLayout("loop_spurs"), 5, "random:2", duration=120.0,
                         max_acceleration=None)
    assert res.collisions == 0 and not res.deadlock and res.orders_completed >= 1


def test_depth_first_orientation_is_strongly_connected_and_keeps_bridges_two_way():
    from agv_graph_control.fleet.orientation import depth_first_orientation, station_cost

    lay = FleetLayout(ring_with_spurs())
    direction, bridge = depth_first_orientation(lay)
    names = lay.edge_names
    assert {names[e] for e in np.flatnonzero(bridge)} == {"pa", "pb", "pc", "pd"}
    assert np.all(direction[bridge] == 0) and np.all(direction[~bridge] != 0)
    oriented = FleetLayout(lay.graph, direction=direction)
    assert np.all(np.isfinite(oriented.station_distances()))
    assert station_cost(lay, direction) == pytest.approx(
        oriented.station_distances()[~np.eye(4, dtype=bool)].mean())


def test_circulation_is_used_where_it_pays_and_keeps_stations_reachable():
    from agv_graph_control.fleet.orientation import orient

    lay = FleetLayout("warehouse")
    direction, cost, two_way = orient(lay)
    assert direction is not None and two_way <= cost < 2.5 * two_way
    assert np.all(np.isfinite(FleetLayout(lay.graph, direction=direction).station_distances()))
    assert orient(FleetLayout("Y"))[0] is None  # a tree: nothing to orient
    m = FieldMethod(orientation="circulate")
    Simulator(lay, m, 4, "random:0", FleetSettings(duration=1.0))
    assert m.oriented_edges > 0 and m.route_stretch == pytest.approx(cost / two_way)
    assert np.any(m.layout.direction == -1) or np.any(m.layout.direction == 1)
    # auto: two-way lanes at low density, the circulation above CIRCULATE_ABOVE per station.
    from agv_graph_control.fleet.field_method import CIRCULATE_ABOVE

    sparse, dense = FieldMethod(), FieldMethod()
    Simulator(lay, sparse, 4, "random:0", FleetSettings(duration=1.0))
    Simulator(lay, dense, int(CIRCULATE_ABOVE * len(lay.stations)) + 1, "random:0",
              FleetSettings(duration=1.0))
    assert sparse.statistics()["orientation"] == "none" and sparse.oriented_edges == 0
    assert dense.statistics()["orientation"] == "circulate" and dense.oriented_edges > 0


def test_hybrid_mode_takes_circulation_routes_and_stays_safe():
    s = FleetSettings(duration=150.0, seed=2)
    res = Simulator(FleetLayout("loop_spurs"), FieldMethod(orientation="hybrid"), 6, "random:2",
                    s).run()
    assert res.collisions == 0 and not res.deadlock and res.orders_completed >= 1
    assert res.extra["orientation"] == "hybrid"


def test_two_way_mode_is_safe_and_live_too():
    s = FleetSettings(duration=150.0, seed=1)
    res = Simulator(FleetLayout("loop_spurs"), FieldMethod(orientation="none"), 6, "random:4",
                    s).run()
    assert res.collisions == 0 and not res.deadlock and res.orders_completed >= 1
    assert res.extra["oriented_edges"] == 0
    with pytest.raises(ValueError, match="orientation"):
        FieldMethod(orientation="sideways")


def test_invariant_check_holds_along_a_run_and_sees_a_broken_reservation():
    lay = FleetLayout("loop_spurs")
    m = FieldMethod(orientation="none")
    sim = Simulator(lay, m, 6, "random:5", FleetSettings(duration=60.0, seed=5))
    for _ in range(600):
        sim.step()
        assert m.invariant_violations() == []
    assert m.stats["grants"] > 0
    # A lane reserved both ways (what condition 2 forbids) is reported.
    e = int(np.flatnonzero(~m.spur_arc[::2])[0])
    m.arc_count[2 * e] += 1
    m.arc_count[2 * e + 1] += 1
    assert any("both directions" in v for v in m.invariant_violations())


def test_the_circulation_keeps_declared_one_way_edges_forward():
    # A one-way outer ring with a two-way chord: reversing the cycle closed by the chord once
    # flipped three declared one-way edges, and the field method refused a valid layout.
    from agv_graph_control.fleet.orientation import orient
    from agv_graph_control.graph import graph_from_dict

    ring = "abcdef"
    pos = {"a": [0, 0], "b": [10, 0], "c": [20, 0], "d": [20, 10], "e": [10, 10], "f": [0, 10]}
    spur = {"a": [0, -4], "b": [10, -4], "c": [20, -4], "d": [20, 14], "e": [10, 14], "f": [0, 14]}
    edges = {f"{u}{w}": [u, w] for u, w in zip(ring, ring[1:] + ring[0])}
    edges["be"] = ["b", "e"]
    edges.update({f"spur_{v}": [v, f"s{v}"] for v in ring})
    graph = graph_from_dict({"vertices": {**pos, **{f"s{v}": p for v, p in spur.items()}},
                             "edges": edges, "one_way": [k for k in edges if len(k) == 2
                                                         and k != "be"]})
    lay = FleetLayout(graph)
    direction, cost, _ = orient(lay)
    assert direction is not None and np.all(direction[lay.one_way] == 1)
    assert math.isfinite(cost)
    res, _ = run_checked(lay, 5, "random:1", duration=200.0)
    assert res.collisions == 0 and not res.deadlock and res.orders_completed >= 1
    assert res.extra["orientation"] == "circulate"


@pytest.mark.parametrize("k", [1, 7, 11])
def test_random_layouts_with_declared_one_way_lanes_safe_and_live(k):
    # The campaign's layouts are two-way; a declared one-way lane is a user's (the circulation
    # bug above slipped through for that reason). Every method, the field method's invariants
    # checked at every step; the simulator refuses a one-way lane travelled backwards.
    from agv_graph_control.fleet import make_method
    from agv_graph_control.fleet.random_layouts import random_layout, with_one_way_lanes

    lay = FleetLayout(with_one_way_lanes(random_layout(k, 40), k))
    n = max(2, lay.limits(1.0).max_agvs // 2)
    res, _ = run_checked(lay, n, f"random:{k}", duration=200.0, seed=k)
    assert res.collisions == 0 and not res.deadlock and res.orders_completed >= 1
    for name in ("zones", "zones_oneway", "pibt"):
        r = Simulator(lay, make_method(name), n, f"random:{k}",
                      FleetSettings(duration=200.0, seed=k)).run()
        assert r.collisions == 0 and not r.deadlock and r.orders_completed >= 1, name
