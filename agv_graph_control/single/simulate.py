"""Event-exact simulation of one AGV under the hybrid controller.

Between events the active edge point field moves the AGV along a fixed route with a speed
that depends on the goal distance only, so the time to any goal distance is a closed form
(`EdgePointField.time_to`). The two kinds of event are located exactly: arrival at a vertex
(the goal distance reaches the route cost of that vertex) and the hybrid switch (the
Lyapunov function reaches ``alpha``, i.e. the goal distance reaches the capture radius).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence, TYPE_CHECKING

import numpy as np

from .hybrid_controller import HybridController
from .language import realizes

if TYPE_CHECKING:
    from agv_graph_control.graph.guide_path import GuidePathGraph

#: Goal distance (metres) at which a run with no duration ends at a goal that G does not leave.
SETTLED = 1e-9


@dataclass
class SingleRun:
    """Result of `simulate_single`.

    Attributes
    ----------
    edges : list of str
        Observed excursion: the start edge, then one letter per vertex passage.
    expected : list of str
        G-iterates from the start edge, as many as ``edges``.
    match : bool
        ``edges == expected``.
    realizes : bool
        ``edges`` ends in at least one full repetition of the block (up to rotation).
    visits : list of dict
        Hybrid switches (goal visits): ``t``, ``edge``, ``dist``, ``state``, ``next``.
    vertices : list of dict
        Vertex passages: ``t``, ``vertex``, ``from``, ``to``, ``speed_in``, ``speed_out``.
    t_end : float
    final : tuple (str, float)
    converged : bool
        With no duration given: the run ended within `SETTLED` of a goal that G does not
        leave (a block of one edge; the approach is exponential and never ends on its own).
    lyapunov_increases : int
        Sampled increases of the active field's Lyapunov function between events (0 expected).
    samples : dict of arrays, optional
        ``t``, ``edge``, ``dist``, ``x``, ``y``, ``phi`` when ``sample_dt`` was given.
    """

    edges: list
    expected: list
    match: bool
    realizes: bool
    visits: list
    vertices: list
    t_end: float
    final: tuple
    converged: bool
    lyapunov_increases: int
    samples: dict | None = field(default=None, repr=False)

    def to_dict(self) -> dict:
        """JSON-ready form (samples as lists)."""
        out = {k: getattr(self, k) for k in ("edges", "expected", "match", "realizes", "visits",
                                              "vertices", "t_end", "converged",
                                              "lyapunov_increases")}
        out["final"] = {"edge": self.final[0], "dist": self.final[1]}
        if self.samples is not None:
            out["samples"] = {k: np.asarray(v).tolist() for k, v in self.samples.items()}
        return out


def simulate_single(graph: GuidePathGraph, block: str | Sequence[str], start: tuple[str, float],
                    duration: float | None = None,
                    letters: int | None = None, sample_dt: float | None = None,
                    controller: HybridController | None = None, **controller_kw: float) -> SingleRun:
    """Simulate one AGV under the hybrid controller, event-exactly.

    Parameters
    ----------
    graph : GuidePathGraph
    block : str or sequence of str
        The pattern (ignored when ``controller`` is given).
    start : tuple (str, float)
        Start position ``(edge, dist)``.
    duration : float, optional
        Stop at this time.
    letters : int, optional
        Stop once the observed excursion has this many letters. Default (with no
        ``duration``): the start edge's level plus two blocks plus one.
    sample_dt : float, optional
        Also return the trajectory sampled every ``sample_dt`` (plus every event).
    controller : HybridController, optional
        Use this controller (built from ``block`` and ``controller_kw`` otherwise).

    Returns
    -------
    SingleRun
    """
    ctrl = controller or HybridController(graph, block, **controller_kw)
    edge, s = graph.check_position(*start)
    ctrl.reset(edge, s)
    if duration is None and letters is None:
        letters = ctrl.G.level(edge) + 2 * ctrl.G.M + 1
    t_end = math.inf if duration is None else float(duration)
    t = 0.0
    visits, passages = [], []
    increases = 0
    rec = {"t": [], "edge": [], "dist": [], "phi": []} if sample_dt else None
    converged = False

    def visit(t_now, e, d):
        before = ctrl.state
        if ctrl.switch():
            visits.append({"t": t_now, "edge": e, "dist": d, "state": list(before),
                           "next": list(ctrl.state)})

    if float(ctrl.field.lyapunov(edge, s)) <= ctrl.alpha:
        visit(0.0, edge, s)
    while letters is None or len(ctrl.observed) < letters:
        f = ctrl.field
        rho = ctrl.capture_radius[ctrl.state]
        _, _, gd, direction = f._route(edge, s)
        d0 = float(gd)
        on_goal = edge == f.edge
        settle = False
        if on_goal:
            stays = ctrl.G.successor(ctrl.state) == ctrl.state
            target = None if stays or d0 <= rho else rho
            if target is None and not math.isfinite(t_end):
                # The approach to a goal G does not leave is exponential: it takes for ever.
                # Without a duration the run ends when the goal distance is SETTLED (metres).
                target, settle = min(d0, SETTLED), True
        else:
            via = graph.edges[edge].tail if direction < 0 else graph.edges[edge].head
            target = f.vertex_cost[via]
        dt = math.inf if target is None else f.time_to(d0, target)
        seg_end = min(t + dt, t_end)
        if math.isfinite(seg_end):
            # sample the segment: the Lyapunov function must not increase between events
            n = 9 if rec is None else max(2, int(math.ceil((seg_end - t) / sample_dt)) + 1)
            ts = np.linspace(t, seg_end, n)
            ds = f.distance_after(d0, ts - t)
            pos = [f.position_at_goal_distance(edge, s, float(x)) for x in ds]
            phi = f.lyapunov([p[0] for p in pos], [p[1] for p in pos])
            increases += int(np.sum(np.diff(phi) > 1e-9 * max(1.0, float(phi[0]))))
            if rec is not None:
                rec["t"].extend(ts.tolist())
                rec["edge"].extend(p[0] for p in pos)
                rec["dist"].extend(p[1] for p in pos)
                rec["phi"].extend(np.asarray(phi).tolist())
        if t + dt > t_end:
            d1 = float(f.distance_after(d0, t_end - t))
            edge, s = f.position_at_goal_distance(edge, s, d1)
            t = t_end
            break
        if settle:  # at rest on a goal G does not leave, to within SETTLED
            converged = True
            t += dt
            edge, s = f.position_at_goal_distance(edge, s, target)
            break
        t += dt
        if on_goal:
            edge, s = f.position_at_goal_distance(edge, s, target)
            visit(t, edge, s)
            continue
        e = graph.edges[f.edge]
        new_s = 0.0 if e.tail == via else e.length
        speed_in = abs(float(f.velocity(edge, graph.edges[edge].length if direction > 0 else 0.0)))
        speed_out = abs(float(f.velocity(f.edge, new_s)))
        passages.append({"t": t, "vertex": via, "from": edge, "to": f.edge,
                         "speed_in": speed_in, "speed_out": speed_out})
        ctrl.observed.append(f.edge)
        edge, s = f.edge, new_s
    observed = list(ctrl.observed)
    expected = ctrl.G.edge_orbit(observed[0], len(observed))
    samples = None
    if rec is not None:
        xy = graph.position_xy(np.array(rec["edge"]), np.array(rec["dist"]))
        samples = {"t": np.array(rec["t"]), "edge": rec["edge"], "dist": np.array(rec["dist"]),
                   "x": xy[..., 0], "y": xy[..., 1], "phi": np.array(rec["phi"])}
    return SingleRun(observed, expected, observed == expected,
                     realizes(observed, ctrl.G.block), visits, passages, t, (edge, s), converged,
                     increases, samples)
