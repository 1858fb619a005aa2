"""The grammar's theorems as properties on random monotone words (hypothesis).

* The gap-angle proposition, as corrected in MATH.md section 7 (E13: the gap angles are
  the *supremal* gaps, not the zone-centre gaps): the fewest passages through v0 of a
  cycle docking the word in order is 12 - G for winding 0 and 6 for winding +-1. Checked
  against an independent breadth-first search for the fewest branch-ray passages on the
  covering line of the angle.
* The paper's theorem on monotone fields: the limit cycle of every field the package
  builds from a monotone word traces a monotone word, and it is that word.
"""

from collections import deque

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from agv_graph_control.patterns.chords import ChordParameters
from agv_graph_control.grammar.gap_angles import analyze_gaps
from agv_graph_control.patterns.pattern_field import PatternField, observed_cycle, same_cycle
from agv_graph_control.patterns.time_tuned import TimeTunedField
from agv_graph_control.patterns.tuned_cycle import word_cycle
from agv_graph_control.grammar.words import format_word, is_monotone, parse_monotone
from agv_graph_control.sim.batch import random_starts
from agv_graph_control.sim.semiflow import simulate


@st.composite
def monotone_words(draw, min_size=2, max_size=12, alphabet=tuple(range(12))):
    """A random monotone word: distinct symbols in cyclic order, either orientation, any rotation."""
    letters = sorted(draw(st.sets(st.sampled_from(alphabet), min_size=min_size, max_size=max_size)))
    shift = draw(st.integers(0, len(letters) - 1))
    letters = letters[shift:] + letters[:shift]
    if draw(st.booleans()):
        letters = letters[::-1]
    return tuple(letters)


# -- the gap-angle proposition (MATH.md section 7, E13) -------------------------------------------

def _positions(k):
    """Angles (units of pi/6, on a half-unit grid) where a cycle can dock symbol k.

    A double dock (odd k) is the corner point k; a single dock (even k) is the open arc
    (k - 1, k + 1), whose centre k is a branch ray.
    """
    return [2 * k] if k % 2 else [2 * k - 1, 2 * k, 2 * k + 1]  # in half units


def fewest_passages(letters, winding):
    """Fewest branch-ray passages of a closed angular path docking ``letters`` in order.

    Breadth-first (0-1) search over (letters docked, lifted angle in half units): a move
    of half a unit costs 1 when it lands on a branch ray (an even multiple of pi/6, i.e. a
    multiple of 4 half units), touching counts too; the path must end where it started,
    ``winding`` turns later. This imposes no embeddedness, so it is a lower bound that
    the chord controller's cycles attain (test_pattern_words).
    """
    n = len(letters)
    best = None
    span = 24  # one extra turn either way is never cheaper, but it is allowed
    docks = [{q % 24 for q in _positions(letters[j % n])} for j in range(n + 1)]
    for p0 in _positions(letters[0]):
        goal = p0 + 24 * winding
        lo, hi = min(p0, goal) - span, max(p0, goal) + span
        dist = {(1, p0): 0}
        queue = deque([(0, 1, p0)])
        while queue:
            d, j, p = queue.popleft()
            if dist.get((j, p), None) != d:
                continue
            if j == n + 1 and p == goal:
                best = d if best is None else min(best, d)
                break
            nexts = []
            if j <= n:
                if (p % 24) in docks[j] and (j < n or p == goal):
                    nexts.append((0, j + 1, p))  # dock the next letter here
            for q in (p - 1, p + 1):
                if lo <= q <= hi:
                    nexts.append((1 if q % 4 == 0 else 0, j, q))
            for c, jj, q in nexts:
                nd = d + c
                if nd < dist.get((jj, q), 1 << 30):
                    dist[(jj, q)] = nd
                    (queue.appendleft if c == 0 else queue.append)((nd, jj, q))
    return best


