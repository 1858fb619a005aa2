"""Bad input to the CLI and to ``agv run`` configs: exit 2 with what is wrong and what would be right.

Everything here is refused before any ROS process starts (fast); the few in-process ROS checks
use their own Context.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from agv_graph_control.cli.main import main
from agv_graph_control.cli.run import (ConfigError, check_output_paths, check_parameters, check_system,
                                       known_parameters, node_params_yaml, read_config, run_settings)

pytestmark = pytest.mark.timeout(120)

VEHICLES = """
vehicle_x:
  ros__parameters: {agv_id: x, initial_edge: e1, initial_position: 0.2%s}
vehicle_y:
  ros__parameters: {agv_id: y, initial_edge: e2, initial_position: 0.6%s}
supervisor:
  ros__parameters: {agv_ids: [x, y], min_separation: 0.1%s}
"""


def _config(tmp_path, x="", y="", sup="", head=""):
    path = tmp_path / "run.yaml"
    path.write_text(head + VEHICLES % (x, y, sup))
    return path


def _check(path):
    nodes, common = read_config(path)
    settings = run_settings(nodes, common, path)
    check_parameters(nodes, common, path)
    return check_system(nodes, common, settings, path)


def _refused(capsys, *argv):
    code = main(list(argv))
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    return err


@pytest.fixture
def not_utf8(tmp_path):
    path = tmp_path / "latin1.yaml"
    path.write_bytes("name: gr\xfcn\nvertices: {A: [0, 0]}\n".encode("latin-1"))
    return str(path)


def test_a_file_that_is_not_utf8_is_refused_by_every_command(capsys, not_utf8):
    assert "is not UTF-8 text" in _refused(capsys, "graph", "show", not_utf8)
    assert "is not UTF-8 text" in _refused(capsys, "simulate", "single", "--graph", not_utf8,
                                            "--pattern", "a")
    assert "it is not UTF-8 text" in _refused(capsys, "run", not_utf8, "--duration", "1")
    assert "is not UTF-8 text" in _refused(capsys, "plot", "graph", "--graph", not_utf8)


@pytest.mark.slow
def test_a_graph_nested_too_deeply_is_refused(capsys, tmp_path):
    path = tmp_path / "deep.yaml"
    path.write_text("[" * 100_000)
    assert "nested too deeply" in _refused(capsys, "graph", "show", str(path))


def test_plot_run_of_a_line_nested_too_deeply_is_refused(capsys, tmp_path):
    path = tmp_path / "deep.jsonl"
    path.write_text("[" * 100_000 + "\n")
    assert "line 1: nested too deeply" in _refused(capsys, "plot", "run", str(path), "--out",
                                                    str(tmp_path / "p"))


@pytest.mark.parametrize("dpi", ["100000", "0", "-3"])
def test_plot_refuses_a_dpi_out_of_range(capsys, tmp_path, dpi):
    err = _refused(capsys, "plot", "cells", "--dpi", dpi, "--out", str(tmp_path / "c"))
    assert f"--dpi {dpi}: must be an integer from 1 to 1200" in err
    assert not (tmp_path / "c.png").exists()


def test_agv_run_refuses_output_paths_it_cannot_write(capsys, tmp_path):
    assert "folder /nonexistent does not exist" in _refused(capsys, "run", "--record", "/nonexistent/r.jsonl")
    assert "--log-dir /proc/x: cannot write there" in _refused(capsys, "run", "--log-dir", "/proc/x")
    assert "is a folder" in _refused(capsys, "run", "--record", str(tmp_path))
    check_output_paths(str(tmp_path / "r.jsonl"), str(tmp_path / "new" / "logs"))
    assert (tmp_path / "new" / "logs").is_dir()


def test_a_misspelled_parameter_is_refused_naming_the_nearest_known_one(tmp_path):
    with pytest.raises(ConfigError, match=r"node 'supervisor': unknown parameter 'min_separaton'; "
                                          r"did you mean 'min_separation'\?"):
        _check(_config(tmp_path, sup=", min_separaton: 0.2"))
    with pytest.raises(ConfigError, match=r"node 'vehicle_y': unknown parameter 'comand_timeout'; "
                                          r"did you mean 'command_timeout'\?"):
        _check(_config(tmp_path, y=", comand_timeout: 0.2"))
    with pytest.raises(ConfigError, match=r"'/\*\*': parameter 'max_sped' is declared by none.*"
                                          r"did you mean 'max_speed'\?"):
        _check(_config(tmp_path, head="/**:\n  ros__parameters: {max_sped: 1.0}\n"))
    _check(_config(tmp_path, head="/**:\n  ros__parameters: {max_speed: 1.0, graph: 'Y'}\n"))


def test_agv_run_refuses_a_misspelled_parameter_with_exit_2(capsys, tmp_path):
    err = _refused(capsys, "run", str(_config(tmp_path, sup=", min_separaton: 0.2")), "--duration", "1")
    assert "did you mean 'min_separation'?" in err


def test_vehicles_must_match_the_supervisors_agv_ids(tmp_path):
    path = tmp_path / "z.yaml"
    path.write_text(VEHICLES.replace("agv_id: y,", "agv_id: z,") % ("", "", ""))
    with pytest.raises(ConfigError, match=r"node 'vehicle_y' has agv_id 'z', but the supervisor drives "
                                          r"x, y: .* wait for the others forever"):
        _check(path)
    path.write_text((VEHICLES % ("", "", "")).split("vehicle_y")[0] + "supervisor:\n  ros__parameters: {agv_ids: [x, y]}\n")
    with pytest.raises(ConfigError, match=r"drives 'y', but no vehicle has agv_id 'y'"):
        _check(path)
    path.write_text(VEHICLES.replace("agv_id: y,", "agv_id: x,") % ("", "", ""))
    with pytest.raises(ConfigError, match=r"vehicle_x, vehicle_y all have agv_id 'x'"):
        _check(path)


def test_an_agv_id_read_as_a_boolean_is_refused_saying_how_to_quote_it(tmp_path):
    path = tmp_path / "yes.yaml"
    path.write_text(VEHICLES.replace("agv_id: y,", "agv_id: yes,") % ("", "", ""))
    with pytest.raises(ConfigError, match=r"agv_id is read as the boolean True .* quote the id, "
                                          r"e\.g\. agv_id: 'y'"):
        _check(path)


def test_two_vehicles_with_one_state_file_are_refused(tmp_path):
    f = tmp_path / "pos.json"
    with pytest.raises(ConfigError, match=r"nodes 'vehicle_x' and 'vehicle_y' share the state_file"):
        _check(_config(tmp_path, x=f", state_file: '{f}'", y=f", state_file: '{tmp_path}/./pos.json'"))


@pytest.mark.parametrize("x, y, words", [
    ("e1, initial_position: 0.2", "e1, initial_position: 0.2", r"0 apart \(a collision\)"),
    ("e1, initial_position: 0.2", "e1, initial_position: 0.25", r"0.05 apart, under min_separation 0.1"),
    ("e1, initial_position: 0.02", "e2, initial_position: 0.03", r"0.05 apart"),
])
def test_start_positions_under_min_separation_are_refused(tmp_path, x, y, words):
    path = tmp_path / "near.yaml"
    path.write_text(VEHICLES.replace("e1, initial_position: 0.2%s", x + "%s")
                    .replace("e2, initial_position: 0.6%s", y + "%s") % ("", "", ""))
    with pytest.raises(ConfigError, match=words):
        _check(path)


def test_the_start_position_of_a_state_file_is_checked(tmp_path):
    f = tmp_path / "y.json"
    f.write_text(json.dumps({"agv_id": "y", "edge": "e1", "position": 0.21}))
    with pytest.raises(ConfigError, match=r"vehicle_y at e1:0.21 \(from its state file .*y.json\)"):
        _check(_config(tmp_path, y=f", state_file: '{f}'"))


def test_a_min_separation_longer_than_an_edge_is_refused(tmp_path):
    path = tmp_path / "far.yaml"
    path.write_text(VEHICLES.replace("min_separation: 0.1", "min_separation: 1.5") % ("", "", ""))
    with pytest.raises(ConfigError, match=r"min_separation 1.5 is longer than the shortest edge \(1\)"):
        _check(path)


def test_every_bundled_config_passes_the_checks():
    from agv_graph_control.cli.run import config_dirs

    from agv_graph_control.cli.run_fleet import is_fleet_config, read_fleet_config

    configs = [c for d in config_dirs()[:1] for c in sorted(d.glob("*.yaml"))]
    assert len(configs) >= 5
    for c in configs:
        # A fleet config (a top-level 'fleet:' section) has its own reader and checks.
        assert read_fleet_config(c) if is_fleet_config(c) else _check(c)


@pytest.fixture
def context(ros_env):
    rclpy = pytest.importorskip("rclpy")
    from rclpy.context import Context

    ctx = Context()
    nodes = []
    yield ctx, nodes
    for n in nodes:
        n.destroy_node()
    rclpy.try_shutdown(context=ctx)


def test_the_nodes_read_unquoted_ids_of_the_hint_as_strings(context, tmp_path):
    # The ROS params parser reads an unquoted y as a boolean; the runner's rewrite quotes it.
    import rclpy

    ctx, nodes = context
    path = tmp_path / "hint.yaml"
    path.write_text("vehicle_y:\n  ros__parameters: {agv_id: y}\n"
                    "supervisor:\n  ros__parameters: {agv_ids: [x, y]}\n")
    nodes_cfg, common = read_config(path)
    assert run_settings(nodes_cfg, common, path)["agv_ids"] == ["x", "y"]
    rewritten = tmp_path / "params.yaml"
    rewritten.write_text(node_params_yaml(nodes_cfg, common))
    rclpy.init(args=["--ros-args", "--params-file", str(rewritten)], context=ctx)
    sup = rclpy.create_node("supervisor", context=ctx)
    veh = rclpy.create_node("vehicle_y", context=ctx)
    nodes += [sup, veh]
    assert sup.declare_parameter("agv_ids", ["a"]).value == ["x", "y"]
    assert veh.declare_parameter("agv_id", "x").value == "y"


@pytest.mark.parametrize("kind", ["vehicle", "supervisor", "scheduler", "traffic", "dispatcher", "fault_relay"])
def test_known_parameters_are_what_a_running_node_declares(context, kind):
    import importlib

    import rclpy

    ctx, nodes = context
    rclpy.init(args=[], context=ctx)
    module = importlib.import_module(f"agv_graph_control.nodes.{kind}")
    node_class = next(v for k, v in vars(module).items() if k.endswith("Node") and k != "Node"
                      and getattr(v, "__module__", "") == module.__name__)
    node = node_class(context=ctx)
    nodes.append(node)
    declared = set(node._parameters)
    assert known_parameters(kind) >= declared
    assert known_parameters(kind) - declared <= {"start_type_description_service"}


@pytest.mark.parametrize("error", [TypeError("a bad type"), OSError(13, "Permission denied")])
def test_main_for_gives_exit_2_for_any_start_up_refusal(ros_env, capsys, error):
    pytest.importorskip("rclpy")
    from rclpy.node import Node

    from agv_graph_control.nodes.common import main_for

    class Refusing(Node):
        def __init__(self):
            super().__init__("refusing")
            raise error

    assert main_for(Refusing, "help", ["refusing"]) == 2
    assert "Refusing: refused to start:" in capsys.readouterr().err


# ---------------------------------------------------------------------- the runner as a process
def _runner(*args, timeout=120):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "agv_graph_control.nodes.runner", *args],
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
def test_the_runner_process_refuses_a_bad_config_as_agv_run_does(tmp_path):
    """What the fault campaign starts instead of the CLI: the same checks before anything starts."""
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("supervisor:\n  ros__parameters: {agv_ids: [x], min_separaton: 0.1}\n"
                   "vehicle_x:\n  ros__parameters: {agv_id: x}\n")
    res = _runner(str(cfg), "--duration", "1")
    assert res.returncode == 2, res.stderr
    assert "node 'supervisor': unknown parameter 'min_separaton'; did you mean 'min_separation'?" in res.stderr
    assert main(["run", str(cfg), "--duration", "1", "--no-monitor"]) == 2
    res = _runner(str(cfg), "--remap", "nobody:/a:=/b")
    assert res.returncode == 2 and "unknown parameter" in res.stderr  # the config is checked first


def test_the_runner_process_runs_a_config_and_prints_its_summary(ros_env, tmp_path):
    res = _runner("circulating", "--duration", "3", "--log-dir", str(tmp_path / "logs"),
                  "--remap", "supervisor:/agv/markers:=/agv/markers_elsewhere")
    assert res.returncode == 0, res.stdout + res.stderr
    summary = json.loads(res.stdout.strip().splitlines()[-1])
    assert summary["ended_by"] == "duration" and summary["failure"] is None
    assert not summary["safety_violated"] and set(summary["pids"]) == {"vehicle_x", "vehicle_y", "supervisor"}
    assert summary["logs"] == str(tmp_path / "logs")


@pytest.mark.parametrize("word", ["(x1)(y2)", "(x1)(y2)(x3y2)"])
def test_a_time_optimal_separation_out_of_range_is_refused_for_every_word(capsys, word):
    # (x1)(y2) is a corner word: its lap skips the grid that checked the separation, so 5 used to pass
    code = main(["simulate", "pattern", "--word", word, "--tuning", "time_optimal", "--separation", "5",
                 "--starts", "1"])
    assert code == 2
    assert "separation delta must be in (0, 1) edge lengths, got 5" in capsys.readouterr().err


def test_agv_run_given_a_graph_file_says_it_is_a_graph(capsys, tmp_path):
    p = tmp_path / "layout.yaml"
    p.write_text("vertices: {A: [0, 0], B: [1, 0]}\nedges: {ab: [A, B]}\n")
    err = _refused(capsys, "run", str(p), "--duration", "1")
    assert "is a guide-path graph" in err and "agv graph show" in err


@pytest.mark.parametrize("argv", [
    ["simulate", "fleet", "--graph", "demo", "--agvs", "2.5", "--json"],
    ["simulate", "fleet", "--graph", "demo", "--agvs", "2", "--fairness", "abc", "--json"],
    ["graph", "show", "--json"],
])
def test_a_usage_error_with_json_is_one_json_object_too(argv, capsys):
    # README, "CLI conventions": exit 2, argparse's message on stderr, and with --json also
    # {"error": MESSAGE} on stdout -- for argparse's own errors as for the commands' refusals.
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    out, err = capsys.readouterr()
    message = json.loads(out)["error"]
    assert message and message in err and "usage:" in err


def test_a_usage_error_without_json_prints_no_json(capsys):
    with pytest.raises(SystemExit):
        main(["simulate", "fleet", "--graph", "demo", "--agvs", "2.5"])
    out, err = capsys.readouterr()
    assert out == "" and "invalid int value: '2.5'" in err


@pytest.mark.parametrize("argv, usage", [
    (["plot", "fleet", "--bogus"], "usage: agv plot fleet"),
    (["simulate", "fleet", "--graph", "demo", "--agvs", "2", "--foo"], "usage: agv simulate fleet"),
    (["graph", "show", "demo", "extra"], "usage: agv graph show"),
])
def test_an_unknown_argument_is_reported_with_its_commands_usage(argv, usage, capsys):
    # argparse reports a subcommand's unknown arguments from the top-level parser, with
    # 'usage: agv [-h] COMMAND ...', which does not list the options the user was looking for.
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert usage in err and "unrecognized arguments: " + argv[-1] in err


@pytest.mark.parametrize("argv, words", [
    (["simulate", "circulating", "--starts", "2", "--seed", "-1"], "--seed must be a non-negative integer"),
    (["simulate", "pattern", "--word", "(x1)(y2)", "--seed", "-1"], "--seed must be a non-negative integer"),
    (["simulate", "pattern", "--word", "(x1)(y2)", "--starts", "100000000", "--duration", "1"],
     "--starts must be from 1 to 100000"),
    (["simulate", "circulating", "--max-step", "1e-9"], "--max-step must be in [1e-05, 0.5]"),
    (["simulate", "pattern", "--word", "(x1)(y2)", "--duration", "1e9"], "at most 100000"),
])
def test_batch_simulations_refuse_unbounded_work_and_bad_seeds(argv, words, capsys):
    # A negative seed reached numpy (a traceback); 1e8 starts took 12 GB; 1e9 time units or a
    # 1e-9 step ran without end.
    assert main([*argv, "--json"]) == 2
    out, err = capsys.readouterr()
    assert words in err and words in json.loads(out)["error"]


def test_a_vehicle_on_another_graph_than_the_supervisor_is_refused(tmp_path):
    longer = tmp_path / "y_long.yaml"
    longer.write_text("name: Y\nvertices: {v0: [0, 0], v1: [2, 0], v2: [-1, 1.7], v3: [-1, -1.7]}\n"
                      "edges:\n  e1: {tail: v0, head: v1, length: 2.0}\n  e2: {tail: v0, head: v2, length: 2.0}\n"
                      "  e3: {tail: v0, head: v3, length: 2.0}\n")
    with pytest.raises(ConfigError, match=r"node 'vehicle_x' runs on graph '.*y_long.yaml', the supervisor on "
                                          r"'Y', and they differ .*give every node the same graph"):
        _check(_config(tmp_path, x=f", graph: {longer}"))
    with pytest.raises(ConfigError, match=r"node 'vehicle_x' runs on graph 'demo', the supervisor on 'Y'"):
        _check(_config(tmp_path, x=", graph: demo, initial_edge: a"))
    same = tmp_path / "y_same.yaml"   # the same layout by another name: taken
    same.write_text(longer.read_text().replace("2.0", "1.0").replace("[2, 0]", "[1, 0]"))
    assert len(_check(_config(tmp_path, x=f", graph: {same}"))) == 2


def test_a_vehicle_watching_peers_that_are_not_the_other_agvs_is_refused(tmp_path):
    with pytest.raises(ConfigError, match=r"node 'vehicle_x' watches peers 'q', which are not the other AGVs "
                                          r"of the supervisor \(x, y\).*give peers from y, or none"):
        _check(_config(tmp_path, x=", peers: [q]"))
    assert len(_check(_config(tmp_path, x=", peers: [x, y]"))) == 2   # its own id: skipped, harmless
    assert len(_check(_config(tmp_path, x=", peers: [y]"))) == 2


def test_agv_run_has_each_vehicle_watch_the_other_agvs_unless_the_config_names_its_peers(tmp_path):
    """With no peers a vehicle watches every state topic: one message on a made-up id would be an
    obstacle for ever. A run knows its AGVs: each vehicle watches the others, and only them."""
    from agv_graph_control.cli.run import check_run

    def peers(run):
        return {name: params.get("peers") for name, kind, params in run.nodes if kind == "vehicle"}

    assert peers(check_run(_config(tmp_path))) == {"vehicle_x": ["y"], "vehicle_y": ["x"]}
    assert "peers:\n    - 'y'" in check_run(_config(tmp_path)).node_params()  # quoted: not a boolean
    assert peers(check_run(_config(tmp_path, y=", peers: [x]"))) == {"vehicle_x": ["y"], "vehicle_y": ["x"]}


def test_a_lone_vehicle_of_a_run_discovers_no_peers_unless_the_config_says_so():
    """One AGV (mode single): no peers to give, and discovery would take a made-up id as a vehicle."""
    from agv_graph_control.cli.run import check_run
    from agv_graph_control.nodes.run_config import with_peers

    [vehicle] = [p for _, kind, p in check_run(Path(__file__).resolve().parents[1] / "config" / "single_demo.yaml").nodes if kind == "vehicle"]
    assert vehicle["discover_peers"] is False and "peers" not in vehicle
    nodes = [("vehicle_x", "vehicle", {"agv_id": "x", "discover_peers": True})]
    assert with_peers(nodes, {}, ["x"]) == nodes   # the config's own choice stays
    assert with_peers([("v", "vehicle", {"agv_id": "x"})], {"discover_peers": True}, ["x"])[0][2] == {"agv_id": "x"}


def test_a_misspelled_mode_is_refused_before_the_start_naming_the_nearest_mode(tmp_path):
    from agv_graph_control.nodes.run_config import ConfigError, check_run

    cfg = tmp_path / "typo.yaml"
    cfg.write_text("supervisor:\n  ros__parameters: {mode: circulatng}\n")
    with pytest.raises(ConfigError, match="mode 'circulatng' is no mode; did you mean 'circulating'"):
        check_run(cfg)
