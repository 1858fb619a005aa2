"""Shipped fleet layouts, seeded random layouts and the delta-discretization of the discrete peers."""

import numpy as np
import pytest

from agv_graph_control.fleet.discrete import discretize
from agv_graph_control.fleet.random_layouts import KINDS, MIN_EDGE, random_layout
from agv_graph_control.graph import GuidePathGraph, load_graph


def leaves(graph):
    return [v for v in graph.vertices if graph.degree(v) == 1]


@pytest.mark.parametrize("name, edges, stations", [("warehouse", 94, 54), ("loop_spurs", 36, 16),
                                                   ("open_rmf_example", 6, 2)])
def test_shipped_layouts_load_by_name_with_docks_on_spurs(name, edges, stations):
    graph = load_graph(name)
    assert len(graph.edges) == edges
    docks = leaves(graph)
    assert len(docks) == stations
    # Every dock hangs off a junction of degree >= 3 (nobody's through path) in the two fleet layouts.
    if name != "open_rmf_example":
        for d in docks:
            (spur,) = graph.edges_at(d)
            assert graph.degree(graph.other_end(spur, d)) >= 3
        assert 2.0 <= graph.lengths.min() and graph.lengths.max() <= 30.0


def test_warehouse_aisles_are_6_m_segments_8_m_apart_and_loop_is_104_m():
    w = load_graph("warehouse")
    assert w.edges["aisle2_1"].length == pytest.approx(6.0)
    assert w.edges["front0"].length == pytest.approx(8.0)
    assert w.edges["spur3_2e"].length == pytest.approx(2.5)
    loop = load_graph("loop_spurs")
    ring = [e for e in loop.edges if not e.startswith("spur")]
    assert sum(loop.edges[e].length for e in ring) == pytest.approx(104.0)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("n_edges", [10, 11, 37, 150, 300])
def test_random_layout_has_exactly_the_edges_asked_for(kind, n_edges):
    graph = random_layout(3, n_edges, kind)
    assert isinstance(graph, GuidePathGraph)
    assert len(graph.edges) == n_edges
    assert graph.lengths.min() >= MIN_EDGE - 1e-9
    assert len(leaves(graph)) >= 2
    assert len(graph.components()) == 1
    assert graph.name == f"random-{kind}-3-{n_edges}"


def test_random_layouts_are_seeded_and_vary():
    a, b, c = random_layout(7), random_layout(7), random_layout(8)
    assert a.to_dict() == b.to_dict()
    assert a.to_dict() != c.to_dict()
    sizes = [len(random_layout(s).edges) for s in range(40)]
    assert min(sizes) >= 10 and max(sizes) <= 300 and len(set(sizes)) > 10
    kinds = {random_layout(s).name.split("-")[1] for s in range(40)}
    assert kinds == set(KINDS)


def test_random_layout_refuses_bad_size_and_kind():
    with pytest.raises(ValueError, match="10 to 300"):
        random_layout(0, 9)
    with pytest.raises(ValueError, match="unknown layout kind"):
        random_layout(0, 20, "tree")


def test_ring_chords_do_not_cross():
    from agv_graph_control.fleet.random_layouts import _chords_cross

    assert _chords_cross(0, 4, 2, 6) and not _chords_cross(0, 4, 5, 7) and not _chords_cross(0, 4, 4, 6)
    graph = random_layout(11, 120, "ring")
    k = sum(1 for e in graph.edges if e.startswith("ring"))
    chords = [(int(graph.edges[e].tail[1:]), int(graph.edges[e].head[1:]))
              for e in graph.edges if e.startswith("chord")]
    assert chords
    for i, (a, b) in enumerate(chords):
        assert min((a - b) % k, (b - a) % k) >= 2
        for c, d in chords[i + 1:]:
            assert not _chords_cross(a, b, c, d)


