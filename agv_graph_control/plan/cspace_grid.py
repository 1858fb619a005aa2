"""A uniform grid on the configuration space of two AGVs on the Y-graph.

Each edge is cut into ``n`` steps of length h = 1/n. A position is an integer
index ``P`` in 0..3n: 0 is v0, ``(e - 1) n + k`` is the point of edge e at
distance k h from v0 (k = 1..n, k = n is the leaf vertex v_e). In one time
step h both AGVs may move one grid step at once (the cost of a joint move is
the larger of the two travels, at speed 1), so grid motions are exactly the
motions at speeds in {0, 1} whose events fall on grid times.

A configuration is kept when the AGVs are at least ``sep_steps`` apart along
the graph and, when junction zones are given, when they hold different
blocking zones. Moves are kept when both ends are kept and the AGVs do not
pass each other on an edge during the move (which is where the separation is
smallest inside a move).
"""

from __future__ import annotations

import numpy as np

from agv_graph_control.grammar.symbols import SYMBOLS, symbol_docks

#: _SYMBOL_OF[dx, dy]: the symbol docked when x is at v_dx and y at v_dy (0: not docked), -1 for none.
_SYMBOL_OF = np.full((4, 4), -1, dtype=np.int64)
for _k in range(len(SYMBOLS)):
    _SYMBOL_OF[symbol_docks(_k)] = _k


def steps_of(value: float, n: int, what: str) -> int:
    """``value`` in grid steps of 1/n, refusing values that are not on the grid.

    Raises
    ------
    ValueError
        If ``value * n`` is not an integer (to 1e-9).
    """
    s = value * n
    k = int(round(s))
    if abs(s - k) > 1e-9:
        raise ValueError(f"{what} = {value:g} is not a multiple of the grid step 1/{n}; "
                         f"choose a grid whose step divides it")
    return k


