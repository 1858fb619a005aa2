"""The executors of the node processes (issue 17, "2 ms loops"): ``AGV_EXECUTOR``.

Every node started by `agv_graph_control.nodes.common.main_for` spins rclpy's events executor
by default, the single-threaded one on request. Both must run the same system with the same
guarantees: the circulating demo at 200 Hz docks its symbols in order, the vehicles keep the
separation, and a SIGINT still makes each vehicle's protective stop before it exits. No timing
is asserted here (`benchmarks/bench_ros.py` prints the latencies).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest

from agv_graph_control.nodes.common import DEFAULT_EXECUTOR, EXECUTOR_ENV, EXECUTORS, executor_kind

pytestmark = pytest.mark.timeout(240)

MIN_SEP = 0.1


def test_executor_kind_reads_the_environment():
    assert executor_kind({}) == DEFAULT_EXECUTOR == "events"
    assert executor_kind({EXECUTOR_ENV: " Single "}) == "single"
    assert executor_kind({EXECUTOR_ENV: ""}) == DEFAULT_EXECUTOR
    with pytest.raises(ValueError, match="give one of events, single"):
        executor_kind({EXECUTOR_ENV: "multi"})


def test_agv_run_compose_refuses_what_it_cannot_compose(capsys):
    from agv_graph_control.cli.main import main

    assert main(["run", "fleet_demo", "--compose"]) == 2
    assert "--compose applies to run configs" in capsys.readouterr().err
    assert main(["run", "circulating", "--compose", "--remap", "supervisor:/agv/x/cmd:=/agv/x/cmd_raw"]) == 2
    assert "--remap names supervisor, which --compose puts into one process" in capsys.readouterr().err


def test_composed_refuses_a_bad_node_list():
    from agv_graph_control.nodes.composed import main, parse_nodes

    assert parse_nodes("vehicle:vehicle_x, supervisor:supervisor") == [("vehicle", "vehicle_x"),
                                                                      ("supervisor", "supervisor")]
    for bad, words in (("scheduler:scheduler", "KIND one of vehicle, supervisor"),
                       ("vehicle_x", "give KIND:NAME"), ("vehicle:a,vehicle:a", "every node name once")):
        with pytest.raises(ValueError, match=words):
            parse_nodes(bad)
    assert main(["composed", "--nodes", "monitor:m"]) == 2


def test_a_bad_executor_refuses_the_start_with_the_accepted_values(ros_env):
    env = dict(os.environ, **{EXECUTOR_ENV: "multithreaded"})
    res = subprocess.run([sys.executable, "-m", "agv_graph_control.nodes.vehicle", "--ros-args", "-p",
                          "agv_id:=x"], env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2, res.stdout + res.stderr
    assert "AGV_EXECUTOR='multithreaded'" in res.stderr and "events, single" in res.stderr, res.stderr


def test_a_node_with_a_guard_condition_falls_back_to_the_single_threaded_executor(ros_env):
    import rclpy

    from agv_graph_control.nodes.common import executor_for

    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx)
    try:
        plain = rclpy.create_node("executor_plain", context=ctx)
        guarded = rclpy.create_node("executor_guarded", context=ctx)
        guarded.create_guard_condition(lambda: None)
        assert executor_for(plain, "events") == "events"
        assert executor_for(guarded, "events") == "single"
        assert executor_for(guarded, "single") == "single"
        plain.destroy_node()
        guarded.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


# The default executor runs every other ROS test of the suite: its case here is `extended`.
@pytest.mark.parametrize("kind", [pytest.param(k, marks=pytest.mark.extended) if k == DEFAULT_EXECUTOR else k
                                  for k in EXECUTORS])
def test_the_circulating_system_at_200_hz_runs_and_stops_safely_on_each_executor(ros_probe, processes, kind):
    env = dict(os.environ, **{EXECUTOR_ENV: kind})
    common = {"graph": "Y", "rate_hz": 200.0, "min_separation": MIN_SEP}
    vehicles = {i: processes.node("vehicle", f"vehicle_{i}", {**common, "agv_id": i, "initial_edge": "e1",
                                                               "initial_position": p}, env=env)
                for i, p in (("x", 0.2), ("y", 0.6))}
    processes.node("supervisor", "supervisor", {**common, "mode": "circulating", "agv_ids": ["x", "y"]}, env=env)

    ros_probe.wait_for_events(4, 120.0)
    ks = [e["index"] for e in ros_probe.events()]
    assert all((k1 - k0) % 12 == 1 for k0, k1 in zip(ks, ks[1:])), ks
    # Every state the probe received, each judged at its own stamp (the supervisor's and the
    # monitor's judgement): never closer than min_separation.
    least = ros_probe.wait_for_separation(30.0)
    assert least >= MIN_SEP, least
    st = ros_probe.wait_for(lambda: (s := ros_probe.statuses().get("x")) and s.get("commands", 0) > 0 and s,
                            30.0, "x's status counting the commands it took")
    assert st["refused"] == 0, st

    # SIGINT: each vehicle brakes to rest, publishes that protective stop (kind halt), exits 0.
    for i, p in vehicles.items():
        assert processes.end(p, signal.SIGINT, timeout=30.0) == 0, processes.log(p)
        last = ros_probe.wait_for(lambda i=i: (d := (ros_probe.json(f"/agv/{i}/status") or [{}])[-1])
                                  .get("stop_kind") == "halt" and d, 30.0, f"{i}'s halt status")
        assert last["state"] == "protective_stop", last
        ros_probe.wait_for(lambda i=i: ros_probe.get(f"/agv/{i}/state")[-1][1].velocity[0] == 0.0, 30.0,
                           f"{i}'s last state at rest")


def _summary(log: str) -> dict:
    """The ``agv run --json`` summary: the last line of its output that is a JSON object."""
    for line in reversed(log.strip().splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    raise AssertionError(f"no JSON summary in the runner's output:\n{log[-2000:]}")


def _halted(probe, who: str) -> dict:
    """Wait for ``who``'s halt status and for its last state to be at rest; return the status."""
    last = probe.wait_for(lambda: (d := (probe.json(f"/agv/{who}/status") or [{}])[-1]).get("stop_kind") == "halt"
                          and d, 30.0, f"{who}'s halt status")
    probe.wait_for(lambda: probe.get(f"/agv/{who}/state")[-1][1].velocity[0] == 0.0, 30.0,
                   f"{who}'s last state at rest")
    return last


