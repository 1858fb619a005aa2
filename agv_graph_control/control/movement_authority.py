"""Movement authorities: how far each AGV may go, so that separation holds whatever the timing.

Pure numpy (no rclpy). Every command of the supervisor carries, besides the motion, a
*movement authority*: a route of at most `MAX_ROUTE_EDGES` edges the vehicle may travel
(`Segment` s, from its rear end to its *limit*) and an expiry, the stamp of the vehicle
state it answers plus a validity. The vehicle (`agv_graph_control.control.kinematics`)

* brakes with its finite deceleration ``a`` so that it stops at or before the limit
  (its stopping distance from speed ``v`` is ``v**2 / (2 a)``, `stopping_distance`),
* brakes when its authority has expired or is missing, and never leaves the route.

The supervisor grants an authority only if its region stays at least ``min_separation``
from every region another AGV may still reach (its *claim*, `AuthorityLedger.claim`: its
last reported position, the part of the authority it holds that it can still reach, and
every authority granted to it that it may still accept). The regions are unions of
intervals on the graph's edges and their distance is the along-graph distance. So two
AGVs stay at least ``min_separation`` apart for any delay, loss, duplication or
reordering of messages and any starvation or death of the supervisor: a vehicle that
hears nothing stops inside the region it holds.

A separation already below ``min_separation`` (a vehicle pushed onto another) is never
made smaller: an authority then may not come closer to another claim than the vehicle
is, and `separating_speed` gives the motion that increases the separation (recovery).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

from agv_graph_control.control.stamped_state import tables

#: Most edges a route may name (the edge being travelled and the next one).
MAX_ROUTE_EDGES = 2
#: Longest validity a vehicle accepts (s).
MAX_VALIDITY = 60.0
#: Tolerance of positions at the end of an edge and on a route (edge length units).
TOL = 1e-9
#: Default stopping distance from max_speed (edge lengths): the default deceleration is
#: ``max_speed**2 / (2 * DEFAULT_STOPPING_DISTANCE)``, 8 edge lengths/s^2 at max_speed 1.
DEFAULT_STOPPING_DISTANCE = 1.0 / 16.0


def default_deceleration(max_speed: float) -> float:
    """The deceleration that stops a vehicle from ``max_speed`` within `DEFAULT_STOPPING_DISTANCE`."""
    return max_speed * max_speed / (2.0 * DEFAULT_STOPPING_DISTANCE)
#: Default validity of an authority after the stamp of the state it answers (s).
DEFAULT_VALIDITY = 0.5
#: Default least along-graph distance between two AGVs (supervisor and vehicles).
DEFAULT_MIN_SEPARATION = 0.05


class AuthorityError(ValueError):
    """A movement authority a vehicle refuses; the message says what is wrong."""


def stopping_distance(speed: float, deceleration: float) -> float:
    """Distance ``v**2 / (2 a)`` to stop from ``speed`` at ``deceleration`` (inf for a = inf: 0)."""
    if math.isinf(deceleration):
        return 0.0
    return speed * speed / (2.0 * deceleration)


@dataclass(frozen=True)
class Segment:
    """Part of a route: along ``edge`` from distance ``start`` to distance ``end`` (from its tail)."""

    edge: str
    start: float
    end: float

    @property
    def length(self) -> float:
        return abs(self.end - self.start)

    @property
    def direction(self) -> int:
        """+1 towards the edge's head, -1 towards its tail, 0 for a point."""
        return int(self.end > self.start) - int(self.end < self.start)


