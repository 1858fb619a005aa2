"""A fleet layout: a guide-path graph seen as a transport network (docs/fleet_design.md section 1).

Directed arcs: arc ``2 e`` runs along edge ``e`` from its tail to its head, arc ``2 e + 1`` from
its head to its tail; a one-way edge has only its forward arc. Distances and routes are along
the graph on the allowed arcs (`scipy.sparse.csgraph`), so a one-way lane makes them asymmetric.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agv_graph_control.graph import GraphError, GuidePathGraph, load_graph


class LayoutError(ValueError):
    """A layout, or a fleet on it, is refused; the message says what is wrong and what is right."""


def route_from_predecessors(dist: np.ndarray, pred: np.ndarray, start: int, goal: int) -> list[int] | None:
    """The vertices from ``start`` to ``goal`` of a shortest-path tree (scipy's ``dijkstra`` from
    ``start`` with ``return_predecessors``), or None when ``goal`` is unreachable."""
    if not math.isfinite(dist[goal]):
        return None
    path = [int(goal)]
    while path[-1] != start:
        path.append(int(pred[path[-1]]))
    return path[::-1]


def least_directed_cycle(src, dst, weight, n_vertices: int) -> float:
    """Least total ``weight`` (>= 0 per arc) of a directed cycle of the arcs ``src -> dst``,
    which must form one strongly connected set (inf if empty).

    In a strongly connected digraph every cycle passes through a vertex with two arcs out (a
    cycle of single-out vertices has no arc leaving it, so it is the whole digraph); so one
    Dijkstra pass from the branching vertices, closed by the arcs into them, finds the least
    cycle. Used for the cycle capacity of a strongly connected set of reserved lanes
    (docs/fleet_design.md 4.3, condition 3; `fleet.zones`, docs/fleet_peers.md).
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    src = np.asarray(src, dtype=int)
    dst = np.asarray(dst, dtype=int)
    w = np.asarray(weight, dtype=float)
    if src.size == 0:
        return math.inf
    nv = int(n_vertices)
    out = np.bincount(src, minlength=nv)
    branch = np.flatnonzero(out >= 2)
    if branch.size == 0:
        return float(w.sum())  # a single directed cycle
    pair = src * nv + dst  # parallel arcs: keep the lightest
    order = np.lexsort((w, pair))
    first = np.ones(order.size, dtype=bool)
    first[1:] = pair[order][1:] != pair[order][:-1]
    keep = order[first]
    # Zero weights would read as "no arc" in a sparse matrix: shift them by a hair.
    mat = csr_matrix((np.maximum(w[keep], 1e-12), (src[keep], dst[keep])), shape=(nv, nv))
    dist = dijkstra(mat, directed=True, indices=branch)
    row = np.full(nv, -1)
    row[branch] = np.arange(branch.size)
    into = row[dst] >= 0  # arcs u -> s closing a cycle through a branch vertex s
    return float(np.min(dist[row[dst[into]], src[into]] + w[into], initial=math.inf))


@dataclass(frozen=True)
class FleetLimits:
    """Why a fleet of a given size is (or is not) admissible on a layout.

    Attributes
    ----------
    max_agvs : int
        The largest admissible fleet: one AGV fewer than there are stations (0 if refused).
    reasons : tuple of str
        Why the layout is refused for every fleet size (empty when it is admissible).
    """

    max_agvs: int
    reasons: tuple[str, ...]


