"""Over ROS: the VDA 5050 bridge is a managed (lifecycle) node, driven through ``/vda5050_bridge/
change_state`` and ``get_state`` (what ``ros2 lifecycle set`` / ``get`` call).

Processes: two simulated VDA 5050 AGVs (``agv vda5050 agv``) at e1:0.2 and e1:0.6 of the
Y-graph, the bridge with ``autostart: false`` and the circulating supervisor; the broker
(mosquitto on a free loopback port) is started only after the bridge is configured, so that the
refused activation without it is seen. Every transition goes through the services: a configure
that fails on a bad parameter, then succeeds; activate refused without the broker; inactive, the
AGVs stand and the commands are ignored (their states still flow); activate, they move; deactivate,
a controlled stop (at rest, holding no order); activate again; deactivate, cleanup (no topics
left), configure and activate again; shutdown from active (the AGVs brought to rest before exit,
exit 0). Every wait is bounded and waits for the very data it asserts on; every process is ended
by its PID (conftest fixtures).
"""

from __future__ import annotations

import pytest

from agv_graph_control.vda5050.broker import INSTALL_HINT, Broker, find_mosquitto

rclpy = pytest.importorskip("rclpy")

from lifecycle_msgs.msg import Transition  # noqa: E402
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from test_ros_lifecycle import WAIT, _call, change_state, get_state  # noqa: E402
from test_ros_vda5050 import MIN_SEP, _agv, _alive, _judged_separation  # noqa: E402

pytestmark = pytest.mark.skipif(find_mosquitto() is None,
                                reason=f"needs the MQTT broker mosquitto: {INSTALL_HINT}")

IDS = ("x", "y")
BRIDGE = "vda5050_bridge"


def set_strings(probe, node, name, values):
    p = ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_STRING_ARRAY,
                                                     string_array_value=list(values)))
    return _call(probe, SetParameters, f"/{node}/set_parameters", SetParameters.Request(parameters=[p])).results[0]


def _status(probe, i) -> dict:
    return probe.statuses().get(i, {})


def _states_since(probe, i, n):
    return [(m.name[0], m.position[0], m.velocity[0]) for _, m in probe.get(f"/agv/{i}/state")[n:]]


def _wait_standing_still(probe, what: str) -> None:
    """Both AGVs' statuses inactive at rest, then 10 more states of each, all at one place, speed 0."""
    probe.wait_for(lambda: all(_status(probe, i).get("lifecycle") == "inactive"
                               and "at rest" in (_status(probe, i).get("reason") or "") for i in IDS), WAIT,
                   f"both AGVs' statuses inactive, at rest ({what})")
    n = {i: len(probe.get(f"/agv/{i}/state")) for i in IDS}
    probe.wait_for(lambda: all(len(probe.get(f"/agv/{i}/state")) >= n[i] + 10 for i in IDS), WAIT,
                   f"10 more states of each AGV ({what})")
    for i in IDS:
        seen = _states_since(probe, i, n[i])
        assert len(set(seen)) == 1 and seen[0][2] == 0.0, (i, what, seen)


def _wait_moving(probe, what: str) -> None:
    start = dict(probe.positions())
    probe.wait_for(lambda: any(probe.positions()[i] != start[i] for i in IDS), WAIT, f"an AGV moving ({what})")


