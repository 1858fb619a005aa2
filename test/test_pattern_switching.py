"""Pattern field: dwell, word changes from wherever the AGVs are, perturbation rejection, the hybrid state."""

import numpy as np
import pytest

from agv_graph_control.control.live_field import LiveField
from agv_graph_control.patterns.chords import (PHASE_DEPART, PHASE_DWELL, PHASE_ENTRY, PHASE_NAMES, PHASE_TRAVEL,
                                              ChordController, ChordParameters, decode_mode, encode_mode)
from agv_graph_control.patterns.pattern_field import (PatternField, debounce_events, observed_cycle,
                                                     same_cycle)
from agv_graph_control.grammar.words import WordError
from agv_graph_control.sim.batch import random_starts
from agv_graph_control.sim.semiflow import simulate
from agv_graph_control.ygraph.homeomorphism import F_inverse

# Simulated durations: what each test's checks need (measured; the runs are deterministic), plus a margin.
#: The two dwell runs show the word twice by t = 30.6 (dwell 0.5) and 35.1 (dwell 2.0, whose last
#: dwell ends at 37.1): the last two dwells and both laps are inside 42.
DWELL_DURATION = 42.0
#: After the change at t = 40 the four runs have spelled the new word twice (period 21.5) by
#: 40.1 to 40.9 time units (the first new lap ends by 19.4).
CHANGE_DURATION = 46.0
#: After the displacement at t = 50 the word is spelled twice again 40.3 time units later.
RECOVERY_DURATION = 46.0
#: Three dwells (t = 7.5, 15.0, 22.1 to 22.6) and the chords between both letters, both ways.
LYAPUNOV_DURATION = 23.0


def first_full_lap_time(events, word, after):
    """End time of the first complete lap of ``word`` (any rotation) among events after ``after``."""
    ev = [(t, k) for t, k in debounce_events(events) if t >= after]
    n = len(word.letters)
    for i in range(len(ev) - n + 1):
        if same_cycle([k for _, k in ev[i:i + n]], word):
            return ev[i + n - 1][0]
    return None


def test_mode_encoding_round_trip():
    phase = np.array([PHASE_TRAVEL, PHASE_DWELL, PHASE_DEPART, PHASE_ENTRY])
    letter = np.array([0, 5, 11, 3])
    t = np.array([0.0, 12.345678, 1.7e9, -3.5])
    p, l, t0 = decode_mode(encode_mode(phase, letter, t))
    assert (p == phase).all() and (l == letter).all()
    assert np.allclose(t0, t, atol=1e-6, rtol=0)


def test_parameters_are_validated_with_their_range():
    with pytest.raises(ValueError, match="radius .* out of range; it must be in"):
        ChordParameters(radius=1.2).validate()
    with pytest.raises(ValueError, match="dwell"):
        PatternField("(x1)(y2)", dwell=-1.0)
    with pytest.raises(ValueError, match="unknown chord parameter"):
        ChordController("(x1)(y2)", speed=3)
    with pytest.raises(ValueError, match="winding must be 0 or 1"):
        ChordController("(x1)(y2)", winding=2)


def test_chords_of_a_winding_zero_word():
    c = ChordController("(x1)(y2)(x3y2)")        # G = 5pi/3 on the arc (x3y2) -> (x1)
    assert c.winding == 0 and c.gaps.j_star == 2
    assert list(c.directions) == [-1, 1, 1]      # the chord into (x1) turns the other way
    assert c.dock_angles[2] == pytest.approx(np.pi / 2)            # corner point
    assert c.dock_angles[0] == pytest.approx(np.pi / 12)           # (x1): leading side of its zone
    assert c.base_radius[0] == c.params.return_radius


@pytest.mark.slow
def test_dwell_is_held_and_adds_to_the_period():
    periods = {}
    for dwell in (0.5, 2.0):
        fld = PatternField("(x1y2)(x2y1)", dwell=dwell)
        res = simulate(fld, [1], [0.5], [2], [0.3], DWELL_DURATION, max_step=0.02, record=True)
        cycle, periods[dwell] = observed_cycle(res.events[0])
        assert same_cycle(cycle, fld.word)
        tr = res.trajectory[0]
        phase = decode_mode(tr[:, 5].astype(np.int64))[0]
        # every dwell of the last lap lasts the dwell time (to one step)
        runs, start = [], None
        for i, ph in enumerate(phase):
            if ph == PHASE_DWELL and start is None:
                start = tr[i, 0]
            if ph != PHASE_DWELL and start is not None:
                runs.append(tr[i, 0] - start)
                start = None
        assert len(runs) >= 3
        for r in runs[-2:]:
            assert dwell - 0.03 <= r <= dwell + 0.03
    # two dockings per lap, each 1.5 longer
    assert periods[2.0] - periods[0.5] == pytest.approx(3.0, abs=0.05)


