"""Fleet layouts: stations, one-way lanes, routing tables, girth, refusals (docs/fleet_design.md 1)."""

import math

import numpy as np
import pytest

from agv_graph_control.fleet.layout import FleetLayout
from agv_graph_control.graph import GraphError, graph_from_dict, load_graph


def ring_with_spurs(one_way=(), stations=None, side=4.0, spur=2.0):
    """A square ring a-b-c-d (sides ``side``) with a spur to a station off every corner."""
    data = {"vertices": {"a": [0, 0], "b": [side, 0], "c": [side, side], "d": [0, side],
                         "sa": [0, -spur], "sb": [side, -spur], "sc": [side, side + spur],
                         "sd": [0, side + spur]},
            "edges": {"ab": ["a", "b"], "bc": ["b", "c"], "cd": ["c", "d"], "da": ["d", "a"],
                      "pa": ["a", "sa"], "pb": ["b", "sb"], "pc": ["c", "sc"], "pd": ["d", "sd"]}}
    if one_way:
        data["one_way"] = list(one_way)
    if stations is not None:
        data["stations"] = list(stations)
    return graph_from_dict(data)


def test_stations_default_to_leaves_and_junctions_are_degree_three():
    lay = FleetLayout(ring_with_spurs())
    assert sorted(lay.station_names) == ["sa", "sb", "sc", "sd"]
    assert sorted(lay.vertex_names[v] for v in lay.junctions) == ["a", "b", "c", "d"]
    assert np.all(lay.station_edge >= 0)
    assert lay.is_spur.sum() == 4


def test_declared_stations_replace_the_leaves():
    lay = FleetLayout(ring_with_spurs(stations=["sa", "sc"]))
    assert lay.station_names == ("sa", "sc")
    assert lay.declared_stations


def test_unknown_declared_station_is_refused_by_the_loader():
    with pytest.raises(GraphError, match="unknown vertex 'nowhere'"):
        ring_with_spurs(stations=["nowhere"])
    with pytest.raises(GraphError, match="unknown edge 'zz'"):
        ring_with_spurs(one_way=["zz"])


def test_distances_and_next_hops_follow_shortest_routes():
    lay = FleetLayout(ring_with_spurs())
    sa, sc = (lay.graph.vertex_index(n) for n in ("sa", "sc"))
    assert lay.distance[sa, sc] == pytest.approx(2 + 8 + 2)
    path = lay.route(sa, sc)
    assert path[0] == sa and path[-1] == sc
    total = sum(lay.length[lay.arc_between(u, w) // 2] for u, w in zip(path[:-1], path[1:]))
    assert total == pytest.approx(lay.distance[sa, sc])
    e = lay.next_edge[sa, sc]
    assert lay.edge_names[e] == "pa"


def test_one_way_ring_makes_distances_asymmetric():
    lay = FleetLayout(ring_with_spurs(one_way=["ab", "bc", "cd", "da"]))
    a, b = lay.graph.vertex_index("a"), lay.graph.vertex_index("b")
    assert lay.distance[a, b] == pytest.approx(4.0)
    assert lay.distance[b, a] == pytest.approx(12.0)  # the long way round
    arc, src, dst, _ = lay.arcs()
    assert not np.any((arc % 2 == 1) & lay.one_way[arc // 2])


def test_open_rmf_one_direction_lane_is_one_way():
    data = {"levels": {"L1": {"vertices": [[0, 0, {"name": "p"}], [4, 0, {"name": "q"}],
                                           [4, 4, {"name": "r"}]],
                              "lanes": [[0, 1, {}], [1, 2, {}], [2, 1, {}], [2, 0, {}],
                                        [0, 2, {}]]}}}
    g = graph_from_dict(data)
    assert g.one_way == frozenset({"p-q"})


def test_girth_and_cycle_capacity():
    lay = FleetLayout(ring_with_spurs())
    assert lay.girth == pytest.approx(16.0)
    # Edge weights 4 - 2 (both ends junctions): the least cycle weighs 8, capacity 7.
    assert lay.cycle_capacity(1.0) == 7
    assert lay.cycle_capacity(2.0) == 0  # weights 2 - 2 = 0: no AGV on a cycle of waiting
    tree = FleetLayout("Y")
    assert math.isinf(tree.girth) and tree.cycle_capacity(0.1) is None
    demo = FleetLayout("demo")
    assert demo.girth == pytest.approx(3 + 3 + math.hypot(3, 3))


def test_fleet_limit_is_one_fewer_than_the_stations():
    lay = FleetLayout(ring_with_spurs())
    assert lay.limits(1.0).max_agvs == 3
    assert lay.refusal(3, 1.0) is None
    why = lay.refusal(4, 1.0)
    assert "1 to 3" in why and "free station" in why
    assert lay.refusal(0, 1.0) is not None


def test_refusals_name_the_reason():
    lay = FleetLayout(ring_with_spurs())
    assert "shorter than 2 delta = " in lay.refusal(2, 1.5)
    through = FleetLayout(ring_with_spurs(stations=["a", "sc"]))
    assert "not dead ends" in through.refusal(1, 1.0)
    one = FleetLayout(ring_with_spurs(stations=["sa"]))
    assert "at least 2 (list at least 2 vertices in its 'stations')" in one.refusal(1, 1.0)
    tree = FleetLayout(graph_from_dict({"vertices": {"a": [0, 0], "b": [4, 0]}, "edges": {"ab": ["a", "b"]}}))
    assert tree.refusal(1, 1.0) is None   # two leaves: two stations
    loop = FleetLayout(graph_from_dict({"vertices": {"a": [0, 0], "b": [4, 0], "c": [2, 3], "d": [2, 6]},
                                        "edges": {"ab": ["a", "b"], "bc": ["b", "c"], "ca": ["c", "a"],
                                                  "cd": ["c", "d"]}}))
    assert "(declare 'stations' or add dead-end spurs)" in loop.refusal(1, 1.0)
    data = {"vertices": {"a": [0, 0], "b": [4, 0], "sa": [0, -2], "sb": [4, -2]},
            "edges": {"ab": ["a", "b"], "pa": ["a", "sa"], "pb": ["b", "sb"]},
            "one_way": ["ab"]}
    lay = FleetLayout(graph_from_dict(data))
    assert "cannot be reached" in lay.refusal(1, 1.0)


def test_shipped_layouts_are_admitted():
    for name in ("warehouse", "loop_spurs", "demo"):
        lay = FleetLayout(load_graph(name))
        assert lay.limits(1.0).reasons == ()
        assert lay.limits(1.0).max_agvs == len(lay.stations) - 1


def test_station_index_refuses_a_non_station():
    lay = FleetLayout(ring_with_spurs())
    assert lay.station_names[lay.station_index("sb")] == "sb"
    with pytest.raises(ValueError, match="not a station"):
        lay.station_index("a")
