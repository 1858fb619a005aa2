"""Blocking-zone control, the industry baseline, measured: its exact grid run and its optimum.

The live controller (zones, reservations, sequencing) is
`agv_graph_control.control.blocking_zones.BlockingZoneController`, re-exported here.
:func:`simulate_blocking_zones` runs it exactly on a grid (speeds 0 or 1, every distance of
the problem on the grid, so every event is on a grid time) and checks the zone rule, the
separation and the realized word at every step. :func:`zone_optimum` is the best period any
zone controller could achieve (the bound search with the zone rule added).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from agv_graph_control.control.blocking_zones import _SYMBOL_OF, HISTORY, BlockingZoneController  # noqa: F401
from agv_graph_control.control.zone_layout import JUNCTION, ZoneLayout, _advance, _Route  # noqa: F401
from agv_graph_control.grammar.symbols import SYMBOLS, symbol_docks
from agv_graph_control.grammar.words import format_word, parse_word
from agv_graph_control.plan.cspace_grid import YGrid, steps_of
from agv_graph_control.plan.time_optimal import BoundResult, base_grid, time_optimal_bound


# ---------------------------------------------------------------------------------------------
# Exact simulation on a grid


@dataclass
class ZoneRun:
    """One exact run of the reactive blocking-zone controller.

    Attributes
    ----------
    word : str
    junction_radius : float
    steps_per_edge : int
        Grid resolution (every event is on a time multiple of 1/steps_per_edge).
    realized : bool
        The zone sequence, after the first entry into the first letter's zone, is the
        word repeated, each visit lasting at least the dwell, for ``laps`` laps.
    period : float or None
        Time between the last two entries into the first letter's zone.
    periods : list of float
        Every lap time measured.
    reason : str
    min_separation : float
        Least along-graph distance between the AGVs over the run.
    zone_conflicts : int
        Steps at which both AGVs were in one zone (0 unless the controller is wrong).
    deadlock : bool
        Nothing moved for longer than the dwell plus one time unit outside a dwell.
    visits : list of (int, float, float)
        (symbol, start, end) of every docking-zone visit.
    """

    word: str
    junction_radius: float
    steps_per_edge: int
    realized: bool
    period: float | None
    periods: list
    reason: str
    min_separation: float
    zone_conflicts: int
    deadlock: bool
    visits: list = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"word": self.word, "junction_radius": self.junction_radius,
                "steps_per_edge": self.steps_per_edge, "realized": self.realized, "period": self.period,
                "periods": self.periods, "reason": self.reason, "min_separation": self.min_separation,
                "zone_conflicts": self.zone_conflicts, "deadlock": self.deadlock}


def _sep_steps(px, py) -> int:
    (ex, kx), (ey, ky) = px, py
    if ex == ey and ex > 0:
        return abs(kx - ky)
    return kx + ky


def simulate_blocking_zones(word, dwell: float = 0.0, separation: float = 0.1, junction_radius: float = 0.1,
                            *, segments: int = 1, steps_per_edge: int | None = None, laps: int = 3,
                            start=((1, 0.5), (2, 0.5)), max_time: float | None = None) -> ZoneRun:
    """Run the reactive blocking-zone controller exactly on a grid and check what it realizes.

    Parameters
    ----------
    word : str or sequence of int
    dwell, separation, junction_radius : float
        tau, delta and the radius of J (all on the grid).
    segments : int
        Zones per edge beyond J.
    steps_per_edge : int or None
        Grid resolution n; default the coarsest grid (>= 20) holding every distance of the problem.
    laps : int
        Laps to check after the first entry into the first letter's zone.
    start : ((edge, dist), (edge, dist))
        Start positions of x and y (edge 0 = at v0).
    max_time : float or None
        Give up after this time (default: generous for the word).

    Returns
    -------
    ZoneRun
    """
    letters = parse_word(word)
    text = format_word(letters)
    dists = [separation, dwell, junction_radius, start[0][1], start[1][1]]
    n = steps_per_edge or base_grid(dists, minimum=20)
    for v, what in zip(dists, ("separation", "dwell", "junction radius", "start of x", "start of y")):
        steps_of(v, n, what)
    h = 1.0 / n
    ctrl = BlockingZoneController(letters, dwell, separation, junction_radius, segments,
                                  gate=h, margin=h, dock_tol=h / 4, tol=h / 4)
    lay = ctrl.layout
    sep_min_steps = steps_of(separation, n, "separation")
    pos = [(int(e) if d > 0 else 0, int(round(d * n))) for e, d in start]
    if _sep_steps(pos[0], pos[1]) < sep_min_steps:
        raise ValueError(f"start positions are closer than the separation {separation:g}")
    if lay.zone(pos[0][0], pos[0][1] * h) == lay.zone(pos[1][0], pos[1][1] * h):
        raise ValueError(f"start positions x = e{pos[0][0]}:{start[0][1]:g}, y = e{pos[1][0]}:{start[1][1]:g} "
                         "are in one blocking zone; a zone controller starts with the AGVs in different "
                         "zones")
    if max_time is None:
        max_time = (laps + 3) * (len(letters) * (dwell + 4.0) + 4.0)

    def dock(p):
        return p[0] if p[1] == n else 0

    def zone_of(p, q=None):
        if q is None or q == p:
            return lay.zone(p[0], p[1] * h)
        e = max(p[0], q[0])
        return lay.zone(e, max(p[1], q[1]) * h)

    visits = []  # [symbol, start, end]

    def label(t, s):
        if visits and visits[-1][0] == s:
            return
        if visits:
            visits[-1][2] = t
        visits.append([s, t, t])

    min_sep = _sep_steps(pos[0], pos[1])
    conflicts = 0
    idle_since = 0.0
    deadlock = False
    step = 0
    first = letters[0]
    while True:
        t = step * h
        label(t, _SYMBOL_OF.get((dock(pos[0]), dock(pos[1])), -1))
        entries = [vv[1] for vv in visits if vv[0] == first]
        if len(entries) >= laps + 2 or t > max_time:
            break
        ctrl.observe(t, pos[0][0], pos[0][1] * h, pos[1][0], pos[1][1] * h)
        new = []
        for v in (0, 1):
            route = ctrl.routes[v]
            if route.legs and route.stop >= h - ctrl.tol:
                e, d = _advance(route, h)
                new.append((e if d > 0 else 0, int(round(d * n))))
            else:
                new.append(pos[v])

        def safe(q):
            if _sep_steps(q[0], q[1]) < sep_min_steps:
                return False
            ex, ey = max(pos[0][0], q[0][0]), max(pos[1][0], q[1][0])
            if ex == ey and ex > 0:
                before = np.sign(pos[0][1] - pos[1][1])
                after = np.sign(q[0][1] - q[1][1])
                return before == after
            return True

        if not safe(new):
            new = [pos[0], new[1]]  # x yields
            if not safe(new):
                new = list(pos)
        if zone_of(pos[0], new[0]) == zone_of(pos[1], new[1]) or zone_of(new[0]) == zone_of(new[1]):
            conflicts += 1
        interior = _SYMBOL_OF.get((dock(pos[0]) if new[0] == pos[0] else 0,
                                   dock(pos[1]) if new[1] == pos[1] else 0), -1)
        label(t, interior)
        moved = new != pos
        dwelling = ctrl.phase is not None and ctrl.phase >= 0 and \
            ctrl._symbol == letters[ctrl.phase] and t - ctrl.t_enter < dwell
        if moved or dwelling:
            idle_since = t + h
        elif t + h - idle_since > dwell + 1.0:
            deadlock = True
            break
        pos = new
        min_sep = min(min_sep, _sep_steps(pos[0], pos[1]))
        step += 1
    visits[-1][2] = step * h
    docked = [(int(s), float(a), float(b)) for s, a, b in visits if s >= 0]
    return _judge(text, letters, junction_radius, n, dwell, laps, docked, min_sep * h, conflicts,
                  deadlock, ctrl)


def _judge(text, letters, radius, n, dwell, laps, docked, min_sep, conflicts, deadlock, ctrl) -> ZoneRun:
    """Check the zone visits against the word and measure the lap times."""
    kw = dict(word=text, junction_radius=radius, steps_per_edge=n, min_separation=min_sep,
              zone_conflicts=conflicts, deadlock=deadlock, visits=docked)
    h = 1.0 / n
    first = [i for i, (s, _, _) in enumerate(docked) if s == letters[0]]
    if deadlock:
        where = f" after {docked[-1][2]:g} time units" if docked else ""
        return ZoneRun(realized=False, period=None, periods=[], reason=f"deadlock{where}", **kw)
    if len(first) < 2:
        return ZoneRun(realized=False, period=None, periods=[],
                       reason=f"never completed a lap of {text}", **kw)
    seq = docked[first[0]:first[-1]]
    nl = len(letters)
    for j, (s, a, b) in enumerate(seq):
        if s != letters[j % nl]:
            return ZoneRun(realized=False, period=None, periods=[],
                           reason=f"touched {SYMBOLS[s]} at t = {a:g} where {SYMBOLS[letters[j % nl]]} was "
                                  "due", **kw)
        if b - a < dwell - h / 4:
            return ZoneRun(realized=False, period=None, periods=[],
                           reason=f"stayed {b - a:g} < tau = {dwell:g} in {SYMBOLS[s]} at t = {a:g}", **kw)
    times = [docked[i][1] for i in first]
    periods = [round(b - a, 12) for a, b in zip(times, times[1:])]
    realized = len(periods) >= laps
    reason = (f"realized {len(periods)} laps; zone visits in word order, each >= tau" if realized else
              f"only {len(periods)} of {laps} laps within the time limit")
    return ZoneRun(realized=realized, period=periods[-1], periods=periods, reason=reason, **kw)


def zone_optimum(word, dwell: float = 0.0, separation: float = 0.1, junction_radius: float = 0.1,
                 **kwargs) -> BoundResult:
    """The best period any blocking-zone controller could achieve: T* with the zone rule added."""
    return time_optimal_bound(word, dwell, separation, junction_radius=junction_radius, **kwargs)
