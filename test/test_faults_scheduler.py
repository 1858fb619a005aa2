"""A 10,000-letter word on /agv/scheduler/jobs is refused at once while the system keeps docking.

Before the bound, the scheduler spent minutes on the word (an exponential search), published no
refusal and followed no docking event. ROS processes (isolated domain); run under the heavy lock.
"""

from __future__ import annotations

import sys
import time

import pytest

pytest.importorskip("rclpy")

from std_msgs.msg import String  # noqa: E402

from agv_graph_control.nodes import topics  # noqa: E402

pytestmark = pytest.mark.timeout(240)


def test_a_huge_job_is_refused_quickly_and_docking_goes_on(ros_probe, processes, tmp_path):
    probe = ros_probe
    probe.subscribe(String, topics.EVENTS, "event")
    probe.subscribe(String, topics.SCHEDULER_STATUS, "latched")
    jobs = probe.publisher(String, topics.SCHEDULER_JOBS, "event")
    cfg = tmp_path / "pattern.yaml"
    # Field time at 3 units a second (a lap of (x1)(y1) takes about 19 units: 6 s).
    cfg.write_text("/**:\n  ros__parameters: {graph: 'Y', rate_hz: 50.0, max_speed: 3.0}\n"
                   "vehicle_x:\n  ros__parameters: {agv_id: 'x', initial_edge: e1, initial_position: 0.3}\n"
                   "vehicle_y:\n  ros__parameters: {agv_id: 'y', initial_edge: e2, initial_position: 0.4}\n"
                   "supervisor:\n  ros__parameters: {mode: pattern, agv_ids: ['x', 'y'], dwell: 0.3, time_scale: 3.0, "
                   "state_timeout: 1.0, min_separation: 0.02}\n"
                   "scheduler:\n  ros__parameters: {jobs: ['(x1)(y1)*1000'], status_period: 0.2}\n")
    runner = processes.start([sys.executable, "-m", "agv_graph_control.cli.main", "run", str(cfg),
                              "--no-monitor", "--duration", "200", "--log-dir", str(tmp_path / "logs")],
                             "runner")
    probe.wait_for(lambda: len(probe.get(topics.EVENTS)) >= 2, 120, "two docking events")
    probe.wait_for(lambda: jobs.get_subscription_count() > 0, 20, "the scheduler's job subscription")
    sent = time.monotonic()
    jobs.publish(String(data="(x1)" * 10_000))

    def refusal():
        for t, m in probe.get(topics.SCHEDULER_STATUS):
            st = __import__("json").loads(m.data)
            if t >= sent and st.get("last_refusal"):
                return st
        return None

    st = probe.wait_for(refusal, 20, "the scheduler's refusal of the huge job")
    assert "at most 16384 characters per message" in st["last_refusal"]["error"]
    assert st["current"]["word"] == "(x1)(y1)" and st["refused"] == 1
    n = len(probe.get(topics.EVENTS))
    probe.wait_for(lambda: len(probe.get(topics.EVENTS)) >= n + 2, 60, "two more docking events after it")
    assert runner.poll() is None
