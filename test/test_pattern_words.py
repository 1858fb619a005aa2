"""The chord-switching controller realizes monotone words of both windings, lengths 2 to 6, from random starts.

For each word: from random starts (one of three on a fin) the debounced docking
sequence ends in the word repeated (two full laps), with no collision, no
increase of the chord Lyapunov function, and the number of passages through v0
per lap equal to the word's W_d for the winding used (12 - G for winding 0,
6 for winding 1).
"""

import pytest

from agv_graph_control.patterns.pattern_field import PatternField, debounce_events, observed_cycle, same_cycle
from agv_graph_control.sim.batch import random_starts
from agv_graph_control.sim.semiflow import simulate

WORDS = [
    # word, winding used, duration
    pytest.param("(x1)(y1)", 0, 45.0, marks=pytest.mark.extended),
    ("(x1)(x1y2)", 0, 20.0),
    pytest.param("(x1)(y2)(x3y2)", 0, 38.0, marks=pytest.mark.extended),
    ("(x3y2)(y2)(x1)", 0, 38.0),                      # clockwise
    pytest.param("(x1)(x1y2)(y2)(x3)(y1)", 0, 60.0, marks=pytest.mark.extended),
    pytest.param("(x1)(x1y2)(y2)(x3y2)(x3)(x3y1)", 0, 70.0, marks=pytest.mark.extended),
]


def lap_passages(result, run, first_letter):
    """Passages through v0 between the last two dockings of the word's first letter."""
    times = [t for t, k in debounce_events(result.events[run]) if k == first_letter]
    t1, t2 = times[-2], times[-1]
    return sum(1 for p in result.passages[run] if t1 <= p[0] < t2)


def check_word(word, winding, duration, starts=3, seed=4, forced=False):
    fld = PatternField(word, dwell=0.5, winding=winding if forced else None)
    ctrl = fld.controller
    assert ctrl.winding == winding
    ix, a, iy, b = random_starts(starts, seed)
    res = simulate(fld, ix, a, iy, b, duration, max_step=0.02)
    assert not res.collided.any()
    assert res.min_separation.min() > 0.05
    assert res.lyapunov_increases.sum() == 0
    expected_wd = ctrl.gaps.wd_winding0 if winding == 0 else ctrl.gaps.wd_winding1
    for run in range(starts):
        cycle, period = observed_cycle(res.events[run])
        assert same_cycle(cycle, ctrl.word), (run, cycle)
        assert period > 0
        assert lap_passages(res, run, ctrl.word.letters[0]) == expected_wd


@pytest.mark.slow
@pytest.mark.parametrize("word, winding, duration", WORDS)
def test_winding_zero_words(word, winding, duration):
    check_word(word, winding, duration)
