"""Over ROS: the vehicle and the supervisor are managed (lifecycle) nodes, driven through the
standard services ``/NODE/change_state`` and ``/NODE/get_state`` (what ``ros2 lifecycle set``
and ``ros2 lifecycle get`` call), and their parameters are read at configure.

Three node processes started with ``autostart: false`` (the circulating system); the test's
probe is the lifecycle client. Every wait is bounded and waits for the very data it asserts on;
every process is ended by its PID (conftest fixtures).
"""


import pytest

rclpy = pytest.importorskip("rclpy")

from lifecycle_msgs.msg import Transition  # noqa: E402
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402

WAIT = 30.0  # generous: a busy machine


def _call(probe, srv_type, name, request, timeout=WAIT):
    """A request that may be repeated (`SystemProbe.call`: one client per service, asked again
    when an answer is lost)."""
    return probe.call(srv_type, name, request, timeout)


def get_state(probe, node) -> str:
    return probe.lifecycle_state(f"/{node}", WAIT)


def change_state(probe, node, transition_id) -> bool:
    return probe.change_lifecycle_state(f"/{node}", transition_id, WAIT)


def set_double(probe, node, name, value):
    p = ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value))
    return _call(probe, SetParameters, f"/{node}/set_parameters", SetParameters.Request(parameters=[p])).results[0]


COMMON = {"graph": "Y", "max_speed": 1.0, "rate_hz": 50.0, "autostart": False}


def test_managed_vehicles_and_supervisor_through_the_lifecycle_services(processes, ros_probe):
    probe = ros_probe
    # x's start position is off the graph: its configure must fail, then succeed once it is set.
    processes.node("vehicle", "vehicle_x", {**COMMON, "agv_id": "x", "initial_edge": "e1",
                                            "initial_position": 5.0, "command_timeout": 0.5})
    processes.node("vehicle", "vehicle_y", {**COMMON, "agv_id": "y", "initial_edge": "e1",
                                            "initial_position": 0.6, "command_timeout": 0.5})
    processes.node("supervisor", "supervisor", {**COMMON, "mode": "circulating", "agv_ids": ["x", "y"],
                                                "state_timeout": 0.3, "min_separation": 0.1})
    nodes = ("vehicle_x", "vehicle_y", "supervisor")
    for n in nodes:
        assert get_state(probe, n) == "unconfigured"
    # Unconfigured: nothing published yet.
    assert probe.statuses() == {} and probe.states() == {}

    # Parameters are read at configure: a bad one fails the transition, the node stays
    # unconfigured, takes the new value (changes are open while unconfigured) and configures.
    assert not change_state(probe, "vehicle_x", Transition.TRANSITION_CONFIGURE)
    assert get_state(probe, "vehicle_x") == "unconfigured"
    assert set_double(probe, "vehicle_x", "initial_position", 0.2).successful
    for n in nodes:
        assert change_state(probe, n, Transition.TRANSITION_CONFIGURE), n
        assert get_state(probe, n) == "inactive"
    # Configured, a parameter change is refused with the node's reason.
    res = set_double(probe, "vehicle_y", "max_speed", 2.0)
    assert not res.successful and "set it while the node is unconfigured" in res.reason

    # Inactive vehicles publish where they are and say they are inactive.
    probe.wait_for(lambda: {i: s.get("state") for i, s in probe.statuses().items()} == {"x": "inactive", "y": "inactive"},
                   WAIT, "both vehicles' status 'inactive'")
    probe.wait_for(lambda: set(probe.states()) == {"x", "y"}, WAIT, "both vehicles' states")
    assert probe.positions()["x"] == ("e1", 0.2)
    assert probe.statuses()["x"]["lifecycle"] == "inactive"

    # Activate the vehicles, then the supervisor: the circulating flow runs and docks.
    for n in nodes:
        assert change_state(probe, n, Transition.TRANSITION_ACTIVATE), n
        assert get_state(probe, n) == "active"
    probe.wait_for_events(2, 60.0)

    # Deactivating a vehicle is a controlled stop: it brakes to rest, says so, ignores commands.
    assert change_state(probe, "vehicle_x", Transition.TRANSITION_DEACTIVATE)
    probe.wait_for(lambda: probe.statuses()["x"].get("reason", "") is not None
                   and "at rest" in (probe.statuses()["x"].get("reason") or ""), WAIT, "x inactive at rest")
    probe.wait_for(lambda: probe.states()["x"].velocity == 0.0, WAIT, "x standing")
    rest = probe.positions()["x"]
    seen = len(probe.get("/agv/x/state"))
    probe.wait_for(lambda: len(probe.get("/agv/x/state")) >= seen + 20, WAIT, "20 more states of x")
    later = [m for _, m in probe.get("/agv/x/state")[seen:]]
    assert all((m.name[0], m.position[0], m.velocity[0]) == (rest[0], rest[1], 0.0) for m in later)
    probe.wait_for(lambda: probe.statuses()["x"].get("commands_ignored", 0) > 0, WAIT,
                   "x ignoring the supervisor's commands")
    assert probe.statuses()["x"]["state"] == "inactive"
    # ... and it moves again once active.
    assert change_state(probe, "vehicle_x", Transition.TRANSITION_ACTIVATE)
    probe.wait_for(lambda: probe.positions()["x"] != rest, 60.0, "x moving again")

    # Deactivating the supervisor: standstill authorities to every vehicle (stop kind inactive).
    assert change_state(probe, "supervisor", Transition.TRANSITION_DEACTIVATE)
    probe.wait_for(lambda: (probe.cspace() or {}).get("stop_kind") == "inactive", WAIT,
                   "/agv/cspace stop_kind 'inactive'")
    probe.wait_for(lambda: all(s.velocity == 0.0 for s in probe.states().values()), WAIT,
                   "both vehicles standing")
    # Cleanup: back to unconfigured; shutdown ends the process cleanly.
    assert change_state(probe, "supervisor", Transition.TRANSITION_CLEANUP)
    assert get_state(probe, "supervisor") == "unconfigured"
    assert change_state(probe, "vehicle_y", Transition.TRANSITION_ACTIVE_SHUTDOWN)
    code = processes.by_name("vehicle_y").wait(timeout=WAIT)
    assert code == 0, processes.log(processes.by_name("vehicle_y"))
    assert "lifecycle shutdown" in processes.log(processes.by_name("vehicle_y"))
    assert min(probe.separations()) >= 0.1 - 1e-9
