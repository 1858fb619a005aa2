"""The field method: lanes, junction regions and acyclic route reservations (docs/fleet_design.md 4).

Each AGV is docked (at a station, no reservation) or in flight along a reserved route to its
goal station. Speeds come from the following field (`fleet.lanes`) with the budgets: the AGV
ahead along the route, the goal, the stop line before a junction it is not admitted to, and
the virtual platoon gap behind the first AGV of its junction pair (`fleet.junction`). A route
is granted only while the reserved directed lanes stay consistent in direction and every
strongly connected set of them holds fewer AGVs than its least cycle weight, which makes waiting
acyclic (Lemma 5); a fairness rule that protects the next grant of the oldest overdue leg bounds
every wait (Theorem 1). An AGV whose route meets a reservation head-on may drive to the junction
before the opposed lane and hold there, its route's rest claimed (4.7).
"""

from __future__ import annotations

import math

import numpy as np

from .junction import JunctionRegions
from .lanes import barrier_speed, braking_distance, horizon, rest_to_rest_time
from .layout import FleetLayout, least_directed_cycle, route_from_predecessors
from .simulator import Command, FleetMethod, FleetMethodError, FleetSettings, FleetState

#: Route reservation attempts per step (each costs one strong-components pass, O(V + E)).
ATTEMPTS_PER_STEP = 3
#: Detour searches per step (each a Dijkstra, O(E log V)).
DETOURS_PER_STEP = 1
#: Longest detour accepted instead of waiting, as a multiple of the shortest route.
DETOUR_FACTOR = 1.5
#: Orient the layout's cycles one way when routes get at most this much longer on average.
MAX_STRETCH = 2.5
#: The fairness time T_f as a multiple of the longest order 2 D / v_max + 2 tau (4.3), for the
#: field method and the zones peers. Two gains 7 % at warehouse N = 20 and 8 % at N = 53 but
#: doubles the longest wait on random layouts (docs/fleet_design.md section 6): one is kept.
FAIRNESS = 1.0
#: orientation="auto" circulates one way when N exceeds this fraction of the stations (measured
#: crossover on the shipped layouts, docs/fleet_design.md 4.4); below it every lane is two-way.
CIRCULATE_ABOVE = 0.4
#: Look-ahead hops along a route beyond the current edge.
HOPS = 3
#: Staging (4.5): least time a wait at a free station nearer the goal must save (s), over the
#: rest-to-rest estimate, before it is taken instead of waiting where the AGV stands.
STAGE_GAIN = 2.0
#: Staging only while at least this many other stations are free (one stays free for evictions).
STAGE_FREE = 2
#: Holding (4.7): least time of its head-on wait an AGV must be able to drive towards its goal
#: (s) before it holds short of the opposed lane instead of waiting docked (measured with the hold
#: tried before the detour: 0 s cost 1.6 % on the warehouse at N = 8, 4 s was neutral or better on
#: every shipped layout; with the hold after it, as now, 0, 2 and 4 s measured alike).
HOLD_GAIN = 4.0
#: Holding: least length beyond 2 delta of the lane a holder stops on (m), far above the
#: following field's stopping margin (5e-10 m) and the region release tolerance.
HOLD_CLEARANCE = 1e-6
#: Giving way (4.8): least time the docked AGV's head-on wait must exceed the delays it causes
#: (s) before AGVs in flight towards it hold short so that it goes first.
GIVE_WAY_GAIN = 1.0
#: Giving way: most times an AGV holds short for others during one grant (bounds its delays).
GIVE_WAY_LIMIT = 3


def fairness_multiple(fairness) -> float:
    """The fairness time T_f's multiple of the longest order, checked.

    Parameters
    ----------
    fairness : float
        A finite positive number.

    Returns
    -------
    float
        ``fairness``; `ValueError` with the default when it is not a finite positive number.
    """
    if isinstance(fairness, bool) or not (isinstance(fairness, (int, float))
                                          and math.isfinite(fairness) and fairness > 0):
        raise ValueError(f"fairness={fairness!r}: the fairness time as a multiple of the "
                         f"longest order, a positive number (default {FAIRNESS})")
    return float(fairness)


