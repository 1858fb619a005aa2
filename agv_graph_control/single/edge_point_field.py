"""Edge point fields (paper section 2): a point attractor on one edge, defined near that edge.

The edge point field ``X_g`` with goal ``g = (e, s_g)``, ``0 < s_g < length(e)``, lives on the
neighbourhood ``N(e)``: the edge ``e`` and, for every other edge ``f`` with an end ``u`` at a
vertex of ``e``, the part of ``f`` next to ``u`` (all of ``f`` but its far end; if both ends of
``f`` are vertices of ``e``, ``f`` minus one split point, each side going to its own end).
On ``e`` the AGV moves straight to the goal; on ``f`` it moves to ``u`` and then along ``e``.
The Lyapunov function is ``Phi = scale * d``, ``d`` the length of that route, continuous on
``N(e)`` and strictly decreasing along orbits away from the goal. The speed is
``speed * min(1, d / ramp)``: a function of ``d`` alone, so at each vertex of ``e`` all incident
edges arrive with one speed and the only outgoing edge is ``e`` (the semiflow conditions).
Arrival times and positions follow in closed form (`time_to`, `distance_after`).
"""

from __future__ import annotations

import math
from typing import Mapping, TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from agv_graph_control.graph.guide_path import GuidePathGraph
    from numpy.typing import ArrayLike


