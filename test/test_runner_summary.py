"""The runners' summaries: the vehicles' protective stops by their own counters; a fleet config's node
parameters checked before anything starts.

The status topic (``/agv/<id>/status``) is latched with depth 1: a short stop (0.1 s) can begin and
end between two statuses the runner receives, so counting the statuses that say
``protective_stop`` undercounts; each status carries the vehicle's own ``protective_stops``
counter, which the summaries take (`runner.StopCount`, `FleetMonitor`).
"""

from __future__ import annotations

import json

import pytest

from agv_graph_control.nodes.runner import StopCount, vehicle_protective_stops

pytestmark = pytest.mark.timeout(120)


def _status(state, stops=None, **more):
    d = {"agv_id": "x", "state": state, "reason": None, "stop_kind": None, **more}
    if stops is not None:
        d["protective_stops"] = stops
    return d


# ---------------------------------------------------------------- run configs (runner.StopCount)

def test_a_stop_whose_start_was_never_seen_is_counted_from_the_vehicles_counter():
    # moving, (a 0.1 s stop between two statuses: never received), moving again with the counter at 1
    seen = [_status("waiting", 0), _status("moving", 0), _status("moving", 1)]
    assert vehicle_protective_stops(seen) == 1


def test_the_largest_counter_seen_is_the_count():
    seen = [_status("moving", 0), _status("protective_stop", 1, stop_kind="peer"), _status("moving", 1),
            _status("moving", 3), _status("protective_stop", 4, stop_kind="peer")]
    assert vehicle_protective_stops(seen) == 4
    assert vehicle_protective_stops([_status("moving", 5)]) == 5   # joined late: its counter so far


def test_without_a_counter_the_stops_seen_to_begin_are_counted():
    seen = [_status("moving"), _status("protective_stop"), _status("protective_stop"), _status("moving"),
            _status("protective_stop")]
    assert vehicle_protective_stops(seen) == 2
    assert vehicle_protective_stops([]) == 0


@pytest.mark.parametrize("bad", [True, -1, 2.5, "3", None])
def test_a_counter_that_is_no_count_is_not_taken(bad):
    c = StopCount()
    c.add(_status("moving", 1))
    c.add({**_status("moving"), "protective_stops": bad})
    assert c.value == 1 and c.largest == 1


@pytest.fixture
def run_monitor(ros_env):
    rclpy = pytest.importorskip("rclpy")
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from agv_graph_control.nodes.runner import RunMonitor

    ctx = Context()
    rclpy.init(args=[], context=ctx)
    node = RunMonitor(context=ctx, parameter_overrides=[Parameter("agv_ids", value=["x", "y"])])
    yield node
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def test_the_run_monitor_counts_a_stop_it_never_saw_begin(run_monitor):
    from std_msgs.msg import String

    for d in (_status("moving", 0), _status("moving", 1), _status("moving", 1)):
        run_monitor.on_status("x", String(data=json.dumps(d)))
    run_monitor.on_status("y", String(data=json.dumps({**_status("moving", 2), "agv_id": "y"})))
    run_monitor.on_status("x", String(data="{"))   # malformed: skipped, as by the monitor
    assert run_monitor.vehicle_protective_stops() == {"x": 1, "y": 2}
    assert run_monitor.malformed["/agv/x/status"] == 1


# ---------------------------------------------------------------- fleet configs (FleetMonitor)

@pytest.fixture
def fleet_monitor(ros_env):
    pytest.importorskip("rclpy")
    from agv_graph_control.graph import load_graph
    from agv_graph_control.nodes.fleet_monitor import FleetMonitor

    m = FleetMonitor(["a0", "a1"], load_graph("loop_spurs"), node_name="test_fleet_monitor")
    yield m
    m.close()


