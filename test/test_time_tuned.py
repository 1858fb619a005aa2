"""The time-tuned pattern field: period near T*, the word realized safely from anywhere, recovery.

T* values (tau = 0.5, delta = 0.1) are those of ``docs/benchmarks.md`` (the exact search of
``plan.time_optimal``): every one here is attained on the grids 1/10..1/40 except
(x1)(y2)(y1)(x2), whose T* = 6 is a limit (6.05 on the grid 1/40 the field tracks).
"""

from __future__ import annotations

import numpy as np
import pytest

from agv_graph_control.control.live_field import LiveField
from agv_graph_control.patterns.pattern_field import PatternField, debounce_events, observed_cycle, same_cycle
from agv_graph_control.grammar.symbols import docked_symbol
from agv_graph_control.patterns.lap_refinement import SWAP
from agv_graph_control.patterns.time_tuned import CAPTURE, ReferenceLap, TimeTunedField, _decode, _encode
from agv_graph_control.grammar.words import WordError
from agv_graph_control.baselines.pattern_period import travel
from agv_graph_control.sim.batch import random_starts
from agv_graph_control.sim.semiflow import simulate
from agv_graph_control.ygraph.configuration import separation

TAU, DELTA = 0.5, 0.1

WORDS = [
    # word, T*, what it covers
    ("(x1)(y1)", 5.2),                                # hand-over, length 2, winding 0
    ("(x1y2)(x2y1)", 5.4),                            # swap, winding 1
    pytest.param("(x2y3)(x3y1)(x1y2)", 7.8, marks=pytest.mark.extended),  # length 3, clockwise
    ("(x1)(y2)(y1)(x2)", 6.0),                        # length 4, T* a limit
    pytest.param("(x1)(y2)(x3)(y1)(x2)", 7.5, marks=pytest.mark.extended),  # length 5, alternating
    pytest.param("(y3)(x2)(y1)(x3)(y2)(x1)", 7.5, marks=pytest.mark.extended),  # length 6, clockwise alternating
    ("(x1)(x1y2)(y2)(x3y2)(x3)(x3y1)(y1)(x2y1)(x2)(x2y3)(y3)(x1y3)", 15.0),  # all twelve letters
]


def _on_lap(fld):
    r = fld.reference
    return [r.frame_x[0]], [r.p0x[0]], [r.frame_y[0]], [r.p0y[0]]


def _last_lap(res, n):
    ev = debounce_events(res.events[0])
    last = ev[-(2 * n + 1):]
    return [k for _, k in last[-n:]], [k for _, k in last[1:n + 1]], last[-n - 1][0], last[-1][0]


@pytest.mark.slow
@pytest.mark.parametrize("word, t_star", WORDS)
def test_period_within_one_percent_of_t_star_at_true_speed(word, t_star):
    fld = TimeTunedField(word, TAU, DELTA)
    n = len(fld.word.letters)
    res = simulate(fld, *_on_lap(fld), 2 * fld.period + 1.0, record=True)
    assert not res.collided[0]
    cycle, before, t0, t1 = _last_lap(res, n)
    assert same_cycle(cycle, fld.word) and before == cycle
    period = t1 - t0
    # full speed on the lap (no margin), exact pause releases, the refined lap where T* is a limit
    assert t_star - 1e-9 <= period <= 1.01 * t_star, period
    assert period == pytest.approx(fld.period, abs=1e-9)
    # the measured lap: every speed <= 1, separation >= delta, the whole lap in the tracking mode
    tr = res.trajectory[0]
    lap = tr[(tr[:, 0] >= t0) & (tr[:, 0] <= t1)]
    t, ix, a, iy, b, mode = lap.T
    ix, iy = ix.astype(int), iy.astype(int)
    dt = np.diff(t)
    move = np.maximum(travel(ix[:-1], a[:-1], ix[1:], a[1:]), travel(iy[:-1], b[:-1], iy[1:], b[1:]))
    ok = dt > 1e-9
    assert np.all(move[ok] / dt[ok] <= 1.0 + 1e-9)
    assert separation(ix, a, iy, b).min() >= DELTA - 1e-9
    assert np.all(mode < 0)


