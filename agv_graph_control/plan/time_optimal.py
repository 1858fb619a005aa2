"""The time-optimal bound T*(word): the shortest period of any safe motion that realizes a word.

Model. Two AGVs on the Y-graph, each at speed at most 1 edge length per time
unit, both moving at once (a joint step costs the larger of the two travels),
always at least ``separation`` apart along the graph. A periodic motion
*realizes* a word when the docking zones it touches, in time order, are the
word's letters repeated: it enters exactly the letters' zones, in order, no
other zone in between, and each visit to a letter's zone lasts at least
``dwell`` (tau). With junction zones given, the motion must also obey the
blocking-zone rule (at most one AGV per zone): the result is then the best
period any zone controller could achieve.

Method. An exact breadth-first search on the product of the grid of
:mod:`cspace_grid` (step h = 1/n) with the word's automaton (the letter last
visited and the dwell spent in the current zone, capped at tau/h steps). Every
joint step costs h, so breadth-first order is time order. A period is a
closed walk that enters the first letter's zone again after one lap; all
entry states are searched at once with bit sets. Grid motions are real
motions, so every grid value is an upper bound of T*; the grids are nested
(n, 2n, 4n, ...), so the values do not increase, and the search reports them
all with the last change. A word whose value shrinks with the grid at tau = 0
(the period is a fixed number of steps however fine the grid) is degenerate:
its motions can be made arbitrarily small, so only the dwell remains: its T* is
n tau for n letters (the visits of a lap are disjoint and each lasts tau), an
infimum that no lap attains when two consecutive letters dock different AGVs
(one must leave its dock before the other reaches its own).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from agv_graph_control.grammar.symbols import SYMBOLS, symbol_docks
from agv_graph_control.grammar.words import format_word, parse_word

from .cspace_grid import YGrid, steps_of

#: Longest period searched, in time units (a word with no motion within it is reported infeasible).
MAX_PERIOD = 80.0


@dataclass
class GridValue:
    """The optimum on one grid: ``steps`` joint steps of length 1/``n`` (None if infeasible)."""

    n: int
    steps: int | None
    states: int
    transitions: int

    @property
    def period(self) -> float | None:
        return None if self.steps is None else self.steps / self.n


@dataclass
class BoundResult:
    """T*(word) with its convergence record.

    Attributes
    ----------
    word : str
        Canonical spelling.
    dwell, separation : float
    junction_radius : float or None
        None for T*; otherwise the zone optimum for that junction radius.
    t_star : float or None
        The converged value: the grid value when the last grids agree, the limit when the grid
        values fall linearly in h (an optimum approached but not attained, as with blocking
        zones), n tau for a degenerate word of n letters (its infimum), else the finest grid
        value; None when the word is infeasible.
    degenerate : bool
    feasible : bool
    change : float or None
        |value(finest) - value(previous grid)|.
    grids : list of GridValue
        Every grid searched, coarse to fine.
    reason : str
        One sentence: degenerate because ..., infeasible because ..., or how converged.
    convergence : str
        "exact", "linear", "not converged" or "single" (see :func:`extrapolate`); "infimum" for a
        degenerate word (T* = n tau, see :func:`time_optimal_bound`).
    attained : bool
        Whether some motion has period exactly ``t_star``: False for a limit ("linear") and for a
        degenerate word whose grid laps stay above n tau.
    """

    word: str
    dwell: float
    separation: float
    junction_radius: float | None
    t_star: float | None
    degenerate: bool
    feasible: bool
    change: float | None
    grids: list = field(default_factory=list)
    reason: str = ""
    convergence: str = ""
    attained: bool = True

    def as_dict(self) -> dict:
        return {
            "word": self.word, "dwell": self.dwell, "separation": self.separation,
            "junction_radius": self.junction_radius, "t_star": self.t_star,
            "degenerate": self.degenerate, "feasible": self.feasible, "change": self.change,
            "grids": [{"steps_per_edge": g.n, "period": g.period, "states": g.states} for g in self.grids],
            "convergence": self.convergence, "attained": self.attained, "reason": self.reason,
        }


def _rotate_to_smallest_zone(letters, grid: YGrid):
    """Rotate the word so that its first letter has the fewest grid configurations (fewest cut states)."""
    counts = [int(np.count_nonzero(grid.zone_symbol == k)) for k in letters]
    j = int(np.argmin(counts))
    return tuple(letters[j:]) + tuple(letters[:j])


def _product_graph(grid: YGrid, letters, dwell_steps: int):
    """States and transitions of the grid times the word automaton.

    The automaton's state is a position in the word: outside every zone, the position p of
    the letter last visited; in a zone, the position j of the letter being visited (one of
    the occurrences of the zone's symbol, so a letter may repeat) and the dwell d spent there
    (capped at D). Entering a zone from position p is allowed only if the zone is letter p + 1.

    Returns
    -------
    nstates : int
    src, dst : ndarray
        Transitions that stay inside one lap.
    close_src, close_dst : ndarray
        Transitions that enter the first letter's zone (they close a lap).
    state_config : ndarray
        The grid configuration of each state.
    """
    letters = tuple(letters)
    nl = len(letters)
    D = dwell_steps
    mult = np.zeros(len(SYMBOLS) + 1, dtype=np.int64)  # occurrences of each symbol (index -1: no zone)
    rank = np.zeros(nl, dtype=np.int64)  # rank of position j among the occurrences of its symbol
    for j, k in enumerate(letters):
        rank[j] = mult[k]
        mult[k] += 1
    in_word = mult > 0
    in_word[-1] = True  # no zone
    sym = grid.zone_symbol
    allowed = in_word[sym]
    none_cfg = sym == -1
    # State numbering: a config outside every zone has one state per "last position" p;
    # a config in the zone of a symbol has one state per (occurrence, dwell count d = 0..D).
    width = np.where(none_cfg, nl, mult[sym] * (D + 1))
    width = np.where(allowed, width, 0)
    base = np.r_[0, np.cumsum(width)[:-1]]
    nstates = int(width.sum())

    c1, c2 = grid.moves[:, 0], grid.moves[:, 1]
    s1, s2, si = sym[c1], sym[c2], grid.move_symbol
    ok = allowed[c1] & allowed[c2] & in_word[si]
    c1, c2, s1, s2, si = c1[ok], c2[ok], s1[ok], s2[ok], si[ok]

    out_src, out_dst, out_close = [], [], []

    def emit(sel, s, d, close):
        out_src.append(s[sel] if np.ndim(s) else np.full(np.count_nonzero(sel), s))
        out_dst.append(d[sel])
        out_close.append(np.broadcast_to(close, sel.shape)[sel])

    def zone_state(c, j, d):
        return base[c] + rank[j] * (D + 1) + d

    # From a configuration outside every zone (the interior of such a move is outside too).
    a = s1 == -1
    for p in range(nl):
        q = (p + 1) % nl
        emit(a & (s2 == -1), base[c1] + p, base[c2] + p, np.zeros(len(c1), bool))
        emit(a & (s2 == letters[q]), base[c1] + p, zone_state(c2, q, 0), np.full(len(c1), q == 0))

    # From a configuration in the zone of the letter at position j, for each dwell count d.
    for j in range(nl):
        q = (j + 1) % nl
        z = s1 == letters[j]
        closes = np.full(len(c1), q == 0)
        never = np.zeros(len(c1), bool)
        for d in range(D + 1):
            s = zone_state(c1, j, d)
            d1 = min(D, d + 1)
            held = z & (si == letters[j])
            emit(held & (s2 == letters[j]), s, zone_state(c2, j, d1), never)
            if d1 >= D:
                emit(held & (s2 == -1), s, base[c2] + j, never)
                emit(held & (s2 == letters[q]), s, zone_state(c2, q, 0), closes)
            if d >= D:
                left = z & (si == -1)
                emit(left & (s2 == -1), s, base[c2] + j, never)
                emit(left & (s2 == letters[q]), s, zone_state(c2, q, 0), closes)
                # Entering the next zone already during the move (an AGV leaves a double dock).
                moved = z & (si == letters[q]) & (s2 == si)
                emit(moved, s, zone_state(c2, q, min(D, 1)), closes)

    src = np.concatenate(out_src)
    dst = np.concatenate(out_dst)
    close = np.concatenate(out_close).astype(bool)
    state_config = np.repeat(np.arange(len(width)), width)
    return nstates, src[~close], dst[~close], src[close], dst[close], state_config


def _csr(nstates, src, dst):
    order = np.argsort(src, kind="stable")
    src_sorted, dst_sorted = src[order], dst[order]
    return np.searchsorted(src_sorted, np.arange(nstates + 1)), src_sorted, dst_sorted


def _out_edges(indptr, active):
    starts, stops = indptr[active], indptr[active + 1]
    counts = stops - starts
    return np.repeat(starts - np.cumsum(np.r_[0, counts[:-1]]), counts) + np.arange(counts.sum())


def _shortest_lap(nstates, src, dst, close_src, close_dst, max_steps: int):
    """Fewest steps of a closed walk entry state -> ... -> the same entry state, over all entry states.

    Returns
    -------
    steps : int or None
    entry, last : int or None
        The entry state of an optimal lap and the state its closing transition leaves from.
    """
    if len(close_dst) == 0:
        return None, None, None
    entries, bit_of_close = np.unique(close_dst, return_inverse=True)
    nbits = len(entries)
    words = (nbits + 63) // 64
    one = np.uint64(1)
    indptr, src_sorted, dst_sorted = _csr(nstates, src, dst)
    frontier = np.zeros((words, nstates), dtype=np.uint64)
    bits = np.arange(nbits)
    frontier[bits // 64, entries] |= one << (bits % 64).astype(np.uint64)
    visited = frontier.copy()
    cw = bit_of_close // 64
    cb = (bit_of_close % 64).astype(np.uint64)
    for t in range(max_steps):
        hit = np.flatnonzero((frontier[cw, close_src] >> cb) & one)
        if len(hit):
            k = hit[0]
            return t + 1, int(close_dst[k]), int(close_src[k])
        active = np.flatnonzero(frontier.any(axis=0))
        if len(active) == 0:
            return None, None, None
        e = _out_edges(indptr, active)
        es, ed = src_sorted[e], dst_sorted[e]
        new = np.zeros_like(frontier)
        for w in range(words):
            np.bitwise_or.at(new[w], ed, frontier[w, es])
        new &= ~visited
        visited |= new
        frontier = new
    return None, None, None


def _path(nstates, src, dst, start: int, goal: int, max_steps: int):
    """States of a shortest walk from ``start`` to ``goal`` (breadth-first, first-arrival parents)."""
    indptr, src_sorted, dst_sorted = _csr(nstates, src, dst)
    parent = np.full(nstates, -1, dtype=np.int64)
    parent[start] = start
    frontier = np.array([start])
    for _ in range(max_steps):
        if parent[goal] >= 0:
            break
        e = _out_edges(indptr, frontier)
        es, ed = src_sorted[e], dst_sorted[e]
        fresh = parent[ed] < 0
        ed, es = ed[fresh], es[fresh]
        ed, first = np.unique(ed, return_index=True)
        parent[ed] = es[first]
        frontier = ed
        if len(frontier) == 0:
            return None
    path = [goal]
    while path[-1] != start:
        path.append(int(parent[path[-1]]))
    return path[::-1]


def _lap_search(letters, dwell, separation, n, junction_radius, segments, max_period):
    """The product graph of one grid and the word, and its shortest lap."""
    sep = steps_of(separation, n, "separation")
    jr = None if junction_radius is None else steps_of(junction_radius, n, "junction radius")
    D = int(math.ceil(dwell * n - 1e-9))
    grid = YGrid(n, sep, jr, segments)
    letters = _rotate_to_smallest_zone(tuple(letters), grid)
    graph = _product_graph(grid, letters, D)
    nstates, src, dst, cs, cd, _ = graph
    return grid, graph, _shortest_lap(nstates, src, dst, cs, cd, int(max_period * n))


def grid_period(letters, dwell: float, separation: float, n: int, junction_radius: float | None = None,
                segments: int = 1, max_period: float = MAX_PERIOD) -> GridValue:
    """The optimal period on one grid of ``n`` steps per edge (steps None if none within max_period)."""
    _, (nstates, src, _, cs, _, _), (steps, _, _) = _lap_search(letters, dwell, separation, n, junction_radius,
                                                                segments, max_period)
    return GridValue(n, steps, nstates, len(src) + len(cs))


def optimal_schedule(word, dwell: float, separation: float, n: int, junction_radius: float | None = None,
                     segments: int = 1, max_period: float = MAX_PERIOD):
    """One optimal lap on the grid of ``n`` steps per edge, as positions at times 0, 1/n, 2/n, ...

    Returns
    -------
    list of ((edge, dist), (edge, dist)) or None
        Positions of x and y (edge 0 at v0) at every grid time of the lap, the first and
        the last equal (the lap closes); None if there is no lap within ``max_period``.
    """
    grid, (nstates, src, dst, cs, cd, state_config), (steps, entry, last) = _lap_search(
        parse_word(word), dwell, separation, n, junction_radius, segments, max_period)
    if steps is None:
        return None
    states = _path(nstates, src, dst, entry, last, steps) + [entry]
    out = []
    for st in states:
        px, py = grid.configs[state_config[st]]
        out.append(((int(grid.edge[px]), float(grid.dist[px] / n)),
                    (int(grid.edge[py]), float(grid.dist[py] / n))))
    return out


def base_grid(values, minimum: int = 10, maximum: int = 80) -> int:
    """Fewest steps per edge (a multiple of ``minimum``, at most ``maximum``) whose grid holds every value.

    Raises
    ------
    ValueError
        If no such grid exists (the values need a finer grid than the search can afford).
    """
    for n in range(minimum, maximum + 1, minimum):
        if all(abs(v * n - round(v * n)) < 1e-9 for v in values):
            return n
    raise ValueError(f"values {', '.join(f'{v:g}' for v in values)} are not all multiples of one grid step "
                     f"1/n with n <= {maximum}; use multiples of {1 / maximum:g} (for example 0.1, 0.05, "
                     "0.025)")


def common_corner(letters) -> tuple[int, int] | None:
    """The corner (x at v_i, y at v_j) whose neighbourhood meets every letter's zone, if any.

    A word has such a corner exactly when all its letters dock x at one vertex i
    (or not at all) and y at one vertex j (or not at all); its motions can then
    stay within any distance of that corner.
    """
    xs = {symbol_docks(k)[0] for k in letters} - {0}
    ys = {symbol_docks(k)[1] for k in letters} - {0}
    if len(xs) == 1 and len(ys) == 1 and xs != ys:
        return xs.pop(), ys.pop()
    return None


def time_optimal_bound(word, dwell: float = 0.0, separation: float = 0.1, *,
                       junction_radius: float | None = None, segments: int = 1, levels: int = 3,
                       base_steps: int | None = None, tol: float = 1e-9,
                       max_period: float = MAX_PERIOD) -> BoundResult:
    """T*(word), or with ``junction_radius`` the best period under the blocking-zone rule.

    Parameters
    ----------
    word : str or sequence of int
        The word, e.g. ``"(x1)(y1)"``.
    dwell : float
        tau, the least time in each letter's zone (>= 0).
    separation : float
        delta, the least along-graph distance between the AGVs (> 0).
    junction_radius : float or None
        Radius of the junction zone along each edge; None for the bound without zones.
    segments : int
        Blocking zones per edge outside the junction.
    levels : int
        Number of nested grids n0, 2 n0, ... searched (>= 2 gives a convergence figure,
        >= 3 lets a linearly converging value be extrapolated).
    base_steps : int or None
        n0; default the coarsest grid (>= 10 steps per edge) holding tau, delta and the radius.
    tol : float
        Values within tol on the last two grids are reported converged.

    Returns
    -------
    BoundResult
    """
    letters = parse_word(word)
    if dwell < 0:
        raise ValueError(f"dwell tau must be >= 0, got {dwell}")
    if not 0 < separation < 1:
        raise ValueError(f"separation delta must be in (0, 1) edge lengths, got {separation}")
    if junction_radius is not None and not 0 <= junction_radius < 1:
        raise ValueError(f"junction radius must be in [0, 1) edge lengths, got {junction_radius}")
    n = len(letters)
    twice = [i for i in range(n) if letters[i] == letters[(i + 1) % n]]
    if twice:
        raise ValueError(f"word {format_word(letters)} has {format_word([letters[twice[0]]])} twice in a row "
                         "(read cyclically: the last letter is followed by the first); consecutive letters must "
                         "differ, since one stay in a zone is one docking")
    vals = [separation, dwell] + ([junction_radius] if junction_radius is not None else [])
    n0 = base_steps or base_grid(vals)
    grids = [grid_period(letters, dwell, separation, n0 * 2 ** i, junction_radius, segments, max_period)
             for i in range(max(levels, 1))]
    text = format_word(letters)
    kw = dict(word=text, dwell=dwell, separation=separation, junction_radius=junction_radius, grids=grids)

    if grids[0].steps is None:
        return BoundResult(t_star=None, degenerate=False, feasible=False, change=None, attained=False,
                           reason=f"no safe motion realizes {text} within period {max_period:g} "
                                  f"(delta = {separation:g}" +
                                  (f", junction radius {junction_radius:g})" if junction_radius is not None
                                   else ")"), **kw)
    corner = common_corner(letters)
    if corner is not None:
        g0 = [grid_period(letters, 0.0, separation, n0 * 2 ** i, junction_radius, segments, max_period)
              for i in range(2)]
        if g0[1].steps is not None and g0[1].steps <= g0[0].steps:
            # Every visit lasts >= tau and the visits of one lap are disjoint, so T >= n tau; the
            # corner motions of fixed step count come within any distance of it (h -> 0).
            inf = len(letters) * dwell
            finest = grids[-1].period
            attained = abs(finest - inf) <= tol
            return BoundResult(
                t_star=inf, degenerate=True, feasible=True, change=abs(finest - grids[-2].period)
                if len(grids) > 1 else None, attained=attained, convergence="infimum",
                reason=(f"degenerate: every letter of {text} is docked near the corner x = v{corner[0]}, "
                        f"y = v{corner[1]}, so at tau = 0 the optimum is {g0[0].steps} grid steps on every "
                        f"grid ({g0[0].period:g} at h = 1/{g0[0].n}, {g0[1].period:g} at h = 1/{g0[1].n}) "
                        f"and shrinks to 0; with tau = {dwell:g} only the dwell remains: T* = "
                        f"{len(letters)} x tau = {inf:g}, " +
                        ("attained (the grid lap holds each letter for exactly tau)" if attained else
                         f"the infimum, not attained (grid values "
                         f"{', '.join(f'{g.period:g}' for g in grids)} fall towards it; a lap must leave one "
                         "dock before reaching the other)")), **kw)
    values = [g.period for g in grids]
    value, change, how = extrapolate(values, tol)
    hs = ", ".join(f"1/{g.n}" for g in grids)
    if how == "exact":
        reason = f"converged: the same value on grids h = {hs}"
    elif how == "linear":
        reason = (f"limit of grid values {', '.join(f'{v:g}' for v in values)} (h = {hs}), which fall "
                  f"by exactly half as much at each halving of h; the limit is approached, not attained")
    elif how == "single":
        reason = f"one grid only (h = {hs}); no convergence figure"
    else:
        reason = (f"not converged: grid values {', '.join(f'{v:g}' for v in values)} (h = {hs}); grid "
                  "values are upper bounds and fall towards the optimum")
    return BoundResult(t_star=value, degenerate=False, feasible=True, change=change,
                       reason=reason, convergence=how, attained=how != "linear", **kw)


def extrapolate(values, tol: float = 1e-9):
    """The limit of grid values on nested grids h, h/2, h/4, ... and how it was obtained.

    Returns
    -------
    value : float
        The finest value if the last two agree ("exact"), the Richardson limit
        v_k - (v_{k-1} - v_k) if the last three fall linearly in h ("linear"), else the finest
        value ("not converged"; "single" for one value).
    change : float or None
        |v_k - v_{k-1}|.
    how : str
    """
    v = [float(x) for x in values]
    if len(v) < 2:
        return v[-1], None, "single"
    change = abs(v[-1] - v[-2])
    if change <= tol:
        return v[-1], change, "exact"
    if len(v) >= 3:
        c1, c2 = v[-3] - v[-2], v[-2] - v[-1]
        if c2 > 0 and abs(c1 - 2 * c2) <= tol:
            return round(v[-1] - c2, 12), change, "linear"
    return v[-1], change, "not converged"
