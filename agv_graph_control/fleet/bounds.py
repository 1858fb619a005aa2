"""Upper bounds on the throughput of a fleet, and a lower bound on each order's time.

A closed system of N AGVs at speed <= v (acceleration <= a, optional), separation delta, dwell tau
at the pick and at the drop station, orders (pick, drop) drawn from a distribution over station
pairs (default: uniform over ordered pairs of distinct stations). Three relaxations, each a valid
bound on the long-run completed orders per unit time lambda of any controller:

* **No interaction**: each order keeps one AGV busy for at least ``T(d(pick, drop)) + 2 tau``
  (``T(d)`` the rest-to-rest travel time: ``d / v``, plus the acceleration overhead), so
  ``lambda <= N / E[T(d) + 2 tau]``.
* **Stations**: a station holds one AGV at a time, for tau per visit, and the next AGV reaches
  the station point at least ``delta / v`` after the last one left (it was >= delta away), so
  each visit takes ``tau + delta / v`` of the station's time and
  ``lambda * max_s (P(pick = s) + P(drop = s)) * (tau + delta / v) <= 1``.
* **Flow**: a multicommodity flow LP (``scipy.optimize.linprog``): loaded flow from each pick
  station (one commodity per pick station, its demand ``lambda p(s, t)`` at each drop t) and one
  commodity of empty trips (supply ``lambda P(drop = s)``, demand ``lambda P(pick = s)``: any
  empty AGV may take any pick), on both directions of every edge. Capacities: an edge carries
  at most ``v / delta`` AGVs per unit time, both directions together (AGVs pass a point of a
  lane at least ``delta / v`` apart); so does every vertex (the same argument); the station
  visits as above; a station at the end of a dead-end branch of length l, which one AGV at a
  time uses from its entry to its exit (nobody passes on the branch), for ``(2 l + delta) / v``
  per entry plus tau per dwell; and the fleet: the AGV-time spent travelling (flow times length over v,
  plus the acceleration overhead of each loaded trip) plus the dwell, per unit time, is at
  most N (Little's law). Maximize lambda.

Empty trips (``empty_trips``): ``"free"`` lets any empty AGV take any pick (the relaxation of
the fleet background: empty travel can be near 0 with a perfect assignment). ``"from_drop"`` is
the closed system as `fleet.orders` runs it for ``random:SEED``: an order is released when one
completes, and the only idle AGV is the one that just completed, so every order's empty trip
runs from the previous drop station to a pick drawn independently from the pick distribution
(zero when they coincide). Each AGV's successive orders are then independent, and by
renewal-reward its long-run rate is at most ``1 / E[T(d(drop', pick)) + T(d(pick, drop)) + 2
tau]``, ``drop'`` from the drop marginal; the flow LP gets one commodity of empty trips per drop
station with these fixed destinations instead of the one free commodity. Both are valid upper
bounds of their order protocol; ``"from_drop"`` is the tighter one and the one to compare the
simulator's random orders with (at low N about 1.5 times tighter on the shipped layouts).

The reported bound is the least of the three (the LP is never above the other two, up to the
LP's own tolerance, since it contains both constraints).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from agv_graph_control.graph import GuidePathGraph


def rest_to_rest_time(distance, speed: float, acceleration: float | None = None):
    """Least time to travel ``distance`` from rest to rest at speed <= v and acceleration <= a.

    ``d / v + v / a`` when the AGV reaches ``v`` (``d >= v^2 / a``), else ``2 sqrt(d / a)``;
    ``d / v`` without an acceleration limit.
    """
    d = np.asarray(distance, dtype=float)
    if acceleration is None or not math.isfinite(acceleration):
        out = d / speed
    else:
        a = float(acceleration)
        out = np.where(d >= speed * speed / a, d / speed + speed / a, 2.0 * np.sqrt(np.maximum(d, 0.0) / a))
    return float(out) if out.ndim == 0 else out


def directed_vertex_distances(graph: GuidePathGraph) -> np.ndarray:
    """Shortest distances between vertices, one-way edges (``graph.one_way``) only forward."""
    one_way = getattr(graph, "one_way", frozenset())
    if not one_way:
        return graph.vertex_distances()
    from scipy.sparse.csgraph import shortest_path

    n = len(graph.vertex_names)
    back = np.array([name not in one_way for name in graph.edge_names])
    rows = np.concatenate([graph.tail_index, graph.head_index[back]])
    cols = np.concatenate([graph.head_index, graph.tail_index[back]])
    w = np.concatenate([graph.lengths, graph.lengths[back]])
    dense = np.full((n, n), np.inf)
    np.minimum.at(dense, (rows, cols), w)
    dense[~np.isfinite(dense)] = 0.0
    return shortest_path(dense, method="D", directed=True)


def order_time_lower_bound(graph: GuidePathGraph, start, pick: str, drop: str, speed: float,
                           dwell: float, acceleration: float | None = None) -> float:
    """Least time from the moment an AGV at ``start`` takes an order to its completion.

    Travel to the pick station, dwell, travel to the drop station, dwell, each leg rest to rest
    along a shortest path, with nobody in the way.

    Parameters
    ----------
    graph : GuidePathGraph
    start : (edge, dist)
        Where the AGV is when it takes the order.
    pick, drop : str
        Station vertices.
    speed, dwell : float
    acceleration : float, optional
    """
    D = directed_vertex_distances(graph)
    ip, idr = graph.vertex_index(pick), graph.vertex_index(drop)
    e = graph.edge_index(start[0])
    dist = float(start[1])
    forward = graph.lengths[e] - dist + D[graph.head_index[e], ip]
    backward = math.inf if graph.edge_names[e] in getattr(graph, "one_way", ()) else (
        dist + D[graph.tail_index[e], ip])
    to_pick = min(forward, backward)
    return (rest_to_rest_time(to_pick, speed, acceleration) + 2.0 * dwell
            + rest_to_rest_time(D[ip, idr], speed, acceleration))


def dead_end_branch(graph: GuidePathGraph, leaf: str):
    """``(length, index of the edge at the leaf)`` of the dead-end branch ending at ``leaf``.

    The branch is the path from ``leaf`` through vertices of degree 2 up to the first vertex of
    degree >= 3 (its base). None when ``leaf`` is not a leaf or the path ends at another leaf
    (the whole graph is a path).
    """
    if graph.degree(leaf) != 1:
        return None
    first = graph.edges_at(leaf)[0]
    length, edge, vertex = 0.0, first, leaf
    while True:
        length += graph.edges[edge].length
        vertex = graph.other_end(edge, vertex)
        deg = graph.degree(vertex)
        if deg >= 3:
            return length, int(graph.edge_index(first))
        if deg == 1:
            return None
        edge = next(e for e in graph.edges_at(vertex) if e != edge)


@dataclass(frozen=True)
class ThroughputBound:
    """The upper bounds on throughput (orders per unit time) and which one is the least.

    Attributes
    ----------
    no_interaction, stations, flow : float
        The three bounds of the module docstring; ``flow`` is inf when the LP solver failed
        (``flow_failure`` says why) and the least of the other two is then the bound.
    upper_bound : float
        Their minimum.
    binding : str
        Name of the least: ``'no_interaction'``, ``'stations'`` or ``'flow'``.
    mean_order_time : float
        ``E[T(d(pick, drop)) + 2 tau]``, the least mean time of an order from its pick.
    mean_cycle_time : float
        The least mean time an order keeps an AGV busy: ``mean_order_time`` plus the mean
        empty trip (0 with ``empty_trips="free"``).
    empty_trips : str
        ``"free"`` or ``"from_drop"`` (module docstring).
    flow_failure : str or None
        The solver's message when the flow LP could not be solved (lengths of 1e300 m, say).
    """

    no_interaction: float
    stations: float
    flow: float
    upper_bound: float
    binding: str
    mean_order_time: float
    mean_cycle_time: float = 0.0
    empty_trips: str = "free"
    flow_failure: str | None = None

    def as_dict(self) -> dict:
        """Plain dict (for JSON)."""
        return asdict(self)


def cycle_bound(station_distance, sequences, speed: float, dwell: float,
                acceleration: float | None = None) -> float:
    """Upper bound on the throughput (orders/s) of AGVs that each repeat their own sequence.

    AGV k repeats the orders ``(S1, S2), (S3, S4), ...`` of its sequence: once per cycle it
    drives every loaded leg and every empty leg (a drop to the next pick, the last drop to the
    first pick) at best rest to rest at v_max (`lanes.rest_to_rest_time`) and dwells ``dwell``
    at each of its stations, whatever the other AGVs do; so it completes at most n_k orders per
    cycle time T_k, and the fleet at most the sum of n_k / T_k. The station and flow bounds of
    `throughput_bound` need the fleet's order mix, which here depends on each AGV's own rate:
    they are not applied.

    Parameters
    ----------
    station_distance : ndarray, shape (S, S)
        Along-graph distance between stations (`FleetLayout.station_distances`).
    sequences : sequence of sequences of int
        Station indices per AGV, an even number each.
    speed, dwell : float
        v_max (m/s) and the dwell at each station (s).
    acceleration : float, optional
        Acceleration and braking limit (m/s^2); None: none.
    """
    from .lanes import rest_to_rest_time

    D = np.asarray(station_distance, dtype=float)
    total = 0.0
    for seq in sequences:
        seq = [int(s) for s in seq]
        legs = [D[a, b] for a, b in zip(seq, seq[1:] + seq[:1]) if a != b]
        cycle = float(np.sum(rest_to_rest_time(np.array(legs), speed, acceleration))) + dwell * len(seq)
        total += math.inf if cycle <= 0.0 else (len(seq) // 2) / cycle
    return total


def uniform_pairs(n_stations: int) -> np.ndarray:
    """Probability matrix of (pick, drop): uniform over ordered pairs of distinct stations."""
    if n_stations < 2:
        raise ValueError(f"orders need at least two stations, the layout has {n_stations}")
    p = np.ones((n_stations, n_stations)) - np.eye(n_stations)
    return p / p.sum()


def throughput_bound(graph: GuidePathGraph, stations, agvs: int, speed: float, separation: float,
                     dwell: float, acceleration: float | None = None,
                     pairs: np.ndarray | None = None,
                     empty_trips: str = "free") -> ThroughputBound:
    """Upper bound on the throughput of ``agvs`` AGVs on ``graph`` (module docstring).

    Parameters
    ----------
    graph : GuidePathGraph
    stations : sequence of str
        Station vertex names.
    agvs : int
        Fleet size N (>= 1).
    speed, separation, dwell : float
        v (> 0), delta (> 0), tau (>= 0).
    acceleration : float, optional
        a (> 0); None for no limit.
    pairs : ndarray, shape (S, S), optional
        ``pairs[i, j]`` = probability that an order picks at ``stations[i]`` and drops at
        ``stations[j]``; default `uniform_pairs`.
    empty_trips : {"free", "from_drop"}
        Where empty trips go (module docstring): ``"free"``, any AGV may take any pick;
        ``"from_drop"``, the simulator's closed system with random orders (the AGV that
        completes an order takes the next one, its pick drawn independently).

    Returns
    -------
    ThroughputBound
    """
    from scipy.optimize import linprog
    from scipy.sparse import coo_matrix

    stations = [str(s) for s in stations]
    S = len(stations)
    P = uniform_pairs(S) if pairs is None else np.asarray(pairs, dtype=float)
    if P.shape != (S, S) or np.any(P < 0) or not math.isclose(P.sum(), 1.0, rel_tol=1e-9):
        raise ValueError(f"pairs must be an {S} x {S} probability matrix")
    if not (speed > 0 and separation > 0 and dwell >= 0 and agvs >= 1):
        raise ValueError("need speed > 0, separation > 0, dwell >= 0 and agvs >= 1")
    if empty_trips not in ("free", "from_drop"):
        raise ValueError(f"empty_trips={empty_trips!r}: choose 'free' (any AGV takes any pick) "
                         "or 'from_drop' (the AGV that completes an order takes the next one)")
    sidx = np.array([graph.vertex_index(s) for s in stations])
    D = directed_vertex_distances(graph)[np.ix_(sidx, sidx)]
    travel = rest_to_rest_time(D, speed, acceleration)
    mean_order = float(np.sum(P * (travel + 2.0 * dwell)))
    # Empty trips with fixed ends (from_drop): rate Q[s, t] = P(drop = s) P(pick = t), s != t.
    Q = np.outer(P.sum(axis=0), P.sum(axis=1))
    np.fill_diagonal(Q, 0.0)
    if empty_trips == "free":
        Q = np.zeros_like(Q)
    mean_cycle = mean_order + float(np.sum(Q * travel))
    no_interaction = agvs / mean_cycle if mean_cycle > 0 else math.inf
    visits = P.sum(axis=1) + P.sum(axis=0)
    per_visit = dwell + separation / speed
    stations_bound = float(1.0 / (visits.max() * per_visit))

    # LP variables: lambda, then for each commodity c (S loaded + 1 empty) the flow on each arc.
    V = len(graph.vertex_names)
    E = len(graph.edge_names)
    tails, heads = graph.tail_index, graph.head_index
    arc_from = np.concatenate([tails, heads])
    arc_to = np.concatenate([heads, tails])
    arc_len = np.concatenate([graph.lengths, graph.lengths])
    A = 2 * E
    C = S + 1 if empty_trips == "free" else 2 * S
    nvar = 1 + C * A

    def var(c, a):
        return 1 + c * A + a

    rows, cols, vals = [], [], []
    b_eq = []
    r = 0
    pick_rate = P.sum(axis=1)
    drop_rate = P.sum(axis=0)
    for c in range(C):
        # Conservation at every vertex: out - in - lambda * (supply - demand) = 0.
        net = np.zeros(V)
        if c < S:
            net[sidx[c]] += pick_rate[c]
            np.add.at(net, sidx, -P[c])
        elif empty_trips == "free":
            np.add.at(net, sidx, drop_rate - pick_rate)
        else:
            # Empty trips from drop station c - S to every pick station, fixed rates Q.
            net[sidx[c - S]] += Q[c - S].sum()
            np.add.at(net, sidx, -Q[c - S])
        for a in range(A):
            rows += [r + arc_from[a], r + arc_to[a]]
            cols += [var(c, a), var(c, a)]
            vals += [1.0, -1.0]
        for v in np.flatnonzero(net):
            rows.append(r + v)
            cols.append(0)
            vals.append(-net[v])
        r += V
        b_eq += [0.0] * V
    A_eq = coo_matrix((vals, (rows, cols)), shape=(r, nvar)).tocsr()

    rows, cols, vals, b_ub = [], [], [], []
    r = 0
    lane = separation / speed  # time an AGV holds a point of a lane
    for e in range(E):
        for c in range(C):
            for a in (e, e + E):
                rows.append(r)
                cols.append(var(c, a))
                vals.append(lane)
        b_ub.append(1.0)
        r += 1
    # Vertex passages: flow into a vertex, plus the visits that start at a station (their
    # AGV arrived by a loaded or empty arc already counted), hold the point for delta / v each.
    station_of = {int(v): k for k, v in enumerate(sidx)}
    for v in range(V):
        into = np.flatnonzero(arc_to == v)
        if into.size == 0:
            continue
        for c in range(C):
            for a in into:
                rows.append(r)
                cols.append(var(c, a))
                vals.append(lane)
        if v in station_of:
            # A station visit holds the station for tau + delta / v; the arrival is in the flow.
            rows.append(r)
            cols.append(0)
            vals.append(visits[station_of[v]] * dwell)
        b_ub.append(1.0)
        r += 1
    # Dead-end branches: a station at the end of a branch of length l (a path from a vertex of
    # degree >= 3 to the leaf) is visited by one AGV at a time from its entry at the branch's
    # base to its exit (no AGV passes another on the branch), so each entry takes
    # (2 l + delta) / v of the branch's time, each dwell tau.
    for k, s in enumerate(sidx):
        branch = dead_end_branch(graph, graph.vertex_names[s])
        if branch is None:
            continue
        length, last_edge = branch
        into = last_edge if heads[last_edge] == s else last_edge + E
        for c in range(C):
            rows.append(r)
            cols.append(var(c, into))
            vals.append((2.0 * length + separation) / speed)
        rows.append(r)
        cols.append(0)
        vals.append(visits[k] * dwell)
        b_ub.append(1.0)
        r += 1
    # Station capacity from the visits alone (also covers a station no arc enters).
    rows.append(r)
    cols.append(0)
    vals.append(visits.max() * per_visit)
    b_ub.append(1.0)
    r += 1
    # Fleet size: travel time of all flow, acceleration overhead of loaded trips, dwell.
    overhead = 0.0
    if acceleration is not None and math.isfinite(acceleration):
        overhead = float(np.sum((P + Q) * (travel - D / speed)))
    for c in range(C):
        for a in range(A):
            rows.append(r)
            cols.append(var(c, a))
            vals.append(arc_len[a] / speed)
    rows.append(r)
    cols.append(0)
    vals.append(2.0 * dwell + overhead)
    b_ub.append(float(agvs))
    r += 1
    A_ub = coo_matrix((vals, (rows, cols)), shape=(r, nvar)).tocsr()
    cost = np.zeros(nvar)
    cost[0] = -1.0
    # A one-way edge carries no flow from head to tail.
    upper = np.full(nvar, np.inf)
    one_way = getattr(graph, "one_way", frozenset())
    for name in one_way:
        e = int(graph.edge_index(name))
        for c in range(C):
            upper[var(c, e + E)] = 0.0
    res = linprog(cost, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq,
                  bounds=np.stack([np.zeros(nvar), upper], axis=1), method="highs")
    # The other two bounds hold whatever the LP does; a failed solve (badly scaled lengths)
    # weakens the bound instead of losing the run's report.
    failure = None if res.status == 0 else str(res.message)
    flow = float(res.x[0]) if failure is None else math.inf
    bounds = {"no_interaction": no_interaction, "stations": stations_bound, "flow": flow}
    binding = min(bounds, key=bounds.get)
    return ThroughputBound(no_interaction=no_interaction, stations=stations_bound, flow=flow,
                           upper_bound=float(bounds[binding]), binding=binding, mean_order_time=mean_order,
                           mean_cycle_time=mean_cycle, empty_trips=empty_trips,
                           flow_failure=failure)
