"""Stamped vehicle states and the separation of AGVs brought to one time (pure numpy, no rclpy).

A vehicle's state is only true at its ``stamp``: by the time another node compares it with
the state of another vehicle, both have moved. Every node that judges safety (the
supervisor, the vehicles' own protective stop, the monitor, the recording and the runner's
summary) therefore uses this module: `separation_at_common_time` brings every state to one
time ``t`` along its edge with its velocity and returns the least along-graph distance between
two AGVs, as a lower bound; `SeparationWatch` judges every state of a run at its own stamp
(the least separation of a run: supervisor, monitor, probe, recording, fleet monitor); the
fault campaign's series (`faults.true_separations`) and the vehicles' own prediction use its
`bring_to_time` and `GraphTables.distance` too, so there is one along-graph distance and one
way to bring a state to a time.

Bringing a state forward is clamped conservatively: a vehicle extrapolated past the end of
its edge is put at that vertex with a *slack* (the distance it may have gone beyond it,
on any edge), and every pairwise distance is lowered by both slacks. A bound on the
difference of the vehicles' clocks widens each state by ``|velocity| * clock_bound``.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

#: Tolerance (edge length units) of a position at an end of its edge, as `GuidePathGraph.check_position`.
POSITION_TOL = 1e-9


class StateError(ValueError):
    """A state message that cannot be a vehicle's state; the message says what is wrong."""


@dataclass(frozen=True)
class StampedState:
    """Where one AGV was, how fast it moved, and when.

    Attributes
    ----------
    agv_id : str
        The AGV.
    edge : str
        Its edge.
    position : float
        Distance from the edge's tail, in ``[0, length]``.
    velocity : float
        Signed speed along the edge (positive towards the head), edge lengths per second.
    stamp : float
        Time of the state (s, the vehicle's clock, ``header.stamp``).
    """

    agv_id: str
    edge: str
    position: float
    velocity: float
    stamp: float

    def age(self, now: float) -> float:
        """Seconds from the stamp to ``now`` (negative for a stamp in the future)."""
        return float(now) - self.stamp


def state_from_fields(agv_id: str, names, positions, velocities, stamp: float, graph) -> StampedState:
    """Read and check a state in the ``JointState`` layout of ``/agv/<id>/state``.

    Parameters
    ----------
    agv_id : str
        The AGV the state belongs to.
    names, positions, velocities : sequences
        ``[edge]``, ``[distance from the tail]``, ``[signed speed]`` (``velocities`` may be
        empty: speed 0).
    stamp : float
        ``header.stamp`` in seconds.
    graph : GuidePathGraph

    Raises
    ------
    StateError
        A wrong number of entries, an unknown edge, a position off its edge (outside
        ``[0, length]``), a speed or stamp that is not finite, or a zero stamp.
    """
    names, positions, velocities = list(names), list(positions), list(velocities)
    if len(names) != 1 or len(positions) != 1 or len(velocities) > 1:
        raise StateError(f"a state names 1 edge, 1 position and at most 1 velocity; got names {names}, "
                         f"positions {positions}, velocities {velocities}")
    edge = str(names[0])
    if edge not in graph.edges:
        raise StateError(f"unknown edge '{edge}' (edges: {', '.join(graph.edge_names[:16])})")
    length = graph.edges[edge].length
    try:
        d = float(positions[0])
        v = float(velocities[0]) if velocities else 0.0
        s = float(stamp)
    except (TypeError, ValueError):
        raise StateError(f"a state's position, velocity and stamp must be numbers; got {positions}, "
                         f"{velocities}, {stamp!r}") from None
    if not (math.isfinite(d) and -POSITION_TOL <= d <= length + POSITION_TOL):
        raise StateError(f"position {d!r} is off edge '{edge}': it must lie in [0, {length:g}]")
    if not math.isfinite(v):
        raise StateError(f"velocity {v!r} on '{edge}' is not a finite number")
    if not math.isfinite(s) or s <= 0.0:
        raise StateError(f"stamp {s!r}: a state needs a positive, finite header.stamp")
    return StampedState(str(agv_id), edge, min(max(d, 0.0), length), v, s)


#: How far ahead of its clock an observer (a monitor, the runner's summary) takes a state: well
#: beyond any clock difference a running system has (which the vehicles bound by clock_bound),
#: so that it never hides a true state, and refuses only a stamp no vehicle's clock can have made.
OBSERVER_AHEAD = 10.0


