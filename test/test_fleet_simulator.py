"""The common fleet simulator: integration, orders, checks, metrics, registry (docs/fleet_design.md 3)."""

import numpy as np
import pytest

from agv_graph_control.fleet import (METHODS, Command, FleetLayout, FleetMethod,
                                     FleetMethodError, FleetSettings, LayoutError, OrderError,
                                     Perturbation, PositionIndex, Simulator, make_method,
                                     register_method)
from agv_graph_control.fleet.orders import OrderBook, orders_from_dict, parse_orders
from agv_graph_control.graph import graph_from_dict

from test_fleet_layout import ring_with_spurs


class Greedy(FleetMethod):
    """Drives every AGV at full speed along a shortest route, ignoring the others."""

    name = "greedy"

    def reset(self, layout, state, settings):
        self.lay = layout

    def command(self, t, st):
        lay = self.lay
        n = st.n
        speed, nxt = np.zeros(n), np.full(n, -1)
        for i in range(n):
            g = st.goal[i]
            if g < 0:
                continue
            e = st.edge[i]
            via_tail = st.dist[i] + lay.distance[lay.tail[e], g]
            via_head = lay.length[e] - st.dist[i] + lay.distance[lay.head[e], g]
            fwd = via_head < via_tail - 1e-9 or (
                abs(via_head - via_tail) <= 1e-9 and st.dist[i] < lay.length[e] / 2)
            u = lay.head[e] if fwd else lay.tail[e]
            speed[i] = 1.0 if fwd else -1.0
            nxt[i] = lay.next_edge[u, g] if u != g else -1
        return Command(speed, nxt)


class Still(FleetMethod):
    name = "still"

    def reset(self, layout, state, settings):
        pass

    def command(self, t, st):
        return Command(np.zeros(st.n), np.full(st.n, -1))


class Shuttle(Greedy):
    """Moves back and forth on the first edge of its route: motion without progress."""

    name = "shuttle"

    def command(self, t, st):
        cmd = super().command(t, st)
        phase = 1.0 if int(t / 3.0) % 2 == 0 else -1.0
        return Command(np.where(st.goal >= 0, cmd.speed * phase, 0.0), np.full(st.n, -1))


def settings(**kw):
    base = dict(duration=60.0, max_acceleration=None, dwell=1.0)
    base.update(kw)
    return FleetSettings(**base)


def test_one_agv_completes_orders_no_faster_than_the_lower_bound():
    lay = FleetLayout(ring_with_spurs())
    spec = orders_from_dict({"agvs": [["sa", "sc", "sb", "sd"]]}, lay, 1)
    sim = Simulator(lay, Greedy(), 1, spec, settings(duration=100.0))
    res = sim.run()
    # sa -> sc -> sb -> sd -> sa ...: each order is 12 m of travel plus two dwells, after the
    # empty leg to its pick.
    assert res.orders_completed >= 3
    assert min(sim.orders.order_times) >= 12.0 + 2 * 1.0 - 1e-6
    assert res.collisions == 0 and not res.deadlock and not res.livelock


def test_collisions_are_detected_for_a_method_that_ignores_the_others():
    lay = FleetLayout(ring_with_spurs())
    spec = orders_from_dict({"agvs": [["sa", "sc"], ["sc", "sa"]]}, lay, 2)
    res = Simulator(lay, Greedy(), 2, spec, settings(duration=40.0, seed=3)).run()
    assert res.collisions >= 1
    assert res.min_separation < 1.0


def test_closest_pairs_matches_brute_force_graph_distances():
    rng = np.random.default_rng(5)
    lay = FleetLayout("warehouse")
    g = lay.graph
    for _ in range(20):
        n = 30
        edge = rng.integers(lay.n_edges, size=n)
        dist = rng.uniform(0, 1, size=n) * lay.length[edge]
        idx = PositionIndex(lay, edge, dist)
        least, pairs = idx.closest_pairs(1.5)
        d = g.distance((edge[:, None], dist[:, None]), (edge[None, :], dist[None, :]))
        d[np.arange(n), np.arange(n)] = np.inf
        # Every reported pair is closer than the threshold, and there is one whenever some
        # pair is (neighbours along the graph: on one edge, or the two nearest at a vertex).
        assert all(d[i, j] < 1.5 for i, j in pairs)
        assert bool(pairs) == bool(np.any(d < 1.5))
        if d.min() < min(lay.length):
            assert least == pytest.approx(d.min())


