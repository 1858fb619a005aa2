"""The fin controller (patterns.fin_patterns): any realizable word as an attracting cycle through the fins."""

import json

import numpy as np
import pytest

from agv_graph_control.control.live_field import LiveField
from agv_graph_control.cli.main import main
from agv_graph_control.patterns.fin_patterns import (PHASE_ENTRY, PHASE_TRACK, FinPatternField, WordNotRealizable,
                                                    parse_realizable)
from agv_graph_control.patterns.pattern_field import PatternField, debounce_events, same_cycle
from agv_graph_control.grammar.realizability_grid import build_grid, docking_sequence, is_simple_cycle
from agv_graph_control.grammar.symbols import docked_symbol
from agv_graph_control.grammar.words import WordError, parse_word
from agv_graph_control.sim.batch import random_starts
from agv_graph_control.sim.semiflow import last_lap, simulate
from agv_graph_control.ygraph.configuration import is_fin, separation

WORD = "(x1)(y2)(y1)(x3)"


@pytest.fixture(scope="module")
def field():
    return FinPatternField(WORD, dwell=0.5)


def test_reference_cycle_is_embedded_docks_the_word_and_uses_a_fin(field):
    grid = build_grid(field.mesh)
    index = {tuple(c): v for v, c in enumerate(grid.configs)}
    on_grid = [index[tuple(w)] for w in field.waypoints if tuple(w) in index]
    # every waypoint is a grid vertex except the diagonal legs next to double docks
    assert len(on_grid) == field.n_waypoints
    assert is_simple_cycle(grid, on_grid)
    seq = docking_sequence(grid, on_grid)
    assert same_cycle(seq, parse_word(WORD))
    assert field.fins_used and np.any(is_fin(field.wx, field.wy))
    assert field.min_separation >= 0.2 - 1e-12
    assert field.summary()["cycle_period"] == pytest.approx(field.period)


def test_double_docks_get_a_diagonal_leg():
    f = FinPatternField("(x1y2)(x3y1)(x3y2)(x2y1)", dwell=0.0)
    sym = np.asarray(docked_symbol(f.wx, f.wa, f.wy, f.wb, tol=1e-9))
    for j in np.flatnonzero((sym >= 0) & (sym % 2 == 1)):
        for k in ((j - 1) % f.n_waypoints, (j + 1) % f.n_waypoints):
            # a corner's neighbour on the cycle is docked, or the leg on its diagonal
            assert sym[k] >= 0 or (f.wa[k] == pytest.approx(1 - 0.004) and f.wb[k] == pytest.approx(1 - 0.004))


def _run(f, n=6, duration=36.0, seed=5):
    ix, a, iy, b = random_starts(n, seed)
    return (ix, a, iy, b), simulate(f, ix, a, iy, b, duration=duration, max_step=0.05)


@pytest.mark.slow
def test_every_start_settles_on_the_word_safely(field):
    starts, r = _run(field)
    assert np.any(is_fin(starts[0], starts[2]))  # some starts on fins
    assert not r.collided.any()
    assert int(np.sum(r.lyapunov_increases)) == 0
    letters = parse_word(WORD)
    for ev in r.events:
        cycle, period = last_lap(debounce_events(ev))
        assert cycle is not None and same_cycle(cycle, letters)
        # each pause ends at the first step (at most 0.05) after its dwell
        pauses = int(np.count_nonzero(field.pause_at))
        assert field.period - 1e-9 <= period <= field.period + 0.05 * pauses + 1e-9
    # on the cycle (tracking), the pair stays at least the grid's 0.2 apart
    phase = r.mode % 4
    assert np.all(phase == PHASE_TRACK) or np.all(phase >= PHASE_TRACK)
    assert np.all(separation(r.ix, r.a, r.iy, r.b) >= 0.2 - 1e-9)


@pytest.mark.slow
def test_a_displaced_pair_re_enters_and_recovers(field):
    _, r = _run(field, n=4, duration=20.0, seed=2)
    ix, a, iy, b, mode = r.ix.copy(), r.a.copy(), r.iy.copy(), r.b.copy(), r.mode.copy()
    # push x elsewhere on its edge (or onto e2), keep the latched mode
    a = np.where(ix > 0, np.clip(a * 0.5 + 0.05, 0.01, 0.99), a)
    clash = is_fin(ix, iy) & (np.abs(a - b) < 0.05)
    a = np.where(clash, np.clip(b + 0.1, 0, 0.99), a)
    r2 = simulate(field, ix, a, iy, b, duration=40.0, max_step=0.05, mode=mode)
    assert not r2.collided.any()
    assert np.any(r2.mode % 4 >= PHASE_TRACK)
    for ev in r2.events:
        cycle, _ = last_lap(debounce_events(ev))
        assert same_cycle(cycle, parse_word(WORD))


def test_refusals():
    with pytest.raises(WordNotRealizable, match="not realizable") as exc:
        parse_realizable("(x1y2)(x3)(x1y2)(y1)")
    assert exc.value.suggestions
    with pytest.raises(ValueError, match="at most 0.2"):
        FinPatternField(WORD, separation=0.3)
    with pytest.raises(ValueError, match="dwell"):
        FinPatternField(WORD, dwell=-1)