@pytest.mark.slow
def test_word_change_at_run_time_without_stop_or_collision():
    fld = PatternField("(x1)(y2)(x3y2)", dwell=0.5)
    ix, a, iy, b = random_starts(4, 11)
    first = simulate(fld, ix, a, iy, b, 40.0, max_step=0.02)
    assert not first.collided.any()
    fld = PatternField("(x1y2)(x3)(x2y1)(y3)", dwell=0.5)  # a new word: a new field
    second = simulate(fld, first.ix, first.a, first.iy, first.b, CHANGE_DURATION, max_step=0.02, t0=40.0)
    assert not second.collided.any() and second.min_separation.min() > 0.05
    for run in range(4):
        cycle, _ = observed_cycle(second.events[run])
        assert same_cycle(cycle, fld.word), cycle
        done = first_full_lap_time(second.events[run], fld.word, 40.0)
        assert done is not None and done - 40.0 < 40.0


def test_bad_word_keeps_the_current_word():
    fld = PatternField("(x1)(y2)", dwell=0.5)
    live = LiveField(fld)
    live.observe(0.0, 1, 0.5, 2, 0.3)
    mode = live.mode
    # a non-monotone word is realizable through the fins now; a double dock twice is not
    with pytest.raises(WordError, match="not realizable"):
        live.switch(PatternField("(x1y2)(y1)(x1y2)(x3)", dwell=0.5))
    assert live.field.text == "(x1)(y2)" and live.mode == mode and live.field is fld


@pytest.mark.slow
def test_perturbation_is_rejected():
    fld = PatternField("(x1)(y2)(x3)(y1)(x2)(y3)", dwell=0.5)
    res = simulate(fld, [1], [0.5], [2], [0.3], 50.0, max_step=0.02)
    cycle, period = observed_cycle(res.events[0])
    assert same_cycle(cycle, fld.word)
    # displace x mid-cycle onto y's edge, behind it (a fin): the mode stays latched
    ix, a, iy, b = res.ix.copy(), res.a.copy(), res.iy.copy(), res.b.copy()
    ix[:] = iy
    a[:] = 0.5 * b
    again = simulate(fld, ix, a, iy, b, RECOVERY_DURATION, max_step=0.02, mode=res.mode, t0=50.0)
    assert not again.collided.any() and again.min_separation.min() > 0.0
    done = first_full_lap_time(again.events[0], fld.word, 50.0)
    assert done is not None and done - 50.0 < 2.0 * period
    cycle, _ = observed_cycle(again.events[0])
    assert same_cycle(cycle, fld.word)


def test_live_interface_observe_velocity_status():
    fld = PatternField("(x1)(x3)(x2)", dwell=1.0)
    live = LiveField(fld)  # the live layer holds the mode; the field's status reads the one given
    assert fld.status(live.mode)["phase"] == "none"
    live.observe(0.0, 1, 0.4, 2, 0.2)
    st = fld.status(live.mode, 0.0, 1, 0.4, 2, 0.2)
    assert st["phase"] in PHASE_NAMES and st["target"] in ("(x1)", "(x3)", "(x2)") and st["docked"] is None
    v = live.velocity(1, 0.4, 2, 0.2)
    assert np.isfinite(v.da) and np.isfinite(v.db)
    # docked at the target with the clock running: dwell, then leave
    c = fld.controller
    k = int(np.argmin(np.abs(c.dock_angles - c.dock_angles[0])))
    from agv_graph_control.ygraph.homeomorphism import F
    ix, a, iy, b = F(1.0, c.dock_angles[k])
    live.reset()
    live.observe(5.0, ix, a, iy, b)          # first observe: travel toward the nearest letter
    live.observe(5.1, ix, a, iy, b)          # docked there: dwell starts at 5.1
    assert fld.is_docked_phase(live.mode)
    assert fld.status(live.mode, 5.6)["dwell_left"] == pytest.approx(0.5)
    live.observe(6.2, ix, a, iy, b)
    assert not fld.is_docked_phase(live.mode)
    assert fld.status(live.mode)["letter"] == (k + 1) % 3
    live.switch(PatternField("(x1y2)(x2y1)", dwell=1.0))
    assert live.mode is None and live.field.text == "(x1y2)(x2y1)"


@pytest.mark.slow
def test_lyapunov_is_monotone_along_chords_and_nan_when_docked():
    c = ChordController("(x1)(y1)")
    res = simulate(c, [3], [0.7], [1], [0.2], LYAPUNOV_DURATION, max_step=0.02, record=True)
    tr = res.trajectory[0]
    m = tr[:, 5].astype(np.int64)
    phase, letter, _ = decode_mode(m)
    V = c.lyapunov(tr[:, 1].astype(int), tr[:, 2], tr[:, 3].astype(int), tr[:, 4], m)
    assert np.isnan(V[phase == PHASE_DWELL]).all()
    same = (phase[1:] == phase[:-1]) & (letter[1:] == letter[:-1]) & np.isfinite(V[1:]) & np.isfinite(V[:-1])
    assert same.sum() > 100
    assert np.max(np.diff(V)[same]) <= 1e-9
    R, _ = F_inverse(tr[:, 1].astype(int), tr[:, 2], tr[:, 3].astype(int), tr[:, 4])
    assert np.nanmax(R) <= 1.0
