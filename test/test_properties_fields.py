"""The fields' theorems as properties on random inputs (hypothesis), at every field's default step.

* Circulating-flow theorem (1) (MATH.md 5.2 "Nonsingular"): the field never vanishes;
  its sup-norm is at least max(|x|, |y|).
* The semiflow lemmas (paper, Appendix A, lem_Semiflow and lem_Semiflow2, as read in
  MATH.md sections 3 and 9): across every branch line the corrected push-forward moves
  the AGV at v0 in on one cell and out on the other at the same speed (E5/E6 broke this),
  the other AGV's speed agrees on both cells, the fin sheet points in, and the vertex
  rule leaves on the outgoing cell's edge at that speed; for the pattern (chord),
  tuned-cycle and time-tuned fields.
* Lyapunov functions never rise along orbits of the integrator at its default step:
  Phi of the circulating flow (MATH.md 5.2), the navigation function (MATH.md 6.2, the
  corrected fin extension of E12), the chord funnel Psi_j (E9), V = |R/f - 1| of the
  tuned cycle (MATH.md 4), the time-tuned field in its chord modes, and the edge point
  fields of one AGV (MATH.md 8, with E14-E16).
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from agv_graph_control.patterns.chords import (PHASE_DEPART, PHASE_PLUNGE, PHASE_TRAVEL, ChordController,
                                              ChordParameters, encode_mode)
from agv_graph_control.patterns.pattern_field import PatternField
from agv_graph_control.patterns.time_tuned import TimeTunedField
from agv_graph_control.patterns.tuned_cycle import word_cycle
from agv_graph_control.grammar.words import format_word
from agv_graph_control.sim.batch import random_starts
from agv_graph_control.sim.navigation_batch import run_navigation
from agv_graph_control.sim.semiflow import simulate
from agv_graph_control.single.random_cases import check_random_cases
from agv_graph_control.ygraph.circulating_flow import CirculatingFlow
from agv_graph_control.ygraph.configuration import VERTEX_TOL
from agv_graph_control.ygraph.navigation import NavigationField

from test_properties_grammar import monotone_words

FLOW = CirculatingFlow()
SEEDS = st.integers(0, 10 ** 6)


# -- the circulating field never vanishes ---------------------------------------------------------

@settings(max_examples=100, deadline=None)
@given(st.integers(0, 3), st.floats(0.0, 1.0), st.integers(0, 3), st.floats(0.0, 1.0), st.sampled_from([-1, 1]))
def test_circulating_field_never_vanishes(ix, a, iy, b, side):
    """Circulating-flow theorem (1), MATH.md 5.2: |X|_inf >= max(|x|, |y|) > 0 on C, on both pieces."""
    ix, a = (0, 0.0) if ix == 0 or a < VERTEX_TOL else (ix, a)  # what normalize snaps to v0
    iy, b = (0, 0.0) if iy == 0 or b < VERTEX_TOL else (iy, b)
    if (ix == 0 and iy == 0) or (ix == iy and a == b):
        return  # the collision set is not in C
    if ix == 0 and iy != 0:
        side = -1  # x at v0 lies on the |x| < |y| piece
    elif iy == 0:
        side = 1
    elif a != b:
        side = 1 if a > b else -1
    v = FLOW.velocity(ix, a, iy, b, side=side)
    speed = max(abs(float(v.da)), abs(float(v.db)))
    assert speed > 0 and speed >= max(a, b) * (1 - 1e-12)


# -- the semiflow lemmas at branch lines ----------------------------------------------------------

def _sheets(fld, mode, who, edge, s, eps=1e-12):
    """The field on the three sheets of the branch line "``who`` at v0, the other AGV at e_edge:s"."""
    out = {}
    for i in (1, 2, 3):
        cfg = (i, eps, edge, s) if who == "x" else (edge, s, i, eps)
        v = fld.velocity(*cfg, mode=np.int64(mode))
        mine, other = (v.da, v.db) if who == "x" else (v.db, v.da)
        out[i] = (float(mine), float(other))
    cfg = (0, 0.0, edge, s) if who == "x" else (edge, s, 0, 0.0)
    v = fld.velocity(*cfg, mode=np.int64(mode))
    vertex = (float(v.da), int(v.exit_x), float(v.db)) if who == "x" else (float(v.db), int(v.exit_y), float(v.da))
    return out, vertex


def check_semiflow_lemma(fld, mode, who, edge, s):
    sheets, (speed0, exit_edge, other0) = _sheets(fld, mode, who, edge, s)
    cells = [i for i in (1, 2, 3) if i != edge]
    (v1, o1), (v2, o2) = sheets[cells[0]], sheets[cells[1]]
    scale = max(abs(v1), abs(v2), 1e-12)
    # lem_Semiflow (2) on D: the AGV at v0 comes in on one cell and leaves on the other at the same speed
    assert abs(abs(v1) - abs(v2)) <= 1e-6 * scale + 1e-9
    assert v1 * v2 <= 1e-12
    # lem_Semiflow2 (2): the other AGV's speed is the same on both cells
    assert abs(o1 - o2) <= 1e-6 * max(abs(o1), 1.0)
    # lem_Semiflow (3): the fin sheet points in, so there is a single outgoing sheet
    zero = 1e-8  # speeds of order eps are 0 on the line itself
    assert sheets[edge][0] <= zero
    out = [i for i in cells if sheets[i][0] > zero]
    if out:
        assert exit_edge == out[0]
        assert abs(speed0 - sheets[out[0]][0]) <= 1e-6 * scale + 1e-9
        assert abs(other0 - sheets[out[0]][1]) <= 1e-6 * max(abs(other0), 1.0)
    else:
        assert speed0 <= zero  # the AGV at v0 waits there


branch_points = st.tuples(st.sampled_from(["x", "y"]), st.integers(1, 3), st.floats(0.02, 0.98))


@settings(max_examples=25, deadline=None)
@given(monotone_words(max_size=6), st.sampled_from([PHASE_TRAVEL, PHASE_DEPART, PHASE_PLUNGE]), st.integers(0, 5),
       branch_points)
def test_semiflow_lemma_pattern_field(letters, phase, letter, point):
    fld = PatternField(format_word(letters), dwell=0.5)
    check_semiflow_lemma(fld, encode_mode(phase, letter % len(letters)), *point)


@settings(max_examples=20, deadline=None)
@given(monotone_words(max_size=6, alphabet=(0, 2, 4, 6, 8, 10)), branch_points)
def test_semiflow_lemma_tuned_cycle(letters, point):
    check_semiflow_lemma(word_cycle(format_word(letters)), 0, *point)


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(monotone_words(max_size=4), st.integers(0, 3), st.lists(branch_points, min_size=5, max_size=5))
def test_semiflow_lemma_time_tuned_chord_modes(letters, letter, points):
    """In chord modes the time-tuned field is the chord field slowed by one factor: the lemma holds."""
    fld = TimeTunedField(format_word(letters), dwell=0.5, separation=0.1)
    for point in points:
        check_semiflow_lemma(fld, encode_mode(PHASE_TRAVEL, letter % len(letters)), *point)


# -- Lyapunov functions never rise along orbits ---------------------------------------------------

def _no_rise(res):
    assert not res.collided.any()
    assert res.lyapunov_increases.sum() == 0
    assert not res.stalled.any()


@pytest.mark.slow
@settings(max_examples=2, deadline=None)
@given(SEEDS)
def test_lyapunov_circulating(seed):
    _no_rise(simulate(FLOW, *random_starts(20, seed), 8.0))


goal_positions = st.tuples(st.integers(1, 3), st.floats(0.1, 0.9))


@pytest.mark.slow
@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(goal_positions, goal_positions, st.sampled_from([None, 1.0]), SEEDS)
def test_lyapunov_navigation(gx, gy, max_speed, seed):
    (ix, a), (iy, b) = gx, gy
    if ix == iy and abs(a - b) < 0.1:
        b = a + 0.1 if a < 0.5 else a - 0.1
    field = NavigationField((ix, a), (iy, b), max_speed=max_speed, min_separation=0.05)
    runs = run_navigation(field, *random_starts(9, seed), 2.0)
    assert not runs.collided.any() and runs.lyapunov_increases.sum() == 0 and not runs.stalled.any()


@pytest.mark.slow
@settings(max_examples=2, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(monotone_words(max_size=5), SEEDS)
def test_lyapunov_chord_field(letters, seed):
    fld = PatternField(format_word(letters), dwell=0.2, parameters=ChordParameters(omega=1.5, dwell=0.2))
    _no_rise(simulate(fld, *random_starts(3, seed), 6.0))


@pytest.mark.slow
@settings(max_examples=1, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(monotone_words(max_size=5, alphabet=(0, 2, 4, 6, 8, 10)), SEEDS)
def test_lyapunov_tuned_cycle(letters, seed):
    _no_rise(simulate(word_cycle(format_word(letters), omega=2.0), *random_starts(3, seed), 6.0))


@pytest.mark.slow
@settings(max_examples=1, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(monotone_words(max_size=4), SEEDS)
def test_lyapunov_time_tuned(letters, seed):
    fld = TimeTunedField(format_word(letters), dwell=0.2, separation=0.1, parameters=ChordParameters(omega=1.5))
    _no_rise(simulate(fld, *random_starts(3, seed), 6.0))


@settings(max_examples=3, deadline=None)
@given(SEEDS)
def test_lyapunov_single_agv_fields(seed):
    """MATH.md 8: the hybrid controller's runs follow G with no Lyapunov increase (raises otherwise)."""
    out = check_random_cases(n_pairs=2, seed=seed, starts=2)
    assert out["hybrid_runs"] == 4
