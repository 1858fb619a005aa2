"""The period of a pattern field's limit cycle, at the speed limit of the bound T*.

A field on the configuration space fixes the *path* of the pair; the time it
takes along it depends on the field's speed. The bound T* allows each AGV 1
edge length per time unit. The fastest retiming of a path that keeps the
dwell holds is: every dwell hold as simulated (the pattern pauses there for
tau), every other piece at full speed, so a piece costs the larger of the two
AGVs' travels (the L-infinity length in (|x|, |y|), an AGV passing v0 travelling
|x| in plus |x| out). This is the period of the same field scaled in time by a
positive factor (same orbits, same docking sequence, same separations),
which is the "speed scaling near the cycle" tuning pushed to its limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class PatternPeriod:
    """The measured lap of a pattern field.

    Attributes
    ----------
    word : str
    realized : bool
        The last laps docked exactly the word (up to rotation).
    period_sim : float or None
        Lap time with the field's own speeds.
    period : float or None
        Lap time retimed to the speed limit 1 (dwell holds kept).
    dwell_time : float or None
        Time of the lap spent in dwell holds.
    max_speed : float or None
        Largest AGV speed of the field on the lap (its own time scale).
    min_separation : float
        Least along-graph separation of the whole run.
    reason : str
    parameters : dict
        The chord parameters that differ from the defaults.
    """

    word: str
    realized: bool
    period_sim: float | None
    period: float | None
    dwell_time: float | None
    max_speed: float | None
    min_separation: float
    reason: str
    parameters: dict = None

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def travel(ix0, a0, ix1, a1):
    """Along-graph distance between consecutive samples of one AGV (through v0 when the edge changes)."""
    same = (ix0 == ix1) | (ix0 == 0) | (ix1 == 0)
    return np.where(same, np.abs(a1 - a0), a0 + a1)


def retimed_lap(trajectory, t0: float, t1: float, in_dwell):
    """Lap time of trajectory rows (t, ix, a, iy, b, mode) on [t0, t1] retimed to speed 1.

    Parameters
    ----------
    trajectory : ndarray (m, 6)
    t0, t1 : float
        Start and end of the lap (sample times).
    in_dwell : callable
        ``in_dwell(mode_array) -> bool array``: the samples whose step is a dwell hold.

    Returns
    -------
    period, dwell_time, max_speed : float
    """
    tr = np.asarray(trajectory, float)
    sel = (tr[:, 0] >= t0 - 1e-12) & (tr[:, 0] <= t1 + 1e-12)
    seg = tr[sel]
    t, ix, a, iy, b, mode = seg.T
    dt = np.diff(t)
    dx = travel(ix[:-1], a[:-1], ix[1:], a[1:])
    dy = travel(iy[:-1], b[:-1], iy[1:], b[1:])
    hold = np.asarray(in_dwell(mode[:-1].astype(np.int64)), bool)
    move = np.maximum(dx, dy)
    period = float(np.sum(np.where(hold, np.maximum(dt, move), move)))
    with np.errstate(divide="ignore", invalid="ignore"):
        speed = np.where(dt > 0, move / dt, 0.0)
    return period, float(np.sum(dt[hold])), float(np.max(speed, initial=0.0))


def pattern_period(word, dwell: float, *, duration: float | None = None, start=((1, 0.5), (2, 0.5)),
                   max_step: float = 0.02, parameters: dict | None = None) -> PatternPeriod:
    """Simulate the pattern field of a word and measure its lap at the speed limit 1.

    Parameters
    ----------
    word : str
        A monotone word.
    dwell : float
        tau, the hold at each dock.
    duration : float or None
        Simulated time (default: long enough for the cycle to settle and repeat).
    start : ((edge, dist), (edge, dist))
    max_step : float
        Largest integration step.
    parameters : dict or None
        Chord parameters to change from their defaults (``patterns.chords.ChordParameters``).

    Returns
    -------
    PatternPeriod
    """
    from agv_graph_control.patterns.chords import PHASE_DWELL, ChordParameters, decode_mode
    from agv_graph_control.patterns.pattern_field import PatternField, debounce_events, same_cycle
    from agv_graph_control.grammar.words import parse_monotone
    from agv_graph_control.sim.semiflow import simulate

    w = parse_monotone(word)
    parameters = dict(parameters or {})
    fld = PatternField(w, dwell=dwell,
                       parameters=ChordParameters(**{**ChordParameters().as_dict(), **parameters}))
    if duration is None:
        duration = 40.0 + 4.0 * len(w) * (dwell + 3.0)
    (ex, a), (ey, b) = start
    res = simulate(fld, ex, a, ey, b, duration, record=True, max_step=max_step)
    events = debounce_events(res.events[0])
    sep = float(res.min_separation[0])
    n = len(w)
    if bool(res.collided[0]) or len(events) < 3 * n + 1:
        return PatternPeriod(w.text, False, None, None, None, None, sep,
                             "collided" if res.collided[0] else
                             f"only {len(events)} docking events in {duration:g} time units", parameters)
    last = events[-(2 * n + 1):]
    cycle = [k for _, k in last[-n:]]
    repeated = [k for _, k in last[1:n + 1]] == cycle
    if not (repeated and same_cycle(cycle, w)):
        return PatternPeriod(w.text, False, None, None, None, None, sep,
                             f"the last laps docked {cycle}, not the word", parameters)
    t0, t1 = last[-n - 1][0], last[-1][0]
    period, hold, vmax = retimed_lap(res.trajectory[0], t0, t1,
                                     lambda m: decode_mode(m)[0] == PHASE_DWELL)
    return PatternPeriod(w.text, True, t1 - t0, period, hold, vmax, sep,
                         f"lap of {n} dockings, retimed to speed 1 with the dwell holds kept", parameters)


def tuned_pattern_period(word, dwell: float, separation: float, radii=None, **kwargs) -> PatternPeriod:
    """The fastest safe pattern lap over chord travel radii (the chord shape tuned per word).

    The chords' travel radius R bounds the separation from below on D (sep = |x| + |y| >=
    max(|x|, |y|) = R), so radii below ``separation`` are not tried. Candidates: the default
    chord parameters, then travel radius 0.3 and ``separation`` (both for the chords and the
    return chord of a winding 0 word). The fastest candidate that realizes the word with
    separation >= delta is returned; its ``reason`` lists what the others gave.
    """
    from agv_graph_control.patterns.chords import ChordParameters

    default = ChordParameters().radius
    radii = radii if radii is not None else sorted({default, 0.3, separation}, reverse=True)
    tried, best = [], None
    for r in radii:
        if r < separation:
            continue
        params = {} if r == default else {"radius": r, "return_radius": min(r, ChordParameters().return_radius)
                                          if r > ChordParameters().return_radius else r}
        try:
            res = pattern_period(word, dwell, parameters=params, **kwargs)
        except ValueError as exc:  # a radius the chord controller refuses
            tried.append(f"radius {r:g}: refused ({exc})")
            continue
        ok = res.realized and res.min_separation >= separation - 1e-9
        tried.append(f"radius {r:g}: " + (f"{res.period:.3f}" if ok else
                                         res.reason if not res.realized else
                                         f"separation {res.min_separation:.3f} < {separation:g}"))
        if ok and (best is None or res.period < best.period):
            best = res
    summary = "; ".join(tried)
    if best is None:
        return PatternPeriod(str(word), False, None, None, None, None, float("nan"),
                             f"no chord radius realized the word safely ({summary})", {})
    best.reason = f"{best.reason}; chord travel radius tried: {summary}"
    return best


@dataclass
class TunedLap:
    """The measured lap of the time-tuned pattern field, at the field's own speeds (no retiming).

    Attributes
    ----------
    word : str
    realized : bool
        The last laps docked exactly the word (up to rotation).
    period : float or None
        Lap time as simulated.
    max_speed : float or None
        Largest AGV speed on the lap (along the graph, per time unit).
    lap_separation : float or None
        Least along-graph separation on the lap.
    min_separation : float
        Least separation of the whole run (from the start).
    dwell_time : float or None
        Time of the lap in pauses (both AGVs holding a dwell).
    tracking : bool
        The whole lap ran in the tracking mode (on the reference lap), not the chord fallback.
    grid_lap : float or None
        T_n, the T* search's optimal lap on its grid at full speed (None for a degenerate word).
    reference_lap : float or None
        The lap the field tracks: T_n retimed off the grid (``patterns.lap_refinement``), or the
        corner lap of a degenerate word.
    margin : float
        eps: the reference is traced at (1 - eps) of full speed.
    steps_per_edge : int or None
        n of the reference grid.
    lyapunov_increases : int
        Steps of the run where the field's Lyapunov function rose by more than 1e-9.
    recovery : float or None
        Time from a displacement of x (0.3 toward v0, from the settled lap, off the lap: see
        :func:`displacement_start`) until the pair is back on the lap for good (tracking, error <=
        :data:`RECOVERED`); None if not measured or not back.
    recovery_separation : float or None
        Least separation of the displaced run.
    reason : str
    """

    word: str
    realized: bool
    period: float | None
    max_speed: float | None
    lap_separation: float | None
    min_separation: float
    dwell_time: float | None
    tracking: bool
    grid_lap: float | None
    margin: float
    steps_per_edge: int | None
    reason: str
    reference_lap: float | None = None
    lyapunov_increases: int = 0
    recovery: float | None = None
    recovery_separation: float | None = None

    def as_dict(self) -> dict:
        return dict(self.__dict__)


#: Tracking error below which a displaced pair counts as back on the lap (1e-3 of delta = 0.1).
RECOVERED = 1e-4

#: Displacement of x (toward v0) for the recovery time.
DISPLACEMENT = 0.3


def displacement_start(ctrl, rows, separation: float):
    """The lap sample to displace for :func:`recovery_time`: x farthest from v0 whose displaced
    configuration is off the lap (farther than the tube from every point of it) and at least delta / 2
    from y; None if there is none."""
    t, ix, a, iy, b, mode = np.asarray(rows, float).T
    ix, iy = ix.astype(np.int64), iy.astype(np.int64)
    a2 = np.maximum(a - DISPLACEMENT, 0.0)
    _, err = ctrl.reference.nearest(ix, a2, iy, b)
    from agv_graph_control.ygraph.configuration import separation as sep_of

    ok = (ix > 0) & (a >= DISPLACEMENT) & (err > ctrl.tube) & (sep_of(ix, a2, iy, b) >= 0.5 * separation)
    if not ok.any():
        return None
    return rows[int(np.argmax(np.where(ok, a, -1.0)))]


def recovery_time(fld, state, duration: float, max_step: float = 0.02):
    """Displace x by :data:`DISPLACEMENT` toward v0 from ``state`` and time its return to the lap.

    Parameters
    ----------
    fld : PatternField
        A time-tuned pattern field.
    state : sequence
        (t, ix, a, iy, b, mode): a trajectory row on the lap, x at least :data:`DISPLACEMENT` from v0.
    duration : float

    Returns
    -------
    recovery : float or None
        Time after which every sample is in the tracking mode with error <= :data:`RECOVERED`
        (None if the run does not end so).
    min_separation : float
    collided : bool
    """
    from agv_graph_control.sim.semiflow import simulate

    ctrl = fld.controller
    t0, ix, a, iy, b, mode = state
    a = max(0.0, a - DISPLACEMENT)
    # the switching law sees the displaced pair first (as a live system's next observe does)
    mode = np.asarray(fld.update_mode(float(t0), np.array([int(mode)]), np.array([int(ix)]), np.array([a]),
                                      np.array([int(iy)]), np.array([b])), np.int64).ravel()
    out = simulate(fld, [int(ix)], [a], [int(iy)], [b], duration, mode=mode, t0=float(t0), record=True,
                   max_step=max_step)
    tr = out.trajectory[0]
    t, tix, ta, tiy, tb, tm = tr.T
    err = np.asarray(ctrl.tracking_error(tix.astype(np.int64), ta, tiy.astype(np.int64), tb, tm.astype(np.int64)),
                     float)
    bad = ~(np.isfinite(err) & (err <= RECOVERED))
    if bad[-1]:
        return None, float(out.min_separation[0]), bool(out.collided[0])
    last_bad = np.flatnonzero(bad)
    back = t[last_bad[-1] + 1] if last_bad.size else t[0]
    return float(back - t0), float(out.min_separation[0]), bool(out.collided[0])


def time_tuned_period(word, dwell: float, separation: float = 0.1, *, duration: float | None = None,
                      start=((1, 0.5), (2, 0.5)), max_step: float = 0.02, recovery: bool = True) -> TunedLap:
    """Simulate the time-tuned pattern field of a word and measure its settled lap at its own speeds.

    The run starts at ``start`` (not on the reference lap): the chord controller brings the pair to
    the lap, the tracking mode then runs it. A run that has not settled on the lap after
    ``duration`` is repeated once four times as long.

    Parameters
    ----------
    word : str
        A monotone word.
    dwell, separation : float
        tau and delta (the reference lap's).
    duration : float or None
        Simulated time (default: 20 plus three laps).
    start : ((edge, dist), (edge, dist))
    max_step : float
        Largest integration step.
    recovery : bool
        Also measure the recovery time from a displacement (:func:`recovery_time`).

    Returns
    -------
    TunedLap
    """
    from agv_graph_control.patterns.pattern_field import PatternField, debounce_events, same_cycle
    from agv_graph_control.grammar.words import parse_monotone
    from agv_graph_control.sim.semiflow import simulate
    from agv_graph_control.ygraph.configuration import separation as sep_of

    w = parse_monotone(word)
    fld = PatternField(w, dwell=dwell, tuning="time_optimal", separation=separation)
    ctrl = fld.controller
    ref = ctrl.reference
    n = len(w)
    lap = ctrl.period
    if duration is None:
        duration = 20.0 + 3.0 * lap
    (ex, a), (ey, b) = start
    common = dict(word=w.text, margin=ctrl.margin, grid_lap=ctrl.grid_period, reference_lap=ref.period,
                  steps_per_edge=ref.n or None)
    for attempt in range(2):
        res = simulate(fld, ex, a, ey, b, duration, record=True, max_step=max_step)
        events = debounce_events(res.events[0])
        settled = len(events) >= 3 * n + 1 and not res.collided[0] and res.mode[0] < 0
        if settled or attempt:
            break
        duration *= 4.0
    sep = float(res.min_separation[0])
    common.update(min_separation=sep, lyapunov_increases=int(res.lyapunov_increases[0]))
    if bool(res.collided[0]) or len(events) < 3 * n + 1:
        return TunedLap(realized=False, period=None, max_speed=None, lap_separation=None, dwell_time=None,
                        tracking=False, reason="collided" if res.collided[0] else
                        f"only {len(events)} docking events in {duration:g} time units", **common)
    last = events[-(2 * n + 1):]
    cycle = [k for _, k in last[-n:]]
    if not ([k for _, k in last[1:n + 1]] == cycle and same_cycle(cycle, w)):
        return TunedLap(realized=False, period=None, max_speed=None, lap_separation=None, dwell_time=None,
                        tracking=False, reason=f"the last laps docked {cycle}, not the word", **common)
    t0, t1 = last[-n - 1][0], last[-1][0]
    tr = res.trajectory[0]
    seg = tr[(tr[:, 0] >= t0 - 1e-12) & (tr[:, 0] <= t1 + 1e-12)]
    t, ix, a, iy, b, mode = seg.T
    ix, iy, mode = ix.astype(np.int64), iy.astype(np.int64), mode.astype(np.int64)
    dt = np.diff(t)
    move = np.maximum(travel(ix[:-1], a[:-1], ix[1:], a[1:]), travel(iy[:-1], b[:-1], iy[1:], b[1:]))
    with np.errstate(divide="ignore", invalid="ignore"):
        speed = np.where(dt > 1e-12, move / dt, 0.0)
    tracking = bool(np.all(ctrl.is_tracking(mode)))
    dwell_time = float(np.sum(dt[np.asarray(ctrl.in_pause(mode[:-1]), bool)]))
    if ctrl.degenerate:
        how = f"the corner lap of a degenerate word ({ref.period:g}: each dock held tau, moves of a swap)"
    else:
        how = (f"tracking the time-optimal lap of grid h = 1/{ref.n} (T_n = {ctrl.grid_period:g}"
               + (f", retimed off the grid to {ref.period:g}" if ref.period < ctrl.grid_period - 1e-9 else "")
               + f") at {1 - ctrl.margin:g} of full speed")
    if not tracking:
        how = "chord controller (the pair did not settle on the time-optimal lap)"
    rec = rec_sep = None
    if recovery and tracking:
        row = displacement_start(ctrl, seg, separation)
        if row is not None:
            rec, rec_sep, collided = recovery_time(fld, row, 10.0 + 2.0 * lap, max_step)
            if collided:
                rec = None
    return TunedLap(realized=True, period=float(t1 - t0), max_speed=float(np.max(speed, initial=0.0)),
                    lap_separation=float(np.min(sep_of(ix, a, iy, b))), dwell_time=dwell_time,
                    tracking=tracking, recovery=rec, recovery_separation=rec_sep,
                    reason=f"lap of {n} dockings at the field's own speeds; {how}", **common)
