"""Junction regions: at most two AGVs, ordered by the Y-graph navigation function (docs/fleet_design.md 4.2).

The region of a junction v (degree >= 3) is the set of points within R = delta of v. Two
admitted AGVs approaching v on different edges use three branches of the star at v: their two
incoming edges and the outgoing one (two distinct outgoing edges are identified, which only
shortens distances). That star is the paper's Y-graph: the first-admitted AGV's incoming edge
is e1, the other's e2, the outgoing edge e3, distances divided by the reach of admission
requests (R plus the look-ahead, so that they lie in (0, 1]). The two passage orders
are the two fin goals on e3 (x far, y near, or the reverse), and the pair passes in the order
whose navigation function Phi (`agv_graph_control.ygraph.navigation.NavigationField`, the
package's one implementation) is lower at its configuration; Phi is summed over both
orientations of the star (x on e1 and y on e2, and the mirror) so that the rule does not
depend on the arbitrary cyclic order of the Y-graph's edges.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from agv_graph_control.ygraph.navigation import NavigationField

#: Fin goals (scaled distances on e3) of the two passage orders.
FAR, NEAR = 0.7, 0.35
#: Resolution of the tabulated decision (grid points per unit of scaled distance).
TABLE_POINTS = 64


def passage_potentials(a, b):
    """Phi of the two passage orders at x on e1 at ``a``, y on e2 at ``b`` (scaled distances).

    Returns
    -------
    (phi_x_first, phi_y_first) : tuple of ndarray
        Phi summed over both orientations of the star, for the goals "x far, y near on e3"
        and "x near, y far on e3".
    """
    a = np.clip(np.asarray(a, dtype=float), 1e-6, 1.0)
    b = np.clip(np.asarray(b, dtype=float), 1e-6, 1.0)
    one = np.ones(a.shape, dtype=int)
    x_first = NavigationField((3, FAR), (3, NEAR))
    y_first = NavigationField((3, NEAR), (3, FAR))
    px = x_first.lyapunov(one, a, 2 * one, b) + x_first.lyapunov(2 * one, a, one, b)
    py = y_first.lyapunov(one, a, 2 * one, b) + y_first.lyapunov(2 * one, a, one, b)
    return px, py


@lru_cache(maxsize=1)
def decision_table() -> np.ndarray:
    """``phi_x_first - phi_y_first`` on the grid ``(i/TABLE_POINTS, j/TABLE_POINTS)``, i, j >= 1."""
    g = np.arange(1, TABLE_POINTS + 1) / TABLE_POINTS
    aa, bb = np.meshgrid(g, g, indexing="ij")
    px, py = passage_potentials(aa.ravel(), bb.ravel())
    return (px - py).reshape(aa.shape)


def x_passes_first(dist_x, dist_y, radius: float) -> np.ndarray:
    """Whether x (at ``dist_x`` from v) passes before y (at ``dist_y``, on another edge).

    Looked up in `decision_table` at the nearest grid point of the scaled distances; ties
    (the diagonal) go to x, the AGV admitted first.
    """
    tab = decision_table()
    n = TABLE_POINTS
    i = np.clip(np.rint(np.asarray(dist_x) / radius * n).astype(int), 1, n) - 1
    j = np.clip(np.rint(np.asarray(dist_y) / radius * n).astype(int), 1, n) - 1
    return tab[i, j] <= 1e-12


class JunctionRegions:
    """Admission and passage order of the regions of every junction.

    Attributes
    ----------
    first, second : ndarray of int, shape (V,)
        The admitted AGVs of each junction in passage order (-1: none).
    ahead : ndarray of int, shape (N,)
        The junction each AGV is admitted to and has not yet reached (-1: none).
    behind : ndarray of int, shape (N,)
        The junction each AGV has passed and is within R of (-1: none).
    overtaken : ndarray of bool, shape (N,)
        The AGV yielded at its last decided junction; it goes first at the next one.
    """

    def __init__(self, n_vertices: int, agvs: int, radius: float, scale: float | None = None):
        self.radius = float(radius)
        #: Length mapped onto the Y-graph's unit edge (the reach of admission requests).
        self.scale = float(scale or radius)
        self.first = np.full(n_vertices, -1, dtype=int)
        self.second = np.full(n_vertices, -1, dtype=int)
        self.ahead = np.full(agvs, -1, dtype=int)
        self.behind = np.full(agvs, -1, dtype=int)
        self.overtaken = np.zeros(agvs, dtype=bool)
        self.request_time = np.full(agvs, np.inf)
        self.request_vertex = np.full(agvs, -1, dtype=int)
        self.decisions = 0
        self.y_decisions = 0

    def occupancy(self, v) -> np.ndarray:
        """Number of AGVs admitted to junction(s) ``v``."""
        return (self.first[v] >= 0).astype(int) + (self.second[v] >= 0).astype(int)

    def release(self, i: int, v: int) -> None:
        """AGV ``i`` leaves the region of ``v`` (R past it, or docked)."""
        if self.first[v] == i:
            self.first[v] = self.second[v]
            self.second[v] = -1
        elif self.second[v] == i:
            self.second[v] = -1
        if self.ahead[i] == v:
            self.ahead[i] = -1
        if self.behind[i] == v:
            self.behind[i] = -1

    def passed(self, i: int, v: int) -> None:
        """AGV ``i`` has passed through ``v`` (it is now on its outgoing edge)."""
        if self.ahead[i] == v:
            self.ahead[i] = -1
            self.behind[i] = v
            if self.first[v] == i:
                self.overtaken[i] = False

    def request(self, agents, vertices, t: float) -> None:
        """Record admission requests (the time of the first request to each vertex counts)."""
        new = self.request_vertex[agents] != vertices
        self.request_vertex[agents[new]] = vertices[new]
        self.request_time[agents[new]] = t

    def admit(self, agents, vertices, dist_to, edge, can_follow=None) -> list[int]:
        """Admit requesters oldest first while a region has a free slot; returns the admitted.

        Parameters
        ----------
        agents, vertices : ndarray of int
            Requesting AGVs (each the front of its edge towards the vertex) and their junctions.
        dist_to : callable
            ``dist_to(i, v)``: signed coordinate of AGV i along its route through v (negative
            before v).
        edge : ndarray of int
            Current edge of every AGV.
        can_follow : callable, optional
            ``can_follow(q, p, v)``: whether AGV q, as the second of the pair, can still keep
            the virtual platoon gap behind p (its braking distance within s_p - s_q - delta,
            the precondition of Lemma 1). An order it rules out is not taken; when it rules
            out both, the requester is not admitted now (it stays at its stop line).
        """
        admitted = []
        order = np.lexsort((agents, self.request_time[agents]))
        for k in order:
            i, v = int(agents[k]), int(vertices[k])
            if self.ahead[i] == v or self.behind[i] == v or self.second[v] >= 0:
                continue
            p = int(self.first[v])
            if p < 0:
                self._admit(i, v, admitted)
                self.first[v] = i
                continue
            sp, si = dist_to(p, v), dist_to(i, v)
            y_decision = False
            forced = self.behind[p] == v or edge[p] == edge[i]
            if forced:
                i_first = si > sp  # the one ahead goes first: no choice
            elif self.overtaken[p] != self.overtaken[i]:
                i_first = bool(self.overtaken[i])
            else:
                y_decision = True
                i_first = not bool(x_passes_first(-sp, -si, self.scale))
            if can_follow is not None:
                ok_i_first, ok_p_first = can_follow(p, i, v), can_follow(i, p, v)
                if not (ok_i_first if i_first else ok_p_first):
                    if forced or not (ok_i_first or ok_p_first):
                        continue  # no feasible order yet: i waits at its stop line
                    i_first = ok_i_first  # the one order the pair can still keep
                    y_decision = False
            self._admit(i, v, admitted)
            self.decisions += 1
            self.y_decisions += int(y_decision)
            if i_first:
                self.first[v], self.second[v] = i, p
                self.overtaken[p] = True
            else:
                self.second[v] = i
                if self.behind[p] != v and edge[p] != edge[i]:
                    self.overtaken[i] = True
        return admitted

    def _admit(self, i: int, v: int, admitted: list) -> None:
        self.ahead[i] = v
        self.request_vertex[i] = -1
        self.request_time[i] = np.inf
        admitted.append(i)
