"""The runner's process faults: kill -9 of the runner ends every node; refusals; log folders.

ROS processes are started (isolated domain, every process ended by PID); run under the heavy lock.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time

import pytest

pytest.importorskip("rclpy")

pytestmark = pytest.mark.timeout(240)

AGV = [sys.executable, "-m", "agv_graph_control.cli.main"]


def _children(pid: int) -> list[int]:
    """Live (not zombie) processes whose parent is ``pid``."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            out.append(int(entry))
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _wait(predicate, timeout, what):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


def test_kill_9_of_the_runner_ends_every_node(processes, ros_probe, tmp_path):
    """Each node makes a visible protective stop ("runner lost"), then exits without a Traceback."""
    from agv_graph_control.nodes import topics

    logs = tmp_path / "logs"
    runner = processes.start(AGV + ["run", "circulating", "--no-monitor", "--log-dir", str(logs)], "runner")
    kids = _wait(lambda: len(k := _children(runner.pid)) == 3 and k, 60, "the runner's three nodes")
    # Moving, and heard by the probe (its subscriptions matched, the supervisor's /agv/cspace's
    # too: its stop is judged below), before the kill.
    ros_probe.wait_for(lambda: all(s.velocity != 0.0 for s in ros_probe.states().values())
                       and len(ros_probe.states()) == 2 and ros_probe.cspace() is not None, 90,
                       "both vehicles moving and the supervisor's /agv/cspace")
    os.kill(runner.pid, signal.SIGKILL)
    killed = time.monotonic()
    runner.wait(timeout=10)
    try:
        _wait(lambda: not any(_alive(k) for k in kids), 30, "the nodes to end after the runner died")
    finally:
        for k in kids:  # only if the test failed: end what the runner left behind, by PID
            if _alive(k):
                os.kill(k, signal.SIGKILL)
    for name in ("vehicle_x", "vehicle_y", "supervisor"):
        log = (logs / f"{name}.log").read_text(errors="replace")
        assert "Traceback" not in log, log
        assert "runner lost" in log, log
    # The nodes' last messages were sent before they exited; the probe's thread may take them in
    # later on a busy machine: wait for them (a deadline), then judge the last ones.
    for agv in ("x", "y"):
        # The vehicle's last status: a protective stop naming the lost runner ...
        ros_probe.wait_for(lambda agv=agv: any("runner lost" in (d.get("reason") or "")
                                               for d in ros_probe.json(topics.status_topic(agv))), 20,
                           f"{agv}'s status naming the lost runner")
        statuses = [d for d in ros_probe.json(topics.status_topic(agv))]
        assert statuses and statuses[-1]["state"] == "protective_stop", statuses[-1:]
        assert "runner lost" in statuses[-1]["reason"]
        # ... and its last state: at rest.
        ros_probe.wait_for(lambda agv=agv: [m for t, m in ros_probe.get(topics.state_topic(agv))
                                            if t >= killed and m.velocity[0] == 0.0], 20,
                           f"a state of {agv} at rest after the kill")
        states = [m for t, m in ros_probe.get(topics.state_topic(agv)) if t >= killed]
        assert states and states[-1].velocity[0] == 0.0, states[-1:]
    ros_probe.wait_for(lambda: any("runner lost" in (d.get("stop") or "") for d in ros_probe.json(topics.CSPACE)),
                       20, "the supervisor's stop naming the lost runner")


def test_a_node_refusing_to_start_gives_exit_2_and_keeps_the_logs(processes, tmp_path):
    # What only the node can judge: a navigation goal on no edge of the graph (a value out of its
    # parameter's range is refused before anything starts, `run_config.check_ranges`).
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("vehicle_x:\n  ros__parameters: {agv_id: x}\n"
                   "vehicle_y:\n  ros__parameters: {agv_id: y, initial_position: 0.9}\n"
                   "supervisor:\n  ros__parameters: {agv_ids: [x, y], mode: navigate, goal: 'x=e9:0.5,y=e2:0.5'}\n")
    env = dict(os.environ, TMPDIR=str(tmp_path))
    p = processes.start(AGV + ["run", str(cfg), "--no-monitor", "--json", "--duration", "60"], "bad", env=env)
    assert p.wait(timeout=120) == 2
    log = processes.log(p)
    assert "agv run: error: a node refused to start: node supervisor exited with code 2" in log, log
    assert "e9" in log
    summary = json.loads(next(line for line in log.splitlines() if line.startswith("{")))
    assert summary["logs"] and os.path.isdir(summary["logs"])
    assert summary["logs"].startswith(str(tmp_path))


