"""The executors of the node processes (issue 17, "2 ms loops"): ``AGV_EXECUTOR``.

Every node started by `agv_graph_control.nodes.common.main_for` spins rclpy's events executor
by default, the single-threaded one on request. Both must run the same system with the same
guarantees: the circulating demo at 200 Hz docks its symbols in order, the vehicles keep the
separation, and a SIGINT still makes each vehicle's protective stop before it exits. No timing
is asserted here (`benchmarks/bench_ros.py` prints the latencies).
"""

from __future__ import annotations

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


@pytest.mark.parametrize("kind", EXECUTORS)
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