class FleetLayout:
    """Stations, one-way lanes, junctions and routing tables of a guide-path graph.

    Parameters
    ----------
    graph : GuidePathGraph or str
        The graph, or anything `load_graph` accepts (a path, a bundled name, ``"Y"``).
        Declared stations are ``graph.stations``; without them the stations are the leaves.
        One-way edges are ``graph.one_way`` (travelled from tail to head).
    direction : array of int, shape (E,), optional
        Overrides the travel directions: +1 tail to head only, -1 head to tail only, 0 both
        (`fleet.orientation` computes one). Default: from ``graph.one_way``.

    Attributes
    ----------
    tail, head, length : ndarray, shape (E,)
        Edge ends (vertex indices) and lengths.
    one_way : ndarray of bool, shape (E,)
        Travelled from tail to head only (as declared by the graph).
    direction : ndarray of int, shape (E,)
        +1 tail to head only, -1 head to tail only, 0 both ways.
    degree : ndarray of int, shape (V,)
    stations : ndarray of int, shape (S,)
        Station vertices.
    station_edge : ndarray of int, shape (S,)
        The dead-end spur of each station (the edge at a station of degree 1), -1 elsewhere.
    junctions : ndarray of int
        Vertices of degree >= 3.
    distance : ndarray, shape (V, V)
        Shortest along-graph distance from vertex u to vertex w on allowed arcs (inf: unreachable).
    next_edge : ndarray of int, shape (V, V)
        First edge of a shortest route from u to w (-1 when u == w or w is unreachable).
    """

    def __init__(self, graph, direction=None):
        if not isinstance(graph, GuidePathGraph):
            graph = load_graph(graph)
        self.graph = graph
        self.name = graph.name or "layout"
        self.vertex_names = graph.vertex_names
        self.edge_names = graph.edge_names
        self.n_vertices = len(graph.vertex_names)
        self.n_edges = len(graph.edge_names)
        self.tail = graph.tail_index.copy()
        self.head = graph.head_index.copy()
        self.length = graph.lengths.copy()
        one_way = frozenset(getattr(graph, "one_way", ()) or ())
        self.one_way = np.array([n in one_way for n in graph.edge_names], dtype=bool)
        if direction is None:
            self.direction = self.one_way.astype(np.int8)
        else:
            self.direction = np.asarray(direction, dtype=np.int8).copy()
            if self.direction.shape != (len(graph.edge_names),) or \
                    np.any(np.abs(self.direction) > 1) or np.any(self.one_way & (self.direction != 1)):
                raise LayoutError("direction must give -1, 0 or +1 for every edge and keep the "
                                  "declared one-way edges forward")
        self.degree = np.bincount(np.concatenate([self.tail, self.head]),
                                  minlength=self.n_vertices)
        declared = tuple(getattr(graph, "stations", ()) or ())
        self.declared_stations = bool(declared)
        if declared:
            stations = [graph.vertex_index(s) for s in declared]
        else:
            stations = [int(v) for v in np.flatnonzero(self.degree == 1)]
        self.stations = np.array(stations, dtype=int)
        self.station_names = tuple(graph.vertex_names[v] for v in self.stations)
        self.station_of_vertex = np.full(self.n_vertices, -1, dtype=int)
        self.station_of_vertex[self.stations] = np.arange(len(self.stations))
        self.station_edge = np.array([self._spur(v) for v in self.stations], dtype=int)
        self.junctions = np.flatnonzero(self.degree >= 3)
        self.is_junction = self.degree >= 3
        self.is_spur = np.zeros(self.n_edges, dtype=bool)
        self.is_spur[self.station_edge[self.station_edge >= 0]] = True
        #: Every lane (edge that is no station's spur) one-way: the circulation, or drawn so.
        self.one_way_lanes = bool(np.all(self.direction[~self.is_spur] != 0))
        self._routing()
        self.girth = self.shortest_cycle(self.length)

    # ------------------------------------------------------------------ construction
    def _spur(self, v: int) -> int:
        if self.degree[v] != 1:
            return -1
        return int(np.flatnonzero((self.tail == v) | (self.head == v))[0])

    def arcs(self):
        """Allowed arcs as arrays ``(arc, source vertex, target vertex, length)``."""
        e = np.arange(self.n_edges)
        ok = self.direction >= 0
        fwd = (2 * e[ok], self.tail[ok], self.head[ok], self.length[ok])
        back = self.direction <= 0
        bwd = (2 * e[back] + 1, self.head[back], self.tail[back], self.length[back])
        return tuple(np.concatenate([f, b]) for f, b in zip(fwd, bwd))

    def _routing(self) -> None:
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import shortest_path

        arc, src, dst, ln = self.arcs()
        n = self.n_vertices
        # Parallel arcs: keep the shortest one per (source, target).
        order = np.lexsort((ln, dst, src))
        src, dst, ln, arc = src[order], dst[order], ln[order], arc[order]
        first = np.ones(len(src), dtype=bool)
        first[1:] = (src[1:] != src[:-1]) | (dst[1:] != dst[:-1])
        src, dst, ln, arc = src[first], dst[first], ln[first], arc[first]
        self.arc_of_pair = {(int(u), int(w)): int(a) for u, w, a in zip(src, dst, arc)}
        mat = csr_matrix((ln, (src, dst)), shape=(n, n))
        # Distances *to* every target: shortest paths on the reversed graph; its predecessor of
        # u (source w) is the vertex after u on a shortest route from u to w.
        dist_rev, pred_rev = shortest_path(mat.T.tocsr(), method="D", directed=True,
                                           return_predecessors=True)
        self.distance = dist_rev.T.copy()
        nxt = pred_rev.T  # nxt[u, w] = vertex after u towards w (-9999 if none)
        edge_of = np.full((n, n), -1, dtype=np.int64)
        edge_of[src, dst] = arc // 2
        ok = nxt >= 0
        self.next_vertex = np.where(ok, nxt, -1).astype(np.int64)
        rows = np.broadcast_to(np.arange(n)[:, None], (n, n))
        self.next_edge = np.where(ok, edge_of[rows, np.where(ok, nxt, 0)], -1)

    def shortest_cycle(self, weight) -> float:
        """Least total ``weight`` (>= 0 per edge) of a cycle of the undirected graph (inf: a tree).

        For every root s and every edge (u, w) not in the shortest-path tree of s,
        ``d(s, u) + l + d(s, w)`` is the length of a closed walk containing a cycle, and for s
        on a shortest cycle one of them is that cycle; parallel edges give ``l1 + l2``.
        """
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import shortest_path

        n = self.n_vertices
        weight = np.asarray(weight, dtype=float)
        best = math.inf
        pairs = {}
        for k, (u, w) in enumerate(zip(self.tail, self.head)):
            key = (min(u, w), max(u, w))
            if key in pairs:
                best = min(best, weight[k] + weight[pairs[key]])
                if weight[k] < weight[pairs[key]]:
                    pairs[key] = k
            else:
                pairs[key] = k
        keep = np.array(sorted(pairs.values()), dtype=int)
        if keep.size == 0:
            return best
        u, w, ln = self.tail[keep], self.head[keep], weight[keep]
        # Zero weights would read as "no edge" in a sparse matrix: shift them by a hair.
        mat = csr_matrix((np.maximum(ln, 1e-12), (u, w)), shape=(n, n))
        dist, pred = shortest_path(mat, method="D", directed=False, return_predecessors=True)
        tree = (pred[:, w] == u[None, :]) | (pred[:, u] == w[None, :])
        cand = dist[:, u] + ln[None, :] + dist[:, w]
        cand = np.where(tree | ~np.isfinite(cand), np.inf, cand)
        return float(min(best, cand.min(initial=math.inf)))

    def cycle_capacity(self, separation: float) -> int | None:
        """Most AGVs in flight whose routes may share a strongly connected set of reserved
        lanes (docs/fleet_design.md 4.3, condition 3): the largest integer below the least cycle
        weight with edge weights ``length / delta - (number of its ends that are junctions)``
        (>= 0 on an admitted layout, edges >= 2 delta); None for a tree (no bound needed)."""
        if not math.isfinite(self.girth):
            return None
        ends = self.is_junction[self.tail].astype(float) + self.is_junction[self.head]
        weight = np.maximum(self.length / separation - ends, 0.0)
        g = self.shortest_cycle(weight)
        return max(int(math.ceil(g - 1e-9)) - 1, 0)

    # ------------------------------------------------------------------ queries
    def route(self, u: int, w: int) -> list[int]:
        """Vertex sequence of a shortest route from vertex ``u`` to vertex ``w`` (both included)."""
        if not math.isfinite(self.distance[u, w]):
            raise LayoutError(f"vertex '{self.vertex_names[w]}' cannot be reached from "
                              f"'{self.vertex_names[u]}' along the allowed lanes")
        path = [int(u)]
        while path[-1] != w:
            path.append(int(self.next_vertex[path[-1], w]))
        return path

    def arc_between(self, u: int, w: int) -> int:
        """The (shortest) allowed arc from vertex ``u`` to the adjacent vertex ``w``."""
        return self.arc_of_pair[(int(u), int(w))]

    def may_evict(self, start: int, station: int, goal: int, separation: float, moving: bool) -> bool:
        """Whether an AGV docked at vertex ``start``, bound for ``goal``, may be sent to the free
        ``station`` to make room (docs/fleet_design.md 4.3): always, but on one-way lanes
        (`one_way_lanes`) while AGVs are ``moving`` only if the station lies on its way, up to
        its own spur and ``separation``: ``d(start, station) + d(station, goal) <= d(start, goal)
        + 2 l + separation``, l the length of the station's spur (0 without one). Off the way
        is, on one-way lanes, up to a lap of the cycle through the station.
        """
        if not (self.one_way_lanes and moving):
            return True
        spur = self.station_edge[self.station_of_vertex[station]]
        room = 2.0 * float(self.length[spur]) if spur >= 0 else 0.0
        via = float(self.distance[start, station] + self.distance[station, goal])
        return via <= float(self.distance[start, goal]) + room + float(separation)

    def station_distances(self) -> np.ndarray:
        """Along-graph distances between stations, shape (S, S)."""
        return self.distance[np.ix_(self.stations, self.stations)]

    def station_index(self, name: str) -> int:
        """Index (into `stations`) of the station called ``name``; `LayoutError` otherwise."""
        try:
            v = self.graph.vertex_index(str(name))
        except GraphError:
            v = -1
        if v < 0 or self.station_of_vertex[v] < 0:
            shown = ", ".join(self.station_names[:12])
            raise LayoutError(f"'{name}' is not a station of layout '{self.name}' (stations: "
                              f"{shown}{', ...' if len(self.station_names) > 12 else ''})")
        return int(self.station_of_vertex[v])

    def limits(self, separation: float) -> FleetLimits:
        """The fleet-size limit and the reasons that refuse the layout (docs/fleet_design.md 1.2).

        Parameters
        ----------
        separation : float
            The separation delta (> 0).
        """
        reasons = []
        s = len(self.stations)
        if s < 2:
            fix = ("list at least 2 vertices in its 'stations'" if self.declared_stations
                   else "declare 'stations' or add dead-end spurs")
            reasons.append(f"the layout has {s} station(s); transport orders need at least 2 ({fix})")
        short = np.flatnonzero(self.length < 2.0 * separation - 1e-9)
        if short.size:
            names = ", ".join(f"{self.edge_names[k]} ({self.length[k]:g})" for k in short[:6])
            ends = np.concatenate([self.tail[short], self.head[short]])
            waypoints = sorted({self.vertex_names[v] for v in ends if self.degree[v] == 2})
            hint = (f"; waypoints of degree 2 count too ({', '.join(waypoints[:6])}): join the edges "
                    "through them into one" if waypoints else "")
            reasons.append(f"edge(s) {names} are shorter than 2 delta = {2 * separation:g} (twice the "
                           f"separation {separation:g}): the fleet's lane following and junction regions "
                           "see at most one vertex within delta of an AGV (use a smaller --separation or "
                           f"longer edges{hint})")
        if s >= 2:
            d = self.station_distances()
            bad = np.argwhere(~np.isfinite(d))
            if bad.size:
                a, b = bad[0]
                reasons.append(f"station '{self.station_names[b]}' cannot be reached from "
                               f"'{self.station_names[a]}' along the allowed lanes; every "
                               "station must be reachable from every other")
        not_spur = [n for n, e in zip(self.station_names, self.station_edge) if e < 0]
        if not_spur:
            reasons.append(f"station(s) {', '.join(not_spur[:6])} are not dead ends (degree "
                           "1): an AGV docked there would block a through lane; put stations "
                           "on spurs")
        return FleetLimits(0 if reasons else max(s - 1, 0), tuple(reasons))

    def refusal(self, agvs: int, separation: float) -> str | None:
        """Why ``agvs`` AGVs at separation ``separation`` are refused here, or None."""
        lim = self.limits(separation)
        if lim.reasons:
            return f"layout '{self.name}' is refused: " + "; ".join(lim.reasons)
        if agvs < 1 or agvs > lim.max_agvs:
            sizes = "1" if lim.max_agvs == 1 else f"1 to {lim.max_agvs}"
            return (f"{agvs} AGVs on layout '{self.name}': the fleet size must be {sizes} (one "
                    f"fewer than its {len(self.stations)} stations, so that a docked AGV can "
                    "always be sent to a free station)")
        return None

    def __repr__(self) -> str:
        return (f"FleetLayout({self.name!r}, {self.n_vertices} vertices, {self.n_edges} edges, "
                f"{len(self.stations)} stations, {len(self.junctions)} junctions)")
