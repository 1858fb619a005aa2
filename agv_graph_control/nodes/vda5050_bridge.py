"""The ``vda5050_bridge`` node: VDA 5050 AGVs (over MQTT) that look to the supervisor like vehicle nodes."""

from __future__ import annotations

import queue
import sys

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from agv_graph_control.control.kinematics import CommandError, motion_from_lists
from agv_graph_control.control.movement_authority import AuthorityError, authority_from_lists, default_deceleration
from agv_graph_control.control.settings import help_text
from agv_graph_control.nodes import topics
from agv_graph_control.nodes.common import QOS, declare_settings, main_for, refuse_changes, stamp_seconds
from agv_graph_control.vda5050.settings import Vda5050BridgeSettings

DESCRIPTION = """vda5050_bridge: drives VDA 5050 (2.x) AGVs from the supervisor (agv_graph_control).

For every AGV id it subscribes /agv/<id>/cmd and publishes /agv/<id>/state and
/agv/<id>/status exactly as a vehicle node does, and speaks VDA 5050 over MQTT on
<interface_name>/v2/<manufacturer>/<serial>/{order,instantActions,state,connection,
factsheet,visualization}. An authority becomes an order (update) whose base ends at its
limit (at most lead_time of travel plus the stopping distance ahead of the AGV) and whose
horizon is the rest of the route; the AGV's state becomes the stamped state, with the stamp
of the authority the bridge holds for it. An expired authority or a commanded stop sends
stopPause, a shorter authority cancelOrder. A lost broker, or a connection that is not
ONLINE, stops the states (the supervisor stops); on reconnection a left-over order is
cancelled before the states resume. Every message is validated against the VDA 5050
schemas; refused ones are counted in the status and never move an AGV. See docs/vda5050.md.

usage: vda5050_bridge [--help] --ros-args [-p NAME:=VALUE ...] [--params-file FILE]

%s
"""


