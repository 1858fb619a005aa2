"""Over ROS: ``use_sim_time`` is honoured. The ``clock`` node publishes /clock; the vehicles and the
supervisor started with ``use_sim_time: true`` stamp, time and integrate on it: their states carry
the simulated time, and while the clock is paused (SIGSTOP) no node acts at all, then the system
goes on when it resumes (SIGCONT).

Every wait is bounded and waits for the very data it asserts on; every process is ended by its
PID (conftest fixtures). The achieved real-time factor is printed (not asserted: a busy machine).
"""

import signal
import time

import pytest

rclpy = pytest.importorskip("rclpy")

from rosgraph_msgs.msg import Clock  # noqa: E402

WAIT = 60.0
START = 1000.0  # the clock's start: far from the wall clock's 1.8e9 s, so the two cannot be confused


def _observe(seconds):
    """An observation window (what must not happen in it is asserted after), not a synchronization."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        time.sleep(0.05)


def test_nodes_on_simulated_time_follow_the_clock(processes, ros_probe):
    probe = ros_probe
    probe.subscribe(Clock, "/clock", "clock")
    sim = {"use_sim_time": True, "graph": "Y", "max_speed": 1.0, "rate_hz": 50.0}
    clock = processes.node("clock", "clock", {"real_time_factor": 2.0, "rate_hz": 200.0, "start_time": START})
    for agv, pos in (("x", 0.2), ("y", 0.6)):
        processes.node("vehicle", f"vehicle_{agv}", {**sim, "agv_id": agv, "initial_edge": "e1",
                                                     "initial_position": pos, "command_timeout": 0.5})
    processes.node("supervisor", "supervisor", {**sim, "mode": "circulating", "agv_ids": ["x", "y"],
                                                "state_timeout": 0.5, "min_separation": 0.1})
    probe.wait_for_events(3, WAIT)
    probe.wait_for(lambda: set(probe.states()) == {"x", "y"} and probe.get("/clock"), WAIT, "states and /clock")
    clocks = probe.get("/clock")
    latest = clocks[-1][1].clock.sec + clocks[-1][1].clock.nanosec * 1e-9
    for agv, st in probe.states().items():
        # Stamped on the simulated time, not the wall clock.
        assert START < st.stamp <= latest + 1.0, (agv, st.stamp, latest)
    (w0, c0), (w1, c1) = clocks[0], clocks[-1]
    factor = ((c1.clock.sec - c0.clock.sec) + (c1.clock.nanosec - c0.clock.nanosec) * 1e-9) / (w1 - w0)
    print(f"achieved real-time factor {factor:.2f} (asked 2.0) over {w1 - w0:.1f} s")

    # Paused clock: no timer fires, so no vehicle publishes or moves.
    clock.send_signal(signal.SIGSTOP)
    try:
        # Messages already in flight when the clock stopped land in this first window ...
        _observe(1.0)
        n_clock = len(probe.get("/clock"))
        frozen = {a: len(probe.get(f"/agv/{a}/state")) for a in ("x", "y")}
        # ... and in this one nothing may happen: no /clock, no timer, no state.
        _observe(1.5)
        assert len(probe.get("/clock")) == n_clock
        assert {a: len(probe.get(f"/agv/{a}/state")) for a in ("x", "y")} == frozen
    finally:
        clock.send_signal(signal.SIGCONT)
    events = len(probe.events())
    probe.wait_for(lambda: all(len(probe.get(f"/agv/{a}/state")) > frozen[a] + 10 for a in frozen), WAIT,
                   "states again once the clock resumed")
    probe.wait_for_events(events + 1, WAIT)
    assert min(probe.separations()) >= 0.1 - 1e-9
