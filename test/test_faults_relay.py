"""The fault relay node: forwards at once without a fault, applies a fault it is sent, refuses a bad one.

The node runs in this process (its own Context); its publishers are replaced by lists.
"""

from __future__ import annotations

import json

import pytest

pytestmark = pytest.mark.timeout(120)


@pytest.fixture
def relay(ros_env):
    rclpy = pytest.importorskip("rclpy")
    from rclpy.context import Context

    from agv_graph_control.nodes.fault_relay import FaultRelayNode

    ctx = Context()
    rclpy.init(args=[], context=ctx)
    node = FaultRelayNode(context=ctx)
    yield node
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


class _Pub:
    def __init__(self):
        self.sent = []

    def publish(self, msg):
        self.sent.append(msg)


def _state(k):
    from sensor_msgs.msg import JointState

    return JointState(name=["e1"], position=[k / 100.0])


def test_the_relay_links_every_commands_and_states_topic(relay):
    assert sorted(relay.links) == ["/agv/x/cmd", "/agv/x/state", "/agv/y/cmd", "/agv/y/state"]


def test_without_a_fault_every_message_goes_out_at_once(relay):
    link, _ = relay.links["/agv/x/state"]
    pub = _Pub()
    for k in range(20):
        relay.on_message(link, pub, _state(k))
    assert [m.position[0] for m in pub.sent] == [k / 100.0 for k in range(20)]


def test_a_fault_is_applied_and_ended(relay):
    from std_msgs.msg import String

    link, _ = relay.links["/agv/x/cmd"]
    pub = _Pub()
    relay.on_fault(String(data=json.dumps({"freeze": True})))
    for k in range(10):
        relay.on_message(link, pub, _state(k))
    assert pub.sent == [] and link.dropped == 10
    relay.on_fault(String(data=json.dumps({"delay": 30.0})))
    relay.on_message(link, pub, _state(1))
    relay.deliver()
    assert pub.sent == [] and link.next_due() is not None
    relay.on_fault(String(data="{}"))
    relay.on_message(link, pub, _state(2))
    assert [m.position[0] for m in pub.sent] == [0.02]


@pytest.mark.parametrize("text", ['{"drop": 2}', "[1]", "{", '{"dealy": 0.1}'])
def test_a_bad_fault_is_refused_and_the_old_one_kept(relay, text):
    from std_msgs.msg import String

    relay.on_fault(String(data='{"drop": 0.3}'))
    relay.on_fault(String(data=text))
    assert relay.fault.drop == 0.3 and relay.last_error
