"""PIBT (Okumura et al., AIJ 2022) on the graph discretized at delta, executed with node holds.

Priority inheritance with backtracking, one step at a time: the AGVs that must decide their next
node (those standing on a node, or about to reach their last granted node) are taken in order
of priority; each tries its candidate nodes (its successors and staying, nearest to its goal
first, ties at random); a candidate occupied by an undecided AGV j makes j inherit the priority
and decide first, with the asker's node and staying excluded; if j finds no node, the asker
tries its next candidate. Priorities age: an AGV's priority is the time since it last reached a
goal (plus a random tie-break), so every AGV eventually becomes the highest (rotating
priorities; Okumura et al. Thm. 1 under biconnectivity); an AGV leaving a spur decides before
every other (its only way out is the spur's base, whose occupant must make room).

Steps and execution. A step is planned from the planned configuration (every AGV's last planned
node) when some AGV with a goal is about to run out of planned moves (one or none left) and no
AGV has ``lookahead`` or more planned moves still to drive: the plan runs at most ``lookahead``
steps ahead of the slowest AGV. The default is 15. It was 3 until 2026-12-16: every step then
waited for the slowest AGV, and a step of k AGVs following each other takes about k times the
time of one cell in the execution (each enters its node only once the one ahead has reached its
next one), so at loop_spurs' limit (15 AGVs) a step took 5.9 s where an AGV drives a cell in
1 s, the legs grew past the simulator's livelock window (600 s) in 5 runs of 5 of 1,200 s, and
the throughput was a fifth of the other peers' (docs/fleet_peers.md has the measurements and
the sweep over ``lookahead``; much longer lookaheads plan on a configuration far ahead of the
AGVs and do worse again). The action dependency graph is deadlock-free for any lookahead.

Adaptations to continuous execution (`fleet.peer_execution`): a decided move becomes a hold of
the target node, appended after the holds already on it; an AGV may enter a node that is
being vacated (following) only when its holder is already moving out with its own next node
granted, or decided to move out in this round; a move into the current node of an AGV on the
decision stack is refused (no rotations: a cycle of followers would wait for each other in
execution). Dead-end spurs (a station's spur is its whole dead end, up to the first vertex of
degree >= 3, its base, unless that vertex has fewer than two lanes that are no dead end; then
the station's own edge): an AGV enters a station's spur only when the spur is empty and the
station is its goal, and no AGV stays at a spur's base while another AGV is inside (so the
one inside can always get out); AGVs leaving spurs of one base, each bound for a spur of it
that another is in, would all wait for good under these rules, so the first of them steps onto
the base (if the base has a way out that is in no spur) and moves on. These keep the
execution's waiting relation acyclic (no deadlock of the execution); PIBT's own reachability
guarantee needs biconnected graphs, which layouts with spurs are not: it is measured, not
proven, here.
"""

from __future__ import annotations

import numbers

import numpy as np

from .discrete import discretize
from .peer_execution import NODE_TOL, HoldExecutor
from .simulator import Command, FleetMethod, FleetSettings, FleetState


