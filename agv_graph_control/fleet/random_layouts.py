"""Seeded random layouts of 10 to 300 edges for the fleet benchmark and the safety campaign.

Three families, each drawn in the plane with lengths in metres (the planar lengths of the
drawing), every station a dock at the end of a dead-end spur (a leaf):

* ``grid``: a warehouse grid of aisles (columns) and cross-aisles (levels), a few cross-aisle
  segments removed, docks on spurs off the aisle vertices;
* ``ring``: a ring with non-crossing chords and spurs pointing out of the ring;
* ``planar``: random points (kept apart), a spanning tree of their Delaunay triangulation plus
  random further Delaunay edges, docks on spurs into the widest free angle of a vertex.

Every layout is connected, has no two vertices closer than ``MIN_EDGE`` metres along an edge
and has exactly the requested number of edges.
"""

from __future__ import annotations

import math

import numpy as np

from agv_graph_control.graph import GuidePathGraph

#: The families of random layouts.
KINDS = ("grid", "ring", "planar")
#: Fewest and most edges of a random layout.
MIN_EDGES, MAX_EDGES = 10, 300
#: Shortest edge a random layout has (metres).
MIN_EDGE = 2.0
#: Length of a dock spur (metres), unless the neighbourhood is tighter.
SPUR_LENGTH = 3.0


def random_layout(seed: int, n_edges: int | None = None, kind: str | None = None) -> GuidePathGraph:
    """A seeded random layout.

    Parameters
    ----------
    seed : int
        Seed of the generator; the same seed, size and kind give the same layout.
    n_edges : int, optional
        Number of edges, in [10, 300]; default: drawn log-uniformly from that range.
    kind : {'grid', 'ring', 'planar'}, optional
        Family; default: drawn uniformly.

    Returns
    -------
    GuidePathGraph
        Named ``random-KIND-SEED-EDGES``; stations are its leaves.

    Raises
    ------
    ValueError
        ``n_edges`` outside [10, 300] or an unknown ``kind``.
    """
    rng = np.random.default_rng([int(seed), 15])
    if kind is None:
        kind = KINDS[int(rng.integers(len(KINDS)))]
    if kind not in KINDS:
        raise ValueError(f"unknown layout kind {kind!r}; choose one of {', '.join(KINDS)}")
    if n_edges is None:
        n_edges = int(round(math.exp(rng.uniform(math.log(MIN_EDGES), math.log(MAX_EDGES)))))
    n_edges = int(n_edges)
    if not MIN_EDGES <= n_edges <= MAX_EDGES:
        raise ValueError(f"n_edges={n_edges}: a random layout has {MIN_EDGES} to {MAX_EDGES} edges")
    vertices, edges = {"grid": _grid, "ring": _ring, "planar": _planar}[kind](rng, n_edges)
    return GuidePathGraph(vertices, edges, name=f"random-{kind}-{int(seed)}-{n_edges}")


def _spur_split(rng, n_edges: int, low: float, high: float) -> int:
    return max(2, int(round(n_edges * rng.uniform(low, high))))


def _grid(rng, n_edges: int):
    spurs = _spur_split(rng, n_edges, 0.2, 0.4)
    core = n_edges - spurs
    # Columns c and levels r with 2 c r - c - r close to (at least) the core count.
    best = None
    for c in range(2, 40):
        for r in range(2, 40):
            g = 2 * c * r - c - r
            if g < core or g - core > max(c - 1, 1) * (r - 2):
                continue
            score = abs(math.log(c / r)) + rng.uniform(0.0, 0.5)
            if best is None or score < best[0]:
                best = (score, c, r, g)
    if best is None:  # very small: a 2 x 2 grid plus spurs
        best = (0.0, 2, 2, 4)
    _, cols, levels, g = best
    dx = float(rng.uniform(5.0, 8.0))
    dy = float(rng.uniform(6.0, 12.0))
    vertices = {f"a{i}_{j}": (i * dx, j * dy) for i in range(cols) for j in range(levels)}
    edges = [(f"aisle{i}_{j}", f"a{i}_{j}", f"a{i}_{j + 1}") for i in range(cols)
             for j in range(levels - 1)]
    cross = [(f"cross{i}_{j}", f"a{i}_{j}", f"a{i + 1}_{j}") for j in range(levels)
             for i in range(cols - 1)]
    # Remove surplus cross-aisle segments of inner levels (the aisles keep the grid connected).
    surplus = g - core
    inner = [k for k, (_, a, _) in enumerate(cross) if a.split("_")[1] not in ("0", str(levels - 1))]
    drop = set(rng.permutation(inner)[:surplus].tolist()) if surplus > 0 else set()
    edges += [e for k, e in enumerate(cross) if k not in drop]
    spurs = n_edges - len(edges)
    slots = [(i, j, side) for i in range(cols) for j in range(levels) for side in (-1, 1)]
    order = rng.permutation(len(slots))
    placed = 0
    for k in order:
        if placed == spurs:
            break
        i, j, side = slots[k]
        x, y = vertices[f"a{i}_{j}"]
        # East/west of the aisle at interior levels; below/above the front/back cross-aisle.
        if 0 < j < levels - 1:
            xy = (x + side * min(SPUR_LENGTH, 0.4 * dx), y)
        elif j == 0:
            xy = (x + side * 0.3 * dx, y - SPUR_LENGTH) if side > 0 else (x, y - SPUR_LENGTH)
        else:
            xy = (x + side * 0.3 * dx, y + SPUR_LENGTH) if side > 0 else (x, y + SPUR_LENGTH)
        name = f"dock{i}_{j}_{'e' if side > 0 else 'w'}"
        vertices[name] = xy
        edges.append((f"spur{i}_{j}_{'e' if side > 0 else 'w'}", f"a{i}_{j}", name))
        placed += 1
    return vertices, edges