def test_the_bridge_through_the_lifecycle_services(processes, ros_probe, tmp_path):
    probe = ros_probe
    broker = Broker(tmp_path / "broker")  # its port chosen, not started yet
    try:
        bridge = processes.node(BRIDGE, BRIDGE, {"agv_ids": list(IDS), "broker_port": broker.port,
                                                 "serial_numbers": ["x"], "autostart": False})
        agvs = [_agv(processes, "x", "e1", 0.2, broker.port), _agv(processes, "y", "e1", 0.6, broker.port)]
        processes.node("supervisor", "supervisor",
                       {"mode": "circulating", "agv_ids": list(IDS), "state_timeout": 0.3,
                        "min_separation": MIN_SEP, "dock_tol": 0.001})
        probe.check = lambda: _alive(processes)

        # Unconfigured: a bad parameter fails the configure (the node stays unconfigured and takes
        # a new value), then it configures. No broker yet: activation is refused.
        assert get_state(probe, BRIDGE) == "unconfigured"
        assert not change_state(probe, BRIDGE, Transition.TRANSITION_CONFIGURE)
        bridge.wait_for_log("give one per AGV id", WAIT)
        assert get_state(probe, BRIDGE) == "unconfigured"
        assert set_strings(probe, BRIDGE, "serial_numbers", []).successful
        assert change_state(probe, BRIDGE, Transition.TRANSITION_CONFIGURE)
        assert get_state(probe, BRIDGE) == "inactive"
        assert not change_state(probe, BRIDGE, Transition.TRANSITION_ACTIVATE)
        bridge.wait_for_log("not connected to the MQTT broker", WAIT)
        assert get_state(probe, BRIDGE) == "inactive"

        # The broker comes: inactive, the AGVs' states reach the supervisor, its commands are
        # ignored, no order is sent and nothing moves.
        broker.start()
        bridge.wait_for_log("connected to the MQTT broker", WAIT)
        probe.wait_for(lambda: all(_status(probe, i).get("connection") == "ONLINE"
                                   and _status(probe, i).get("commands_ignored", 0) >= 20 for i in IDS), WAIT,
                       "both AGVs online, 20 commands ignored each (statuses)")
        _wait_standing_still(probe, "configured, never activated")
        assert probe.positions() == {"x": ("e1", 0.2), "y": ("e1", 0.6)}
        assert all(_status(probe, i)["orders"] == 0 for i in IDS)

        # Activate: the AGVs move.
        assert change_state(probe, BRIDGE, Transition.TRANSITION_ACTIVATE)
        assert get_state(probe, BRIDGE) == "active"
        _wait_moving(probe, "activated")
        probe.wait_for(lambda: all(_status(probe, i).get("lifecycle") == "active" for i in IDS)
                       and any(_status(probe, i).get("orders", 0) > 0 for i in IDS), WAIT,
                       "the statuses active, an order sent")

        # Deactivate while they move: a controlled stop, then they stand, holding no order.
        assert change_state(probe, BRIDGE, Transition.TRANSITION_DEACTIVATE)
        assert get_state(probe, BRIDGE) == "inactive"
        _wait_standing_still(probe, "deactivated")
        orders = {i: _status(probe, i)["orders"] for i in IDS}
        for i in IDS:
            assert _status(probe, i)["order"] is None and probe.get(f"/agv/{i}/state")[-1][1].effort[0] == 0.0

        # Activate again: they move again (new orders).
        assert change_state(probe, BRIDGE, Transition.TRANSITION_ACTIVATE)
        _wait_moving(probe, "activated again")
        probe.wait_for(lambda: any(_status(probe, i).get("orders", 0) > orders[i] for i in IDS), WAIT,
                       "a new order after the activation")

        # Deactivate and clean up: unconfigured, its topics gone.
        assert change_state(probe, BRIDGE, Transition.TRANSITION_DEACTIVATE)
        _wait_standing_still(probe, "deactivated again")
        assert change_state(probe, BRIDGE, Transition.TRANSITION_CLEANUP)
        assert get_state(probe, BRIDGE) == "unconfigured"
        probe.wait_for(lambda: all(probe.count_publishers(f"/agv/{i}/state") == 0 for i in IDS), WAIT,
                       "no publisher of the AGVs' states")
        bridge.wait_for_log("cleaned up", WAIT)

        # Configure and activate again, then shutdown from active: the controlled stop before exit.
        assert change_state(probe, BRIDGE, Transition.TRANSITION_CONFIGURE)
        probe.wait_for(lambda: bridge.log().count("connected to the MQTT broker") >= 2, WAIT,
                       "the bridge connected again")
        # As before the first activation: both AGVs online and at rest (the activation is refused
        # while the bridge still cancels what an AGV held; on a busy machine that outlasted the log line).
        probe.wait_for(lambda: all(_status(probe, i).get("connection") == "ONLINE" for i in IDS), WAIT,
                       "both AGVs online again (statuses)")
        _wait_standing_still(probe, "configured again after the cleanup")
        assert change_state(probe, BRIDGE, Transition.TRANSITION_ACTIVATE)
        _wait_moving(probe, "configured and activated after the cleanup")
        probe.check = None
        assert change_state(probe, BRIDGE, Transition.TRANSITION_ACTIVE_SHUTDOWN)
        assert bridge.wait(timeout=WAIT) == 0, bridge.log_tail(20)
        log = bridge.log()
        assert "lifecycle shutdown" in log and "bringing x, y to rest before exit" in log, bridge.log_tail(20)
        assert "not completed" not in log, bridge.log_tail(20)  # both reported at rest within the halt
        assert all(p.poll() is None for p in agvs)
        assert _judged_separation(probe) >= MIN_SEP, probe.describe()
    finally:
        broker.stop()