def test_pattern_field_runs_non_monotone_words_on_the_fins():
    pf = PatternField(WORD, dwell=0.5)
    assert isinstance(pf.controller, FinPatternField)
    live = LiveField(pf)
    live.observe(0.0, 1, 0.5, 2, 0.5)
    assert pf.status(live.mode)["phase"] == "entry"
    with pytest.raises(WordError):
        live.switch(PatternField("(x1y2)(x3)(x1y2)(y1)", dwell=0.5))
    assert live.field.text == WORD
    live.switch(PatternField("(x1)(y2)(x3y2)", dwell=0.5))
    assert not isinstance(live.field.controller, FinPatternField)


@pytest.mark.slow
def test_simulate_pattern_cli_on_a_word_through_the_fins(capsys):
    code = main(["simulate", "pattern", "--word", "(x1)(y1)(x1)(y1)", "--starts", "4", "--duration", "40",
                 "--seed", "3", "--max-step", "0.05", "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert code == 0 and rep["controller"] == "fins" and rep["tuning"] == "chords" and rep["collisions"] == 0
    assert rep["lyapunov_increases"] == 0 and rep["matches_word"] is True
    assert rep["cycle"] == ["(x1)", "(y1)", "(x1)", "(y1)"]
    assert rep["reference"]["fins"] and rep["period"] == pytest.approx(rep["reference"]["cycle_period"], abs=0.2)
    code = main(["simulate", "pattern", "--word", "(x1)(y1)(x1)(y1)", "--winding", "1", "--json"])
    assert code == 2 and "fin controller" in json.loads(capsys.readouterr().out)["error"]


@pytest.mark.slow
def test_plot_field_pattern_draws_the_cycle_through_the_fins(tmp_path, capsys):
    out = str(tmp_path / "fins")
    assert main(["plot", "field", "pattern", WORD, "--duration", "15", "--out", out]) == 0
    assert (tmp_path / "fins.png").stat().st_size > 10000 and (tmp_path / "fins.svg").exists()
    from agv_graph_control.plot.fin_pattern_plot import FIN_COLOR, cycle_points, plot_fin_pattern

    f = FinPatternField(WORD)
    ix, a, iy, b = cycle_points(f)
    assert np.any(is_fin(ix, iy)) and (ix[0], a[0], iy[0], b[0]) == (ix[-1], a[-1], iy[-1], b[-1])
    fig = plot_fin_pattern(f)
    ax = fig.axes[0]
    assert any(line.get_color() == FIN_COLOR for line in ax.get_lines())


def test_supervisor_pattern_mode_accepts_a_word_through_the_fins():
    from agv_graph_control.control.modes import ModeError, make_controller
    from agv_graph_control.graph import load_graph

    params = {"graph": load_graph("Y"), "dock_tol": 1e-3, "goal": WORD, "max_speed": 1.0, "dwell": 0.5,
              "dock_min_hold": 0.05, "min_separation": 0.05}
    c = make_controller("pattern", params)
    assert c.goal_error is None
    with pytest.raises(ModeError, match="not realizable"):
        make_controller("pattern", {**params, "goal": "(x1y2)(y1)(x1y2)(x3)"})


@pytest.mark.slow
def test_time_optimal_tuning_tracks_the_optimal_lap():
    f = FinPatternField(WORD, dwell=0.5, separation=0.1, tuning="time_optimal")
    # the lap of the grid h = 1/40 (6.05; T* = 6.0, docs/grammar.md)
    assert f.tuned and f.mesh == 40 and f.period == pytest.approx(6.05, abs=1e-9)
    assert f.min_separation >= 0.1 - 1e-12
    ix, a, iy, b = random_starts(4, 8)
    # 28 time units: the four starts are on the lap by 20.7 (measured), one lap and a margin after.
    r = simulate(f, ix, a, iy, b, duration=28.0, max_step=0.05)
    assert not r.collided.any() and int(np.sum(r.lyapunov_increases)) == 0
    for ev in r.events:
        cycle, period = last_lap(debounce_events(ev))
        assert same_cycle(cycle, parse_word(WORD)) and period == pytest.approx(6.05, abs=0.06)
    with pytest.raises(ValueError, match="tuning"):
        FinPatternField(WORD, tuning="fast")


def test_live_sampled_control_at_20_hz_realizes_the_word():
    # the supervisor's use: observe + velocity once per tick, the command held over the tick
    pf = PatternField(WORD, dwell=0.5)
    live = LiveField(pf)
    ix, a, iy, b, t, dt = 1, 0.5, 2, 0.5, 0.0, 0.05
    events, last, phases = [], -1, []
    for _ in range(int(40 / dt)):
        if a <= 1e-12:
            a, ix = 0.0, 0
        if b <= 1e-12:
            b, iy = 0.0, 0
        live.observe(t, ix, a, iy, b)
        phases.append(pf.status(live.mode)["phase"])
        v = live.velocity(ix, a, iy, b)
        da, db = float(np.ravel(v.da)[0]), float(np.ravel(v.db)[0])
        if ix == 0 and da > 0:
            ix = int(np.ravel(v.exit_x)[0])
        if iy == 0 and db > 0:
            iy = int(np.ravel(v.exit_y)[0])
        a, b = min(1.0, max(0.0, a + da * dt)), min(1.0, max(0.0, b + db * dt))
        assert (abs(a - b) if ix == iy and ix else a + b) > 0.15
        t += dt
        s = int(np.ravel(docked_symbol(ix, a, iy, b))[0])
        if s >= 0 and s != last:
            events.append((t, s))
        last = s
    cycle, period = last_lap(debounce_events(events, min_hold=0.06))
    assert same_cycle(cycle, parse_word(WORD)) and period == pytest.approx(8.2, abs=0.2)
    # once on the cycle it stays there: no re-entry
    first = phases.index("track")
    assert "entry" not in phases[first:]


def _settles(f, starts, duration, period, letters):
    """Every start realizes the word (its last 2n events: a rotation twice), lap time = period."""
    ix, a, iy, b = starts
    r = simulate(f, ix, a, iy, b, duration=duration, max_step=0.05)
    assert not r.collided.any() and int(np.sum(r.lyapunov_increases)) == 0
    n = len(letters)
    for ev in r.events:
        ev = debounce_events(ev)
        tail = [s for _, s in ev[-2 * n:]]
        assert any(tail == (list(letters[i:]) + list(letters[:i])) * 2 for i in range(n)), tail
        assert ev[-1][0] - ev[-1 - n][0] == pytest.approx(period, abs=1e-6)


@pytest.mark.slow
def test_a_cycle_with_no_docked_waypoint_on_d_is_entered_over_a_bridge():
    # sweep failure (benchmarks/bench_fin_sweep.py): the grid cycle of (x1)(x2)(y2)(y1) docks on fin
    # edges and with the other AGV at v0 only, so entry had no capture point (IndexError)
    f = FinPatternField("(x1)(x2)(y2)(y1)", dwell=0.5)
    assert f.bridged and f.capture_points.tolist() == [f.n_cycle]
    q, p = f.n_cycle, int(f._next[f.n_cycle])
    assert max(f.wa[q], f.wb[q]) == 1.0 and f.wx[q] != f.wy[q] and p < f.n_cycle
    # the bridge moves one AGV straight in along its edge onto the cycle
    assert (f.wx[q], f.wy[q]) == (f.wx[p], f.wy[p]) and (f.wa[q] == f.wa[p]) != (f.wb[q] == f.wb[p])
    assert f.summary()["waypoints"] == f.n_cycle and f.period == pytest.approx(12.0, abs=1e-9)
    _settles(f, random_starts(4, 5), 40.0, f.period, parse_word("(x1)(x2)(y2)(y1)"))


@pytest.mark.slow
def test_time_optimal_tuning_reaches_laps_that_dock_only_on_fins_and_repeated_letters():
    # (x1)(y1)(y2)(x2): its optimal lap docks only on fin edges (10.6 % above T* on the grid cycle
    # before the bridge); now the lap itself, T* = 10.2, exactly (pauses end at next_switch_time)
    f = FinPatternField("(x1)(y1)(y2)(x2)", dwell=0.5, separation=0.1, tuning="time_optimal")
    assert f.tuned and f.bridged and f.period == pytest.approx(10.2, abs=1e-9)
    _settles(f, random_starts(3, 2), 40.0, 10.2, parse_word("(x1)(y1)(y2)(x2)"))
    # a repeated letter: the T* search tracks positions in the word; (x1)(y1) twice costs 2 x 5.2
    g = FinPatternField("(x1)(y1)(x1)(y1)", dwell=0.5, separation=0.1, tuning="time_optimal")
    assert g.tuned and g.period == pytest.approx(10.4, abs=1e-9)


@pytest.mark.slow
def test_when_the_grid_search_gives_up_the_time_optimal_lap_is_tracked(monkeypatch):
    # sweep failure: no grid cycle of (x1y2)(x2y3)(y2)(y3)(x3y2)(x1y3) on meshes 1/5..1/8 in 3000
    # attempts each (79 s, ValueError). The randomized search proves nothing when it fails; the field
    # now tracks the word's time-optimal lap at separation 0.2 instead (here the failure is forced)
    from agv_graph_control.patterns import fin_patterns

    def gives_up(letters, m, seed=0, **kw):
        raise ValueError("no embedded grid cycle found (forced)")

    monkeypatch.setattr(fin_patterns, "reference_cycle", gives_up)
    f = FinPatternField(WORD, dwell=0.5)
    assert f.reference == "time-optimal lap (no grid cycle found)" and not f.tuned
    assert f.min_separation >= 0.2 - 1e-12 and f.summary()["reference"] == f.reference
    _settles(f, random_starts(3, 4), 40.0, f.period, parse_word(WORD))
