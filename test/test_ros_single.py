"""Over ROS: one AGV on the demo layout realizes its block (supervisor ``mode: single``).

The first tests run the vehicle and supervisor nodes in this process (their own Context); the
last one starts them as processes, as a user would. The domain id, discovery range and log
folder come from the ``ros_env`` fixture (conftest.py); every wait is bounded and every process
is ended by its PID.
"""

import json
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from agv_graph_control.nodes.common import QOS  # noqa: E402
from agv_graph_control.control.modes import MODES  # noqa: E402
from agv_graph_control.nodes.supervisor import SupervisorNode  # noqa: E402
from agv_graph_control.nodes.vehicle import VehicleNode  # noqa: E402

DEMO = str(Path(__file__).resolve().parents[1] / "config" / "graphs" / "demo.yaml")
BLOCK = "spur_n,top,right,spur_e,b,a"


@pytest.fixture
def ros(ros_env):
    assert "single" in MODES  # registered by agv_graph_control.control.modes itself
    ctx = Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    nodes = []
    try:
        yield ctx, ex, nodes
    finally:
        ex.shutdown()
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)


def _spin_until(ex, pred, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.01)
        if pred():
            return True
    return False


def test_single_agv_realizes_its_block_on_the_demo_layout(ros):
    ctx, ex, nodes = ros
    vehicle = VehicleNode(context=ctx, parameter_overrides=[
        Parameter("agv_id", value="x"), Parameter("graph", value=DEMO),
        Parameter("initial_edge", value="spur_w"), Parameter("initial_position", value=0.3),
        Parameter("max_speed", value=3.0), Parameter("rate_hz", value=100.0)])
    nodes.append(vehicle)
    sup = SupervisorNode(context=ctx, parameter_overrides=[
        Parameter("mode", value="single"), Parameter("graph", value=DEMO),
        Parameter("agv_ids", value=["x"]), Parameter("goal", value=BLOCK),
        Parameter("max_speed", value=3.0)])
    nodes.append(sup)
    probe = rclpy.create_node("probe", context=ctx)
    nodes.append(probe)
    last, events = {}, []
    probe.create_subscription(String, "/agv/cspace", lambda m: (last.clear(), last.update(json.loads(m.data))),
                              QOS["latched"])
    probe.create_subscription(String, "/agv/events", lambda m: events.append(json.loads(m.data)),
                              QOS["event"])
    # What `ros2 topic pub /agv/pattern std_msgs/msg/String "{data: ...}"` offers: reliable, volatile
    # (issue 17: the supervisor's goal subscription is volatile, so that it matches).
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    pub = probe.create_publisher(String, "/agv/pattern", QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE))
    for n in (vehicle, sup, probe):
        ex.add_node(n)

    # spur_w, then its G-iterates: d b a, then the block twice round (>= 16 letters). The events
    # come on their own topic, taken by the executor in any order with /agv/cspace: spin until both.
    assert _spin_until(ex, lambda: last.get("letters", 0) >= 16 and len(events) >= 15, 90.0), (last, len(events))
    assert last["block"] == BLOCK.split(",")
    assert last["observed"][:4] == ["spur_w", "d", "b", "a"]
    assert last["observed"] == last["expected"] and last["match"] is True
    assert last["stop"] is None
    assert len(events) >= 15 and events[0]["symbol"].startswith("goal spur_w@")

    # a new block at run time: the orbit restarts from the AGV's edge and follows the new G
    assert _spin_until(ex, lambda: pub.get_subscription_count() > 0, 30.0)  # as ros2 topic pub waits
    pub.publish(String(data="c,bottom,left,d"))
    assert _spin_until(ex, lambda: last.get("block") == ["c", "bottom", "left", "d"]
                       and last.get("letters", 0) >= 8, 90.0), last
    assert last["observed"] == last["expected"] and last["match"] is True
    assert set(last["observed"][-4:]) == {"c", "bottom", "left", "d"}


def test_bad_block_refused_at_start(ros):
    ctx, ex, nodes = ros
    with pytest.raises(ValueError, match=r"mode 'single': block 'a,spur_e': .*edges 'a' and "
                                         r"'spur_e' do not meet"):
        SupervisorNode(context=ctx, parameter_overrides=[
            Parameter("mode", value="single"), Parameter("graph", value=DEMO),
            Parameter("agv_ids", value=["x"]), Parameter("goal", value="a,spur_e")])


# `extended`: the test above runs mode single over ROS in CI.
@pytest.mark.extended
def test_supervisor_and_vehicle_processes_run_mode_single(processes, ros_probe):
    ros_probe.subscribe(String, "/agv/cspace", "latched")
    processes.node("vehicle", "vehicle_x", {"agv_id": "x", "graph": DEMO, "initial_edge": "bottom",
                                            "initial_position": 3.0, "max_speed": 3.0})
    sup = processes.node("supervisor", "supervisor", {
        "mode": "single", "graph": DEMO, "agv_ids": ["x"], "goal": BLOCK, "max_speed": 3.0})

    def enough():
        got = ros_probe.json("/agv/cspace")
        return got and got[-1].get("letters", 0) >= 10 and got[-1]

    last = ros_probe.wait_for(enough, 120.0, "10 observed edges on /agv/cspace")  # includes the start
    assert sup.poll() is None, processes.log(sup)
    assert last["observed"][:3] == ["bottom", "c", "b"]
    assert last["observed"] == last["expected"] and last["match"] is True