class FieldMethod(FleetMethod):
    """Junction regions with the Y-graph navigation function, following field, reservations.

    Parameters
    ----------
    attempts_per_step : int
        Reservation attempts per control step.
    orientation : {"auto", "circulate", "hybrid", "none"}
        How routes use the one-way circulation (docs/fleet_design.md 4.4).
    fairness : float
        The fairness time T_f as a multiple of the longest order (4.3).
    staging : bool
        Wait for a held goal or a head-on reservation at a free station nearer the goal when
        that saves at least `STAGE_GAIN` seconds (4.5); False: wait where the AGV is docked.
    creep : bool
        A docked AGV that waits for its grant drives up its own dock spur to the stop line
        delta before the spur's base and waits there (4.6); False: it waits on the station
        vertex.
    hold : bool
        A docked AGV whose shortest route meets a reservation head-on is granted the lanes up
        to the junction before the first opposed lane, holds short of it and claims the rest
        until the opposed reservations are released (4.7); used only while the fleet is no
        larger than the layout's cycle capacity. False: it waits docked (or stages).
    give_way : bool
        With holding: the AGVs in flight whose reservations meet a docked AGV's route head-on
        hold short of it instead, so that the docked AGV goes first, when that saves more time
        than it costs (4.8). False: the docked AGV waits for them (or holds, detours, stages).
    """

    name = "field"

    def __init__(self, attempts_per_step: int = ATTEMPTS_PER_STEP, orientation: str = "auto",
                 fairness: float = FAIRNESS, staging: bool = True, creep: bool = True,
                 hold: bool = True, give_way: bool = True):
        self.staging = bool(staging)
        self.hold = bool(hold)
        self.give_way = bool(give_way)
        self.creep = bool(creep)
        self.fairness = fairness_multiple(fairness)
        if orientation not in ("auto", "circulate", "hybrid", "none"):
            raise ValueError(f"orientation={orientation!r}: choose 'auto' (the one-way "
                             "circulation above CIRCULATE_ABOVE AGVs per station, else two-way), "
                             "'circulate' (the circulation where it pays), 'hybrid' (shortest "
                             "routes, the circulation's when they conflict) or 'none' (two-way)")
        self.attempts_per_step = int(attempts_per_step)
        self.orientation = orientation

    # ------------------------------------------------------------------ setup
    def reset(self, layout: FleetLayout, state: FleetState, settings: FleetSettings) -> None:
        from scipy.sparse import csr_matrix  # noqa: F401  (fail early if scipy is missing)

        self.oriented_edges = 0
        self.route_stretch = 1.0
        self.circulation = None
        mode = self.orientation
        if mode == "auto":
            dense = state.n > CIRCULATE_ABOVE * len(layout.stations)
            mode = "circulate" if dense else "none"
        self.mode = mode
        if mode in ("circulate", "hybrid"):
            # Computed once per layout object (a benchmark runs many instances on one layout).
            cached = getattr(layout, "_circulation", None)
            if cached is None:
                from .orientation import orient

                direction, cost, two_way = orient(layout)
                oriented = None
                if direction is not None and cost <= MAX_STRETCH * two_way:
                    oriented = FleetLayout(layout.graph, direction=direction)
                cached = (oriented, cost / two_way if two_way > 0 else 1.0)
                layout._circulation = cached
            oriented, stretch = cached
            if oriented is not None:
                self.oriented_edges = int(np.count_nonzero(oriented.direction != layout.one_way))
                self.route_stretch = stretch
                if mode == "circulate":
                    layout = oriented
                else:
                    self.circulation = oriented
        self.layout = lay = layout
        self.settings = settings
        n = state.n
        self.n = n
        self.radius = settings.separation
        self.look = settings.separation + horizon(settings.separation, settings.max_speed,
                                                  settings.max_acceleration, settings.time_step)
        cap = min(lay.n_vertices, 32) + HOPS + 3  # grown on demand in _grant
        self.route_e = np.full((n, cap), -1, dtype=int)
        self.route_v = np.full((n, cap + 1), -1, dtype=int)
        self.route_cum = np.zeros((n, cap + 1))  # distance from the route's start to vertex k
        self.route_len = np.zeros(n, dtype=int)  # number of edges
        self.k = np.zeros(n, dtype=int)
        self.forward = np.zeros(n, dtype=bool)
        self.in_flight = np.zeros(n, dtype=bool)
        self.route_arcs_store: list[np.ndarray] = [np.zeros(0, dtype=int)] * n
        self.route_a = np.full((n, cap), -1, dtype=int)
        self.cycle_cap = lay.cycle_capacity(settings.separation)
        self.arc_count = np.zeros(2 * lay.n_edges, dtype=int)
        # Holding (4.7): the route index of the junction an AGV holds short of (-1: none), and
        # the claimed arcs beyond it, reserved for it but not yet driven.
        self.hold_at = np.full(n, -1, dtype=int)
        self.claim_count = np.zeros(2 * lay.n_edges, dtype=int)
        self.holding = self.hold and (self.cycle_cap is None or n <= self.cycle_cap)
        # Giving way (4.8): how often the AGV has held short for others since its grant.
        self.gave_way = np.zeros(n, dtype=int)
        self.holder = np.full(lay.n_vertices, -1, dtype=int)  # station vertex -> AGV
        here = state.at_vertex()
        self.holder[here] = np.arange(n)
        self.docked_at = here.copy()
        self.override = np.full(n, -1, dtype=int)
        # Start of each AGV's current order leg (its goal since then): the age the freeze uses,
        # kept through evictions so that a leg cannot be postponed for ever.
        self.leg_goal = state.goal.copy()
        self.leg_time = np.zeros(n)
        self.tried_version = np.full(n, -1, dtype=int)
        self.grant_time = np.zeros(n)
        self.version = 0
        self.regions = JunctionRegions(lay.n_vertices, n, self.radius, self.radius + self.look)
        d = lay.station_distances()
        longest = float(np.max(d[np.isfinite(d)])) if d.size else 0.0
        self.fair_wait = self.fairness * (2.0 * longest / settings.max_speed + 2.0 * settings.dwell)
        arc, src, dst, _ = lay.arcs()
        self.arc_src = np.zeros(2 * lay.n_edges, dtype=int)
        self.arc_dst = np.zeros(2 * lay.n_edges, dtype=int)
        self.arc_src[arc], self.arc_dst[arc] = src, dst
        self.arc_allowed = np.zeros(2 * lay.n_edges, dtype=bool)
        self.arc_allowed[arc] = True
        self.arc_len = np.concatenate([lay.length, lay.length])[
            np.argsort(np.concatenate([2 * np.arange(lay.n_edges), 2 * np.arange(lay.n_edges) + 1]))]
        self.spur_arc = np.repeat(lay.is_spur, 2)
        ends = lay.is_junction[lay.tail].astype(float) + lay.is_junction[lay.head]
        self.arc_w = np.repeat(np.maximum(lay.length / settings.separation - ends, 0.0), 2)
        self._set_cache = None
        # Edges an AGV out of service stands on or next to (4.9); None while every AGV is in service.
        self._blocked = None
        self._blocked_version = 0
        self._open_cache: dict = {}
        self.stats = {"grants": 0, "refused_attempts": 0, "detours": 0, "evictions": 0,
                      "freezes": 0, "admissions": 0, "circulation_routes": 0,
                      "stagings": 0, "creeps": 0, "holds": 0, "give_ways": 0,
                      "blocked_detours": 0}
        self._frozen = False

    # ------------------------------------------------------------------ reservations
    def _route_arcs(self, verts, lay=None) -> np.ndarray:
        lay = lay or self.layout
        return np.array([lay.arc_between(u, w) for u, w in zip(verts[:-1], verts[1:])], dtype=int)

    def _consistent(self, arcs: np.ndarray, guard: np.ndarray | None = None,
                    counted: bool = False) -> bool:
        """Direction consistency and the cycle capacity of the reserved union (4.3).

        No arc of the route may have its opposite reserved, and every strongly connected set K
        of reserved lanes (with the route added) may be used by at most c(K) AGVs in flight
        (their remaining routes), the route's AGV included: `cycle_cap` (the layout's girth
        bound) or, for a set holding more, its own `_set_capacity`. With ``guard`` (the arcs of
        the route the fairness rule protects, 4.3) the union must stay consistent with that
        route added too, counted as one more AGV in flight. ``counted``: the route's AGV is
        in flight already with these arcs in its remaining route (a holder's claim, 4.7), so it
        is not counted again.
        """
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import connected_components

        if self._blocked is not None and np.any(self._blocked[arcs // 2]):
            self._why = "blocked"  # past an AGV out of service (4.9)
            return False
        core = arcs[~self.spur_arc[arcs]]
        gcore = np.zeros(0, dtype=int) if guard is None else guard[~self.spur_arc[guard]]
        if np.any(self.arc_count[core ^ 1] > 0):
            self._why = "direction"
            return False
        holders = np.flatnonzero(self.hold_at >= 0)
        if holders.size and (np.any(self.claim_count[core ^ 1] > 0)
                             or np.any(self._held_lanes(holders)[core // 2])):
            self._why = "direction"  # opposed to a claim, or on a holder's lanes (4.7)
            return False
        if gcore.size and (np.any(self.arc_count[gcore ^ 1] > 0) or np.isin(core ^ 1, gcore).any()
                           or np.any(self.claim_count[gcore ^ 1] > 0)
                           or (holders.size and np.any(self._held_lanes(holders)[gcore // 2]))):
            self._why = "guard"
            return False
        self._why = "capacity"
        if self.cycle_cap is None:
            return True  # a tree: no cycle can form
        held = np.flatnonzero((self.arc_count > 0) & ~self.spur_arc)
        union = np.union1d(np.union1d(held, core), gcore)
        if union.size < 2:
            return True
        nv = self.layout.n_vertices
        src = self.arc_src[union]
        order = np.argsort(src, kind="stable")
        indptr = np.zeros(nv + 1, dtype=np.int32)
        np.cumsum(np.bincount(src, minlength=nv), out=indptr[1:])
        mat = csr_matrix((np.ones(union.size), self.arc_dst[union][order].astype(np.int32),
                          indptr), shape=(nv, nv))
        ncomp, labels = connected_components(mat, directed=True, connection="strong")
        if ncomp == nv:
            return True  # acyclic
        sizes = np.bincount(labels, minlength=ncomp)
        fl = np.flatnonzero(self.in_flight)
        cols = np.arange(self.route_a.shape[1])
        mask = (cols[None, :] >= self.k[fl, None]) & (cols[None, :] < self.route_len[fl, None])
        rem = self.route_a[fl][mask]
        owner = np.repeat(fl, mask.sum(axis=1))
        keep = ~self.spur_arc[rem]
        rem, owner = rem[keep], owner[keep]
        ls, ld = labels[self.arc_src[rem]], labels[self.arc_dst[rem]]
        inside = (ls == ld) & (sizes[ls] > 1)
        pairs = np.unique(owner[inside] * ncomp + ls[inside])
        count = np.bincount(pairs % ncomp, minlength=ncomp)
        for route in ((gcore,) if counted else (core, gcore)):
            cl, cd = labels[self.arc_src[route]], labels[self.arc_dst[route]]
            mine = np.unique(cl[(cl == cd) & (sizes[cl] > 1)])
            count[mine] += 1
        over = np.flatnonzero(count > self.cycle_cap)
        for comp in over:
            # The girth bound c is for the whole layout; a strongly connected set K of the
            # reserved lanes may hold more AGVs: up to its own least cycle weight (Lemma 5).
            inside = union[(labels[self.arc_src[union]] == comp) & (labels[self.arc_dst[union]] == comp)]
            if count[comp] > self._set_capacity(inside):
                if gcore.size:
                    self._why = "guard"
                return False
        return True

    def _set_capacity(self, arcs: np.ndarray) -> int:
        """Most AGVs in flight on the strongly connected set of reserved lanes ``arcs``:
        ``ceil(g_K) - 1``, g_K the least weight of a directed cycle inside it (weights as for
        `FleetLayout.cycle_capacity`; docs/fleet_design.md 4.3, condition 3).

        The least cycle weight is `fleet.layout.least_directed_cycle` (condition 2 leaves no
        edge reserved both ways, so no cycle runs along one edge and back). The last result is
        kept: a step often checks the same set several times.
        """
        arcs = np.unique(arcs)
        key = arcs.tobytes()
        cached = self._set_cache
        if cached is not None and cached[0] == key:
            return cached[1]
        g = least_directed_cycle(self.arc_src[arcs], self.arc_dst[arcs], self.arc_w[arcs],
                                 self.layout.n_vertices)
        cap = max(int(math.ceil(g - 1e-9)) - 1, 0) if math.isfinite(g) else self.n
        self._set_cache = (key, cap)
        return cap

    def _held_lanes(self, holders: np.ndarray) -> np.ndarray:
        """Edge mask of the lanes the AGVs ``holders`` still have to drive before the junction
        they hold short of (4.7): nobody else's route may use them."""
        mask = np.zeros(self.layout.n_edges, dtype=bool)
        for j in holders:
            mask[self.route_e[j, self.k[j]:self.hold_at[j]]] = True
        mask[self.layout.is_spur] = False
        return mask

    def _hold(self, i: int, verts, arcs, t: float, state: FleetState,
              guard: np.ndarray | None, wait: float | None = None) -> bool:
        """Holding (docs/fleet_design.md 4.7): grant AGV ``i`` the lanes of its route ``verts``
        (arcs ``arcs``) up to the junction v before the first arc opposed by a reservation, and
        claim the rest, if v is not the spur's base, nobody else has those lanes, no claim
        opposes the rest, no AGV that opposes the rest holds itself, the lanes meet conditions
        2-3 (and the fairness rule's guard), and it drives at least `HOLD_GAIN` seconds of its
        wait (``wait``: the head-on wait's lower bound, if known). Returns whether it was
        granted."""
        lay = self.layout
        lane = ~self.spur_arc[arcs]
        hit = np.flatnonzero(lane & (self.arc_count[arcs ^ 1] > 0))
        if hit.size == 0:
            return False
        m0 = int(hit[0])
        # At its stop line the holder must be released from the junction behind it (R past it,
        # 4.2) so that nobody waits for it there: its last lane longer than 2 delta.
        if m0 < 2 or not lay.is_junction[verts[m0]] \
                or lay.length[arcs[m0 - 1] // 2] < 2.0 * self.radius + HOLD_CLEARANCE:
            return False
        # Worth it only if it drives at least HOLD_GAIN seconds of its wait (the head-on wait's
        # lower bound of 4.5) that it would otherwise stand docked.
        w = self._headon_wait(state, i, int(verts[-1])) if wait is None else wait
        drive = float(self._travel_time(lay.length[arcs[:m0] // 2].sum() - self.radius))
        if min(w, drive) < HOLD_GAIN:
            return False
        if not self._may_hold(arcs[:m0][lane[:m0]], arcs[m0:][lane[m0:]], guard) \
                or not self._consistent(arcs[:m0], guard):
            return False
        self._grant(i, verts, arcs, t, hold=m0)
        self.stats["holds"] += 1
        return True

    def _may_hold(self, mine: np.ndarray, claim: np.ndarray, guard: np.ndarray | None,
                  own: int = 0) -> bool:
        """H2-H4 of a hold (4.7), which are G3-G5 of giving way (4.8), for the lane arcs ``mine``
        of the prefix and ``claim`` of the claim: nobody else has a reservation (``own``: the
        holder's own count on its prefix, 1 if it is in flight on it) or a claim on a prefix lane,
        either way; no claim and no holder's prefix opposes the claim (such a holder waits itself);
        with ``guard``, the claim opposes no arc of the protected route and the prefix shares no
        lane with it."""
        if np.any(self.arc_count[mine] > own) or np.any(self.arc_count[mine ^ 1] > 0) \
                or np.any(self.claim_count[mine] > 0) or np.any(self.claim_count[mine ^ 1] > 0) \
                or np.any(self.claim_count[claim ^ 1] > 0):
            return False
        for j in np.flatnonzero(self.hold_at >= 0):
            if np.isin(self.route_a[j, self.k[j]:self.hold_at[j]], claim ^ 1).any():
                return False
        if guard is not None:
            g = guard[~self.spur_arc[guard]]
            if np.isin(claim ^ 1, g).any() or np.isin(mine // 2, g // 2).any():
                return False
        return True

    def _give_way(self, i: int, verts, arcs, t: float, state: FleetState,
                  guard: np.ndarray | None) -> bool:
        """Giving way (docs/fleet_design.md 4.8): let docked AGV ``i`` go first on its shortest
        route ``verts`` (arcs ``arcs``), which meets reservations of AGVs in flight head-on.

        Each AGV j in flight whose remaining route has an arc opposed to it becomes a holder
        (4.7) short of the junction v before its first such arc, its route from v on claimed:
        if j has not reached that arc, can still stop at v's stop line, has given way fewer than
        `GIVE_WAY_LIMIT` times since its grant, its lane before v is longer than 2 delta, and
        nobody else has its lanes up to v (`_may_hold`); a holder already short of its opposed
        arcs keeps holding, if its claim opposes no arc of the fairness rule's protected route.
        Only when ``i``'s head-on wait (its lower bound, 4.5) exceeds the sum of the delays this
        causes (each j at best against ``i`` at best) by `GIVE_WAY_GAIN`, and
        ``i``'s route meets conditions 2-3 (and the fairness rule's guard) with those
        reservations turned into claims. Returns whether ``i`` was granted.
        """
        lay, s = self.layout, self.settings
        lane = ~self.spur_arc[arcs]
        opposed = arcs[lane] ^ 1
        g = None if guard is None else guard[~self.spur_arc[guard]]
        reach = np.concatenate([[0.0], np.cumsum(lay.length[arcs // 2])])
        plan, delay = [], 0.0
        for j in np.flatnonzero(self.in_flight):
            j = int(j)
            k, m = int(self.k[j]), int(self.route_len[j])
            hit = np.flatnonzero(np.isin(self.route_a[j, k:m], opposed))
            if hit.size == 0:
                continue
            p = k + int(hit[0])
            if self.gave_way[j] >= GIVE_WAY_LIMIT or p == k:
                return False
            h = int(self.hold_at[j])
            stop = h if h >= 0 else p
            to_stop = float(self.route_cum[j, stop]) - self._along(state, j) - self.radius
            claim = self.route_a[j, stop:m]
            core = claim[~self.spur_arc[claim]]
            if h >= 0:
                # A holder whose claim meets i's route keeps holding, if i's route does not oppose
                # the lanes it still drives and (G5) its claim opposes no arc of the protected
                # route: the guard refuses every grant until that claim is activated (lifting it
                # for i's check would let i delay it).
                if p < h or (g is not None and np.isin(core ^ 1, g).any()):
                    return False
            else:
                v, last = int(self.route_v[j, p]), int(self.route_a[j, p - 1])
                if not lay.is_junction[v] or self.spur_arc[last] or self.regions.ahead[j] == v \
                        or lay.length[last // 2] < 2.0 * self.radius + HOLD_CLEARANCE:
                    return False
                speed = abs(float(state.speed[j]))
                if speed * s.time_step + float(braking_distance(speed, s.max_acceleration, s.time_step)) \
                        > to_stop - HOLD_CLEARANCE:
                    return False  # too late to stop short of v
                mine = self.route_a[j, k:p]
                if not self._may_hold(mine[~self.spur_arc[mine]], core, guard, own=1):
                    return False
            # j's delay: i must have driven past the last of its arcs opposed to j's claim
            # before j arrives at its stop line (both at best).
            cross = np.flatnonzero(lane & np.isin(arcs ^ 1, core))
            clear = float(self._travel_time(reach[int(cross[-1]) + 1] + self.radius))
            delay += max(0.0, clear - max(to_stop, 0.0) / s.max_speed)
            plan.append((j, p if h < 0 else -1, claim))
        if not plan:
            return False
        if self._headon_wait(state, i, int(verts[-1])) - delay < GIVE_WAY_GAIN:
            return False
        for j, p, rest in plan:
            if p < 0:
                self.claim_count[rest] -= 1
            else:
                self.arc_count[rest] -= 1
                self.hold_at[j] = p
        if not self._consistent(arcs, guard):
            for j, p, rest in plan:
                if p < 0:
                    self.claim_count[rest] += 1
                else:
                    self.arc_count[rest] += 1
                    self.hold_at[j] = -1
            return False
        self._grant(i, verts, arcs, t)
        for j, p, rest in plan:
            self.claim_count[rest] += 1
            self.gave_way[j] += 1
        self.stats["give_ways"] += len(plan)
        return True

    def _activate(self) -> None:
        """End the holds whose claimed arcs meet conditions 2-3 now: they become reserved (4.7)."""
        for i in np.flatnonzero(self.hold_at >= 0):
            i = int(i)
            claim = self.route_a[i, self.hold_at[i]:self.route_len[i]]
            self.claim_count[claim] -= 1
            if self._consistent(claim, counted=True):
                self.arc_count[claim] += 1
                self.hold_at[i] = -1
                self.version += 1
            else:
                self.claim_count[claim] += 1

    def _detour(self, start: int, goal: int):
        """Shortest route avoiding arcs whose opposite is reserved or claimed, the lanes of
        holders and the edges blocked by AGVs out of service (None if there is none)."""
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import dijkstra

        lay = self.layout
        back = np.arange(2 * lay.n_edges) ^ 1
        ok = self.arc_allowed & ~(((self.arc_count[back] > 0) | (self.claim_count[back] > 0))
                                  & ~self.spur_arc)
        holders = np.flatnonzero(self.hold_at >= 0)
        if holders.size:
            ok &= ~np.repeat(self._held_lanes(holders), 2)
        if self._blocked is not None:
            ok &= ~np.repeat(self._blocked, 2)
        arcs = np.flatnonzero(ok)
        nv = lay.n_vertices
        mat = csr_matrix((self.arc_len[arcs], (self.arc_src[arcs], self.arc_dst[arcs])),
                         shape=(nv, nv))
        dist, pred = dijkstra(mat, directed=True, indices=start, return_predecessors=True)
        return route_from_predecessors(dist, pred, start, goal)

    def _grow(self, m: int) -> None:
        """Widen the route arrays to hold a route of ``m`` edges (plus the look-ahead)."""
        cap = self.route_e.shape[1]
        if m + HOPS + 3 <= cap:
            return
        extra = max(cap, m + HOPS + 3 - cap)
        pad = ((0, 0), (0, extra))
        self.route_e = np.pad(self.route_e, pad, constant_values=-1)
        self.route_a = np.pad(self.route_a, pad, constant_values=-1)
        self.route_v = np.pad(self.route_v, pad, constant_values=-1)
        self.route_cum = np.pad(self.route_cum, pad)

    def _grant(self, i: int, verts, arcs, t: float, hold: int = -1) -> None:
        lay = self.layout
        m = len(arcs)
        self._grow(m)
        self.route_v[i, :m + 1] = verts
        self.route_e[i, :m] = arcs // 2
        self.route_e[i, m:] = -1
        self.route_cum[i, :m + 1] = np.concatenate([[0.0], np.cumsum(lay.length[arcs // 2])])
        self.route_len[i] = m
        self.k[i] = 0
        self.forward[i] = (arcs[0] % 2) == 0
        if hold >= 0:
            self.arc_count[arcs[:hold]] += 1
            self.claim_count[arcs[hold:]] += 1
        else:
            self.arc_count[arcs] += 1
        self.hold_at[i] = hold
        self.route_arcs_store[i] = arcs
        self.route_a[i, :m] = arcs
        self.route_a[i, m:] = -1
        self.in_flight[i] = True
        self.gave_way[i] = 0
        self.holder[verts[-1]] = i
        self.grant_time[i] = t
        self.version += 1
        self.stats["grants"] += 1

    def _target(self, state: FleetState) -> np.ndarray:
        return np.where(self.override >= 0, self.override, state.goal)

    def _try(self, i: int, goal: int, t: float, state: FleetState,
             guard: np.ndarray | None = None) -> bool:
        lay = self.layout
        if self.holder[goal] >= 0 and self.holder[goal] != i:
            return False
        start = int(self.docked_at[i])
        verts = lay.route(start, goal)
        arcs = self._route_arcs(verts)
        ok = self._consistent(arcs, guard)
        if not ok and self._why == "direction" and self.circulation is not None:
            # Hybrid: the shortest route meets a reservation head-on; the circulation's route
            # (consistent with every other circulation route) instead, if it is consistent now.
            verts_c = self.circulation.route(start, goal)
            arcs_c = self._route_arcs(verts_c, self.circulation)
            if self._consistent(arcs_c, guard):
                self.stats["circulation_routes"] += 1
                self._grant(i, verts_c, arcs_c, t)
                return True
            ok = self._consistent(arcs, guard)  # restores _why for the shortest route
        if not ok and self._why == "blocked":
            # An AGV out of service stands on the route (4.9): any route around it, however long,
            # beats waiting for a vehicle that may never move again.
            detour = self._detour(start, goal)
            if detour is None:
                return False
            d_arcs = self._route_arcs(detour)
            if not self._consistent(d_arcs, guard):
                return False
            self.stats["blocked_detours"] += 1
            self._grant(i, detour, d_arcs, t)
            return True
        if not ok:
            if self._why != "direction":
                return False
            why, held = "direction", False
            if self.holding and self.give_way and self._give_way(i, verts, arcs, t, state, guard):
                return True
            if self._detours_left > 0:
                self._detours_left -= 1
                detour = self._detour(start, goal)
                d_arcs = None if detour is None else self._route_arcs(detour)
                if d_arcs is not None and lay.length[d_arcs // 2].sum() \
                        / max(lay.distance[start, goal], 1e-12) <= DETOUR_FACTOR:
                    if self.holding:
                        # Hold (4.7) rather than detour when the detour costs more time than the
                        # head-on wait's lower bound (4.5).
                        wait = self._headon_wait(state, i, goal)
                        extra = float(self._travel_time(lay.length[d_arcs // 2].sum())
                                      - self._travel_time(lay.distance[start, goal]))
                        if extra > wait:
                            held = True
                            if self._hold(i, verts, arcs, t, state, guard, wait):
                                return True
                    if self._consistent(d_arcs, guard):
                        self.stats["detours"] += 1
                        self._grant(i, detour, d_arcs, t)
                        return True
                    why = self._why
            # No detour: hold short of the opposed lane on the shortest route (4.7).
            if self.holding and not held and self._hold(i, verts, arcs, t, state, guard):
                return True
            self._why = why
            return False
        self._grant(i, verts, arcs, t)
        return True

    def _along(self, state: FleetState, j: int) -> float:
        """Distance AGV ``j`` (in flight) has covered along its route."""
        e = int(state.edge[j])
        d = float(state.dist[j])
        along = d if self.forward[j] else float(self.layout.length[e]) - d
        return float(self.route_cum[j, self.k[j]]) + along

    def _held_wait(self, state: FleetState, h: int, g: int) -> float:
        """A lower bound on the time until station ``g``, held by AGV ``h``, is free (4.5)."""
        lay, s = self.layout, self.settings
        spur = lay.station_edge[lay.station_of_vertex[g]]
        out = float(lay.length[spur]) / s.max_speed if spur >= 0 else 0.0
        if not self.in_flight[h]:
            # Docked at g (its dwell left is not known here): it has to leave the spur, from
            # where it stands on it (a creeping AGV may be up to delta before the base, 4.6).
            if spur >= 0 and state.edge[h] == spur:
                up = state.dist[h] if lay.tail[spur] == g else lay.length[spur] - state.dist[h]
                return max(float(lay.length[spur] - up), 0.0) / s.max_speed
            return out
        m = int(self.route_len[h])
        if int(self.route_v[h, m]) != g:
            return 0.0  # leaving g: off the spur soon
        rest = float(self.route_cum[h, m]) - self._along(state, h)
        return rest / s.max_speed + s.dwell + out

    def _headon_wait(self, state: FleetState, i: int, g: int) -> float:
        """A lower bound on the time until no reservation opposes AGV ``i``'s shortest route to
        ``g``: every AGV with an opposed arc ahead must drive past the last one (4.5)."""
        lay = self.layout
        flying = np.flatnonzero(self.in_flight)
        if flying.size == 0:
            return 0.0
        verts = lay.route(int(self.docked_at[i]), g)
        arcs = self._route_arcs(verts)
        # One extra False entry: the routes' padding (-1) indexes it.
        opposed = np.zeros(2 * lay.n_edges + 1, dtype=bool)
        opposed[arcs[~self.spur_arc[arcs]] ^ 1] = True
        ahead = self.route_a[flying]
        col = np.arange(ahead.shape[1])
        hit = opposed[ahead] & (col >= self.k[flying, None]) & (col < self.route_len[flying, None])
        met = hit.any(axis=1)
        if not met.any():
            return 0.0
        j = flying[met]
        last = ahead.shape[1] - 1 - np.argmax(hit[met, ::-1], axis=1)  # each one's last opposed arc
        e = state.edge[j]
        on_edge = np.where(self.forward[j], state.dist[j], lay.length[e] - state.dist[j])
        along = self.route_cum[j, self.k[j]] + on_edge
        rest = (self.route_cum[j, last + 1] - along) / self.settings.max_speed
        return max(0.0, float(rest.max()))

    def _travel_time(self, d):
        """Rest-to-rest time over distance ``d`` at v_max and a_max (the ideal, no stops)."""
        return rest_to_rest_time(d, self.settings.max_speed, self.settings.max_acceleration)

    def _stage(self, i: int, g: int, t: float, state: FleetState, wait: float, avoid,
               guard) -> int:
        """Staging (docs/fleet_design.md 4.5): grant AGV ``i`` (docked, dwell over, its route to
        ``g`` not grantable now, ``wait`` a lower bound on how long that lasts) a route to the
        free station f that saves it most time -- ``wait + T(d(s, g)) - max(T(d(s, f)), wait)
        - T(d(f, g))``, at least `STAGE_GAIN`, with d(f, g) < d(s, g) -- if that route meets
        conditions 1-3 (and the fairness rule's guard). Returns the reservation checks spent
        (at most 2)."""
        lay = self.layout
        start = int(self.docked_at[i])
        free = lay.stations[self.holder[lay.stations] < 0]
        if len(avoid):
            free = free[~np.isin(free, np.asarray(avoid, dtype=int))]
        free = free[(free != g) & (free != start)]
        if free.size < STAGE_FREE:
            return 0  # keep a free station for the evictions (4.3)
        d_sg = float(lay.distance[start, g])
        d_sf = lay.distance[start, free]
        d_fg = lay.distance[free, g]
        ok = np.isfinite(d_sf) & np.isfinite(d_fg) & (d_fg < d_sg - 1e-9)
        if not ok.any():
            return 0
        free, d_sf, d_fg = free[ok], d_sf[ok], d_fg[ok]
        gain = wait + self._travel_time(d_sg) - np.maximum(self._travel_time(d_sf), wait) \
            - self._travel_time(d_fg)
        best = np.argsort(-gain, kind="stable")[:2]
        tries = 0
        for b in best:
            if gain[b] < STAGE_GAIN:
                break
            f = int(free[b])
            verts = lay.route(start, f)
            arcs = self._route_arcs(verts)
            tries += 1
            if self._consistent(arcs, guard):
                self.override[i] = f
                self.stats["stagings"] += 1
                self._grant(i, verts, arcs, t)
                return tries
        return tries

    def _free_station(self, i: int, towards: int = -1, avoid=()) -> int:
        """The free station nearest to AGV ``i`` (by way of it, towards ``towards``), or -1.

        Stations in ``avoid`` (those the fairness rule protects, 4.3) are never chosen.
        """
        lay = self.layout
        free = lay.stations[self.holder[lay.stations] < 0]
        if len(avoid):
            free = free[~np.isin(free, np.asarray(avoid, dtype=int))]
        if free.size == 0:
            return -1
        if self._blocked is not None:
            # Only stations it can reach around the AGVs out of service (4.9).
            d = self._open_paths(int(self.docked_at[i]))[0][free]
            free, d = free[np.isfinite(d)], d[np.isfinite(d)]
            if free.size == 0:
                return -1
            if towards >= 0 and np.isfinite(self._open_paths(towards)[0][free]).all():
                d = d + self._open_paths(towards)[0][free]  # from f on it is the same graph
            return int(free[np.argmin(d)])
        d = lay.distance[self.docked_at[i], free]
        if towards >= 0:
            d = d + lay.distance[free, towards]
        return int(free[np.argmin(d)])

    def _guard(self, t: float, state: FleetState, oldest: int, target: np.ndarray):
        """The fairness rule's protected grant for the overdue leg of AGV ``oldest`` (4.3).

        Returns ``(agent, arcs, stations)``: the next grant the overdue leg needs -- the
        eviction of the docked AGV holding its goal, or its own route -- and the stations no
        other grant may take (its goal, and the eviction's free station). Sends that docked AGV
        to a free station if its dwell is over and it has none (``override``).
        """
        lay = self.layout
        g = int(state.goal[oldest])
        h = int(self.holder[g])
        if h >= 0 and state.out_of_service[h]:
            return None  # the leg waits for a vehicle out of service: no grant of others helps (4.9)
        if h >= 0 and h != oldest and not self.in_flight[h] and self.docked_at[h] == g \
                and not state.dwelling[h]:
            f = int(self.override[h])
            if f < 0 or (self.holder[f] >= 0 and self.holder[f] != h):
                f = self._free_station(h, int(state.goal[h]), avoid=(g,))
                if f < 0:
                    return None  # every other station is held; one frees when an AGV arrives
                if self.override[h] < 0:
                    self.stats["evictions"] += 1
                self.override[h] = f
                self.tried_version[h] = -1  # a new request: tried at once
                target[h] = f
            verts = self._open_route(g, f)
            return None if verts is None else (h, self._route_arcs(verts), (g, f))
        verts = self._open_route(int(self.docked_at[oldest]), g)
        return None if verts is None else (oldest, self._route_arcs(verts), (g,))

    def _servable(self, i: int, state: FleetState) -> bool:
        """Whether docked AGV ``i``'s leg can be served while AGVs are out of service: its goal
        is not held by one of them and a route to it avoids their blocked edges (4.9)."""
        g = int(state.goal[i])
        if g < 0:
            return False
        h = int(self.holder[g])
        if h >= 0 and h != i and state.out_of_service[h]:
            return False
        return self._open_route(int(self.docked_at[i]), g) is not None

    def service(self, state: FleetState):
        """What a dispatcher can still have served while AGVs are out of service (4.9).

        Returns
        -------
        None, or (held, group, unservable)
            None while every AGV is in service. Else ``held``: the station vertices an AGV out of
            service holds; ``group``: per vertex, the label of its strongly connected set of the
            lanes that avoid the blocked edges (a leg from u to w, and back, can be routed only if
            ``group[u] == group[w]``); ``unservable``: the docked AGVs whose current leg cannot be
            served (`_servable`), which wait until the AGVs out of service are back.
        """
        if self._blocked is None:
            return None
        from scipy.sparse.csgraph import connected_components

        _, group = connected_components(self._open_lanes(), directed=True, connection="strong")
        stations = self.layout.stations
        h = self.holder[stations]
        held = stations[(h >= 0) & state.out_of_service[np.maximum(h, 0)]]
        docked = np.flatnonzero(~self.in_flight & (state.goal >= 0) & ~state.out_of_service & ~state.dwelling)
        unservable = np.array([i for i in docked if not self._servable(int(i), state)], dtype=int)
        return held, group, unservable

    def _open_route(self, start: int, goal: int):
        """The shortest route from ``start`` to ``goal``; while AGVs are out of service, the
        shortest that avoids their blocked edges (None if there is none: 4.9)."""
        if self._blocked is None:
            return self.layout.route(start, goal)
        dist, pred = self._open_paths(start)
        return route_from_predecessors(dist, pred, start, goal)

    def _open_lanes(self):
        """The arcs that avoid the blocked edges (4.9) as a sparse matrix of their lengths."""
        from scipy.sparse import csr_matrix

        arcs = np.flatnonzero(self.arc_allowed & ~np.repeat(self._blocked, 2))
        nv = self.layout.n_vertices
        return csr_matrix((self.arc_len[arcs], (self.arc_src[arcs], self.arc_dst[arcs])), shape=(nv, nv))

    def _open_paths(self, start: int):
        """Distances and predecessors from ``start`` over the arcs that avoid the blocked edges
        (4.9); cached until the blocked edges change."""
        key = (start, self._blocked_version)
        hit = self._open_cache.get(key)
        if hit is not None:
            return hit
        from scipy.sparse.csgraph import dijkstra

        hit = dijkstra(self._open_lanes(), directed=True, indices=start, return_predecessors=True)
        if len(self._open_cache) > 4 * self.n + 64:
            self._open_cache.clear()
        self._open_cache[key] = hit
        return hit

    def _reservations(self, t: float, state: FleetState) -> None:
        """Grant route reservations to docked AGVs (docs/fleet_design.md 4.3, with the
        fairness rule)."""
        target = self._target(state)
        docked = ~self.in_flight
        changed = state.goal != self.leg_goal
        self.leg_goal[changed] = state.goal[changed]
        self.leg_time[changed] = t
        want = docked & ~state.dwelling & (target >= 0) & (target != self.docked_at) & ~state.out_of_service
        waiting = np.flatnonzero(want)
        if waiting.size == 0:
            self._frozen = False
            return
        # AGVs out of service, and those whose route passes one, are not waited for (4.9).
        flight_age = np.where(self.in_flight & ~self._stuck(state), t - self.grant_time, 0.0)
        if np.any(flight_age > 2.0 * self.fair_wait):
            # Freeze: no grant until the AGVs in flight too long have arrived.
            if not self._frozen:
                self.stats["freezes"] += 1
            self._frozen = True
            return
        waiting = waiting[np.lexsort((waiting, self.leg_time[waiting]))]
        oldest = int(waiting[0])
        if self._blocked is not None:
            # The fairness rule serves the oldest leg that can be served at all (4.9).
            oldest = next((int(i) for i in waiting if self._servable(int(i), state)), -1)
        overdue = oldest >= 0 and t - self.leg_time[oldest] > self.fair_wait and state.goal[oldest] >= 0
        guard = None
        if overdue:
            # Fairness: the oldest leg goes straight for its goal (never evicted), and its next
            # grant (the eviction of its goal's holder, or its own route) is protected: every
            # other grant must leave the reserved lanes consistent with that route added and
            # may not take its stations.
            self.override[oldest] = -1
            target[oldest] = state.goal[oldest]
            if not self._frozen:
                self.stats["freezes"] += 1
            guard = self._guard(t, state, oldest, target)
            if guard is not None:
                want = docked & ~state.dwelling & (target >= 0) & (target != self.docked_at) \
                    & ~state.out_of_service
                waiting = np.flatnonzero(want)
                waiting = waiting[np.lexsort((waiting, self.leg_time[waiting]))]
        self._frozen = overdue
        protected = guard[2] if guard is not None else ()
        agent = guard[0] if guard is not None else -1
        evicted = waiting[(self.override[waiting] >= 0) & (waiting != agent)]
        normal = waiting[(self.override[waiting] < 0) & (waiting != agent)]
        first = np.array([agent] if agent >= 0 and want[agent] else [], dtype=int)
        attempts = 0
        late = oldest if overdue else -1  # the overdue leg goes straight for its goal
        self._detours_left = DETOURS_PER_STEP
        for i in np.concatenate([first, evicted, normal]):
            if attempts >= self.attempts_per_step:
                break
            i = int(i)
            mine = i == agent
            g = int(target[i])
            if not mine and g in protected:
                if self.override[i] >= 0:
                    f = self._free_station(i, int(state.goal[i]), avoid=protected)
                    if f >= 0:
                        self.override[i] = f
                        self.tried_version[i] = -1  # a new request: tried at once
                continue
            h = int(self.holder[g])
            if h >= 0 and h != i:
                if self.override[i] >= 0:
                    # The free station it was sent to has been taken meanwhile: another one.
                    f = self._free_station(i, int(state.goal[i]), avoid=protected)
                    if f >= 0:
                        self.override[i] = f
                        self.tried_version[i] = -1  # a new request: tried at once
                    continue
                if not self.in_flight[h] and not state.dwelling[h] and self.docked_at[h] == g \
                        and self.override[h] < 0 and not (overdue and h == oldest):
                    tg = int(target[h])
                    other = int(self.holder[tg]) if tg >= 0 else -1
                    if tg < 0 or (other >= 0 and other != h) or (
                            self._blocked is not None and not self._servable(h, state)):
                        f = self._free_station(h, tg, avoid=protected)
                        if f >= 0 and (tg < 0 or self.layout.may_evict(
                                int(self.docked_at[h]), f, tg, self.settings.separation,
                                bool(self.in_flight.any()))):
                            self.override[h] = f
                            self.tried_version[h] = -1  # a new request: tried at once
                            self.stats["evictions"] += 1
                if self.staging and not mine and i != late and self.tried_version[i] != self.version \
                        and attempts < self.attempts_per_step:
                    # Staging (4.5): wait for the goal's holder at a free station nearer the goal.
                    tries = self._stage(i, g, t, state, self._held_wait(state, h, g), protected,
                                        None if agent < 0 else guard[1])
                    attempts += tries
                    if tries and not self.in_flight[i]:
                        self.tried_version[i] = self.version
                continue
            if self.tried_version[i] == self.version:
                continue
            attempts += 1
            if not self._try(i, g, t, state, None if (agent < 0 or mine) else guard[1]):
                self.tried_version[i] = self.version
                self.stats["refused_attempts"] += 1
                if self.staging and not mine and i != late and self.override[i] < 0 \
                        and self._why == "direction" \
                        and attempts < self.attempts_per_step:
                    wait = self._headon_wait(state, i, g)
                    attempts += self._stage(i, g, t, state, wait, protected,
                                            None if agent < 0 else guard[1])

    # ------------------------------------------------------------------ progress
    def _progress(self, state: FleetState) -> None:
        """Advance route indices after vertex transitions; release arcs, stations, regions."""
        lay = self.layout
        fl = np.flatnonzero(self.in_flight)
        if fl.size == 0:
            return
        moved = fl[state.edge[fl] != self.route_e[fl, self.k[fl]]]
        for i in moved:
            i = int(i)
            k0 = int(self.k[i])
            ahead = np.flatnonzero(self.route_e[i, k0:int(self.route_len[i])] == state.edge[i])
            if ahead.size == 0:
                # Only a controller state older than the AGV's move gets here (a replica restored
                # one step late: the AGV had finished this route and taken another). Refused before
                # any arc is released: the state stays the consistent one a replica can be taken
                # from (advanced past its route's end, two regions' replicas were refused by each
                # other for ever: 1,374 failed steps each, no order done).
                raise FleetMethodError(
                    f"AGV {i} is on edge {lay.edge_names[int(state.edge[i])]}, past the end of the route "
                    "this controller holds for it: its state is older than the AGV's (take a current replica)")
            # The arcs passed: from the route index to the AGV's edge, its first occurrence ahead.
            for k in range(k0, k0 + int(ahead[0])):
                arc = self.route_arcs_store[i][k]
                self.arc_count[arc] -= 1
                v = int(self.route_v[i, k + 1])
                self.regions.passed(i, v)
                if k == 0:
                    s0 = int(self.route_v[i, 0])
                    if self.holder[s0] == i:
                        self.holder[s0] = -1
                self.k[i] = k + 1
                self.version += 1
            k = int(self.k[i])
            self.forward[i] = (self.route_arcs_store[i][k] % 2) == 0
        # Release regions R past the junction.
        beh = fl[self.regions.behind[fl] >= 0]
        if beh.size:
            past = np.where(self.forward[beh], state.dist[beh],
                            lay.length[state.edge[beh]] - state.dist[beh])
            for i in beh[past >= self.radius - 1e-12]:
                self.regions.release(int(i), int(self.regions.behind[i]))
        # Arrivals at the route's end.
        here = state.at_vertex()
        end = self.route_v[fl, self.route_len[fl]]
        arrived = fl[(here[fl] == end) & (self.k[fl] == self.route_len[fl] - 1)]
        for i in arrived:
            i = int(i)
            k = int(self.k[i])
            self.arc_count[self.route_arcs_store[i][k]] -= 1
            for v in (self.regions.ahead[i], self.regions.behind[i]):
                if v >= 0:
                    self.regions.release(i, int(v))
            if k == 0:
                s0 = int(self.route_v[i, 0])
                if self.holder[s0] == i:
                    self.holder[s0] = -1
            self.in_flight[i] = False
            self.docked_at[i] = int(self.route_v[i, self.route_len[i]])
            if self.override[i] == self.docked_at[i]:
                self.override[i] = -1
            self.route_len[i] = 0
            self.version += 1

    # ------------------------------------------------------------------ motion
    def _coordinate(self, state: FleetState, i: int, v: int) -> float:
        """Signed coordinate of AGV ``i`` along its route through junction ``v`` (4.2)."""
        lay = self.layout
        e = int(state.edge[i])
        along = float(state.dist[i] if self.forward[i] else lay.length[e] - state.dist[i])
        if self.regions.behind[i] == v:
            return along
        k = int(self.k[i])
        ahead = np.flatnonzero(self.route_v[i, k + 1:self.route_len[i] + 1] == v)
        m = k + 1 + int(ahead[0])
        to_next = lay.length[e] - along
        return -(to_next + float(self.route_cum[i, m] - self.route_cum[i, k + 1]))

    def _can_follow(self, state: FleetState, q: int, p: int, v: int) -> bool:
        """Whether AGV ``q`` can keep the virtual platoon gap behind ``p`` through junction
        ``v`` (4.2): its braking distance B(|v_q|) within s_p - s_q - delta (Lemma 1)."""
        s = self.settings
        gap = self._coordinate(state, p, v) - self._coordinate(state, q, v) - s.separation
        stop = float(braking_distance(abs(float(state.speed[q])), s.max_acceleration, s.time_step))
        return stop <= gap + 1e-12

    def _budgets(self, state: FleetState, fl: np.ndarray):
        """Budgets of the AGVs ``fl`` in flight, and the junction each should request (or -1)."""
        lay, s = self.layout, self.settings
        index = state.index
        k = self.k[fl]
        e = state.edge[fl]
        fwd = self.forward[fl]
        d = state.dist[fl]
        to_next = np.where(fwd, lay.length[e] - d, d)
        route_len = self.route_len[fl]
        budget = to_next + self.route_cum[fl, route_len] - self.route_cum[fl, k + 1]
        hold = self.hold_at[fl]
        holds = hold >= 0
        if holds.any():
            # A holder (4.7) drives only to the stop line of the junction it holds short of and
            # does not request it: its look-ahead ends there.
            short = to_next + self.route_cum[fl, np.maximum(hold, 0)] - self.route_cum[fl, k + 1] \
                - self.radius
            budget = np.where(holds, np.minimum(budget, short), budget)
            route_len = np.where(holds, hold, route_len)
        lead = index.neighbour_on_edge(fl, fwd)
        has = lead >= 0
        gap = np.where(has, np.abs(state.dist[np.maximum(lead, 0)] - d), np.inf)
        budget = np.minimum(budget, gap - s.separation)
        adm = self.regions.ahead[fl]
        reach = to_next.copy()
        blocked = has.copy()      # an AGV ahead on this edge shadows everything beyond it
        stopped = np.zeros(fl.size, dtype=bool)
        request = np.full(fl.size, -1, dtype=int)
        last_col = self.route_e.shape[1] - 1
        for h in range(HOPS):
            col = k + 1 + h
            live = (col <= route_len) & (reach - self.radius <= self.look)
            if not live.any():
                break
            vk = self.route_v[fl, np.minimum(col, last_col)]
            # Stop line of the first junction ahead it is not admitted to; it may request it
            # only when it holds no other admission ahead (one at a time).
            need = live & lay.is_junction[np.maximum(vk, 0)] \
                & (adm != vk) & ~stopped
            budget = np.where(need, np.minimum(budget, reach - self.radius), budget)
            request = np.where(need & (adm < 0), vk, request)
            stopped |= need
            go = live & (col < route_len) & ~blocked
            if not go.any():
                break
            ne = np.maximum(self.route_e[fl, np.minimum(col, last_col)], 0)
            at_tail = lay.tail[ne] == vk
            who = np.where(at_tail, index.first[ne], index.last[ne])
            wd = state.dist[np.maximum(who, 0)]
            far = np.where(at_tail, wd, lay.length[ne] - wd)
            found = go & (who >= 0)
            budget = np.where(found, np.minimum(budget, reach + far - s.separation), budget)
            blocked |= found
            reach = np.where(go, reach + lay.length[ne], np.inf)
        # The second of a pair keeps the virtual platoon gap until it has passed v.
        reg = self.regions
        sel = np.flatnonzero(adm >= 0)
        if sel.size:
            sel = sel[reg.second[adm[sel]] == fl[sel]]
            for j in sel:
                v = int(adm[j])
                p = int(reg.first[v])
                gapv = self._coordinate(state, p, v) - self._coordinate(state, int(fl[j]), v)
                budget[j] = min(budget[j], gapv - s.separation)
        # Only the front AGV of an edge may request (the one behind waits for it).
        front = (lead < 0) | (reg.ahead[np.maximum(lead, 0)] == request) | (request < 0)
        request = np.where(front, request, -1)
        if holds.any():
            request = np.where(holds & (request == self.route_v[fl, np.maximum(hold, 0)]), -1, request)
        return budget, request

    def _blocked_edges(self, state: FleetState) -> np.ndarray | None:
        """Edges no new route may use while AGVs are out of service (4.9).

        Those an AGV out of service stands on and the rest of its route (reserved for it until it
        is back), every edge at a vertex it is within a junction region's admission distance of,
        and, until nothing changes, the remaining routes of the AGVs in flight that use a blocked
        edge (they wait for it: a route behind them would wait too).
        """
        out = np.flatnonzero(state.out_of_service)
        if out.size == 0:
            return None
        lay = self.layout
        blocked = np.zeros(lay.n_edges, dtype=bool)
        e = state.edge[out]
        blocked[e] = True
        near = self.radius + self.look
        ends = np.concatenate([lay.tail[e][state.dist[out] <= near],
                               lay.head[e][lay.length[e] - state.dist[out] <= near]])
        if ends.size:
            blocked |= np.isin(lay.tail, ends) | np.isin(lay.head, ends)
        fl = np.flatnonzero(self.in_flight)
        if fl.size == 0:
            return blocked
        cols = np.arange(self.route_e.shape[1])
        mask = (cols[None, :] >= self.k[fl, None]) & (cols[None, :] < self.route_len[fl, None])
        rest = np.where(mask, self.route_e[fl], -1)
        stuck = state.out_of_service[fl].copy()
        while True:
            blocked[rest[stuck][rest[stuck] >= 0]] = True
            now = stuck | np.any(mask & blocked[np.maximum(rest, 0)], axis=1)
            if np.array_equal(now, stuck):
                return blocked
            stuck = now

    def _stuck(self, state: FleetState) -> np.ndarray:
        """AGVs out of service, and AGVs in flight whose remaining route uses a blocked edge."""
        stuck = state.out_of_service.copy()
        if self._blocked is None:
            return stuck
        fl = np.flatnonzero(self.in_flight)
        if fl.size:
            cols = np.arange(self.route_e.shape[1])
            mask = (cols[None, :] >= self.k[fl, None]) & (cols[None, :] < self.route_len[fl, None])
            hit = np.where(mask, self._blocked[np.maximum(self.route_e[fl], 0)], False)
            stuck[fl] |= hit.any(axis=1)
        return stuck

    def command(self, t: float, state: FleetState) -> Command:
        s = self.settings
        self._progress(state)
        blocked = self._blocked_edges(state)
        if (blocked is None) != (self._blocked is None) or (
                blocked is not None and not np.array_equal(blocked, self._blocked)):
            self.version += 1  # every refused request is tried again
            self._blocked_version += 1
            self._open_cache = {}
        self._blocked = blocked
        if self.holding:
            self._activate()
        self._reservations(t, state)
        n = self.n
        speed = np.zeros(n)
        nxt = np.full(n, -1, dtype=int)
        if self.creep:
            self._creep(state, speed)
        fl = np.flatnonzero(self.in_flight & ~state.dwelling)
        if fl.size == 0:
            return Command(speed, nxt)
        budget, request = self._budgets(state, fl)
        ask = np.flatnonzero((request >= 0) & ~state.out_of_service[fl])
        if ask.size:
            agents, verts = fl[ask], request[ask]
            self.regions.request(agents, verts, t)
            admitted = self.regions.admit(
                agents, verts, lambda i, v: self._coordinate(state, i, v), state.edge,
                lambda q, p, v: self._can_follow(state, q, p, v))
            if admitted:
                self.stats["admissions"] += len(admitted)
                budget, _ = self._budgets(state, fl)
        v_now = np.abs(state.speed[fl])
        v_new = barrier_speed(v_now, budget, s.max_speed, s.max_acceleration, s.time_step)
        fwd = self.forward[fl]
        speed[fl] = np.where(fwd, v_new, -v_new)
        k = self.k[fl]
        ke = np.minimum(k + 1, self.route_e.shape[1] - 1)
        nxt[fl] = np.where(k + 1 < self.route_len[fl], self.route_e[fl, ke], -1)
        return Command(speed, nxt)

    def _creep(self, state: FleetState, speed: np.ndarray) -> None:
        """Docked AGVs on their own spurs (docs/fleet_design.md 4.6): one that waits for a grant
        (a target other than its station, dwell over) drives towards the spur's base up to the
        stop line delta before it; one without such a target goes back to its station vertex.
        Speeds from the following field (`lanes.barrier_speed`) with the budget to that point,
        written into ``speed`` (the other AGVs' entries are left as they are)."""
        lay, s = self.layout, self.settings
        docked = np.flatnonzero(~self.in_flight & ~state.dwelling & (self.docked_at >= 0))
        if docked.size == 0:
            return
        st_v = self.docked_at[docked]
        spur = lay.station_edge[np.maximum(lay.station_of_vertex[st_v], 0)]
        mine = (lay.station_of_vertex[st_v] >= 0) & (spur >= 0) & (state.edge[docked] == spur)
        docked, st_v, e = docked[mine], st_v[mine], state.edge[docked[mine]]
        if docked.size == 0:
            return
        out = lay.tail[e] == st_v   # + speed (towards the head) leads away from the station
        prog = np.where(out, state.dist[docked], lay.length[e] - state.dist[docked])
        target = self._target(state)[docked]
        wait = (target >= 0) & (target != st_v)
        budget = np.where(wait, lay.length[e] - s.separation - prog, prog)
        v = barrier_speed(np.abs(state.speed[docked]), np.maximum(budget, 0.0), s.max_speed,
                          s.max_acceleration, s.time_step)
        away = wait == out          # the sign of the motion along the edge
        speed[docked] = np.where(away, v, -v)
        self.stats["creeps"] += int(np.count_nonzero(wait & (prog <= 1e-9) & (v > 0)))

    def invariant_violations(self) -> list[str]:
        """The invariants the proofs of docs/fleet_design.md 4.3 rest on, checked now.

        Returns the violated ones (empty when all hold): no lane reserved in both directions
        (condition 2), at most c(K) AGVs in flight with remaining arcs in any strongly
        connected set K of reserved lanes (condition 3), non-negative arc counts, at most two AGVs
        per junction region (a second only with a first), every AGV in flight holding its
        goal station, and for holding (4.7): non-negative claim counts, no lane claimed both
        ways, no holder's lane opposed to a claim, and nobody else's reservation on a holder's
        remaining lanes, and no holder admitted to the junction it holds short of (4.7, 4.8).
        Costs one strong-components pass, O(V + E + N K).
        """
        out = []
        if np.any(self.arc_count < 0):
            out.append("an arc reservation count is negative")
        core = np.flatnonzero((self.arc_count > 0) & ~self.spur_arc)
        both = core[self.arc_count[core ^ 1] > 0]
        if both.size:
            out.append(f"lanes reserved in both directions: edges {sorted(set((both // 2).tolist()))[:5]}")
        elif not self._consistent(np.zeros(0, dtype=int)):
            out.append("more AGVs in flight on a strongly connected set of reserved lanes than its "
                       "least cycle weight admits (condition 3)")
        holders = np.flatnonzero(self.hold_at >= 0)
        if np.any(self.claim_count < 0):
            out.append("a claim count is negative")
        if holders.size:
            claimed = np.flatnonzero((self.claim_count > 0) & ~self.spur_arc)
            if np.any(self.claim_count[claimed ^ 1] > 0):
                out.append("lanes claimed in both directions (4.7)")
            lanes = self._held_lanes(holders)
            for j in holders:
                mine = self.route_a[j, self.k[j]:self.hold_at[j]]
                if np.isin(mine ^ 1, claimed).any():
                    out.append(f"AGV {j} holds a lane opposed to a claim (4.7)")
                held = self.route_e[j, self.k[j]:self.hold_at[j]]
                for o in np.flatnonzero(self.in_flight & (np.arange(self.n) != j)):
                    # Its reserved arcs (a holder's claim may wait for these lanes: 4.7).
                    end = self.hold_at[o] if self.hold_at[o] >= 0 else self.route_len[o]
                    ahead = self.route_e[o, self.k[o]:end]
                    if np.any(lanes[ahead] & np.isin(ahead, held)):
                        out.append(f"AGV {o} has a reservation on the lanes AGV {j} holds (4.7)")
        if holders.size and np.any(self.regions.ahead[holders]
                                   == self.route_v[holders, self.hold_at[holders]]):
            out.append("a holder is admitted to the junction it holds short of (4.7, 4.8)")
        reg = self.regions
        if np.any((reg.second >= 0) & (reg.first < 0)):
            out.append("a junction region has a second AGV without a first")
        fl = np.flatnonzero(self.in_flight)
        goal = self.route_v[fl, self.route_len[fl]]
        if np.any(self.holder[goal] != fl):
            out.append("an AGV in flight does not hold its goal station")
        return out

    def statistics(self) -> dict:
        out = dict(self.stats)
        out["orientation"] = self.mode
        out["oriented_edges"] = self.oriented_edges
        out["route_stretch"] = self.route_stretch
        out["junction_decisions"] = self.regions.decisions
        out["y_field_decisions"] = self.regions.y_decisions
        return out
