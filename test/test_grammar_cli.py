"""`agv word analyze` and the bad-word paths of `agv simulate pattern`."""

import json
import math

import pytest

from agv_graph_control.cli.main import main


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_analyze_json_keys_and_values(capsys):
    code, out, _ = run(capsys, "word", "analyze", "x1 y2 x3y2", "--json")
    assert code == 0
    rep = json.loads(out)
    for key in ("word", "monotone", "reason", "gaps", "wd_winding0", "wd_winding1", "winding"):
        assert key in rep
    assert rep["word"] == "(x1)(y2)(x3y2)" and rep["monotone"] is True
    assert rep["gaps_pi_over_6"] == [4, 2, 10]
    assert rep["gaps"] == pytest.approx([4 * math.pi / 6, 2 * math.pi / 6, 10 * math.pi / 6])
    assert (rep["wd_winding0"], rep["wd_winding1"], rep["winding"]) == (2, 6, 0)
    assert rep["tie"] is False and rep["orientation"] == 1


def test_analyze_tie_reports_the_controllers_winding(capsys):
    code, out, _ = run(capsys, "word", "analyze", "(x1y2)(x2y1)", "--json")
    rep = json.loads(out)
    assert code == 0 and rep["tie"] is True and rep["winding"] == 1
    assert rep["wd_winding0"] == rep["wd_winding1"] == 6


def test_analyze_text(capsys):
    code, out, _ = run(capsys, "word", "analyze", "(x1)(y1)")
    assert code == 0
    assert "word: (x1)(y1)" in out
    assert "largest gap G = 4pi/3" in out
    assert "winding 0: 4, winding +-1: 6" in out
    assert "W_d-optimal winding: winding 0" in out


def test_analyze_non_monotone_reports_the_reason(capsys):
    # A non-monotone word that is realizable through the fins exits 0 (it used to exit 2, when
    # only monotone words could be realized); a non-realizable one still exits 2.
    code, out, err = run(capsys, "word", "analyze", "(x1)(y2)(y1)(x3)")
    assert code == 0
    assert "not monotone" in out and "(x3)" in out and "close to it" in out
    code, out, _ = run(capsys, "word", "analyze", "(x1)(y2)(y1)(x3)", "--json")
    rep = json.loads(out)
    assert code == 0 and rep["monotone"] is False and rep["parsed"] is True
    assert "(x3)" in rep["reason"] and rep["suggestions"]
    assert rep["winding"] is None


def test_analyze_unparsable_exits_2(capsys):
    code, out, err = run(capsys, "word", "analyze", "(x1)(q9)")
    assert code == 2 and "cannot read the letter" in err
    code, out, _ = run(capsys, "word", "analyze", "(x2y2)(x1)", "--json")
    rep = json.loads(out)
    assert code == 2 and rep["parsed"] is False and "cannot share a dock" in rep["reason"]


def test_simulate_pattern_refuses_bad_words(capsys):
    # a word that is not monotone runs through the fins now; one that is not realizable is refused
    code, out, err = run(capsys, "simulate", "pattern", "--word", "x1y2 x3 x1y2 y1", "--json")
    assert code == 2
    rep = json.loads(out)
    assert "not realizable" in rep["error"] and rep["monotone"] is False and rep["suggestions"]
    assert "not realizable" in err
    code, _, err = run(capsys, "simulate", "pattern", "--word", "(x1)")
    assert code == 2 and "at least 2 letters" in err
    code, _, err = run(capsys, "simulate", "pattern", "--word", "(x1)(y2)", "--dwell", "-1")
    assert code == 2 and "dwell" in err


@pytest.mark.slow
def test_simulate_pattern_json(capsys):
    code, out, _ = run(capsys, "simulate", "pattern", "--word", "(x1)(x1y2)", "--starts", "3",
                       "--duration", "30", "--json")
    rep = json.loads(out)
    assert code == 0
    for key in ("runs", "collisions", "min_separation", "lyapunov_increases", "cycle", "period", "word"):
        assert key in rep
    assert rep["word"] == "(x1)(x1y2)" and rep["runs"] == 3 and rep["collisions"] == 0
    assert rep["cycle"] == ["(x1)", "(x1y2)"] and rep["matches_word"] is True
    assert rep["runs_with_cycle"] == 3 and rep["lyapunov_increases"] == 0
    assert 5.0 < rep["period"] < 8.0


@pytest.mark.parametrize("word", ["", "(z1)(y2)", "(x1y2)(x2y1)(x1y2)(x3)"])
def test_analyze_json_refusal_carries_the_error_key(capsys, word):
    # README, CLI conventions: a refusal with --json prints {"error": ...} (the report too).
    code = main(["word", "analyze", word, "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 2 and out["error"] in (out["reason"], out["obstruction"])


def test_pattern_text_names_the_reference_cycle_it_tracks(capsys):
    # The text said "waypoints on the grid 1/5" also when the controller fell back to a lap off
    # the grid (the JSON said so).
    argv = ["simulate", "pattern", "--word", "(x1)(y2)(y1)(x3)", "--starts", "1", "--duration", "15"]
    _, text, _ = run(capsys, *argv, "--tuning", "time_optimal")
    _, js, _ = run(capsys, *argv, "--tuning", "time_optimal", "--json")
    ref = json.loads(js)["reference"]
    grid = "on the grid" if ref["embedded"] else "not on the grid"
    assert f"reference cycle     {ref['reference']}: {ref['waypoints']} waypoints (mesh {ref['mesh']:g}, {grid})" in text
