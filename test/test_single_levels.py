"""Level partition, least legal successor (E14), G on (edge, phase) (E16), random orbits."""

import numpy as np
import pytest

from agv_graph_control.single.random_cases import random_block, random_graph
from agv_graph_control.graph import GuidePathGraph, load_graph, ygraph
from agv_graph_control.single import (BlockError, GraphController, block_tail_start, is_excursion,
                                      least_legal_successor, level_partition)
from agv_graph_control.single.graph_controller import check_orbit


def star_with_pendant():
    # E14: star a=(0,1), b=(0,2), c=(0,3) with pendant d=(3,4), block a b c
    return GuidePathGraph({str(k): (float(k), float(k % 2)) for k in range(5)},
                          [("a", "0", "1"), ("b", "0", "2"), ("c", "0", "3"), ("d", "3", "4")])


def test_e14_corrected_bound():
    g = star_with_pendant()
    part = level_partition(g, ["a", "b", "c"])
    assert part.levels == (("a", "b", "c"), ("d",))
    # the only legal successor of d has index 2 (0-based) in E^0: beyond the printed bound
    # j <= M_1 = 1, within the corrected j <= M_0 = 3
    assert least_legal_successor(g, part, "d") == 2
    G = GraphController(g, "a,b,c")
    assert G.edge_orbit("d", 6) == ["d", "c", "a", "b", "c", "a"]


def test_e16_repeated_edge_realized_with_phase():
    G = GraphController(ygraph(), "e1,e2,e1,e3")
    assert G.partition.levels == (("e1", "e2", "e3"),)
    assert G.edge_orbit("e2", 9) == ["e2", "e1", "e3", "e1", "e2", "e1", "e3", "e1", "e2"]
    assert [s.phase for s in G.orbit("e2", 5)] == [1, 2, 3, 0, 1]
    assert G.edge_orbit("e1", 5) == ["e1", "e2", "e1", "e3", "e1"]


def test_level_zero_maps_to_next_phase_and_level_one_enters_at_least_phase():
    g = load_graph("demo")
    G = GraphController(g, "spur_n,top,right,spur_e,b,a")
    assert G.partition.levels[1] == ("c", "d", "diag")
    # c meets b (phase 4) and a (phase 5) at the hub: the least phase is 4
    assert tuple(G.successor(G.initial_state("c"))) == ("b", 4)
    # diag meets top (phase 1), right (2), b (4), a (5): least is top
    assert tuple(G.successor(G.initial_state("diag"))) == ("top", 1)
    assert G.edge_orbit("spur_w", 4) == ["spur_w", "d", "b", "a"]


def test_unreachable_part_reported():
    g = GuidePathGraph({"A": (0, 0), "B": (1, 0), "C": (5, 0), "D": (6, 0)},
                       [("ab", "A", "B"), ("cd", "C", "D")], allow_disconnected=True)
    G = GraphController(g, "ab")
    assert G.unreachable == ("cd",)
    with pytest.raises(BlockError, match=r"edge 'cd' is in the part of the graph from which the "
                                         r"block cannot be reached \(edges cd\)"):
        G.initial_state("cd")


def test_random_graphs_orbits_legal_and_end_in_block():
    rng = np.random.default_rng(20240611)
    cases = 0
    for _ in range(300):
        g = random_graph(rng, int(rng.integers(2, 9)), int(rng.integers(0, 5)),
                         parallel=int(rng.integers(0, 2)), loops=int(rng.integers(0, 2)))
        block = random_block(rng, g)
        G = GraphController(g, block)
        assert set(e for lv in G.partition.levels for e in lv) == set(g.edges)
        for e in g.edges:
            seq = check_orbit(G, e, extra_cycles=3)
            assert is_excursion(g, seq)
            t = block_tail_start(seq, G.block)
            assert t is not None and t <= G.level(e)
            # after as many steps as its level, the orbit stays on level 0
            assert all(G.level(x) == 0 for x in seq[G.level(e):])
            assert all(G.level(x) == max(G.level(e) - k, 0) for k, x in enumerate(seq))
            cases += 1
    assert cases > 1000