@dataclass(frozen=True)
class MovementAuthority:
    """A route the vehicle may travel until ``stamp + validity``.

    Attributes
    ----------
    segments : tuple of Segment
        In the order of travel: the first starts at the rear end, the last ends at the limit;
        each but the last ends at the vertex where the next starts.
    stamp : float
        Stamp (s) of the vehicle state the authority answers (the vehicle's clock).
    validity : float
        Seconds after ``stamp`` the authority expires.
    """

    segments: tuple
    stamp: float
    validity: float

    @property
    def expiry(self) -> float:
        return self.stamp + self.validity

    @property
    def length(self) -> float:
        return sum(s.length for s in self.segments)

    @property
    def limit(self) -> tuple[str, float]:
        """The furthest point the vehicle may reach: (edge, distance)."""
        last = self.segments[-1]
        return last.edge, last.end

    @property
    def edges(self) -> list[str]:
        return [s.edge for s in self.segments]

    def intervals(self, lo: float = 0.0, hi: float | None = None) -> list[tuple[str, float, float]]:
        """The region of the route between arc lengths ``lo`` and ``hi`` as (edge, min, max) intervals."""
        hi = self.length if hi is None else hi
        out, s0 = [], 0.0
        for seg in self.segments:
            a, b = max(lo, s0), min(hi, s0 + seg.length)
            if a <= b + TOL:
                p, q = self._at(seg, a - s0), self._at(seg, b - s0)
                out.append((seg.edge, min(p, q), max(p, q)))
            s0 += seg.length
        return out

    @staticmethod
    def _at(seg: Segment, u: float) -> float:
        return seg.start + seg.direction * u

    def locate(self, graph, edge: str, position: float) -> float | None:
        """Arc length along the route of the vehicle position (edge, position); None if off the route.

        A position at a vertex matches a segment of any edge that starts or ends at that vertex.
        """
        here = graph.vertex_at(edge, position, TOL)
        s0 = 0.0
        best = None
        for seg in self.segments:
            lo, hi = min(seg.start, seg.end), max(seg.start, seg.end)
            if seg.edge == edge and lo - TOL <= position <= hi + TOL:
                best = s0 + min(abs(position - seg.start), seg.length)
                break
            if here is not None:
                for u in (seg.start, seg.end):
                    if graph.vertex_at(seg.edge, u, TOL) == here:
                        best = s0 + abs(u - seg.start)
                        break
                if best is not None:
                    break
            s0 += seg.length
        return best

    def point_at(self, s: float) -> tuple[int, str, float]:
        """(segment index, edge, distance) at arc length ``s`` (clamped to the route).

        At a vertex joining two segments the later segment is returned, so that a vehicle
        reaching it continues on the next edge.
        """
        s = min(max(s, 0.0), self.length)
        s0 = 0.0
        last = len(self.segments) - 1
        for k, seg in enumerate(self.segments):
            if s < s0 + seg.length or k == last:
                return k, seg.edge, self._at(seg, min(s - s0, seg.length))
            s0 += seg.length
        raise AssertionError("unreachable")

    # ------------------------------------------------------------------ message layout
    def to_lists(self) -> tuple[list[str], list[float], list[float]]:
        """``(name, position, effort)`` of the command's JointState (see docs/ros.md).

        ``name[k]`` is route edge k, ``position[2k], position[2k+1]`` the distances (from the
        edge's tail) between which the route runs along it, in the order of travel, and
        ``effort = [validity]``; ``header.stamp`` is `stamp`.
        """
        names = [s.edge for s in self.segments]
        positions = [v for s in self.segments for v in (float(s.start), float(s.end))]
        return names, positions, [float(self.validity)]


