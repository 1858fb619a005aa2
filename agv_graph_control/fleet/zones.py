"""Blocking zones as industrial fleet managers run them (openTCS-style), the first peer.

Zones (exclusive blocks) on the graph discretized at delta (`fleet.discrete`): around every
junction (degree >= 3) one **junction block**, the junction and the first cell of each of its
edges (so it reaches at least delta into every branch); every other cell is one **lane
segment**. At most one AGV holds a zone.

Allocation along the route, ahead of the vehicle, released behind: an AGV holds every zone that
meets the open ball of radius delta / 2 around it, so two AGVs closer than delta would both
hold the zone of the midpoint between them: **no collision**, whatever the timing. It claims
the zones of its route ahead as far as it could need to brake, in route order, each when it is
free; a junction block only together with the zones up to the next lane segment after it (no
AGV ever stops inside a junction block); it stops delta / 2 before the first zone it does not
hold; and releases a zone once its ball has left it.

Deadlock avoidance (reservation, banker's-style, Reveliotis/Fanti): routes are shortest paths
on the two-way lanes (``zones``) or on the field method's one-way circulation of the layout's
cycles (``zones_oneway``, `fleet.orientation`, where routes stretch at most 2.5x); a docked AGV
may start a trip only when its route reservation is granted: its goal station is free (nobody
docked at it, going to it or still leaving its spur), no lane of the route is reserved in the
opposite direction (no head-on meeting), and every strongly connected set K of reserved lanes
is used by at most ``c(K) = ceil(g(K) / h) - 1`` AGVs in flight, g(K) the length of the shortest
directed cycle inside K and h a bound on the stretch of route one waiting AGV spans (its ball
behind, its claims ahead and the block it waits for: `hold_bound`). A cycle of waiting AGVs
spans a closed walk along the reserved lanes from each one's stretch to the next (each waits
for a zone the next holds), at least g(K) long, so it needs more than c(K) AGVs: **no
deadlock** (docs/fleet_peers.md, with the proof). The layout's girth bound
``ceil(girth / h) - 1`` is checked first, the set's own g(K) only for a set holding more.

Fairness (the field method's rule, docs/fleet_design.md 4.3): the age of a request is the time
since its order leg began, kept through detours. When the oldest waiting leg is older than
T_f (`field_method.FAIRNESS` longest orders) it is *overdue*: it goes straight for its goal g,
and its **next grant** q is protected -- the trip of the docked AGV holding g to a free station
(by way of its own goal), or else the overdue leg's own route. While it is overdue no other
grant takes g or that free station, every other grant must keep the reserved lanes consistent
with q added (q counted as one more AGV in flight), and q is tried first; the rest of the fleet
goes on. While an AGV has been in flight longer than 2 T_f nothing is granted. Otherwise an AGV
whose goal is held by a docked AGV that waits itself is sent to a free station first (one
exists: N <= S - 1).
The rules are the field method's with the zones' own h, so the comparison isolates the
junction: here a junction block admits one AGV at a time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .discrete import discretize
from .field_method import FAIRNESS, fairness_multiple
from .lanes import barrier_speed, horizon
from .layout import FleetLayout, least_directed_cycle, route_from_predecessors
from .simulator import Command, FleetMethod, FleetSettings, FleetState

#: Orient the layout's cycles one way (as the field method does) when routes get at most this
#: much longer on average.
MAX_STRETCH = 2.5


def hold_bound(layout: FleetLayout, dg, half: float, reach: float) -> float:
    """A bound h on the stretch of route one waiting AGV spans in a cycle of waiting AGVs
    (docs/fleet_peers.md, "Blocking zones"): from where the AGV before it waits (a zone this one
    holds, entered at its vertex if a junction block) to where it waits itself (the zone it
    waits for, at its vertex if a junction block).

    An AGV at route coordinate s holds zones from s - half - c on (a zone is released once its
    ball has left it; c the longest cell, a junction block's vertex at least c past its start),
    up to the end of the last block it claimed, which started before s + reach; a block is the
    junction blocks up to the next lane segment, so it ends before s + reach + J + c, J the
    longest run of junction blocks along a route; and it waits for a zone of the next block, at
    most J further. So its stretch is below ``half + reach + 2 c + 2 J``. A junction block is two
    cells along a route; consecutive ones chain through edges of exactly two cells between two
    junctions, so J is 2 c times the most junctions of one connected piece of such edges (a
    route visits each at most once).
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    c = float(dg.max_cell)
    if not layout.is_junction.any():
        return half + reach + 2.0 * c
    two = np.array([len(dg.edge_nodes[e]) == 3 and layout.is_junction[layout.tail[e]]
                    and layout.is_junction[layout.head[e]] for e in range(layout.n_edges)], dtype=bool)
    nv = layout.n_vertices
    m = coo_matrix((np.ones(int(two.sum())), (layout.tail[two], layout.head[two])), shape=(nv, nv))
    _, labels = connected_components(m, directed=False)
    chain = int(np.bincount(labels[layout.is_junction]).max())
    return half + reach + 2.0 * c + 2.0 * (2.0 * c * chain)


@dataclass
class _Trip:
    """One AGV's granted route: edges, directions, offsets, zones along it."""

    goal: int
    vertices: list
    edges: np.ndarray
    forward: np.ndarray
    offset: np.ndarray  # route coordinate of each edge's start (len(edges) + 1 entries)
    zones: list  # zone ids in route order
    z_start: np.ndarray
    z_end: np.ndarray
    arcs: list  # reserved arcs (non-spur), in route order, with the edge index j
    j: int = 0  # current route edge
    first: int = 0  # first held zone (index into zones)
    last: int = 0  # last held zone


class ZonesMethod(FleetMethod):
    """Blocking zones with route reservations (module docstring)."""

    name = "zones"

    def __init__(self, orientation: str = "none", fairness: float = FAIRNESS):
        if orientation not in ("auto", "none"):
            raise ValueError(f"orientation={orientation!r}: choose 'none' (two-way lanes, shortest "
                             "routes) or 'auto' (the field method's one-way circulation where it pays)")
        self.orientation = orientation
        self.fairness = fairness_multiple(fairness)

    def refusal(self, layout, agvs: int, settings: FleetSettings) -> str | None:
        """Edges shorter than twice delta are refused (junction blocks must reach delta into every edge)."""
        short = np.flatnonzero(layout.length < 2.0 * settings.separation - 1e-9)
        if short.size:
            return (f"{self.name}: edge '{layout.edge_names[short[0]]}' is shorter than "
                    f"{2.0 * settings.separation:g} (junction blocks must reach delta into every edge)")
        return None

    def reset(self, layout, state: FleetState, settings: FleetSettings) -> None:
        self.oriented_edges = 0
        if self.orientation == "auto":
            from .orientation import orient

            direction, cost, two_way = orient(layout)
            if direction is not None and cost <= MAX_STRETCH * two_way:
                layout = FleetLayout(layout.graph, direction=direction)
                self.oriented_edges = int(np.count_nonzero(direction != layout.one_way))
        self.layout = lay = layout
        self.settings = s = settings
        self.dg = dg = discretize(lay.graph, s.separation)
        self.half = 0.5 * s.separation
        self.reach = self.half + horizon(s.separation, s.max_speed, s.max_acceleration, s.time_step) + 0.2
        self.cycle_cap = None  # set below, once the zones are known
        # Zone of every cell: the junction's block next to a junction, else its own.
        V = lay.n_vertices
        self.zone_of_cell: dict[tuple[int, int], int] = {}
        nxt = V
        for e, nodes in enumerate(dg.edge_nodes):
            for a, b in zip(nodes[:-1], nodes[1:]):
                a, b = int(a), int(b)
                if a < V and lay.is_junction[a]:
                    z = a
                elif b < V and lay.is_junction[b]:
                    z = b
                else:
                    z = nxt
                    nxt += 1
                self.zone_of_cell[(a, b)] = self.zone_of_cell[(b, a)] = z
        self.n_zones = nxt
        # The stretch of route a waiting AGV spans (docs/fleet_peers.md), and the layout's girth
        # bound c from it; a strongly connected set holding more is checked against its own
        # shortest directed cycle (`_set_capacity`).
        self.hold_max = hold_bound(lay, dg, self.half, self.reach)
        self.cycle_cap = (None if not math.isfinite(lay.girth)
                          else max(int(math.ceil(lay.girth / self.hold_max)) - 1, 0))
        self.arc_src = np.where(np.arange(2 * lay.n_edges) % 2 == 0, np.repeat(lay.tail, 2),
                                np.repeat(lay.head, 2))
        self.arc_dst = np.where(np.arange(2 * lay.n_edges) % 2 == 0, np.repeat(lay.head, 2),
                                np.repeat(lay.tail, 2))
        self.arc_len = np.repeat(lay.length, 2).astype(float)
        self._set_cache = None
        self.is_junction_zone = np.zeros(nxt, dtype=bool)
        self.is_junction_zone[:V] = lay.is_junction
        self.holder = np.full(nxt, -1, dtype=int)
        n = state.n
        self.trip: list[_Trip | None] = [None] * n
        self.docked_at = np.full(n, -1, dtype=int)  # station vertex while docked
        self.dock_zone = np.full(n, -1, dtype=int)
        for i in range(n):
            v = int(lay.head[state.edge[i]] if state.dist[i] > 0.5 * lay.length[state.edge[i]]
                    else lay.tail[state.edge[i]])
            self.docked_at[i] = v
            z = self._dock_zone(v)
            self.dock_zone[i] = z
            self.holder[z] = i
        self.arc_count = np.zeros(2 * lay.n_edges, dtype=int)
        self.goal_of = {}  # station vertex -> AGV going there
        self.leaving = {}  # station vertex -> AGV still on its spur
        self.leg_goal = np.full(n, -2, dtype=int)  # the goal whose leg `leg_time` dates
        self.leg_time = np.zeros(n)  # start of every AGV's current order leg
        self.grant_time = np.zeros(n)
        self.evict_to = np.full(n, -1, dtype=int)  # free station of a protected eviction
        self.overdue = False
        self.grants = self.refusals = self.detours = self.freezes = self.evictions = 0
        self.in_flight_holds = 0
        self._held_back = False
        # Reservations change only when a trip is granted, a lane released or an AGV docks:
        # a refused request is tried again only after such a change.
        self.version = 0
        self.tried = [None] * n
        self.D = float(np.max(lay.station_distances()[np.isfinite(lay.station_distances())]))
        # The fairness time T_f of the field method (the same default, field_method.FAIRNESS).
        self.fair_wait = self.fairness * (2.0 * self.D / s.max_speed + 2.0 * s.dwell)

    # ------------------------------------------------------------------ zones
    def _dock_zone(self, v: int) -> int:
        e = int(np.flatnonzero((self.layout.tail == v) | (self.layout.head == v))[0])
        nodes = self.dg.edge_nodes[e]
        cell = (int(nodes[0]), int(nodes[1])) if nodes[0] == v else (int(nodes[-2]), int(nodes[-1]))
        return self.zone_of_cell[cell]

    def _build_trip(self, start: int, goal: int, vertices) -> _Trip:
        lay, dg = self.layout, self.dg
        edges, forward, offset = [], [], [0.0]
        zones, zs, ze, arcs = [], [], [], []
        for j, (a, b) in enumerate(zip(vertices[:-1], vertices[1:])):
            arc = lay.arc_between(a, b)
            e, fwd = arc // 2, arc % 2 == 0
            edges.append(e)
            forward.append(fwd)
            nodes = dg.edge_nodes[e] if fwd else dg.edge_nodes[e][::-1]
            length = lay.length[e]
            cells = len(nodes) - 1
            for k in range(cells):
                z = self.zone_of_cell[(int(nodes[k]), int(nodes[k + 1]))]
                lo = offset[-1] + length * k / cells
                hi = offset[-1] + length * (k + 1) / cells
                if zones and zones[-1] == z:
                    ze[-1] = hi
                else:
                    zones.append(z)
                    zs.append(lo)
                    ze.append(hi)
            if not lay.is_spur[e]:
                arcs.append((int(arc), j))
            offset.append(offset[-1] + length)
        return _Trip(goal=goal, vertices=list(vertices), edges=np.array(edges), forward=np.array(forward),
                     offset=np.array(offset), zones=zones, z_start=np.array(zs), z_end=np.array(ze),
                     arcs=arcs)

    # ------------------------------------------------------------------ reservations
    def _capacity_ok(self, i: int, arcs, guard=None) -> bool:
        """Direction consistency and the cycle capacity of the reserved lanes with the route
        ``arcs`` of AGV ``i`` added (module docstring; docs/fleet_peers.md).

        No arc of the route may have its opposite reserved, and every strongly connected set K
        of reserved lanes may be used by at most c(K) AGVs in flight (their remaining reserved
        arcs), this one included. With ``guard`` (the arcs of the grant the fairness rule
        protects) the union must stay consistent with that route added too, counted as one
        more AGV in flight.
        """
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        lay = self.layout
        arcs = np.asarray([a for a in arcs if not lay.is_spur[a // 2]], dtype=int)
        gcore = (np.zeros(0, dtype=int) if guard is None else
                 np.asarray([a for a in guard if not lay.is_spur[a // 2]], dtype=int))
        if np.any(self.arc_count[arcs ^ 1] > 0):
            return False
        if gcore.size and (np.any(self.arc_count[gcore ^ 1] > 0) or np.isin(arcs ^ 1, gcore).any()):
            return False
        if self.cycle_cap is None:
            return True  # a tree: no cycle can form
        used = np.flatnonzero(self.arc_count > 0)
        allarcs = np.unique(np.concatenate([used, arcs, gcore]))
        if allarcs.size < 2:
            return True
        src, dst = self.arc_src[allarcs], self.arc_dst[allarcs]
        nv = lay.n_vertices
        m = coo_matrix((np.ones(len(src)), (src, dst)), shape=(nv, nv)).tocsr()
        ncomp, labels = connected_components(m, directed=True, connection="strong")
        if ncomp == nv:
            return True  # acyclic
        sizes = np.bincount(labels, minlength=ncomp)
        count = np.zeros(ncomp, dtype=int)
        owners = [np.asarray([a for a, _ in tr.arcs], dtype=int) for k, tr in enumerate(self.trip)
                  if tr is not None and k != i]
        owners += [arcs, gcore]
        for own in owners:
            if own.size == 0:
                continue
            ls, ld = labels[self.arc_src[own]], labels[self.arc_dst[own]]
            comps = np.unique(ls[(ls == ld) & (sizes[ls] > 1)])
            count[comps] += 1
        for comp in np.flatnonzero(count > self.cycle_cap):
            inside = allarcs[(labels[src] == comp) & (labels[dst] == comp)]
            if count[comp] > self._set_capacity(inside):
                return False
        return True

    def _set_capacity(self, arcs: np.ndarray) -> int:
        """Most AGVs in flight on the strongly connected set of reserved lanes ``arcs``:
        ``ceil(g_K / h) - 1``, g_K the length of its shortest directed cycle
        (`fleet.layout.least_directed_cycle`), h `hold_max`. The last result is kept."""
        arcs = np.unique(arcs)
        key = arcs.tobytes()
        if self._set_cache is not None and self._set_cache[0] == key:
            return self._set_cache[1]
        g = least_directed_cycle(self.arc_src[arcs], self.arc_dst[arcs], self.arc_len[arcs],
                                 self.layout.n_vertices)
        cap = max(int(math.ceil(g / self.hold_max - 1e-9)) - 1, 0) if math.isfinite(g) else len(self.trip)
        self._set_cache = (key, cap)
        return cap

    def _route(self, start: int, goal: int):
        """A shortest route, else a shortest one avoiding lanes reserved the other way."""
        lay = self.layout
        verts = lay.route(start, goal)
        arcs = [lay.arc_between(a, b) for a, b in zip(verts[:-1], verts[1:])]
        if all(self.arc_count[a ^ 1] == 0 for a in arcs if not lay.is_spur[a // 2]):
            return verts
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import dijkstra

        arc, src, dst, ln = lay.arcs()
        ok = self.arc_count[arc ^ 1] == 0
        ok |= lay.is_spur[arc // 2]
        m = csr_matrix((ln[ok], (src[ok], dst[ok])), shape=(lay.n_vertices, lay.n_vertices))
        dist, pred = dijkstra(m, directed=True, indices=start, return_predecessors=True)
        return route_from_predecessors(dist, pred, start, goal)

    def _station_free(self, v: int, i: int) -> bool:
        if self.goal_of.get(v, i) != i or self.leaving.get(v, i) != i:
            return False
        at = np.flatnonzero(self.docked_at == v)
        return bool(np.all(at == i))

    def _try_grant(self, i: int, goal: int, t: float = 0.0, guard=None) -> bool:
        start = int(self.docked_at[i])
        if not self._station_free(goal, i):
            return False
        verts = self._route(start, goal)
        if verts is None:
            return False
        trip = self._build_trip(start, goal, verts)
        arcs = [a for a, _ in trip.arcs]
        if not self._capacity_ok(i, arcs, guard):
            return False
        for a in arcs:
            self.arc_count[a] += 1
        self.version += 1
        self.trip[i] = trip
        self.goal_of[goal] = i
        self.leaving[start] = i
        self.docked_at[i] = -1
        # The dock zone is the first zone of the route and stays held.
        trip.first = trip.last = 0
        self.grant_time[i] = t
        self.evict_to[i] = -1
        self.grants += 1
        return True

    def _free_station(self, i: int, start: int, towards: int = -1, avoid=()) -> int:
        """The free station nearest to ``start`` (by way of it, towards ``towards``), never one
        in ``avoid`` (those the fairness rule protects); -1 if there is none."""
        lay = self.layout
        best, best_d = -1, math.inf
        for v in lay.stations:
            v = int(v)
            if v == start or v in avoid or not self._station_free(v, i):
                continue
            d = lay.distance[start, v] + (lay.distance[v, towards] if towards >= 0 else 0.0)
            if d < best_d:
                best, best_d = v, d
        return best

    def _guard(self, state: FleetState, oldest: int):
        """The fairness rule's protected grant for the overdue leg of AGV ``oldest``.

        Returns ``(agent, goal, arcs, stations)``: the next grant the overdue leg needs -- the
        trip of the docked AGV holding its goal (dwell over) to a free station by way of its
        own goal, or the overdue leg's own shortest route -- and the stations no other grant
        may take; None if the goal's holder has no free station to go to (then no grant at all
        can happen until an AGV arrives somewhere).
        """
        lay = self.layout
        g = int(state.goal[oldest])
        here = np.flatnonzero((self.docked_at == g) & (np.arange(state.n) != oldest))
        if here.size and not state.dwelling[int(here[0])]:
            h = int(here[0])
            f = int(self.evict_to[h])
            if f < 0 or f == g or not self._station_free(f, h):
                f = self._free_station(h, g, int(state.goal[h]), avoid=(g,))
                if f < 0:
                    return None
                if self.evict_to[h] < 0:
                    self.evictions += 1
                self.evict_to[h] = f
            verts = lay.route(g, f)
            return h, f, [lay.arc_between(a, b) for a, b in zip(verts[:-1], verts[1:])], (g, f)
        start = int(self.docked_at[oldest])
        verts = lay.route(start, g)
        return oldest, g, [lay.arc_between(a, b) for a, b in zip(verts[:-1], verts[1:])], (g,)

    def _requests(self, t: float, state: FleetState) -> None:
        """Grant route reservations to docked AGVs (module docstring): the field method's rules
        (docs/fleet_design.md 4.3) -- evictions of a docked AGV that blocks a goal, the
        fairness rule, the hold while an AGV is in flight too long."""
        n = state.n
        changed = state.goal != self.leg_goal
        self.leg_goal[changed] = state.goal[changed]
        self.leg_time[changed] = t
        target = np.where(self.evict_to >= 0, self.evict_to, state.goal)
        docked = np.array([tr is None for tr in self.trip]) & (self.docked_at >= 0)
        want = docked & ~state.dwelling & (target >= 0) & (target != self.docked_at)
        if not want.any():
            self.overdue = False
            return
        flying = ~docked
        if np.any(flying & (t - self.grant_time > 2.0 * self.fair_wait)):
            # No grant until the AGVs in flight too long have arrived.
            if not self._held_back:
                self.in_flight_holds += 1
            self._held_back = True
            return
        self._held_back = False
        waiting = np.flatnonzero(want)
        waiting = waiting[np.lexsort((waiting, self.leg_time[waiting]))]
        oldest = int(waiting[0])
        overdue = t - self.leg_time[oldest] > self.fair_wait and state.goal[oldest] >= 0
        if overdue and not self.overdue:
            self.freezes += 1
        self.overdue = overdue
        guard = None
        if overdue:
            self.evict_to[oldest] = -1  # straight for its goal, never evicted
            guard = self._guard(state, oldest)
            target = np.where(self.evict_to >= 0, self.evict_to, state.goal)
            want = docked & ~state.dwelling & (target >= 0) & (target != self.docked_at)
            waiting = np.flatnonzero(want)
            waiting = waiting[np.lexsort((waiting, self.leg_time[waiting]))]
        agent, protected = (int(guard[0]), guard[3]) if guard is not None else (-1, ())
        evicted = waiting[(self.evict_to[waiting] >= 0) & (waiting != agent)]
        normal = waiting[(self.evict_to[waiting] < 0) & (waiting != agent)]
        first = np.array([agent] if agent >= 0 and want[agent] else [], dtype=int)
        for i in np.concatenate([first, evicted, normal]):
            i = int(i)
            mine = i == agent
            g = int(target[i])
            if (not mine and g in protected) or not self._station_free(g, i):
                if self.evict_to[i] >= 0:
                    # The free station it was sent to has been taken meanwhile: another one.
                    f = self._free_station(i, int(self.docked_at[i]), int(state.goal[i]), avoid=protected)
                    if f >= 0:
                        self.evict_to[i] = f
                    continue
                if g in protected and not mine:
                    continue
                # Its goal is held by a docked AGV whose own goal is taken: evict that one to a
                # free station by way of its goal; this one waits.
                here = np.flatnonzero((self.docked_at == g) & docked & (np.arange(n) != i))
                if here.size:
                    h = int(here[0])
                    tg = int(state.goal[h])
                    if not state.dwelling[h] and self.evict_to[h] < 0 and not (overdue and h == oldest) \
                            and (tg < 0 or not self._station_free(tg, h)):
                        f = self._free_station(h, g, tg, avoid=protected)
                        if f >= 0 and tg >= 0 and not self.layout.may_evict(
                                g, f, tg, self.settings.separation, any(tr is not None for tr in self.trip)):
                            f = -1  # off the way on one-way lanes: wait (docs/fleet_design.md 4.3)
                        if f >= 0:
                            self.evict_to[h] = f
                            self.evictions += 1
                continue
            if self.tried[i] == (self.version, g):
                continue  # nothing changed since its last refusal
            self.tried[i] = (self.version, g)
            if self._try_grant(i, g, t, None if (agent < 0 or mine) else guard[2]):
                if g != int(state.goal[i]):
                    self.detours += 1
            else:
                self.refusals += 1

    def invariant_violations(self) -> list[str]:
        """The invariants the deadlock proof rests on (docs/fleet_peers.md), checked now:
        non-negative arc counts, no lane reserved in both directions, at most c(K) AGVs in
        flight with remaining reserved arcs in any strongly connected set K of reserved lanes,
        and at most one AGV per zone. Empty when all hold."""
        out = []
        if np.any(self.arc_count < 0):
            out.append("an arc reservation count is negative")
        lay = self.layout
        core = np.flatnonzero((self.arc_count > 0) & ~np.repeat(lay.is_spur, 2))
        both = core[self.arc_count[core ^ 1] > 0]
        if both.size:
            out.append(f"lanes reserved in both directions: edges {sorted(set((both // 2).tolist()))[:5]}")
        elif not self._capacity_ok(-1, []):
            out.append("more AGVs in flight on a strongly connected set of reserved lanes than its "
                       "shortest cycle admits")
        held = {}
        for i, tr in enumerate(self.trip):
            zs = [self.dock_zone[i]] if tr is None else tr.zones[tr.first:tr.last + 1]
            for z in zs:
                if held.setdefault(int(z), i) != i:
                    out.append(f"zone {int(z)} is held by AGVs {held[int(z)]} and {i}")
        return out

    # ------------------------------------------------------------------ motion
    def _coordinate(self, i: int, state: FleetState) -> float:
        tr = self.trip[i]
        e = int(state.edge[i])
        while tr.j + 1 < len(tr.edges) and e != tr.edges[tr.j] and e == tr.edges[tr.j + 1]:
            tr.j += 1
        j = tr.j
        if e != tr.edges[j]:
            return float(tr.offset[j])  # at the vertex before the route's edge j
        d = float(state.dist[i])
        along = d if tr.forward[j] else self.layout.length[e] - d
        return float(tr.offset[j] + along)

    def _advance(self, i: int, s_now: float, speed: float) -> float:
        """Release zones behind, claim ahead; the route coordinate where the AGV must stop."""
        tr = self.trip[i]
        # Release behind.
        while tr.first < tr.last and tr.z_end[tr.first] <= s_now - self.half + 1e-9:
            self.holder[tr.zones[tr.first]] = -1
            tr.first += 1
        # Claim ahead.
        need = s_now + self.reach
        while tr.last + 1 < len(tr.zones) and tr.z_start[tr.last + 1] < need:
            k = tr.last + 1
            block = [k]
            while self.is_junction_zone[tr.zones[block[-1]]] and block[-1] + 1 < len(tr.zones):
                block.append(block[-1] + 1)
            if any(self.holder[tr.zones[b]] not in (-1, i) for b in block):
                break
            for b in block:
                self.holder[tr.zones[b]] = i
            tr.last = block[-1]
        if tr.last == len(tr.zones) - 1:
            return float(tr.offset[-1])
        return float(tr.z_end[tr.last] - self.half)

    def command(self, t: float, state: FleetState) -> Command:
        lay, s = self.layout, self.settings
        n = state.n
        self._arrivals(state)
        self._requests(t, state)
        budget = np.zeros(n)
        sign = np.ones(n)
        nxt = np.full(n, -1, dtype=int)
        for i in range(n):
            tr = self.trip[i]
            if tr is None:
                continue
            s_now = self._coordinate(i, state)
            stop = self._advance(i, s_now, abs(state.speed[i]))
            budget[i] = stop - s_now
            j = tr.j
            e = int(state.edge[i])
            if e == tr.edges[j]:
                sign[i] = 1.0 if tr.forward[j] else -1.0
                if j + 1 < len(tr.edges) and stop > tr.offset[j + 1] + 1e-9:
                    nxt[i] = int(tr.edges[j + 1])
            else:
                # Standing on the vertex before edge j, still on the previous edge.
                v = tr.vertices[j]
                sign[i] = 1.0 if lay.head[e] == v else -1.0
                nxt[i] = int(tr.edges[j])
            self._release_lanes(i, tr, s_now)
        speed = barrier_speed(np.abs(state.speed), budget, s.max_speed, s.max_acceleration, s.time_step)
        speed = np.where(budget > 0, speed, 0.0)
        return Command(speed=sign * speed, next_edge=nxt)

    def _release_lanes(self, i: int, tr: _Trip, s_now: float) -> None:
        while tr.arcs and tr.offset[tr.arcs[0][1] + 1] <= s_now - 1e-9:
            a, _ = tr.arcs.pop(0)
            self.arc_count[a] -= 1
            self.version += 1
        start = tr.vertices[0]
        if self.leaving.get(start) == i and s_now >= tr.offset[1] + self.half:
            del self.leaving[start]
            self.version += 1

    def _arrivals(self, state: FleetState) -> None:
        here = state.at_vertex()
        for i in range(state.n):
            tr = self.trip[i]
            if tr is None:
                continue
            if here[i] == tr.goal:
                # Docked: keep only the dock zone.
                for k in range(tr.first, tr.last + 1):
                    if tr.zones[k] != tr.zones[-1]:
                        self.holder[tr.zones[k]] = -1
                for a, _ in tr.arcs:
                    self.arc_count[a] -= 1
                self.docked_at[i] = tr.goal
                self.dock_zone[i] = tr.zones[-1]
                self.holder[tr.zones[-1]] = i
                if self.goal_of.get(tr.goal) == i:
                    del self.goal_of[tr.goal]
                start = tr.vertices[0]
                if self.leaving.get(start) == i:
                    del self.leaving[start]
                self.trip[i] = None
                self.version += 1

    def statistics(self) -> dict:
        return {"grants": self.grants, "refused_attempts": self.refusals, "detours": self.detours,
                "freezes": self.freezes, "evictions": self.evictions,
                "in_flight_holds": self.in_flight_holds, "zones": int(self.n_zones),
                "cycle_cap": self.cycle_cap, "hold_bound": self.hold_max,
                "oriented_edges": self.oriented_edges}


class OneWayZonesMethod(ZonesMethod):
    """Blocking zones on the field method's one-way circulation (``orientation='auto'``): the
    same routes and reservation rules as the field method, so that the comparison isolates
    the junction (one AGV per junction block here, two in a junction region there)."""

    name = "zones_oneway"

    def __init__(self, fairness: float = FAIRNESS):
        super().__init__(orientation="auto", fairness=fairness)
