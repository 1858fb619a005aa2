"""Planar embedding and along-graph distance, checked against an independent Dijkstra."""

import heapq
import math

import numpy as np
import pytest

from agv_graph_control.graph import GuidePathGraph, load_graph, ygraph


def _random_graph(rng, n):
    verts = {f"v{k}": tuple(rng.uniform(-5, 5, 2)) for k in range(n)}
    edges, k = [], 0
    for j in range(1, n):  # a random spanning tree keeps it connected
        edges.append((f"t{j}", f"v{int(rng.integers(j))}", f"v{j}", float(rng.uniform(0.2, 3))))
    for _ in range(int(rng.integers(0, n))):
        a, b = rng.choice(n, 2, replace=False)
        edges.append((f"x{k}", f"v{a}", f"v{b}", float(rng.uniform(0.2, 3))))
        k += 1
    return GuidePathGraph(verts, edges)


def _dijkstra_distance(g, p, q):
    """Insert p and q as vertices, then run a plain Dijkstra (independent of the module)."""
    adj = {v: [] for v in g.vertices}
    adj["P"], adj["Q"] = [], []
    for e in g.edges.values():
        cuts = [(0.0, e.tail), (e.length, e.head)]
        for tag, (en, d) in (("P", p), ("Q", q)):
            if en == e.name:
                cuts.append((d, tag))
        cuts.sort(key=lambda c: c[0])
        for (d0, u), (d1, w) in zip(cuts, cuts[1:]):
            adj[u].append((w, d1 - d0))
            adj[w].append((u, d1 - d0))
    dist, heap = {"P": 0.0}, [(0.0, "P")]
    while heap:
        d, u = heapq.heappop(heap)
        if u == "Q":
            return d
        if d > dist.get(u, math.inf):
            continue
        for w, c in adj[u]:
            if d + c < dist.get(w, math.inf):
                dist[w] = d + c
                heapq.heappush(heap, (d + c, w))
    return math.inf


def test_y_graph_distance_is_the_separation():
    g = ygraph()
    assert g.distance(("e1", 0.3), ("e2", 0.4)) == pytest.approx(0.7)
    assert g.distance(("e1", 0.3), ("e1", 0.9)) == pytest.approx(0.6)
    a = np.linspace(0, 1, 7)
    np.testing.assert_allclose(g.distance(("e3", a), ("e1", 0.25)), a + 0.25)
    np.testing.assert_allclose(g.distance(("e3", a), ("e3", 0.25)), np.abs(a - 0.25))


def test_distance_matches_dijkstra_on_random_graphs():
    rng = np.random.default_rng(7)
    for _ in range(40):
        g = _random_graph(rng, int(rng.integers(2, 9)))
        names = list(g.edges)
        ep = rng.choice(names, 12)
        eq = rng.choice(names, 12)
        dp = np.array([rng.uniform(0, g.edges[e].length) for e in ep])
        dq = np.array([rng.uniform(0, g.edges[e].length) for e in eq])
        got = g.distance((ep, dp), (eq, dq))
        want = [_dijkstra_distance(g, (a, c), (b, d)) for a, c, b, d in zip(ep, dp, eq, dq)]
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
        # symmetric, and integer edge indices give the same answer
        np.testing.assert_allclose(g.distance((eq, dq), (ep, dp)), got)
        np.testing.assert_allclose(g.distance((g.edge_index(ep), dp), (eq, dq)), got)


def test_parallel_edges_use_the_shorter():
    g = GuidePathGraph({"A": (0, 0), "B": (1, 0)}, [("long", "A", "B", 5.0), ("short", "A", "B", 1.0)])
    assert g.distance(("long", 2.5), ("long", 0.0)) == pytest.approx(2.5)
    assert g.distance(("long", 4.0), ("long", 0.0)) == pytest.approx(2.0)  # via B and 'short'
    assert g.vertex_distances()[0, 1] == pytest.approx(1.0)


def test_embedding_straight_and_polyline():
    g = load_graph("demo")
    np.testing.assert_allclose(g.position_xy("a", 0.0), g.vertices["hub"])
    np.testing.assert_allclose(g.position_xy("a", 3.0), g.vertices["north"])
    np.testing.assert_allclose(g.position_xy("a", [1.5, 0.75]), [[0, 1.5], [0, 0.75]])
    # 'spur_w' has length 2 and planar length 2: proportional embedding
    np.testing.assert_allclose(g.position_xy("spur_w", 1.0), [-4.0, 0.0])
    # 'bottom' is the polyline south -> (-1.8, -3.6) -> corner_sw, two legs of planar length
    e = g.edges["bottom"]
    leg = math.hypot(1.8, 0.6)
    assert e.length == pytest.approx(leg + math.hypot(1.2, 0.6))
    xy = g.position_xy("bottom", leg)
    np.testing.assert_allclose(xy, [-1.8, -3.6])
    out = g.position_xy(np.array([["a", "b"], ["c", "d"]]), 3.0)
    assert out.shape == (2, 2, 2)
    np.testing.assert_allclose(out[1, 1], g.vertices["west"])


def test_embedding_of_scaled_edge_is_proportional():
    g = GuidePathGraph({"A": (0, 0), "B": (2, 0)}, [("ab", "A", "B", 10.0)])
    np.testing.assert_allclose(g.position_xy("ab", [0.0, 2.5, 10.0]), [[0, 0], [0.5, 0], [2, 0]])
