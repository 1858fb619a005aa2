"""The ``fault_relay`` node: passes chosen topics through faulty links (tests and benchmarks only)."""

from __future__ import annotations

import json
import sys
import time

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from agv_graph_control.control.settings import FaultRelaySettings, help_text
from agv_graph_control.faults import FaultyLink, LinkFault
from agv_graph_control.nodes import topics
from agv_graph_control.nodes.common import QOS, declare_settings, main_for, refuse_changes

#: Where the relay takes its fault (latched JSON, see `agv_graph_control.faults.LinkFault`).
FAULT_TOPIC = "/agv/fault_relay/fault"
#: Where it reports its counts (latched JSON, 1 Hz and on every change of fault).
STATUS_TOPIC = "/agv/fault_relay/status"

DESCRIPTION = """fault_relay: re-publishes chosen topics through faulty links (agv_graph_control).

Never on the product path: tests and the fault campaign (make faults) start it, and
remap the nodes whose topics it relays. For every AGV id it relays the commands
/agv/<id>/cmd_raw -> /agv/<id>/cmd (the supervisor remapped to publish on cmd_raw)
and the states /agv/<id>/state_raw -> /agv/<id>/state (the vehicle remapped to publish
on state_raw), each with the QoS of the original topic. With no fault it forwards
every message at once, unchanged. A fault arrives as JSON on /agv/fault_relay/fault,
e.g. {"drop": 0.3} or {"delay": 0.1, "jitter": 0.03, "duplicate": 0.1, "reorder": 0.1}
or {"freeze": true} ({} ends it); a bad one is refused on /agv/fault_relay/status.

usage: fault_relay [--help] --ros-args [-p NAME:=VALUE ...] [--params-file FILE]

%s
"""


class FaultRelayNode(Node):
    """One `agv_graph_control.faults.FaultyLink` per relayed topic."""

    def __init__(self, **kwargs):
        super().__init__("fault_relay", **kwargs)
        # Every parameter: control.settings.FaultRelaySettings (default, range, unit, meaning).
        st = self.settings = declare_settings(self, FaultRelaySettings)
        ids = [topics.check_agv_id(i) for i in st.agv_ids]
        links, seed, rate = st.links, st.seed, st.rate_hz
        refuse_changes(self)
        bad = sorted(set(links) - {"cmd", "state"})
        if bad or not links:
            raise ValueError(f"links {list(links)}: give cmd, state or both")
        self.links = {}
        for k, i in enumerate(ids):
            for kind in links:
                if kind == "cmd":
                    src, dst, qos = topics.command_topic(i) + "_raw", topics.command_topic(i), QOS["command"]
                else:
                    src, dst, qos = topics.state_topic(i) + "_raw", topics.state_topic(i), QOS["sensor"]
                link = FaultyLink(seed=seed * 1000 + 2 * k + (kind == "state"))
                pub = self.create_publisher(JointState, topics.relative(dst), qos)
                self.create_subscription(JointState, topics.relative(src), lambda m, link=link, pub=pub: self.on_message(link, pub, m),
                                         qos)
                self.links[dst] = (link, pub)
        self.fault = LinkFault()
        self.last_error = None
        self.status_pub = self.create_publisher(String, topics.relative(STATUS_TOPIC), QOS["latched"])
        self.create_subscription(String, topics.relative(FAULT_TOPIC), self.on_fault, QOS["latched"])
        self.create_timer(1.0 / rate, self.deliver)
        self.create_timer(1.0, self.publish_status)
        self.publish_status()
        self.get_logger().info(f"relaying {', '.join(sorted(self.links))} (from <topic>_raw)")

    def on_message(self, link: FaultyLink, pub, msg) -> None:
        if self.fault.passes_through:
            link.received += 1
            link.delivered += 1
            pub.publish(msg)
            return
        link.push(time.monotonic(), msg)
        for m in link.due(time.monotonic()):
            pub.publish(m)

    def deliver(self) -> None:
        now = time.monotonic()
        for link, pub in self.links.values():
            for m in link.due(now):
                pub.publish(m)

    def on_fault(self, msg: String) -> None:
        try:
            fault = LinkFault.from_dict(json.loads(msg.data))
        except (ValueError, TypeError, RecursionError) as exc:  # FaultError, JSON errors, bad values
            self.last_error = str(exc)
            self.get_logger().warning(f"refused fault {msg.data[:80]!r}: {exc}")
        else:
            self.fault, self.last_error = fault, None
            for link, _ in self.links.values():
                link.set_fault(fault)
            self.get_logger().info(f"fault now {fault}")
        self.publish_status()

    def publish_status(self) -> None:
        d = {"fault": self.fault.__dict__, "error": self.last_error,
             "links": {t: link.counts() for t, (link, _) in self.links.items()}}
        self.status_pub.publish(String(data=json.dumps(d)))


def main(args=None) -> int:
    """Entry point of the ``fault_relay`` executable."""
    return main_for(FaultRelayNode, DESCRIPTION % help_text(FaultRelaySettings), args)


if __name__ == "__main__":
    sys.exit(main())
