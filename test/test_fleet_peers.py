"""The peers (blocking zones, prioritized planning, PIBT) in the common fleet simulator."""

import numpy as np
import pytest

from agv_graph_control.fleet import FleetLayout, FleetSettings, Perturbation, Simulator, make_method, simulate
from agv_graph_control.fleet.bounds import throughput_bound
from agv_graph_control.fleet.discrete import discretize
from agv_graph_control.fleet.peer_execution import HoldExecutor

PEERS = ("zones", "prioritized", "pibt")


@pytest.fixture(scope="module")
def layouts():
    return {name: FleetLayout(name) for name in ("warehouse", "loop_spurs", "open_rmf_example")}


@pytest.mark.parametrize("method", PEERS)
@pytest.mark.parametrize("name, agvs", [("warehouse", 4), ("loop_spurs", 3), ("open_rmf_example", 1)])
def test_peer_completes_orders_without_collision_or_deadlock(layouts, method, name, agvs):
    r = simulate(layouts[name], method, agvs, orders="random:1", duration=240.0, seed=1)
    assert r.method == method
    assert r.collisions == 0
    assert r.min_separation is None or r.min_separation >= 1.0 - 1e-9
    assert not r.deadlock
    assert r.orders_completed >= agvs


@pytest.mark.parametrize("method", PEERS)
def test_peer_is_safe_and_recovers_under_perturbations(layouts, method):
    perturb = (Perturbation(0, 20.0, 15.0, 0.0), Perturbation(1, 30.0, 30.0, 0.25),
               Perturbation(2, 50.0, 10.0, 0.0))
    r = simulate(layouts["warehouse"], method, 5, orders="random:2", duration=300.0, seed=2,
                 perturbations=perturb)
    assert r.collisions == 0 and not r.deadlock
    assert r.orders_completed >= 5


@pytest.mark.parametrize("method", PEERS)
def test_peer_throughput_is_below_the_upper_bound(layouts, method):
    lay = layouts["loop_spurs"]
    s = FleetSettings()
    r = simulate(lay, method, 4, orders="random:3", duration=300.0, seed=3)
    b = throughput_bound(lay.graph, lay.station_names, 4, s.max_speed, s.separation, s.dwell,
                         s.max_acceleration)
    assert 0 < r.throughput <= b.upper_bound


def test_hold_executor_grants_holds_in_key_order(layouts):
    lay = layouts["loop_spurs"]
    dg = discretize(lay.graph, 1.0)
    a, b = int(lay.stations[0]), int(lay.stations[1])
    exe = HoldExecutor(dg, FleetSettings(), 2, [a, b])
    node = int(dg.edge_nodes[lay.graph.edge_index("south3")][2])
    exe.add(0, node, 5.0)
    exe.add(1, node, 2.0)
    assert exe.holder(node) == 1 and exe.pending(node) == 2
    assert exe.granted(1, 1) and not exe.granted(0, 1)
    exe._release(1, 1)
    assert exe.granted(0, 1)


def test_zones_hold_exclusive_blocks(layouts):
    lay = layouts["warehouse"]
    sim = Simulator(lay, make_method("zones"), 6, "random:4", FleetSettings(duration=120, seed=4))
    m = sim.method
    for _ in range(600):
        sim.step()
        held = {}
        for i, tr in enumerate(m.trip):
            zs = [m.dock_zone[i]] if tr is None else tr.zones[tr.first:tr.last + 1]
            for z in zs:
                assert held.setdefault(int(z), i) == i, "a zone is held by two AGVs"
        assert (m.arc_count >= 0).all()
    assert sim.result().collisions == 0


def test_prioritized_reservation_table_has_no_overlap(layouts):
    lay = layouts["warehouse"]
    sim = Simulator(lay, make_method("prioritized"), 6, "random:5", FleetSettings(duration=120, seed=5))
    for _ in range(900):
        sim.step()
    table = sim.method.table
    for items in table.items:
        for (s1, e1, a1), (s2, e2, a2) in zip(items[:-1], items[1:]):
            assert s1 <= s2 and (e1 <= s2 or a1 == a2)
    assert sim.method.statistics()["plans"] >= 6


Y_LONG = {"name": "y_long", "vertices": {"hub": [0, 0], "d1": [400, 0], "d2": [0, 400], "d3": [-400, 0]},
          "edges": {"e1": ["hub", "d1"], "e2": ["hub", "d2"], "e3": ["hub", "d3"]}}