def test_neighbour_on_edge_in_both_directions():
    lay = FleetLayout(ring_with_spurs())
    e = lay.graph.edge_index("ab")
    edge = np.array([e, e, e, lay.graph.edge_index("bc")])
    dist = np.array([1.0, 3.0, 2.0, 1.0])
    idx = PositionIndex(lay, edge, dist)
    agents = np.arange(4)
    assert list(idx.neighbour_on_edge(agents, np.ones(4, bool))) == [2, -1, 1, -1]
    assert list(idx.neighbour_on_edge(agents, np.zeros(4, bool))) == [-1, 2, 0, -1]
    assert idx.first[e] == 0 and idx.last[e] == 1


def test_a_method_that_never_moves_is_reported_deadlocked():
    lay = FleetLayout(ring_with_spurs())
    res = Simulator(lay, Still(), 2, "random:1", settings(duration=30.0, window=10.0)).run()
    assert res.deadlock and res.orders_completed == 0 and res.liveness_judged
    assert res.max_wait == pytest.approx(30.0, abs=0.2)


def test_a_run_not_longer_than_the_window_says_its_liveness_is_not_judged():
    """No progress for W is a deadlock: a run of at most W cannot show one, and says so."""
    lay = FleetLayout(ring_with_spurs())
    res = Simulator(lay, Still(), 2, "random:1", settings(duration=10.0, window=10.0)).run()
    assert not res.deadlock and not res.livelock and not res.liveness_judged
    assert res.as_dict()["liveness_judged"] is False


def test_motion_without_progress_is_reported_as_livelock():
    lay = FleetLayout(ring_with_spurs())
    res = Simulator(lay, Shuttle(), 1, "random:2", settings(duration=40.0, window=15.0)).run()
    assert res.livelock and not res.deadlock


def test_acceleration_limit_and_speed_limit_are_applied():
    lay = FleetLayout(ring_with_spurs())
    s = settings(max_acceleration=0.5, max_speed=0.8)
    sim = Simulator(lay, Greedy(), 1, "random:0", s)
    speeds = []
    for _ in range(100):
        sim.step()
        speeds.append(abs(sim.state.speed[0]))
    dv = np.abs(np.diff(speeds))
    assert max(speeds) <= 0.8 + 1e-12
    # Changes beyond a dt happen only where the simulator stops the AGV at a vertex.
    assert np.all((dv <= 0.5 * 0.1 + 1e-12) | (np.array(speeds[1:]) == 0.0))


def test_perturbation_stops_an_agv():
    lay = FleetLayout(ring_with_spurs())
    p = Perturbation(agv=0, start=0.0, duration=5.0, speed_factor=0.0)
    sim = Simulator(lay, Greedy(), 1, "random:0", settings(), perturbations=[p])
    start = (sim.state.edge[0], sim.state.dist[0])
    for _ in range(49):
        sim.step()
    assert (sim.state.edge[0], sim.state.dist[0]) == start
    for _ in range(20):
        sim.step()
    assert (sim.state.edge[0], sim.state.dist[0]) != start


class Wrong(Greedy):
    name = "wrong"

    def command(self, t, st):
        cmd = super().command(t, st)
        lay = self.lay
        va = st.vertex_ahead()
        bad = [int(np.flatnonzero((lay.tail != v) & (lay.head != v))[0]) for v in va]
        return Command(cmd.speed, np.array(bad))


def test_rule_breaking_method_raises():
    lay = FleetLayout(ring_with_spurs())
    sim = Simulator(lay, Wrong(), 1, orders_from_dict({"agvs": [["sa", "sb"]]}, lay, 1),
                    settings())
    with pytest.raises(FleetMethodError, match="does not touch it"):
        for _ in range(100):
            sim.step()


def test_driving_backwards_on_a_one_way_edge_raises():
    lay = FleetLayout(ring_with_spurs(one_way=["ab", "bc", "cd", "da"]))

    class Back(Still):
        def command(self, t, st):
            return Command(np.full(st.n, -1.0), np.full(st.n, -1))
    spec = orders_from_dict({"agvs": [["sb", "sc"]]}, lay, 1)
    sim = Simulator(lay, Back(), 1, spec, settings(seed=0))
    sim.state.edge[0] = lay.graph.edge_index("ab")
    sim.state.dist[0] = 2.0
    with pytest.raises(FleetMethodError, match="one-way"):
        sim.step()