@pytest.mark.slow
def test_each_zone_is_held_for_the_dwell():
    fld = TimeTunedField("(x1)(y2)(x2)", TAU, DELTA)
    res = simulate(fld, *_on_lap(fld), 2 * fld.period, record=True)
    tr = res.trajectory[0]
    sym = docked_symbol(tr[:, 1].astype(int), tr[:, 2], tr[:, 3].astype(int), tr[:, 4])
    starts = np.flatnonzero(np.diff(sym) != 0) + 1
    runs = np.split(np.arange(len(sym)), starts)
    held = [(int(sym[r[0]]), tr[r[-1], 0] - tr[r[0], 0]) for r in runs[1:-1] if sym[r[0]] >= 0]
    assert {k for k, _ in held} == set(fld.word.letters)
    # each visit lasts tau / (1 - eps) on the lap; the rows are at most one step (0.02) apart
    assert min(d for _, d in held) >= TAU - 0.02


@pytest.mark.slow
@pytest.mark.parametrize("word", ["(x1)(y1)", pytest.param("(x1y2)(x2y1)", marks=pytest.mark.extended),
                                  "(x1)(y2)(x3)(y1)(x2)(y3)"])
def test_word_realized_from_random_starts_including_fins(word):
    fld = TimeTunedField(word, TAU, DELTA)
    starts = random_starts(4, seed=7)
    res = simulate(fld, *starts, 35.0)
    assert not res.collided.any()
    # never closer than the start, nor than delta - tube while tracking
    assert np.all(res.min_separation >= np.minimum(separation(*starts), DELTA - fld.tube) - 1e-9)
    for run in range(4):
        cycle, period = observed_cycle(res.events[run])
        assert same_cycle(cycle, fld.word), (run, cycle)
        # settled on the time-tuned lap, not the chord controller's
        assert res.mode[run] < 0
        assert period == pytest.approx(fld.period, abs=0.05)


@pytest.mark.slow
def test_recovery_after_a_displacement():
    fld = TimeTunedField("(x1)(y2)(x2)", TAU, DELTA)
    res = simulate(fld, *_on_lap(fld), 7.0)
    period = fld.period
    # push x 0.3 toward v0 (far outside the tube): the chords take over, then the lap again
    a = np.clip(res.a - 0.3, 0.0, 1.0)
    pushed = simulate(fld, res.ix, a, res.iy, res.b, 40.0, mode=res.mode, t0=float(res.t[0]))
    assert not pushed.collided.any()
    cycle, lap = observed_cycle(pushed.events[0])
    assert same_cycle(cycle, fld.word)
    assert pushed.mode[0] < 0 and lap == pytest.approx(period, abs=0.05)


def test_reference_lap_segments_and_mode_encoding():
    fld = TimeTunedField("(x1)(y1)", TAU, DELTA)
    r = fld.reference
    assert isinstance(r, ReferenceLap) and r.n == 40
    assert r.period == pytest.approx(5.2)
    assert np.all(r.length > 0) and set(np.unique(np.r_[r.vx, r.vy])) <= {-1.0, 0.0, 1.0}
    # consecutive segments join: each ends where the next starts
    end_x = r.p0x + r.vx * r.length
    assert np.allclose(np.roll(r.p0x, -1), np.where(end_x < 1e-12, np.roll(r.p0x, -1), end_x))
    j = np.array([0, 3, r.size - 1])
    ticks = np.array([-1, CAPTURE, 123456])
    m = _encode(j, ticks, r.size)
    assert np.all(m < 0)
    jj, tt = _decode(m, r.size)
    assert np.array_equal(jj, j) and np.array_equal(tt, ticks)