FIG8 = {"name": "fig8", "vertices": {"c": [0, 0], "l1": [-10, 5], "l2": [-10, -5], "r1": [10, 5], "r2": [10, -5],
                                     "dl1": [-13, 5], "dl2": [-13, -5], "dr1": [13, 5], "dr2": [13, -5]},
        "edges": {"a": ["c", "l1"], "b": ["l1", "l2"], "cc": ["l2", "c"], "d": ["c", "r1"], "e": ["r1", "r2"],
                  "f": ["r2", "c"], "s1": ["l1", "dl1"], "s2": ["l2", "dl2"], "s3": ["r1", "dr1"],
                  "s4": ["r2", "dr2"]}}


def test_prioritized_plans_trips_longer_than_its_least_window():
    """A lone AGV on 400 m spokes (800 m trips, 1,600 ticks; the window was 1,200) never moved."""
    from agv_graph_control.graph import graph_from_dict

    res = Simulator(FleetLayout(graph_from_dict(Y_LONG)), make_method("prioritized"), 1, "random:0",
                    FleetSettings(duration=2000.0, seed=0)).run()
    assert res.orders_completed >= 2 and not res.deadlock and res.extra["failed_attempts"] == 0


def test_prioritized_search_is_guided_by_the_ticks_its_cells_take(monkeypatch):
    """At delta 0.02 the cells of an 11.18 m edge are 1.00003 delta, 3 ticks each: the heuristic
    distance / speed said 2, and every plan of a lone AGV ran out of its budget (no order in 200 s)."""
    import heapq

    from agv_graph_control.graph import graph_from_dict

    layout = FleetLayout(graph_from_dict(FIG8))
    settings = FleetSettings(duration=30.0, seed=0, separation=0.02, max_speed=2.0, time_step=0.01, dwell=0.0)
    res = Simulator(layout, make_method("prioritized"), 1, "random:0", settings).run()
    assert res.extra["plans"] >= 2 and res.extra["failed_attempts"] == 0 and not res.deadlock
    # Unhindered, the search pops about one state per cell of the trip (28 m: 1,418 cells), not
    # its budget (283,625 pops here).
    sim = Simulator(layout, make_method("prioritized"), 1, "random:0", settings)
    method, pops = sim.method, []
    inner = heapq.heappop
    monkeypatch.setattr(heapq, "heappop", lambda h: pops.append(1) or inner(h))
    start = method.exe.current(0)
    goal = int(method.dg.nearest_node(*_far_station(layout, start, method)))
    assert method._astar(0, start, goal, 0.0) is not None
    cells = method.dg.distances_to(goal)[start] / 0.02
    assert cells > 1000 and len(pops) < 3 * cells


def _far_station(layout, node, method):
    """(edge, distance) of the station farthest from delta-grid node ``node``."""
    d = method.dg.distances_to(node)
    far = max((int(v) for v in layout.stations), key=lambda v: d[method.dg.nearest_node(*_at(layout, v))])
    return _at(layout, far)


def _at(layout, v):
    """(edge, distance) of vertex ``v`` on an edge that ends there."""
    e = int(np.flatnonzero((layout.tail == v) | (layout.head == v))[0])
    return e, 0.0 if layout.tail[e] == v else float(layout.length[e])


