"""A controller for every realizable word: an embedded reference cycle through the fins, tracked exactly.

The reference cycle of a word is a simple cycle of the cubical grid of the full
configuration space (``grammar.realizability_grid``, mesh h = 1/m): an embedded closed
curve of C that docks exactly the word's letters in order; where the word is not
monotone it jumps through fins (one AGV steps onto the other's edge behind it and
back). Each grid edge is a straight motion: one AGV steps h along its edge, or both
step at once.

The hybrid field (modes latched, :class:`FinPatternField`):

| phase | motion | left when |
|---|---|---|
| ``entry`` | the circulating flow (``ygraph.circulating_flow``): off every fin in time < 1, no collision, towards the boundary of D, round it | within ``CAPTURE_DISTANCE`` of a docked waypoint P_e of the cycle on D |
| ``capture`` | straight to P_e, slowing down within ``CAPTURE_RADIUS`` | at P_e (``ARRIVE_TOL``) |
| ``track`` j | straight from waypoint P_j to P_{j+1}: the leader (the longer way) at ``speed``, the follower at its own speed plus ``FOLLOW_GAIN`` times its lag behind the leader's progress | at P_{j+1} (a located guard, or the vertex event) |
| ``pause`` j | held at the first waypoint of a docking, for ``dwell`` | after ``dwell`` |

Lyapunov-type function (``lyapunov``): Phi of the circulating flow during entry
(1 - max(|x|, |y|) on D, 1 - | |x| - |y| | on fins; never increases), NaN during the short
capture, and during tracking the tracking error e = |r_f - r_lead len_f / len_lead| (r the
remaining way of each AGV along the segment), which decays at rate ``FOLLOW_GAIN``; it is 0
on the cycle. A tracking error above ``reentry_error``
(a disturbance) hands back to entry.

Safety: along a grid edge the separation is linear (the AGVs never pass each other or
v0 inside an edge), so on the cycle it is at least h, the smallest distance between two
grid positions. Entry keeps the circulating flow's guarantee (no collision, separation at
least 1 - Phi at the start), capture moves less than ``CAPTURE_DISTANCE`` from a docked
waypoint (where the separation is at least 1).

Bridge: a cycle with no docked waypoint on D (it docks only on fin edges, or with the other
AGV at v0) is entered over one extra waypoint Q docked on D and a straight in-edge segment from
Q onto the cycle (:func:`_add_bridge`); the cycle never returns to Q.

Double docks: with a positive docking tolerance tol the docked square of a corner
[1 - tol, 1]^2 meets the undocked part of C in one point, so no embedded curve enters and
leaves it without a single dock in between. Like the chord controller, the cycle enters
and leaves each corner along the corner's diagonal (an extra waypoint at distance
``CORNER_LEG`` from the corner on both edges): there, and only there, its two visits of
that short leg coincide in C.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from agv_graph_control.grammar.realizability_grid import build_grid, docking_sequence, find_cycle
from agv_graph_control.grammar.symbols import DOCK_TOL
from agv_graph_control.grammar.words import Word, WordError, format_word
from agv_graph_control.grammar.words import orientation as word_orientation
from agv_graph_control.grammar.realizability import parse_realizable as words_parse_realizable
from agv_graph_control.ygraph.configuration import is_fin, normalize
from agv_graph_control.ygraph.configuration import separation as pair_separation
from agv_graph_control.ygraph.field import ConfigurationField, FieldValue

if TYPE_CHECKING:
    from typing import Callable, Sequence

    from numpy.typing import ArrayLike

PHASE_ENTRY, PHASE_CAPTURE, PHASE_TRACK, PHASE_PAUSE = 0, 1, 2, 3
PHASE_NAMES = ("entry", "capture", "track", "pause")

#: Distance from a double dock of the waypoint the cycle enters and leaves it through.
CORNER_LEG = 4 * DOCK_TOL

#: Points per edge of the grid the reference cycle is found on (mesh 0.2).
GRID_POINTS = 5

#: Capture ends within this product distance of the entry waypoint.
ARRIVE_TOL = 1e-10

#: Rate at which tracking pulls the follower onto the segment (per time unit).
FOLLOW_GAIN = 5.0

#: Entry hands over to capture within this product distance of a docked waypoint on D.
CAPTURE_DISTANCE = 0.03

#: Within this distance of the capture waypoint, capture slows down in proportion (rate speed / radius).
CAPTURE_RADIUS = 0.1

#: Ticks of the pause start time in a mode.
TICK = 1e-6


class WordNotRealizable(WordError):
    """A word no cycle of the full configuration space can spell (``str()`` says why)."""


def parse_realizable(text: str | Word | Sequence[int]) -> tuple:
    """Parse a word and require it to be realizable (``grammar.realizability.parse_realizable``); its letters.

    Raises
    ------
    WordNotRealizable
        With the obstruction, and realizable words close to it as ``suggestions``; a
        :class:`WordError` if it does not parse.
    """
    try:
        return words_parse_realizable(text).letters
    except WordError as exc:
        if exc.canonical is None:
            raise
        raise WordNotRealizable(str(exc), exc.word, exc.canonical, exc.suggestions) from None


#: Random restarts of the grid cycle search per mesh (``reference_cycle``).
SEARCH_ATTEMPTS = 600

#: Meshes 1/m ... 1/(m + SEARCH_MESHES - 1) the grid cycle search tries.
SEARCH_MESHES = 2


@lru_cache(maxsize=64)
def reference_cycle(letters: tuple, m: int, seed: int = 0, attempts: int = SEARCH_ATTEMPTS,
                    meshes: int = SEARCH_MESHES):
    """The grid cycle of a word (cached): waypoints ``(ix, a, iy, b)`` as an (L, 4) array.

    Tries meshes m, m + 1, ... (``meshes`` of them), ``attempts`` random restarts each, until
    the randomized search finds a cycle.

    Raises
    ------
    ValueError
        If none is found (the search proves nothing in that case; a finer mesh or more attempts
        may help; :class:`FinPatternField` then tracks the word's time-optimal lap instead).
    """
    for mm in range(m, m + meshes):
        grid = build_grid(mm)
        cycle, _ = find_cycle(grid, letters, attempts=attempts, seed=seed)
        if cycle is not None:
            assert tuple(docking_sequence(grid, cycle)) in {letters[i:] + letters[:i] for i in range(len(letters))}
            return np.array(grid.configs[cycle], dtype=float), mm
    raise ValueError(f"no embedded grid cycle found for {format_word(letters)} on meshes 1/{m}..1/{m + meshes - 1} "
                     f"in {attempts} attempts each")


@lru_cache(maxsize=32)
def time_optimal_waypoints(letters: tuple, dwell: float, separation: float, n: int = 40):
    """The time-optimal lap of a word as waypoints, if it is an embedded cycle (cached).

    Returns
    -------
    (waypoints, holds, n, embedded) or None
        ``waypoints`` (L, 4): the lap's configurations where the motion changes (each
        stretch between two is one straight move); ``holds`` (L,): time stood still at each;
        ``embedded``: False if the lap passes a configuration twice (it often goes into a dock
        and back out the same way) or uses both diagonals of a grid square. None if there is no
        lap (letters may repeat: the search tracks the position in the word).
    """
    from agv_graph_control.plan.time_optimal import optimal_schedule

    lap = optimal_schedule(letters, dwell, separation, n)
    if lap is None:
        return None
    pts = np.array([(px[0], px[1], py[0], py[1]) for px, py in lap], dtype=float)[:-1]
    keys = [tuple(np.round(p, 9)) for p in pts]
    L = len(pts)
    # unfolded signed step of each AGV along its path: +1 out, -1 in, 0 still
    def step(k, c):
        i0, d0, i1, d1 = pts[k, c], pts[k, c + 1], pts[(k + 1) % L, c], pts[(k + 1) % L, c + 1]
        return int(np.sign(round((d1 - d0) * n))) if (i0 == i1 or i0 == 0 or i1 == 0) else 99

    moves = [(step(k, 0), step(k, 2)) for k in range(L)]
    squares = set()
    seen = set()
    embedded = True
    for k in range(L):
        if moves[k] == (0, 0):
            continue
        key = keys[k]
        embedded &= key not in seen
        seen.add(key)
        if moves[k][0] and moves[k][1]:
            p, q = pts[k], pts[(k + 1) % L]
            sq = (min(p[1], q[1]), min(p[3], q[3]), int(max(p[0], q[0])), int(max(p[2], q[2])))
            embedded &= sq not in squares
            squares.add(sq)
    # waypoints: where the move changes (or passes v0, or stops)
    wp, holds = [], []
    for k in range(L):
        prev = moves[k - 1]
        at_v0 = pts[k, 0] == 0 or pts[k, 2] == 0
        if moves[k] != prev or at_v0 or k == 0:
            if moves[k] == (0, 0) and wp and np.allclose(wp[-1], pts[k]):
                holds[-1] += 1.0 / n
                continue
            wp.append(pts[k])
            holds.append(1.0 / n if moves[k] == (0, 0) else 0.0)
        elif moves[k] == (0, 0):
            holds[-1] += 1.0 / n
    # drop a waypoint equal to its successor (a zero-length move), keeping its hold
    keep_w, keep_h = [], []
    for p_, h_ in zip(wp, holds):
        if keep_w and np.allclose(keep_w[-1], p_):
            keep_h[-1] += h_
            continue
        keep_w.append(p_)
        keep_h.append(h_)
    W = np.array(keep_w)
    H = np.array(keep_h)
    # merge a stand-still that wraps around the lap's start into the last waypoint
    if len(W) > 1 and np.allclose(W[0], W[-1]):
        H[-1] += H[0]
        W, H = W[1:], H[1:]
        W, H = np.roll(W, 1, axis=0), np.roll(H, 1)
    return W, H, n, bool(embedded)


def _docked_on_d(W):
    """Waypoints on D (AGVs on different edges, off v0) with an AGV docked."""
    on_d = (W[:, 0] != W[:, 2]) & (W[:, 0] > 0) & (W[:, 2] > 0)
    return on_d & (np.maximum(W[:, 1], W[:, 3]) >= 1.0)


def _add_bridge(W, holds):
    """A bridge onto a cycle with no docked waypoint on D: ``(W, holds, bridge)``.

    ``bridge`` is None when the cycle has a docked waypoint on D. Otherwise it is ``(Q, p)``:
    Q is a cycle waypoint P = (i, a, j, b) on D (AGVs on different edges, off v0; the middle of a
    segment through D is made a waypoint first if no waypoint is on D) with the AGV farther from
    v0 moved out to its dock, and p the index of P. The bridge segment Q -> P moves that AGV
    straight in along its edge while the other stands: the separation grows from Q's (>= 1) to P's
    and nothing is docked after Q. ``W`` and ``holds`` (None for the grid cycle) come back with the
    inserted waypoint, if any.
    """
    W = np.asarray(W, float)
    if np.any(_docked_on_d(W)):
        return W, holds, None
    on_d = (W[:, 0] != W[:, 2]) & (W[:, 0] > 0) & (W[:, 2] > 0)
    if not np.any(on_d):
        L = len(W)
        for k in range(L):
            p, q = W[k], W[(k + 1) % L]
            mid = []
            for c in (0, 2):
                if p[c] == q[c]:
                    mid += [p[c], 0.5 * (p[c + 1] + q[c + 1])]
                else:  # one end at v0 (a segment never passes v0 inside)
                    e = max(p[c], q[c])
                    mid += [e, 0.5 * (p[c + 1] + q[c + 1])]
            mid = np.array(mid)
            if mid[0] != mid[2] and mid[0] > 0 and mid[2] > 0 and mid[1] > 0 and mid[3] > 0:
                W = np.insert(W, k + 1, mid, axis=0)
                if holds is not None:
                    holds = np.insert(np.asarray(holds, float), k + 1, 0.0)
                break
        else:
            raise ValueError("the reference cycle never passes D with both AGVs off v0; entry cannot reach it")
        on_d = (W[:, 0] != W[:, 2]) & (W[:, 0] > 0) & (W[:, 2] > 0)
    cand = np.flatnonzero(on_d)
    p = int(cand[np.argmax(np.maximum(W[cand, 1], W[cand, 3]))])
    q = W[p].copy()
    if q[1] >= q[3]:
        q[1] = 1.0
    else:
        q[3] = 1.0
    return W, holds, (q, p)


def _geodesic(i, d, ti, td):
    """Along-graph distance from (edge i, distance d) to (ti, td) and the signed speed direction.

    Returns ``dist, direction, exit``: direction +1 (away from v0) or -1 (towards it), and
    the edge to leave v0 on (ti) when at v0.
    """
    same = (i == ti) | (i == 0) | (ti == 0)
    dist = np.where(same, np.abs(d - td), d + td)
    direction = np.where(same, np.sign(td - d), -1.0)
    return dist, direction


class FinPatternField(ConfigurationField):
    """A realizable word as an attracting limit cycle on the full configuration space.

    Parameters
    ----------
    word : str or sequence of int
        Any realizable word (monotone or not); a word that is not raises
        :class:`WordNotRealizable` with the obstruction.
    dwell : float
        Time each docking is held (>= 0).
    separation : float
        Separation the cycle must keep, at most 0.2: the grid mesh is h = 1 / GRID_POINTS = 0.2,
        and the cycle keeps at least h.
    speed : float
        Speed of the faster AGV on the cycle (> 0).
    reentry_error : float
        Tracking error above which the pair re-enters through the circulating flow.
    seed : int
        Seed of the cycle search (the cycle is a deterministic function of word, mesh, seed).
    tuning : {"grid", "time_optimal"}
        ``"grid"`` (default): the embedded grid cycle of mesh 0.2 above. ``"time_optimal"``: the
        word's time-optimal lap (``baselines.time_optimal.optimal_schedule``, grid 1/40,
        separation ``separation``, dwell ``dwell``), its standing-still stretches as pauses; it
        need not be embedded (``embedded``: it often retraces its way into and out of a dock;
        the hybrid modes keep the two passages apart). Letters may repeat; a lap with no docked
        waypoint on D (it docks only on fin edges) is entered over a bridge (``bridged``).
        With ``"grid"``, a word whose randomized grid search gives up tracks its time-optimal lap
        at separation 0.2 (``reference``).
    """

    name = "fin_pattern"

    #: The values of ``tuning``.
    TUNINGS = ("grid", "time_optimal")

    def __init__(self, word: str | Word | Sequence[int], dwell: float = 0.5, separation: float = 0.2,
                 speed: float = 1.0,
                 reentry_error: float = 0.1, seed: int = 0, tuning: str = "grid"):
        super().__init__()
        from agv_graph_control.ygraph.circulating_flow import CirculatingFlow

        self.letters = parse_realizable(word)
        self.text = format_word(self.letters)
        #: The word (orientation 0 unless monotone; see ``grammar.words.orientation``).
        self.word = Word(self.letters, word_orientation(self.letters))
        for name, value, low in (("dwell", dwell, 0.0), ("separation", separation, 0.0), ("speed", speed, 0.0),
                                 ("reentry_error", reentry_error, 0.0)):
            if not math.isfinite(float(value)) or float(value) < low or (low == 0.0 and name != "dwell"
                                                                        and float(value) <= 0.0):
                raise ValueError(f"{name}={value}: must be a {'non-negative' if name == 'dwell' else 'positive'} "
                                 "number")
        if separation > 0.2:
            raise ValueError(f"separation={separation}: at most 0.2 (the cycle through the fins keeps the "
                             "separation 0.2 of its grid)")
        if tuning not in self.TUNINGS:
            raise ValueError(f"unknown tuning {tuning!r}; use one of {', '.join(self.TUNINGS)}")
        self.dwell = float(dwell)
        self.speed = float(speed)
        self.reentry_error = float(reentry_error)
        self.separation = float(separation)
        lap = time_optimal_waypoints(self.letters, self.dwell, self.separation) if tuning == "time_optimal" else None
        #: False when the reference lap passes a configuration twice (see :func:`time_optimal_waypoints`).
        self.embedded = True
        #: True when the reference is the time-optimal lap.
        self.tuned = lap is not None
        #: What the field tracks: "grid cycle", "time-optimal lap" (tuning), or "time-optimal lap
        #: (no grid cycle found)" (the randomized grid search gave up: the lap of separation 0.2).
        self.reference = "time-optimal lap" if lap is not None else "grid cycle"
        if lap is None:
            try:
                grid_points, self.mesh = reference_cycle(self.letters, GRID_POINTS, int(seed))
                self.waypoints = self._with_corner_legs(grid_points)
                holds = None
            except ValueError as exc:
                # the search proves nothing when it fails; the T* search always has a lap for a
                # realizable word, tracked like a tuned one (separation 0.2, as the grid cycle's)
                lap = time_optimal_waypoints(self.letters, self.dwell, 0.2)
                if lap is None:
                    raise ValueError(f"{exc}, and no time-optimal lap at separation 0.2") from None
                self.reference = "time-optimal lap (no grid cycle found)"
        if lap is not None:
            grid_points, holds, self.mesh, self.embedded = lap
            # the lap's own stand-stills are the dwells (speed scales the moves only)
            self.waypoints = grid_points
        # Entry captures at a docked waypoint on D (the circulating flow passes next to it). A cycle
        # that docks only on fin edges or with the other AGV at v0 has none: it gets a *bridge*, one
        # waypoint Q docked on D outside the cycle and a straight segment from Q onto the cycle.
        self.waypoints, holds, bridge = _add_bridge(self.waypoints, holds)
        #: Waypoints of the cycle (the bridge waypoint, if any, is the last of the arrays below).
        self.n_cycle = L_cycle = len(self.waypoints)
        W = self.waypoints if bridge is None else np.vstack([self.waypoints, bridge[0][None, :]])
        L = len(W)
        self.n_waypoints = L
        self.wx, self.wa = W[:, 0].astype(np.int64), W[:, 1]
        self.wy, self.wb = W[:, 2].astype(np.int64), W[:, 3]
        nx = np.roll(np.arange(L_cycle), -1)
        if bridge is not None:
            nx = np.append(nx, bridge[1])
        self._next = nx
        # segment j runs from waypoint j to waypoint j + 1
        self.len_x, _ = _geodesic(self.wx, self.wa, self.wx[nx], self.wa[nx])
        self.len_y, _ = _geodesic(self.wy, self.wb, self.wy[nx], self.wb[nx])
        self.lead_x = self.len_x >= self.len_y
        _, dir_x = _geodesic(self.wx, self.wa, self.wx[nx], self.wa[nx])
        _, dir_y = _geodesic(self.wy, self.wb, self.wy[nx], self.wb[nx])
        longest = np.maximum(self.len_x, self.len_y)
        #: Constant velocities (d|x|/dt, d|y|/dt) on each segment.
        self.vel_x = dir_x * self.speed * self.len_x / longest
        self.vel_y = dir_y * self.speed * self.len_y / longest
        sym = self._symbols(W[:L_cycle])
        prev = np.roll(sym, 1)
        if holds is not None:
            #: Time held at each waypoint (a docking's start on the grid cycle; the stand-stills of the lap).
            hold = holds
        else:
            hold = np.where((sym >= 0) & (sym != prev), self.dwell, 0.0)
        self.hold = np.append(hold, np.zeros(L - L_cycle))
        #: Waypoints with a hold.
        self.pause_at = self.hold > 0
        c = slice(0, L_cycle)
        self.min_separation = float(np.min(pair_separation(self.wx[c], self.wa[c], self.wy[c], self.wb[c])))
        # capture waypoints: docked, on D (the circulating flow passes next to them), or the bridge's
        self.capture_points = (np.flatnonzero(_docked_on_d(W[:L_cycle])) if bridge is None
                               else np.array([L_cycle]))
        #: The capture waypoint entry heads for after a disturbance (the first one).
        self.entry = int(self.capture_points[0])
        #: True when entry reaches the cycle over a bridge (no docked waypoint of the cycle on D).
        self.bridged = bridge is not None
        self.circulating = CirculatingFlow()
        #: Winding number of the reference cycle about the puncture (counterclockwise positive).
        self.winding = self._winding()
        self.period = float(np.sum(np.maximum(self.len_x[c], self.len_y[c])) / self.speed + np.sum(self.hold[c]))

    # -- the cycle --------------------------------------------------------------------------------
    @staticmethod
    def _symbols(W):
        from agv_graph_control.grammar.symbols import docked_symbol

        return np.asarray(docked_symbol(W[:, 0].astype(int), W[:, 1], W[:, 2].astype(int), W[:, 3], tol=1e-9))

    @staticmethod
    def _with_corner_legs(W):
        """Insert a waypoint on the diagonal next to each double dock, between it and undocked neighbours."""
        sym = FinPatternField._symbols(W)
        out = []
        L = len(W)
        for j in range(L):
            out.append(W[j])
            k = (j + 1) % L
            for corner, other in ((j, k), (k, j)):
                if sym[corner] >= 0 and sym[corner] % 2 == 1 and sym[other] < 0:
                    leg = W[corner].copy()
                    leg[1] -= CORNER_LEG
                    leg[3] -= CORNER_LEG
                    out.append(leg)
        return np.array(out)

    def _winding(self) -> int:
        """Turns of the reference cycle about the puncture (a fin waypoint counts at its branch line)."""
        from agv_graph_control.ygraph.homeomorphism import F_inverse

        W = self.waypoints
        ix, a, iy, b = W[:, 0].astype(int), W[:, 1], W[:, 2].astype(int), W[:, 3]
        fin = (ix == iy) & (ix > 0)
        # a fin point sits over the branch line where its nearer AGV is at v0
        px, pa = np.where(fin & (a < b), 0, ix), np.where(fin & (a < b), 0.0, a)
        py, pb = np.where(fin & (b < a), 0, iy), np.where(fin & (b < a), 0.0, b)
        _, theta = F_inverse(px, pa, py, pb)
        d = np.diff(np.append(theta, theta[0]))
        d = (d + np.pi) % (2 * np.pi) - np.pi
        return int(round(float(np.sum(d)) / (2 * np.pi)))

    @property
    def fins_used(self) -> tuple:
        """Names of the fins the reference cycle passes through (``realizability.fin_name`` style)."""
        names = set()
        fin = (self.wx == self.wy) & (self.wx > 0) & (np.arange(self.n_waypoints) < self.n_cycle)
        for j in np.flatnonzero(fin):
            i = int(self.wx[j])
            names.add(f"fin{i} (|x|<|y|)" if self.wa[j] < self.wb[j] else f"fin{i} (|y|<|x|)")
        return tuple(sorted(names))

    # -- modes ------------------------------------------------------------------------------------
    def _encode(self, phase, j, ticks=0):
        return (np.asarray(phase, np.int64) + 4 * np.asarray(j, np.int64)
                + 4 * self.n_waypoints * np.asarray(ticks, np.int64))

    def _decode(self, mode):
        mode = np.asarray(mode, np.int64)
        L4 = 4 * self.n_waypoints
        return mode % 4, (mode % L4) // 4, mode // L4

    def initial_mode(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike) -> np.ndarray:
        shape = np.broadcast(np.asarray(a), np.asarray(b)).shape
        return np.broadcast_to(self._encode(PHASE_ENTRY, self.entry), shape).copy()

    def _target(self, phase, j):
        """Target waypoint index: j (entry: unused; capture, pause), j + 1 (track)."""
        return np.where(phase == PHASE_TRACK, self._next[j], j)

    def _distances(self, ix, a, iy, b, tgt):
        dx, sx = _geodesic(ix, a, self.wx[tgt], self.wa[tgt])
        dy, sy = _geodesic(iy, b, self.wy[tgt], self.wb[tgt])
        return dx, sx, dy, sy

    def _track(self, ix, iy, j, a, b):
        """Track-phase velocities on segment j and the tracking error, as functions of (a, b).

        Each AGV's remaining way r = dir (target - position) is linear along the segment (it
        runs on one edge and v0). The leader moves at its constant velocity; the follower at
        its own plus ``FOLLOW_GAIN`` times its lag behind the point the leader's progress
        puts it at, so the tracking error e = |r_f - r_lead len_f / len_lead| decays at that
        rate (0 on the cycle). A follower that stands still is held at its position.
        """
        nxt = self._next[j]
        out = []
        for who, i, pos in (("x", ix, a), ("y", iy, b)):
            w_i, w_d = (self.wx, self.wa) if who == "x" else (self.wy, self.wb)
            vel = self.vel_x[j] if who == "x" else self.vel_y[j]
            length = self.len_x[j] if who == "x" else self.len_y[j]
            direction = np.sign(vel)
            wrong = (i != 0) & (w_i[nxt] != 0) & (i != w_i[nxt])
            r = direction * (w_d[nxt] - pos)
            out.append((vel, length, direction, wrong, r, w_d[nxt] - pos))
        (vx, lx, sx, wx, rx, hx), (vy, ly, sy, wy, ry, hy) = out
        lead = self.lead_x[j]
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = np.where(lead, ly / lx, lx / ly)
        r_lead = np.where(lead, rx, ry)
        lag_y = ry - r_lead * ratio
        lag_x = rx - r_lead * ratio
        k = FOLLOW_GAIN
        fy = np.where(sy != 0, vy + sy * k * lag_y, k * hy)
        fx = np.where(sx != 0, vx + sx * k * lag_x, k * hx)
        da = np.where(lead, vx, fx)
        db = np.where(lead, fy, vy)
        da = np.where(wx, -np.maximum(np.abs(vx), 0.2 * self.speed), da)
        db = np.where(wy, -np.maximum(np.abs(vy), 0.2 * self.speed), db)
        err = np.where(lead, np.where(sy != 0, np.abs(lag_y), np.abs(hy)), np.where(sx != 0, np.abs(lag_x), np.abs(hx)))
        return da, db, err

    def tracking_error(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike,
                       mode: ArrayLike) -> np.ndarray:
        """Tracking error on segment j (track and pause phases), NaN in the other phases."""
        return self._tracking_error_normalized(*normalize(ix, a, iy, b), mode)

    def _tracking_error_normalized(self, ix, a, iy, b, mode):
        phase, j, _ = self._decode(np.broadcast_to(mode, a.shape))
        tgt = self._target(phase, j)
        dx, _, dy, _ = self._distances(ix, a, iy, b, tgt)
        _, _, err = self._track(ix, iy, j, a, b)
        err = np.where(phase == PHASE_PAUSE, np.maximum(dx, dy), err)
        return np.where(phase >= PHASE_TRACK, err, np.nan)

    # -- the field --------------------------------------------------------------------------------
    def _batch(self, ix, a, iy, b, mode):
        """Configurations and modes broadcast to one shape: (shape, ix, a, iy, b, phase, j, target)."""
        ix, iy = np.asarray(ix, np.int64), np.asarray(iy, np.int64)
        a, b = np.asarray(a, float), np.asarray(b, float)
        shape = np.broadcast(ix, a, iy, b, np.asarray(mode)).shape
        ix, a, iy, b = (np.broadcast_to(v, shape) for v in (ix, a, iy, b))
        phase, j, _ = self._decode(np.broadcast_to(mode, shape))
        return shape, ix, a, iy, b, phase, j, self._target(phase, j)

    def evaluate(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, side: ArrayLike,
                 mode: ArrayLike) -> FieldValue:
        shape, ix, a, iy, b, phase, j, tgt = self._batch(ix, a, iy, b, mode)
        dx, sx, dy, sy = self._distances(ix, a, iy, b, tgt)
        # capture (starts within CAPTURE_DISTANCE < CAPTURE_RADIUS): linear towards the waypoint,
        # continuous there, so a step may end past it without a reversal
        gain = self.speed / CAPTURE_RADIUS
        da = gain * sx * dx
        db = gain * sy * dy
        # track: the leader at the segment's constant velocity, the follower held to it
        track = phase == PHASE_TRACK
        ta, tb, _ = self._track(ix, iy, j, a, b)
        da = np.where(track, ta, da)
        db = np.where(track, tb, db)
        moving = phase != PHASE_PAUSE
        da = np.where(moving, da, 0.0)
        db = np.where(moving, db, 0.0)
        exit_x = np.where((ix == 0) & (da > 0), self.wx[tgt], 0)
        exit_y = np.where((iy == 0) & (db > 0), self.wy[tgt], 0)
        nav = phase == PHASE_ENTRY
        if np.any(nav):
            v = self.circulating.evaluate(ix[nav], a[nav], iy[nav], b[nav], np.broadcast_to(side, shape)[nav],
                                          np.zeros(int(np.count_nonzero(nav)), np.int64))
            da = np.array(da, float)
            db = np.array(db, float)
            exit_x = np.array(exit_x)
            exit_y = np.array(exit_y)
            da[nav], db[nav] = v.da, v.db
            exit_x[nav], exit_y[nav] = v.exit_x, v.exit_y
        return FieldValue(da, db, exit_x, exit_y)

    def piece(self, ix: ArrayLike, iy: ArrayLike, side: ArrayLike,
              mode: ArrayLike) -> Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """Closed form on one step: constants (track, pause), linear (capture), the circulating flow (entry)."""
        ix, iy = np.asarray(ix, np.int64), np.asarray(iy, np.int64)
        shape = np.broadcast(ix, iy, np.asarray(mode)).shape
        ix, iy = np.broadcast_to(ix, shape), np.broadcast_to(iy, shape)
        mode = np.broadcast_to(np.asarray(mode, np.int64), shape)
        phase, j, _ = self._decode(mode)
        tgt = self._target(phase, j)
        track = phase == PHASE_TRACK
        cap = phase == PHASE_CAPTURE
        gain = self.speed / CAPTURE_RADIUS
        tx, ta, ty, tb = self.wx[tgt], self.wa[tgt], self.wy[tgt], self.wb[tgt]
        same_x = (ix == tx) | (ix == 0) | (tx == 0)
        same_y = (iy == ty) | (iy == 0) | (ty == 0)
        entry = phase == PHASE_ENTRY
        circ = self.circulating.piece(ix, iy, np.broadcast_to(side, shape), mode) if np.any(entry) else None

        def rate(a, b):
            vx, vy, _ = self._track(ix, iy, j, a, b)
            vx = np.where(track, vx, 0.0)
            vy = np.where(track, vy, 0.0)
            da = np.where(cap, gain * np.where(same_x, ta - a, -(a + ta)), vx)
            db = np.where(cap, gain * np.where(same_y, tb - b, -(b + tb)), vy)
            if circ is not None:
                ca, cb = circ(a, b)
                da = np.where(entry, ca, da)
                db = np.where(entry, cb, db)
            return da, db
        return rate

    def guard(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, mode: ArrayLike) -> np.ndarray | None:
        """Zero at the end of a segment: the leading AGV's signed distance to its target position."""
        shape, ix, a, iy, b, phase, j, tgt = self._batch(ix, a, iy, b, mode)
        lead = np.where(phase == PHASE_TRACK, self.lead_x[j], True)
        # signed coordinate along the leader's own motion: positive before its target, negative after
        ti = np.where(lead, self.wx[tgt], self.wy[tgt])
        td = np.where(lead, self.wa[tgt], self.wb[tgt])
        i = np.where(lead, ix, iy)
        d = np.where(lead, a, b)
        on = (i == ti) & (ti > 0)
        g = np.where(on, td - d, 1.0)
        src = np.where(lead, self.wa[j], self.wb[j])
        g = np.where(on & (src > td), -g, g)
        g = np.where(phase == PHASE_TRACK, g, 1.0)
        return g[..., None]

    def update_mode(self, t: float, mode: ArrayLike, ix: ArrayLike, a: ArrayLike, iy: ArrayLike,
                    b: ArrayLike) -> np.ndarray:
        return self._update_mode_normalized(t, mode, *normalize(ix, a, iy, b))

    def _update_mode_normalized(self, t, mode, ix, a, iy, b):
        mode = np.broadcast_to(np.asarray(mode, np.int64), a.shape)
        phase, j, ticks = self._decode(mode)
        t = np.broadcast_to(np.asarray(t, float), a.shape)
        new = mode.copy()
        tgt = self._target(phase, j)
        dx, _, dy, _ = self._distances(ix, a, iy, b, tgt)
        at_target = np.maximum(dx, dy) <= ARRIVE_TOL
        # entry -> capture at the nearest docked waypoint, once within CAPTURE_DISTANCE of it
        entry = phase == PHASE_ENTRY
        if np.any(entry):
            cp = self.capture_points
            ex, _ = _geodesic(ix[..., None], a[..., None], self.wx[cp], self.wa[cp])
            ey, _ = _geodesic(iy[..., None], b[..., None], self.wy[cp], self.wb[cp])
            d = np.maximum(ex, ey)
            best = np.argmin(d, axis=-1)
            near = entry & (np.min(d, axis=-1) <= CAPTURE_DISTANCE) & ~is_fin(ix, iy)
            new = np.where(near, self._encode(PHASE_CAPTURE, cp[best]), new)
        # capture -> track from the capture waypoint
        cap_done = (phase == PHASE_CAPTURE) & at_target
        new = np.where(cap_done, self._next_of(j, t), new)
        # track -> next segment, or a pause at a docking
        # the leader has arrived: at its target position, or, for a target at v0, at the vertex
        # itself (the vertex event has changed its index), never just next to it
        nxt = self._next[j]
        # (or passed: a sampled live system sees the end a tick late)
        rx = np.sign(self.vel_x[j]) * (self.wa[nxt] - a)
        ry = np.sign(self.vel_y[j]) * (self.wb[nxt] - b)
        done_x = np.where(self.wx[nxt] == 0, (ix == 0) | (dx <= 1e-9), (ix == self.wx[nxt]) & (rx <= 1e-8))
        done_y = np.where(self.wy[nxt] == 0, (iy == 0) | (dy <= 1e-9), (iy == self.wy[nxt]) & (ry <= 1e-8))
        seg_done = (phase == PHASE_TRACK) & np.where(self.lead_x[j], done_x, done_y)
        new = np.where(seg_done, self._next_of(self._next[j], t), new)
        # pause -> track
        pause_done = (phase == PHASE_PAUSE) & (t - ticks * TICK >= self.hold[j] - 1e-12)
        new = np.where(pause_done, self._encode(PHASE_TRACK, j), new)
        # disturbed: back to entry
        err = self._tracking_error_normalized(ix, a, iy, b, new)
        lost = np.isfinite(err) & (err > self.reentry_error)
        new = np.where(lost, self._encode(PHASE_ENTRY, self.entry), new)
        return new.astype(np.int64)

    def next_switch_time(self, t: float, mode: ArrayLike) -> np.ndarray:
        """The end of the current pause (absolute time; ``inf`` outside pauses).

        The integrator does not step past it (``sim.semiflow``), so a pause lasts exactly its hold.
        """
        phase, j, ticks = self._decode(np.asarray(mode, np.int64))
        return np.where(phase == PHASE_PAUSE, ticks * TICK + self.hold[j], np.inf)

    def _next_of(self, k, t):
        """Mode on arriving at waypoint k: a pause if a docking starts there, else tracking segment k."""
        pause = self.pause_at[k]
        ticks = np.round(np.asarray(t) / TICK).astype(np.int64)
        return np.where(pause, self._encode(PHASE_PAUSE, k, ticks), self._encode(PHASE_TRACK, k))

    def lyapunov(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike,
                 mode: ArrayLike | None = None) -> np.ndarray:
        """The circulating flow's Phi during entry, NaN during capture, the tracking error on the cycle.

        Pure: ``mode`` is the one given (a live system passes the mode it holds); None is the
        initial mode of the configuration.
        """
        ix, a, iy, b = normalize(ix, a, iy, b)
        if mode is None:
            mode = self.initial_mode(ix, a, iy, b)
        mode = np.broadcast_to(mode, a.shape)
        phase, _, _ = self._decode(mode)
        out = self.tracking_error(ix, a, iy, b, mode)
        nav = phase == PHASE_ENTRY
        if np.any(nav):
            out = np.array(out, float)
            out[nav] = self.circulating.lyapunov(ix[nav], a[nav], iy[nav], b[nav])
        return out

    def default_side(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, mode: ArrayLike) -> np.ndarray:
        return self._default_side_normalized(*normalize(ix, a, iy, b), mode)

    def _default_side_normalized(self, ix, a, iy, b, mode):
        phase = self._decode(np.broadcast_to(mode, a.shape))[0]
        return np.where(phase == PHASE_ENTRY, self.circulating._default_side_normalized(ix, a, iy, b, mode),
                        np.where(a > b, 1, -1))

    # -- descriptions -----------------------------------------------------------------------------
    def describe_mode(self, mode: ArrayLike, t: float | None = None) -> dict:
        """Phase, waypoint and (in a pause, with ``t``) the dwell left, for status reports."""
        phase, j, ticks = (int(np.asarray(v).ravel()[0]) for v in self._decode(mode))
        out = {"phase": PHASE_NAMES[phase], "waypoint": j, "waypoints": self.n_waypoints}
        if phase == PHASE_PAUSE and t is not None:
            out["dwell_left"] = max(0.0, float(self.hold[j]) - (float(t) - ticks * TICK))
        return out

    def is_docked_mode(self, mode: ArrayLike) -> np.ndarray:
        """True in a pause (a docking being held)."""
        return self._decode(mode)[0] == PHASE_PAUSE

    def summary(self) -> dict:
        """What the reference cycle is: mesh, waypoints, fins used, period on the cycle, separation."""
        return {"word": self.text, "tuned": self.tuned, "reference": self.reference, "embedded": self.embedded, "mesh": 1.0 / self.mesh, "waypoints": self.n_cycle,
                "bridged": self.bridged,
                "fins": list(self.fins_used), "cycle_period": self.period,
                "cycle_min_separation": self.min_separation,
                "fin_waypoints": int(np.count_nonzero(is_fin(self.wx[:self.n_cycle], self.wy[:self.n_cycle])))}


__all__ = ["FinPatternField", "WordNotRealizable", "parse_realizable", "reference_cycle", "time_optimal_waypoints",
           "PHASE_NAMES"]
