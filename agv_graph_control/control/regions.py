"""Regions of a layout for several traffic supervisors: a partition that keeps each region connected.

Only the partition is built so far (issue 16: one supervisor per region and the hand-over
protocol are still open; `agv_graph_control.nodes.traffic` runs one region, the whole layout).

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