def _chords_cross(a: int, b: int, c: int, d: int) -> bool:
    """True when chords (a, b) and (c, d) of a convex polygon cross (share no end)."""
    if len({a, b, c, d}) < 4:
        return False
    a, b = min(a, b), max(a, b)
    return (a < c < b) != (a < d < b)


def _ring(rng, n_edges: int):
    spurs = _spur_split(rng, n_edges, 0.25, 0.45)
    rest = n_edges - spurs
    k = max(3, int(round(rest * rng.uniform(0.7, 0.9))))
    chords_wanted = max(0, rest - k)
    seg = float(rng.uniform(4.0, 9.0))
    radius = k * seg / (2.0 * math.pi)
    angles = 2.0 * math.pi * np.arange(k) / k
    vertices = {f"r{i}": (radius * math.cos(a), radius * math.sin(a)) for i, a in enumerate(angles)}
    edges = [(f"ring{i}", f"r{i}", f"r{(i + 1) % k}") for i in range(k)]
    chords: list[tuple[int, int]] = []
    for _ in range(50 * (chords_wanted + 1)):
        if len(chords) == chords_wanted:
            break
        a, b = (int(x) for x in rng.choice(k, 2, replace=False))
        if min((a - b) % k, (b - a) % k) < 2 or (a, b) in chords or (b, a) in chords:
            continue
        if any(_chords_cross(a, b, c, d) for c, d in chords):
            continue
        chords.append((a, b))
    edges += [(f"chord{n}", f"r{a}", f"r{b}") for n, (a, b) in enumerate(chords)]
    spurs = n_edges - len(edges)
    # Spurs point out of the ring, at most two per ring vertex (the second one tilted).
    slots = [(i, t) for t in (0, 1) for i in rng.permutation(k).tolist()]
    for n, (i, t) in enumerate(slots[:spurs]):
        a = angles[i] + (0.0 if t == 0 else 0.5 * 2.0 * math.pi / k)
        x, y = vertices[f"r{i}"]
        length = SPUR_LENGTH + t * 0.5 * seg
        name = f"dock{n}"
        vertices[name] = (x + length * math.cos(a), y + length * math.sin(a))
        edges.append((f"spur{n}", f"r{i}", name))
    return vertices, edges