def authority_from_lists(names, positions, effort, stamp: float, graph) -> MovementAuthority:
    """Read and check the authority of a command (the layout of `MovementAuthority.to_lists`).

    Raises
    ------
    AuthorityError
        No authority (empty ``position``), a wrong number of entries, unknown edges,
        distances off their edges or not finite, segments that do not join at a vertex,
        or a validity that is not in (0, `MAX_VALIDITY`].
    """
    names, positions, effort = list(names), list(positions), list(effort)
    if not positions:
        raise AuthorityError("the command carries no movement authority (empty position list): the "
                             "vehicle does not move without one")
    if not 1 <= len(names) <= MAX_ROUTE_EDGES:
        raise AuthorityError(f"an authority names 1 to {MAX_ROUTE_EDGES} route edges, got {len(names)}")
    if len(positions) != 2 * len(names):
        raise AuthorityError(f"an authority needs 2 positions (from, to) per route edge: {len(names)} "
                             f"edges but {len(positions)} positions")
    if len(effort) != 1:
        raise AuthorityError(f"an authority carries its validity as effort=[seconds], got {effort}")
    try:
        validity = float(effort[0])
        vals = [float(v) for v in positions]
        stamp = float(stamp)
    except (TypeError, ValueError):
        raise AuthorityError("an authority's positions and validity must be numbers") from None
    if not (math.isfinite(validity) and 0.0 < validity <= MAX_VALIDITY):
        raise AuthorityError(f"validity {validity!r}: give seconds in (0, {MAX_VALIDITY:g}]")
    if not math.isfinite(stamp) or stamp <= 0.0:
        raise AuthorityError(f"stamp {stamp!r}: an authority answers a state with a positive stamp")
    segments = []
    for k, name in enumerate(names):
        name = str(name)
        if name not in graph.edges:
            raise AuthorityError(f"unknown route edge '{name}' (edges: {', '.join(graph.edge_names[:16])})")
        length = graph.edges[name].length
        a, b = vals[2 * k], vals[2 * k + 1]
        for v in (a, b):
            if not (math.isfinite(v) and -TOL <= v <= length + TOL):
                raise AuthorityError(f"route distance {v!r} is off edge '{name}' (in [0, {length:g}])")
        segments.append(Segment(name, min(max(a, 0.0), length), min(max(b, 0.0), length)))
    for prev, seg in zip(segments[:-1], segments[1:]):
        v_end = graph.vertex_at(prev.edge, prev.end, TOL)
        v_start = graph.vertex_at(seg.edge, seg.start, TOL)
        if v_end is None or v_end != v_start:
            raise AuthorityError(f"route edges '{prev.edge}' and '{seg.edge}' do not join: '{prev.edge}' must "
                                 f"end at a vertex where '{seg.edge}' starts")
    return MovementAuthority(tuple(segments), stamp, validity)


# ---------------------------------------------------------------------- regions on the graph
def _vertex_to_interval(tab, v: int, interval) -> float:
    f, lo, hi = interval
    t, h, length = tab.ends[f]
    return min(tab.D[v][t] + lo, tab.D[v][h] + length - hi)


def point_to_region(graph, edge: str, position: float, region) -> float:
    """Along-graph distance from (edge, position) to a region (list of (edge, lo, hi)); inf if empty."""
    tab = tables(graph)
    t, h, length = tab.ends[edge]
    best = math.inf
    for f, lo, hi in region:
        if f == edge:
            best = min(best, max(0.0, lo - position, position - hi))
        best = min(best, position + _vertex_to_interval(tab, t, (f, lo, hi)),
                   length - position + _vertex_to_interval(tab, h, (f, lo, hi)))
    return best


def region_distance(graph, a, b) -> float:
    """Along-graph distance between two regions (lists of (edge, lo, hi)); inf if one is empty."""
    best = math.inf
    for f, lo, hi in a:
        for g, lo2, hi2 in b:
            if f == g and lo <= hi2 + TOL and lo2 <= hi + TOL:
                return 0.0
        for p in (lo, hi):
            best = min(best, point_to_region(graph, f, p, b))
    return best


def forbidden_intervals(graph, region, radius: float, edges=None) -> dict:
    """Points closer than ``radius`` to ``region``: edge -> list of open intervals (lo, hi).

    An interval reaching an end of its edge includes that end (its bound lies beyond it).
    ``edges``: the edges to look at (default: those that can get an interval, found near the
    region; every edge of the graph gives the same result, `test_claim_index` checks it).
    """
    out: dict = {}
    if radius <= 0.0 or not region:
        return out
    tab = tables(graph)
    if edges is None:
        # Only the edges of the region and those with an end within ``radius`` of it can get a
        # span (the test below is strict, so a vertex a little farther is harmless): found from
        # the vertices near the intervals' edge ends instead of a loop over the whole graph, and
        # visited in the graph's edge order, so the result is the one that loop gives.
        near = {f for f, _, _ in region}
        for f, lo, hi in region:
            t, h, length = tab.ends[f]
            for v, room in ((t, radius - lo), (h, radius - (length - hi))):
                for u in tab.vertices_within(v, room + TOL)[1]:
                    near.update(name for name, _ in tab.incident[u])
    else:
        near = set(edges)
    ends = tab.ends
    for name in sorted(near, key=tab.edge_rank.__getitem__):
        t, h, length = ends[name]
        spans = []
        for f, lo, hi in region:
            dt = _vertex_to_interval(tab, t, (f, lo, hi))
            dh = _vertex_to_interval(tab, h, (f, lo, hi))
            if dt < radius:
                spans.append((-1.0, radius - dt))
            if dh < radius:
                spans.append((length - (radius - dh), length + 1.0))
            if f == name:
                spans.append((lo - radius, hi + radius))
        if spans:
            out[name] = spans
    return out


