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
cycles (``zones_oneway``, `fleet.orientation`, where routes stretch at most 2.5x); a docked AGV may start a trip only when its route reservation is granted: its
goal station is free (nobody docked at it, going to it or still leaving its spur), no lane of
the route is reserved in the opposite direction (no head-on meeting), and every strongly
connected set of reserved lanes is used by at most ``ceil(girth / h) - 1`` AGVs in flight,
h the longest stretch of zones one AGV holds or waits for (its ball, its claims ahead, one
junction block). A cycle of waiting AGVs would hold every zone of a directed cycle of the
reserved lanes (each waits for the zone right after its own), at least girth long, so it needs
more AGVs than that: **no deadlock**. A request waiting longer than a freeze time stops all
other grants until it is granted; an AGV whose goal is held by a docked AGV that waits itself
is sent to a free station first (one exists: N <= S - 1). The rules are the field method's
(docs/fleet_design.md 4.3) with the zones' own h, so the comparison isolates the junction: here a
junction block admits one AGV at a time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .discrete import discretize
from .lanes import barrier_speed, horizon
from .layout import FleetLayout
from .simulator import Command, FleetMethod, FleetSettings, FleetState

#: Orient the layout's cycles one way (as the field method does) when routes get at most this
#: much longer on average.
MAX_STRETCH = 2.5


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

    def __init__(self, orientation: str = "none"):
        if orientation not in ("auto", "none"):
            raise ValueError(f"orientation={orientation!r}: choose 'none' (two-way lanes, shortest "
                             "routes) or 'auto' (the field method's one-way circulation where it pays)")
        self.orientation = orientation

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
        # Longest stretch of zones an AGV in flight holds or waits for: the ball behind (half
        # delta, rounded to a cell), the claims ahead (reach, rounded to a cell) and one
        # junction block (two cells).
        self.hold_max = self.reach + self.half + 4.0 * dg.max_cell
        self.cycle_cap = (None if not math.isfinite(lay.girth)
                          else max(int(math.ceil(lay.girth / self.hold_max)) - 1, 0))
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
        self.request_since = np.full(n, np.nan)
        self.grants = self.refusals = self.detours = self.freezes = 0
        # Reservations change only when a trip is granted, a lane released or an AGV docks:
        # a refused request is tried again only after such a change.
        self.version = 0
        self.tried = [None] * n
        self.D = float(np.max(lay.station_distances()[np.isfinite(lay.station_distances())]))
        # The same freeze time as the field method (FAIRNESS = 1 longest order): at 1/2 the freeze
        # serialized both methods at high density (docs/fleet_design.md 6).
        self.freeze_after = 1.0 * (2.0 * self.D / s.max_speed + 2.0 * s.dwell)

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
    def _capacity_ok(self, i: int, arcs) -> bool:
        """Every strongly connected set of reserved lanes (the route added) is used by at
        most `cycle_cap` AGVs in flight, this one included (module docstring)."""
        if self.cycle_cap is None or not arcs:
            return True
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        lay = self.layout
        used = np.flatnonzero(self.arc_count > 0)
        allarcs = np.unique(np.concatenate([used, np.asarray(arcs, dtype=int)]))
        e = allarcs // 2
        fwd = allarcs % 2 == 0
        src = np.where(fwd, lay.tail[e], lay.head[e])
        dst = np.where(fwd, lay.head[e], lay.tail[e])
        nv = lay.n_vertices
        m = coo_matrix((np.ones(len(src)), (src, dst)), shape=(nv, nv)).tocsr()
        ncomp, labels = connected_components(m, directed=True, connection="strong")
        if ncomp == nv:
            return True  # acyclic
        sizes = np.bincount(labels, minlength=ncomp)
        count = np.zeros(ncomp, dtype=int)
        owners = [(k, [a for a, _ in tr.arcs]) for k, tr in enumerate(self.trip) if tr is not None]
        owners.append((i, list(arcs)))
        for _, own in owners:
            own = np.asarray(own, dtype=int)
            if own.size == 0:
                continue
            oe = own // 2
            of = own % 2 == 0
            ls = labels[np.where(of, lay.tail[oe], lay.head[oe])]
            ld = labels[np.where(of, lay.head[oe], lay.tail[oe])]
            comps = np.unique(ls[(ls == ld) & (sizes[ls] > 1)])
            count[comps] += 1
        return bool(count.max(initial=0) <= self.cycle_cap)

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
        if not math.isfinite(dist[goal]):
            return None
        path = [goal]
        while path[-1] != start:
            path.append(int(pred[path[-1]]))
        return path[::-1]

    def _station_free(self, v: int, i: int) -> bool:
        if self.goal_of.get(v, i) != i or self.leaving.get(v, i) != i:
            return False
        at = np.flatnonzero(self.docked_at == v)
        return bool(np.all(at == i))

    def _try_grant(self, i: int, goal: int) -> bool:
        start = int(self.docked_at[i])
        if not self._station_free(goal, i):
            return False
        verts = self._route(start, goal)
        if verts is None:
            return False
        trip = self._build_trip(start, goal, verts)
        arcs = [a for a, _ in trip.arcs]
        if any(self.arc_count[a ^ 1] > 0 for a in arcs) or not self._capacity_ok(i, arcs):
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
        self.grants += 1
        return True

    def _free_station(self, i: int, start: int) -> int:
        lay = self.layout
        best, best_d = -1, math.inf
        for v in lay.stations:
            v = int(v)
            if v == start or not self._station_free(v, i):
                continue
            d = lay.distance[start, v]
            if d < best_d:
                best, best_d = v, d
        return best

    def _requests(self, t: float, state: FleetState) -> None:
        n = state.n
        want = [i for i in range(n) if self.trip[i] is None and not state.dwelling[i]
                and state.goal[i] >= 0 and self.docked_at[i] >= 0 and self.docked_at[i] != state.goal[i]]
        for i in want:
            if math.isnan(self.request_since[i]):
                self.request_since[i] = t
        if not want:
            return
        want.sort(key=lambda k: (self.request_since[k], k))
        oldest = want[0]
        frozen = t - self.request_since[oldest] > self.freeze_after
        if frozen:
            self.freezes += 1
        for i in want:
            goal = int(state.goal[i])
            if frozen and i != oldest:
                blocker = [k for k in want if self.docked_at[k] == int(state.goal[oldest])]
                if i not in blocker:
                    continue
            held_by_docked = bool(np.any((self.docked_at == goal) & (np.arange(n) != i)))
            late = held_by_docked and t - self.request_since[i] > 2.0 * self.settings.dwell + 1.0
            if self.tried[i] == (self.version, goal, late):
                continue  # nothing changed since its last refusal
            self.tried[i] = (self.version, goal, late)
            if late:
                # Its goal is taken by a docked AGV: go to a free station meanwhile.
                alt = self._free_station(i, int(self.docked_at[i]))
                if alt >= 0:
                    goal = alt
            if self._try_grant(i, goal):
                if goal != int(state.goal[i]):
                    self.detours += 1
                self.request_since[i] = np.nan
            else:
                self.refusals += 1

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
                "freezes": self.freezes, "zones": int(self.n_zones), "cycle_cap": self.cycle_cap,
                "oriented_edges": self.oriented_edges}


class OneWayZonesMethod(ZonesMethod):
    """Blocking zones on the field method's one-way circulation (``orientation='auto'``): the
    same routes and reservation rules as the field method, so that the comparison isolates
    the junction (one AGV per junction block here, two in a junction region there)."""

    name = "zones_oneway"

    def __init__(self):
        super().__init__(orientation="auto")