def _planar(rng, n_edges: int):
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import minimum_spanning_tree
    from scipy.spatial import Delaunay

    spurs = _spur_split(rng, n_edges, 0.2, 0.35)
    core = n_edges - spurs
    n = max(4, int(round(core * rng.uniform(0.55, 0.75))) + 1)
    spacing = float(rng.uniform(5.0, 9.0))
    side = spacing * math.sqrt(n) * 1.3
    pts: list[tuple[float, float]] = []
    while len(pts) < n:  # dart throwing: no two points closer than the spacing
        p = rng.uniform(0.0, side, 2)
        if all(math.dist(p, q) >= spacing for q in pts):
            pts.append((float(p[0]), float(p[1])))
        else:
            side *= 1.002
    xy = np.array(pts)
    tri = Delaunay(xy)
    pairs = set()
    for s in tri.simplices:
        for u, v in ((s[0], s[1]), (s[1], s[2]), (s[0], s[2])):
            pairs.add((int(min(u, v)), int(max(u, v))))
    pairs = sorted(pairs)
    w = np.array([math.dist(xy[u], xy[v]) for u, v in pairs])
    mat = coo_matrix((w, ([u for u, _ in pairs], [v for _, v in pairs])), shape=(n, n))
    tree = minimum_spanning_tree(mat).tocoo()
    chosen = {(int(min(u, v)), int(max(u, v))) for u, v in zip(tree.row, tree.col)}
    others = [p for p in pairs if p not in chosen]
    extra = max(0, min(core - len(chosen), len(others)))
    for k in rng.permutation(len(others))[:extra]:
        chosen.add(others[int(k)])
    chosen = sorted(chosen)
    vertices = {f"p{i}": (float(x), float(y)) for i, (x, y) in enumerate(xy)}
    edges = [(f"lane{k}", f"p{u}", f"p{v}") for k, (u, v) in enumerate(chosen)]
    spurs = n_edges - len(edges)
    incident: dict[int, list[int]] = {i: [] for i in range(n)}
    for u, v in chosen:
        incident[u].append(v)
        incident[v].append(u)
    spur_angles: dict[int, list[float]] = {i: [] for i in range(n)}
    load = np.zeros(n, dtype=int)
    for s in range(spurs):
        # The least-loaded vertex gets the next spur (ties at random), into its widest gap.
        cand = np.flatnonzero(load == load.min())
        i = int(cand[int(rng.integers(len(cand)))])
        ang = sorted([math.atan2(*(xy[j] - xy[i])[::-1]) for j in incident[i]] + spur_angles[i])
        if ang:
            gaps = np.diff(ang + [ang[0] + 2.0 * math.pi])
            g = int(np.argmax(gaps))
            a = ang[g] + 0.5 * gaps[g]
            shortest = min(math.dist(xy[i], xy[j]) for j in incident[i])
        else:
            a, shortest = 0.0, spacing
        length = max(MIN_EDGE, min(SPUR_LENGTH, 0.4 * shortest))
        name = f"dock{s}"
        vertices[name] = (float(xy[i, 0] + length * math.cos(a)), float(xy[i, 1] + length * math.sin(a)))
        edges.append((f"spur{s}", f"p{i}", name))
        spur_angles[i].append(math.atan2(math.sin(a), math.cos(a)))
        load[i] += 1
    return vertices, edges


def with_one_way_lanes(graph: GuidePathGraph, seed: int,
                       fraction: float | None = None) -> GuidePathGraph:
    """The layout with a random part of its lanes declared one-way, every station still
    reaching every other.

    The declared directions are those of a seeded Robbins orientation
    (`fleet.orientation.depth_first_orientation`), which is strongly connected on the lanes
    that are not bridges; any part of it keeps every vertex reachable from every other, since
    the lanes left two-way can still be travelled as it orients them. Bridges (spurs) stay
    two-way. An edge declared against its drawing is redrawn from head to tail.

    Parameters
    ----------
    graph : GuidePathGraph
        A connected layout (`random_layout`).
    seed : int
        Seed of the orientation and of the choice of lanes.
    fraction : float, optional
        Share of the non-bridge lanes declared one-way, in [0, 1]; default: drawn uniformly
        from [0.2, 1].

    Returns
    -------
    GuidePathGraph
        Named ``NAME-oneway``, with the same vertices, lengths and stations.
    """
    from .layout import FleetLayout
    from .orientation import depth_first_orientation

    rng = np.random.default_rng([int(seed), 5050])
    if fraction is None:
        fraction = float(rng.uniform(0.2, 1.0))
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"fraction={fraction}: the share of one-way lanes must be in [0, 1]")
    layout = FleetLayout(graph)
    direction, bridge = depth_first_orientation(layout, seed=int(seed))
    chosen = ~bridge & (rng.random(layout.n_edges) < fraction)
    edges, one_way = [], []
    for e, name in enumerate(layout.edge_names):
        edge = graph.edges[name]
        tail, head, points = edge.tail, edge.head, list(edge.points[1:-1])
        if chosen[e]:
            one_way.append(name)
            if direction[e] < 0:
                tail, head, points = head, tail, points[::-1]
        edges.append({"name": name, "tail": tail, "head": head, "length": edge.length,
                      **({"points": points} if points else {})})
    out = GuidePathGraph(dict(graph.vertices), edges, name=f"{graph.name}-oneway")
    out.stations = tuple(getattr(graph, "stations", ()) or ())
    out.one_way = frozenset(one_way)
    return out