def _first_forbidden(spans, a: float, b: float) -> float | None:
    """First point, travelling from a to b, inside one of the open ``spans``; None if none.

    A span that ``a`` is leaving (``a`` on its far boundary, up to rounding) does not count:
    moving away from a claim is always allowed.
    """
    hit = None
    if b >= a:
        for lo, hi in spans:
            if hi > a + TOL and lo < b:
                x = max(lo, a)
                hit = x if hit is None else min(hit, x)
    else:
        for lo, hi in spans:
            if lo < a - TOL and hi > b:
                x = min(hi, a)
                hit = x if hit is None else max(hit, x)
    return hit


def clip_route(segments: Sequence[Segment], origin: float, forbidden: dict) -> tuple[Segment, ...]:
    """The part of a route around arc length ``origin`` free of ``forbidden`` points.

    Walks forward from ``origin`` to the first forbidden point (the new limit) and backward
    to the first one (the new rear end); the boundary point itself is allowed (the spans are
    open). Segments left empty at either end are dropped (one point segment remains at least).
    """
    arcs, s0 = [], 0.0
    for seg in segments:
        arcs.append((s0, s0 + seg.length))
        s0 += seg.length
    total = s0
    hi_s, lo_s = total, 0.0
    for (s_a, s_b), seg in zip(arcs, segments):
        spans = forbidden.get(seg.edge)
        if not spans or s_b < origin:
            continue
        u0 = max(origin, s_a) - s_a
        x = _first_forbidden(spans, seg.start + seg.direction * u0, seg.end)
        if x is not None:
            hi_s = min(hi_s, s_a + abs(x - seg.start))
            break
    for (s_a, s_b), seg in reversed(list(zip(arcs, segments))):
        spans = forbidden.get(seg.edge)
        if not spans or s_a > origin:
            continue
        u1 = min(origin, s_b) - s_a
        x = _first_forbidden(spans, seg.start + seg.direction * u1, seg.start)
        if x is not None:
            lo_s = max(lo_s, s_a + abs(x - seg.start))
            break
    lo_s, hi_s = min(lo_s, origin), max(hi_s, origin)
    pieces = []
    for (s_a, s_b), seg in zip(arcs, segments):
        a, b = max(lo_s, s_a), min(hi_s, s_b)
        if b >= a - TOL:
            pieces.append(Segment(seg.edge, seg.start + seg.direction * (a - s_a),
                                  seg.start + seg.direction * (max(a, b) - s_a)))
    kept = tuple(p for p in pieces if p.length > TOL)
    return kept or tuple(pieces[:1])


# ---------------------------------------------------------------------- granting
def _vertex_side(graph, edge: str, vertex: str) -> float:
    e = graph.edges[edge]
    return 0.0 if vertex == e.tail else e.length


