"""``agv bench patterns`` and the pattern-period measurement."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from agv_graph_control.baselines.bench import DEFAULT_WORDS, docks_per_lap, read_words
from agv_graph_control.baselines.pattern_period import pattern_period, retimed_lap, travel
from agv_graph_control.cli.main import main
from agv_graph_control.grammar.words import parse_word

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_words_file_is_the_default_list():
    assert read_words(os.path.join(REPO, "benchmarks", "words.txt")) == list(DEFAULT_WORDS)
    lengths = {len(parse_word(w)) for w in DEFAULT_WORDS}
    assert {2, 3, 4, 5, 6} <= lengths


def test_bench_json(tmp_path, capsys):
    f = tmp_path / "w.txt"
    f.write_text("# hand values\n(x1)(y1)\n\n(x1)(y2)\n")
    rc = main(["bench", "patterns", "--words", str(f), "--no-pattern", "--json", "--levels", "2"])
    assert rc == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["word"] for r in rows] == ["(x1)(y1)", "(x1)(y2)"]
    hand, degenerate = rows
    assert hand["t_star"] == pytest.approx(4 + 2 * 0.1 + 2 * 0.5)
    assert not hand["degenerate"] and hand["ours_sim"] is None
    assert set(hand["zones"]) == {"0.1", "0.3"}
    for r, z in hand["zones"].items():
        assert z["reactive"] >= z["optimum"] - 1e-9 >= hand["t_star"] - 1e-9
    assert degenerate["degenerate"] and degenerate["t_star"] == pytest.approx(2 * 0.5)
    assert degenerate["t_star_convergence"] == "infimum" and degenerate["t_star_attained"] is False
    assert hand["visits_per_time"]["t_star"] == pytest.approx({"x": 1 / 5.2, "y": 1 / 5.2})


def test_bench_text_table(tmp_path, capsys):
    f = tmp_path / "w.txt"
    f.write_text("(x1y2)(x2y1)\n")
    assert main(["bench", "patterns", "--words", str(f), "--no-pattern", "--levels", "1",
                 "--radii", "0.3"]) == 0
    out = capsys.readouterr().out
    assert "| `(x1y2)(x2y1)` |" in out and "zones r=0.3" in out


@pytest.mark.parametrize("text,args,match", [
    ("(x1)(x4)\n", [], "w.txt:1: .*v4"),
    ("(x1)(y1)(x1)\n", [], "twice in a row"),
    ("(x1)(y1)\n", ["--tau", "-1"], "--tau"),
    ("(x1)(y1)\n", ["--separation", "0.123"], "common grid"),
])
def test_bench_refuses_bad_input_with_exit_2(tmp_path, capsys, text, args, match):
    f = tmp_path / "w.txt"
    f.write_text(text)
    assert main(["bench", "patterns", "--words", str(f), "--no-pattern", *args]) == 2
    import re
    assert re.search(match, capsys.readouterr().err)


def test_docks_per_lap():
    assert docks_per_lap(parse_word("(x1)(y1)")) == (1, 1)
    assert docks_per_lap(parse_word("(x1y2)(x2y1)")) == (2, 2)
    assert docks_per_lap(parse_word("(x1)(x1y2)(y2)")) == (1, 1)
    assert docks_per_lap(parse_word("(x1)(x3)(x2)")) == (3, 0)


def test_retimed_lap_is_the_larger_travel():
    # x goes e1:1 -> v0 -> e3:0.5 while y goes e2:0 .. e2:0.25; then a dwell hold of 0.5
    # (a row's mode is the one its next step runs in).
    rows = np.array([[0.0, 1, 1.0, 2, 0.0, 0], [3.0, 3, 0.5, 2, 0.25, 1], [3.5, 3, 0.5, 2, 0.25, 1]])
    period, hold, vmax = retimed_lap(rows, 0.0, 3.5, lambda m: m == 1)
    assert period == pytest.approx(1.5 + 0.5) and hold == pytest.approx(0.5)
    assert vmax == pytest.approx(0.5)
    assert travel(np.array(1), 0.2, np.array(1), 0.7) == pytest.approx(0.5)
    assert travel(np.array(1), 0.2, np.array(2), 0.7) == pytest.approx(0.9)


@pytest.mark.slow
def test_pattern_lap_is_measured_and_not_below_the_bound():
    # 40 time units: the 7 dockings pattern_period needs (3 laps) come by 32.6 (measured; the default
    # duration, 68, simulates 3 more laps).
    res = pattern_period("(x1)(x3y2)", 0.5, duration=40.0)
    assert res.realized and res.min_separation > 0.1
    # T* = 5 here; the field docks within its docking tolerance 1e-3, so it may save up to
    # a few thousandths on each docking, never more.
    assert res.period >= 5.0 - 0.01
    assert res.dwell_time == pytest.approx(1.0, abs=1e-6)


@pytest.mark.slow
def test_bench_row_of_a_word_through_the_fins_with_a_repeated_letter():
    # not monotone, (x1) twice: read from a word file, T* searched, the time-tuned fin controller's lap
    from agv_graph_control.baselines.bench import bench_word, fin_tuned_period

    row = bench_word("(x1)(y2)(x1)(y3)", 0.5, 0.1, radii=(), levels=1, pattern=False)
    assert row["t_star"] == pytest.approx(5.0) and row["ours_sim"] is None
    ours = fin_tuned_period(parse_word("(x1)(y2)(x1)(y3)"), 0.5, 0.1, duration=26.0)
    assert ours["ours_sim"] == pytest.approx(5.0, abs=1e-6)
    assert ours["ours_lyapunov_increases"] == 0 and ours["ours_min_separation"] >= 0.1 - 1e-12


@pytest.mark.parametrize("word, bound, strict", [
    ("(x1)(y2)", 1.0, 2), ("(x1)(x1y2)(y2)", 1.5, 1), ("(x1)(y2)(y1)(x2)", 6.0, 2), ("(x1)(x3)(x2)", 7.5, 0)])
def test_lap_lower_bound_is_below_every_grid_lap(word, bound, strict):
    """B = n tau + forced travel bounds every lap the T* search finds (grid laps are real laps), strictly
    when a transition takes positive time; where no transition does, B can be attained ((x1)(x3)(x2))."""
    from agv_graph_control.baselines.bench import lap_lower_bound
    from agv_graph_control.plan.time_optimal import time_optimal_bound

    letters = parse_word(word)
    b, s = lap_lower_bound(letters, 0.5)
    assert b == pytest.approx(bound) and len(s) == strict
    res = time_optimal_bound(letters, 0.5, 0.1, levels=2)
    laps = [g.period for g in res.grids if g.period is not None]
    assert laps and all(p > b + 1e-9 if s else p >= b - 1e-9 for p in laps), (laps, b)
    # halving h takes the grid laps towards B (docs/benchmarks.md: T* = B on these words)
    assert laps == sorted(laps, reverse=True) and laps[-1] - b <= 0.5 * (laps[0] - b) + 1e-9


def test_zone_comparison_reads_unattainable_optima():
    from agv_graph_control.baselines.bench import zone_comparison

    row = {"word": "(x1)(y2)", "tau": 0.5, "ours_sim": 1.005,
           "zones": {"0.1": {"optimum": 1.0, "optimum_grids": [(10, 1.2), (40, 1.05)], "reactive_grids": [(80, 1.05)]}}}
    (c,) = zone_comparison(row)
    assert c["above"] and c["unattainable"] and c["best_zone_lap"] == 1.05 and c["ours_below_best"]
    row = {"word": "(x1)(y1)", "tau": 0.5, "ours_sim": 5.2,
           "zones": {"0.1": {"optimum": 5.4, "optimum_grids": [(10, 5.4)], "reactive_grids": []}}}
    (c,) = zone_comparison(row)
    assert not c["above"] and not c["unattainable"] and c["ours_below_best"]


def test_page_says_why_ours_is_above_an_unattainable_zone_optimum():
    import sys

    sys.path.insert(0, os.path.join(REPO, "benchmarks"))
    from bench_patterns import zone_findings, zone_section

    rows = [{"word": "(x1)(y2)", "tau": 0.5, "ours_sim": 1.005,
             "zones": {"0.1": {"optimum": 1.0, "optimum_grids": [(40, 1.05)], "reactive_grids": [(80, 1.05)]}}},
            {"word": "(x1)(y1)", "tau": 0.5, "ours_sim": 5.2,
             "zones": {"0.1": {"optimum": 5.4, "optimum_grids": [(40, 5.4)], "reactive_grids": []}}}]
    lines = zone_findings(rows)
    assert "on 1 of 2 (word, radius) pairs" in lines[0] and "no lap" in lines[1]
    assert lines[-1].endswith("ours <= it on 2 of 2 pairs.")
    table = [ln for ln in zone_section(rows) if ln.startswith("| `")]
    assert table == ["| `(x1)(y2)` | 1 | (x1) to (y2), (y2) to (x1) | 0.1 | 1.005 | 0.0050 | 1.05 |"]
