"""A vehicle node's process runs SCHED_FIFO by default where the machine permits it (issues 13, 17).

The setting and its refusal are test_realtime's; here two real vehicle processes: one with the
default ``realtime_priority`` (every thread, Fast DDS's included, at SCHED_FIFO 40, and its status
and ``/diagnostics`` say so), one with ``realtime_priority:=0`` (normal scheduling). Skipped, with
the reason, where a child process may not take SCHED_FIFO. No timing is asserted.
"""

from __future__ import annotations

import os

import pytest

from agv_graph_control.control.realtime import DEFAULT_PRIORITY

pytestmark = pytest.mark.timeout(180)


def _permitted() -> bool:
    from agv_graph_control.nodes.realtime import rt_permitted

    return rt_permitted(98)


def test_a_vehicle_process_runs_fifo_on_every_thread_by_default(processes, ros_probe):
    if not hasattr(os, "sched_setscheduler") or not _permitted():
        pytest.skip("this machine refuses SCHED_FIFO to a child process (no CAP_SYS_NICE, RLIMIT_RTPRIO 0): "
                    "the vehicle runs on at normal priority, which test_realtime checks")
    from agv_graph_control.nodes.realtime import observed, report

    px = processes.node("vehicle", "vehicle_x", {"agv_id": "x", "initial_edge": "e1", "initial_position": 0.2})
    py = processes.node("vehicle", "vehicle_y", {"agv_id": "y", "initial_edge": "e2", "initial_position": 0.6,
                                                 "realtime_priority": 0})
    fifo = f"fifo {DEFAULT_PRIORITY}"
    ros_probe.wait_for(lambda: ros_probe.statuses().get("x", {}).get("realtime") == fifo
                       and ros_probe.statuses().get("y", {}).get("realtime") == "other", 60,
                       f"x's status realtime {fifo!r} and y's 'other'")
    threads = os.listdir(f"/proc/{px.pid}/task")
    assert len(threads) > 3, threads  # the interpreter, Fast DDS's threads, the executor's
    for t in threads:
        assert os.sched_getscheduler(int(t)) == os.SCHED_FIFO, (t, processes.log(px))
        assert os.sched_getparam(int(t)).sched_priority == DEFAULT_PRIORITY
    assert observed(py.pid) == "other"
    assert report([px, py]) == {"vehicle_x": fifo, "vehicle_y": "other"}
    assert f"scheduling: SCHED_FIFO priority {DEFAULT_PRIORITY} on" in processes.log(px)
    assert "real-time scheduling refused" not in processes.log(px) + processes.log(py)
    assert processes.end(px) == 0 and processes.end(py) == 0