def test_agv_run_compose_runs_the_circulating_demo_in_one_process(ros_probe, processes, tmp_path):
    runner = processes.start([sys.executable, "-m", "agv_graph_control.cli.main", "run", "circulating", "--compose",
                              "--json", "--log-dir", str(tmp_path / "logs")], "agv_run")
    ros_probe.wait_for_events(4, 120.0)
    ks = [e["index"] for e in ros_probe.events()]
    assert all((k1 - k0) % 12 == 1 for k0, k1 in zip(ks, ks[1:])), ks
    least = ros_probe.wait_for_separation(30.0)
    assert processes.end(runner, signal.SIGINT, timeout=60.0) == 0, processes.log(runner)
    summary = _summary(processes.log(runner))
    assert set(summary["pids"]) == {"composed"}, summary["pids"]  # one process for the three nodes
    # What the composed process ran under (docs/ros.md, "Real-time scheduling"): SCHED_FIFO 40 where
    # this machine permits it, else normal scheduling with the refusal quoted.
    from agv_graph_control.nodes.realtime import rt_permitted

    assert set(summary["realtime"]) == {"composed"}, summary
    assert summary["realtime"]["composed"] == "fifo 40" if rt_permitted() else \
        summary["realtime"]["composed"].startswith("other (refused: EPERM"), summary["realtime"]
    assert not summary["safety_violated"] and summary["failure"] is None, summary
    assert least >= summary["min_separation_allowed"], least
    for who in "xy":
        assert _halted(ros_probe, who)["state"] == "protective_stop"
    log = (tmp_path / "logs" / "composed.log").read_text()
    assert "composed: vehicle_x, vehicle_y, supervisor in process" in log, log[-2000:]


def test_a_callback_error_in_the_composed_supervisor_stops_every_vehicle(ros_probe, processes, tmp_path):
    """A bug of the supervisor (an exception in its control step, injected once the probe has seen
    both vehicles moving) ends the composed process only after each vehicle of it has braked to
    rest and said so."""
    params = {"/**": {"ros__parameters": {"graph": "Y", "rate_hz": 200.0, "min_separation": MIN_SEP}},
              "vehicle_x": {"ros__parameters": {"agv_id": "x", "initial_edge": "e1", "initial_position": 0.2}},
              "vehicle_y": {"ros__parameters": {"agv_id": "y", "initial_edge": "e1", "initial_position": 0.6}},
              "supervisor": {"ros__parameters": {"mode": "circulating", "agv_ids": ["x", "y"]}}}
    path = tmp_path / "composed.yaml"
    path.write_text(json.dumps(params))  # JSON is YAML
    trigger = tmp_path / "break-the-supervisor"
    script = (
        "import os, sys\n"
        "from agv_graph_control.nodes import composed, supervisor\n"
        "control = supervisor.SupervisorNode.control\n"
        "def broken(self, *a, **kw):\n"
        f"    if os.path.exists({str(trigger)!r}):\n"
        "        raise RuntimeError('injected supervisor bug')\n"
        "    return control(self, *a, **kw)\n"
        "supervisor.SupervisorNode.control = broken\n"
        "sys.exit(composed.main(['composed', '--nodes', 'vehicle:vehicle_x,vehicle:vehicle_y,supervisor:supervisor', "
        f"'--ros-args', '--params-file', {str(path)!r}]))\n")
    proc = processes.start([sys.executable, "-c", script], "composed")
    ros_probe.wait_for(lambda: all((s := ros_probe.statuses().get(i)) and s["state"] == "moving" for i in "xy"),
                       90.0, "both composed vehicles moving")
    trigger.write_text("now")
    ros_probe.wait_for(lambda: proc.poll() is not None, 120.0, "the composed process to end after the injected bug")
    assert proc.returncode == 1, processes.log(proc)
    log = processes.log(proc)
    assert "callback error, stopping every node of this process" in log and "injected supervisor bug" in log, log[-3000:]
    for who in "xy":
        st = _halted(ros_probe, who)
        assert st["state"] == "protective_stop" and "callback error" in st["reason"], st
