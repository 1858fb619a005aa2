"""Over ROS: the fleet's traffic supervisor and dispatcher, and the scheduler, are managed
(lifecycle) nodes, driven through ``/NODE/change_state`` and ``/NODE/get_state`` (what ``ros2
lifecycle set`` / ``get`` call); a lifecycle shutdown in the multi-vehicle process
(``agv run --vehicles-per-process K``) ends it once its last vehicle is shut down.

Processes: ``traffic`` and ``dispatcher`` started with ``autostart: false``, and two vehicles
in one ``vehicles`` process, docked on the loop_spurs layout; in the second test a scheduler
alone. The probes are the lifecycle clients. Every wait is bounded and waits for the very
data it asserts on; every process is ended by its PID (conftest fixtures).
"""

from __future__ import annotations

import json

import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from lifecycle_msgs.msg import Transition  # noqa: E402
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from test_ros_lifecycle import WAIT, _call, change_state, get_state  # noqa: E402

IDS = ("a0", "a1")


def set_string(probe, node, name, value):
    p = ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value))
    return _call(probe, SetParameters, f"/{node}/set_parameters", SetParameters.Request(parameters=[p])).results[0]


def _latest_json(probe, topic):
    got = probe.get(topic)
    return json.loads(got[-1][1].data) if got else None


def _dispatcher_diagnostics(probe) -> list:
    return [s for _, m in probe.get("/diagnostics") for s in m.status if s.hardware_id == "dispatcher"]


@pytest.fixture
def fleet(processes, tmp_path):
    """The params file of a 2-AGV fleet on loop_spurs (both vehicles in one process), with
    traffic and dispatcher unconfigured at start and a bad value in each for their configure."""
    import yaml

    from agv_graph_control.nodes.fleet_config import read_fleet_config
    from agv_graph_control.nodes.fleet_runner import plan

    cfg = tmp_path / "fleet.yaml"
    cfg.write_text(yaml.safe_dump({"fleet": {"graph": "loop_spurs", "agvs": list(IDS), "seed": 0, "dwell": 0.5,
                                             "max_speed": 2.0, "max_acceleration": 1.0, "deceleration": 4.0,
                                             "vehicles_per_process": 2}}))
    spec = read_fleet_config(cfg)
    params, procs = plan(spec, tmp_path / "run")
    data = yaml.safe_load(params.read_text())
    data["traffic"]["ros__parameters"].update(autostart=False, method="no_such_method")
    data["dispatcher"]["ros__parameters"].update(autostart=False, queue_file=str(tmp_path / "missing" / "q.json"))
    params.write_text(yaml.safe_dump(data, sort_keys=False))
    return spec, dict(procs), tmp_path


