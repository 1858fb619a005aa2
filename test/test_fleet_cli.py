"""``agv simulate fleet``: JSON, exit codes, refusals (docs/fleet_design.md 1.2 and 3)."""

import json

import pytest

from agv_graph_control.cli.main import main

KEYS = {"method", "agvs", "duration", "orders_completed", "throughput",
        "upper_bound_throughput", "mean_order_time", "max_wait", "collisions", "min_separation",
        "deadlock", "livelock"}


def _json(capsys, argv):
    code = main(argv)
    return code, json.loads(capsys.readouterr().out)


def test_field_run_json(capsys):
    code, out = _json(capsys, ["simulate", "fleet", "--graph", "loop_spurs", "--agvs", "4",
                               "--duration", "300", "--orders", "random:2", "--json"])
    assert code == 0
    assert KEYS <= set(out)
    assert out["method"] == "field" and out["agvs"] == 4 and out["duration"] == pytest.approx(300)
    assert out["collisions"] == 0 and out["deadlock"] is False and out["livelock"] is False
    assert out["liveness_judged"] is (out["duration"] > out["window"])
    assert out["orders_completed"] >= 1
    assert 0 < out["throughput"] <= out["upper_bound_throughput"]


def test_human_summary(capsys):
    assert main(["simulate", "fleet", "--graph", "demo", "--agvs", "2", "--duration", "40"]) == 0
    text = capsys.readouterr().out
    assert "orders completed" in text and "collisions        0" in text
    # 40 s: no AGV has completed two orders, and the summary says what that means.
    assert "warm-up not reached" in text and "give a longer --duration" in text
    # ... and 40 s is shorter than the window: deadlock and livelock are not judged.
    assert "not judged: the run is not longer than the window" in text


def test_the_largest_step_at_the_separation_runs_for_every_method(capsys):
    # One step may move an AGV exactly delta (1 m per 1 s step): allowed, and safe.
    for method in ("field", "zones", "prioritized", "pibt"):
        code, out = _json(capsys, ["simulate", "fleet", "--graph", "loop_spurs", "--agvs", "6",
                                   "--duration", "300", "--time-step", "1.0", "--method", method,
                                   "--json"])
        assert out["collisions"] == 0 and out["min_separation"] >= 1.0 - 1e-6, method
        assert out["orders_completed"] >= 1, method


def test_orders_file_with_station_sequences(tmp_path, capsys):
    f = tmp_path / "seq.yaml"
    f.write_text("agvs:\n  - [dock_n, dock_e]\n  - [dock_e, charger]\n")
    code, out = _json(capsys, ["simulate", "fleet", "--graph", "demo", "--agvs", "2",
                               "--orders", str(f), "--duration", "120", "--json"])
    assert code == 0 and out["orders_completed"] >= 2


@pytest.mark.parametrize("argv,message", [
    (["--graph", "nowhere.yaml", "--agvs", "2"], "graph refused"),
    (["--graph", "demo", "--agvs", "3"], "fleet size must be 1 to 2"),
    (["--graph", "demo", "--agvs", "0"], "fleet size must be 1 to 2"),
    (["--graph", "Y", "--agvs", "2"], "shorter than 2 delta = "),
    (["--graph", "demo", "--agvs", "2", "--orders", "random:x"], "random:SEED"),
    (["--graph", "demo", "--agvs", "2", "--method", "teleport"], "unknown fleet method"),
    (["--graph", "demo", "--agvs", "2", "--duration", "-1"], "--duration must be a positive number"),
    (["--graph", "demo", "--agvs", "2", "--dwell", "-1"], "--dwell must be a finite number >= 0"),
    (["--graph", "demo", "--agvs", "2", "--seed", "-1"], "seed must be a non-negative integer"),
    (["--graph", "demo", "--agvs", "2", "--orders", "random:-1"], "non-negative integer seed"),
    (["--graph", "demo", "--agvs", "2", "--orders", "random:"], "non-negative integer seed"),
    (["--graph", "demo", "--agvs", "2", "--time-step", "1.5"],
     "moves an AGV 1.5 m in one step, more than the separation 1 m: give a time_step of at most 1 s"),
    (["--graph", "demo", "--agvs", "2", "--speed", "15", "--acceleration", "0"],
     "more than the separation 1 m: give a time_step of at most 0.06666666 s"),
    (["--graph", "demo", "--agvs", "2", "--duration", "0.04"], "shorter than one time step"),
    (["--graph", "demo", "--agvs", "2", "--duration", "1e308"],
     "is more than the 1e+08 steps a run may have: give a duration of at most 1e+07 s"),
    (["--graph", "demo", "--agvs", "2", "--dwell", "inf"], "--dwell must be a finite number >= 0"),
    (["--graph", "demo", "--agvs", "2", "--acceleration", "inf"],
     "--acceleration must be a finite number >= 0 (0: no limit)"),
    (["--graph", "demo", "--agvs", "2", "--fairness", "0"], "a positive number (default 1.0)"),
    (["--graph", "demo", "--agvs", "2", "--fairness", "nan"], "a positive number (default 1.0)"),
    (["--graph", "demo", "--agvs", "2", "--method", "pibt", "--fairness", "2"],
     "--fairness applies to the methods with the fairness rule (field, zones, zones_oneway), not to pibt"),
])
def test_refusals_exit_2(capsys, argv, message):
    assert main(["simulate", "fleet", *argv]) == 2
    assert message in capsys.readouterr().err


