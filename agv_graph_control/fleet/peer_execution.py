"""Execution of discrete plans on the continuous simulator: node holds in a fixed order (an ADG).

The discrete peers (prioritized planning, PIBT) plan moves between the nodes of the graph
discretized at delta (`fleet.discrete`). Every planned visit of a node is a *hold* with a key;
the holds of a node are granted one at a time in key order (the plan's time for prioritized
planning, the decision order for PIBT). This is the action dependency graph of Hönig et al.
(2019): "the previous visitor has left p before the next one enters p".

Rules of execution (`HoldExecutor`):

* an AGV may move into the cell towards node q only when its hold of q is granted (it is the
  first unreleased hold of q); it brakes so as to stop at the last node it may reach;
* its hold of node p is released when it arrives at the node after p on its path.

Safety: an AGV standing on node p holds p; one moving in the cell (p, q) holds p and q. Granted
holds of different AGVs are on different nodes, and two points on cells that share no node are
at least one cell (>= delta) apart along the graph: any path between them joins two distinct
nodes. So no collision, whatever the speeds, delays or perturbations. Liveness: if the hold
keys of every node are consistent with one global order in which each AGV's own holds increase
(plan time; decision order with the rules of `fleet.pibt`), the waiting relation is acyclic,
so some AGV can always move (no deadlock of the execution).
"""

from __future__ import annotations

import bisect

import numpy as np

from .discrete import DeltaGraph
from .lanes import barrier_speed, horizon
from .simulator import Command, FleetSettings, FleetState

#: Positions closer than this to a node count as at the node.
NODE_TOL = 1e-6
#: Live (over ROS), a vehicle stops a little past the end of its budget: its state is some
#: milliseconds old when the budget is taken from it. A node other than a station counts as
#: reached within this fraction of delta there (`LIVE_NODE_TOL * delta`, below half a cell).
LIVE_NODE_TOL = 0.25