def check_not_ahead(state: StampedState, now: float, bound: float) -> StampedState:
    """Refuse a state stamped more than ``bound`` seconds after ``now``; return it otherwise.

    Each AGV's newest state replaces the older ones, and a state not newer than the newest is
    dropped as a duplicate: one state stamped in the future, taken, would make every true state
    after it read as old until that time, and stop the system. Its clock cannot be that far
    ahead (``bound``: the clocks' difference plus what the receiver allows), so it is refused.
    ``now`` <= 0 is no time yet (simulated time before the first ``/clock``): nothing is refused.

    Parameters
    ----------
    state : StampedState
        A state as received.
    now : float
        The receiver's clock, the one that stamps the states (s).
    bound : float
        How far ahead of ``now`` a stamp may be (s).

    Returns
    -------
    StampedState
        ``state`` itself.

    Raises
    ------
    StateError
        The stamp is more than ``bound`` after ``now``.
    """
    ahead = state.stamp - float(now)
    if now > 0.0 and ahead > bound:
        raise StateError(f"stamp {ahead:.6g} s ahead of this node's clock (more than {bound:g} s): the "
                         f"clocks of {state.agv_id} and this node differ that much, or the state is forged")
    return state


class WriterWatch:
    """Two writers of one AGV's state topic, told from the states themselves.

    One vehicle's states arrive with increasing stamps (a best-effort reader drops an older one,
    a reliable one delivers in order), and each lies within reach of the one before: at most
    ``max(|v_before|, |v_now|)`` times the time between their stamps, plus ``tolerance``, along
    the graph. A second writer on the topic (a forged vehicle beside the true one, or a vehicle
    started twice) interleaves its states with the first's: again and again a state is not newer
    than the last one (stamped behind it), or is out of reach of it (somewhere else). A restart
    or a displacement breaks the rule once. ``anomalies`` breaks within ``window`` seconds are a
    conflict, which lasts until no break has been seen for ``hold`` seconds. Whoever sees a
    conflict cannot tell the AGV's true states from the others and stops (docs/ros.md, "Forged
    states"). A forger that silences the true vehicle, or follows its true path, is not seen.

    Parameters
    ----------
    graph : GuidePathGraph
        For the distances between states.
    anomalies : int
        Breaks of the rule that make a conflict.
    window, hold : float
        Seconds (any monotonic clock the caller uses for ``now``).
    tolerance : float
        Slack of the reach (edge lengths): clocks, rounding.
    max_speed : float, optional
        The AGVs' speed limit, where the watcher knows it: a state claiming more than
        `SPEED_MARGIN` times it breaks the rule, and the reach is computed with at most that
        speed (a forger claiming a huge velocity would otherwise reach everywhere).
    """

    #: How far above ``max_speed`` a claimed velocity may be (measurement, rounding).
    SPEED_MARGIN = 1.5

    def __init__(self, graph, anomalies: int = 3, window: float = 5.0, hold: float = 5.0,
                 tolerance: float = 0.05, max_speed: float | None = None):
        self.tables = tables(graph)
        self.limit = None if max_speed is None else self.SPEED_MARGIN * float(max_speed)
        self.anomalies, self.window, self.hold = int(anomalies), float(window), float(hold)
        self.tolerance = float(tolerance)
        self._last: dict[str, StampedState] = {}
        self._breaks: dict[str, list[float]] = {}
        self._since: dict[str, float] = {}   # AGV -> the last break of a conflict

    def observe(self, state: StampedState, now: float) -> None:
        """One received (and checked) state of ``state.agv_id``."""
        a = state.agv_id
        last = self._last.get(a)
        if last is None:
            self._last[a] = state
            return
        if state.stamp > last.stamp:
            speed = max(abs(last.velocity), abs(state.velocity))
            plausible = self.limit is None or abs(state.velocity) <= self.limit
            if self.limit is not None:
                speed = min(speed, self.limit)
            reach = speed * (state.stamp - last.stamp) + self.tolerance
            self._last[a] = state
            if plausible and self.tables.distance(last.edge, last.position, state.edge, state.position) <= reach:
                return
        breaks = [t for t in self._breaks.get(a, []) if now - t <= self.window] + [now]
        self._breaks[a] = breaks[-self.anomalies:]
        if len(breaks) >= self.anomalies or a in self._since:
            self._since[a] = now

    def conflicts(self, now: float) -> tuple[str, ...]:
        """The AGVs whose state topics have two writers now, sorted."""
        since = list(self._since.items())   # one C call: safe beside another thread's observe
        for a, t in since:
            if now - t > self.hold:
                self._since.pop(a, None)
        return tuple(sorted(a for a, t in since if now - t <= self.hold))

    def reason(self, now: float, topic_of) -> str | None:
        """Why to stop for a conflict now (``topic_of(agv_id)``: its state topic's name), or None."""
        who = self.conflicts(now)
        if not who:
            return None
        return (f"two writers publish {', '.join(topic_of(a) for a in who)} (a forged or a duplicated "
                f"vehicle): the true states cannot be told from the others; stopped until one writer "
                f"is heard for {self.hold:g} s")


