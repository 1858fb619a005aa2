"""Over ROS: ``agv run --duration T`` counts T from the system up (every vehicle's state and the
supervisor's /agv/cspace seen), not from the start of the processes; a system that never comes
up ends the run as a failure naming what is missing.

Runs the runner in this process (its children are ended by PID by the runner itself); the
domain comes from the ``ros_env`` fixture.
"""

import json

import pytest

pytest.importorskip("rclpy")

from agv_graph_control.nodes import runner  # noqa: E402
from agv_graph_control.nodes.run_config import check_run, find_config  # noqa: E402


def test_the_duration_counts_from_the_system_up(ros_env, tmp_path):
    rec = tmp_path / "run.jsonl"
    checked = check_run(find_config("circulating"), str(rec), None, None, ())
    summary = runner.run_checked(checked, 3.0, record=str(rec))
    assert summary["ended_by"] == "duration" and summary["failure"] is None, summary
    assert summary["startup"] is not None and summary["startup"] > 0.0
    assert summary["duration"] >= 3.0
    # The recording holds the states of both vehicles for (nearly) the whole duration: counted
    # from the start of the processes, it would have lost their start-up time (seconds).
    records = [json.loads(line) for line in rec.read_text().splitlines()[1:]]
    for agv in ("x", "y"):
        t = [r["t"] for r in records if r["kind"] == "vehicle_state" and r["agv_id"] == agv]
        assert t and max(t) - min(t) >= 3.0 - 0.5, (agv, len(t), t[:1], t[-1:], summary["startup"])


def test_a_system_never_up_ends_the_run_as_a_failure(ros_env, tmp_path, monkeypatch):
    monkeypatch.setattr(runner, "STARTUP_TIMEOUT", 8.0)
    cfg = tmp_path / "unmanaged.yaml"
    text = find_config("circulating").read_text()
    # The supervisor waits unconfigured (a managed node without autostart): no /agv/cspace.
    cfg.write_text(text.replace('    mode: "circulating"\n', '    mode: "circulating"\n    autostart: false\n'))
    assert "autostart: false" in cfg.read_text()
    summary = runner.run_checked(check_run(cfg, None, None, None, ()), 2.0)
    assert summary["ended_by"] == "failure" and summary["startup"] is None
    assert "not up within 8 s" in summary["failure"] and "no /agv/cspace" in summary["failure"], summary
    assert runner.exit_code(summary) == 1