def test_the_fairness_time_reaches_the_method(capsys):
    # Warehouse, 20 AGVs, 120 s: with T_f a twentieth of the longest order (about 8 s) the oldest
    # waiting leg is protected almost at once and the rest of the fleet is held back for it (5
    # orders against 14).
    argv = ["simulate", "fleet", "--graph", "warehouse", "--agvs", "20", "--duration", "120",
            "--json"]
    runs = {}
    for extra in ([], ["--fairness", "0.05"]):
        code, out = _json(capsys, argv + extra)
        assert code == 0 and out["collisions"] == 0
        runs[tuple(extra)] = out
    assert runs[("--fairness", "0.05")]["orders_completed"] < runs[()]["orders_completed"]
    # The default is T_f = 1: the same run to the last figure (shorter: the equality holds at any length).
    short = [a if a != "120" else "40" for a in argv]
    code, default = _json(capsys, short)
    code_one, one = _json(capsys, short + ["--fairness", "1"])
    assert code == code_one == 0 and default == {**one, "wall_time": default["wall_time"]}


def test_unknown_station_in_orders_file_exit_2(tmp_path, capsys):
    f = tmp_path / "o.yaml"
    f.write_text("orders:\n  - [dock_n, hub]\n")
    code, out = _json(capsys, ["simulate", "fleet", "--graph", "demo", "--agvs", "2",
                               "--orders", str(f), "--json"])
    assert code == 2 and "'hub' is not a station" in out["error"]


def test_finite_order_file_completes_and_leaves_the_fleet_idle(tmp_path, capsys):
    f = tmp_path / "pairs.yaml"
    f.write_text("orders:\n  - [dock_n, dock_e]\n  - [charger, dock_n]\n  - [dock_e, charger]\n")
    code, out = _json(capsys, ["simulate", "fleet", "--graph", "demo", "--agvs", "2",
                               "--orders", str(f), "--duration", "200", "--json"])
    assert code == 0
    assert out["orders_completed"] == 3 and out["orders_listed"] == 3
    assert 0 < out["all_orders_completed_at"] < 200
    assert out["deadlock"] is False and out["livelock"] is False
    # The summary says the list ran out, and when; a run too short for it says what is open.
    assert main(["simulate", "fleet", "--graph", "demo", "--agvs", "2", "--orders", str(f),
                 "--duration", "200"]) == 0
    assert "3 of the file's 3, the last at t = " in capsys.readouterr().out
    code, out = _json(capsys, ["simulate", "fleet", "--graph", "demo", "--agvs", "2",
                               "--orders", str(f), "--duration", "20", "--json"])
    assert out["orders_listed"] == 3 and out["all_orders_completed_at"] is None
    assert main(["simulate", "fleet", "--graph", "demo", "--agvs", "2", "--orders", str(f),
                 "--duration", "20"]) == 0
    assert "still open at the end: give a longer --duration" in capsys.readouterr().out


