"""The guide-path graph discretized at the separation delta, for the discrete peers (PIBT, prioritized).

Every vertex of the graph is a node; each edge of length l is cut into ``k = max(1, floor(l / delta))``
equal cells of length ``l / k >= delta`` (when ``l >= delta``), whose inner ends are nodes. Two AGVs
that stand on different nodes, or move along cells that share no node, are then at least the
shortest cell length apart along the graph: a path between them leaves each one's cell through one
of its end nodes and joins two distinct nodes, so it is at least one cell long. Where an edge is
shorter than delta its single cell is shorter too; `DeltaGraph.conflicts` then lists, for every
node, the other nodes closer than delta, which the peers treat as occupied together with it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agv_graph_control.graph import GuidePathGraph


@dataclass(frozen=True)
class DeltaGraph:
    """A graph discretized at delta.

    Attributes
    ----------
    graph : GuidePathGraph
        The continuous graph.
    delta : float
        The separation it was discretized at.
    node_edge, node_dist : ndarray, shape (n,)
        A position ``(edge index, distance from tail)`` of every node (a vertex node: on its first
        incident edge).
    node_vertex : ndarray of int, shape (n,)
        Vertex index of a vertex node, -1 for a node inside an edge. Nodes ``0 .. V-1`` are the
        vertices in the graph's vertex order.
    edge_nodes : tuple of ndarray
        For every edge, its nodes from tail to head (both end vertices included).
    neighbours : tuple of ndarray
        Adjacent nodes of every node (either direction).
    successors : tuple of ndarray
        The nodes an AGV at a node may move to next (one-way edges, ``graph.one_way``, only
        from tail to head).
    arc_length : dict
        ``(u, v) -> length`` of the cell between adjacent nodes (both orders).
    conflicts : tuple of ndarray
        For every node, the other nodes closer than delta along the graph (empty when every
        cell is at least delta long).
    """

    graph: GuidePathGraph
    delta: float
    node_edge: np.ndarray
    node_dist: np.ndarray
    node_vertex: np.ndarray
    edge_nodes: tuple
    neighbours: tuple
    successors: tuple
    arc_length: dict
    conflicts: tuple

    @property
    def n_nodes(self) -> int:
        """Number of nodes."""
        return int(self.node_edge.size)

    @property
    def min_cell(self) -> float:
        """Shortest cell length."""
        return float(min(self.arc_length.values()))

    @property
    def max_cell(self) -> float:
        """Longest cell length."""
        return float(max(self.arc_length.values()))

    def length(self, u: int, v: int) -> float:
        """Length of the cell between adjacent nodes ``u`` and ``v``."""
        return self.arc_length[(u, v)]

    def node_of_vertex(self, vertex: str) -> int:
        """The node of a graph vertex."""
        return self.graph.vertex_index(vertex)

    def position(self, node: int) -> tuple[int, float]:
        """``(edge index, distance from tail)`` of a node."""
        return int(self.node_edge[node]), float(self.node_dist[node])

    def cell_position(self, u: int, v: int, s: float) -> tuple[int, float]:
        """Position at distance ``s`` from node ``u`` along the cell ``u -> v``."""
        e, du, dv = self._cells[(u, v)]
        frac = min(max(s / self.arc_length[(u, v)], 0.0), 1.0)
        return e, du + frac * (dv - du)

    def _on_common_edge(self, u: int, v: int) -> tuple[int, float]:
        """The edge of cell ``u - v`` and the distance of ``u`` on it."""
        e, du, _ = self._cells[(u, v)]
        return e, du

    def cell(self, u: int, v: int) -> tuple[int, float, float]:
        """``(edge index, distance of u, distance of v)`` of the cell between adjacent nodes."""
        return self._cells[(u, v)]

    def locate(self, edge: int, dist: float) -> tuple[int, int, float]:
        """The cell holding a position: ``(tail-side node, head-side node, fraction from the first)``."""
        nodes = self.edge_nodes[int(edge)]
        cells = nodes.size - 1
        x = min(max(float(dist) / self.graph.lengths[int(edge)], 0.0), 1.0) * cells
        k = min(int(np.floor(x)), cells - 1)
        return int(nodes[k]), int(nodes[k + 1]), x - k

    def nearest_node(self, edge: int, dist: float) -> int:
        """The node nearest to a position."""
        u, v, f = self.locate(edge, dist)
        return u if f <= 0.5 else v

    def distances_to(self, node: int) -> np.ndarray:
        """Shortest distance along allowed moves from every node to ``node`` (cached)."""
        cache = self._dist_cache
        if node not in cache:
            from scipy.sparse.csgraph import dijkstra

            # Distances to a node are distances from it on the reversed moves.
            cache[node] = dijkstra(self._reverse, directed=True, indices=int(node))
        return cache[node]


def discretize(graph: GuidePathGraph, delta: float) -> DeltaGraph:
    """Discretize ``graph`` at ``delta`` (nodes every >= delta along each edge, vertices kept).

    Parameters
    ----------
    graph : GuidePathGraph
    delta : float
        Separation (> 0), in the graph's length unit.

    Returns
    -------
    DeltaGraph
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    delta = float(delta)
    if not delta > 0.0:
        raise ValueError(f"delta must be positive, got {delta}")
    n_vertices = len(graph.vertex_names)
    node_edge = [-1] * n_vertices
    node_dist = [0.0] * n_vertices
    for v, name in enumerate(graph.vertex_names):
        en = graph.edges_at(name)[0]
        e = graph.edge_index(en)
        node_edge[v] = int(e)
        node_dist[v] = 0.0 if graph.edges[en].tail == name else float(graph.lengths[e])
    node_vertex = list(range(n_vertices))
    edge_nodes = []
    arcs: dict[tuple[int, int], float] = {}
    moves: set[tuple[int, int]] = set()
    one_way = getattr(graph, "one_way", frozenset())
    cell_edge: dict[tuple[int, int], int] = {}
    cells: dict[tuple[int, int], tuple[int, float, float]] = {}
    for e, (length, t, h) in enumerate(zip(graph.lengths, graph.tail_index, graph.head_index)):
        k = max(1, int(np.floor(length / delta + 1e-9)))
        ids = [int(t)]
        for j in range(1, k):
            ids.append(len(node_edge))
            node_edge.append(e)
            node_dist.append(float(length) * j / k)
            node_vertex.append(-1)
        ids.append(int(h))
        edge_nodes.append(np.asarray(ids, dtype=int))
        cell = float(length) / k
        for j, (a, b) in enumerate(zip(ids[:-1], ids[1:])):
            # Parallel edges of one cell each share their end nodes: keep the shorter cell.
            if (a, b) not in arcs or arcs[(a, b)] > cell:
                arcs[(a, b)] = arcs[(b, a)] = cell
                cell_edge[(a, b)] = cell_edge[(b, a)] = e
                da, db = float(length) * j / k, float(length) * (j + 1) / k
                cells[(a, b)] = (e, da, db)
                cells[(b, a)] = (e, db, da)
            moves.add((a, b))
            if graph.edge_names[e] not in one_way:
                moves.add((b, a))
    n = len(node_edge)
    nbrs: list[list[int]] = [[] for _ in range(n)]
    succ: list[list[int]] = [[] for _ in range(n)]
    for a, b in arcs:
        nbrs[a].append(b)
    for a, b in moves:
        succ[a].append(b)
    rows = [a for a, _ in arcs]
    cols = [b for _, b in arcs]
    matrix = csr_matrix((list(arcs.values()), (rows, cols)), shape=(n, n))
    mv = sorted(moves)
    reverse = csr_matrix(([arcs[m] for m in mv], ([b for _, b in mv], [a for a, _ in mv])),
                         shape=(n, n))
    short = [key for key, length in arcs.items() if length < delta - 1e-9]
    conflicts: list[np.ndarray] = [np.zeros(0, dtype=int)] * n
    if short:
        near = sorted({a for a, _ in short})
        d = dijkstra(matrix, directed=False, indices=near, limit=delta)
        for row, a in enumerate(near):
            close = np.flatnonzero(d[row] < delta - 1e-9)
            conflicts[a] = close[close != a]
        # Symmetric: b is near a iff a is near b.
        sets = [set(c.tolist()) for c in conflicts]
        for a in near:
            for b in conflicts[a]:
                sets[int(b)].add(a)
        conflicts = [np.asarray(sorted(s), dtype=int) for s in sets]
    dg = DeltaGraph(graph=graph, delta=delta, node_edge=np.asarray(node_edge, dtype=int),
                    node_dist=np.asarray(node_dist, dtype=float),
                    node_vertex=np.asarray(node_vertex, dtype=int), edge_nodes=tuple(edge_nodes),
                    neighbours=tuple(np.asarray(sorted(x), dtype=int) for x in nbrs),
                    successors=tuple(np.asarray(sorted(x), dtype=int) for x in succ),
                    arc_length=arcs, conflicts=tuple(conflicts))
    object.__setattr__(dg, "_matrix", matrix)
    object.__setattr__(dg, "_reverse", reverse)
    object.__setattr__(dg, "_cell_edge", cell_edge)
    object.__setattr__(dg, "_cells", cells)
    object.__setattr__(dg, "_dist_cache", {})
    return dg
