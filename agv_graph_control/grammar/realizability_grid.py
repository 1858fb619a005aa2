"""An independent check of realizability: embedded cycles on a cubical grid of the configuration space.

The grid of mesh h = 1/m puts m points on each edge of the Y-graph (distances h, 2h,
..., 1) plus v0, so one AGV has 3 m + 1 positions. A grid configuration is a pair of
distinct positions; two are joined when one AGV moves to a neighbouring position
and the other stands still. Every such edge is a segment of the full configuration
space C (the standing AGV is a grid point, never strictly between the two positions
of the moving one), and two edges meet only at grid configurations, so a simple
cycle of this graph is an embedded closed curve in C, fins included. A word is
*found on the grid* when a simple cycle docks exactly its letters in order
(``grammar.symbols.docked_symbol`` at the vertices, the undocked vertices in
between ignored, a zone left never re-entered before the next letter).

:func:`find_cycle` is a depth-first search with a reachability bound; it proves
realizability of the words it finds, independently of the combinatorial theorem
of :mod:`grammar.realizability`.
"""

from __future__ import annotations

import heapq
from typing import NamedTuple, TYPE_CHECKING

import numpy as np

from .symbols import docked_symbol

if TYPE_CHECKING:
    from typing import Sequence


class Grid(NamedTuple):
    """The grid graph of C.

    Attributes
    ----------
    m : int
        Points per edge.
    configs : ndarray, shape (V, 4)
        (ix, a, iy, b) of each vertex.
    symbol : ndarray of int, shape (V,)
        Docked symbol of each vertex (-1: none).
    neighbours : list of list of int
    conflicts : dict
        For an edge (u, v), u < v, that crosses other edges at interior points: the set of
        those edges. A cycle may use at most one edge of a crossing pair.
    """

    m: int
    configs: np.ndarray
    symbol: np.ndarray
    neighbours: list
    conflicts: dict


def _positions(m: int):
    """(edge, distance) of the 3 m + 1 positions of one AGV; index 0 is v0."""
    pos = [(0, 0.0)]
    for i in (1, 2, 3):
        for s in range(1, m + 1):
            pos.append((i, s / m))
    return pos


def _position_neighbours(m: int):
    nb = {p: set() for p in range(3 * m + 1)}
    for i in range(3):
        first = 1 + i * m
        nb[0].add(first)
        nb[first].add(0)
        for s in range(m - 1):
            nb[first + s].add(first + s + 1)
            nb[first + s + 1].add(first + s)
    return nb


