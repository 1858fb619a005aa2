"""The reactive blocking-zone controller: one AGV per zone, no deadlock, the words it claims."""

from __future__ import annotations

import itertools
import random

import numpy as np
import pytest

from agv_graph_control.baselines.blocking_zones import (JUNCTION, BlockingZoneController, ZoneLayout,
                                                        simulate_blocking_zones, zone_optimum)
from agv_graph_control.plan.time_optimal import grid_period, time_optimal_bound
from agv_graph_control.grammar.symbols import DOCK_TOL, docked_symbol
from agv_graph_control.grammar.words import format_word, is_monotone, parse_word


def _sample_words(seed=7, per_length=6):
    rng = random.Random(seed)
    words = []
    for n in range(2, 7):
        combos = list(itertools.combinations(range(12), n))
        for c in rng.sample(combos, per_length):
            words += [c, tuple(reversed(c))]  # both orientations
    return words


def _check_visits(run, letters, tau):
    """Independent check of a run's zone visits: the word repeated from its first letter on."""
    syms = [s for s, _, _ in run.visits]
    start = syms.index(letters[0])
    seq = run.visits[start:-1]
    assert len(seq) >= 3 * len(letters)
    for j, (s, a, b) in enumerate(seq):
        assert s == letters[j % len(letters)]
        assert b - a >= tau - 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("radius", [0.1, 0.3])
def test_sampled_monotone_words_are_realized_safely(radius):
    tau, delta = 0.5, 0.1
    for letters in _sample_words():
        assert is_monotone(letters)
        run = simulate_blocking_zones(letters, tau, delta, radius)
        name = format_word(letters)
        assert run.realized, (name, run.reason)
        assert not run.deadlock, name
        assert run.zone_conflicts == 0, name
        assert run.min_separation >= delta - 1e-12, name
        _check_visits(run, letters, tau)


@pytest.mark.parametrize("start", [((1, 0.05), (1, 0.5)), ((0, 0.0), (3, 0.95)), ((2, 1.0), (3, 1.0)),
                                   ((3, 0.2), (3, 0.85)), ((1, 1.0), (2, 0.05))])
@pytest.mark.parametrize("word", ["(x1)(y1)", "(x1y2)(x2y1)", "(x3)(x2y1)(y3)", "(x1y3)(x2y3)(x2y1)(x3y1)"])
def test_any_start_in_different_zones_settles_into_the_word(word, start):
    run = simulate_blocking_zones(word, 0.5, 0.1, 0.3 if start[0][1] != 0.05 else 0.1, start=start)
    assert run.realized and run.zone_conflicts == 0 and not run.deadlock, run.reason
    assert len(set(run.periods[1:])) == 1  # the lap time is steady after the first lap


@pytest.mark.parametrize("word", ["(x1)(y1)", "(x1y2)(x2y1)", "(x1)(x3y2)(y1)(x2y3)", "(x2)(y3)(x1y2)"])
@pytest.mark.parametrize("radius", [0.1, 0.3])
def test_reactive_never_beats_the_zone_optimum_on_its_grid(word, radius):
    run = simulate_blocking_zones(word, 0.5, 0.1, radius, steps_per_edge=20)
    best = grid_period(parse_word(word), 0.5, 0.1, 20, junction_radius=radius)
    free = grid_period(parse_word(word), 0.5, 0.1, 20)
    assert run.period >= best.period - 1e-12 >= free.period - 1e-12


@pytest.mark.slow
def test_zones_tie_where_the_agvs_never_share_an_edge_and_lose_on_hand_overs():
    tau, delta = 0.5, 0.1
    word = "(x1)(y2)(x3)(y1)(x2)(y3)"
    t_star = time_optimal_bound(word, tau, delta).t_star
    for r in (0.1, 0.3):
        assert zone_optimum(word, tau, delta, r).t_star == pytest.approx(t_star)
        assert simulate_blocking_zones(word, tau, delta, r).period == pytest.approx(t_star)
    # (x1)(y1): two hand-overs at the junction, each costing 2 r - delta.
    t_star = time_optimal_bound("(x1)(y1)", tau, delta).t_star
    for r in (0.1, 0.3):
        opt = zone_optimum("(x1)(y1)", tau, delta, r).t_star
        assert opt - t_star == pytest.approx(2 * (2 * r - delta))


def test_layout_zones_and_crossings():
    lay = ZoneLayout(0.3, segments=2)
    assert lay.zone(0, 0.0) == JUNCTION and lay.zone(2, 0.3) == JUNCTION
    assert lay.zone(1, 0.31) == 1 and lay.zone(1, 0.9) == 2 and lay.zone(3, 0.5) == 5
    assert lay.crossings(2, 0.0, 1.0) == [(pytest.approx(0.3), 3), (pytest.approx(0.65), 4)]
    assert lay.crossings(2, 1.0, 0.0) == [(pytest.approx(0.35), 3), (pytest.approx(0.7), JUNCTION)]


def _euler(ctrl, start, duration, dt):
    """Integrate the live controller as a ROS supervisor would: observe, then velocity, each tick."""
    (ex, a), (ey, b) = start
    layout = ctrl.layout
    syms, conflicts = [], 0
    for k in range(int(duration / dt)):
        t = k * dt
        ctrl.observe(t, ex, a, ey, b)
        v = ctrl.velocity(ex, a, ey, b)
        da, db = float(v.da), float(v.db)
        assert abs(da) <= ctrl.speed + 1e-12 and abs(db) <= ctrl.speed + 1e-12
        if ex == 0 and da > 0:
            ex = int(v.exit_x)
        if ey == 0 and db > 0:
            ey = int(v.exit_y)
        a, b = min(1.0, max(0.0, a + da * dt)), min(1.0, max(0.0, b + db * dt))
        ex, ey = (ex if a > 0 else 0), (ey if b > 0 else 0)
        if layout.zone(ex, a) == layout.zone(ey, b):
            conflicts += 1
        s = int(docked_symbol(ex, a, ey, b, DOCK_TOL))
        if s >= 0 and (not syms or syms[-1] != s):
            syms.append(s)
    return syms, conflicts


@pytest.mark.slow
def test_live_controller_with_finite_ticks():
    word = parse_word("(x1y2)(x2y1)")
    ctrl = BlockingZoneController(word, dwell=0.5, separation=0.1, junction_radius=0.3,
                                  gate=0.02, margin=0.02, slow_distance=0.05)
    syms, conflicts = _euler(ctrl, ((1, 0.5), (2, 0.5)), 30.0, 0.002)
    assert conflicts == 0
    assert len(syms) >= 6 and all(s == word[j % 2] for j, s in enumerate(syms))
    assert not ctrl.violations


def test_bad_radius_and_word_are_refused():
    with pytest.raises(ValueError, match="radius"):
        BlockingZoneController("(x1)(y1)", separation=0.2, junction_radius=0.1)
    with pytest.raises(ValueError, match="repeats"):
        BlockingZoneController("(x1)(y1)(x1)")
    with pytest.raises(ValueError, match="closer than the separation"):
        simulate_blocking_zones("(x1)(y1)", 0.0, 0.1, 0.1, start=((1, 0.5), (1, 0.55)))
    with pytest.raises(ValueError, match="one blocking zone"):
        simulate_blocking_zones("(x1)(y1)", 0.0, 0.1, 0.1, start=((1, 0.3), (1, 0.8)))
