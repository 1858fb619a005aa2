"""Prioritized planning with a space-time reservation table on the delta-grid, in rolling rounds,
executed with an action dependency graph.

Planning (Silver 2005; Čáp, Vokřínek & Kleiner 2015): time is cut into ticks of
``delta / (2 v_max)``; a cell of length l takes ``ceil(l / (v_max tick))`` ticks. The reservation
table holds, for every node of the delta-grid (`fleet.discrete`), the half-open tick intervals
during which an AGV holds it: from the tick it starts moving into the node to the tick it
arrives at the next node; an AGV docked at a station holds it until it leaves (an open
interval). Every ``replan_period`` seconds a planning round runs (rolling horizon, as RHCR,
Li et al. AAAI 2021): the AGVs waiting at their station for a new trip are taken in order of
priority (the longest waiting first: aging priorities, so no AGV waits behind others for ever)
and each plans its whole trip to its goal station by space-time A* within a window of
``window`` ticks, avoiding every interval in the table; found paths are added to the table,
the others wait for the next round. Execution runs ahead of plan time whenever its holds are
granted, so a new interval is never put before a hold that is already granted (its AGV may be
there already). A trip is planned only to a goal station nobody holds; an
AGV whose goal is held by a docked AGV that waits itself is sent to a free station first.

Execution (`fleet.peer_execution`): each interval is a hold keyed by its start tick, so the
holds of a node are granted in plan order: the action dependency graph of Hönig et al. (RA-L
2019). Intervals of a node never overlap and each AGV's own intervals increase, so the tick is
a topological order of the dependency graph: it is acyclic, and execution is safe and
deadlock-free under any delays (an AGV late on its plan only makes the others wait). The
planner is complete on well-formed infrastructures (stations on dead-end spurs, which every
admitted layout has; Čáp et al. 2015) up to the window: a trip that does not fit waits. The
window is at least four times the longest trip between two stations (and the search's budget
grows with it), so on any admitted layout every trip fits a window that is free enough.
"""

from __future__ import annotations

import bisect
import heapq
import math

import numpy as np

from .discrete import discretize
from .peer_execution import NODE_TOL, HoldExecutor
from .simulator import Command, FleetMethod, FleetSettings, FleetState

INF = math.inf
#: The least planning window (ticks) and A* budget (pops per plan); both grow with the layout's
#: longest trip between two stations (`PrioritizedMethod.reset`).
WINDOW = 1200
EXPANSIONS = 30000
#: The window covers this many times the ticks of the longest trip between two stations.
WINDOW_TRIPS = 4


class ReservationTable:
    """Half-open tick intervals ``[start, end)`` per node, each owned by one AGV."""

    def __init__(self, n_nodes: int):
        self.starts: list[list[float]] = [[] for _ in range(n_nodes)]
        self.items: list[list[tuple[float, float, int]]] = [[] for _ in range(n_nodes)]

    def add(self, node: int, start: float, end: float, agv: int) -> None:
        """Reserve ``[start, end)`` of ``node`` for ``agv``."""
        k = bisect.bisect_left(self.starts[node], start)
        self.starts[node].insert(k, start)
        self.items[node].insert(k, (start, end, agv))

    def close(self, node: int, agv: int, end: float) -> None:
        """End ``agv``'s open interval on ``node`` at ``end``."""
        for k, (s, e, a) in enumerate(self.items[node]):
            if a == agv and e == INF:
                self.items[node][k] = (s, end, a)
                return

    def free(self, node: int, start: float, end: float, agv: int) -> bool:
        """True when no other AGV holds ``node`` during any part of ``[start, end)``."""
        k = bisect.bisect_left(self.starts[node], end)
        return all(e <= start or a == agv for _, e, a in self.items[node][:k])

    def open_holder(self, node: int) -> int:
        """The AGV with an open interval on ``node`` (-1: none)."""
        for s, e, a in self.items[node]:
            if e == INF:
                return a
        return -1

    def prune(self, before: float) -> None:
        """Drop intervals that ended before tick ``before`` (they constrain no new plan)."""
        for node, items in enumerate(self.items):
            if items and items[0][1] < before:
                keep = [it for it in items if it[1] >= before]
                self.items[node] = keep
                self.starts[node] = [it[0] for it in keep]