class GraphTables:
    """Plain-Python lookup tables of a graph for scalar distances in control loops.

    `GuidePathGraph.distance` is vectorized; for the few positions of one control step its
    array set-up costs more than the arithmetic, so the loops use these tables instead.
    """

    def __init__(self, graph):
        self.vidx = {v: k for k, v in enumerate(graph.vertex_names)}
        # All-pairs shortest paths by Floyd-Warshall in numpy: guide-path graphs are small, and
        # a node's first control step should not wait for scipy to be imported.
        n = len(graph.vertex_names)
        D = np.full((n, n), math.inf)
        np.fill_diagonal(D, 0.0)
        for e in graph.edges.values():
            t, h = self.vidx[e.tail], self.vidx[e.head]
            D[t, h] = D[h, t] = min(D[t, h], float(e.length))
        for k in range(n):
            np.minimum(D, D[:, k:k + 1] + D[k:k + 1, :], out=D)
        self.D = D.tolist()
        self.ends = {n: (self.vidx[e.tail], self.vidx[e.head], float(e.length)) for n, e in graph.edges.items()}
        #: Position of each edge in the order of `ends` (a result built over a subset of the edges
        #: lists them in that order, as a loop over all of them would).
        self.edge_rank = {n: k for k, n in enumerate(self.ends)}
        #: ``incident[v]``: ``(edge, 0)`` for every edge whose tail is v, ``(edge, 1)`` whose head is.
        self.incident = [[] for _ in range(n)]
        for name, (t, h, _) in self.ends.items():
            self.incident[t].append((name, 0))
            self.incident[h].append((name, 1))
        # Per vertex, every vertex it reaches, nearest first (`vertices_within`): built once.
        self._near = None

    def vertices_within(self, v: int, radius: float) -> tuple[list, list]:
        """``(distances, vertices)``: the vertices at along-graph distance at most ``radius`` from
        vertex ``v``, nearest first (empty for a negative ``radius``).

        The balls of the claim checks and of `movement_authority.forbidden_intervals`: what lies
        near a point is found from the vertices near its edge's ends, not by a loop over the graph.
        """
        if self._near is None:
            near = []
            for row in self.D:
                order = sorted((d, u) for u, d in enumerate(row) if d < math.inf)
                near.append(([d for d, _ in order], [u for _, u in order]))
            self._near = near
        ds, us = self._near[v]
        k = bisect.bisect_right(ds, radius)
        return ds[:k], us[:k]

    def distance(self, e1: str, d1: float, e2: str, d2: float) -> float:
        """Shortest along-graph distance between (e1, d1) and (e2, d2)."""
        t1, h1, l1 = self.ends[e1]
        t2, h2, l2 = self.ends[e2]
        D = self.D
        best = abs(d1 - d2) if e1 == e2 else math.inf
        a, b = l1 - d1, l2 - d2
        return min(best, d1 + D[t1][t2] + d2, d1 + D[t1][h2] + b, a + D[h1][t2] + d2, a + D[h1][h2] + b)

    def vertex_to_point(self, v: int, e: str, d: float) -> float:
        t, h, length = self.ends[e]
        return min(self.D[v][t] + d, self.D[v][h] + length - d)


_TABLES: dict = {}