def test_traffic_and_dispatcher_through_the_lifecycle_and_the_vehicles_process_ends(processes, fleet, ros_env):
    from agv_graph_control.testing import SystemProbe

    spec, procs, tmp = fleet
    probe = SystemProbe(IDS, graph="loop_spurs", node_name="test_lifecycle_fleet")
    try:
        probe.subscribe(String, "/fleet/status", "latched")
        probe.subscribe(String, "/fleet/order_status", "latched")
        probe.subscribe(DiagnosticArray, "/diagnostics", "diagnostics")
        for a in IDS:
            probe.subscribe(JointState, f"/agv/{a}/cmd", "command_queue")
        host = processes.start(procs["vehicles_0"], "vehicles_0")
        traffic = processes.start(procs["traffic"], "traffic")
        dispatcher = processes.start(procs["dispatcher"], "dispatcher")

        def check():
            dead = processes.dead()
            if dead:
                raise AssertionError(f"{dead[0].name} ended:\n{dead[0].log_tail(20)}")

        probe.check = check
        for n in ("traffic", "dispatcher"):
            assert get_state(probe, n) == "unconfigured"
        # configure reads and checks the parameters: a bad one fails it, the node stays
        # unconfigured and takes a new value (open while unconfigured), then configures.
        assert not change_state(probe, "traffic", Transition.TRANSITION_CONFIGURE)
        traffic.wait_for_log("unknown fleet method 'no_such_method'", WAIT)
        assert not change_state(probe, "dispatcher", Transition.TRANSITION_CONFIGURE)
        dispatcher.wait_for_log("queue_file", WAIT)
        assert get_state(probe, "traffic") == get_state(probe, "dispatcher") == "unconfigured"
        assert set_string(probe, "traffic", "method", "field").successful
        assert set_string(probe, "dispatcher", "queue_file", str(tmp / "queue.json")).successful
        for n in ("traffic", "dispatcher"):
            assert change_state(probe, n, Transition.TRANSITION_CONFIGURE), n
            assert get_state(probe, n) == "inactive"
        res = set_string(probe, "traffic", "method", "pibt")
        assert not res.successful and "set it while the node is unconfigured" in res.reason

        # Inactive traffic: no start, standstill authorities (zero speeds) to every docked AGV.
        probe.wait_for(lambda: (_latest_json(probe, "/fleet/status") or {}).get("lifecycle") == "inactive",
                       WAIT, "the traffic status saying inactive")
        assert _latest_json(probe, "/fleet/status")["started"] is False
        probe.wait_for(lambda: all(probe.get(f"/agv/{a}/cmd") for a in IDS), WAIT, "commands to both AGVs")
        assert all(max(map(abs, m.velocity), default=0.0) == 0.0 for a in IDS for _, m in probe.get(f"/agv/{a}/cmd"))

        # Inactive dispatcher: it takes an order and assigns none.
        orders = probe.create_publisher(String, "/fleet/orders", 10)
        probe.wait_for(lambda: orders.get_subscription_count() > 0, WAIT, "the dispatcher's order subscription")
        pick, drop = _short_order(spec)
        orders.publish(String(data=json.dumps({"pick": pick, "drop": drop, "id": "o1"})))
        probe.wait_for(lambda: [o for o in (_latest_json(probe, "/fleet/order_status") or {}).get("orders", [])
                                if o["id"] == "o1"], WAIT, "order o1 in the order status")
        seen = len(_dispatcher_diagnostics(probe))
        probe.wait_for(lambda: len(_dispatcher_diagnostics(probe)) >= seen + 3, WAIT,
                       "3 more dispatcher diagnostics (1 Hz; its assignment tick is 2 Hz)")
        assert all("inactive" in s.message for s in _dispatcher_diagnostics(probe)[seen:])
        states = {o["id"]: o["state"] for o in _latest_json(probe, "/fleet/order_status")["orders"]}
        assert states["o1"] == "queued", states

        # Activate both: the fleet starts, o1 is assigned and its AGV moves.
        for n in ("traffic", "dispatcher"):
            assert change_state(probe, n, Transition.TRANSITION_ACTIVATE), n
            assert get_state(probe, n) == "active"
        probe.wait_for(lambda: (_latest_json(probe, "/fleet/status") or {}).get("started"), WAIT,
                       "the traffic supervisor started")
        order = probe.wait_for(lambda: next((o for o in _latest_json(probe, "/fleet/order_status")["orders"]
                                             if o["id"] == "o1" and o["agv"]), None), WAIT, "o1 assigned")
        agv = order["agv"]
        probe.wait_for(lambda: agv in probe.states() and abs(probe.states()[agv].velocity) > 0.05, WAIT,
                       f"{agv} moving to its pick")

        # Deactivate the traffic supervisor: a controlled stop, every AGV standing.
        assert change_state(probe, "traffic", Transition.TRANSITION_DEACTIVATE)
        n_cmd = len(probe.get(f"/agv/{agv}/cmd"))

        def after():  # the speeds of the commands since (some may have been on their way before)
            return [max(map(abs, m.velocity)) for _, m in probe.get(f"/agv/{agv}/cmd")[n_cmd:]]

        probe.wait_for(lambda: after().count(0.0) >= 5, WAIT, f"5 standstill commands to {agv}")
        speeds = after()
        assert all(v == 0.0 for v in speeds[speeds.index(0.0):]), speeds  # once standing, only standstill
        probe.wait_for(lambda: all(abs(s.velocity) == 0.0 for s in probe.states().values()), WAIT,
                       "both AGVs standing")
        probe.wait_for(lambda: _latest_json(probe, "/fleet/status").get("lifecycle") == "inactive", WAIT,
                       "the traffic status saying inactive")
        rest = probe.positions()[agv]
        assert change_state(probe, "traffic", Transition.TRANSITION_ACTIVATE)
        probe.wait_for(lambda: probe.positions()[agv] != rest, WAIT, f"{agv} moving again")

        # Deactivate, clean up and shut down both; each process exits 0.
        for n, p in (("dispatcher", dispatcher), ("traffic", traffic)):
            assert change_state(probe, n, Transition.TRANSITION_DEACTIVATE), n
            assert change_state(probe, n, Transition.TRANSITION_CLEANUP), n
            assert get_state(probe, n) == "unconfigured"
            assert change_state(probe, n, Transition.TRANSITION_UNCONFIGURED_SHUTDOWN), n
            assert p.wait(timeout=WAIT) == 0, p.log_tail(20)
            assert "lifecycle shutdown" in p.log()
        probe.check = lambda: None

        # The vehicles process: the first vehicle shut down is finalized and held still; the
        # last one's shutdown ends the process cleanly.
        assert change_state(probe, "vehicle_a0", Transition.TRANSITION_ACTIVE_SHUTDOWN)
        assert get_state(probe, "vehicle_a0") == "finalized"
        probe.wait_for(lambda: probe.statuses().get("a0", {}).get("lifecycle") == "finalized", WAIT,
                       "a0's status saying finalized")
        assert host.poll() is None, host.log_tail(20)
        n_a0 = len(probe.get("/agv/a0/state"))
        probe.wait_for(lambda: len(probe.get("/agv/a0/state")) >= n_a0 + 10, WAIT, "10 more states of a0")
        assert all(m.velocity[0] == 0.0 for _, m in probe.get("/agv/a0/state")[n_a0:])
        assert host.poll() is None, host.log_tail(20)
        assert change_state(probe, "vehicle_a1", Transition.TRANSITION_ACTIVE_SHUTDOWN)
        assert host.wait(timeout=WAIT) == 0, host.log_tail(20)
        assert "the last vehicle of this process" in host.log()
        assert probe.min_separation() is None or probe.min_separation() >= spec["fleet"]["min_separation"] - 1e-9
    finally:
        probe.close()