@settings(max_examples=80, deadline=None)
@given(monotone_words())
def test_gap_angle_formula_is_the_fewest_passages(letters):
    """MATH.md 7, corrected gap-angle proposition (E13): min W_d = 12 - G (winding 0), 6 (winding +-1)."""
    gaps = analyze_gaps(letters)
    orientation = parse_monotone(format_word(letters)).orientation
    wd0, wd1 = fewest_passages(letters, 0), fewest_passages(letters, orientation)
    assert wd0 == gaps.wd_winding0 == 12 - gaps.largest
    assert wd1 == gaps.wd_winding1 == 6
    assert gaps.tie == (wd0 == wd1)
    if not gaps.tie:
        assert gaps.winding == (0 if wd0 < wd1 else 1)


def test_search_finds_the_examples_of_math_md():
    """MATH.md 7 examples: (x1)(y1) has W_d(0) = 4 although no centre gap exceeds pi (E13)."""
    for text, wd0 in [("(x1)(x1y2)", 0), ("(x1)(x3y2)", 2), ("(x1)(y1)", 4), ("(x1y2)(x2y1)", 6),
                      ("(x1y2)(x3y1)(x2y3)", 8)]:
        assert fewest_passages(parse_monotone(text).letters, 0) == wd0


# -- limit cycles of monotone fields trace monotone words ------------------------------------------

FAST_CHORDS = ChordParameters(omega=1.5, dwell=0.2)


def _settled_word(res, run):
    cycle, period = observed_cycle(res.events[run])
    assert cycle is not None and period > 0
    assert is_monotone(cycle)
    return cycle


@pytest.mark.slow
@settings(max_examples=2, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(monotone_words(max_size=3), st.integers(0, 1000))
def test_chord_controller_limit_cycle_traces_its_word(letters, seed):
    """Paper, monotone patterns theorem: the chord field's limit cycle docks exactly the word."""
    fld = PatternField(format_word(letters), dwell=0.2, parameters=FAST_CHORDS)
    # Two whole laps after the approach: a lap of the chords is up to about 3 s per letter at
    # this omega ((x1)(x1y2)(x3y1): 8.85 s), so 3 s per letter in all was too short (Hypothesis).
    res = simulate(fld, *random_starts(1, seed), 10.0 + 10.0 * len(letters))
    assert not res.collided.any()
    assert same_cycle(_settled_word(res, 0), fld.word)


@pytest.mark.slow
@settings(max_examples=2, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(monotone_words(max_size=3, alphabet=(0, 2, 4, 6, 8, 10)), st.integers(0, 1000))
def test_tuned_cycle_limit_cycle_traces_its_word(letters, seed):
    """eq_PushCycle (MATH.md 4, saturated at R = 1 per E8): the tuned cycle docks exactly its word."""
    fld = word_cycle(format_word(letters), omega=2.0)
    period = 2 * np.pi / 2.0
    res = simulate(fld, *random_starts(1, seed), 4 * period)
    assert not res.collided.any()
    assert same_cycle(_settled_word(res, 0), parse_monotone(format_word(letters)))


@settings(max_examples=1, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(monotone_words(max_size=3))
def test_time_tuned_limit_cycle_traces_its_word(letters):
    """The time-tuned field's attracting lap docks exactly its word (started on the lap; a word
    whose bound T* is not attained has no lap and runs the chord controller, started on a fin)."""
    fld = TimeTunedField(format_word(letters), dwell=0.2, separation=0.1,
                         parameters=ChordParameters(omega=1.5))
    r = fld.reference
    if r is None:
        start, duration = ([2], [0.3], [2], [0.7]), 10.0 + 3.0 * len(letters)
    else:
        start, duration = ([r.frame_x[0]], [r.p0x[0]], [r.frame_y[0]], [r.p0y[0]]), 3 * fld.period + 1.0
    res = simulate(fld, *start, duration)
    assert not res.collided.any()
    assert same_cycle(_settled_word(res, 0), fld.word)