class PibtMethod(FleetMethod):
    """PIBT with aging priorities on the delta-discretization (module docstring).

    Parameters
    ----------
    seed : int
        Seed of the random tie-breaks (with the run's seed).
    lookahead : int
        Steps the plan may run ahead of the slowest AGV (>= 1; 1: every step waits until every AGV
        has driven all its planned moves; module docstring).
    """

    name = "pibt"

    def __init__(self, seed: int = 0, lookahead: int = 15, node_tol: float = NODE_TOL):
        if isinstance(lookahead, bool) or not isinstance(lookahead, numbers.Integral) or lookahead < 1:
            raise ValueError(f"pibt: lookahead must be an integer >= 1 (steps the plan may run ahead "
                             f"of the slowest AGV), got {lookahead!r}")
        self.seed = int(seed)
        self.lookahead = int(lookahead)
        self.node_tol = float(node_tol)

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
        self.rng = np.random.default_rng([settings.seed, self.seed, 17])
        starts = [dg.nearest_node(int(e), float(d)) for e, d in zip(state.edge, state.dist)]
        self.exe = HoldExecutor(dg, settings, state.n, starts, self.node_tol, layout.stations)
        self.last_goal_time = np.zeros(state.n)
        # An AGV without an order that stands on another AGV's goal station is sent to a free
        # station (its goal until it is there): staying, it would keep that order from completing.
        self.aside = np.full(state.n, -1, dtype=int)
        self.tiebreak = self.rng.uniform(0.0, 1.0, state.n)
        self.prev_goal = state.goal.copy()
        # Spurs: the dead end of each station, its nodes except the base (`_dead_end`).
        self.spur_of_node = np.full(dg.n_nodes, -1, dtype=int)
        self.spur_leaf, self.spur_base = [], []
        ends = [None if e < 0 else self._dead_end(layout, int(v), int(e))
                for v, e in zip(layout.stations, layout.station_edge)]
        # A junction with fewer than two lanes that are no dead end is itself at the end of a
        # corridor: there the lane before a station (which the whole dead end would make the
        # station's) is the only room in which the AGVs in the corridor can let one pass. Its
        # stations keep their own edges as spurs (campaign instance 190: the whole dead ends
        # deadlocked the corridor to such a junction, 30 orders in place of 77).
        n_ends = np.bincount([d[1] for d in ends if d is not None], minlength=dg.n_nodes)
        for v, d in zip(layout.stations, ends):
            if d is None:
                self.spur_leaf.append(int(v))
                self.spur_base.append(-1)
                continue
            inside, base, own, own_base = d
            if layout.degree[base] - n_ends[base] < 2:
                inside, base = own, own_base
            self.spur_of_node[inside] = len(self.spur_leaf)
            self.spur_leaf.append(int(v))
            self.spur_base.append(base)
        self.base_spurs: dict[int, list[int]] = {}
        for s, b in enumerate(self.spur_base):
            if b >= 0:
                self.base_spurs.setdefault(b, []).append(s)
        # A base's exit: a neighbouring node outside every spur.
        self.base_exit = {b: any(self.spur_of_node[x] < 0 for x in dg.successors[b]) for b in self.base_spurs}
        self.decisions = 0
        self.rounds = 0

    def _dead_end(self, layout, v: int, e: int) -> tuple[list, int, list, int]:
        """The nodes of station ``v``'s dead end (its edge ``e``, continued through vertices of
        degree 2 that are no station, up to the first vertex of degree >= 3, the base) and the
        base. Until 2026-12-16 only the station's own edge was the spur: where the lane before it
        ran on through a vertex of degree 2, AGVs bound for the station entered that lane while
        another left it, and the one leaving had nowhere to go (random layouts 540 and 710 of
        the campaign: deadlocks). A dead end that ends in another station or a leaf (a path
        graph) stays the station's edge. Also returns the station's own edge (its nodes but the
        far end, and that end), the spur where the base is at the end of a corridor (`reset`)."""
        dg = self.dg
        stations = set(int(x) for x in layout.stations)
        nodes = list(dg.edge_nodes[e])
        if nodes[0] != v:
            nodes = nodes[::-1]
        inside, far, last = nodes[:-1], int(nodes[-1]), e
        chain = list(inside)
        while layout.degree[far] == 2 and far not in stations and len(chain) <= dg.n_nodes:
            nxt = [int(x) for x in np.flatnonzero((layout.tail == far) | (layout.head == far)) if x != last]
            if len(nxt) != 1:
                break
            last = nxt[0]
            more = list(dg.edge_nodes[last])
            if more[0] != far:
                more = more[::-1]
            chain += more[:-1]
            far = int(more[-1])
        if layout.degree[far] >= 3:
            return chain, far, inside, int(nodes[-1])
        return inside, int(nodes[-1]), inside, int(nodes[-1])

    # ------------------------------------------------------------------ PIBT
    def _aside(self, state: FleetState, cur: np.ndarray) -> np.ndarray:
        """The AGVs without an order that move aside this round (to ``self.aside``), as a mask."""
        idle = (state.goal < 0) & ~state.dwelling
        self.aside[~idle | (self.aside == cur)] = -1
        wanted = {int(g) for g in state.goal[state.goal >= 0]}
        taken = wanted | {int(c) for c in cur} | {int(a) for a in self.aside if a >= 0}
        for i in np.flatnonzero(idle & (self.aside < 0)):
            if int(cur[i]) not in wanted:
                continue
            d = self.dg.distances_to(int(cur[i]))
            free = [int(v) for v in self.layout.stations if int(v) not in taken and np.isfinite(d[int(v)])]
            if free:
                self.aside[i] = min(free, key=lambda v: d[v])
                taken.add(int(self.aside[i]))
        return self.aside >= 0

    def _to_goal(self, goal: int) -> np.ndarray:
        return self.dg.distances_to(goal)

    def command(self, t: float, state: FleetState) -> Command:
        exe = self.exe
        exe.update(state)
        reached = (self.prev_goal >= 0) & (state.goal != self.prev_goal)
        self.last_goal_time[reached] = t
        self.prev_goal = state.goal.copy()
        active = (state.goal >= 0) & ~state.dwelling
        if active.any():
            rem = np.array([exe.remaining(i) for i in range(state.n)])
            if rem[active].min() <= 1 and rem.max() < self.lookahead:
                self._round(t, state)
        return exe.command(state)

    def _round(self, t: float, state: FleetState) -> None:
        """One synchronous PIBT step from the planned configuration (every AGV's last node)."""
        exe = self.exe
        self.rounds += 1
        n = state.n
        cur = np.array([exe.planned_end(i) for i in range(n)])
        self._cur = cur
        self._at = {int(cur[i]): i for i in range(n)}
        self._decided = np.full(n, -2, dtype=int)  # -2 undecided, else the chosen node
        self._reserved: dict[int, int] = {}
        self._goal = np.where(state.goal >= 0, state.goal, cur)
        movers = self._aside(state, cur)
        self._goal[movers] = self.aside[movers]
        self._users: dict[int, set] = {}
        for i in range(n):
            s = int(self.spur_of_node[cur[i]])
            if s >= 0:
                self._users.setdefault(s, set()).add(i)
        prio = (t - self.last_goal_time) + self.tiebreak
        # An AGV leaving a spur (inside it, bound elsewhere) decides first: the spur's base is
        # its only way out, and whoever stands there must make room (it may not stay, _blocked)
        # before the others' choices leave it nowhere to go.
        sp = self.spur_of_node[cur]
        leaf = np.asarray(self.spur_leaf)[np.maximum(sp, 0)]
        leaving = (sp >= 0) & (leaf != self._goal)
        prio = np.where(leaving, prio + 1e9, prio)
        prio = np.where((state.goal >= 0) & ~state.dwelling, prio, -1.0)
        prio[movers] = 0.0  # below every AGV with an order, above the ones that stay
        for i in np.flatnonzero((state.dwelling | (state.goal < 0)) & ~movers):
            self._decided[i] = cur[i]  # docked for the dwell, or idle: stays
            self._reserved[int(cur[i])] = int(i)
        for i in sorted(range(n), key=lambda k: -prio[k]):
            if self._decided[i] == -2:
                self._pibt(int(i), set(), pushed_by=-1)
        for i in range(n):
            c = int(self._decided[i])
            if c >= 0 and c != cur[i]:
                exe.add(int(i), c, float(self.rounds))
                self.decisions += 1

    def _blocked(self, i: int, c: int, stack: set) -> bool:
        """Can AGV i not take node c in this step (apart from an undecided occupant)?"""
        if c in self._reserved and self._reserved[c] != i:
            return True
        here = int(self._cur[i])
        if c != here and any(self._cur[a] == c for a in stack):
            return True  # no rotations: the move would close a cycle of followers
        s = int(self.spur_of_node[c])
        if s >= 0 and self.spur_of_node[here] != s:
            if self.spur_leaf[s] != self._goal[i]:
                return True
            if any(u != i for u in self._users.get(s, ())):
                return True
        for s2 in self.base_spurs.get(c, ()):
            inside = [u for u in self._users.get(s2, ()) if u != i]
            if inside and (self.spur_leaf[s2] == self._goal[i] or c == here):
                # Never wait at the base of a spur another AGV is in: its only way out. (Only
                # the AGVs bound for the spur used to be kept off it; one bound elsewhere could
                # stay there, the one inside could not leave, and a third bound for the spur
                # waited behind: a cycle, the deadlocks of the 1,200 s runs.)
                if c != here and self.base_exit[c] and self._stuck(i, c) and \
                        all(self._stuck(u, c) for u in inside):
                    # AGVs leaving spurs of one base, each bound for a spur of that base another
                    # is in (two bound for each other's, or a longer cycle): by the rule above
                    # none may step onto the base. The one deciding first does (it may not stay
                    # there, so it moves on next step, out of the base's exit, and the others get
                    # out). Without this both stood for good (random layout 540 of the campaign,
                    # 2 AGVs). Only where the base has an exit outside the spurs (the one on the
                    # base must have somewhere to go: at the centre of a star it would stand there
                    # for good), and only when every AGV inside is stuck so (one bound elsewhere
                    # gets out by itself).
                    continue
                return True
        return False

    def _stuck(self, i: int, b: int) -> bool:
        """Is AGV i (in the planned configuration) inside a spur whose station is not its goal,
        its goal the station of a spur of the same base ``b`` that another AGV is in?"""
        s = int(self.spur_of_node[self._cur[i]])
        if s < 0 or self.spur_leaf[s] == self._goal[i]:
            return False
        return any(self.spur_leaf[s2] == self._goal[i] and any(u != i for u in self._users.get(s2, ()))
                   for s2 in self.base_spurs.get(b, ()))

    def _pibt(self, i: int, stack: set, pushed_by: int) -> bool:
        here = int(self._cur[i])
        to_goal = self._to_goal(int(self._goal[i]))
        cands = list(self.dg.successors[here])
        if pushed_by < 0:
            cands.append(here)
        noise = self.rng.uniform(0.0, 1e-3, len(cands))
        order = np.argsort([to_goal[c] + noise[k] for k, c in enumerate(cands)], kind="stable")
        stack = stack | {i}
        for k in order:
            c = int(cands[k])
            if self._blocked(i, c, stack):
                continue
            if c == here:
                self._decided[i] = here
                self._reserved[here] = i
                return True
            j = self._at.get(c, -1)
            if j >= 0 and j != i:
                if self._decided[j] == -2:
                    self._reserved[c] = i
                    self._decided[i] = c
                    if self._pibt(j, stack, pushed_by=i):
                        return True
                    self._reserved[c] = j  # j stays where it is
                    self._decided[i] = -2
                    continue
                if self._decided[j] == self._cur[j]:
                    continue
            self._reserved[c] = i
            self._decided[i] = c
            return True
        self._decided[i] = here
        self._reserved.setdefault(here, i)
        return False

    def statistics(self) -> dict:
        return {"decisions": self.decisions, "rounds": self.rounds, "cells": self.dg.n_nodes,
                "hold_violations": self.exe.violations}