def test_a_fleet_node_refusing_to_start_gives_exit_2_and_keeps_the_logs(processes, tmp_path):
    # What no check before the start can see: the dispatcher's queue file in --log-dir is unreadable
    # (left by an earlier run); the dispatcher refuses to start (exit 2), as a run config's node does.
    cfg = tmp_path / "fleet.yaml"
    cfg.write_text("fleet: {graph: loop_spurs, agvs: 2, max_speed: 2.0, max_acceleration: 1.0, "
                   "deceleration: 4.0, dwell: 0.5, vehicles_per_process: 2}\n"
                   "orders: {stream: ''}\nrun: {duration: 60}\n", encoding="utf-8")
    logs = tmp_path / "logs"
    logs.mkdir()
    (logs / "queue.json").write_text("{", encoding="utf-8")
    p = processes.start(AGV + ["run", str(cfg), "--no-monitor", "--json", "--log-dir", str(logs)], "fleet_bad")
    assert p.wait(timeout=120) == 2, processes.log(p)
    log = processes.log(p)
    assert "agv run: error: a node refused to start: node dispatcher exited with code 2" in log
    assert "queue file" in log and "is unreadable" in log
    summary = json.loads(next(line for line in log.splitlines() if line.startswith("{")))
    assert summary["refused_to_start"] and summary["ended_by"] == "failure" and not summary["safety_violated"]
    assert summary["logs"] == str(logs) and (logs / "dispatcher.log").is_file()


def test_the_temporary_log_folder_of_a_good_run_is_removed(processes, tmp_path):
    env = dict(os.environ, TMPDIR=str(tmp_path))
    p = processes.start(AGV + ["run", "circulating", "--no-monitor", "--json", "--duration", "4"], "ok", env=env)
    assert p.wait(timeout=120) == 0, processes.log(p)
    summary = json.loads(next(line for line in processes.log(p).splitlines() if line.startswith("{")))
    assert summary["logs"] is None and not summary["failure"]
    assert not list(tmp_path.glob("agv-run-*"))


def test_a_value_out_of_its_parameters_range_is_refused_before_any_node_starts(tmp_path):
    from agv_graph_control.cli.run import ConfigError, check_run

    cfg = tmp_path / "bad.yaml"
    cfg.write_text("vehicle_x:\n  ros__parameters: {agv_id: x, max_speed: 0.0}\n"
                   "vehicle_y:\n  ros__parameters: {agv_id: y, initial_position: 0.9}\n"
                   "supervisor:\n  ros__parameters: {agv_ids: [x, y]}\n")
    with pytest.raises(ConfigError, match=r"node 'vehicle_x': parameter max_speed out of range: 0 is not in \[1e-06, 100\]"):
        check_run(cfg)
    cfg.write_text("/**:\n  ros__parameters: {rate_hz: -5.0}\n"
                   "vehicle_x:\n  ros__parameters: {agv_id: x}\n"
                   "vehicle_y:\n  ros__parameters: {agv_id: y, initial_position: 0.9}\n"
                   "supervisor:\n  ros__parameters: {agv_ids: [x, y]}\n")
    with pytest.raises(ConfigError, match=r"node '/\*\*': parameter rate_hz out of range: -5"):
        check_run(cfg)


def test_a_word_where_a_number_belongs_is_refused_before_any_node_starts(tmp_path):
    from agv_graph_control.cli.run import ConfigError, check_run, find_config

    text = find_config("circulating_vda5050").read_text()
    bad = tmp_path / "fast.yaml"
    bad.write_text(text.replace("    initial_position: 0.2\n", "    initial_position: 0.2\n    max_speed: fast\n", 1))
    with pytest.raises(ConfigError, match=r"node 'vda5050agv_x': parameter max_speed is a number \(double\), got 'fast'"):
        check_run(bad)