def plan_route(graph, state, motion, horizon: float, rear: float) -> tuple[tuple, float]:
    """The route a motion asks for from a stamped state, before clipping.

    Parameters
    ----------
    state : StampedState
        Where the vehicle was.
    motion : Motion
        The (scaled) commanded motion; its edge is the state's edge or leaves the vertex
        the vehicle is at.
    horizon : float
        Route length ahead of the state's position.
    rear : float
        Route length behind it (on the state's edge), for a vehicle moving against the motion.

    Returns
    -------
    (segments, origin)
        The route and the arc length of the state's position on it.
    """
    edge, p = state.edge, state.position
    e0 = graph.edges[motion.edge]
    if motion.edge == edge:
        direction = (motion.speed > 0) - (motion.speed < 0)
        start = p
    else:
        vertex = graph.vertex_at(edge, p, TOL)
        if vertex not in (e0.tail, e0.head):
            raise ValueError(f"motion on '{motion.edge}' from {edge}:{p:.6g}: that edge does not leave "
                             "the vertex the vehicle is at")
        start = _vertex_side(graph, motion.edge, vertex)
        direction = 1 if start == 0.0 else -1
        rear = 0.0
    if direction == 0:
        return (Segment(motion.edge, start, start),), 0.0
    end_vertex = e0.head if direction > 0 else e0.tail
    to_vertex = (e0.length - start) if direction > 0 else start
    back = min(rear, e0.length - start if direction < 0 else start)
    first_start = start - direction * back
    nxt_ok = motion.next_edge is not None and end_vertex in (graph.edges[motion.next_edge].tail,
                                                              graph.edges[motion.next_edge].head)
    if horizon <= to_vertex or not nxt_ok:
        segs = [Segment(motion.edge, first_start, start + direction * min(horizon, to_vertex))]
    else:
        nxt = graph.edges[motion.next_edge]
        s2 = _vertex_side(graph, motion.next_edge, end_vertex)
        d2 = 1 if s2 == 0.0 else -1
        segs = [Segment(motion.edge, first_start, start + direction * to_vertex),
                Segment(motion.next_edge, s2, s2 + d2 * min(horizon - to_vertex, nxt.length))]
    return tuple(segs), back


def grant(graph, state, motion, claims: Mapping[str, list], min_separation: float, validity: float,
          deceleration: float, max_speed: float, horizon: float | None = None):
    """The movement authority (and the motion trimmed to it) for one AGV.

    Parameters
    ----------
    state : StampedState
        The state the command answers.
    motion : Motion
        The commanded motion (scaled).
    claims : mapping agv_id -> region
        Every other AGV's claim (`AuthorityLedger.claim`).
    min_separation, validity, deceleration, max_speed : float
        The supervisor's settings.
    horizon : float, optional
        Seconds of travel the route covers beyond the state (before the stopping distance):
        the time within which the next command is expected. Default (None): ``validity``.
        A vehicle whose next command comes later reaches the limit and stops there (safe, at
        a cost in period); a shorter route is a smaller claim, so the other AGVs may come
        closer (see docs/ros.md, "Movement authorities and the period").

    Returns
    -------
    (MovementAuthority, Motion)
        The route covers where the vehicle may be when the command arrives (up to
        ``horizon`` after the state) and, ahead, ``horizon`` of travel plus the stopping
        distance; it is cut where it would come closer than ``min_separation`` to a claim
        (or, when the vehicle is already closer, closer than it is). The authority expires
        ``validity`` after the state's stamp.
    """
    from agv_graph_control.control.motion import Motion

    if horizon is None:
        horizon = validity
    if not (math.isfinite(horizon) and horizon >= 0.0):
        raise ValueError(f"authority horizon {horizon!r}: give seconds >= 0")
    reach = min(float(horizon), float(validity))
    u = min(abs(motion.speed), max_speed)
    v = min(abs(state.velocity), max_speed)
    w = max(u, v)
    if motion.speed == 0.0:
        # Standing still: a route along the current velocity, to brake on.
        sign = (state.velocity > 0) - (state.velocity < 0)
        motion = Motion(state.edge, 0.0)
        ahead = v * reach + stopping_distance(v, deceleration)
        probe = Motion(state.edge, float(sign))
        segs, origin = plan_route(graph, state, probe, ahead, 0.0) if sign else \
            ((Segment(state.edge, state.position, state.position),), 0.0)
    else:
        against = state.velocity * motion.speed < 0.0 and motion.edge == state.edge
        rear = v * reach + stopping_distance(v, deceleration) if against else 0.0
        ahead = w * reach + stopping_distance(w, deceleration)
        segs, origin = plan_route(graph, state, motion, ahead, rear)
    forbidden: dict = {}
    for region in claims.values():
        here = point_to_region(graph, state.edge, state.position, region)
        radius = max(0.0, min(min_separation, here))
        if radius <= TOL:
            # In (or on) the other's claim: no closer than it is means not into the claim.
            # A radius of 0 would forbid nothing and grant a route through the other AGV.
            for f, lo, hi in region:
                forbidden.setdefault(f, []).append((lo, hi))
            continue
        for k, spans in forbidden_intervals(graph, region, radius).items():
            forbidden.setdefault(k, []).extend(spans)
    segs = clip_route(segs, origin, forbidden)
    if motion.next_edge is not None and len(segs) < 2:
        motion = Motion(motion.edge, motion.speed)
    return MovementAuthority(segs, state.stamp, float(validity)), motion