def tables(graph) -> GraphTables:
    """The `GraphTables` of ``graph`` (built once per graph object)."""
    t = _TABLES.get(id(graph))
    if t is None or t[0] is not graph:
        t = _TABLES[id(graph)] = (graph, GraphTables(graph))
    return t[1]


def bring_to_time(state: StampedState, graph, t: float, clock_bound: float = 0.0) -> tuple[str, float, float]:
    """Where ``state`` is at time ``t``, moving on along its edge with its velocity.

    Returns
    -------
    (edge, position, slack)
        The position clamped into the edge and the slack: how far the AGV may be from it
        (the extrapolation beyond the end of the edge, plus ``|velocity| * clock_bound``).
    """
    length = tables(graph).ends[state.edge][2]
    target = state.position + state.velocity * (float(t) - state.stamp)
    clamped = min(max(target, 0.0), length)
    return state.edge, clamped, abs(target - clamped) + abs(state.velocity) * float(clock_bound)


def separation_at_common_time(states: Mapping[str, StampedState], graph, t: float | None = None,
                              *, clock_bound: float = 0.0) -> float:
    """Least along-graph distance between two AGVs, every state brought to one time.

    Parameters
    ----------
    states : mapping agv_id -> StampedState
        The latest state of each AGV.
    graph : GuidePathGraph
    t : float, optional
        The common time (s, the stamps' clock). Default: the newest stamp.
    clock_bound : float
        Bound (s) on the difference between the clocks that stamped the states.

    Returns
    -------
    float
        A lower bound on the least pairwise distance at ``t`` (0 when two AGVs may touch);
        ``inf`` for fewer than two states.
    """
    items = list(states.values())
    if len(items) < 2:
        return math.inf
    if t is None:
        t = max(s.stamp for s in items)
    brought = [bring_to_time(s, graph, t, clock_bound) for s in items]
    tab = tables(graph)
    best = math.inf
    for k, (e1, p1, k1) in enumerate(brought):
        for e2, p2, k2 in brought[k + 1:]:
            best = min(best, tab.distance(e1, p1, e2, p2) - k1 - k2)
    return float(max(0.0, best))


#: A gap (s) between two states of one AGV across which its path is unknown: it is taken to stand
#: where the first of them put it.
SILENT_AFTER = 0.5
#: How far (s) the newest stamp a watcher has heard must be past an AGV's last state before its
#: silence is taken as real, not as states still queued for a watcher that was starved of CPU.
SETTLED_AFTER = 3.0


def position_between(a: StampedState, b: StampedState, t: float, graph) -> tuple[str, float, float]:
    """Where an AGV was at ``t`` between two of its states (``a.stamp <= t <= b.stamp``).

    Interpolated at constant speed along the path from ``a`` to ``b`` (through the vertex
    their edges share when they differ). Returns (edge, position, slack); the slack is 0
    unless the two states do not share an edge or a vertex (a jump, such as a displacement),
    where the AGV is put at ``a`` with the distance to ``b`` as slack.
    """
    tab = tables(graph)
    span = b.stamp - a.stamp
    f = 0.0 if span <= 0.0 else min(max((t - a.stamp) / span, 0.0), 1.0)
    if a.edge == b.edge:
        return a.edge, a.position + f * (b.position - a.position), 0.0
    ta, ha, la = tab.ends[a.edge]
    tb, hb, lb = tab.ends[b.edge]
    for va, da in ((ta, a.position), (ha, la - a.position)):
        for vb, db in ((tb, b.position), (hb, lb - b.position)):
            if va == vb:
                u = f * (da + db)
                if u <= da:
                    return a.edge, (a.position - u) if va == ta else (a.position + u), 0.0
                w = u - da
                return b.edge, w if vb == tb else lb - w, 0.0
    return a.edge, a.position, tab.distance(a.edge, a.position, b.edge, b.position)


