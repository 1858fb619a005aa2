"""Movement authorities as VDA 5050 orders, VDA 5050 states as stamped states (pure Python).

Points of the guide-path graph become order nodes: a vertex is the node named after it; a
point inside an edge (an authority's limit, an AGV's start) is the node ``<edge>@<distance>``
(distance from the edge's tail, written so that it reads back as the same number). Every node carries its ``nodePosition`` (the
graph's planar coordinates, map ``mapId``). A piece of an edge between two nodes becomes an
order edge whose ``edgeId`` is the graph edge, ``length`` its length and ``maxSpeed`` the
speed the supervisor commands on it. Lengths and speeds are in the graph's length unit
(edge lengths, per second), which a real installation takes as metres.

`OrderPlanner` keeps, per AGV, the order being released: the released (base) part ends at
the authority's limit (at most ``lead`` ahead of the AGV, so that a later, shorter authority
rarely finds more released than it allows) and the horizon (``released: false``) is the rest
of the last route edge. An order update (same ``orderId``, ``orderUpdateId`` + 1) starts at
the last base node (the stitching node) and extends the base.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from agv_graph_control.control.movement_authority import TOL, Segment
from agv_graph_control.control.stamped_state import StampedState

#: Shortest base extension worth an order update (edge lengths); a base is never left shorter
#: than this of the authority's limit (it is released to the limit instead).
MIN_EXTENSION = 1e-3
#: A point this close (edge lengths) to a vertex is that vertex: the order names it so, and a
#: state there reports the vertex exactly (not a rounding error short of a dead end).
VERTEX_SNAP = 1e-6


@dataclass(frozen=True)
class Point:
    """A point of the graph: ``dist`` from the tail of ``edge``."""

    edge: str
    dist: float


def node_id(graph, p: Point) -> str:
    """The order node id of a point: its vertex name, or ``<edge>@<dist>``."""
    v = graph.vertex_at(p.edge, p.dist, VERTEX_SNAP)
    return v if v is not None else f"{p.edge}@{float(p.dist)!r}"


def ambiguous_vertex_names(graph) -> list[str]:
    """Vertices whose names read as a point inside an edge, ``<edge>@<distance>`` of an edge of the
    graph: an order node of that name would mean two places (a point the bridge releases to, and
    the vertex), so a VDA 5050 AGV could drive past its base. Empty for a usable graph."""
    out = []
    for v in graph.vertices:
        e, at, d = str(v).rpartition("@")
        if at and e in graph.edges:
            try:
                float(d)
            except ValueError:
                continue
            out.append(str(v))
    return out


def check_vertex_names(graph) -> None:
    """ValueError naming the vertices of `ambiguous_vertex_names`, and what would be right."""
    bad = ambiguous_vertex_names(graph)
    if bad:
        raise ValueError(f"vertex {', '.join(map(repr, bad))} of graph {graph.name!r} reads as a point inside an "
                         "edge (<edge>@<distance>, how VDA 5050 order nodes name points inside edges): rename it")


def resolve_node(graph, nid: str, edge: str | None = None) -> Point | None:
    """The point of a node id on ``edge`` (a vertex must be one of its ends); None if not there.

    A vertex name comes first: a station may be called ``dock@2`` (a name the graph takes), and
    is then that vertex, not a point 2 along an edge ``dock``.
    """
    if edge is not None and edge in graph.edges and nid in (graph.edges[edge].tail, graph.edges[edge].head):
        ed = graph.edges[edge]
        return Point(edge, 0.0 if nid == ed.tail else ed.length)
    if "@" in nid:
        e, _, d = nid.rpartition("@")
        try:
            dist = float(d)
        except ValueError:
            return None
        if e not in graph.edges or (edge is not None and e != edge) or not math.isfinite(dist):
            return None
        if not -1e-6 <= dist <= graph.edges[e].length + 1e-6:
            return None
        return Point(e, min(max(dist, 0.0), graph.edges[e].length))
    if edge is None or edge not in graph.edges:
        return None
    ed = graph.edges[edge]
    if nid == ed.tail:
        return Point(edge, 0.0)
    if nid == ed.head:
        return Point(edge, ed.length)
    return None


def xy(graph, p: Point) -> tuple[float, float]:
    v = graph.position_xy(p.edge, p.dist)
    return float(v[0]), float(v[1])


def heading(graph, edge: str, dist: float, direction: int) -> float:
    """Angle (rad, in [-pi, pi]) of travel along ``edge`` at ``dist`` in ``direction`` (+1/-1)."""
    length = graph.edges[edge].length
    eps = 1e-4 * length
    a, b = max(0.0, dist - eps), min(length, dist + eps)
    (x0, y0), (x1, y1) = graph.position_xy(edge, a), graph.position_xy(edge, b)
    th = math.atan2(float(y1 - y0), float(x1 - x0))
    if direction < 0:
        th = th - math.pi if th > 0 else th + math.pi
    return max(-math.pi, min(math.pi, th))


def project_xy(graph, x: float, y: float) -> tuple[Point, float]:
    """The point of the graph nearest to (x, y) and its distance (along the edges' polylines)."""
    best, best_d = None, math.inf
    for name, e in graph.edges.items():
        pts = e.points if e.points else (tuple(graph.position_xy(name, 0.0)), tuple(graph.position_xy(name, e.length)))
        seglens = [math.dist(pts[k], pts[k + 1]) for k in range(len(pts) - 1)]
        total = sum(seglens) or 1.0
        acc = 0.0
        for k, sl in enumerate(seglens):
            (ax, ay), (bx, by) = pts[k], pts[k + 1]
            u = 0.0 if sl == 0 else max(0.0, min(1.0, ((x - ax) * (bx - ax) + (y - ay) * (by - ay)) / (sl * sl)))
            px, py = ax + u * (bx - ax), ay + u * (by - ay)
            d = math.hypot(x - px, y - py)
            if d < best_d:
                best_d, best = d, Point(name, min(e.length, (acc + u * sl) / total * e.length))
            acc += sl
    return best, best_d


# ---------------------------------------------------------------------- routes
def route_breaks(segments, s_from: float, s_to: float) -> list[tuple[float, int]]:
    """Arc lengths of the nodes from ``s_from`` to ``s_to`` on a route, each with a segment index.

    The nodes are ``s_from``, every joint of two segments in between, and ``s_to``. The first
    comes with the segment the first piece lies on, every other with the segment of the piece
    that ends there.
    """
    arcs, s0 = [], 0.0
    for seg in segments:
        arcs.append((s0, s0 + seg.length))
        s0 += seg.length
    last = len(segments) - 1
    k_from = next((k for k, (a, b) in enumerate(arcs) if a - TOL <= s_from < b - TOL), last)
    out = [(s_from, k_from)]
    for k, (a, b) in enumerate(arcs[:-1]):
        if s_from + TOL < b < s_to - TOL:
            out.append((b, k))
    k_to = next((k for k, (a, b) in enumerate(arcs) if a + TOL < s_to <= b + TOL), k_from)
    out.append((s_to, k_to))
    return out


def point_on(segments, s: float, k: int) -> Point:
    """The point at arc length ``s`` of the route, on segment ``k``."""
    s0 = sum(seg.length for seg in segments[:k])
    seg = segments[k]
    u = min(max(s - s0, 0.0), seg.length)
    return Point(seg.edge, seg.start + seg.direction * u)


def locate_directed(graph, segments, p: Point, direction: int) -> float | None:
    """Arc length of point ``p`` on the route when travelled in ``direction`` along ``p.edge``.

    Unlike `MovementAuthority.locate`, a route that comes back along the same edge (a turn at a
    vertex) is told apart by the direction: the node where an AGV's base ends is found on the
    part of the route that runs the same way. A point at a vertex matches any segment end there.
    """
    s0 = 0.0
    here = graph.vertex_at(p.edge, p.dist, 1e-6)
    for seg in segments:
        lo, hi = min(seg.start, seg.end), max(seg.start, seg.end)
        if seg.edge == p.edge and lo - 1e-6 <= p.dist <= hi + 1e-6 and (seg.direction in (0, direction)
                                                                         or direction == 0):
            return s0 + min(abs(p.dist - seg.start), seg.length)
        if here is not None:
            for u in (seg.start, seg.end):
                if graph.vertex_at(seg.edge, u, 1e-6) == here:
                    return s0 + abs(u - seg.start)
        s0 += seg.length
    return None


# ---------------------------------------------------------------------- orders
@dataclass
class OrderGeometry:
    """What the nodes and edges of one order are on the graph (by sequenceId)."""

    order_id: str
    nodes: dict = field(default_factory=dict)   # sequenceId -> Point
    edges: dict = field(default_factory=dict)   # sequenceId -> Segment


class OrderPlanner:
    """The orders one AGV is sent: new orders and updates from movement authorities.

    Parameters
    ----------
    graph : GuidePathGraph
    map_id : str
        The ``mapId`` of every node position.
    prefix : str
        Start of every orderId (``<prefix>-<n>``).
    """

    def __init__(self, graph, map_id: str, prefix: str):
        self.graph, self.map_id, self.prefix = graph, map_id, prefix
        self.count = 0
        self.order_id: str | None = None
        self.update_id = 0
        self.seq = 0                       # last sequenceId used
        self.base_end: Point | None = None
        self.base_end_id: tuple[str, int] | None = None
        self.base_direction = 0            # direction of travel along the base end's edge
        self.geometry: dict = {}           # orderId -> OrderGeometry (the current and the last one)

    @property
    def active(self) -> bool:
        return self.order_id is not None

    def clear(self) -> None:
        """The order is over (cancelled or lost): the next authority starts a new order.

        Its geometry is kept (until the order after the next one starts): the AGV's states
        name the old order until it has taken the new one.
        """
        self.order_id, self.base_end, self.base_end_id, self.base_direction = None, None, None, 0

    def _node(self, p: Point, seq: int, released: bool, geo: OrderGeometry) -> dict:
        x, y = xy(self.graph, p)
        geo.nodes[seq] = p
        return {"nodeId": node_id(self.graph, p), "sequenceId": seq, "released": released,
                "nodePosition": {"x": x, "y": y, "mapId": self.map_id, "allowedDeviationXY": 0.01},
                "actions": []}

    def _edge(self, a: Point, b: Point, seq: int, released: bool, speed: float, geo: OrderGeometry) -> dict:
        seg = Segment(a.edge, a.dist, b.dist)
        geo.edges[seq] = seg
        return {"edgeId": a.edge, "sequenceId": seq, "released": released,
                "startNodeId": node_id(self.graph, a), "endNodeId": node_id(self.graph, b),
                "maxSpeed": abs(float(speed)), "length": seg.length, "actions": []}

    def _pieces(self, segments, speeds, s_from, s_to, geo, start_seq, released, first_node=True, start=None):
        """Nodes and edges from arc s_from to s_to (the node at s_from included if ``first_node``).

        ``start``, optional, is the point at ``s_from`` exactly (the stitching node).
        """
        nodes, edges = [], []
        seq = start_seq
        breaks = route_breaks(segments, s_from, s_to)
        prev = start if start is not None else point_on(segments, breaks[0][0], breaks[0][1])
        k_prev = breaks[0][1]
        if first_node:
            nodes.append(self._node(prev, seq, True, geo))
        for s, k in breaks[1:]:
            p = point_on(segments, s, k)
            start = prev if k == k_prev else Point(segments[k].edge, segments[k].start)
            edges.append(self._edge(start, p, seq + 1, released, speeds[k], geo))
            nodes.append(self._node(p, seq + 2, released, geo))
            seq += 2
            prev, k_prev = p, k
        return nodes, edges, seq

    def plan(self, segments, speeds, s_agv: float, s_to: float, header):
        """The order (or update) that releases the route up to arc ``s_to``; None if nothing new.

        ``segments``/``speeds`` are the authority's route and speed per route edge; ``s_agv``
        the AGV's arc length on it. With an order active the update starts at the base end
        (which the caller found on the route at or before ``s_to``). ``header()`` gives the
        message header (called only when there is something to send).
        """
        total = sum(g.length for g in segments)
        # An extension shorter than MIN_EXTENSION is not worth an update, but a base must not
        # stop short of the limit by less than that either: the sliver would never be released
        # (no update extends it) and the AGV would stand a hair short of the limit for good,
        # the mode waiting for it to arrive (a dead end). Such a base is released to the limit.
        if total - s_to < MIN_EXTENSION:
            s_to = total
        least = VERTEX_SNAP if s_to >= total else MIN_EXTENSION
        if self.active:
            s_from = locate_directed(self.graph, segments, self.base_end, self.base_direction)
            if s_from is None or s_to <= s_from + least:
                return None
            geo = self.geometry[self.order_id]
            self.update_id += 1
            nid, seq0 = self.base_end_id
            x, y = xy(self.graph, self.base_end)
            stitch = {"nodeId": nid, "sequenceId": seq0, "released": True,
                      "nodePosition": {"x": x, "y": y, "mapId": self.map_id, "allowedDeviationXY": 0.01},
                      "actions": []}
            nodes, edges, seq = self._pieces(segments, speeds, s_from, s_to, geo, seq0, True, first_node=False,
                                             start=self.base_end)
            nodes.insert(0, stitch)
        else:
            if s_to <= s_agv + least:
                return None
            self.count += 1
            last = f"{self.prefix}-{self.count - 1}"
            self.order_id = f"{self.prefix}-{self.count}"
            self.update_id = 0
            geo = OrderGeometry(self.order_id)
            # Keep the geometry of the last order too: states name it until the AGV has taken
            # this one (without it the bridge would fall back to the AGV's projected position).
            self.geometry = {k: v for k, v in self.geometry.items() if k == last} | {self.order_id: geo}
            nodes, edges, seq = self._pieces(segments, speeds, s_agv, s_to, geo, 0, True)
        self.seq = seq
        last_k = route_breaks(segments, s_to, s_to)[-1][1]
        self.base_end = point_on(segments, s_to, last_k)
        self.base_end_id = (nodes[-1]["nodeId"], nodes[-1]["sequenceId"])
        self.base_direction = segments[last_k].direction
        # The horizon: the rest of the route, and of its last edge up to the vertex it heads for.
        seg = segments[-1]
        seq_h, tail = seq, self.base_end
        if total - s_to > MIN_EXTENSION:
            h_nodes, h_edges, seq_h = self._pieces(segments, speeds, s_to, total, geo, seq, False,
                                                   first_node=False, start=self.base_end)
            nodes += h_nodes
            edges += h_edges
            tail = Point(seg.edge, seg.end)
        if seg.direction != 0:
            end = self.graph.edges[seg.edge].length if seg.direction > 0 else 0.0
            if abs(end - tail.dist) > MIN_EXTENSION and tail.edge == seg.edge:
                b = Point(seg.edge, end)
                edges.append(self._edge(tail, b, seq_h + 1, False, speeds[-1], geo))
                nodes.append(self._node(b, seq_h + 2, False, geo))
        # The horizon is replaced by every update: forget its geometry beyond the base.
        return {**header(), "orderId": self.order_id, "orderUpdateId": self.update_id,
                "nodes": nodes, "edges": edges}


def stamped_from_state(agv_id: str, msg: dict, graph, geometry: dict, by_position: bool = False) -> StampedState:
    """The stamped state of a (decoded) VDA 5050 ``state`` message.

    The position is the last node of the order (``lastNodeSequenceId``) moved on by
    ``distanceSinceLastNode`` along the order edge that follows it; without a known order,
    ``agvPosition`` projected onto the graph. A position within `VERTEX_SNAP` of a vertex is
    that vertex. The signed velocity is ``|velocity.vx|`` in the direction of that order edge
    (0 when not ``driving``). The stamp is the header's timestamp.

    With ``by_position`` (an AGV not under the master control, driven by hand: its order's nodes
    say nothing of where it is) the order is ignored and ``agvPosition`` is the place.

    Raises
    ------
    ValueError
        A state that does not place the AGV on the graph (no known order and no initialized
        ``agvPosition``, or a position more than 0.05 off the graph).
    """
    state = _state_from_message(agv_id, msg, graph, {} if by_position else geometry)
    length = graph.edges[state.edge].length
    if state.position <= VERTEX_SNAP or state.position >= length - VERTEX_SNAP:
        # At a vertex (within rounding): report the vertex itself. A dead end reported a
        # rounding error short of it would be, to the supervisor, a dock not yet reached.
        end = 0.0 if state.position <= VERTEX_SNAP else length
        state = StampedState(agv_id, state.edge, end, state.velocity, state.stamp)
    return state


def _state_from_message(agv_id: str, msg: dict, graph, geometry: dict) -> StampedState:
    stamp = float(msg["_t"])
    geo = geometry.get(msg.get("orderId"))
    speed = abs(float((msg.get("velocity") or {}).get("vx", 0.0))) if msg.get("driving") else 0.0
    seq = msg.get("lastNodeSequenceId")
    if geo is not None and seq in geo.nodes:
        node = geo.nodes[seq]
        nxt = geo.edges.get(seq + 1)
        travelled = max(0.0, float(msg.get("distanceSinceLastNode", 0.0) or 0.0))
        if nxt is not None and (travelled > 0.0 or speed > 0.0):
            d = nxt.start + nxt.direction * min(travelled, nxt.length)
            return StampedState(agv_id, nxt.edge, d, speed * nxt.direction, stamp)
        prev = geo.edges.get(seq - 1)
        if prev is not None:
            return StampedState(agv_id, prev.edge, prev.end, speed * prev.direction, stamp)
        return StampedState(agv_id, node.edge, node.dist, 0.0, stamp)
    pos = msg.get("agvPosition")
    if not pos or not pos.get("positionInitialized"):
        raise ValueError("the state names no order of this bridge and no initialized agvPosition: "
                         "the AGV's place on the graph is unknown")
    p, off = project_xy(graph, float(pos["x"]), float(pos["y"]))
    if off > 0.05:
        raise ValueError(f"agvPosition ({pos['x']:.3f}, {pos['y']:.3f}) is {off:.3f} off the guide-path "
                         "graph (at most 0.05): wrong map or the AGV is lost")
    return StampedState(agv_id, p.edge, p.dist, 0.0, stamp)
