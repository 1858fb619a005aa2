"""Random connected guide-path graphs and random closed legal blocks (tests, benchmarks)."""

from __future__ import annotations

import numpy as np

from agv_graph_control.graph import GuidePathGraph


def random_graph(rng, n_vertices, extra_edges, parallel=0, loops=0):
    """A connected random graph: a spanning tree plus extra, parallel and homoclinic edges."""
    verts = {f"v{k}": tuple(np.round(rng.uniform(-5, 5, 2), 3)) for k in range(n_vertices)}
    edges = []
    for j in range(1, n_vertices):
        edges.append((f"t{j}", f"v{int(rng.integers(j))}", f"v{j}", float(rng.uniform(0.3, 3))))
    for k in range(extra_edges):
        a, b = rng.choice(n_vertices, 2, replace=False)
        edges.append((f"x{k}", f"v{a}", f"v{b}", float(rng.uniform(0.3, 3))))
    for k in range(parallel):
        _, a, b, _ = edges[int(rng.integers(len(edges)))]
        edges.append((f"p{k}", b, a, float(rng.uniform(0.3, 3))))
    for k in range(loops):
        v = f"v{int(rng.integers(n_vertices))}"
        edges.append((f"L{k}", v, v, float(rng.uniform(1, 4))))
    return GuidePathGraph(verts, edges)


def random_block(rng, graph, max_len=6, tries=200):
    """A random closed legal cycle (consecutive letters distinct and sharing a vertex)."""
    names = list(graph.edges)
    for _ in range(tries):
        m = int(rng.integers(1, max_len + 1))
        seq = [names[int(rng.integers(len(names)))]]
        ok = True
        for _ in range(m - 1):
            e = graph.edges[seq[-1]]
            cands = [f for v in (e.tail, e.head) for f in graph.edges_at(v) if f != seq[-1]]
            if not cands:
                ok = False
                break
            seq.append(cands[int(rng.integers(len(cands)))])
        if not ok:
            continue
        if m == 1 or (seq[-1] != seq[0] and graph.share_vertex(seq[-1], seq[0])):
            return seq
    return [names[0]]
