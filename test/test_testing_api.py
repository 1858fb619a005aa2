"""The public testing API (`agv_graph_control.testing`) and its pytest plugin.

The first tests need no ROS; the ``ros`` ones start the bundled circulating system, and the
last ones run pytest on a user's test file written outside the repository (the issue's
"done when"): it passes, leaves no process behind, fails with a readable message when the
system cannot dock, and cleans up on Ctrl-C.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import os
import re
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from agv_graph_control.cli.run import ConfigError, find_config, read_config
from agv_graph_control.process_client import NodeProcess, wait_until
from agv_graph_control.testing import AgvSystem, merge_overrides


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


# ---------------------------------------------------------------------- no ROS
def test_the_plugin_is_an_installed_pytest11_entry_point(pytestconfig):
    eps = {ep.name: ep.value for ep in importlib.metadata.entry_points(group="pytest11")}
    assert eps.get("agv_graph_control") == "agv_graph_control.testing.pytest_plugin"
    assert pytestconfig.pluginmanager.has_plugin("agv_graph_control")
    names = {line.split(":")[0] for line in pytestconfig.getini("markers")}
    assert {"ros", "slow"} <= names


def test_merge_overrides_applies_per_node_and_common_parameters():
    nodes, common = read_config(find_config("circulating"))
    doc = merge_overrides(nodes, common, {"supervisor": {"min_separation": 0.2}, "/**": {"rate_hz": 100.0}})
    assert doc["supervisor"]["ros__parameters"]["min_separation"] == 0.2
    assert doc["supervisor"]["ros__parameters"]["mode"] == "circulating"  # the rest is kept
    assert doc["/**"]["ros__parameters"] == {"graph": "Y", "max_speed": 1.0, "rate_hz": 100.0}
    assert nodes[2][2]["min_separation"] == 0.1  # the config read is not changed


@pytest.mark.parametrize("overrides, words", [
    ({"supervisr": {"min_separation": 0.2}}, r"the config has no node 'supervisr'; its nodes: vehicle_x, "
                                             r"vehicle_y, supervisor \(or '/\*\*' for every node\)"),
    ({"supervisor": 0.2}, r"overrides\['supervisor'\]: give a mapping of parameter names to values"),
])
def test_merge_overrides_refuses_what_it_cannot_apply(overrides, words):
    nodes, common = read_config(find_config("circulating"))
    with pytest.raises(ValueError, match=words):
        merge_overrides(nodes, common, overrides)


def test_agv_system_checks_config_and_overrides_before_starting_anything(tmp_path):
    with pytest.raises(ConfigError, match=r"config 'no_such_cell' not found: .* circulating"):
        AgvSystem("no_such_cell")
    with pytest.raises(ConfigError, match=r"circulating.yaml with overrides \{'supervisor': \{'min_separation': "
                                          r"'abc'\}\}: node 'supervisor': min_separation 'abc'"):
        AgvSystem("circulating", overrides={"supervisor": {"min_separation": "abc"}}, log_dir=tmp_path / "s")
    system = AgvSystem("circulating", overrides={"supervisor": {"min_separation": 0.2}}, log_dir=tmp_path / "ok")
    assert system.settings == {"node": "supervisor", "agv_ids": ["x", "y"], "graph": "Y", "min_separation": 0.2}
    assert system.mode == "circulating" and system.processes is None and system.pids == {}
    # The nodes read the checked config: each vehicle watches the other AGV (not every topic).
    import yaml

    written = yaml.safe_load(system.params_file.read_text())
    assert written["vehicle_x"]["ros__parameters"]["peers"] == ["y"]
    assert written["vehicle_y"]["ros__parameters"]["peers"] == ["x"]
    assert written["supervisor"]["ros__parameters"]["min_separation"] == 0.2
    system.stop()  # never started: nothing to end
    # A fleet config is no run config: said so, with what to use instead.
    with pytest.raises(ConfigError, match=r"fleet_demo.yaml is a fleet config .*fleet_runner.run_fleet"):
        AgvSystem("fleet_demo")
    for bad in (-1, 233, "7", True):
        with pytest.raises(ValueError, match=r"domain_id .*: give a ROS domain in 0-232"):
            AgvSystem("circulating", domain_id=bad)
    AgvSystem("circulating", domain_id=179).stop()   # as agv run takes it (never started)



@pytest.mark.parametrize("overrides, words", [
    ({"supervisor": {"min_seperation": 0.3}},
     r"node 'supervisor': unknown parameter 'min_seperation'; did you mean 'min_separation'\? a supervisor has: "),
    ({"/**": {"max_sped": 2.0}},
     r"'/\*\*': parameter 'max_sped' is declared by none of the nodes \(supervisor, vehicle\); "
     r"did you mean 'max_speed'\? known: "),
])
def test_agv_system_refuses_a_misspelled_override_as_agv_run_refuses_it(tmp_path, overrides, words):
    """A misspelled parameter used to be written beside the right one and the system started on the
    default; `agv run` refuses the same typo in a config, with the same message."""
    import json

    from agv_graph_control.nodes.run_config import check_run

    with pytest.raises(ConfigError, match=r"circulating.yaml with overrides .*: " + words) as refused:
        AgvSystem("circulating", overrides=overrides, log_dir=tmp_path / "s")
    # What `agv run` says of a config file with the same parameter in it (before anything starts).
    nodes, common = read_config(find_config("circulating"))
    config = tmp_path / "typo.yaml"
    config.write_text(json.dumps(merge_overrides(nodes, common, overrides)))
    with pytest.raises(ConfigError) as by_run:
        check_run(config)
    label = f"{find_config('circulating')} with overrides {overrides}"
    assert str(refused.value) == str(by_run.value).replace(str(config), label)
    assert not list((tmp_path / "s").glob("*.log"))  # no node was started

def test_goal_topics_of_the_probe_are_the_controllers_own():
    pytest.importorskip("rclpy")
    from agv_graph_control.control.modes import MODES, make_controller
    from agv_graph_control.graph import load_graph
    from agv_graph_control.nodes.system_probe import GOAL_TOPICS
    from agv_graph_control.nodes.topics import goal_topic

    params = {"graph": load_graph("Y"), "dock_tol": 1e-3, "goal": "", "max_speed": 1.0, "dwell": 1.0,
              "dock_min_hold": 0.05, "junction_radius": 0.1, "min_separation": 0.05}
    goals = {"navigate": {"goal": "x=e1:0.6,y=e3:0.3"},
             "single": {"graph": load_graph("demo"), "goal": "spur_n,top,right,spur_e,b,a"}}
    topics = {}
    for mode in MODES:
        topic = goal_topic(make_controller(mode, {**params, **goals.get(mode, {})}).goal_kind)
        if topic:
            topics[mode] = topic
    assert topics == GOAL_TOPICS


# ---------------------------------------------------------------------- ROS
# `extended`: the user's test file below runs agv_system on a config and checks every process ended.
@pytest.mark.ros
@pytest.mark.extended
def test_agv_system_runs_the_circulating_config_and_ends_every_process():
    with AgvSystem("circulating") as system:
        pids, log_dir = dict(system.pids), system.log_dir
        assert set(pids) == {"vehicle_x", "vehicle_y", "supervisor"}
        assert set(system.logs) == set(pids) and "mode circulating" in system.log("supervisor")
        assert system.probe.min_separation() is not None  # start() waited for one (wait_ready)
        symbols = system.probe.wait_for_events(3, timeout=90)
        t_events = system.probe.get_clock().now().nanoseconds * 1e-9
        assert len(symbols) >= 3 and symbols == system.probe.symbols()[:len(symbols)]
        assert len(system.probe.wait_for_events(0, timeout=0.1)) >= 3  # what is there, at once
        k = system.probe.wait_for_symbol(symbols[1], timeout=1)
        assert k == 1
        # The states come on their own topic, maybe after the events: judged up to now, then read.
        assert system.probe.wait_for_separation(timeout=30) >= 0.1
        assert all(s.stamp >= t_events for s in system.probe.states().values())
        assert set(system.probe.positions()) == {"x", "y"}
        assert system.probe.cspace()["mode"] == "circulating"
        with pytest.raises(TimeoutError, match=r"timed out after 0.5 s waiting for docking symbol \(nope\) "
                                               r"\(event 0 on\); seen: \d+ docking events \["):
            system.probe.wait_for_symbol("(nope)", timeout=0.5)
        # What a timeout reports of each vehicle: where, how fast, how many states, how long ago
        # the last came, its status (a stopped vehicle and one whose states stopped coming differ).
        seen = system.probe.describe()
        for agv in ("x", "y"):
            assert re.search(agv + r" e\d:\d\.\d{3} v -?\d\.\d{3} \(\d+ states, last \d+\.\d s ago, "
                             r"status [a-z_]+\)", seen), seen
    assert all(_gone(pid) for pid in pids.values())
    assert not log_dir.exists()  # its own temporary folder, removed after a clean run


def _state(edge: str, position: float, stamp: float):
    from sensor_msgs.msg import JointState

    msg = JointState(name=[edge], position=[position], velocity=[0.0])
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp * 1e9), 1_000_000_000)
    return msg


def test_wait_for_separation_waits_for_the_states_stamped_up_to_the_call(ros_probe):
    """A judged separation is not enough: the states stamped before the call must all be in."""
    import threading

    probe = ros_probe
    now = lambda: probe.get_clock().now().nanoseconds * 1e-9  # noqa: E731
    t = now() - 1.0
    probe._on_state("x", _state("e1", 0.2, t))  # the states' callback, as if received
    probe._on_state("y", _state("e1", 0.7, t))
    assert probe.min_separation() == pytest.approx(0.5)
    # Judged, but nothing stamped since the call: the wait says what it waited for.
    with pytest.raises(TimeoutError, match=r"waiting for the states of x, y stamped from now on .*min "
                                           r"separation 0\.5000"):
        probe.wait_for_separation(timeout=0.3)
    # Vehicles publishing (here: a thread), closer now: the wait returns the least of the run so far.
    stop = threading.Event()

    def publish():
        while not stop.is_set():
            probe._on_state("x", _state("e1", 0.3, now()))
            probe._on_state("y", _state("e1", 0.4, now()))
            stop.wait(0.01)

    feeder = threading.Thread(target=publish, daemon=True)
    feeder.start()
    try:
        assert probe.wait_for_separation(timeout=30) == pytest.approx(0.1)
    finally:
        stop.set()
        feeder.join(timeout=5)
    from agv_graph_control.testing import SystemProbe

    with SystemProbe(("x",), node_name="single_probe") as lone:
        with pytest.raises(ValueError, match="a separation needs two AGVs; this probe watches x"):
            lone.wait_for_separation(timeout=1)


@pytest.mark.ros
def test_a_node_that_dies_ends_the_wait_at_once_naming_it(tmp_path):
    # y keeps a state file, so that started again it resumes where it stopped.
    with AgvSystem("circulating", {"vehicle_y": {"state_file": str(tmp_path / "y.json")}},
                   log_dir=tmp_path) as system:
        system.probe.wait_for_events(1, timeout=90)
        os.kill(system.pids["vehicle_y"], signal.SIGKILL)
        t0 = time.monotonic()
        with pytest.raises(RuntimeError, match=r"node vehicle_y \(pid \d+\) exited with code -9; its log "):
            system.probe.wait_for_events(1000, timeout=60)
        assert time.monotonic() - t0 < 10.0
        # On purpose: stopped and started again, the system goes on.
        system.stop_node("vehicle_y")
        n = len(system.probe.symbols())
        system.restart_node("vehicle_y")
        system.probe.wait_for_events(n + 2, timeout=90)
    assert (tmp_path / "vehicle_y.1.log").is_file()


# The "done when", word for word: min_separation() right after the events is a number
# because start() waited for a judged separation (wait_ready); docs/testing.md advises
# wait_for_separation() for the states of the events' time.
USER_TEST = '''
import json, os

def test_my_cell(agv_system):
    sys = agv_system("circulating")
    open(os.environ["PIDS_FILE"], "a").write(json.dumps(list(sys.pids.values())) + "\\n")
    symbols = sys.probe.wait_for_events(6, timeout=60)
    assert len(symbols) >= 6 and sys.probe.min_separation() >= 0.1

def test_my_cell_that_cannot_dock(agv_system):
    sys = agv_system("circulating", overrides={"/**": {"max_speed": 0.001}})
    open(os.environ["PIDS_FILE"], "a").write(json.dumps(list(sys.pids.values())) + "\\n")
    sys.probe.wait_for_events(6, timeout=10)
'''


def _pids(path) -> list[int]:
    import json

    return [pid for line in path.read_text().splitlines() for pid in json.loads(line)]


@pytest.mark.ros
def test_a_users_test_file_outside_the_repository_passes_fails_readably_and_cleans_up(tmp_path):
    user = tmp_path / "usertest"
    user.mkdir()
    (user / "test_my_cell.py").write_text(USER_TEST)
    pids_file = tmp_path / "pids"
    env = dict(os.environ, PIDS_FILE=str(pids_file))
    env.pop("ROS_DOMAIN_ID", None)
    p = NodeProcess("user_pytest", [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                                    "test_my_cell.py"], tmp_path / "pytest.log", env=env, cwd=user)
    try:
        code = p.wait(timeout=240)
    finally:
        p.stop()
    out = p.log()
    assert code == 1, out
    assert re.search(r"1 failed, 1 passed", out), out
    # The failure says what was awaited and what was seen, and the probe's and nodes' view.
    assert "TimeoutError: timed out after 10 s waiting for 6 docking events; seen: 0 docking events []" in out
    assert "agv_system 0: circulating.yaml" in out and "--- supervisor" in out
    pids = _pids(pids_file)
    assert len(pids) == 6 and all(_gone(pid) for pid in pids)


INTERRUPTED_TEST = '''
import json, os

def test_waits_long(agv_system):
    sys = agv_system("circulating")
    open(os.environ["PIDS_FILE"], "w").write(json.dumps(list(sys.pids.values())) + "\\n")
    sys.probe.wait_for_events(10000, timeout=600)
'''


#: Start Python (the arguments after ``-c`` this) with SIGINT at its default disposition.
SIGINT_DEFAULT = ("import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); "
                  "os.execv(sys.executable, [sys.executable] + sys.argv[1:])")


@pytest.mark.ros
def test_ctrl_c_of_a_users_test_run_ends_every_process(tmp_path):
    user = tmp_path / "usertest"
    user.mkdir()
    (user / "test_interrupted.py").write_text(INTERRUPTED_TEST)
    pids_file = tmp_path / "pids"
    # As from a terminal: SIGINT at its default. A shell without job control starts background
    # jobs with SIGINT ignored, and the ignore is inherited down to this pytest, which would then
    # never see the Ctrl-C (its stack, dumped after 120 s, still in the test's wait).
    p = NodeProcess("user_pytest", [sys.executable, "-c", SIGINT_DEFAULT, "-m", "pytest", "-q", "-p",
                                    "no:cacheprovider", "test_interrupted.py"], tmp_path / "pytest.log",
                    env=dict(os.environ, PIDS_FILE=str(pids_file)), cwd=user)
    try:
        wait_until(lambda: pids_file.exists() and pids_file.read_text().endswith("\n"), 120,
                   "the user's system to start", p.log_tail)
        pids = _pids(pids_file)
        assert all(not _gone(pid) for pid in pids)
        p.send_signal(signal.SIGINT)
        try:
            code = p.wait(timeout=120)
        except subprocess.TimeoutExpired:
            p.send_signal(signal.SIGABRT)  # pytest's faulthandler prints every thread's stack
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=10)
            pytest.fail(f"the user's pytest still ran 120 s after SIGINT; its log:\n{p.log()}")
    finally:
        p.stop()
    assert code == 2 and "KeyboardInterrupt" in p.log(), p.log()
    assert all(_gone(pid) for pid in pids)


BUSY_TEST = '''
import os

def test_busy_loops_run_beside_the_session():
    me = os.getpid()
    children = []
    for task in os.listdir(f"/proc/{me}/task"):
        children += open(f"/proc/{me}/task/{task}/children").read().split()
    busy = [int(c) for c in children if b"getppid" in open(f"/proc/{c}/cmdline", "rb").read()]
    assert len(busy) == 2
    open(os.environ["PIDS_FILE"], "w").write(" ".join(map(str, busy)))
    if os.environ.get("HANG"):
        import time
        time.sleep(120)
'''


@pytest.mark.slow
def test_the_busy_loops_option_starts_and_ends_its_processes_by_pid(tmp_path):
    (tmp_path / "test_busy.py").write_text(BUSY_TEST)
    pids_file = tmp_path / "pids"
    p = NodeProcess("user_pytest", [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                                    "--agv-busy-loops", "2", "test_busy.py"], tmp_path / "pytest.log",
                    env=dict(os.environ, PIDS_FILE=str(pids_file)), cwd=tmp_path)
    try:
        code = p.wait(timeout=120)
    finally:
        p.stop()
    assert code == 0, p.log()
    pids = [int(x) for x in pids_file.read_text().split()]
    assert len(pids) == 2 and all(_gone(pid) for pid in pids)


@pytest.mark.slow
def test_the_busy_loops_end_with_a_session_killed_by_a_signal(tmp_path):
    """A session that cannot run its cleanup (SIGKILL) must not leave its busy loops behind."""
    (tmp_path / "test_busy.py").write_text(BUSY_TEST)
    pids_file = tmp_path / "pids"
    p = NodeProcess("user_pytest", [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                                    "--agv-busy-loops", "2", "test_busy.py"], tmp_path / "pytest.log",
                    env=dict(os.environ, PIDS_FILE=str(pids_file), HANG="1"), cwd=tmp_path)
    try:
        wait_until(lambda: pids_file.exists() and len(pids_file.read_text().split()) == 2, 120.0,
                   "the session's busy loops")
        pids = [int(x) for x in pids_file.read_text().split()]
        os.kill(p.pid, signal.SIGKILL)
        wait_until(lambda: all(_gone(pid) for pid in pids), 60.0, "the busy loops to end",
                   lambda: os.popen(f"ps -o pid,ppid,stat,cmd -p {pids[0]},{pids[1]},{p.pid}").read())
    finally:
        p.stop()


@pytest.mark.slow
def test_the_quick_tier_selects_no_test_that_starts_ros():
    """`-m "not ros and not slow"` (make test-fast) leaves out every test that starts ROS processes."""

    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    res = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider",
                          "-m", "not ros and not slow", "test", "examples"], cwd=repo, capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    ids = [line for line in res.stdout.splitlines() if "::" in line]
    assert len(ids) > 300
    ros_files = ("examples/", "test/test_ros_system.py", "test/test_ros_pattern.py", "test/test_ros_navigate.py",
                 "test/test_ros_scheduler.py", "test/test_ros_single.py", "test/test_plot_recording_ros.py",
                 "test/test_ros_period.py::test_ros", "test/test_ros_period.py::test_time_tuned")
    assert not [i for i in ids if i.startswith(ros_files)]
    assert not [i for i in ids if "test_testing_api.py::test_a_users_test_file" in i]


HOLDER = '''
import sys, time
from agv_graph_control.process_client import ProcessGroup

group = ProcessGroup(sys.argv[1])
node = group.node("vehicle", "vehicle_x", {"agv_id": "x", "edge": "e1", "position": 0.5})
node.wait_for_log("AGV x at", 60.0)
print(node.pid, flush=True)
time.sleep(600)
'''


@pytest.mark.ros
def test_nodes_of_a_process_group_end_when_its_holder_is_killed(ros_env, tmp_path):
    # A test process killed by SIGKILL (a CI timeout, a second Ctrl-C) cannot end its nodes: they
    # used to run on as orphans on a ROS domain that the next test was then given, and talked to it.
    script = tmp_path / "holder.py"
    script.write_text(HOLDER)
    holder = NodeProcess("holder", [sys.executable, str(script), str(tmp_path / "logs")], tmp_path / "holder.log")
    try:
        wait_until(lambda: holder.log().strip().isdigit() or holder.poll() is not None, 90.0,
                   "the holder's node up", holder.log_tail)
        pid = int(holder.log().strip())
        holder.send_signal(signal.SIGKILL)
        holder.wait(timeout=30)
        wait_until(lambda: _gone(pid), 30.0, f"the node (pid {pid}) gone after its holder's SIGKILL",
                   lambda: (tmp_path / "logs" / "vehicle_x.log").read_text()[-2000:])
    finally:
        holder.stop()
    assert "runner lost" in (tmp_path / "logs" / "vehicle_x.log").read_text()  # its own protective stop


@pytest.mark.ros
def test_goals_sent_by_the_probe_are_confirmed_or_refused_with_the_supervisors_reason():
    with AgvSystem("navigate_demo") as system:
        probe = system.probe
        probe.set_goal("x=e2:0.5,y=e1:0.25")        # returns once the supervisor took it
        assert probe.json("/agv/supervisor/goal")[-1]["goal"] == "x=e2:0.5,y=e1:0.25"
        with pytest.raises(ValueError, match=r"goal 'x=e9:0.5,y=zz' refused by the supervisor \(mode navigate\): "):
            probe.set_goal("x=e9:0.5,y=zz")
        probe.set_goal("x=e2:0.5,y=e1:0.25")        # the same again: taken (the echo says so)
        start = time.monotonic()
        with pytest.raises(ValueError, match=r"AGV 'q' is not one of this system's: x, y"):
            probe.displace("q", "e1:0.5")
        assert time.monotonic() - start < 1.0        # at once, not after a wait for a subscriber


@pytest.mark.ros
def test_agv_system_runs_a_config_with_vda5050_agvs_and_ends_every_process_and_the_broker():
    from agv_graph_control.vda5050.broker import find_mosquitto, port_open

    if find_mosquitto() is None:
        pytest.skip("mosquitto is not installed (apt-get install -y mosquitto)")
    with AgvSystem("circulating_vda5050") as system:
        pids = dict(system.pids)
        assert set(pids) == {"vda5050agv_x", "vda5050agv_y", "vda5050_bridge", "supervisor"}
        port = system.broker.port
        assert len(system.probe.wait_for_events(2, timeout=90)) >= 2
        assert system.probe.wait_for_separation(timeout=30) >= 0.1
    assert all(_gone(pid) for pid in pids.values()) and not port_open("127.0.0.1", port)