@pytest.mark.parametrize("method", ["prioritized", "pibt"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_discrete_peers_never_stand_on_a_node_they_do_not_hold(layouts, method, seed):
    # Regression: a plan inserted before a granted hold (prioritized) put two AGVs on one node.
    r = simulate(layouts["loop_spurs"], method, 5, orders=f"random:{seed}", duration=200.0, seed=seed)
    assert r.extra["hold_violations"] == 0
    assert r.collisions == 0 and not r.deadlock


@pytest.mark.parametrize("orders, seed, duration", [("random:0", 0, 240.0), ("random:2", 2, 520.0)])
def test_pibt_never_waits_at_the_base_of_an_occupied_spur(layouts, orders, seed, duration):
    # Regression (the 1,200 s runs' PIBT deadlocks). Seed 0: an AGV bound elsewhere stayed at
    # the base of a spur another AGV was leaving, and a third AGV bound for that spur waited
    # behind it: the AGVs on that lane stood still from t = 67 s on (max wait 173 s by 240 s).
    # Seed 2, with that fixed: the AGV on the base had nowhere to go, the AGVs around it having
    # decided first (the one bound for the spur staying next to the base); the one leaving the
    # spur now decides first, and the one on the base makes room (max wait 134 s by 520 s).
    r = simulate(layouts["loop_spurs"], "pibt", 8, orders=orders, duration=duration, seed=seed)
    assert r.collisions == 0 and r.extra["hold_violations"] == 0
    assert r.max_wait < 60.0


def test_pibt_steps_are_not_held_back_by_the_slowest_agv(layouts):
    # Regression (issue 15, the 1,200 s runs): with the plan at most 3 steps ahead of the slowest
    # AGV (the old default), a PIBT step at loop_spurs' limit waited for whole chains of AGVs
    # following each other (5.9 s per step), and some AGV drove for more than the livelock window
    # (600 s) without reaching its goal in 5 runs of 5: here seed 0, 23 orders in 1,200 s, flagged
    # from t = 616 s. With the default lookahead (15 steps) 71 orders and no livelock.
    r = simulate(layouts["loop_spurs"], "pibt", 15, orders="random:0", duration=1200.0, seed=0)
    assert r.collisions == 0 and r.extra["hold_violations"] == 0
    assert not r.deadlock and not r.livelock
    assert r.orders_completed >= 40


def _pibt_swap_layout():
    # A ring J-A-B with station spurs D2 (at A) and D3 (at B); at J the spur of D0 and the dead
    # end of D1, which runs through P, a vertex of degree 2: J-P-D1.
    from agv_graph_control.graph.guide_path import GuidePathGraph

    v = {"J": (0, 0), "D0": (0, 3), "P": (9, 0), "D1": (9, 3), "A": (-6, -6), "B": (6, -6),
         "D2": (-9, -6), "D3": (9, -6)}
    e = [("d0", "J", "D0"), ("jp", "J", "P"), ("d1", "P", "D1"), ("ja", "J", "A"), ("ab", "A", "B"),
         ("bj", "B", "J"), ("d2", "A", "D2"), ("d3", "B", "D3")]
    return FleetLayout(GuidePathGraph(v, e, name="two-dead-ends"))


def test_pibt_dead_end_runs_to_the_first_junction():
    lay = _pibt_swap_layout()
    sim = Simulator(lay, make_method("pibt"), 2, "random:0", FleetSettings(duration=1.0))
    m, dg = sim.method, sim.method.dg
    d1 = list(lay.station_names).index("D1")
    j, p = lay.graph.vertex_index("J"), lay.graph.vertex_index("P")
    assert m.spur_base[d1] == j
    inside = set(np.flatnonzero(m.spur_of_node == d1))
    assert p in inside and j not in inside
    lanes = set(dg.edge_nodes[lay.graph.edge_index("d1")]) | set(dg.edge_nodes[lay.graph.edge_index("jp")])
    assert inside == lanes - {j}


def test_pibt_agvs_leaving_two_dead_ends_of_one_base_for_each_others_swap():
    # Regression (campaign instances 540 and 710, benchmarks/fleet_campaign.py, long runs of
    # pibt). AGV 0 docked at D0 is sent to D1 and AGV 1 docked at D1 to D0. Until 2026-12-16 the
    # spur of D1 was its own edge P-D1 only: AGV 0 drove onto the lane J-P while AGV 1 left
    # for J along it, head-on, and neither moved again (0 orders, deadlock). The whole dead end
    # J-P-D1 is a spur now, but then neither may step onto the base J while the other's spur is
    # occupied; the one deciding first does, and moves on along the ring.
    from agv_graph_control.fleet.orders import OrderSpec

    lay = _pibt_swap_layout()
    settings = FleetSettings(duration=300.0, seed=1)  # seed 1: AGV 0 starts at D0, AGV 1 at D1
    sim = Simulator(lay, make_method("pibt"), 2, OrderSpec("sequences", sequences=((1, 0), (0, 1))), settings)
    assert [lay.station_names[k] for k in sim.starts] == ["D0", "D1"]
    r = sim.run()
    assert r.collisions == 0 and r.extra["hold_violations"] == 0
    assert not r.deadlock and not r.livelock
    assert r.orders_completed >= 6 and r.max_wait < 30.0


def test_pibt_does_not_step_onto_a_base_it_cannot_leave():
    # A star: three spurs at J and nothing else. AGV 0 at one station is sent to AGV 1's, AGV 1
    # to the free one. AGV 1 gets out by itself; AGV 0 must not step onto J meanwhile (from J
    # every way but back is into a spur it may not enter, so it would stand there for good and
    # AGV 1 could not get out: a first version of the rule above, 0 orders).
    from agv_graph_control.fleet.orders import OrderSpec
    from agv_graph_control.graph.guide_path import GuidePathGraph

    g = GuidePathGraph({"J": (0, 0), "D0": (0, 4), "D1": (4, 0), "D2": (-4, 0)},
                       [("d0", "J", "D0"), ("d1", "J", "D1"), ("d2", "J", "D2")], name="star")
    lay = FleetLayout(g)
    settings = FleetSettings(duration=200.0, seed=1)
    probe = Simulator(lay, make_method("pibt"), 2, "random:0", settings)
    a, b = (int(x) for x in probe.starts)
    r = Simulator(lay, make_method("pibt"), 2, OrderSpec("sequences", sequences=((b, a), (3 - a - b, b))),
                  settings).run()
    assert r.collisions == 0 and not r.deadlock
    assert r.orders_completed >= 6


@pytest.mark.parametrize("k", [540, 710, 190])
def test_pibt_campaign_instances_without_deadlock(k):
    # The campaign's long run of instance k (1.2 deadlock windows), with pibt: a deadlock on
    # the code before 2026-12-16 (540: 2 AGVs, 2 orders, max wait 390 s of W = 364 s; 710:
    # 8 AGVs, 43 orders, 733 s of W = 722 s); now 16 and 53 orders. 190 (8 AGVs, 77 orders)
    # deadlocked with the whole dead ends as spurs everywhere (30 orders): the junction p36 has
    # two dead ends and one lane, a corridor, and the lane before its station dock3 was the room
    # in which AGVs let one another pass; such a junction's stations keep their own edges.
    import os
    import sys
    from dataclasses import replace

    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    sys.path.insert(0, os.path.join(repo, "benchmarks"))
    import fleet_campaign
    from agv_graph_control.fleet.simulator import default_window, random_perturbations

    layout, n, perturb = fleet_campaign.instance(k, 60.0)
    settings = FleetSettings(duration=60.0)
    long = replace(settings, seed=k, duration=1.2 * default_window(layout, settings))
    perturb_long = random_perturbations(np.random.default_rng([k, 7]), n, long.duration, count=len(perturb))
    r, _ = fleet_campaign.run(layout, "pibt", n, k, long, perturb_long)
    assert r.collisions == 0 and r.extra["hold_violations"] == 0
    assert not r.deadlock and not r.livelock


def test_pibt_refuses_a_bad_lookahead():
    assert make_method("pibt").lookahead == 15
    for bad in (0, 2.5, True, "3"):
        with pytest.raises(ValueError, match="lookahead must be an integer >= 1"):
            make_method("pibt", lookahead=bad)


def test_zones_cycle_capacity_counts_the_zones_one_agv_holds(layouts):
    lay = layouts["loop_spurs"]
    import agv_graph_control.fleet.benchmark  # noqa: F401  (registers zones_oneway)

    sim = Simulator(lay, make_method("zones_oneway"), 3, "random:0", FleetSettings(duration=60, seed=0))
    m = sim.method
    # girth 104 m (the loop), h = zones.hold_bound (delta/2 + reach + 6 cells here): fewer AGVs
    # than girth / h.
    assert m.cycle_cap == int(np.ceil(104.0 / m.hold_max)) - 1
    assert 0 < m.cycle_cap < 104.0 / m.hold_max
    plain = Simulator(lay, make_method("zones"), 3, "random:0",
                      FleetSettings(duration=60, seed=0)).method
    assert plain.oriented_edges == 0 and m.oriented_edges > 0


def test_agv_bench_fleet_json_and_refusals(capsys):
    import json

    from agv_graph_control.cli.main import main

    rc = main(["bench", "fleet", "--graph", "loop_spurs", "--agvs", "2,99", "--methods", "zones,pibt",
               "--seeds", "1", "--duration", "60", "--json"])
    assert rc == 0
    rows = json.loads(capsys.readouterr().out)
    assert {(r["agvs"], r["method"]) for r in rows} == {(2, "zones"), (2, "pibt"), (99, "zones"), (99, "pibt")}
    big = [r for r in rows if r["agvs"] == 99]
    assert all("fleet size must be 1 to 15" in r["refused"] for r in big)
    ok = [r for r in rows if r["agvs"] == 2]
    assert all(r["collisions"] == 0 and r["upper_bound"] > 0 for r in ok)
    # The table says why a row was refused; when every row is, nothing ran: exit 2.
    rc = main(["bench", "fleet", "--graph", "loop_spurs", "--agvs", "2,99", "--methods", "zones",
               "--seeds", "1", "--duration", "30"])
    out = capsys.readouterr().out
    assert rc == 0 and "Refused:\n- loop_spurs N = 99 zones: " in out and "fleet size must be 1 to 15" in out
    rc = main(["bench", "fleet", "--graph", "loop_spurs", "--agvs", "99", "--methods", "zones",
               "--seeds", "1", "--duration", "30"])
    out, err = capsys.readouterr()
    assert rc == 2 and "fleet size must be 1 to 15" in out and "every row was refused" in err


@pytest.mark.parametrize("argv, message", [
    (["--agvs", "2,x"], "--agvs must be a comma-separated list"),
    (["--methods", "zones,teleport"], "--methods: unknown"),
    (["--seeds", "0"], "--seeds must be 1..100"),
    (["--graph", "no_such_layout"], "--graph no_such_layout"),
])
def test_agv_bench_fleet_refuses_bad_arguments(capsys, argv, message):
    from agv_graph_control.cli.main import main

    base = ["bench", "fleet", "--graph", "loop_spurs", "--agvs", "2", "--seeds", "1", "--duration", "10"]
    assert main(base + argv) == 2
    assert message in capsys.readouterr().err


@pytest.mark.slow
def test_agv_plot_fleet_writes_picture_and_gif(tmp_path, capsys):
    from agv_graph_control.cli.main import main

    out = tmp_path / "fleet"
    gif = tmp_path / "fleet.gif"
    rc = main(["plot", "fleet", "--graph", "loop_spurs", "--agvs", "3", "--method", "zones",
               "--duration", "20", "--frames", "2", "--out", str(out), "--gif", str(gif)])
    assert rc == 0
    assert (tmp_path / "fleet.png").stat().st_size > 10_000
    assert gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    assert main(["plot", "fleet", "--graph", "loop_spurs", "--agvs", "40", "--out", str(out)]) == 2
    assert "fleet size must be 1 to 15" in capsys.readouterr().err
    assert main(["plot", "fleet", "--graph", "loop_spurs", "--agvs", "3", "--seed", "-1",
                 "--out", str(out)]) == 2
    assert "seed must be a non-negative integer, got -1" in capsys.readouterr().err
    assert main(["plot", "fleet", "--graph", "loop_spurs", "--agvs", "3", "--gif", str(tmp_path / "a.png"),
                 "--out", str(out)]) == 2   # it wrote an animated PNG under a .png name
    assert "give a path ending in .gif" in capsys.readouterr().err


TREE = """name: tree
vertices:
  r: [0, 0]
  rr: [0, -4]
  L: [-8, 4]
  R: [8, 4]
  LL: [-12, 8]
  LR: [-4, 8]
  RL: [4, 8]
  RR: [12, 8]
  t1: [-14, 11]
  t2: [-10, 11]
  t3: [-6, 11]
  t4: [-2, 11]
  t5: [2, 11]
  t6: [6, 11]
  t7: [10, 11]
  t8: [14, 11]
edges:
  root: [r, rr]
  l: [r, L]
  rt: [r, R]
  ll: [L, LL]
  lr: [L, LR]
  rl: [R, RL]
  rrr: [R, RR]
  x1: [LL, t1]
  x2: [LL, t2]
  x3: [LR, t3]
  x4: [LR, t4]
  x5: [RL, t5]
  x6: [RL, t6]
  x7: [RR, t7]
  x8: [RR, t8]
"""


def test_agv_plot_fleet_says_when_the_run_deadlocked(tmp_path, capsys, monkeypatch):
    """PIBT on a tree (not biconnected, where it is not complete): the title read '3 orders in
    500 s, 0 collisions' with no word of the deadlock agv simulate fleet reports."""
    from agv_graph_control.cli.main import main
    from agv_graph_control.plot import fleet_plot

    titles = []
    inner = fleet_plot.plot_fleet_run

    def spy(*args, **kwargs):
        fig = inner(*args, **kwargs)
        titles.append(fig._suptitle.get_text())
        return fig
    monkeypatch.setattr(fleet_plot, "plot_fleet_run", spy)
    tree = tmp_path / "tree.yaml"
    tree.write_text(TREE)
    assert main(["plot", "fleet", "--graph", str(tree), "--agvs", "4", "--method", "pibt", "--duration", "500",
                 "--out", str(tmp_path / "t")]) == 0
    assert "DEADLOCK" in titles[0] and "the run had a deadlock" in capsys.readouterr().err


def test_agv_plot_fleet_draws_any_run_agv_simulate_fleet_makes(tmp_path, capsys):
    # The run options are agv simulate fleet's: an Open-RMF level, orders, separation, method.
    from agv_graph_control.cli.main import main

    lvl = "    vertices: [[0, 0, {name: a}], [6, 0, {name: b}]]\n    lanes: [[0, 1], [1, 0]]\n"
    nav = tmp_path / "nav.yaml"
    nav.write_text("levels:\n  L1:\n" + lvl + "  L2:\n" + lvl)
    orders = tmp_path / "orders.yaml"
    orders.write_text("orders:\n  - [sa, sc]\n")
    out = str(tmp_path / "p")
    assert main(["plot", "fleet", "--graph", str(nav), "--level", "L2", "--agvs", "1",
                 "--duration", "20", "--frames", "1", "--out", out]) == 0
    assert main(["plot", "fleet", "--graph", "loop_spurs", "--agvs", "3", "--method",
                 "zones_oneway", "--separation", "1.4", "--dwell", "3", "--orders", "random:5",
                 "--duration", "20", "--frames", "1", "--out", out]) == 0
    capsys.readouterr()
    assert main(["plot", "fleet", "--graph", "loop_spurs", "--agvs", "3", "--orders",
                 str(orders), "--out", out]) == 2
    assert "orders refused" in capsys.readouterr().err
    assert main(["plot", "fleet", "--graph", "loop_spurs", "--agvs", "3", "--separation", "4",
                 "--out", out]) == 2
    assert "separation" in capsys.readouterr().err


@pytest.mark.parametrize("method, factor", [("zones", 2.0), ("prioritized", 1.0), ("pibt", 1.0)])
def test_peers_refuse_edges_too_short_for_their_grid(layouts, method, factor):
    lay = layouts["loop_spurs"]  # shortest edge 3 m (the spurs)
    m = make_method(method)
    assert m.refusal(lay, 2, FleetSettings(separation=1.0)) is None
    why = m.refusal(lay, 2, FleetSettings(separation=3.1 / factor))
    assert why and "shorter than" in why and method in why


def test_rebuilding_the_fleet_page_keeps_its_ros_section(tmp_path):
    # benchmarks/bench_fleet.py writes docs/fleet.md from its rows; the section `agv bench fleet
    # --ros` measured (by hand, under the lock) follows them and must survive a rebuild.
    import importlib.util
    import os

    spec = importlib.util.spec_from_file_location(
        "bench_fleet", os.path.join(os.path.dirname(__file__), "..", "benchmarks", "bench_fleet.py"))
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    page = tmp_path / "fleet.md"
    assert bench.kept_ros_section(str(page)) == ""
    page.write_text("# Fleet\n\n| rows |\n\n## The fleet over ROS 2 on this machine\n\n| N | Hz |\n| 8 | 10 |\n\n")
    assert bench.kept_ros_section(str(page)) == "\n## The fleet over ROS 2 on this machine\n\n| N | Hz |\n| 8 | 10 |\n"
    page.write_text("# Fleet\n\n| rows |\n")
    assert bench.kept_ros_section(str(page)) == ""


def test_bench_fleet_page_shows_the_protocol_runs(tmp_path):
    # The protocol's rows (benchmarks/fleet_results_protocol.json) get their own section of the page,
    # built from the file at every rebuild, with the orders per AGV their windows held; no file, no section.
    import importlib.util
    import json
    import os

    spec = importlib.util.spec_from_file_location(
        "bench_fleet", os.path.join(os.path.dirname(__file__), "..", "benchmarks", "bench_fleet.py"))
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    assert bench.long_runs(str(tmp_path / "missing.json")) == []
    with open(os.path.join(os.path.dirname(__file__), "..", "benchmarks", "fleet_results_1200s.json"),
              encoding="utf-8") as fh:
        data = json.load(fh)
    rows = [r for r in data["rows"] if r["layout"] == "loop_spurs" and r["agvs"] == 2]
    for r in rows:
        r["window_orders_per_agv"] = 12.0 if r["method"] == "pibt" else 25.0
    path = tmp_path / "long.json"
    path.write_text(json.dumps({"duration": 1200.0, "seeds": 5, "rows": rows}))
    text = "\n".join(bench.long_runs(str(path)))
    assert text.startswith("## The protocol's runs: 1200 s, seeds 0..4")
    assert "| loop_spurs | 2 | field |" in text and "| loop_spurs | 2 | pibt |" in text
    assert "held 12.0 to 25.0 orders per AGV" in text and "below 20 in: loop_spurs N = 2 pibt (12.0)" in text
    assert "highest measured density" not in text



def test_a_benchmark_row_reports_the_orders_per_agv_its_window_held():
    # The protocol (docs/FLEET-BACKGROUND.md) asks for a window of at least 20 orders per AGV after the
    # warm-up: each row says the fewest any of its runs held, orders after the warm-up over N.
    from agv_graph_control.fleet.benchmark import bench_fleet, run_instance

    settings = FleetSettings(duration=160.0)
    row = bench_fleet(["loop_spurs"], [2], ["field"], 2, settings)[0]
    lay = FleetLayout("loop_spurs")
    runs = [run_instance(lay, "field", 2, seed, settings) for seed in (0, 1)]
    held = [r["throughput"] * (r["duration"] - r["warmup"]) / 2 for r in runs]
    assert row["window_orders_per_agv"] == pytest.approx(min(held))
    assert all(h == pytest.approx(round(h * 2) / 2) for h in held)  # whole orders, over 2 AGVs
    assert min(held) > 0, held


def test_bench_rows_say_which_runs_could_judge_a_deadlock():
    """A run shorter than the window W cannot show a deadlock: its row said 0 (helper B, 2026-12-17)."""
    from agv_graph_control.fleet.benchmark import deadlocks_text, summarize_runs

    def run(judged, deadlock=False):
        return {"layout": "star", "method": "pibt", "agvs": 3, "refused": None, "throughput": 0.0,
                "orders_completed": 0, "mean_order_time": None, "max_order_time": None, "max_wait": 117.6,
                "protective_stops": 0, "min_separation": 1.0, "collisions": 0, "deadlock": deadlock,
                "livelock": False, "warmup_reached": False, "duration": 130.0, "warmup": 65.0, "wall_time": 1.0,
                "liveness_judged": judged, "window": 140.0}

    short = summarize_runs([run(False), run(False)], None)
    assert short["liveness_judged"] == 0 and deadlocks_text(short) == "not judged (runs < W = 140 s)"
    mixed = summarize_runs([run(True, True), run(False)], None)
    assert deadlocks_text(mixed) == "1 (1 of 2 runs judged)"
    assert deadlocks_text(summarize_runs([run(True), run(True)], None)) == "0"


@pytest.mark.parametrize("method", ["pibt", "prioritized"])
def test_an_agv_without_an_order_moves_off_the_station_another_is_sent_to(method, tmp_path):
    """An orders file with fewer orders than AGVs: the AGV without one stood on the order's drop
    station for ever (0 of 1 orders in 1,000 s, deadlock and livelock flags; helper B, 2026-12-17)."""
    from agv_graph_control.fleet.simulator import simulate

    orders = tmp_path / "one.yaml"
    orders.write_text("orders:\n  - [dock_s2, dock_n3]\n")   # dock_n3: where the other AGV starts (seed 0)
    res = simulate("loop_spurs", method, 2, orders=str(orders), duration=200.0, seed=0)
    assert res.orders_completed == 1 and res.collisions == 0
    assert res.all_orders_completed_at is not None and res.all_orders_completed_at < 120.0
