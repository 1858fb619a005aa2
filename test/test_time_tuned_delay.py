"""The time-tuned lap under the timing faults of a busy machine, in the live loop without ROS.

`baselines.sampled_loop.run_loop` runs the supervisor's controller, its movement authorities and the
vehicles' kinematics at 200 Hz with stalls, random late steps and an actuation delay. Before the
phase slid with the AGV behind (docs/grammar.md, "Delays"), a vehicle 40-80 ms late left the tube
and the pair fell back to the chord controller (5-13 time units to the next capture over ROS; in
this loop (x1)(y1) did not settle with random late steps). These tests assert behaviour in field
time, never wall time.
"""

from __future__ import annotations

import pytest

from agv_graph_control.baselines.sampled_loop import perturbation_cost, run_loop
from agv_graph_control.grammar.cycles import spelling_laps
from agv_graph_control.patterns.time_tuned import TimeTunedField
from agv_graph_control.grammar.words import parse_monotone

WORD, TAU, DELTA, MIN_SEP = "(x1)(y1)", 0.5, 0.1, 0.05
DURATION = 12.0


@pytest.fixture(scope="module")
def undisturbed():
    return run_loop(WORD, TAU, DELTA, MIN_SEP, duration=DURATION)


@pytest.mark.parametrize("length", [0.04, 0.08])
def test_a_stalled_vehicle_costs_less_than_a_lap_and_the_lap_is_kept(undisturbed, length):
    lap = TimeTunedField(WORD, TAU, DELTA).period
    assert undisturbed.fallbacks == [] and undisturbed.min_separation >= MIN_SEP
    # y stalls (no motion, no state) while both AGVs cross v0 delta apart: the former law left the
    # tube here (at 4.55 for 80 ms)
    res = run_loop(WORD, TAU, DELTA, MIN_SEP, duration=DURATION, stalls=[("y", 4.5, length)])
    assert res.fallbacks == [], "the pair fell back to the chord controller"
    assert res.min_separation >= MIN_SEP
    cost = perturbation_cost(undisturbed, res, 4.5 + length)
    assert cost is not None, "the perturbed run docked other symbols"
    assert -1e-9 <= cost < lap


def test_random_late_steps_and_an_actuation_delay_keep_the_word_on_the_lap():
    letters = list(parse_monotone(WORD).letters)
    res = run_loop(WORD, TAU, DELTA, MIN_SEP, duration=DURATION + 4.0, delay=0.01, late_prob=0.01,
                   late_max=0.08, seed=1)
    spellings, _, _ = spelling_laps(res.events, letters)
    assert spellings >= 2
    assert res.fallbacks == []
    assert res.min_separation >= MIN_SEP


def test_bad_timing_faults_are_refused():
    with pytest.raises(ValueError, match="delay"):
        run_loop(WORD, duration=0.1, delay=-0.01)
    with pytest.raises(ValueError, match="stall"):
        run_loop(WORD, duration=0.1, stalls=[("z", 1.0, 0.04)])
    with pytest.raises(ValueError, match="late_prob"):
        run_loop(WORD, duration=0.1, late_prob=1.5)


def test_the_tube_is_the_slack_above_min_separation_and_absorbs_a_delay_at_a_reversal():
    from agv_graph_control.control.modes import pattern_tube

    assert pattern_tube(0.1, 0.05) == pytest.approx(0.04)  # the field's default, at the defaults
    assert pattern_tube(0.1, 0.02) == pytest.approx(0.07)
    assert pattern_tube(0.1, 0.0) == pytest.approx(0.09)
    # (x1y2)(x2y1) reverses one AGV next to the other: a 20 ms actuation delay costs 2 d = 0.04 of
    # error there, which the default tube (0.04) does not hold; with the slack of min_separation 0.02
    # the pair stays on the lap and above min_separation
    res = run_loop("(x1y2)(x2y1)", TAU, DELTA, 0.02, duration=DURATION + 4.0, delay=0.02)
    assert res.fallbacks == []
    assert res.min_separation >= 0.02
    spellings, _, _ = spelling_laps(res.events, list(parse_monotone("(x1y2)(x2y1)").letters))
    assert spellings >= 2
