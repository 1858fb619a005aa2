"""With the real ros2launch and launch_ros (not on PyPI; built from their sources into a venv
beside the package, docs/ros.md "ros2 launch with autostart:=false"): ``ros2 launch
agv_graph_control agv_launch.py config:=circulating autostart:=false`` brings the managed nodes up
unconfigured, publishing nothing; ``ros2 lifecycle set`` configures them (inactive) and
activates them (active); then the system runs: docking events, both vehicles' states, the
separation kept. Ctrl-C (SIGINT) ends the launch and every node cleanly.

Skipped, saying why, where launch_ros, ros2launch or the ``ros2`` command are not installed (the
project's venv and CI: the product never depends on them). Run it with that venv's python:
``/path/to/ros2-venv/bin/python -m pytest -q test/test_ros_launch_real.py``.

Every wait is bounded and waits for the very data asserted on; the launch process is ended by
its PID (SIGINT; its process group by SIGKILL only if something is left after the deadline).
"""

import importlib.util
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

ROS2 = Path(sys.executable).with_name("ros2")
_MISSING = [m for m in ("launch", "launch_ros", "ros2launch", "ros2lifecycle") if importlib.util.find_spec(m) is None]
pytestmark = [
    pytest.mark.ros,
    pytest.mark.skipif(bool(_MISSING), reason=f"needs the real ros2 launch tools: {', '.join(_MISSING)} not "
                       "importable (not on PyPI: build launch, launch_ros and ros2cli from their jazzy sources "
                       "into a venv beside the package, docs/ros.md \"ros2 launch with autostart:=false\")"),
    pytest.mark.skipif(not ROS2.exists(), reason=f"needs the ros2 command beside {sys.executable}"),
]

WAIT = 60.0       # generous: a busy machine (each ros2 command starts a Python process)
NODES = ("vehicle_x", "vehicle_y", "supervisor")


def _env():
    from agv_graph_control.process_client import RUNNER_PID_ENV, RUNNER_PIPE_ENV

    env = dict(os.environ)
    for k in (RUNNER_PID_ENV, RUNNER_PIPE_ENV):  # the launched nodes are the launch's, not a runner's
        env.pop(k, None)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)  # the venv: share/ament_index, share/agv_graph_control
    return env


def _ros2(*args, env) -> str:
    done = subprocess.run([str(ROS2), *args], capture_output=True, text=True, timeout=WAIT, env=env,
                          stdin=subprocess.DEVNULL)
    return (done.stdout + done.stderr).strip()


def _lifecycle(env, *args, expect: str, launch) -> str:
    """``ros2 lifecycle ARGS --no-daemon`` until its output starts with (get) or contains (set)
    ``expect``, within WAIT: without the daemon each command discovers the graph anew, and on a
    busy machine its spin may end before it saw the node ("Node not found"), so it is asked again
    (a wrong answer too, until WAIT: then the error names the last one)."""
    end = time.monotonic() + WAIT
    out = ""
    while time.monotonic() < end:
        out = _ros2("lifecycle", *args, "--no-daemon", "--spin-time", "2", env=env)
        if out.startswith(expect) or (args[0] == "set" and expect in out):
            return out
        time.sleep(0.5)  # "Node not found" (not discovered yet), or a transition not done yet
    raise AssertionError(f"ros2 lifecycle {' '.join(args)}: {out!r}, expected {expect!r}; the launch's log ends: "
                         f"{launch.log_tail(8)}")


def test_ros2_launch_autostart_false_then_ros2_lifecycle_set_runs_the_system(ros_env, ros_probe, tmp_path):
    from agv_graph_control.process_client import NodeProcess

    env = _env()
    probe = ros_probe
    launch = NodeProcess("ros2_launch", [str(ROS2), "launch", "agv_graph_control", "agv_launch.py",
                                         "config:=circulating", "autostart:=false"],
                         tmp_path / "launch.log", env=env)
    try:
        # Up and unconfigured: `ros2 lifecycle get` answers "unconfigured [1]" for each.
        for n in NODES:
            _lifecycle(env, "get", f"/{n}", expect="unconfigured [1]", launch=launch)
        # Unconfigured: no publisher of states or of /agv/cspace exists at all.
        assert probe.count_publishers("/agv/x/state") == 0 and probe.count_publishers("/agv/cspace") == 0
        for n in NODES:
            _lifecycle(env, "set", f"/{n}", "configure", expect="Transitioning successful", launch=launch)
        for n in NODES:
            _lifecycle(env, "get", f"/{n}", expect="inactive [2]", launch=launch)
        for n in NODES:
            _lifecycle(env, "set", f"/{n}", "activate", expect="Transitioning successful", launch=launch)
        for n in NODES:
            _lifecycle(env, "get", f"/{n}", expect="active [3]", launch=launch)

        # The system runs: docking events, states of both vehicles, the separation kept.
        probe.wait_for_events(2, WAIT)
        probe.wait_for(lambda: set(probe.states()) == {"x", "y"} and probe.separations(), WAIT,
                       "states of x and y")
        assert min(probe.separations()) >= 0.1 - 1e-9
    finally:
        code = launch.stop(signal.SIGINT, 30.0)
        try:
            os.killpg(launch.pid, signal.SIGKILL)  # the launch's own group: anything it left behind
        except ProcessLookupError:
            pass
    log = launch.log()
    assert code == 0, log[-3000:]
    for n in ("vehicle-1", "vehicle-2", "supervisor-3"):
        assert f"[{n}]: process has finished cleanly" in log, log[-3000:]