def test_assignment_is_optimal_for_the_first_orders():
    lay = FleetLayout(ring_with_spurs())
    spec = orders_from_dict({"orders": [["sb", "sd"], ["sa", "sc"]]}, lay, 2)
    starts = np.array([lay.station_index("sa"), lay.station_index("sb")])
    book = OrderBook(lay, spec, starts)
    # The AGV at sa takes the order picking at sa, the one at sb the one at sb.
    assert book.goal[0] == lay.stations[lay.station_index("sa")]
    assert book.goal[1] == lay.stations[lay.station_index("sb")]


def test_order_parsing_refuses_bad_input(tmp_path):
    lay = FleetLayout(ring_with_spurs())
    with pytest.raises(OrderError, match="random:SEED"):
        parse_orders("random:x", lay, 2)
    with pytest.raises(OrderError, match="not found"):
        parse_orders(str(tmp_path / "none.yaml"), lay, 2)
    with pytest.raises(OrderError, match="not a station"):
        orders_from_dict({"orders": [["sa", "a"]]}, lay, 2)
    with pytest.raises(OrderError, match="must differ"):
        orders_from_dict({"orders": [["sa", "sa"]]}, lay, 2)
    with pytest.raises(OrderError, match="one station sequence per AGV"):
        orders_from_dict({"agvs": [["sa", "sb"]]}, lay, 2)
    f = tmp_path / "o.yaml"
    f.write_text("orders:\n  - [sa, sc]\n  - [sb, sd]\n")
    assert parse_orders(str(f), lay, 2).pairs == (
        (lay.station_index("sa"), lay.station_index("sc")),
        (lay.station_index("sb"), lay.station_index("sd")))


def test_simulator_refuses_instances_the_layout_refuses():
    lay = FleetLayout(ring_with_spurs())
    with pytest.raises(LayoutError, match="1 to 3"):
        Simulator(lay, Greedy(), 4, "random:0", settings())


def test_registry_lists_the_four_methods_and_accepts_more():
    assert set(METHODS) >= {"field", "zones", "prioritized", "pibt"}
    assert make_method("field").name == "field"
    with pytest.raises(ValueError, match="unknown fleet method"):
        make_method("teleport")
    register_method("greedy_test", "test_fleet_simulator:Greedy")
    try:
        assert make_method("greedy_test").name == "greedy"
    finally:
        METHODS.pop("greedy_test")
    with pytest.raises(ValueError, match="module:ClassName"):
        register_method("x", "nocolon")


def test_throughput_counts_after_the_warm_up_and_records_a_trajectory():
    lay = FleetLayout(ring_with_spurs())
    sim = Simulator(lay, Greedy(), 1, "random:4", settings(duration=200.0), record_every=1.0)
    res = sim.run()
    assert res.warmup_reached and res.warmup < 100.0
    after = sum(t > res.warmup for t in sim.orders.completed_times)
    assert res.throughput == pytest.approx(after / (200.0 - res.warmup))
    assert len(res.trajectory["t"]) == pytest.approx(200, abs=1)
    assert "trajectory" not in res.as_dict()


def test_random_perturbations_and_settings_validation():
    from agv_graph_control.fleet.simulator import random_perturbations

    ps = random_perturbations(np.random.default_rng(0), 5, 100.0, 30, longest=10.0)
    assert len(ps) == 30
    assert all(0 <= p.agv < 5 and 0 <= p.start <= 100 and 0.5 <= p.duration <= 10.0
               and p.speed_factor in (0.0, 0.25, 0.5) for p in ps)
    with pytest.raises(ValueError, match="separation"):
        FleetSettings(separation=0.0).validated()
    with pytest.raises(ValueError, match="max_acceleration"):
        FleetSettings(max_acceleration=-1.0).validated()
    # One step moves an AGV at most delta; exactly delta is allowed.
    FleetSettings(time_step=1.0).validated()
    with pytest.raises(ValueError, match=r"moves an AGV 1\.5 m in one step.*at most 0\.5 s"):
        FleetSettings(time_step=0.75, max_speed=2.0).validated()
    with pytest.raises(ValueError, match="shorter than one time step"):
        FleetSettings(duration=0.05).validated()
    for seed in (-1, 1.5, True, "3"):
        with pytest.raises(ValueError, match="seed must be a non-negative integer"):
            FleetSettings(seed=seed).validated()
    FleetSettings(seed=np.int64(3)).validated()


