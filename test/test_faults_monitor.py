"""Malformed JSON on the topics the monitor reads is counted and skipped: it never ends the monitor.

Before, ``null`` or ``[1]`` on /agv/events ended ``agv run`` (AttributeError) and
``{"symbol": 5}`` ended ``agv monitor``. The node runs in this process (its own Context).
"""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.timeout(120)

BAD = ["null", "[1]", "5", '"text"', "{", "[" * 100_000, "NaN"]


@pytest.fixture
def monitor(ros_env):
    rclpy = pytest.importorskip("rclpy")
    from rclpy.context import Context

    from agv_graph_control.nodes.monitor import MonitorNode

    ctx = Context()
    rclpy.init(args=[], context=ctx)
    node = MonitorNode(context=ctx)
    yield node
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def _msg(text):
    from std_msgs.msg import String

    return String(data=text)


@pytest.mark.parametrize("text", BAD + ['{"symbol": 5}', '{"symbol": null}', '{"index": 1}',
                                        '{"symbol": "(x1)", "t": "soon"}'])
def test_a_malformed_event_is_counted_and_skipped(monitor, text):
    monitor.on_event(_msg(text))
    assert monitor.events == [] and monitor.malformed["/agv/events"] == 1
    monitor.on_event(_msg('{"symbol": "(x1)", "index": 0, "t": 1.5, "inferred": false}'))
    assert [e["symbol"] for e in monitor.events] == ["(x1)"]
    assert monitor.snapshot()["word"] == "(x1)" and "(x1)" in monitor.render()


@pytest.mark.parametrize("text", BAD + ['{"stop": 3}', '{"r": "far"}', '{"stops": true}',
                                        '{"separation": [0.1]}'])
def test_a_malformed_cspace_state_is_counted_and_skipped(monitor, text):
    monitor.on_cspace(_msg('{"cell": "D12", "r": 0.5, "separation": 0.3, "stops": 1}'))
    monitor.on_cspace(_msg(text))
    assert monitor.malformed["/agv/cspace"] == 1 and monitor.cspace["cell"] == "D12"
    snap = monitor.snapshot()
    assert snap["supervisor_stops"] == 1 and snap["malformed_messages"] == {"/agv/cspace": 1}
    assert "cell D12" in monitor.render()


@pytest.mark.parametrize("text", BAD + ['{"state": 1}', '{"refused": "many"}'])
def test_a_malformed_vehicle_status_is_counted_and_skipped(monitor, text):
    monitor.on_status("x", _msg(text))
    assert monitor.status["x"] is None and monitor.malformed["/agv/x/status"] == 1
    monitor.on_status("x", _msg('{"state": "protective_stop", "refused": 2}'))
    assert monitor.vehicle_stops["x"] == 1 and monitor.snapshot()["agvs"]["x"] is None
    monitor.render()


def test_vehicle_stops_are_counted_by_kind(monitor):
    monitor.on_status("x", _msg('{"state": "protective_stop", "reason": "peer y too close", "stop_kind": "peer"}'))
    monitor.on_status("x", _msg('{"state": "protective_stop", "reason": "peer y too close", "stop_kind": "peer"}'))
    monitor.on_status("x", _msg('{"state": "moving"}'))
    monitor.on_status("x", _msg('{"state": "protective_stop", "reason": "no valid command for 0.5 s", '
                                '"stop_kind": "command timeout"}'))
    monitor.on_status("x", _msg('{"state": "waiting", "stop_kind": null}'))
    monitor.on_status("x", _msg('{"state": "protective_stop", "reason": "from an older vehicle"}'))
    snap = monitor.snapshot()
    assert snap["vehicle_stops"]["x"] == 3
    assert snap["vehicle_stop_kinds"] == {"peer": 1, "command timeout": 1, "unknown": 1}
    monitor.on_status("x", _msg('{"state": "protective_stop", "stop_kind": 3}'))  # not a string: skipped
    assert monitor.malformed["/agv/x/status"] == 1
