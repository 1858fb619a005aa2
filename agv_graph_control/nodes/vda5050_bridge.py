"""The ``vda5050_bridge`` node: VDA 5050 AGVs (over MQTT) that look to the supervisor like vehicle nodes."""

from __future__ import annotations

import queue
import sys

from sensor_msgs.msg import JointState
from std_msgs.msg import String

from agv_graph_control.control.kinematics import CommandError, motion_from_lists
from agv_graph_control.control.movement_authority import AuthorityError, authority_from_lists, default_deceleration
from agv_graph_control.control.settings import help_text
from agv_graph_control.nodes import topics
from agv_graph_control.nodes.common import QOS, LogThrottle, main_for, stamp_seconds
from agv_graph_control.nodes.managed import ManagedNode
from agv_graph_control.vda5050.settings import Vda5050BridgeSettings

#: Commands taken per wake-up of a command subscription (the queued ones behind the first).
DRAIN_LIMIT = 200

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
schemas; refused ones are counted in the status and never move an AGV.

A managed (lifecycle) node: configure connects to the broker; inactive it sends no order
(stopPause and cancelOrder bring every AGV to rest) and still forwards the states;
activate needs the broker and every AGV at rest; autostart (default) activates it once
the broker is reached; its stop before exit is the same controlled stop. See docs/vda5050.md.

usage: vda5050_bridge [--help] --ros-args [-p NAME:=VALUE ...] [--params-file FILE]