def _proper_crossing(p1, p2, p3, p4) -> bool:
    """True if segments p1p2 and p3p4 of the plane meet at a point interior to both."""
    def orient(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    d1, d2 = orient(p3, p4, p1), orient(p3, p4, p2)
    d3, d4 = orient(p1, p2, p3), orient(p1, p2, p4)
    eps = 1e-12
    return ((d1 > eps and d2 < -eps) or (d1 < -eps and d2 > eps)) and \
        ((d3 > eps and d4 < -eps) or (d3 < -eps and d4 > eps))


def _crossings(configs, neighbours) -> dict:
    """Pairs of edges that cross inside one cell D_ij or fin (both AGVs off v0 along the edge)."""
    by_cell = {}
    for u, nb in enumerate(neighbours):
        for v in nb:
            if u < v:
                cu, cv = configs[u], configs[v]
                # An edge lies in the closure of the cell (edge of x, edge of y) of its endpoints
                # off v0; straight in the (|x|, |y|) chart of that cell.
                ix = int(max(cu[0], cv[0]))
                iy = int(max(cu[2], cv[2]))
                by_cell.setdefault((ix, iy), []).append((u, v))
    conflicts = {}
    for edges in by_cell.values():
        diag = [e for e in edges
                if configs[e[0]][1] != configs[e[1]][1] and configs[e[0]][3] != configs[e[1]][3]]
        for e in diag:
            p1, p2 = configs[e[0]][[1, 3]], configs[e[1]][[1, 3]]
            for f in edges:
                if f == e:
                    continue
                if _proper_crossing(p1, p2, configs[f[0]][[1, 3]], configs[f[1]][[1, 3]]):
                    conflicts.setdefault(e, set()).add(f)
                    conflicts.setdefault(f, set()).add(e)
    return conflicts


def build_grid(m: int) -> Grid:
    """The grid graph with m points per edge (mesh 1/m)."""
    pos = _positions(m)
    pnb = _position_neighbours(m)
    index = {}
    configs = []
    for p in range(len(pos)):
        for q in range(len(pos)):
            if p != q:
                index[(p, q)] = len(configs)
                configs.append((pos[p][0], pos[p][1], pos[q][0], pos[q][1]))
    neighbours = [set() for _ in configs]
    for (p, q), v in index.items():
        for p2 in pnb[p]:
            if p2 != q:
                neighbours[v].add(index[(p2, q)])
        for q2 in pnb[q]:
            if q2 != p:
                neighbours[v].add(index[(p, q2)])
        # Both step at once along a grid square's diagonal; on one grid segment moving in
        # opposite directions would swap them (a collision), so that move is left out.
        for p2 in pnb[p]:
            for q2 in pnb[q]:
                if p2 == q2 or (p2 == q and q2 == p):
                    continue
                neighbours[v].add(index[(p2, q2)])
    # A double dock (both at stations) has one interior grid neighbour, the diagonal one; a
    # cycle through it needs a second way in, so each corner also gets the two "knight" edges
    # to (1 - h, 1 - 2h) and (1 - 2h, 1 - h) of its cell (m >= 3).
    if m >= 3:
        for i in (1, 2, 3):
            for j in (1, 2, 3):
                if i == j:
                    continue
                c = index[(i * m, j * m)]
                for ds in ((1, 2), (2, 1)):
                    w = index[(i * m - ds[0], j * m - ds[1])]
                    neighbours[c].add(w)
                    neighbours[w].add(c)
    configs = np.array(configs, dtype=float)
    neighbours = [sorted(nb) for nb in neighbours]
    conflicts = _crossings(configs, neighbours)
    symbol = docked_symbol(configs[:, 0].astype(int), configs[:, 1], configs[:, 2].astype(int), configs[:, 3],
                           tol=1e-9)
    return Grid(m, configs, np.asarray(symbol), neighbours, conflicts)


def docking_sequence(grid: Grid, cycle: Sequence[int]) -> tuple:
    """Docked symbols along a closed vertex sequence, undocked vertices dropped, repeats merged (cyclic)."""
    seq = [int(grid.symbol[v]) for v in cycle if grid.symbol[v] >= 0]
    out = [k for i, k in enumerate(seq) if i == 0 or k != seq[i - 1]]
    while len(out) > 1 and out[0] == out[-1]:
        out.pop()
    return tuple(out)


def is_simple_cycle(grid: Grid, cycle: Sequence[int]) -> bool:
    """True if the closed vertex sequence is an embedded curve of C.

    Consecutive vertices (cyclically) must be grid neighbours, no vertex may repeat, and no
    two of its edges may cross.
    """
    n = len(cycle)
    if n < 3 or len(set(cycle)) != n:
        return False
    if not all(cycle[(i + 1) % n] in grid.neighbours[cycle[i]] for i in range(n)):
        return False
    edges = {(min(u, v), max(u, v)) for u, v in zip(cycle, cycle[1:] + cycle[:1])}
    return not any(grid.conflicts.get(e, set()) & edges for e in edges)


def _segment(grid: Grid, source: int, here: int, target: int | None, goal: int | None,
             blocked: np.ndarray, used_edges: set, weight: np.ndarray):
    """Cheapest path from ``source`` (in zone ``here``) to the zone ``target`` (or the vertex ``goal``).

    The path may first walk inside zone ``here``, then only through undocked vertices, and it
    ends at its first vertex of the target zone (or at ``goal``). Dijkstra on (vertex, left
    the zone yet); returns the vertex list after ``source``, or None.
    """
    sym, nbs, conf = grid.symbol, grid.neighbours, grid.conflicts
    best = {(source, 0): 0.0}
    prev = {}
    heap = [(0.0, source, 0)]
    while heap:
        d, u, left = heapq.heappop(heap)
        if d > best.get((u, left), np.inf):
            continue
        for w in nbs[u]:
            e = (min(u, w), max(u, w))
            if e in conf and conf[e] & used_edges:
                continue
            s = sym[w]
            if goal is not None and w == goal:
                done = True
            elif blocked[w]:
                continue
            elif goal is None and s == target:
                done = True
            elif s < 0:
                done, nl = False, 1
            elif s == here and not left:
                done, nl = False, 0
            else:
                continue
            if done:
                path = [w]
                node = (u, left)
                while node != (source, 0):
                    path.append(node[0])
                    node = prev[node]
                return path[::-1]
            nd = d + weight[w]
            if nd < best.get((w, nl), np.inf):
                best[(w, nl)] = nd
                prev[(w, nl)] = (u, left)
                heapq.heappush(heap, (nd, w, nl))
    return None


def find_cycle(grid: Grid, letters: Sequence[int], attempts: int = 400,
               seed: int = 0) -> tuple[list[int] | None, int]:
    """A simple grid cycle docking ``letters`` in order, or None.

    Randomized segment search: each attempt draws random vertex weights, picks a start in
    the first letter's zone and joins the zones one after the other by cheapest paths that
    avoid the vertices used so far (and edges crossing the edges used so far), the last one
    back to the start. A returned cycle is checked with :func:`is_simple_cycle` and
    :func:`docking_sequence`, so it proves the word realizable; None proves nothing.

    Parameters
    ----------
    grid : Grid
    letters : sequence of int
        Symbol indices in time order.
    attempts : int
        Random restarts.
    seed : int

    Returns
    -------
    cycle : list of int or None
        Vertex indices, starting in the first letter's zone.
    attempts_used : int
    """
    letters = tuple(int(k) for k in letters)
    n = len(letters)
    rng = np.random.default_rng(seed)
    V = len(grid.symbol)
    starts = np.flatnonzero(grid.symbol == letters[0])
    for attempt in range(1, attempts + 1):
        weight = 1.0 + rng.exponential(1.0, V)
        start = int(rng.choice(starts))
        blocked = np.zeros(V, dtype=bool)
        blocked[start] = True
        cycle = [start]
        used_edges = set()
        ok = True
        for k in range(n):
            last = k == n - 1
            seg = _segment(grid, cycle[-1], letters[k], None if last else letters[k + 1],
                           start if last else None, blocked, used_edges, weight)
            if seg is None:
                ok = False
                break
            for u, w in zip([cycle[-1]] + seg[:-1], seg):
                used_edges.add((min(u, w), max(u, w)))
            blocked[seg] = True
            cycle.extend(seg)
        if not ok:
            continue
        cycle = cycle[:-1]
        if is_simple_cycle(grid, cycle) and _same_cyclic(docking_sequence(grid, cycle), letters):
            return cycle, attempt
    return None, attempts


def _same_cyclic(u, v) -> bool:
    """True if the sequences are equal up to rotation."""
    u, v = tuple(u), tuple(v)
    return len(u) == len(v) and any(u[i:] + u[:i] == v for i in range(len(u)))
