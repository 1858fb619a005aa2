"""The latched hybrid edge-point-field controller (paper eq_hybrid, MATH.md section 8).

One edge point field per state of G: on each block position ``(B_k, k)`` and on every other
reachable edge. The field of state ``S`` has its goal inside the edge of ``S`` and is scaled so
that ``Phi_S <= alpha`` exactly on the capture ball ``d <= rho_S`` around the goal, which lies
inside the domain of the field of ``G(S)``: each field prepares the next. The controller runs
the field of its current state and, once ``Phi_S <= alpha``, switches to the field of ``G(S)``.
The switch is latched: the state only moves forward, so the AGV cannot chatter back when
``Phi_S`` rises again on its way out. The edge transitions are then exactly the G-iterates
(the paper's Proposition "hybrid").
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence, TYPE_CHECKING

from .edge_point_field import EdgePointField, prepares
from .graph_controller import GraphController, State
from .language import BlockError

if TYPE_CHECKING:
    from agv_graph_control.graph.guide_path import GuidePathGraph


#: A speed below -BACKWARDS drives an edge head to tail; at a goal a field's speed is 0 up to
#: rounding (-1.3e-15 seen), which is no motion against a one-way lane.
BACKWARDS = 1e-9


class OutsideDomainError(ValueError):
    """The AGV is where the active field gives no motion; the message says where."""


class Command(NamedTuple):
    """What the controller commands at one position.

    Attributes
    ----------
    edge : str
        Edge the command applies to: the AGV's edge, or at a vertex the edge to leave on.
    speed : float
        Signed ``d(dist)/dt`` on ``edge`` (+ = toward its head).
    vertex : str or None
        The vertex the AGV is at, None inside an edge.
    state : State
        Active discrete state (after any switch at this call).
    goal : tuple (str, float)
        Goal of the active field.
    lyapunov : float
        Active field's ``Phi`` at the position.
    switched : bool
        The latched switch to ``G(state)`` fired at this call.
    reinitialized : bool
        The position was outside the active field's domain (the AGV was moved by hand); the
        state was reset from the AGV's edge.
    next_edge : str or None
        Edge to continue on at the vertex ``edge`` heads for (the field's goal edge), None
        when the motion heads for the goal.
    next_speed : float
        Signed speed on ``next_edge`` at that vertex (equal in size to the arrival speed).
    """

    edge: str
    speed: float
    vertex: str | None
    state: State
    goal: tuple
    lyapunov: float
    switched: bool
    reinitialized: bool
    next_edge: str | None = None
    next_speed: float = 0.0


class HybridController:
    """Single-AGV hybrid controller realizing a block on any guide-path graph.

    Parameters
    ----------
    graph : GuidePathGraph
    block : str or sequence of str
        The pattern, a closed legal cycle (see `parse_block`; ``EDGE@DIST`` sets a goal).
    speed : float
        Cruise speed (length unit per second).
    alpha : float
        Switching level, ``0 < alpha < 1``.
    capture : float
        Capture radius as a fraction of the distance from a goal to the nearer end of its
        edge, ``0 < capture < 1``.
    goal_fraction : float
        Default goal position as a fraction of the edge length, ``0 < goal_fraction < 1``.
    ramp : float, optional
        Goal distance below which fields slow down; default each field's capture radius.
    vertex_tol : float
        Distance from an end at which the AGV counts as at the vertex.

    Raises
    ------
    BlockError
        Bad block (see `parse_block`).
    ValueError
        A parameter out of range, with the allowed range.
    """

    def __init__(self, graph: GuidePathGraph, block: str | Sequence[str], speed: float = 1.0, alpha: float = 0.5,
                 capture: float = 0.5, goal_fraction: float = 0.5, ramp: float | None = None,
                 vertex_tol: float = 1e-9):
        for name, val in (("alpha", alpha), ("capture", capture), ("goal_fraction", goal_fraction)):
            if not 0.0 < float(val) < 1.0:
                raise ValueError(f"{name} must lie strictly between 0 and 1, got {val}")
        if not float(speed) > 0.0 or not math.isfinite(float(speed)):
            raise ValueError(f"speed must be a positive finite number, got {speed}")
        if ramp is not None and not float(ramp) > 0.0:
            raise ValueError(f"ramp must be positive, got {ramp}")
        self.graph = graph
        self.G = GraphController(graph, block)
        self.alpha = float(alpha)
        self.vertex_tol = float(vertex_tol)
        states = [State(e, k) for k, e in enumerate(self.G.block)]
        states += [State(e, -1) for e in graph.edge_names
                   if e in self.G.partition.level_of and self.G.partition.level_of[e] > 0]
        self.states = states
        goal, rho = {}, {}
        for s in states:
            length = graph.edges[s.edge].length
            g = self.G.goals[s.phase] if s.phase >= 0 else None
            goal[s] = goal_fraction * length if g is None else g
            rho[s] = capture * min(goal[s], length - goal[s])
        self.capture_radius = rho
        pred: dict[State, list[State]] = {s: [] for s in states}
        for s in states:
            pred[self.G.successor(s)].append(s)
        self.fields: dict[State, EdgePointField] = {}
        for s in states:
            e = graph.edges[s.edge]
            splits = {}
            for f in graph.edge_names:
                fe = graph.edges[f]
                if f == s.edge or {fe.tail, fe.head} != {e.tail, e.head}:
                    continue
                # a split point on a parallel edge, clear of the capture ball of any
                # predecessor on it (that ball must lie in this field's domain)
                balls = [(goal[p] - rho[p], goal[p] + rho[p]) for p in pred[s] if p.edge == f]
                if balls:
                    lo, hi = balls[0]
                    splits[f] = 0.5 * lo if lo > fe.length - hi else 0.5 * (hi + fe.length)
            self.fields[s] = EdgePointField(
                graph, s.edge, goal=goal[s], speed=speed, scale=self.alpha / rho[s],
                ramp=rho[s] if ramp is None else ramp, splits=splits)
        for s in states:
            nxt = self.G.successor(s)
            if nxt != s and not prepares(self.fields[s], self.fields[nxt], self.alpha):
                raise BlockError(f"the block cannot be realized with these fields: the field of "
                                 f"{tuple(s)} does not prepare the field of {tuple(nxt)} (try other "
                                 "goal points, EDGE@DIST)")
        why = self.one_way_breach(states[0], self.fields[states[0]].goal)
        if why is not None:
            raise BlockError(f"the block drives {why}; the graph declares it one-way (tail to head only). The "
                             "fields take each edge's shortest way out to the next one: write the block the "
                             "other way round, or move its goals (EDGE@DIST, --goal-fraction) so that the "
                             "shortest ways run with the lanes, or drop the edge from one_way")
        self.state: State | None = None
        self.observed: list[str] = []
        self.switches: list[tuple[State, State]] = []

    def one_way_breach(self, state: State, dist: float, edge: str | None = None) -> str | None:
        """How the AGV, in ``state`` at ``dist`` on ``edge`` (default the state's edge), would drive
        a one-way edge of the graph (``graph.one_way``) head to tail on its way along the G-orbit
        and once around the block; None if it never would.

        Each field drives the AGV along its edge towards its goal, then the next field takes it
        out through one end onto the next edge (at the switch the AGV is within the capture ball
        of the goal, where the next field's direction on the edge is the same as at the goal).
        """
        one_way = getattr(self.graph, "one_way", frozenset())
        if not one_way:
            return None
        seen, s, on, x = set(), state, edge or state.edge, float(dist)
        while True:
            if on != s.edge:   # out of edge `on` through one end, into the edge of s
                a, b = self.graph.edges[on], self.graph.edges[s.edge]
                w = float(self.fields[s].velocity(on, x))
                if on in one_way and w < -BACKWARDS:
                    return f"edge {on} head to tail (out through its tail {a.tail} towards {s.edge})"
                vertex = a.head if w > 0.0 else a.tail
                if s.edge in one_way and b.tail != vertex:
                    return f"edge {s.edge} head to tail (into it at its head {vertex}, from {on})"
                on, x = s.edge, (0.0 if b.tail == vertex else b.length)
            if s in seen:
                return None
            seen.add(s)
            f = self.fields[s]
            if s.edge in one_way and float(f.velocity(s.edge, x)) < -BACKWARDS:
                return f"edge {s.edge} head to tail (from {s.edge}:{x:.6g} back to its goal {f.goal:.6g})"
            nxt = self.G.successor(s)
            if nxt == s:
                return None
            x, s = f.goal, nxt

    # ------------------------------------------------------------------ discrete state
    @property
    def field(self) -> EdgePointField:
        """The active edge point field."""
        if self.state is None:
            raise RuntimeError("the controller has no state yet: call reset(edge, dist) first")
        return self.fields[self.state]

    def reset(self, edge: str, dist: float | None = None) -> State:
        """Start from an AGV on ``edge``; the state is G's initial state for that edge (it
        does not depend on ``dist``).

        Raises `BlockError` if the block cannot be reached from ``edge``, or (``dist`` given)
        only by driving a one-way edge head to tail (`one_way_breach`).
        """
        self.state = self._start_state(edge, dist)
        self.observed = [edge]
        self.switches = []
        return self.state

    def _start_state(self, edge: str, dist: float | None) -> State:
        state = self.G.initial_state(edge)
        if dist is not None:
            why = self.one_way_breach(state, dist)
            nxt = self.G.successor(state)
            if why is not None and nxt != state and bool(self.fields[nxt].in_domain(edge, dist)) \
                    and self.one_way_breach(nxt, dist, edge) is None:
                # Past its goal on a one-way edge: on to the next field at once, as if it had
                # switched there (going back to the goal would drive the lane head to tail).
                return nxt
            if why is not None:
                ok = [e for e in self.graph.edge_names if e != edge and e in self.G.partition.level_of
                      and self.one_way_breach(self.G.initial_state(e), self.fields[self.G.initial_state(e)].goal) is None]
                raise BlockError(f"from {edge}:{float(dist):.6g} the AGV would drive {why} on the graph controller's "
                                 "way to the block (G's least legal successors, which know no lane directions); "
                                 "the graph declares it one-way: start it on an edge from which that way runs with "
                                 f"the lanes{', e.g. ' + ', '.join(ok[:4]) if ok else ''}")
        return state

    def switch(self) -> bool:
        """Move to ``G(state)`` (the latched switch); False when ``G(state) == state``."""
        nxt = self.G.successor(self.state)
        if nxt == self.state:
            return False
        self.switches.append((self.state, nxt))
        self.state = nxt
        return True

    def observe(self, edge: str, dist: float) -> bool:
        """Update the latched state at a position; True when the switch fired."""
        if self.state is None:
            self.reset(edge, dist)
        if not self.observed or self.observed[-1] != edge:
            self.observed.append(edge)
        phi = float(self.field.lyapunov(edge, dist))
        if phi <= self.alpha:
            return self.switch()
        return False

    def expected(self) -> list[str]:
        """The G-iterates as long as the observed excursion."""
        if not self.observed:
            return []
        return self.G.edge_orbit(self.observed[0], len(self.observed))

    # ------------------------------------------------------------------ continuous part
    def command(self, edge: str, dist: float) -> Command:
        """Observe the AGV at ``(edge, dist)`` and return the commanded motion.

        At a vertex the command names the edge to leave on (the active field's goal edge when
        the vertex is one of its ends) and the signed speed on it.
        """
        self.graph.check_position(edge, dist, tol=max(self.vertex_tol, 1e-9))
        reinit = False
        if self.state is None:
            self.reset(edge, dist)
        elif not bool(self.field.in_domain(edge, dist)):
            vertex = self.graph.vertex_at(edge, dist, self.vertex_tol)
            if vertex is None or self.field.exit_edge(vertex) is None:
                self.state = self._start_state(edge, dist)   # moved by hand: as from a start (one-way lanes too)
                reinit = True
        switched = self.observe(edge, dist)
        f = self.field
        vertex = self.graph.vertex_at(edge, dist, self.vertex_tol)
        out_edge, at = edge, dist
        if vertex is not None:
            exit_edge = f.exit_edge(vertex)
            if exit_edge is not None and exit_edge != edge:
                out_edge = exit_edge
                e = self.graph.edges[exit_edge]
                at = 0.0 if e.tail == vertex else e.length
        speed = float(f.velocity(out_edge, at))
        if math.isnan(speed):
            raise OutsideDomainError(f"position ({edge}, {dist:.6g}) is outside the domain of the "
                                     f"active field (goal edge '{f.edge}'): no command from here")
        next_edge, next_speed = None, 0.0
        if out_edge != f.edge and speed != 0.0:
            oe = self.graph.edges[out_edge]
            ahead = oe.head if speed > 0 else oe.tail
            if f.exit_edge(ahead) is not None:
                ge = self.graph.edges[f.edge]
                next_edge = f.edge
                next_speed = float(f.velocity(f.edge, 0.0 if ge.tail == ahead else ge.length))
        one_way = getattr(self.graph, "one_way", frozenset())
        if (out_edge in one_way and speed < -BACKWARDS) or (next_edge in one_way and next_speed < -BACKWARDS):
            # Never a command against a lane's direction (the AGV was moved by hand into the
            # active field's domain where its route to the goal runs a one-way edge backwards).
            # From there as from a start first: it may go on along the lanes (a push onto its block).
            if not reinit:
                before, self.state = self.state, self._start_state(edge, dist)
                if self.state != before:
                    return self.command(edge, dist)
            bad = out_edge if out_edge in one_way and speed < -BACKWARDS else next_edge
            raise BlockError(f"no command at ({edge}, {dist:.6g}): the field to goal edge '{f.edge}' would "
                             f"drive one-way edge {bad} head to tail; put the AGV where the block is reached "
                             "along the lanes' directions")
        return Command(out_edge, speed, vertex, self.state, (f.edge, f.goal),
                       float(f.lyapunov(out_edge, at)), switched, reinit, next_edge, next_speed)

    def describe(self) -> dict:
        """JSON-ready block, levels, unreachable part and the fields' goals and radii."""
        out = self.G.describe()
        out["alpha"] = self.alpha
        out["fields"] = [{"edge": s.edge, "phase": s.phase, "goal": self.fields[s].goal,
                          "capture_radius": self.capture_radius[s],
                          "successor": list(self.G.successor(s))} for s in self.states]
        return out


__all__ = ["Command", "HybridController", "BlockError", "State"]