class EdgePointField:
    """Edge point field on a guide-path graph.

    Parameters
    ----------
    graph : GuidePathGraph
    edge : str
        The goal edge.
    goal : float, optional
        Goal distance from the edge's tail, strictly inside; default the midpoint.
    speed : float
        Cruise speed (> 0).
    ramp : float, optional
        Goal distance below which the speed falls linearly to 0; default half the distance from
        the goal to the nearer end.
    scale : float
        Lyapunov scale: ``Phi = scale * d``.
    splits : mapping str -> float, optional
        Split point (distance from tail) on edges whose two ends are both vertices of the goal
        edge; default their midpoint.
    """

    def __init__(self, graph: GuidePathGraph, edge: str, goal: float | None = None, speed: float = 1.0,
                 ramp: float | None = None, scale: float = 1.0,
                 splits: Mapping[str, float] | None = None):
        e = graph.edge(edge)
        self.graph = graph
        self.edge = edge
        self.edge_index = graph.edge_index(edge)
        self.length = e.length
        self.goal = 0.5 * e.length if goal is None else float(goal)
        if not 0.0 < self.goal < e.length:
            raise ValueError(f"goal {self.goal} must lie strictly inside edge '{edge}' "
                             f"(0 < goal < {e.length:g})")
        if not speed > 0:
            raise ValueError(f"speed must be positive, got {speed}")
        self.speed = float(speed)
        self.ramp = 0.5 * min(self.goal, e.length - self.goal) if ramp is None else float(ramp)
        if not self.ramp > 0:
            raise ValueError(f"ramp must be positive, got {ramp}")
        self.scale = float(scale)
        # cost of the route from each vertex of the goal edge
        self.vertex_cost = {e.tail: self.goal, e.head: e.length - self.goal}
        n = len(graph.edge_names)
        self._via_tail = np.full(n, np.inf)  # route cost beyond the tail vertex
        self._via_head = np.full(n, np.inf)
        self._split = np.full(n, np.nan)  # split point on edges with both ends on e
        splits = dict(splits or {})
        for k, name in enumerate(graph.edge_names):
            if k == self.edge_index:
                continue
            f = graph.edges[name]
            if f.tail in self.vertex_cost:
                self._via_tail[k] = self.vertex_cost[f.tail]
            if f.head in self.vertex_cost:
                self._via_head[k] = self.vertex_cost[f.head]
            if f.tail in self.vertex_cost and f.head in self.vertex_cost:
                m = float(splits.pop(name, 0.5 * f.length))
                if not 0.0 < m < f.length:
                    raise ValueError(f"split point {m} must lie strictly inside edge '{name}'")
                self._split[k] = m
        if splits:
            raise ValueError(f"split points given for edges {sorted(splits)} that do not join "
                             f"both ends of '{edge}'")

    # ------------------------------------------------------------------ geometry
    def _route_scalar(self, k: int, d: float):
        if k == self.edge_index:
            return k, d, abs(d - self.goal), math.copysign(1.0, self.goal - d) if d != self.goal else 0.0
        L = float(self.graph.lengths[k])
        vt, vh, m = float(self._via_tail[k]), float(self._via_head[k]), float(self._split[k])
        if not math.isnan(m):
            if d == m:
                return k, d, math.nan, math.nan
            return (k, d, d + vt, -1.0) if d < m else (k, d, (L - d) + vh, 1.0)
        if math.isfinite(vt):
            return (k, d, d + vt, -1.0) if d < L else (k, d, math.nan, math.nan)
        if math.isfinite(vh):
            return (k, d, (L - d) + vh, 1.0) if d > 0.0 else (k, d, math.nan, math.nan)
        return k, d, math.nan, math.nan

    def _route(self, edge, dist):
        """(ei, d, goal distance, direction); goal distance NaN outside the domain."""
        if isinstance(edge, str) and isinstance(dist, (float, int)):
            return self._route_scalar(self.graph.edge_index(edge), float(dist))
        ei = np.asarray(self.graph.edge_index(edge))
        d = np.asarray(dist, dtype=float)
        ei, d = np.broadcast_arrays(ei, d)
        L = self.graph.lengths[ei]
        vt, vh, m = self._via_tail[ei], self._via_head[ei], self._split[ei]
        both = ~np.isnan(m)
        use_tail = np.where(both, d < m, np.isfinite(vt))
        with np.errstate(invalid="ignore"):
            cost = np.where(use_tail, d + vt, (L - d) + vh)
        # the far end of an edge that meets e at one end is not in N(e), nor is a split point
        inside = np.where(both, d != m,
                          np.where(use_tail, d < L, d > 0.0) & (np.isfinite(vt) | np.isfinite(vh)))
        on_goal = ei == self.edge_index
        gd = np.where(on_goal, np.abs(d - self.goal), np.where(inside, cost, np.nan))
        direction = np.where(on_goal, np.sign(self.goal - d), np.where(use_tail, -1.0, 1.0))
        direction = np.where(np.isnan(gd), np.nan, direction)
        return ei, d, gd, direction

    def goal_distance(self, edge: str | ArrayLike, dist: ArrayLike) -> np.ndarray | float:
        """Length ``d`` of the field's route from ``(edge, dist)`` to the goal (NaN outside N)."""
        return self._route(edge, dist)[2]

    def in_domain(self, edge: str | ArrayLike, dist: ArrayLike) -> np.ndarray | bool:
        """True on the neighbourhood ``N(e)`` where the field is defined."""
        return ~np.isnan(self.goal_distance(edge, dist))

    def lyapunov(self, edge: str | ArrayLike, dist: ArrayLike) -> np.ndarray | float:
        """``Phi = scale * d`` (NaN outside the domain)."""
        return self.scale * self.goal_distance(edge, dist)

    def speed_at(self, d: ArrayLike) -> np.ndarray | float:
        """Speed as a function of the goal distance ``d``."""
        if isinstance(d, float):
            return self.speed * min(1.0, d / self.ramp)
        return self.speed * np.minimum(1.0, np.asarray(d, dtype=float) / self.ramp)

    def velocity(self, edge: str | ArrayLike, dist: ArrayLike) -> np.ndarray | float:
        """Signed ``d(dist)/dt`` along the edge (+ = toward its head); NaN outside the domain."""
        _, _, gd, direction = self._route(edge, dist)
        return direction * self.speed_at(gd)

    def exit_edge(self, vertex: str) -> str | None:
        """The edge an AGV at ``vertex`` leaves on: the goal edge at its ends, else None."""
        return self.edge if vertex in self.vertex_cost else None

    def vertex_velocities(self, vertex: str) -> dict[str, float]:
        """Velocity at ``vertex`` on each incident edge, positive = away from the vertex."""
        out = {}
        for name in self.graph.edges_at(vertex):
            f = self.graph.edges[name]
            at = 0.0 if f.tail == vertex else f.length
            v = float(self.velocity(name, at))
            out[name] = v if f.tail == vertex else -v
        return out

    # ------------------------------------------------------------------ closed forms
    def time_to(self, d0: ArrayLike, d1: ArrayLike) -> np.ndarray | float:
        """Time for the goal distance to fall from ``d0`` to ``d1 <= d0`` (inf if ``d1 = 0 < d0``)."""
        d0 = np.asarray(d0, dtype=float)
        d1 = np.asarray(d1, dtype=float)
        r, v = self.ramp, self.speed
        with np.errstate(divide="ignore", invalid="ignore"):
            lin = (np.maximum(d0, r) - np.maximum(d1, r)) / v
            lo_hi = np.minimum(d0, r)
            lo_lo = np.minimum(d1, r)
            expo = np.where(lo_lo >= lo_hi, 0.0, (r / v) * np.log(lo_hi / lo_lo))
        out = lin + expo
        return float(out) if out.ndim == 0 else out

    def distance_after(self, d0: ArrayLike, t: ArrayLike) -> np.ndarray | float:
        """Goal distance a time ``t >= 0`` after it was ``d0``."""
        d0 = np.asarray(d0, dtype=float)
        t = np.asarray(t, dtype=float)
        r, v = self.ramp, self.speed
        t_lin = np.maximum(d0 - r, 0.0) / v
        d_lin = d0 - v * t
        d_exp = np.minimum(d0, r) * np.exp(-v * np.maximum(t - t_lin, 0.0) / r)
        out = np.where(t <= t_lin, d_lin, d_exp)
        return float(out) if out.ndim == 0 else out

    def position_at_goal_distance(self, edge: str, dist: float, d: float) -> tuple[str, float]:
        """The point of the route from ``(edge, dist)`` whose goal distance is ``d``."""
        ei, s, gd, direction = (float(x) if np.ndim(x) == 0 else x for x in self._route(edge, dist))
        if math.isnan(gd):
            raise ValueError(f"position ({edge}, {dist}) is outside the field's domain")
        if int(ei) == self.edge_index:
            return self.edge, self.goal - direction * d if direction != 0 else self.goal
        f = self.graph.edges[edge]
        via = f.tail if direction < 0 else f.head
        vc = self.vertex_cost[via]
        if d >= vc:  # still on the approach edge
            return edge, (d - vc) if direction < 0 else f.length - (d - vc)
        e = self.graph.edges[self.edge]
        return self.edge, (self.goal - d) if via == e.tail else (self.goal + d)

    def __repr__(self) -> str:
        return f"EdgePointField(goal=({self.edge!r}, {self.goal:g}), scale={self.scale:g})"