def test_the_window_counts_the_acceleration_of_each_leg():
    # W = five longest orders, each leg rest to rest: with v_max = 10 m/s and a = 0.5 m/s^2 no
    # leg of loop_spurs reaches v_max (v^2 / a = 200 m), so a leg of D takes 2 sqrt(D / a). With
    # D / v_max instead W read 58 s, the longest order took 90 s, and a fleet that kept
    # completing orders was reported livelocked.
    from agv_graph_control.fleet.simulator import default_window

    lay = FleetLayout("loop_spurs")
    d = lay.station_distances()
    big = float(np.max(d[np.isfinite(d)]))
    s = FleetSettings(max_speed=10.0, dwell=0.0, duration=300.0)
    assert big < 10.0 ** 2 / 0.5
    assert default_window(lay, s) == pytest.approx(5.0 * 2.0 * 2.0 * np.sqrt(big / 0.5))
    fast = FleetSettings(max_speed=2.0, dwell=1.0)  # v^2 / a = 8 m: v_max reached
    assert default_window(lay, fast) == pytest.approx(5.0 * (2.0 * (big / 2.0 + 2.0 / 0.5) + 2.0))
    slow = FleetSettings(max_speed=10.0, max_acceleration=None, dwell=0.0)
    assert default_window(lay, slow) == pytest.approx(5.0 * 2.0 * big / 10.0)
    r = Simulator(lay, make_method("field"), 4, "random:0", s).run()
    assert r.orders_completed >= 10 and r.max_order_time < r.window
    assert not r.livelock and not r.deadlock and r.collisions == 0


@pytest.mark.slow
def test_rounding_of_a_stopping_speed_does_not_carry_an_agv_past_its_vertex():
    # Regression (benchmark, warehouse, 20 AGVs, seed 1): an AGV braking from -0.05 m/s to a
    # stop at a vertex kept -2e-15 m/s (v - a dt + a dt in floating point), crept 1e-16 m past
    # the vertex and was sent onto the edge its method meant for the other end: a
    # FleetMethodError at t = 270.4 s. Now such speeds are zero and such overshoots are rounding.
    from agv_graph_control.fleet.layout import FleetLayout
    from agv_graph_control.fleet.simulator import FleetSettings, Simulator, make_method

    sim = Simulator(FleetLayout("warehouse"), make_method("prioritized"), 20, "random:1",
                    FleetSettings(duration=275.0, seed=1))
    res = sim.run()
    assert res.collisions == 0 and res.duration == pytest.approx(275.0)


def test_a_gap_short_of_the_separation_by_the_simulators_own_rounding_is_no_collision():
    # Campaign instance 300 (benchmarks/fleet_campaign.py): prioritized planning keeps gaps of
    # exactly the separation; the vertex snap took 1.0000000011e-9 m off one at t = 51.3 s, which
    # was counted as a collision. Genuine ones still count (the test above).
    from agv_graph_control.fleet.random_layouts import random_layout
    from agv_graph_control.fleet.simulator import COLLISION_TOL, Perturbation, Simulator, make_method

    lay = FleetLayout(random_layout(300))
    perturb = (Perturbation(agv=0, start=36.002918284609706, duration=8.11645277922607, speed_factor=0.0),
               Perturbation(agv=0, start=9.88062475918489, duration=5.378440039581331, speed_factor=0.5),
               Perturbation(agv=1, start=6.507691894524723, duration=17.53133881493226, speed_factor=0.5))
    res = Simulator(lay, make_method("prioritized"), 12, "random:300", FleetSettings(duration=60.0, seed=300),
                    perturb).run()
    assert res.collisions == 0
    assert 1.0 - COLLISION_TOL <= res.min_separation < 1.0  # the rounding is there, and within the tolerance


@pytest.mark.parametrize("speed, separation", [(6.0, 1.0), (3.0, 1.0), (7.0, 0.3), (1.3, 0.02), (0.7, 2.5)])
def test_the_time_step_a_refusal_suggests_is_taken(speed, separation):
    """1/6 s was shown as 0.166667, which is refused again ("moves an AGV 1 m ... more than 1 m")."""
    import re
    from dataclasses import replace

    settings = FleetSettings(max_speed=speed, separation=separation, time_step=2.0 * separation / speed)
    with pytest.raises(ValueError, match="give a time_step of at most") as refused:
        settings.validated()
    shown = float(re.search(r"at most ([0-9.e-]+) s", str(refused.value)).group(1))
    assert replace(settings, time_step=shown).validated().time_step == shown
    assert shown > 0.999 * separation / speed