def test_the_fleet_summary_counts_a_stop_it_never_saw_begin(fleet_monitor):
    from std_msgs.msg import String

    for d in (_status("moving", 0), _status("moving", 1)):
        fleet_monitor._on_status("a0", String(data=json.dumps({**d, "agv_id": "a0"})))
    fleet_monitor._on_status("a1", String(data=json.dumps({**_status("moving", 0), "agv_id": "a1"})))
    snap = fleet_monitor.snapshot()
    assert snap["protective_stops_per_agv"] == {"a0": 1, "a1": 0} and snap["protective_stops"] == 1


def test_the_fleet_monitor_keeps_its_counts_on_statuses_that_are_not_ones(fleet_monitor):
    """A status without a counter is no restart (counted twice after it), junk raises nothing."""
    from std_msgs.msg import String

    fleet_monitor._on_status("a0", String(data=json.dumps({**_status("moving", 2), "agv_id": "a0"})))
    for junk in ("[1, 2]", "3", json.dumps({"state": "moving"}), json.dumps({**_status("moving", 0),
                                                                              "protective_stops": True})):
        fleet_monitor._on_status("a0", String(data=junk))
    fleet_monitor._on_status("a0", String(data=json.dumps({**_status("moving", 2), "agv_id": "a0"})))
    assert fleet_monitor.snapshot()["protective_stops_per_agv"]["a0"] == 2
    for junk in ('{"region": "r"}', '{"region": 1.5}', '{"region": 0, "regions": "2"}', "true", "[1]",
                 '{"agvs": [1]}', '{"agvs": {"a0": 5}}', '{"started": "yes"}', "[" * 5000):
        fleet_monitor._on_traffic(String(data=junk))    # not a traffic status: ignored
    assert fleet_monitor.regions == {} and fleet_monitor.traffic is None
    fleet_monitor._on_traffic(String(data='{"started": true, "agvs": {"a0": {"order": null}}}'))
    assert fleet_monitor.traffic["started"] is True
    for junk in ("true", '{"counts": {"done": "x"}}', '{"counts": [1]}', '{"orders": [1]}', "[" * 5000,
                 '{"counts": {"done": -1}}', '{"refused": "many"}'):
        fleet_monitor._on_orders(String(data=junk))     # not a dispatcher status: ignored
    assert fleet_monitor.orders is None and fleet_monitor.snapshot()["orders_completed"] == 0
    fleet_monitor._on_orders(String(data='{"counts": {"done": 3, "queued": 1}, "refused": 2, "orders": []}'))
    snap = fleet_monitor.snapshot()
    assert snap["orders_completed"] == 3 and snap["orders_refused"] == 2
    # An off-layout state (a position beyond its edge) is no AGV's: not judged, not a separation.
    from sensor_msgs.msg import JointState

    now = fleet_monitor.get_clock().now()
    msg = JointState(name=[next(iter(fleet_monitor.graph.edges))], position=[1e9], velocity=[0.0])
    msg.header.stamp = now.to_msg()
    fleet_monitor._on_state("a1", msg)
    assert "a1" not in fleet_monitor.states and fleet_monitor.snapshot()["min_separation"] is None


# ---------------------------------------------------------------- fleet configs: checked before the start

FLEET = {"graph": "loop_spurs", "agvs": 2, "max_speed": 2.0, "max_acceleration": 1.0, "deceleration": 4.0,
         "dwell": 0.5}


def _fleet_config(tmp_path, fleet=None, orders=None):
    import yaml

    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump({"fleet": {**FLEET, **(fleet or {})},
                                    "orders": {"stream": "", **(orders or {})}, "run": {"duration": 5}}),
                    encoding="utf-8")
    return path


