"""A one-way orientation of a layout's cycles: circulation instead of head-on meetings.

On a two-way lane two AGVs that travel in opposite directions must never be on it at once,
so a fleet that reserves routes waits for every such conflict (docs/fleet_design.md 4.3). Robbins'
theorem: the edges of a 2-edge-connected graph can be oriented so that every vertex reaches
every other; a depth-first search gives one (tree edges away from the root, the others
towards it). Bridges (spurs, dead-end corridors) keep both directions. The orientation is then
improved by a deterministic local search that flips single edges while the mean directed
distance between stations decreases and every station still reaches every other.
"""

from __future__ import annotations

import math

import numpy as np

from .layout import FleetLayout

#: Budget of the local search: about this many (station, edge) visits of Dijkstra in total.
SEARCH_WORK = 4_000_000
#: Fewest and most evaluations of the local search.
MIN_EVALUATIONS, MAX_EVALUATIONS = 20, 600


def depth_first_orientation(layout: FleetLayout, root: int = 0, seed: int | None = None):
    """Robbins orientation and bridges from one iterative depth-first search.

    ``seed`` shuffles the order in which each vertex's edges are explored (None: edge order).

    Returns
    -------
    direction : ndarray of int8, shape (E,)
        +1 / -1 for the oriented edges (tail to head / head to tail), 0 for bridges; declared
        one-way edges keep +1.
    bridge : ndarray of bool, shape (E,)
    """
    n, m = layout.n_vertices, layout.n_edges
    adj: list[list[tuple[int, int]]] = [[] for _ in range(n)]
    for e, (u, w) in enumerate(zip(layout.tail, layout.head)):
        adj[u].append((w, e))
        adj[w].append((u, e))
    if seed is not None:
        rng = np.random.default_rng(seed)
        adj = [[a[k] for k in rng.permutation(len(a))] for a in adj]
    disc = np.full(n, -1, dtype=int)
    low = np.zeros(n, dtype=int)
    parent_edge = np.full(n, -1, dtype=int)
    direction = np.zeros(m, dtype=np.int8)
    bridge = np.zeros(m, dtype=bool)
    clock = 0
    for start in [root] + list(range(n)):
        if disc[start] >= 0:
            continue
        disc[start] = low[start] = clock
        clock += 1
        stack = [(start, 0)]
        while stack:
            u, k = stack[-1]
            if k < len(adj[u]):
                stack[-1] = (u, k + 1)
                w, e = adj[u][k]
                if e == parent_edge[u]:
                    continue
                if disc[w] < 0:
                    direction[e] = 1 if layout.tail[e] == u else -1
                    parent_edge[w] = e
                    disc[w] = low[w] = clock
                    clock += 1
                    stack.append((w, 0))
                elif disc[w] < disc[u]:
                    direction[e] = 1 if layout.tail[e] == u else -1
                    low[u] = min(low[u], disc[w])
            else:
                stack.pop()
                if stack:
                    p = stack[-1][0]
                    low[p] = min(low[p], low[u])
                    if low[u] > disc[p]:
                        bridge[parent_edge[u]] = True
    direction[bridge] = 0
    direction[layout.one_way] = 1
    return direction, bridge


def station_cost(layout: FleetLayout, direction) -> float:
    """Mean directed along-graph distance between distinct stations (inf if one is unreachable)."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    fwd, back = direction >= 0, direction <= 0
    src = np.concatenate([layout.tail[fwd], layout.head[back]])
    dst = np.concatenate([layout.head[fwd], layout.tail[back]])
    ln = np.concatenate([layout.length[fwd], layout.length[back]])
    n = layout.n_vertices
    mat = csr_matrix((ln, (src, dst)), shape=(n, n))
    d = dijkstra(mat, directed=True, indices=layout.stations)[:, layout.stations]
    s = len(layout.stations)
    if s < 2:
        return 0.0
    off = d[~np.eye(s, dtype=bool)]
    return float(off.mean()) if np.all(np.isfinite(off)) else math.inf


def orient(layout: FleetLayout):
    """A strongly connected one-way orientation of the layout's cycles, locally optimized.

    Returns
    -------
    direction : ndarray of int8 or None
        None when there is nothing to orient (a tree) or no orientation keeps every station
        reachable from every other.
    cost, two_way_cost : float
        Mean station-to-station distance with the orientation and with every lane two-way.
    """
    two_way = station_cost(layout, layout.direction)
    direction, bridge = depth_first_orientation(layout)
    free = np.flatnonzero(~bridge & ~layout.one_way)
    if free.size == 0:
        return None, two_way, two_way
    work = max(len(layout.stations), 1) * max(layout.n_edges, 1)
    budget = int(min(MAX_EVALUATIONS, max(MIN_EVALUATIONS, SEARCH_WORK // work)))
    # Depth-first searches from seeded roots and edge orders: keep the best (a third of the
    # budget), then flip single edges.
    cost = station_cost(layout, direction)
    for seed in range(max(budget // 3, 1)):
        root = int(layout.junctions[seed % len(layout.junctions)]) if len(layout.junctions) else 0
        cand, _ = depth_first_orientation(layout, root=root, seed=seed)
        c = station_cost(layout, cand)
        budget -= 1
        if c < cost:
            direction, cost = cand, c
    if not math.isfinite(cost):
        return None, math.inf, two_way
    # Local search: reverse the directed cycle closed by an edge and the shortest way back
    # (reversing a directed cycle keeps every vertex reachable from every other).
    improved = True
    while improved and budget > 0:
        improved = False
        for e in free:
            if budget <= 0:
                break
            cycle = _cycle_through(layout, direction, int(e))
            if cycle is None:
                continue
            budget -= 1
            direction[cycle] = -direction[cycle]
            c = station_cost(layout, direction)
            if c < cost - 1e-9:
                cost, improved = c, True
            else:
                direction[cycle] = -direction[cycle]
    return direction, cost, two_way


def _cycle_through(layout: FleetLayout, direction, e: int):
    """Edges of the directed cycle made of edge ``e`` and a shortest way back on edges that are
    not declared one-way (None if none)."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    if direction[e] == 0:
        return None
    u, v = (layout.tail[e], layout.head[e]) if direction[e] > 0 else (layout.head[e], layout.tail[e])
    # The way back avoids the declared one-way edges: the cycle is reversed, and they must
    # keep their direction.
    free = ~np.asarray(layout.one_way, dtype=bool)
    fwd, back = (direction > 0) & free, (direction < 0) & free
    idx = np.arange(layout.n_edges)
    keep_f, keep_b = fwd & (idx != e), back & (idx != e)
    src = np.concatenate([layout.tail[keep_f], layout.head[keep_b]])
    dst = np.concatenate([layout.head[keep_f], layout.tail[keep_b]])
    eid = np.concatenate([idx[keep_f], idx[keep_b]])
    n = layout.n_vertices
    mat = csr_matrix((layout.length[eid], (src, dst)), shape=(n, n))
    dist, pred = dijkstra(mat, directed=True, indices=int(v), return_predecessors=True)
    if not math.isfinite(dist[u]):
        return None
    pair = {(int(a), int(b)): int(k) for a, b, k in zip(src, dst, eid)}
    out, w = [e], int(u)
    while w != v:
        p = int(pred[w])
        out.append(pair[(p, w)])
        w = p
    return np.array(out, dtype=int)