class HoldExecutor:
    """Node holds in key order and the motion commands that respect them.

    Parameters
    ----------
    dg : DeltaGraph
    settings : FleetSettings
    agvs : int
    start_nodes : sequence of int
        Node of every AGV at the start (each gets a hold of it with key ``-inf``).
    node_tol : float
        How close to a node an AGV counts as at it (the simulator's `NODE_TOL`; live vehicles a
        fraction of delta, `LIVE_NODE_TOL`).
    stations : iterable of int
        Layout vertices reached only exactly (`NODE_TOL`): the dead ends the orders end at.

    Attributes
    ----------
    path : list of list of int
        Nodes of every AGV's path; ``path[i][pos[i]]`` is the last node it reached.
    pos : ndarray of int
    """

    def __init__(self, dg: DeltaGraph, settings: FleetSettings, agvs: int, start_nodes,
                 node_tol: float = NODE_TOL, stations=()):
        self.dg = dg
        self.node_tol = float(node_tol)
        self._stations = {int(v) for v in stations}
        self.settings = settings
        self.n = agvs
        self.queue: list[list] = [[] for _ in range(dg.n_nodes)]  # sorted (key, agent)
        self.path: list[list[int]] = [[int(s)] for s in start_nodes]
        self.keys: list[list[float]] = [[-np.inf] for _ in start_nodes]
        self.pos = np.zeros(agvs, dtype=int)
        for i, s in enumerate(start_nodes):
            self.queue[int(s)].append((-np.inf, i))
        self.releases = 0
        #: Steps at which an AGV stood on a node it did not hold (a planner bug; 0 expected).
        self.violations = 0

    # ------------------------------------------------------------------ holds
    def add(self, i: int, node: int, key: float) -> None:
        """Append ``node`` to AGV ``i``'s path with a hold of key ``key``."""
        q = self.queue[int(node)]
        bisect.insort(q, (float(key), int(i)))
        self.path[i].append(int(node))
        self.keys[i].append(float(key))

    def granted(self, i: int, k: int) -> bool:
        """Is AGV ``i``'s hold of its ``k``-th path node the first unreleased one of that node?"""
        q = self.queue[self.path[i][k]]
        return bool(q) and q[0] == (self.keys[i][k], i)

    def holder(self, node: int) -> int:
        """The AGV holding ``node`` now (-1: none)."""
        q = self.queue[int(node)]
        return q[0][1] if q else -1

    def pending(self, node: int) -> int:
        """Number of holds of ``node`` (granted one included)."""
        return len(self.queue[int(node)])

    def current(self, i: int) -> int:
        """The last node AGV ``i`` reached."""
        return self.path[i][self.pos[i]]

    def planned_end(self, i: int) -> int:
        """The last node of AGV ``i``'s path."""
        return self.path[i][-1]

    def remaining(self, i: int) -> int:
        """Path nodes of AGV ``i`` still ahead of it."""
        return len(self.path[i]) - 1 - int(self.pos[i])

    def in_transit(self, i: int) -> bool:
        """True while AGV ``i`` holds the next node of its path (it is moving or may move on)."""
        return self.remaining(i) > 0 and self.granted(i, self.pos[i] + 1)

    def _release(self, i: int, k: int) -> None:
        q = self.queue[self.path[i][k]]
        key = (self.keys[i][k], i)
        j = bisect.bisect_left(q, key)
        if j < len(q) and q[j] == key:
            q.pop(j)
            self.releases += 1

    # ------------------------------------------------------------------ progress
    def _cell(self, i: int, k: int):
        """Edge and node distances of the cell from path node k to k + 1 of AGV ``i``."""
        return self.dg._cells[(self.path[i][k], self.path[i][k + 1])]

    def _at_node(self, node: int, edge: int, dist: float) -> bool:
        dg = self.dg
        vtx = dg.node_vertex[node]
        lay_len = dg.graph.lengths[edge]
        # A station is reached exactly (a dead end: nothing to overshoot); any other node within
        # `node_tol` (live vehicles stop a little past where their budget ended).
        tol = NODE_TOL if vtx >= 0 and vtx in self._stations else self.node_tol
        if vtx >= 0:
            if dist <= tol:
                return dg.graph.tail_index[edge] == vtx
            if dist >= lay_len - tol:
                return dg.graph.head_index[edge] == vtx
            return False
        return dg.node_edge[node] == edge and abs(dg.node_dist[node] - dist) <= tol

    def update(self, state: FleetState) -> None:
        """Advance every AGV's path position from the simulator's positions; release holds."""
        for i in range(self.n):
            e, d = int(state.edge[i]), float(state.dist[i])
            path = self.path[i]
            while self.pos[i] < len(path) - 1:
                k = int(self.pos[i])
                if self._at_node(path[k + 1], e, d) or (
                        k + 2 < len(path) and self.granted(i, k + 2) and self._in_cell(i, k + 1, e, d)):
                    self.pos[i] = k + 1
                    self._release(i, k)
                    continue
                break

    def _in_cell(self, i: int, k: int, edge: int, dist: float) -> bool:
        ce, du, dv = self._cell(i, k)
        return ce == edge and min(du, dv) - NODE_TOL <= dist <= max(du, dv) + NODE_TOL

    # ------------------------------------------------------------------ motion
    def command(self, state: FleetState) -> Command:
        """Speeds and next edges: every AGV as far along its granted holds as it can stop."""
        s = self.settings
        dt = s.time_step
        n = self.n
        budget = np.zeros(n)
        nxt_edge = np.full(n, -1, dtype=int)
        sign = np.ones(n)
        lay = state.layout
        # A budget this long already allows v_max (docs/fleet_design.md 4.1, `lanes.horizon`).
        reach = horizon(0.0, s.max_speed, s.max_acceleration, dt)
        for i in range(n):
            k = int(self.pos[i])
            path = self.path[i]
            if not self.granted(i, k):
                self.violations += 1  # never expected: an AGV on a node it does not hold
                continue
            if k >= len(path) - 1 or not self.granted(i, k + 1):
                continue
            e, d = int(state.edge[i]), float(state.dist[i])
            ce, du, dv = self._cell(i, k)
            if ce == e:
                sign[i] = 1.0 if dv > du else -1.0
                beta = abs(dv - d)
            else:
                # At the vertex node path[k], still on the previous edge.
                vtx = self.dg.node_vertex[path[k]]
                sign[i] = 1.0 if lay.head[e] == vtx else -1.0
                beta = abs(dv - du)
                nxt_edge[i] = ce
            m = k + 1
            # Granted holds beyond the reach change no speed: the walk stops there (a lone AGV on
            # a 40 km trip holds 40,000 cells, and walked them all at every step).
            while m + 1 < len(path) and beta < reach and self.granted(i, m + 1):
                _, du2, dv2 = self._cell(i, m)
                beta += abs(dv2 - du2)
                m += 1
            budget[i] = beta
            # The edge to take at the vertex ahead (when the path turns there within the reach).
            if nxt_edge[i] < 0 and m >= k + 2:
                nxt_edge[i] = self._next_edge_at_vertex(i, k, e, m)
        speed = barrier_speed(np.abs(state.speed), budget + 1e-9, s.max_speed,
                              s.max_acceleration, dt)
        speed = np.where(budget > 0, speed, 0.0)
        return Command(speed=sign * speed, next_edge=nxt_edge)

    def _next_edge_at_vertex(self, i: int, k: int, edge: int, end: int) -> int:
        """The path's edge after the vertex the AGV drives towards on ``edge``, among the cells up
        to its path node ``end`` (all granted); -1: none of them leaves ``edge``."""
        for m in range(k + 1, end):
            ce, _, _ = self._cell(i, m)
            if ce != edge:
                return ce
        return -1