def test_endless_orders_have_no_list_length(capsys):
    code, out = _json(capsys, ["simulate", "fleet", "--graph", "demo", "--agvs", "2",
                               "--duration", "60", "--json"])
    assert out["orders_listed"] is None and out["all_orders_completed_at"] is None


def test_an_orders_file_that_is_not_text_exit_2(tmp_path, capsys):
    f = tmp_path / "bin.yaml"
    f.write_bytes(b"\xff\xfe\x00")
    code, out = _json(capsys, ["simulate", "fleet", "--graph", "demo", "--agvs", "2",
                               "--orders", str(f), "--json"])
    assert code == 2 and "is not UTF-8 text (byte 0" in out["error"]


@pytest.mark.parametrize("extra, words", [
    (["--methods", "field,field"], "--methods: field given twice"),
    (["--spread", "3"], "--spread only applies with --ros"),
    (["--vehicles-per-process", "2", "--spread", "1"], "--vehicles-per-process, --spread only apply with --ros"),
    (["--duration", "-1"], "--duration must be a positive number"),
])
def test_bench_fleet_refuses_options_that_would_do_nothing_or_twice(capsys, extra, words):
    argv = ["bench", "fleet", "--graph", "loop_spurs", "--agvs", "2", "--methods", "field", "--seeds", "1",
            "--duration", "10"]
    code = main(argv + extra + ["--json"])
    assert code == 2 and words in json.loads(capsys.readouterr().out)["error"]


def test_names_the_terminal_cannot_encode_print_as_escapes_not_a_traceback(tmp_path):
    """A layout named 倉庫 under a latin-1 locale ended `agv simulate fleet` and `agv bench fleet`
    in a UnicodeEncodeError (helper, session 22)."""
    import os
    import subprocess
    import sys

    graph = tmp_path / "uni.yaml"
    graph.write_text("name: 倉庫\nvertices:\n  Kreuzung: [0, 0]\n  Dock_α: [4, 0]\n  Dock_β: [0, 4]\n"
                     "  Dock_γ: [-4, 0]\nedges:\n  e1: [Kreuzung, Dock_α]\n  e2: [Kreuzung, Dock_β]\n"
                     "  e3: [Kreuzung, Dock_γ]\n", encoding="utf-8")
    env = dict(os.environ, PYTHONIOENCODING="latin-1")
    for argv in (["simulate", "fleet", "--graph", str(graph), "--agvs", "2", "--duration", "30"],
                 ["bench", "fleet", "--graph", str(graph), "--agvs", "2", "--seeds", "1", "--duration", "30",
                  "--methods", "field"]):
        res = subprocess.run([sys.executable, "-m", "agv_graph_control.cli.main", *argv], env=env,
                             capture_output=True, timeout=300)
        assert res.returncode == 0 and b"Traceback" not in res.stderr, res.stderr.decode("latin-1")
        assert b"\\u5009\\u5eab" in res.stdout, res.stdout


@pytest.mark.parametrize("text, words", [
    ('orders:\n  - [null, "true"]\n', "order 0: a station reads as null in YAML"),
    ('orders:\n  - ["null", true]\n', "order 0: a station reads as a boolean in YAML"),
    ('agvs:\n  - ["null", ~]\n', "AGV 0: a station reads as null in YAML"),
    ('orders:\n  - ["null", 1.5]\n', "order 0: 1.5 is not a station name"),
])
def test_an_unquoted_null_or_boolean_station_in_an_orders_file_is_refused_with_quote_it(tmp_path, capsys, text,
                                                                                         words):
    """Stations named null and true exist; unquoted in an orders file they read as None and True,
    and the refusal said "'None' is not a station" (helper, session 22)."""
    graph = tmp_path / "names.yaml"
    graph.write_text('vertices:\n  k: [0, 0]\n  "null": [4, 0]\n  "true": [0, 4]\n  d: [-4, 0]\n'
                     'edges:\n  e1: [k, "null"]\n  e2: [k, "true"]\n  e3: [k, d]\n')
    orders = tmp_path / "orders.yaml"
    orders.write_text(text)
    code = main(["simulate", "fleet", "--graph", str(graph), "--agvs", "1", "--orders", str(orders)])
    err = capsys.readouterr().err
    assert code == 2 and words in err, err
    assert "quote the station name" in err or "not a station name" in err
