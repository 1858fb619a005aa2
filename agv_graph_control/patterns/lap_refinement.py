"""Reference laps off the grid: the continuous retiming of a grid lap, and the corner lap of a degenerate word.

A grid lap (:func:`agv_graph_control.plan.time_optimal.optimal_schedule`) moves
both AGVs in steps of h = 1/n. Where T* is a limit, the grid costs a fixed number
of steps per lap: typically a *corner swap*, one AGV leaving its dock while the
other reaches its own on another edge, which takes one step h because the two
may not be docked at once. :func:`retime_lap` keeps the lap's combinatorics
(each segment's edges, directions of motion, which AGV is docked or at v0, the
order of the two AGVs on a shared edge, each AGV's speed 0 or 1 as on the grid)
and solves a linear program for the segment durations and positions: separation >= delta at every
segment end (it is linear in between), every visit >= tau, and an AGV not docked
at least :data:`SWAP` from its dock. The swap then costs :data:`SWAP` instead of h.

A degenerate word (every letter docked near one corner x = v_i, y = v_j) has no
motion but the dwell: :func:`corner_lap` stands at the corner, each letter's
dock held for tau, and moves between letters by :data:`SWAP`.

Both return segments as arrays ``(frame_x, p0x, vx, frame_y, p0y, vy, length)``
in the conventions of :class:`~agv_graph_control.patterns.time_tuned.ReferenceLap`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np

from agv_graph_control.grammar.symbols import DOCK_TOL, SYMBOLS, symbol_docks

if TYPE_CHECKING:
    from typing import Sequence

#: Least distance of an undocked AGV from its dock on a refined lap, and so the duration of a corner
#: swap: 2.5 docking tolerances, so that the leaving AGV crosses the docking threshold (1 - DOCK_TOL)
#: a quarter of a tolerance before the arriving one (no double dock, as the docking events see it).
SWAP = 2.5 * DOCK_TOL

_SYMBOL_OF = {symbol_docks(k): k for k in range(len(SYMBOLS))}


class GridLap(Protocol):
    """What :func:`retime_lap` reads of a lap (`agv_graph_control.patterns.time_tuned.ReferenceLap`,
    which imports this module, so it is named here by its shape)."""

    period: float
    frame_x: np.ndarray
    p0x: np.ndarray
    vx: np.ndarray
    frame_y: np.ndarray
    p0y: np.ndarray
    vy: np.ndarray
    length: np.ndarray

    @property
    def size(self) -> int:
        """Number of segments."""


def corner_lap(letters: Sequence[int], dwell: float, corner: tuple[int, int],
               swap: float = SWAP) -> tuple[np.ndarray, ...]:
    """The lap of a degenerate word at its corner (x at v_i, y at v_j): each dock held tau, moves of ``swap``.

    Letter (x_i): x at its dock, y ``swap`` short of v_j; (y_j) the mirror; (x_i y_j) both docked.
    Between letters each AGV that changes moves ``swap`` at speed 1, so the lap is
    n (tau + swap) for n letters; its infimum n tau is T*.
    """
    i, j = corner
    pos = []
    for k in letters:
        dx, dy = symbol_docks(int(k))
        pos.append((1.0 if dx else 1.0 - swap, 1.0 if dy else 1.0 - swap))
    fx, px, vx, fy, py, vy, length = ([] for _ in range(7))
    for m, (a, b) in enumerate(pos):
        a1, b1 = pos[(m + 1) % len(pos)]
        for (pa, va, pb, vb, lg) in ((a, 0.0, b, 0.0, dwell), (a, (a1 - a) / swap, b, (b1 - b) / swap, swap)):
            fx.append(i), px.append(pa), vx.append(va), fy.append(j), py.append(pb), vy.append(vb)
            length.append(lg)
    return tuple(np.asarray(v) for v in (fx, px, vx, fy, py, vy, length))


def _visits(lap):
    """Per segment, the symbol docked during its open interval (-1 for none): AGVs at their dock, standing."""
    dx = np.where((lap.p0x >= 1.0) & (lap.vx == 0), lap.frame_x, 0)
    dy = np.where((lap.p0y >= 1.0) & (lap.vy == 0), lap.frame_y, 0)
    return np.array([_SYMBOL_OF.get((int(i), int(j)), -1) for i, j in zip(dx, dy)], np.int64)


def retime_lap(lap: GridLap, dwell: float, separation: float,
               swap: float = SWAP) -> tuple[np.ndarray, ...] | None:
    """The fastest lap with the combinatorics of ``lap`` (a linear program), or None if it is no faster.

    Parameters
    ----------
    lap : ReferenceLap
        A grid lap (speeds in {-1, 0, 1}; the retimed lap keeps each AGV's speed in every segment).
    dwell, separation : float
        tau (least visit) and delta (least separation).
    swap : float
        Least distance of an undocked AGV from its dock (the grid lap has h).

    Returns
    -------
    tuple of ndarray or None
        Segments ``(frame_x, p0x, vx, frame_y, p0y, vy, length)``, segments of zero duration
        dropped; None when the program finds no lap shorter than ``lap`` by more than 1e-9.
    """
    from scipy.optimize import linprog

    S = lap.size
    # variables: L_j, x_j (start of x), y_j, dx_j, dy_j (distances moved, <= L_j)
    L, X, Y, DX, DY = (np.arange(S) + k * S for k in range(5))
    nv = 5 * S
    A_eq, b_eq, A_ub, b_ub = [], [], [], []

    def row(coef):
        r = np.zeros(nv)
        for idx, c in coef:
            r[idx] += c
        return r

    sign_x, sign_y = np.sign(lap.vx), np.sign(lap.vy)
    bounds = [(0, None)] * S + [(0.0, 1.0)] * (2 * S) + [(0, None)] * (2 * S)
    for who, P, D, frame, p0, sgn in ((0, X, DX, lap.frame_x, lap.p0x, sign_x),
                                      (1, Y, DY, lap.frame_y, lap.p0y, sign_y)):
        for j in range(S):
            k = (j + 1) % S
            if sgn[j] == 0:
                bounds[D[j]] = (0.0, 0.0)
            else:  # full speed, as on the grid lap
                A_eq.append(row([(D[j], 1.0), (L[j], -1.0)]))
                b_eq.append(0.0)
            if frame[j] == frame[k]:
                A_eq.append(row([(P[k], 1.0), (P[j], -1.0), (D[j], -sgn[j])]))
                b_eq.append(0.0)
            else:  # the AGV passes v0 between the two segments
                A_eq.append(row([(P[j], 1.0), (D[j], sgn[j])]))
                b_eq.append(0.0)
                bounds[P[k]] = (0.0, 0.0)
            if frame[j] == 0 or p0[j] <= 1e-12:
                bounds[P[j]] = (0.0, 0.0)
            elif p0[j] >= 1.0 - 1e-12:
                bounds[P[j]] = (1.0, 1.0)
            elif bounds[P[j]] != (0.0, 0.0):
                bounds[P[j]] = (0.0, 1.0 - swap)
    for j in range(S):
        # separation at the start and the end of segment j, in its frames (it is linear in between)
        fx, fy = lap.frame_x[j], lap.frame_y[j]
        ends = [[(X[j], 1.0)], [(X[j], 1.0), (DX[j], sign_x[j])]], [[(Y[j], 1.0)], [(Y[j], 1.0), (DY[j], sign_y[j])]]
        if fx == fy and fx > 0:
            mid_x = lap.p0x[j] + 0.5 * lap.vx[j] * lap.length[j]
            mid_y = lap.p0y[j] + 0.5 * lap.vy[j] * lap.length[j]
            s = 1.0 if mid_x > mid_y else -1.0
            for ex, ey in zip(*ends):
                A_ub.append(row([(i, -s * c) for i, c in ex] + [(i, s * c) for i, c in ey]))
                b_ub.append(-separation)
        else:
            for ex, ey in zip(*ends):
                A_ub.append(row([(i, -c) for i, c in ex + ey]))
                b_ub.append(-separation)
    # every visit (a run of segments docking one symbol) lasts >= tau
    vis = _visits(lap)
    start = int(np.argmax(vis != np.roll(vis, 1))) if np.any(vis != vis[0]) else 0
    order = [(start + m) % S for m in range(S)]
    run, runs = [], []
    for j in order:
        if run and vis[j] != vis[run[-1]]:
            runs.append(run)
            run = []
        run.append(j)
    runs.append(run)
    for run in runs:
        if vis[run[0]] >= 0:
            A_ub.append(row([(L[j], -1.0) for j in run]))
            b_ub.append(-dwell)
    c = np.zeros(nv)
    c[L] = 1.0
    res = linprog(c, A_ub=np.array(A_ub), b_ub=np.array(b_ub), A_eq=np.array(A_eq), b_eq=np.array(b_eq),
                  bounds=bounds, method="highs")
    if res.status != 0 or res.fun >= lap.period - 1e-9:
        return None
    z = res.x
    length = z[L]
    keep = length > 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        vx = np.where(keep, sign_x * z[DX] / np.where(keep, length, 1.0), 0.0)
        vy = np.where(keep, sign_y * z[DY] / np.where(keep, length, 1.0), 0.0)

    def snap(p):
        return np.where(p < 1e-12, 0.0, np.where(p > 1.0 - 1e-12, 1.0, p))

    vx = np.where(np.abs(vx) < 1e-12, 0.0, np.clip(vx, -1.0, 1.0))
    vy = np.where(np.abs(vy) < 1e-12, 0.0, np.clip(vy, -1.0, 1.0))
    return (lap.frame_x[keep], snap(z[X])[keep], vx[keep], lap.frame_y[keep], snap(z[Y])[keep], vy[keep],
            length[keep])


__all__ = ["SWAP", "corner_lap", "retime_lap"]