def _short_order(spec) -> tuple[str, str]:
    """A short order for the first AGV: the nearest free station as pick, the nearest free one
    to it as drop."""
    from agv_graph_control.fleet.layout import FleetLayout
    from agv_graph_control.graph import load_graph

    lay = FleetLayout(load_graph("loop_spurs"))
    taken = set(spec["starts"])
    u = lay.graph.vertex_index(spec["starts"][0])
    pick = min((n for n in lay.station_names if n not in taken), key=lambda n: lay.distance[u, lay.graph.vertex_index(n)])
    taken.add(pick)
    p = lay.graph.vertex_index(pick)
    drop = min((n for n in lay.station_names if n not in taken), key=lambda n: lay.distance[p, lay.graph.vertex_index(n)])
    return pick, drop


def test_scheduler_through_the_lifecycle(processes, ros_probe):
    probe = ros_probe
    probe.subscribe(String, "/agv/word_goal", "latched")
    events = probe.create_publisher(String, "/agv/events", 10)
    sched = processes.node("scheduler", "scheduler", {"jobs": ["(x1)(y1)*2"], "autostart": False,
                                                     "status_period": 0.2})
    assert get_state(probe, "scheduler") == "unconfigured"
    assert change_state(probe, "scheduler", Transition.TRANSITION_CONFIGURE)
    status = probe.wait_for(lambda: (_latest_json(probe, "/agv/scheduler/status") or {}).get("lifecycle")
                            == "inactive" and _latest_json(probe, "/agv/scheduler/status"), WAIT,
                            "the scheduler's status saying inactive")
    assert status["goal"] is None and probe.get("/agv/word_goal") == []
    # Inactive: a docking event is not counted.
    probe.wait_for(lambda: events.get_subscription_count() > 0, WAIT, "the scheduler's event subscription")
    events.publish(String(data=json.dumps({"symbol": "(x1)", "index": 0, "t": 1.0})))
    n = len(probe.get("/agv/scheduler/status"))
    probe.wait_for(lambda: len(probe.get("/agv/scheduler/status")) >= n + 5, WAIT, "5 more statuses")
    assert _latest_json(probe, "/agv/scheduler/status")["last_event"] is None
    # Active: the goal goes out and the events count.
    assert change_state(probe, "scheduler", Transition.TRANSITION_ACTIVATE)
    probe.wait_for(lambda: [m for _, m in probe.get("/agv/word_goal") if m.data == "(x1)(y1)"], WAIT,
                   "the word goal (x1)(y1)")
    events.publish(String(data=json.dumps({"symbol": "(x1)", "index": 0, "t": 2.0})))
    probe.wait_for(lambda: (_latest_json(probe, "/agv/scheduler/status") or {}).get("last_event") == "(x1)", WAIT,
                   "the event counted")
    assert change_state(probe, "scheduler", Transition.TRANSITION_DEACTIVATE)
    probe.wait_for(lambda: _latest_json(probe, "/agv/scheduler/status").get("lifecycle") == "inactive", WAIT,
                   "inactive again")
    assert change_state(probe, "scheduler", Transition.TRANSITION_CLEANUP)
    assert get_state(probe, "scheduler") == "unconfigured"
    assert change_state(probe, "scheduler", Transition.TRANSITION_UNCONFIGURED_SHUTDOWN)
    assert sched.wait(timeout=WAIT) == 0, sched.log_tail(20)