def test_discretization_cells_at_least_delta_and_vertices_kept():
    graph = load_graph("warehouse")
    dg = discretize(graph, 1.0)
    assert dg.min_cell >= 1.0
    assert dg.n_nodes == len(graph.vertices) + sum(int(np.floor(l)) - 1 for l in graph.lengths)
    for v, name in enumerate(graph.vertex_names):
        e, d = dg.position(v)
        assert graph.vertex_at(graph.edge_names[e], d) == name
    assert all(c.size == 0 for c in dg.conflicts)
    # Distances along the discretization equal the graph's at the vertices.
    D = graph.vertex_distances()
    to0 = dg.distances_to(0)
    np.testing.assert_allclose(to0[:len(graph.vertices)], D[:, 0])
    # An 8 m cross-aisle at delta 2.5 has three cells of 8/3 m.
    coarse = discretize(graph, 2.5)
    nodes = coarse.edge_nodes[graph.edge_index("front0")]
    assert nodes.size == 4
    assert coarse.length(nodes[0], nodes[1]) == pytest.approx(8 / 3)


def test_discretization_lists_nodes_closer_than_delta_as_conflicts():
    graph = GuidePathGraph({"a": (0, 0), "b": (1, 0), "c": (4, 0)}, [("ab", "a", "b"), ("bc", "b", "c")])
    dg = discretize(graph, 1.5)
    a, b = graph.vertex_index("a"), graph.vertex_index("b")
    assert b in dg.conflicts[a] and a in dg.conflicts[b]
    # The node inside bc (1.5 from b) is not closer than delta to b.
    inner = dg.edge_nodes[graph.edge_index("bc")][1]
    assert inner not in dg.conflicts[b]
    assert dg.length(b, inner) == pytest.approx(1.5)


def test_discretization_one_way_edges_move_forward_only():
    graph = GuidePathGraph({"a": (0, 0), "b": (3, 0), "c": (3, 3)},
                           [("ab", "a", "b"), ("bc", "b", "c"), ("ca", "c", "a")])
    graph.one_way = frozenset({"ab"})
    dg = discretize(graph, 1.0)
    a, b = graph.vertex_index("a"), graph.vertex_index("b")
    ab = dg.edge_nodes[graph.edge_index("ab")]
    assert ab[1] in dg.successors[a] and a not in dg.successors[ab[1]]
    assert a in dg.neighbours[ab[1]]
    # From b back to a the way is round by c: 3 + sqrt(18).
    assert dg.distances_to(a)[b] == pytest.approx(3 + np.sqrt(18))
    assert dg.distances_to(b)[a] == pytest.approx(3)


def test_locate_and_cell_position_agree():
    graph = load_graph("loop_spurs")
    dg = discretize(graph, 1.0)
    e = graph.edge_index("south0")  # 4.25 m: four cells of 1.0625 m
    u, v, f = dg.locate(e, 3.3)
    assert f == pytest.approx(3.3 / 1.0625 - 3)
    assert dg.cell_position(u, v, f * dg.length(u, v)) == (e, pytest.approx(3.3))
    assert dg.nearest_node(e, 3.3) == u and dg.nearest_node(e, 3.2) == u
    assert dg.nearest_node(e, 3.9) == v


@pytest.mark.parametrize("kind", KINDS)
def test_random_one_way_lanes_keep_every_station_reachable(kind):
    from agv_graph_control.fleet.layout import FleetLayout
    from agv_graph_control.fleet.random_layouts import with_one_way_lanes

    graph = random_layout(4, 40, kind)
    one_way = with_one_way_lanes(graph, 4, fraction=0.7)
    assert one_way.name == f"{graph.name}-oneway" and one_way.one_way
    assert one_way.lengths.sum() == pytest.approx(graph.lengths.sum())
    lay, two_way = FleetLayout(one_way), FleetLayout(graph)
    assert np.all(np.isfinite(lay.station_distances()))
    assert np.all(lay.station_distances() >= two_way.station_distances() - 1e-9)
    assert not any(two_way.is_spur[two_way.edge_names.index(e)] for e in one_way.one_way)
    assert with_one_way_lanes(graph, 4, fraction=0.0).one_way == frozenset()
    with pytest.raises(ValueError, match=r"must be in \[0, 1\]"):
        with_one_way_lanes(graph, 4, fraction=1.5)
