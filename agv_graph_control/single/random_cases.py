"""Random connected guide-path graphs and random closed legal blocks (tests, benchmarks)."""

from __future__ import annotations

import numpy as np

from agv_graph_control.graph import GuidePathGraph


def random_graph(rng: np.random.Generator, n_vertices: int, extra_edges: int, parallel: int = 0,
                 loops: int = 0) -> GuidePathGraph:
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


def random_block(rng: np.random.Generator, graph: GuidePathGraph, max_len: int = 6,
                 tries: int = 200) -> list[str]:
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


def check_random_cases(n_pairs: int = 2000, seed: int = 0, starts: int = 2) -> dict:
    """Check G and the hybrid controller on random (graph, block) pairs; raise on a failure.

    For each pair: every edge's G-orbit is legal and ends in the block; ``starts`` hybrid runs
    from random positions give edge sequences equal to the G-iterates, without a Lyapunov
    increase. Also counts the pairs where the paper's literal bound ``j <= M_p`` leaves the
    least legal successor undefined for some edge (MATH.md E14).
    """
    from .graph_controller import GraphController, check_orbit
    from .hybrid_controller import HybridController
    from .simulate import simulate_single

    rng = np.random.default_rng(seed)
    out = {"pairs": 0, "literal_bound_undefined": 0, "orbits": 0, "hybrid_runs": 0}
    for _ in range(n_pairs):
        g = random_graph(rng, int(rng.integers(2, 10)), int(rng.integers(0, 6)),
                         parallel=int(rng.integers(0, 2)), loops=int(rng.integers(0, 2)))
        block = random_block(rng, g)
        G = GraphController(g, block)
        out["pairs"] += 1
        lv = G.partition.levels
        out["literal_bound_undefined"] += any(
            min(j for j, f in enumerate(lv[p - 1]) if g.share_vertex(e, f)) + 1 > len(lv[p])
            for p in range(1, len(lv)) for e in lv[p])
        for e in g.edges:
            check_orbit(G, e, 3)
            out["orbits"] += 1
        h = HybridController(g, block)
        for _ in range(starts):
            e = g.edge_names[int(rng.integers(len(g.edges)))]
            r = simulate_single(g, None, (e, float(rng.uniform(0, g.edges[e].length))),
                                controller=h)
            if not (r.match and r.lyapunov_increases == 0 and (r.realizes or G.M == 1)):
                raise AssertionError(f"hybrid run on block {block} from {e}: {r.edges} "
                                     f"!= {r.expected}")
            out["hybrid_runs"] += 1
    return out