%s
"""


class Vda5050BridgeNode(ManagedNode):
    """Thin ROS adapter over `agv_graph_control.vda5050.bridge.VdaVehicle` (one per AGV) and MQTT.

    A managed node (`agv_graph_control.nodes.managed`): configure reads the parameters, creates
    the topics and connects to the broker; inactive, it takes no authority and sends no order
    (every reachable AGV is brought to rest, `VdaVehicle.hold`) while its states still reach the
    supervisor; activate needs the broker and every reachable AGV at rest; with ``autostart`` it
    activates itself once the broker is reached. Its stop before exit (`halt`) is the same
    controlled stop.
    """

    #: With autostart, activate once the broker is reached (`_autoactivate`), not at construction.
    activates_at_start = False

    def __init__(self, **kwargs):
        self.link = None
        self.vehicles = {}
        self._wake = None
        self._autoactivate = False
        self._halting = None
        # Every parameter: vda5050.settings.Vda5050BridgeSettings (default, range, unit, meaning).
        super().__init__("vda5050_bridge", Vda5050BridgeSettings, **kwargs)
        self._autoactivate = bool(self.settings.autostart) and self.configured
        self._guard()  # before the executor is chosen (`common.executor_for`), whatever the state

    def _guard(self):
        if self._wake is None:  # one for the node's life: the MQTT thread's wake-up of `drain`
            self._wake = self.create_guard_condition(self.drain)
        return self._wake

    def configure(self) -> None:
        """Read the parameters, create the topics, connect to the broker (lifecycle configure)."""
        from agv_graph_control.graph import load_graph
        from agv_graph_control.vda5050.bridge import VdaVehicle
        from agv_graph_control.vda5050.mqtt import MqttLink
        from agv_graph_control.vda5050.protocol import topic_name

        st = self.settings
        ids = [topics.check_agv_id(i) for i in st.agv_ids]
        serials = st.serial_numbers
        self.manufacturer, self.interface = st.manufacturer, st.interface_name
        host, port, spec, map_id, lead = st.broker_host, st.broker_port, st.graph, st.map_id, st.lead_time
        self.broker = f"{host}:{port}"
        decel = st.deceleration or default_deceleration(st.max_speed)
        rate = st.rate_hz
        serials = list(serials or ids)
        if len(serials) != len(ids):
            raise ValueError(f"serial_numbers {serials}: give one per AGV id {ids}")
        if len(set(ids)) != len(ids) or len(set(serials)) != len(serials):
            raise ValueError(f"agv_ids {ids}, serial_numbers {serials}: give each AGV id and serial number once")
        for s in serials:   # each a level of the AGV's topics: '+', '#', '/' or a space would subscribe elsewhere
            topic_name(self.interface, self.manufacturer, s, "state")
        self.graph = load_graph(spec)
        map_id = map_id or self.graph.name or "graph"
        self.vehicles = {i: VdaVehicle(i, self.graph, self.manufacturer, s, decel, lead, map_id)
                         for i, s in zip(ids, serials)}
        for v in self.vehicles.values():
            v.active = False  # until activated: no authority taken, no order sent
        self.by_serial = {s: i for i, s in zip(ids, serials)}
        self._topic = lambda i, kind: topic_name(self.interface, self.manufacturer,  # noqa: E731
                                                 self.vehicles[i].serial, kind)
        self.inbox: queue.Queue = queue.Queue()
        self._due = LogThrottle()  # per-key log throttle (rclpy's is too slow for a flood)
        self.state_pubs, self.status_pubs, self._status_key, self._cmd_subs = {}, {}, {}, {}
        for i in ids:
            self.state_pubs[i] = self.create_publisher(JointState, topics.state_topic(i), QOS["sensor"])
            self.status_pubs[i] = self.create_publisher(String, topics.status_topic(i), QOS["latched"])
            self._cmd_subs[i] = self.create_subscription(JointState, topics.command_topic(i),
                                                         lambda m, i=i: self.on_command(i, m), QOS["command_queue"])
        wake = self._guard()
        subs = [f"{self.interface}/+/{self.manufacturer}/{v.serial}/{k}" for v in self.vehicles.values()
                for k in ("state", "connection", "factsheet", "visualization")]
        inbox = self.inbox

        def event(what):  # paho's thread: into this configuration's inbox, then wake the ROS thread
            inbox.put((what, None, None))
            wake.trigger()

        def message(topic, payload):
            inbox.put(("msg", topic, payload))
            wake.trigger()

        self.link = MqttLink(f"agv_graph_control-bridge-{'-'.join(serials)}-{id(self) & 0xffff:x}", host, port,
                             subs, message, lambda: event("up"), lambda: event("down"))
        self.create_timer(1.0 / rate, self.tick)
        self.create_timer(1.0, lambda: self.publish_status(force=True))
        self.link.start()
        for i in ids:
            self.publish_status(i, force=True)
        self.get_logger().info(f"VDA 5050 bridge for {', '.join(f'{i}={self.vehicles[i].serial}' for i in ids)} "
                               f"on {self.broker} ({self.interface}/v2/{self.manufacturer}/...), graph "
                               f"{self.graph.name or spec}, lead_time {lead:g} s"
                               + ("; activates once the broker is reached" if self._autostarting else ""))

    def activation_refusal(self) -> str | None:
        """Why the bridge cannot be activated now, or None: it needs the broker (else it cannot
        reach the AGVs) and every reachable AGV at rest (none still braking from a deactivation)."""
        if self.link is None or not self.link.connected.is_set():
            return (f"not connected to the MQTT broker at {self.broker}: the AGVs cannot be reached; "
                    "activate once it is (the log says 'connected to the MQTT broker')")
        moving = [i for i, v in self.vehicles.items() if not v.at_rest()]
        if moving:
            return (f"still bringing {', '.join(moving)} to rest (stopPause, cancelOrder); activate once "
                    "they stand")
        return None

    def activate(self) -> str | None:
        """Take the supervisor's authorities again (lifecycle activate)."""
        why = self.activation_refusal()
        if why is not None:
            return why
        self._autoactivate = False
        for i, v in self.vehicles.items():
            v.resume()
            self.publish_status(i, force=True)
        return None

    def deactivate(self) -> None:
        """A controlled stop (lifecycle deactivate): no authority taken, every reachable AGV brought
        to rest (``stopPause``, ``cancelOrder``) and then holding no order."""
        self.hold_all()

    def hold_all(self) -> None:
        now = self.clock()
        for i, v in self.vehicles.items():
            self._send(i, v.hold(now))
            self.publish_status(i, force=True)

    def release(self) -> None:
        """Disconnect from the broker (lifecycle cleanup); the AGVs stay as they are (at rest after a
        deactivation, holding no order)."""
        self._autoactivate = False
        if self.link is not None:
            self.link.stop()
            self.link = None
        self.vehicles = {}

    def halt(self, reason: str) -> None:
        """Stop before exit (`common.main_for`): the controlled stop of every reachable AGV."""
        self._halting = reason
        if self.link is not None and self.vehicles:
            self.get_logger().info(f"bringing {', '.join(self.vehicles)} to rest before exit ({reason})")
            self.hold_all()

    def halted(self) -> bool:
        """True once every reachable AGV reports itself at rest after `halt` (or none can be reached)."""
        return self.link is None or all(v.at_rest() for v in self.vehicles.values())

    # ------------------------------------------------------------------ MQTT (paho's thread)
    def _send(self, agv_id: str, out) -> None:
        if self.link is None:
            return
        for kind, msg in out:
            self.link.publish(self._topic(agv_id, kind), msg, kind)

    # ------------------------------------------------------------------ ROS thread
    def clock(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def drain(self) -> None:
        from agv_graph_control.vda5050.protocol import MessageError, parse_topic

        while self.link is not None:
            try:
                what, topic, payload = self.inbox.get_nowait()
            except queue.Empty:
                return
            now = self.clock()
            if what == "up":
                self.get_logger().info("connected to the MQTT broker")
                for v in self.vehicles.values():
                    v.broker_back()
                self._try_autoactivate()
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
                if self._due("topic", 5.0):
                    self.get_logger().warning(f"refused: {exc}")
                continue
            agv_id = self.by_serial.get(serial)
            if agv_id is None:
                continue
            v = self.vehicles[agv_id]
            before = v.connection
            out, why = v.on_message(kind, payload, now)
            self._send(agv_id, out)
            if why is not None and self._due(f"refused {agv_id} {kind}", 2.0):
                self.get_logger().warning(f"{agv_id}: refused {kind}: {why}")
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
        """Take ``msg`` and every command queued behind it.

        The executor hands over one message per wake-up; on a busy machine its wake-ups (two
        command subscriptions, the MQTT inbox, the watchdog) fall behind the supervisor's
        commands, which then wait in the queue past their validity: every authority would
        arrive expired and the AGVs stand. So each wake-up drains the queue, in order.
        """
        self.take_command(agv_id, msg)
        sub = self._cmd_subs[agv_id]
        for _ in range(DRAIN_LIMIT):
            try:
                with sub.handle:
                    got = sub.handle.take_message(JointState, False)
            except Exception:  # rclpy's InvalidHandle at shutdown, or an RCLError
                return
            if got is None:
                return
            self.take_command(agv_id, got[0])

    def take_command(self, agv_id: str, msg: JointState) -> None:
        """Check one command and offer its authority to the AGV's `VdaVehicle`."""
        v = self.vehicles[agv_id]
        try:
            motion_from_lists(msg.name, msg.velocity)
            a = authority_from_lists(msg.name, msg.position, msg.effort, stamp_seconds(msg.header.stamp), self.graph)
        except (CommandError, AuthorityError) as exc:
            v.counts["refused_commands"] += 1
            v.last_refusal = str(exc)
            if self._due(f"refused {agv_id}", 1.0):
                self.get_logger().warning(f"{agv_id}: refused command: {exc}")
            return
        out, why = v.offer(a, list(msg.velocity), self.clock())
        self._send(agv_id, out)
        if why not in (None, "outdated") and v.active and self._due(f"not taken {agv_id}", 1.0):
            self.get_logger().info(f"{agv_id}: authority not taken: {why}")

    def tick(self) -> None:
        now = self.clock()
        for i, v in self.vehicles.items():
            out = v.tick(now)
            if out:
                self._send(i, out)
        self._try_autoactivate()

    def _try_autoactivate(self) -> None:
        """With ``autostart``: activate once activation has what it needs (the broker)."""
        if self._autoactivate and self.lifecycle_state == "inactive" and self.activation_refusal() is None:
            self._autoactivate = False
            self.trigger_activate()

    def publish_status(self, agv_id: str | None = None, force: bool = False) -> None:
        import json

        for i in ([agv_id] if agv_id else list(self.vehicles)):
            v = self.vehicles[i]
            key = (v.mode, v.reason, v.counts["refused_messages"], v.connection)
            if force or key != self._status_key.get(i):
                self._status_key[i] = key
                self.status_pubs[i].publish(String(data=json.dumps({**v.status(),
                                                                    "lifecycle": self.lifecycle_state})))

    def close(self) -> None:
        """Disconnect at exit (after `halt`)."""
        if self.link is not None:
            self.link.stop()
            self.link = None


def main(args=None) -> int:
    """Entry point of the ``vda5050_bridge`` executable."""
    return main_for(Vda5050BridgeNode, DESCRIPTION % help_text(Vda5050BridgeSettings), args)


if __name__ == "__main__":
    sys.exit(main())
