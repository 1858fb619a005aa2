"""The time-tuned field passes the grammar's safety and word-realization checks on the grammar's words.

The words and starts of ``test_pattern_words.py`` / ``test_pattern_words_winding1.py`` (three
random starts, one on a fin, seed 4): no collision, separation above 0.05, the debounced docking
sequence ends in the word repeated; and each run settles on the time-tuned lap (the tracking
mode, period T_n / (1 - eps) to 1e-6: pauses end at their exact time), degenerate words included
(their corner lap).
"""

from __future__ import annotations

import pytest

from agv_graph_control.patterns.pattern_field import observed_cycle, same_cycle
from agv_graph_control.patterns.time_tuned import TimeTunedField
from agv_graph_control.sim.batch import random_starts
from agv_graph_control.sim.semiflow import simulate

# (x1)(y1), (x1y2)(x2y1) and (x1)(y2)(x3)(y1)(x2)(y3) are run from random starts in test_time_tuned.py.
# `make test` runs three of the words (a single and a double dock, six letters with winding 0, five
# with winding 1); the others are the `extended` tier's (docs/testing.md).
IN_MAKE_TEST = ("(x1)(x1y2)", "(x1)(x1y2)(y2)(x3y2)(x3)(x3y1)", "(x1y2)(x3)(x2y1)(y3)(x1y3)")
WORDS = [w if w in IN_MAKE_TEST else pytest.param(w, marks=pytest.mark.extended) for w in (
    "(x1)(x1y2)", "(x1)(y2)(x3y2)", "(x3y2)(y2)(x1)", "(x1)(x1y2)(y2)(x3)(y1)",
    "(x1)(x1y2)(y2)(x3y2)(x3)(x3y1)", "(x1)(y2)(y1)(x2)", "(x1y2)(x3y1)(x2y3)",
    "(x1)(x3y2)(y1)(x2y3)", "(x1y2)(x3)(x2y1)(y3)(x1y3)")]


@pytest.mark.slow
@pytest.mark.parametrize("word", WORDS)
def test_grammar_words_safe_and_realized(word):
    fld = TimeTunedField(word, 0.5, 0.1)
    starts = random_starts(3, 4)
    # Every start of every word is tracking its lap (twice, at its period) by 4.8 to 23.7 time units
    # (measured; periods 1.0 to 10.5): 10 + 2 periods leaves at least 6.4 (was 25 + 2.5 periods).
    duration = 10.0 + 2.0 * (fld.period or 10.0)
    res = simulate(fld, *starts, duration, max_step=0.02)
    assert not res.collided.any()
    assert res.min_separation.min() > 0.05
    for run in range(3):
        cycle, period = observed_cycle(res.events[run])
        assert same_cycle(cycle, fld.word), (run, cycle)
        assert res.mode[run] < 0
        assert period == pytest.approx(fld.period, abs=1e-6)
