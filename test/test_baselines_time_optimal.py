"""The time-optimal bound T*(word) and the blocking-zone optimum, against hand-derived values."""

from __future__ import annotations

import pytest

from agv_graph_control.plan.cspace_grid import YGrid
from agv_graph_control.plan.time_optimal import (common_corner, extrapolate, grid_period, optimal_schedule,
                                                      time_optimal_bound)
from agv_graph_control.grammar.symbols import SYMBOLS
from agv_graph_control.grammar.words import parse_word

FULL = "(x1)(x1y2)(y2)(x3y2)(x3)(x3y1)(y1)(x2y1)(x2)(x2y3)(y3)(x1y3)"


@pytest.mark.parametrize("tau", [0.0, 0.5])
def test_full_word_is_the_circulating_limit_cycle(tau):
    res = time_optimal_bound(FULL, tau, 0.1, levels=2)
    assert res.t_star == pytest.approx(12 + 6 * tau, abs=1e-12)
    assert res.convergence == "exact" and not res.degenerate


@pytest.mark.parametrize("tau,delta", [(0.0, 0.1), (0.5, 0.2), (1.0, 0.1)])
def test_hand_over_x1_y1(tau, delta):
    res = time_optimal_bound("(x1)(y1)", tau, delta, levels=2)
    assert res.t_star == pytest.approx(4 + 2 * delta + 2 * tau, abs=1e-12)


@pytest.mark.parametrize("tau,delta", [(0.0, 0.1), (0.5, 0.1), (0.5, 0.2)])
def test_swap_uses_the_third_edge_as_siding(tau, delta):
    res = time_optimal_bound("(x1y2)(x2y1)", tau, delta, levels=2)
    assert res.t_star == pytest.approx(4 + 4 * delta + 2 * tau, abs=1e-12)


def test_rotation_and_spelling_do_not_matter():
    a = time_optimal_bound("(x1y2)(x2y1)", 0.5, 0.1, levels=1).t_star
    b = time_optimal_bound("x2y1 x1y2", 0.5, 0.1, levels=1).t_star
    assert a == b


def test_grid_values_are_nested_upper_bounds():
    # Zone optimum of the hand-over: 4 + 4 r + 2 tau, approached from above by 2 h.
    res = time_optimal_bound("(x1)(y1)", 0.5, 0.1, junction_radius=0.1, levels=3)
    values = [g.period for g in res.grids]
    assert values == pytest.approx([5.6, 5.5, 5.45], abs=1e-12)
    assert res.convergence == "linear"
    assert res.t_star == pytest.approx(4 + 4 * 0.1 + 1.0, abs=1e-12)


def test_zone_optimum_never_beats_the_bound():
    for word in ("(x1)(y1)", "(x1y2)(x2y1)", "(x1)(x3y2)"):
        free = grid_period(parse_word(word), 0.5, 0.1, 20)
        zoned = grid_period(parse_word(word), 0.5, 0.1, 20, junction_radius=0.3)
        assert zoned.steps >= free.steps


def test_zone_swap_loss_matches_hand_count():
    # The swap needs four junction hand-overs per period, each costing 2 r - delta.
    r, delta, tau = 0.3, 0.1, 0.5
    res = time_optimal_bound("(x1y2)(x2y1)", tau, delta, junction_radius=r)
    assert res.t_star == pytest.approx(4 + 4 * delta + 2 * tau + 4 * (2 * r - delta), abs=1e-9)


@pytest.mark.parametrize("word", ["(x1)(y2)", "(x1)(x1y2)(y2)", "(y3)(x2y3)"])
def test_degenerate_words_are_reported_with_their_infimum(word):
    # T* of a degenerate word is n tau (issue 11, bug 4: it used to be reported as None)
    res = time_optimal_bound(word, 0.0, 0.1, levels=2)
    assert res.degenerate and res.t_star == 0.0 and res.convergence == "infimum"
    assert "degenerate" in res.reason
    assert common_corner(parse_word(word)) is not None
    # The grid optimum at tau = 0 is a fixed number of steps: it halves with h.
    g = [grid_period(parse_word(word), 0.0, 0.1, n) for n in (10, 20)]
    assert g[0].steps == g[1].steps


@pytest.mark.parametrize("word", ["(x1)(y1)", "(x1)(y3)(x3)", "(x1)(x3y2)"])
def test_non_degenerate_words_have_no_common_corner(word):
    assert common_corner(parse_word(word)) is None
    assert not time_optimal_bound(word, 0.0, 0.1, levels=1).degenerate


def test_extrapolate():
    assert extrapolate([5.2, 5.2]) == (5.2, 0.0, "exact")
    v, c, how = extrapolate([6.2, 6.0, 5.9])
    assert how == "linear" and v == pytest.approx(5.8)
    assert extrapolate([6.0, 5.7, 5.6])[2] == "not converged"


def test_grid_keeps_separation_and_zone_rule():
    g = YGrid(10, 2, junction_steps=3)
    px, py = g.configs[:, 0], g.configs[:, 1]
    assert (g.separation(px, py) >= 2).all()
    assert (g.zone_of(px) != g.zone_of(py)).all()
    fx, fy = g.configs[g.moves[:, 0]].T
    tx, ty = g.configs[g.moves[:, 1]].T
    assert (g.zone_of(fx, tx) != g.zone_of(fy, ty)).all()


@pytest.mark.parametrize("kwargs,match", [
    (dict(separation=0.0), "separation"),
    (dict(dwell=-1.0), "dwell"),
    (dict(separation=0.123), "multiples of one grid step"),
])
def test_bad_parameters_are_refused_with_a_reason(kwargs, match):
    args = dict(word="(x1)(y1)", dwell=0.5, separation=0.1)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        time_optimal_bound(args.pop("word"), levels=1, **args)