BAD = [
    ({"method": "teleport"}, None, "fleet.method 'teleport': unknown fleet method; choose one of field"),
    ({"control_rate": 0}, None, "fleet.control_rate = 0: node traffic would refuse to start: parameter "
                                "control_rate out of range"),
    ({"vehicle_rate": 0}, None, "fleet.vehicle_rate = 0: node vehicle_a0 would refuse to start: parameter "
                                "rate_hz out of range"),
    ({"validity": 1e9}, None, "fleet.validity = 1e+09: node traffic would refuse to start"),
    ({"deceleration": 0.1}, None, "the traffic node would refuse the fleet settings: deceleration 0.1: give "
                                  "at least the fleet's acceleration limit 1 m/s^2"),
    ({"control_rate": 0.5}, None, "the time step is 1 / control_rate = 2 s"),   # 2 m per step > separation 1
    (None, {"in_flight": -1}, "orders.in_flight = -1: node dispatcher would refuse to start"),
    (None, {"agv_timeout": 0}, "orders.agv_timeout = 0: node dispatcher would refuse to start"),
]


@pytest.mark.parametrize("fleet, orders, message", BAD)
def test_a_value_a_fleet_node_would_refuse_is_refused_before_anything_starts(tmp_path, monkeypatch, capsys,
                                                                              fleet, orders, message):
    from agv_graph_control.cli.main import main
    from agv_graph_control.nodes import fleet_runner

    def started(*args, **kwargs):
        raise AssertionError("the fleet was started")

    monkeypatch.setattr(fleet_runner, "run_fleet", started)
    path = _fleet_config(tmp_path, fleet, orders)
    assert main(["run", str(path), "--duration", "5", "--no-monitor"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"agv run: error: fleet config {path}: ") and message in err, err


@pytest.mark.parametrize("fleet", [{}, {"vehicles_per_process": 2}, {"regions": 2},
                                   {"vehicle_kind": "vda5050"}, {"real_time_factor": 2.0}])
def test_a_good_fleet_config_passes_the_parameter_check(tmp_path, fleet):
    from agv_graph_control.nodes.fleet_config import read_fleet_config
    from agv_graph_control.nodes.fleet_runner import check_parameters, node_parameters, plan

    spec = read_fleet_config(_fleet_config(tmp_path, fleet))
    check_parameters(spec)
    params, _ = plan(spec, tmp_path / "work")
    import yaml

    assert yaml.safe_load(params.read_text(encoding="utf-8")) == node_parameters(spec, tmp_path / "work")


def test_a_run_on_a_given_domain_holds_it_from_the_coordinator(monkeypatch, capsys):
    pytest.importorskip("rclpy")
    from domain_coordinator import domain_id
    from domain_coordinator.impl import PORT_BASE

    from agv_graph_control.nodes.runner import ros_environment

    with domain_id() as held:          # held by the process that starts the run (a test session)
        monkeypatch.setenv("ROS_DOMAIN_ID", str(held))
        with ros_environment() as did:
            assert did == held
    free = next(d for d in range(150, 230) if _bindable(PORT_BASE + d))
    monkeypatch.setenv("ROS_DOMAIN_ID", str(free))
    with ros_environment() as did:
        assert did == free and not _bindable(PORT_BASE + free)   # held while the run lasts
    assert capsys.readouterr().err == "" and _bindable(PORT_BASE + free)


def _bindable(port: int) -> bool:
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        s.bind(("", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def test_the_fleet_monitor_judges_a_standing_agv_with_an_order_a_deadlock(ros_env):
    """Its liveness (control/progress_watch.py) fed by the traffic status, states and progress events."""
    pytest.importorskip("rclpy")
    import time

    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from agv_graph_control.graph import load_graph
    from agv_graph_control.nodes.fleet_monitor import FleetMonitor

    m = FleetMonitor(["a0", "a1"], load_graph("loop_spurs"), node_name="test_fleet_monitor_live",
                     liveness=(1.0, 1.5))
    try:
        edge = next(iter(m.graph.edges))
        status = {"started": True, "agvs": {"a0": {"order": "o1", "dwelling": False},
                                            "a1": {"order": None, "dwelling": False}}}

        def state(a, x):
            msg = JointState(name=[edge], position=[x], velocity=[0.0])
            msg.header.stamp = m.get_clock().now().to_msg()
            m._on_state(a, msg)

        m._on_traffic(String(data=json.dumps(status)))
        state("a0", 0.1)
        state("a1", 0.1)
        live = m.snapshot()["liveness"]
        assert live["window"] == 1.5 and not live["deadlock"] and not live["judged"]
        time.sleep(0.8)
        m._on_progress(String(data=json.dumps({"agv": "a0", "order": "o1", "event": "arrived"})))
        time.sleep(1.0)   # a0 stood 1.8 s (or more, on a busy machine) > W: the standstill is judged first
        m._on_traffic(String(data=json.dumps(status)))
        live = m.snapshot()["liveness"]
        assert live["deadlock"] and not live["livelock"] and live["judged"], live
        assert [s[:2] for s in live["stalled"]] == [("a0", "standstill")]
        assert live["longest_standstill"][0] == "a0" and live["longest_standstill"][1] >= 1.5
    finally:
        m.close()


def test_the_fleet_summary_says_whether_the_run_was_live():
    from agv_graph_control.cli.run_fleet import liveness_text

    base = {"window": 840.0, "longest_standstill": ["a3", 31.0], "stalled": []}
    assert liveness_text({**base, "liveness_judged": False}).startswith("not judged: the run was shorter than")
    assert liveness_text({**base, "liveness_judged": True}).startswith("no deadlock, no livelock (window W = 840 s)")
    text = liveness_text({**base, "liveness_judged": True, "deadlock": True, "stalled": [["a3", "standstill", 900.0]]})
    assert text.startswith("DEADLOCK: no progress for the window W = 840 s (a3 still 900 s)"), text


def test_the_safety_line_says_not_judged_when_no_separation_was_measured():
    from agv_graph_control.cli._common import safety_text

    assert safety_text(True, 0.01, 2) == "VIOLATED"
    assert safety_text(False, 0.4, 2) == "ok"
    assert safety_text(False, None, 1) == "ok"          # one AGV: nothing to separate
    assert safety_text(False, None, 2).startswith("not judged: no separation was measured")


def test_the_fleet_monitor_judges_nothing_on_simulated_time_before_the_first_clock(ros_env):
    """Its clock reads 0 until /clock comes; a status then, and the clock's start time later, read
    as a standstill of that long: a false DEADLOCK (exit 1) of a fleet on simulated time."""
    pytest.importorskip("rclpy")
    import time

    from std_msgs.msg import String

    from agv_graph_control.graph import load_graph
    from agv_graph_control.nodes.fleet_monitor import FleetMonitor

    m = FleetMonitor(["a0"], load_graph("loop_spurs"), node_name="test_fleet_monitor_sim", sim_time=True,
                     liveness=(1.0, 0.5))
    try:
        m._on_traffic(String(data=json.dumps({"started": True, "agvs": {"a0": {"order": "o1", "dwelling": False}}})))
        live = m.snapshot()["liveness"]
        assert not live["deadlock"] and not live["judged"], live
        # Now /clock comes, at 1e6 s: the status heard at 0 must not count as a standstill since then.
        import rclpy
        from rosgraph_msgs.msg import Clock

        ctx = rclpy.Context()
        rclpy.init(args=[], context=ctx)
        clock_node = rclpy.create_node("test_clock_source", context=ctx)
        try:
            pub = clock_node.create_publisher(Clock, "/clock", 10)
            deadline = time.monotonic() + 20.0
            while m.seconds() <= 0.0 and time.monotonic() < deadline:
                msg = Clock()
                msg.clock.sec = 1_000_000
                pub.publish(msg)
                time.sleep(0.05)
            assert m.seconds() >= 1_000_000, "the monitor never heard /clock"
            live = m.snapshot()["liveness"]
            assert not live["deadlock"] and live["stalled"] == [], live
        finally:
            clock_node.destroy_node()
            rclpy.try_shutdown(context=ctx)
    finally:
        m.close()