@pytest.mark.slow
@pytest.mark.parametrize("word, n_letters", [("(x1)(y2)", 2), ("(x1)(x1y2)(y2)", 3)])
def test_degenerate_word_holds_the_corner_for_the_dwell(word, n_letters):
    # formerly the chord controller ran these words (lap 5.42 for (x1)(y2)); now the corner lap
    fld = TimeTunedField(word, TAU, DELTA)
    assert fld.degenerate and fld.period == pytest.approx(n_letters * (TAU + SWAP))
    res = simulate(fld, [1], [0.5], [2], [0.5], 30.0, record=True)
    cycle, lap = observed_cycle(res.events[0])
    assert same_cycle(cycle, fld.word) and res.mode[0] < 0
    # the lap is the dwell itself plus one swap per letter, against T* = n tau (an infimum)
    assert lap == pytest.approx(n_letters * (TAU + SWAP), abs=1e-9)
    tr = res.trajectory[0]
    t, ix, a, iy, b = tr[:, 0], tr[:, 1].astype(int), tr[:, 2], tr[:, 3].astype(int), tr[:, 4]
    dt = np.diff(t)
    move = np.maximum(travel(ix[:-1], a[:-1], ix[1:], a[1:]), travel(iy[:-1], b[:-1], iy[1:], b[1:]))
    ok = dt > 1e-9
    # (1e-6: an AGV reaching its dock is snapped onto it, up to 1e-9, at the end of a short step)
    assert (move[ok] / dt[ok]).max() <= 1.0 + 1e-6
    assert res.lyapunov_increases[0] == 0 and not res.collided[0]


def test_bad_input_is_refused_with_what_would_be_right():
    with pytest.raises(WordError):
        TimeTunedField("(x1)(x3)(x2)(y1)(y1)", TAU, DELTA)
    with pytest.raises(ValueError, match="separation delta = 0.123 is not a multiple"):
        TimeTunedField("(x1)(y1)", TAU, 0.123)
    with pytest.raises(ValueError, match="tube"):
        TimeTunedField("(x1)(y1)", TAU, DELTA, tube=0.12)
    with pytest.raises(ValueError, match="tuning"):
        PatternField("(x1)(y1)", 0.5, tuning="fastest")


@pytest.mark.slow
def test_pattern_field_option_live_interface_and_word_change():
    fld = PatternField("(x1)(y1)", dwell=TAU, tuning="time_optimal", separation=DELTA)
    assert fld.controller.name == "time_tuned"
    r = fld.controller.reference
    ix, a, iy, b = r.frame_x[0], r.p0x[0], r.frame_y[0], r.p0y[0]
    live = LiveField(fld)  # the live layer holds the mode
    live.observe(0.0, ix, a, iy, b)
    assert int(live.mode) < 0
    v = live.velocity(ix, a, iy, b)
    assert max(abs(float(v.da)), abs(float(v.db))) <= 1.0
    st = fld.status(live.mode, 0.0, ix, a, iy, b)
    assert st["phase"] in ("track", "pause") and st["word"] == "(x1)(y1)"
    assert fld.is_docked_phase(live.mode) == bool(r.docked[0])
    # a run through PatternField (guards delegated) has the same lap as the field itself
    res = simulate(fld, [ix], [a], [iy], [b], 2 * fld.controller.period + 1.0)
    cycle, lap = observed_cycle(res.events[0])
    assert same_cycle(cycle, fld.word) and lap == pytest.approx(fld.controller.period, abs=0.05)
    # a new word: a new field, switched to by the live layer (the one way a word changes)
    live.switch(PatternField("(x1y2)(x2y1)", dwell=TAU, tuning=fld.tuning, separation=fld.separation))
    fld = live.field
    assert live.mode is None
    assert fld.tuning == "time_optimal" and fld.controller.reference.period == pytest.approx(5.4)
    live.switch(fld.with_dwell(1.0), keep_mode=True)
    fld = live.field
    assert fld.controller.dwell == 1.0 and fld.controller.reference.period > 5.4