def test_a_letter_twice_in_a_row_is_refused():
    # cyclically the last letter (x1) is followed by the first: one stay, not two dockings
    with pytest.raises(ValueError, match="twice in a row"):
        time_optimal_bound("(x1)(y1)(x1)", 0.0, 0.1)


def test_repeated_letters_are_searched():
    # the automaton tracks the position in the word: a word repeated twice costs two laps of it
    one = time_optimal_bound("(x1)(y1)", 0.5, 0.1, levels=1).t_star
    assert time_optimal_bound("(x1)(y1)(x1)(y1)", 0.5, 0.1, levels=1).t_star == pytest.approx(2 * one)
    lap = optimal_schedule("(x1)(y2)(x1)(y3)", 0.5, 0.1, 10)
    w = parse_word("(x1)(y2)(x1)(y3)")
    passed = 0
    for r in range(len(w)):  # the check reads the lap from the first (x1) it meets: either rotation
        try:
            _check_lap(lap, w[r:] + w[:r], 0.5, 0.1, 10)
            passed += 1
        except AssertionError:
            pass
    assert passed >= 1


def _check_lap(lap, letters, tau, delta, n):
    """Independent check of a lap: speed limit, separation, the word's zones in order, the dwell."""
    h = 1.0 / n
    names = {(1, 0): "(x1)", (2, 0): "(x2)", (3, 0): "(x3)", (0, 1): "(y1)", (0, 2): "(y2)", (0, 3): "(y3)"}
    for i in (1, 2, 3):
        for j in (1, 2, 3):
            if i != j:
                names[(i, j)] = f"(x{i}y{j})"

    def gap(p, q):
        (e, a), (f, b) = p, q
        return abs(a - b) if e == f and e else a + b

    def dock(p):
        return p[0] if abs(p[1] - 1.0) < 1e-12 else 0

    assert lap[0] == lap[-1]
    timeline = []  # (zone name or None, duration)
    for (x0, y0), (x1, y1) in zip(lap, lap[1:]):
        for p, q in ((x0, x1), (y0, y1)):
            assert gap(p, q) <= h + 1e-12  # one step at most, through v0 if the edge changes
        assert gap(x1, y1) >= delta - 1e-12
        ex, ey = max(x0[0], x1[0]), max(y0[0], y1[0])
        if ex == ey and ex:
            assert (x0[1] - y0[1]) * (x1[1] - y1[1]) > 0  # they do not pass each other
        timeline.append((names.get((dock(x0), dock(y0))), 0.0))
        held = (dock(x0) if x0 == x1 else 0, dock(y0) if y0 == y1 else 0)
        timeline.append((names.get(held), h))
    visits = []
    for zone, dt in timeline:
        if visits and visits[-1][0] == zone:
            visits[-1][1] += dt
        else:
            visits.append([zone, dt])
    if len(visits) > 1 and visits[0][0] == visits[-1][0]:  # the lap may start inside a visit
        visits[0][1] += visits.pop()[1]
    seq = [(z, d) for z, d in visits if z is not None]
    word = [SYMBOLS[k] for k in letters]
    start = [z for z, _ in seq].index(word[0])
    seq = seq[start:] + seq[:start]
    assert [z for z, _ in seq] == word
    assert all(d >= tau - 1e-9 for _, d in seq)


@pytest.mark.parametrize("word,tau,delta,expect", [
    ("(x1)(y1)", 0.5, 0.1, 5.2), ("(x1y2)(x2y1)", 0.5, 0.1, 5.4), ("(x1)(y2)(x3)(y1)(x2)(y3)", 0.5, 0.1, None),
    ("(x2y3)(y1)(x3y2)(x1)", 0.0, 0.2, None), (FULL, 0.5, 0.1, 15.0)])
def test_optimal_lap_passes_an_independent_check(word, tau, delta, expect):
    n = 10
    lap = optimal_schedule(word, tau, delta, n)
    steps = grid_period(parse_word(word), tau, delta, n).steps
    assert len(lap) - 1 == steps
    if expect is not None:
        assert steps / n == pytest.approx(expect)
    _check_lap(lap, parse_word(word), tau, delta, n)


def test_zone_optimal_lap_keeps_one_agv_per_zone():
    r, n = 0.3, 10
    lap = optimal_schedule("(x1)(y1)", 0.5, 0.1, n, junction_radius=r)

    def zone(p):
        return 0 if p[1] <= r + 1e-12 else p[0]

    assert all(zone(x) != zone(y) for x, y in lap)
    _check_lap(lap, parse_word("(x1)(y1)"), 0.5, 0.1, n)


@pytest.mark.parametrize("word, attained", [("(x1)(y2)", False), ("(x1)(x1y2)(y2)", False), ("(x1)(x1y2)", True)])
def test_degenerate_infimum_is_n_tau_and_says_whether_attained(word, attained):
    res = time_optimal_bound(word, 0.5, 0.1)
    n = len(parse_word(word))
    assert res.degenerate and res.t_star == pytest.approx(n * 0.5) and res.attained is attained
    # the grid values are upper bounds that fall towards (or equal) n tau
    periods = [g.period for g in res.grids]
    assert all(p >= n * 0.5 - 1e-12 for p in periods) and periods == sorted(periods, reverse=True)
    assert ("not attained" in res.reason) is (not attained)
    assert res.as_dict()["attained"] is attained