def sublevel_intervals(field: EdgePointField, level: float) -> dict[str, list]:
    """The set ``{Phi <= level}`` as closed intervals ``(lo, hi)`` per edge it meets.

    On an approach edge meeting the goal edge at its tail an interval starts at 0, at its head
    it ends at the length; on the goal edge it is centred at the goal.
    """
    r = level / field.scale
    g = field.graph
    out: dict[str, list] = {}
    lo, hi = max(field.goal - r, 0.0), min(field.goal + r, field.length)
    out[field.edge] = [(lo, hi)]
    for k, name in enumerate(g.edge_names):
        if k == field.edge_index:
            continue
        L = g.lengths[k]
        vt, vh, m = field._via_tail[k], field._via_head[k], field._split[k]
        pieces = []
        tail_end = m if not np.isnan(m) else L
        head_start = m if not np.isnan(m) else 0.0
        if np.isfinite(vt) and r >= vt:
            pieces.append((0.0, min(r - vt, tail_end)))
        if np.isfinite(vh) and r >= vh:
            pieces.append((max(L - (r - vh), head_start), L))
        if pieces:
            out[name] = pieces
    return out


def prepares(first: EdgePointField, second: EdgePointField, alpha: float) -> bool:
    """``first`` prepares ``second`` at level ``alpha``: ``{Phi_first <= alpha}`` (which holds
    the goal of ``first``) lies inside the domain of ``second``."""
    if not second.in_domain(first.edge, first.goal):
        return False
    for name, pieces in sublevel_intervals(first, alpha).items():
        k = second.graph.edge_index(name)
        m = second._split[k]
        for lo, hi in pieces:
            # the domain on one edge is an interval, or an edge minus its split point
            if not np.all(second.in_domain(name, np.array([lo, hi]))):
                return False
            if not np.isnan(m) and lo <= m <= hi:
                return False
    return True