class YGrid:
    """Grid configurations and joint moves on the Y-graph.

    Parameters
    ----------
    n : int
        Steps per edge (grid step h = 1/n).
    sep_steps : int
        Least allowed separation along the graph, in steps (>= 1).
    junction_steps : int or None
        Blocking zones: the junction zone J holds the points within ``junction_steps``
        steps of v0 (v0 included); each edge beyond it is cut into ``segments``
        zones. At most one AGV per zone. None: no zone rule.
    segments : int
        Zones per edge outside the junction.

    Attributes
    ----------
    edge, dist : ndarray of int
        Edge (0 at v0) and distance in steps of each position.
    configs : ndarray of int, shape (m, 2)
        The kept configurations (px, py).
    zone_symbol : ndarray of int, shape (m,)
        The docking symbol of each kept configuration (-1 where nobody is docked).
    moves : ndarray of int, shape (k, 2)
        Kept moves as (from, to) indices into ``configs``.
    move_symbol : ndarray of int, shape (k,)
        The docking symbol held during the open time interval of each move.
    """

    def __init__(self, n: int, sep_steps: int, junction_steps: int | None = None, segments: int = 1):
        if n < 2:
            raise ValueError(f"grid needs at least 2 steps per edge, got {n}")
        if sep_steps < 1:
            raise ValueError(f"separation must be at least one grid step, got {sep_steps} steps")
        if junction_steps is not None and not 0 <= junction_steps < n:
            raise ValueError(f"junction radius must be in [0, 1) edge lengths, got {junction_steps}/{n}")
        self.n, self.sep_steps, self.junction_steps, self.segments = n, sep_steps, junction_steps, segments
        npos = 3 * n + 1
        self.npos = npos
        self.edge = np.r_[0, np.repeat(np.arange(1, 4), n)]
        self.dist = np.r_[0, np.tile(np.arange(1, n + 1), 3)]
        self.neighbours = self._neighbours()
        px, py = np.meshgrid(np.arange(npos), np.arange(npos), indexing="ij")
        px, py = px.ravel(), py.ravel()
        keep = (px != py) & (self.separation(px, py) >= sep_steps)
        if junction_steps is not None:
            keep &= self.zone_of(px) != self.zone_of(py)
        self.configs = np.stack([px[keep], py[keep]], axis=1)
        self._index = np.full(npos * npos, -1, dtype=np.int64)
        self._index[px[keep] * npos + py[keep]] = np.arange(keep.sum())
        self.zone_symbol = self.symbol(self.configs[:, 0], self.configs[:, 1])
        self._build_moves()

    def _neighbours(self) -> np.ndarray:
        """(npos, 4) table of positions reachable in one step (itself first), -1 padded."""
        n = self.n
        nb = np.full((self.npos, 4), -1, dtype=np.int64)
        nb[:, 0] = np.arange(self.npos)
        nb[0, 1:] = [1, n + 1, 2 * n + 1]
        for p in range(1, self.npos):
            k = self.dist[p]
            nb[p, 1] = 0 if k == 1 else p - 1
            if k < n:
                nb[p, 2] = p + 1
        return nb

    def index(self, px, py):
        """Index into ``configs`` of (px, py), -1 where that configuration is not kept."""
        return self._index[np.asarray(px) * self.npos + np.asarray(py)]

    def position(self, edge: int, dist_steps: int) -> int:
        """Position index of the point of ``edge`` at ``dist_steps`` from v0 (v0 when 0)."""
        return 0 if dist_steps == 0 else (edge - 1) * self.n + dist_steps

    def separation(self, px, py):
        """Along-graph distance in steps: | |x| - |y| | on one edge, |x| + |y| otherwise."""
        ex, ey, kx, ky = self.edge[px], self.edge[py], self.dist[px], self.dist[py]
        same = (ex == ey) & (ex > 0)
        return np.where(same, np.abs(kx - ky), kx + ky)

    def zone_of(self, p, interior_to=None):
        """Blocking zone of positions (0 = junction, 1 + (e-1) segments + s on edge e).

        With ``interior_to``, the zone held during the open move from ``p`` to ``interior_to``.
        """
        k = self.dist[p]
        e = self.edge[p]
        if interior_to is not None:
            k2 = self.dist[interior_to]
            e = np.maximum(e, self.edge[interior_to])
            k = np.maximum(k, k2)  # the open segment (k-1, k) lies in the zone of its far point k
        r = self.junction_steps
        seg = ((k - r - 1) * self.segments) // max(self.n - r, 1)
        return np.where(k <= r, 0, 1 + (e - 1) * self.segments + seg)

    def symbol(self, px, py, px2=None, py2=None):
        """Docking symbol at configurations, or held during the moves to (px2, py2); -1 for none."""
        n = self.n
        dx = np.where(self.dist[px] == n, self.edge[px], 0)
        dy = np.where(self.dist[py] == n, self.edge[py], 0)
        if px2 is not None:
            dx = np.where(px2 == px, dx, 0)
            dy = np.where(py2 == py, dy, 0)
        return _SYMBOL_OF[dx, dy]

    def _build_moves(self) -> None:
        cx, cy = self.configs[:, 0], self.configs[:, 1]
        m = len(cx)
        src = np.repeat(np.arange(m), 16)
        tx = self.neighbours[cx][:, np.repeat(np.arange(4), 4)].ravel()
        ty = self.neighbours[cy][:, np.tile(np.arange(4), 4)].ravel()
        fx, fy = cx[src], cy[src]
        ok = (tx >= 0) & (ty >= 0)
        src, fx, fy, tx, ty = src[ok], fx[ok], fy[ok], tx[ok], ty[ok]
        dst = self.index(tx, ty)
        ok = dst >= 0
        # Passing on an edge: both on one edge during the move and the order of |x|, |y| flips.
        ex = np.maximum(self.edge[fx], self.edge[tx])
        ey = np.maximum(self.edge[fy], self.edge[ty])
        same = (ex == ey) & (ex > 0)
        before = np.sign(self.dist[fx] - self.dist[fy])
        after = np.sign(self.dist[tx] - self.dist[ty])
        ok &= ~(same & (before != after))
        if self.junction_steps is not None:
            ok &= self.zone_of(fx, tx) != self.zone_of(fy, ty)
        self.moves = np.stack([src[ok], dst[ok]], axis=1)
        self.move_symbol = self.symbol(fx[ok], fy[ok], tx[ok], ty[ok])
