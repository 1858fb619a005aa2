"""One subscription per peer state topic for all the vehicle nodes of one process (``vehicles``).

Each vehicle node watches the other vehicles' stamped states for its own protective stop
(`agv_graph_control.nodes.vehicle.VehicleNode.peer_hazard`). Alone in its process it subscribes
to every ``/agv/<id>/state`` itself; K vehicle nodes in one process (``agv run
--vehicles-per-process K``) would make K subscriptions to each topic, K times the same message
received and parsed, which is what made a 16-AGV fleet saturate two cores (N (N - 1) state
subscriptions at 20 Hz, docs/fleet.md). The `PeerHub` node of the process makes one subscription
per topic instead, parses each state once (on the vehicles' graph), keeps the newest state of
every AGV, and every vehicle node of the process reads from it. The process's own vehicles hand
their states to the hub as they publish them (`offer`): no subscription to those.

The vehicles' self-protection is unchanged: every vehicle still judges every peer it watches from
that peer's newest stamped state received by its process, the same messages on the same QoS as its
own subscription would receive (a vehicle with a ``peers`` list reads only those). The hub is only
where they are received: one callback per message instead of K.
"""

from __future__ import annotations

import re
import threading

from rclpy.node import Node
from sensor_msgs.msg import JointState

from agv_graph_control.control.settings import VehicleSettings
from agv_graph_control.control.stamped_state import StateError, WriterWatch, check_not_ahead
from agv_graph_control.nodes import topics
from agv_graph_control.nodes.common import QOS, node_seconds, state_from_message

#: How often the hub looks for new vehicles' state topics while a vehicle discovers its peers (s).
DISCOVERY_PERIOD = 1.0
#: How far ahead of the hub's clock a state may be stamped, for vehicles with the default clock
#: bound and silent peer's timeout (as `VehicleNode.on_peer_state` allows): the hub takes the
#: largest bound of the vehicles it serves (`attach`).
AHEAD_BOUND = VehicleSettings().clock_bound + VehicleSettings().peer_timeout
_STATE_TOPIC = re.compile(r"^/agv/([A-Za-z][A-Za-z0-9_]*)/state$")


class PeerHub(Node):
    """The peer states shared by the vehicle nodes of one process (see the module docstring).

    A vehicle node given the hub (``VehicleNode(peer_hub=hub)``) calls `attach` at configure with its
    graph; the first graph attached is the hub's, and a vehicle on another graph keeps its own
    subscriptions. `states` may be read from any thread (a multi-threaded executor would run the
    vehicles' ticks beside the hub's callbacks): new AGVs are added under a lock by replacing the
    mapping, so a reader iterates a mapping that no other thread resizes; states are written under
    it too.
    """

    def __init__(self, node_name: str, **kwargs):
        super().__init__(node_name, **kwargs)
        self.graph_spec = None
        self.graph = None
        self.states: dict = {}          # agv_id -> newest StampedState (or None before the first)
        self.received = 0               # state messages taken, for the status of the vehicles
        self.writers = None             # two writers on a watched state topic (`attach` makes it)
        self._subs = {}
        self.local: set = set()         # the AGVs of this process (fed by `offer`, not subscribed)
        self._lock = threading.Lock()
        self._discovery = None
        self.ahead_bound = AHEAD_BOUND  # the largest of the vehicles' (`attach`)

    def attach(self, graph_spec: str, graph, discover: bool, agv_id: str,
               ahead_bound: float = AHEAD_BOUND) -> bool:
        """Serve vehicle ``agv_id`` on ``graph`` (``graph_spec`` its parameter); False for another
        graph. Its own states come by `offer`. ``ahead_bound``: how far ahead of the clock the
        vehicle takes a peer's state (its clock_bound + peer_timeout); the hub takes the largest."""
        with self._lock:
            self.ahead_bound = max(self.ahead_bound, float(ahead_bound))
            if self.graph is None:
                self.graph_spec, self.graph = graph_spec, graph
                self.writers = WriterWatch(graph)
            elif graph_spec != self.graph_spec:
                return False
            self.local.add(agv_id)
            if agv_id not in self.states:
                self.states = {**self.states, agv_id: None}
        if discover and self._discovery is None:
            self._discovery = self.create_timer(DISCOVERY_PERIOD, self.discover)
            self.discover()
        return True

    def watch(self, agv_id: str) -> None:
        """Subscribe to ``/agv/<agv_id>/state`` (once per process)."""
        with self._lock:
            if agv_id in self._subs or agv_id in self.local:
                return
            self.states = {**self.states, agv_id: None}
            self._subs[agv_id] = self.create_subscription(
                JointState, topics.relative(topics.state_topic(agv_id)),
                lambda m, i=agv_id: self.on_state(i, m),
                QOS["sensor"])
        self.get_logger().info(f"watching {agv_id} for the vehicles of this process")

    def discover(self) -> None:
        """Watch every vehicle's state topic of this namespace."""
        ns = self.get_namespace().rstrip("/")
        for name, _types in self.get_topic_names_and_types():
            m = _STATE_TOPIC.match(name[len(ns):]) if name.startswith(ns + "/agv/") else None
            if m:
                self.watch(m.group(1))

    def on_state(self, agv_id: str, msg: JointState) -> None:
        try:
            st = check_not_ahead(state_from_message(agv_id, msg, self.graph),
                                 self.get_clock().now().nanoseconds * 1e-9,
                                 self.ahead_bound)
        except StateError:
            return
        if self.writers is not None:
            self.writers.observe(st, node_seconds(self))
        self.offer(agv_id, st)

    def offer(self, agv_id: str, st) -> None:
        """Keep ``st`` (a `StampedState`) if it is newer than the one held."""
        with self._lock:   # not lost to a `watch` copying the mapping meanwhile
            old = self.states.get(agv_id)
            if old is None or st.stamp > old.stamp:
                self.states[agv_id] = st   # an existing key: the mapping is not resized
            self.received += 1
