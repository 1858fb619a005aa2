"""The shared process client (`agv_graph_control.process_client`): commands, deadlines, stop by PID.

Pure: the processes here are small Python scripts, no ROS.
"""

from __future__ import annotations

import os
import signal
import sys
import time

import pytest

from agv_graph_control.process_client import (NodeProcess, ProcessGroup, node_command, ros_parameter,
                                              stop_all, wait_until)

# SIGINT's handler set explicitly: a child inherits an ignored SIGINT from a parent started in
# the background by a shell (`make test-fast &`), and Python then keeps ignoring it.
SLEEPER = ("import signal, time; signal.signal(signal.SIGINT, signal.default_int_handler); "
           "print('ready', flush=True); time.sleep(60)")
STUBBORN = ("import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); print('ready', flush=True); "
            "time.sleep(60)")


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


@pytest.mark.parametrize("value, text", [("Y", "'Y'"), ("it's", "'it''s'"), (True, "true"), (False, "false"),
                                         (50, "50"), (0.2, "0.2"), (["x", "y"], "['x','y']"),
                                         ([1.5, 2], "[1.5,2]")])
def test_ros_parameter_writes_what_rcl_reads_back_as_given(value, text):
    assert ros_parameter(value) == text


def test_node_command_is_the_runners_command_line():
    cmd = node_command("vehicle", "vehicle_x", params_file="/p.yaml", params={"agv_id": "x", "rate_hz": 50.0},
                       python="py")
    assert cmd == ["py", "-m", "agv_graph_control.nodes.vehicle", "--ros-args", "-r", "__node:=vehicle_x",
                   "--params-file", "/p.yaml", "-p", "agv_id:='x'", "-p", "rate_hz:=50.0"]


def test_wait_until_returns_the_value_or_names_what_was_seen():
    calls = []
    assert wait_until(lambda: calls.append(1) or (len(calls) >= 3 and "yes"), 5.0, "three calls") == "yes"
    t0 = time.monotonic()
    with pytest.raises(TimeoutError, match=r"^timed out after 0.2 s waiting for the moon; seen: 2 stars$"):
        wait_until(lambda: False, 0.2, "the moon", lambda: "2 stars")
    # Not before the deadline; the upper bound only says "not hung" (a busy machine is slow).
    assert 0.2 <= time.monotonic() - t0 < 30.0


def test_wait_until_ends_early_when_the_check_raises():
    def check():
        raise RuntimeError("node died")

    t0 = time.monotonic()
    with pytest.raises(RuntimeError, match="node died"):
        wait_until(lambda: False, 30.0, "never", check=check)
    assert time.monotonic() - t0 < 15.0  # at the first poll, long before the 30 s deadline


def test_node_process_waits_for_its_log_and_stops_by_pid(tmp_path):
    p = NodeProcess("sleeper", [sys.executable, "-c", SLEEPER], tmp_path / "sleeper.log")
    p.wait_for_log("ready", 30.0)
    assert p.alive() and os.getpgid(p.pid) == p.pid  # its own session and process group
    assert p.describe() == f"sleeper (pid {p.pid}): running"
    code = p.stop()
    assert code == -signal.SIGINT and _gone(p.pid)
    assert p.stop() == code  # idempotent


def test_stop_escalates_to_sigkill_after_the_deadline(tmp_path):
    p = NodeProcess("stubborn", [sys.executable, "-c", STUBBORN], tmp_path / "stubborn.log")
    p.wait_for_log("ready", 30.0)
    t0 = time.monotonic()
    assert p.stop(timeout=0.5) == -signal.SIGKILL
    # Not before the deadline; the upper bound only says "not hung" (a busy machine is slow).
    assert 0.5 <= time.monotonic() - t0 < 30.0 and _gone(p.pid)


def test_wait_for_log_of_a_process_that_exits_says_how_it_ended(tmp_path):
    p = NodeProcess("quitter", [sys.executable, "-c", "print('bad parameter'); raise SystemExit(2)"],
                    tmp_path / "quitter.log")
    with pytest.raises(RuntimeError, match=r"'ready' in the log of quitter \(pid \d+\) exited with code 2; "
                                           r"its log \(.*quitter.log\) ends:\nbad parameter"):
        p.wait_for_log("ready", 30.0)


@pytest.mark.slow
def test_process_group_ends_every_process_with_one_deadline(tmp_path):
    with ProcessGroup(tmp_path) as group:
        a = group.start([sys.executable, "-c", STUBBORN], "stubborn")
        b = group.start([sys.executable, "-c", STUBBORN], "stubborn")
        c = group.start([sys.executable, "-c", SLEEPER], "sleeper")
        for p in (a, b, c):
            p.wait_for_log("ready", 30.0)
        assert (a.log_path.name, b.log_path.name) == ("stubborn.log", "stubborn.1.log")
        assert group.by_name("stubborn") is b
        with pytest.raises(KeyError, match="no process 'nope'; started: stubborn, stubborn, sleeper"):
            group.by_name("nope")
        t0 = time.monotonic()
        stop_all([a, b], timeout=4.0)
        # One deadline for both (about 4 s), not 4 s each (8 s or more): the margin is a busy
        # machine's, the difference between the two is what is tested.
        assert 4.0 <= time.monotonic() - t0 < 8.0
        assert group.dead() == [a, b]
    assert _gone(c.pid) and c.returncode == -signal.SIGINT


def test_process_group_ends_its_processes_when_the_block_raises(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        with ProcessGroup(tmp_path) as group:
            p = group.start([sys.executable, "-c", SLEEPER], "sleeper")
            p.wait_for_log("ready", 30.0)
            raise KeyboardInterrupt
    assert _gone(p.pid)


def test_every_starter_of_node_processes_uses_this_client():
    """One implementation (issue 12): the runner, the ROS period measurement, the ROS benchmark,
    the testing API and the test fixtures start and stop processes only through the client."""
    import ast

    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    users = ["agv_graph_control/nodes/runner.py", "agv_graph_control/baselines/ros_period.py",
             "benchmarks/bench_ros.py", "agv_graph_control/testing/agv_system.py", "test/conftest.py"]
    for rel in users:
        tree = ast.parse(open(os.path.join(repo, rel), encoding="utf-8").read())
        names = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        names |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
        assert "subprocess" not in names, rel
        assert "agv_graph_control.process_client" in names, rel