class Vda5050BridgeNode(Node):
    """Thin ROS adapter over `agv_graph_control.vda5050.bridge.VdaVehicle` (one per AGV) and MQTT."""

    def __init__(self, **kwargs):
        super().__init__("vda5050_bridge", **kwargs)
        from agv_graph_control.graph import load_graph
        from agv_graph_control.vda5050.bridge import VdaVehicle
        from agv_graph_control.vda5050.mqtt import MqttLink
        from agv_graph_control.vda5050.protocol import topic_name

        # Every parameter: vda5050.settings.Vda5050BridgeSettings (default, range, unit, meaning).
        st = self.settings = declare_settings(self, Vda5050BridgeSettings)
        ids = [topics.check_agv_id(i) for i in st.agv_ids]
        serials = st.serial_numbers
        self.manufacturer, self.interface = st.manufacturer, st.interface_name
        host, port, spec, map_id, lead = st.broker_host, st.broker_port, st.graph, st.map_id, st.lead_time
        decel = st.deceleration or default_deceleration(st.max_speed)
        rate = st.rate_hz
        refuse_changes(self)
        serials = list(serials or ids)
        if len(serials) != len(ids):
            raise ValueError(f"serial_numbers {serials}: give one per AGV id {ids}")
        self.graph = load_graph(spec)
        map_id = map_id or self.graph.name or "graph"
        self.vehicles = {i: VdaVehicle(i, self.graph, self.manufacturer, s, decel, lead, map_id)
                         for i, s in zip(ids, serials)}
        self.by_serial = {s: i for i, s in zip(ids, serials)}
        self._topic = lambda i, kind: topic_name(self.interface, self.manufacturer,  # noqa: E731
                                                 self.vehicles[i].serial, kind)
        self.inbox: queue.Queue = queue.Queue()
        self.state_pubs, self.status_pubs, self._status_key = {}, {}, {}
        for i in ids:
            self.state_pubs[i] = self.create_publisher(JointState, topics.state_topic(i), QOS["sensor"])
            self.status_pubs[i] = self.create_publisher(String, topics.status_topic(i), QOS["latched"])
            self.create_subscription(JointState, topics.command_topic(i), lambda m, i=i: self.on_command(i, m),
                                     QOS["command_queue"])
        self._wake = self.create_guard_condition(self.drain)
        subs = [f"{self.interface}/+/{self.manufacturer}/{v.serial}/{k}" for v in self.vehicles.values()
                for k in ("state", "connection", "factsheet", "visualization")]
        self.link = MqttLink(f"agv_graph_control-bridge-{'-'.join(serials)}-{id(self) & 0xffff:x}", host, port,
                             subs, self._from_mqtt, lambda: self._event("up"), lambda: self._event("down"))
        self.create_timer(1.0 / rate, self.tick)
        self.create_timer(1.0, lambda: self.publish_status(force=True))
        self.link.start()
        for i in ids:
            self.publish_status(i, force=True)
        self.get_logger().info(f"VDA 5050 bridge for {', '.join(f'{i}={self.vehicles[i].serial}' for i in ids)} "
                               f"on {host}:{port} ({self.interface}/v2/{self.manufacturer}/...), graph "
                               f"{self.graph.name or spec}, lead_time {lead:g} s")

    # ------------------------------------------------------------------ MQTT (paho's thread)
    def _from_mqtt(self, topic: str, payload: bytes) -> None:
        self.inbox.put(("msg", topic, payload))
        self._wake.trigger()

    def _event(self, what: str) -> None:
        self.inbox.put((what, None, None))
        self._wake.trigger()

    def _send(self, agv_id: str, out) -> None:
        for kind, msg in out:
            self.link.publish(self._topic(agv_id, kind), msg, kind)

    # ------------------------------------------------------------------ ROS thread
    def clock(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def drain(self) -> None:
        from agv_graph_control.vda5050.protocol import MessageError, parse_topic

        while True:
            try:
                what, topic, payload = self.inbox.get_nowait()
            except queue.Empty:
                return
            now = self.clock()
            if what == "up":
                self.get_logger().info("connected to the MQTT broker")
                for v in self.vehicles.values():
                    v.broker_back()
                continue
            if what == "down":
                self.get_logger().warning("lost the MQTT broker: every VDA 5050 AGV's state goes stale "
                                          "(the supervisor stops); reconnecting")
                for i, v in self.vehicles.items():
                    v.broker_lost()
                    self.publish_status(i)
                continue
            try:
                _, _, _, serial, kind = parse_topic(topic)
            except MessageError as exc:
                self.get_logger().warning(f"refused: {exc}", throttle_duration_sec=5.0)
                continue
            agv_id = self.by_serial.get(serial)
            if agv_id is None:
                continue
            v = self.vehicles[agv_id]
            before = v.connection
            out, why = v.on_message(kind, payload, now)
            self._send(agv_id, out)
            if why is not None:
                self.get_logger().warning(f"{agv_id}: refused {kind}: {why}", throttle_duration_sec=2.0)
            if v.connection != before and v.connection == "ONLINE":
                self.get_logger().info(f"{agv_id}: connection ONLINE")
            elif v.connection != before:
                self.get_logger().warning(f"{agv_id}: connection {v.connection}")
            if kind == "state" and why is None:
                self.publish_state(agv_id)
            self.publish_status(agv_id)

    def publish_state(self, agv_id: str) -> None:
        got = self.vehicles[agv_id].state_for_supervisor()
        if got is None:
            return
        st, held = got
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(round(st.stamp * 1e9)), 1_000_000_000)
        msg.header.frame_id = agv_id
        msg.name, msg.position, msg.velocity, msg.effort = [st.edge], [st.position], [st.velocity], [held]
        self.state_pubs[agv_id].publish(msg)

    def on_command(self, agv_id: str, msg: JointState) -> None:
        v = self.vehicles[agv_id]
        try:
            motion_from_lists(msg.name, msg.velocity)
            a = authority_from_lists(msg.name, msg.position, msg.effort, stamp_seconds(msg.header.stamp), self.graph)
        except (CommandError, AuthorityError) as exc:
            v.counts["refused_commands"] += 1
            v.last_refusal = str(exc)
            self.get_logger().warning(f"{agv_id}: refused command: {exc}", throttle_duration_sec=1.0)
            return
        out, why = v.offer(a, list(msg.velocity), self.clock())
        self._send(agv_id, out)
        if why not in (None, "outdated"):
            self.get_logger().info(f"{agv_id}: authority not taken: {why}", throttle_duration_sec=1.0)

    def tick(self) -> None:
        now = self.clock()
        for i, v in self.vehicles.items():
            out = v.tick(now)
            if out:
                self._send(i, out)

    def publish_status(self, agv_id: str | None = None, force: bool = False) -> None:
        import json

        for i in ([agv_id] if agv_id else list(self.vehicles)):
            d = self.vehicles[i].status()
            key = (d["state"], d["reason"], d["refused"], d["connection"])
            if force or key != self._status_key.get(i):
                self._status_key[i] = key
                self.status_pubs[i].publish(String(data=json.dumps(d)))

    def close(self) -> None:
        self.link.stop()


def main(args=None) -> int:
    """Entry point of the ``vda5050_bridge`` executable."""
    return main_for(Vda5050BridgeNode, DESCRIPTION % help_text(Vda5050BridgeSettings), args)


if __name__ == "__main__":
    sys.exit(main())