def route_speeds(authority: MovementAuthority, motion) -> list[float]:
    """Signed speed per route edge for the command's velocity list.

    The first route edge gets the motion's speed, a second one its next speed (the next edge
    may be the same edge, a turn at a vertex); a point of a route gets 0, and so does a speed
    that would point against its route edge.
    """
    out = []
    for k, seg in enumerate(authority.segments):
        if k == 0 and seg.edge == motion.edge:
            v = float(motion.speed)
        elif k >= 1 and seg.edge == motion.next_edge:
            v = float(motion.next_speed)
        else:
            v = abs(float(motion.speed)) * seg.direction
        out.append(v if v * seg.direction > 0.0 else 0.0)
    return out


class AuthorityLedger:
    """The supervisor's record of the authorities granted to one AGV and of what it may reach.

    A vehicle reports in each state the stamp of the authority it holds (``held``, 0 for
    none) and only ever accepts an authority newer than the one it holds, unexpired, on
    whose route it stands. So from a state on, it stays in the union of: its position, the
    part of the held authority it can still reach, and the authorities granted after the
    held one that have not expired at the state's stamp.
    """

    def __init__(self):
        self.granted: dict = {}
        #: Counts the changes of ``granted``: a claim computed at one version holds until the next.
        self.version = 0

    def record(self, authority: MovementAuthority) -> None:
        self.granted[authority.stamp] = authority
        self.version += 1

    def known(self, held: float) -> bool:
        """True unless the vehicle holds an authority this supervisor did not grant."""
        return held <= 0.0 or held in self.granted

    def update(self, state, held: float) -> None:
        """Forget what the vehicle can no longer accept or reach after ``state``."""
        for stamp in [s for s, a in self.granted.items()
                      if s < held or (s > held and a.expiry <= state.stamp)]:
            del self.granted[stamp]
            self.version += 1

    def claim(self, graph, state, held: float) -> list | None:
        """Region the AGV may reach from ``state`` on; None when it holds an unknown authority."""
        if not self.known(held):
            return None
        region = [(state.edge, state.position, state.position)]
        for stamp, a in self.granted.items():
            if stamp > held and a.expiry > state.stamp:
                region += a.intervals()
            elif stamp == held and (a.expiry > state.stamp or state.velocity != 0.0):
                s = a.locate(graph, state.edge, state.position)
                if s is None:
                    region += a.intervals()
                else:
                    k, _, _ = a.point_at(s)
                    seg = a.segments[k]
                    forward = state.velocity * seg.direction >= 0.0 if seg.edge == state.edge else True
                    region += a.intervals(s if forward else 0.0)
        return region


def separating_speed(graph, edge: str, position: float, others, rank: int, speed: float) -> float:
    """Signed speed along ``edge`` that increases the distance to the nearest of ``others``.

    ``others`` lists (edge, position) of the other AGVs. Ties (two AGVs at one point) are
    broken by ``rank`` (the AGV's index): even ranks go towards the tail, odd ones towards
    the head. 0 when neither direction increases the distance (a dead end).
    """
    if not others:
        return 0.0
    length = graph.edges[edge].length
    eps = min(1e-3, 0.25 * length)

    def dist(p):
        return min(tables(graph).distance(edge, p, *o) for o in others)

    here = dist(position)
    gains = {}
    for sign in (-1, 1):
        p = position + sign * eps
        if -TOL <= p <= length + TOL:
            gains[sign] = dist(min(max(p, 0.0), length)) - here
    best = [s for s, g in gains.items() if g > 1e-12 and g >= max(gains.values()) - 1e-12]
    if not best:
        return 0.0
    if len(best) == 2:
        return speed * (-1.0 if rank % 2 == 0 else 1.0)
    return speed * best[0]
