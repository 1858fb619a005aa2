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
    assert out["orders_completed"] >= 1
    assert 0 < out["throughput"] <= out["upper_bound_throughput"]


def test_human_summary(capsys):
    assert main(["simulate", "fleet", "--graph", "demo", "--agvs", "2", "--duration", "40"]) == 0
    text = capsys.readouterr().out
    assert "orders completed" in text and "collisions        0" in text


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
    (["--graph", "Y", "--agvs", "2"], "shorter than twice the separation"),
    (["--graph", "demo", "--agvs", "2", "--orders", "random:x"], "random:SEED"),
    (["--graph", "demo", "--agvs", "2", "--method", "teleport"], "unknown fleet method"),
    (["--graph", "demo", "--agvs", "2", "--duration", "-1"], "--duration must be a positive number"),
    (["--graph", "demo", "--agvs", "2", "--dwell", "-1"], "--dwell must be >= 0"),
    (["--graph", "demo", "--agvs", "2", "--fairness", "0"], "a positive number (default 1.0)"),
    (["--graph", "demo", "--agvs", "2", "--fairness", "nan"], "a positive number (default 1.0)"),
    (["--graph", "demo", "--agvs", "2", "--method", "pibt", "--fairness", "2"],
     "--fairness applies to the methods with the fairness rule (field, zones), not to pibt"),
])
def test_refusals_exit_2(capsys, argv, message):
    assert main(["simulate", "fleet", *argv]) == 2
    assert message in capsys.readouterr().err


def test_the_fairness_time_reaches_the_method(capsys):
    # Warehouse, 20 AGVs, 300 s: with T_f a twentieth of the longest order (about 8 s) the oldest
    # waiting leg is protected almost at once and the rest of the fleet is held back for it.
    argv = ["simulate", "fleet", "--graph", "warehouse", "--agvs", "20", "--duration", "300",
            "--json"]
    runs = {}
    for extra in ([], ["--fairness", "1"], ["--fairness", "0.05"]):
        code, out = _json(capsys, argv + extra)
        assert code == 0 and out["collisions"] == 0
        runs[tuple(extra)] = out
    assert runs[()] == {**runs[("--fairness", "1")], "wall_time": runs[()]["wall_time"]}
    assert runs[("--fairness", "0.05")]["orders_completed"] < runs[()]["orders_completed"]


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
    assert out["orders_completed"] == 3
    assert out["deadlock"] is False and out["livelock"] is False