class PrioritizedMethod(FleetMethod):
    """Prioritized planning with rolling rounds and ADG execution (module docstring)."""

    name = "prioritized"

    def __init__(self, replan_period: float = 1.0, window: int = WINDOW, expansions: int = EXPANSIONS,
                 node_tol: float = NODE_TOL):
        self.replan_period = float(replan_period)
        self.node_tol = float(node_tol)
        self.min_window = int(window)
        self.min_expansions = int(expansions)
        self.window, self.expansions = self.min_window, self.min_expansions

    def refusal(self, layout, agvs: int, settings: FleetSettings) -> str | None:
        """Edges shorter than delta are refused (cells of the delta-grid must be at least delta long)."""
        short = np.flatnonzero(layout.length < 1.0 * settings.separation - 1e-9)
        if short.size:
            return (f"{self.name}: edge '{layout.edge_names[short[0]]}' is shorter than "
                    f"{1.0 * settings.separation:g} (cells of the delta-grid must be at least delta long)")
        return None

    def reset(self, layout, state: FleetState, settings: FleetSettings) -> None:
        self.layout = layout
        self.settings = settings
        self.dg = dg = discretize(layout.graph, settings.separation)
        self.tick = settings.separation / (2.0 * settings.max_speed)
        # A window shorter than a trip (600 delta at the least window) would never plan it: the
        # AGV waited for ever, alone on a layout of 400 m spokes.
        st = np.asarray(layout.stations, dtype=int)
        d = layout.distance[np.ix_(st, st)] if st.size else np.zeros((0, 0))
        longest = float(d[np.isfinite(d)].max()) if np.isfinite(d).any() else 0.0
        trip_ticks = longest / (settings.max_speed * self.tick)
        self.window = max(self.min_window, int(math.ceil(WINDOW_TRIPS * trip_ticks)))
        self.expansions = max(self.min_expansions, self.min_expansions * self.window // self.min_window)
        starts = [dg.nearest_node(int(e), float(d)) for e, d in zip(state.edge, state.dist)]
        self.exe = HoldExecutor(dg, settings, state.n, starts, self.node_tol, layout.stations)
        self.table = ReservationTable(dg.n_nodes)
        for i, s in enumerate(starts):
            self.table.add(int(s), -INF, INF, i)
        self.ready_since = np.full(state.n, np.nan)
        self.blocked_since = np.full(state.n, np.nan)
        self.target = np.full(state.n, -1, dtype=int)
        self.next_round = 0.0
        self.planned = 0
        self.failed = 0
        self.detours = 0
        self.asides = 0  # trips of AGVs without an order off a station another AGV is sent to
        self.rounds = 0
        self.station_nodes = set(int(v) for v in layout.stations)
        self.cell_ticks = {k: max(1, int(math.ceil(l / (settings.max_speed * self.tick) - 1e-9)))
                           for k, l in dg.arc_length.items()}
        # A*'s heuristic: the fewest ticks to the goal (moves at their cell_ticks, no waiting).
        # Distance / speed was below that wherever a cell takes more ticks than its length needs
        # (3 ticks for 1.00003 delta), and the search then spent its budget on the gap.
        from scipy.sparse import csr_matrix

        arcs = list(self.cell_ticks)
        n = dg.n_nodes
        self._reverse_ticks = csr_matrix(
            ([float(self.cell_ticks[a]) for a in arcs], ([v for _, v in arcs], [u for u, _ in arcs])),
            shape=(n, n))
        self._ticks_to = {}

    # ------------------------------------------------------------------ planning
    def _astar(self, i: int, start: int, goal: int, t0: float):
        """Space-time A* from ``(start, t0)`` to ``goal``; list of (node, tick entered) or None."""
        dg, table = self.dg, self.table
        h_ticks = self._ticks_to.get(goal)
        if h_ticks is None:
            from scipy.sparse.csgraph import dijkstra

            h_ticks = self._ticks_to[goal] = dijkstra(self._reverse_ticks, directed=True, indices=int(goal))
        if not math.isfinite(h_ticks[start]):
            return None

        def h(node):
            return h_ticks[node]

        queue = self.exe.queue

        def after_granted(node, start):
            # A new hold may not overtake a granted one: its AGV may already be there (ADG
            # execution runs ahead of plan time whenever it can).
            q = queue[node]
            return not q or q[0][1] == i or start > q[0][0]

        limit = t0 + self.window
        # State: (node, tick of arrival); the AGV holds `node` from `entered` on.
        start_state = (start, t0)
        came = {start_state: None}
        frontier = [(h(start), t0, start)]
        pops = 0
        while frontier:
            _, t, node = heapq.heappop(frontier)
            pops += 1
            if pops > self.expansions:
                return None
            if node == goal and table.free(goal, t, INF, i):
                states = [(node, t)]
                while came[states[-1]] is not None:
                    states.append(came[states[-1]])
                return states[::-1]
            if t >= limit:
                continue
            here = (node, t)
            if table.free(node, t, t + 1, i):  # wait one tick
                nxt = (node, t + 1)
                if nxt not in came:
                    came[nxt] = here
                    heapq.heappush(frontier, (t + 1 + h(node), t + 1, node))
            for q in dg.successors[node]:
                q = int(q)
                if q in self.station_nodes and q != goal:
                    continue  # never into another station's dock (a dead end)
                c = self.cell_ticks[(node, q)]
                nxt = (q, t + c)
                if nxt in came:
                    continue
                if not (table.free(node, t, t + c, i) and table.free(q, t, t + c, i)
                        and after_granted(q, t)):
                    continue
                came[nxt] = here
                heapq.heappush(frontier, (t + c + h(q), t + c, q))
        return None

    def _commit(self, i: int, states) -> None:
        """Add a planned path, states ``(node, tick of arrival)``, to the table and the executor.

        The AGV holds each node from the tick its move into it starts (the tick of the state
        before) to its arrival at the next node; the goal without end.
        """
        table, exe = self.table, self.exe
        moves = []  # (node, tick the move into it starts, tick of arrival)
        for (u, tu), (v, tv) in zip(states[:-1], states[1:]):
            if v != u:
                moves.append((v, tu, tv))
        if not moves:
            return
        start = states[0][0]
        table.close(start, i, moves[0][2])
        for k, (v, s, _) in enumerate(moves):
            end = moves[k + 1][2] if k + 1 < len(moves) else INF
            table.add(v, float(s), end, i)
            exe.add(i, v, float(s))

    def _plan_round(self, t: float, state: FleetState) -> None:
        exe = self.exe
        self.rounds += 1
        now_tick = math.ceil(t / self.tick)
        self.table.prune(now_tick - 4 * self.window)
        waiting = [i for i in range(state.n)
                   if exe.remaining(i) == 0 and not state.dwelling[i] and state.goal[i] >= 0
                   and exe.current(i) != state.goal[i]]
        for i in waiting:
            if math.isnan(self.ready_since[i]):
                self.ready_since[i] = t
        waiting.sort(key=lambda i: (self.ready_since[i], i))
        for i in waiting:
            start = exe.current(i)
            goal = int(state.goal[i])
            holder = self.table.open_holder(goal)
            if holder >= 0 and holder != i and state.goal[holder] < 0 and not state.dwelling[holder] \
                    and exe.remaining(holder) == 0:
                # The goal is held by an AGV without an order: it moves aside to a free station
                # (it would stay there for ever), and this AGV plans once the goal is free.
                f = self._free_station(holder, exe.current(holder))
                path = None if f < 0 else self._astar(holder, exe.current(holder), f, float(now_tick))
                if path is not None:
                    self._commit(holder, path)
                    self.planned += 1
                    self.asides += 1
                self.failed += 1
                continue
            if holder >= 0 and holder != i:
                if math.isnan(self.blocked_since[i]):
                    self.blocked_since[i] = t
                # The goal is held by a docked AGV: go to a free station if that one waits too.
                if t - self.blocked_since[i] < 2.0 * self.settings.dwell + 1.0:
                    self.failed += 1
                    continue
                goal = self._free_station(i, start)
                if goal < 0:
                    self.failed += 1
                    continue
                self.detours += 1
            path = self._astar(i, start, goal, float(now_tick))
            if path is None:
                self.failed += 1
                continue
            self._commit(i, path)
            self.planned += 1
            self.ready_since[i] = np.nan
            self.blocked_since[i] = np.nan

    def _free_station(self, i: int, start: int) -> int:
        d = self.dg.distances_to(start)
        best, best_d = -1, INF
        for v in self.layout.stations:
            v = int(v)
            if v == start or self.table.open_holder(v) >= 0:
                continue
            if d[v] < best_d:
                best, best_d = v, d[v]
        return best

    def command(self, t: float, state: FleetState) -> Command:
        exe = self.exe
        exe.update(state)
        if t >= self.next_round - 1e-9:
            self.next_round = t + self.replan_period
            self._plan_round(t, state)
        return exe.command(state)

    def statistics(self) -> dict:
        return {"plans": self.planned, "failed_attempts": self.failed, "detours": self.detours,
                "rounds": self.rounds, "cells": self.dg.n_nodes,
                "hold_violations": self.exe.violations}