class SeparationWatch:
    """The least separation of a run from every state of every AGV, judged at its own stamp.

    Comparing a state with another AGV's *latest* state means extrapolating over however long
    that one was delayed (and, past a vertex, conservatively). Here each state is compared at
    its own stamp with the other AGV's position interpolated between its two states around
    that stamp, as soon as both have arrived; so the minimum is the true one of the sampled
    trajectories. Across a gap of more than `SILENT_AFTER` seconds between two states of an
    AGV (a restart, or states this watcher did not hear) its path is unknown, and a straight
    line from where it stopped to where it was next heard of would be a path it never drove:
    it is taken to stand where it was before the gap. A state whose counterpart has not arrived
    yet waits for it: a watcher starved of CPU hears one AGV's queued states before another's,
    and judging those against where the other was last heard of would report a meeting that
    never was. Only when the watcher has heard of `SETTLED_AFTER` seconds past an AGV's last
    state is its silence taken as real: the states of the others from `SILENT_AFTER` after it on
    are judged against where it stands. The rules are the same whatever the order in which the
    states arrive, so the result does not depend on it (except for a silence that `settle` ends
    before its next state came).

    Parameters
    ----------
    graph : GuidePathGraph
    history : int
        States kept per AGV (enough for `SETTLED_AFTER` seconds at the states' rate).
    """

    def __init__(self, graph, history: int = 2048):
        import collections

        self.graph = graph
        self.history: dict = collections.defaultdict(lambda: collections.deque(maxlen=history))
        self.least = math.inf
        self.newest = -math.inf
        self._silent: dict = {}  # agv_id -> stamp of the last state it was taken silent after

    def _at(self, agv_id, states, t: float):
        """(edge, position, slack) of the AGV with ``states`` at ``t``, or None if not yet known."""
        if not states or t < states[0].stamp:
            return None
        last = states[-1]
        if t >= last.stamp:
            if t == last.stamp or (t - last.stamp >= SILENT_AFTER and self._silent.get(agv_id) == last.stamp):
                return last.edge, last.position, 0.0
            return None
        lo, hi = 0, len(states) - 1
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if states[mid].stamp <= t:
                lo = mid
            else:
                hi = mid
        return self._path(states[lo], states[hi], t)

    def _path(self, a: StampedState, b: StampedState, t: float):
        """Where the AGV of consecutive states ``a``, ``b`` was at ``t`` (a gap: where it was at ``a``)."""
        if b.stamp - a.stamp > SILENT_AFTER:
            return a.edge, a.position, 0.0
        return position_between(a, b, t, self.graph)

    def _pair(self, p, q) -> float:
        return max(0.0, tables(self.graph).distance(p[0], p[1], q[0], q[1]) - p[2] - q[2])

    def add(self, state: StampedState) -> float:
        """Record ``state``; return the least separation judged with it (inf if none could be yet)."""
        own = self.history[state.agv_id]
        if own and state.stamp <= own[-1].stamp:
            return math.inf
        prev = own[-1] if own else None
        own.append(state)
        here = (state.edge, state.position, 0.0)
        best = math.inf
        for agv_id, states in self.history.items():
            if agv_id == state.agv_id or not states:
                continue
            other = self._at(agv_id, states, state.stamp)
            if other is not None:
                best = min(best, self._pair(here, other))
            if prev is not None:
                # The other's states since our previous one, against our path between the two.
                for q in reversed(states):
                    if q.stamp <= prev.stamp:
                        break
                    if q.stamp < state.stamp:
                        best = min(best, self._pair((q.edge, q.position, 0.0), self._path(prev, state, q.stamp)))
        if state.stamp > self.newest:
            self.newest = state.stamp
            best = min(best, self.settle(self.newest - SETTLED_AFTER))
        self.least = min(self.least, best)
        return best

    def settle(self, until: float = math.inf) -> float:
        """Take every AGV not heard of since ``until`` (default: any) as silent for good.

        The states of the other AGVs from `SILENT_AFTER` after its last one on are judged against
        where it stands, and so are their later states as they arrive. A watcher calls it with no
        argument when no more states will come (the end of a record).

        Returns
        -------
        float
            The least separation so judged (inf if none).
        """
        best = math.inf
        for agv_id, states in self.history.items():
            if not states or states[-1].stamp > until or self._silent.get(agv_id) == states[-1].stamp:
                continue
            last = states[-1]
            self._silent[agv_id] = last.stamp
            here = (last.edge, last.position, 0.0)
            for other_id, others in self.history.items():
                if other_id == agv_id:
                    continue
                for q in reversed(others):
                    if q.stamp < last.stamp + SILENT_AFTER:
                        break
                    best = min(best, self._pair((q.edge, q.position, 0.0), here))
        self.least = min(self.least, best)
        return best
