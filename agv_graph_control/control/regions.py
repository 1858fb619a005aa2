"""Regions of a layout for several traffic supervisors: a partition that keeps each region connected.

The region supervisors (`agv_graph_control.control.region_control`, the ``traffic`` node
with ``regions`` > 1) take their partition from here: computed (`partition`) or given in
the config (`explicit_partition`, every vertex named in exactly one region).

`partition` picks ``k`` seed junctions by farthest-point sampling on the along-graph distance
(both directions allowed: a region is a set of places, not of routes) and gives every vertex to
its nearest seed (a graph Voronoi partition by one multi-source Dijkstra). Each vertex's
shortest path to its seed runs through vertices of the same region (their predecessors share
the source), so every region is connected. An edge belongs to the region of its tail; an edge
whose ends lie in two regions is a *border* edge, where a hand-over would happen.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Partition:
    """Regions of a layout.

    Attributes
    ----------
    seeds : ndarray of int
        The seed vertex of each region.
    vertex_region : ndarray of int, shape (V,)
    edge_region : ndarray of int, shape (E,)
        The region of each edge's tail.
    border : ndarray of bool, shape (E,)
        Edges whose ends are in different regions.
    """

    seeds: np.ndarray
    vertex_region: np.ndarray
    edge_region: np.ndarray
    border: np.ndarray

    @property
    def k(self) -> int:
        return len(self.seeds)


def partition(layout, k: int) -> Partition:
    """``k`` connected regions of ``layout`` (a `FleetLayout`); `ValueError` if ``k`` is not in
    ``[1, number of junctions]`` (at least 1 vertex when the layout has no junction)."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    lay = layout
    cand = lay.junctions if len(lay.junctions) else np.arange(lay.n_vertices)
    if not 1 <= int(k) <= len(cand):
        raise ValueError(f"{k} regions: give 1 to {len(cand)} (the layout has {len(lay.junctions)} "
                         "junctions; each region is seeded at one)")
    n = lay.n_vertices
    w = np.concatenate([lay.length, lay.length])
    mat = csr_matrix((w, (np.concatenate([lay.tail, lay.head]), np.concatenate([lay.head, lay.tail]))),
                     shape=(n, n))
    d = dijkstra(mat, directed=False, indices=cand)
    seeds = [int(cand[0])]
    nearest = d[0].copy()
    for _ in range(int(k) - 1):
        j = int(np.argmax(np.where(np.isfinite(nearest[cand]), nearest[cand], -1.0)))
        seeds.append(int(cand[j]))
        nearest = np.minimum(nearest, d[j])
    _, _, sources = dijkstra(mat, directed=False, indices=seeds, min_only=True, return_predecessors=True)
    index = {s: r for r, s in enumerate(seeds)}
    vertex_region = np.array([index.get(int(s), -1) for s in sources], dtype=int)
    edge_region = vertex_region[lay.tail]
    border = vertex_region[lay.tail] != vertex_region[lay.head]
    return Partition(np.array(seeds, dtype=int), vertex_region, edge_region, border)


def _connected(lay, verts: set) -> bool:
    """True if ``verts`` is connected by edges with both ends in it (directions ignored)."""
    if not verts:
        return False
    adj: dict = {v: [] for v in verts}
    for a, b in zip(lay.tail.tolist(), lay.head.tolist()):
        if a in verts and b in verts:
            adj[a].append(b)
            adj[b].append(a)
    start = next(iter(verts))
    seen, todo = {start}, [start]
    while todo:
        for w in adj[todo.pop()]:
            if w not in seen:
                seen.add(w)
                todo.append(w)
    return seen == verts


def explicit_partition(layout, groups) -> Partition:
    """The partition given as ``groups``: one list of vertex names per region.

    Raises
    ------
    ValueError
        A name that is no vertex, a vertex in two regions or in none, an empty or a
        disconnected region (the message names it and says what would be right).
    """
    lay = layout
    names = list(lay.vertex_names)
    index = {n: k for k, n in enumerate(names)}
    vertex_region = np.full(lay.n_vertices, -1, dtype=int)
    if not isinstance(groups, (list, tuple)) or not groups:
        raise ValueError("an explicit partition is a list of regions, each a list of vertex names")
    for r, g in enumerate(groups):
        if not isinstance(g, (list, tuple)) or not g:
            raise ValueError(f"region {r}: give a non-empty list of vertex names")
        for n in g:
            v = index.get(str(n))
            if v is None:
                import difflib

                near = difflib.get_close_matches(str(n), names, n=1)
                raise ValueError(f"region {r}: {n!r} is not a vertex of the layout"
                                 f"{f' (did you mean {near[0]!r}?)' if near else ''}")
            if vertex_region[v] >= 0:
                raise ValueError(f"vertex {n!r} is in regions {vertex_region[v]} and {r}: give each "
                                 "vertex to exactly one region")
            vertex_region[v] = r
    missing = [names[v] for v in np.flatnonzero(vertex_region < 0)]
    if missing:
        raise ValueError(f"{len(missing)} vertices in no region (e.g. {', '.join(missing[:5])}): every "
                         "vertex belongs to exactly one region")
    for r in range(len(groups)):
        verts = set(np.flatnonzero(vertex_region == r).tolist())
        if not _connected(lay, verts):
            raise ValueError(f"region {r} is not connected: give each region a connected set of vertices")
    seeds = []
    for r in range(len(groups)):
        verts = np.flatnonzero(vertex_region == r)
        junc = [int(v) for v in lay.junctions if vertex_region[v] == r]
        seeds.append(junc[0] if junc else int(verts[0]))
    edge_region = vertex_region[lay.tail]
    border = vertex_region[lay.tail] != vertex_region[lay.head]
    return Partition(np.array(seeds, dtype=int), vertex_region, edge_region, border)


def location_region(p: Partition, layout, edge: int, position: float) -> int:
    """The region an AGV at ``position`` on ``edge`` is in: that of the nearer end of its edge."""
    e = int(edge)
    v = layout.tail[e] if position <= 0.5 * float(layout.length[e]) else layout.head[e]
    return int(p.vertex_region[v])
