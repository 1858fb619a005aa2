"""Which of many positions on a guide-path graph lie within an along-graph distance of a point.

The traffic supervisor grants each AGV an authority against the claims of the AGVs that may come
within its reach (`agv_graph_control.control.fleet_live.LiveFleet.claims`). Looking at every other
AGV for each grant is N - 1 distance checks per AGV, N (N - 1) per control step. `NearPositions`
keeps the positions in per-edge buckets sorted by distance from the tail (the buckets of the fleet
core's `agv_graph_control.fleet.simulator.PositionIndex`) and answers a ball query from the vertices
near the point's edge ends (`GraphTables.vertices_within`): its cost grows with what lies near the
point, not with N.

The answer is exact up to a rounding tolerance: every position at distance at most ``radius`` is in
it, and none farther than ``radius + 2 tol``. A caller that needs the exact set filters it with
`GraphTables.distance` (the claim checks do: they apply the all-pairs test to the candidates only).
"""

from __future__ import annotations

import bisect
import math

import numpy as np

from agv_graph_control.control.stamped_state import tables
from agv_graph_control.fleet.simulator import PositionIndex

#: Default rounding tolerance of `NearPositions.within` (edge length units).
TOL = 1e-9


class NearPositions:
    """Positions on the graph of ``layout``, bucketed by edge (`PositionIndex`), for ball queries.

    Parameters
    ----------
    layout : FleetLayout
        The layout (its graph's edge names and order).
    edges : sequence of str
        The edge of each position.
    positions : sequence of float
        Each position's distance from its edge's tail.
    edge_index : mapping str -> int, optional
        ``layout.edge_names`` to their indices (built when not given).
    """

    def __init__(self, layout, edges, positions, edge_index=None):
        self.tab = tables(layout.graph)
        self.edge_index = edge_index if edge_index is not None else \
            {name: k for k, name in enumerate(layout.edge_names)}
        e = np.fromiter((self.edge_index[x] for x in edges), dtype=int, count=len(edges))
        d = np.asarray(positions, dtype=float)
        if d.shape != e.shape or not np.all(np.isfinite(d)):
            raise ValueError(f"positions: give one finite distance per edge ({len(e)}), got {d.shape}")
        idx = PositionIndex(layout, e, d)
        self._order = idx.order.tolist()
        self._dist = idx.sorted_dist.tolist()
        self._start = idx.start.tolist()
        self._stop = idx.stop.tolist()

    def __len__(self) -> int:
        return len(self._order)

    def _take(self, name: str, lo: float, hi: float, out: set) -> None:
        k = self.edge_index[name]
        a, b = self._start[k], self._stop[k]
        if a < b:
            out.update(self._order[bisect.bisect_left(self._dist, lo, a, b):bisect.bisect_right(self._dist, hi, a, b)])

    def within(self, edge: str, position: float, radius: float, tol: float = TOL) -> list:
        """Indices (into ``edges``) of the positions within along-graph distance ``radius`` of
        (``edge``, ``position``), in increasing order.

        Every position at distance at most ``radius`` is listed, and none at more than
        ``radius + 2 tol``. The distance is `GraphTables.distance`'s: along the edge, or through a
        vertex of each edge (the shortest path between the two vertices in between).
        """
        tab = self.tab
        t, h, length = tab.ends[edge]
        out: set = set()
        if radius + tol < 0.0:
            return []
        self._take(edge, position - radius - tol, position + radius + tol, out)
        best: dict = {}
        for v, off in ((t, position), (h, length - position)):
            ds, us = tab.vertices_within(v, radius - off + tol)
            for dv, u in zip(ds, us):
                du = off + dv
                if du < best.get(u, math.inf):
                    best[u] = du
        ends = tab.ends
        for u, du in best.items():
            room = radius - du + tol
            for name, side in tab.incident[u]:
                if side == 0:
                    self._take(name, -math.inf, room, out)
                else:
                    self._take(name, ends[name][2] - room, math.inf, out)
        return sorted(out)
