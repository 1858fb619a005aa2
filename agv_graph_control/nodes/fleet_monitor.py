"""The fleet monitor: a node that watches a running fleet (the runner's summary, the tests).

It subscribes to every AGV's state (the least separation of the run, judged from the
stamped states by `SeparationWatch`, the one separation function of the package), to every
vehicle's status (protective stops, summed over restarts), to the traffic supervisor's
status and to the dispatcher's order status and reply topics. It runs in its own
Context, spun in a thread of its own, so that a caller can simply read `snapshot`.
"""

from __future__ import annotations

import collections
import json
import math
import threading
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from agv_graph_control.control.payloads import FLEET_STATUS, ORDER_STATUS, PROGRESS, VEHICLE_STATUS
from agv_graph_control.control.progress_watch import ProgressWatch
from agv_graph_control.control.region_control import ownership_findings
from agv_graph_control.control.settings import VehicleSettings
from agv_graph_control.control.stamped_state import OBSERVER_AHEAD, SeparationWatch, StateError, check_not_ahead
from agv_graph_control.nodes import topics
from agv_graph_control.nodes.common import QOS, node_seconds, state_from_message


#: A region's status older than this (s) is not used for the ownership checks.
STATUS_FRESH = 1.5
#: The default bound (s) on the difference between the region supervisors' clocks in the ownership
#: checks: the vehicles' default ``clock_bound`` (one machine: 0; across machines: what the time
#: synchronisation guarantees).
CLOCK_BOUND = VehicleSettings().clock_bound
#: How many of the latest order replies and progress events the monitor keeps.
MAX_KEPT = 10_000
#: How many of the apparent two-commander cases (refuted by the intervals) are kept as examples.
APPARENT_KEPT = 5


# The keys read here, named through their schemas (control.payloads): a key renamed there fails
# at import, not silently at run time.
_V_STOPS, _V_STATE, _V_REASON, _V_STOP_KIND = (VEHICLE_STATUS.key(k) for k in
                                               ("protective_stops", "state", "reason", "stop_kind"))
_F_REGION, _F_REGIONS, _F_STARTED, _F_COMMANDING, _F_OWNED, _F_RESUMED, _F_AGVS = (
    FLEET_STATUS.key(k) for k in ("region", "regions", "started", "commanding", "owned", "resumed", "agvs"))
_A_ORDER, _A_DWELLING = "order", "dwelling"   # an AGV's entry of FLEET_STATUS's `agvs`
_O_COUNTS, _O_REFUSED, _O_ORDERS = (ORDER_STATUS.key(k) for k in ("counts", "refused", "orders"))
_PROGRESS_RECORDED = tuple(PROGRESS.key(k) for k in ("order", "agv", "event", "stage", "station"))


class FleetMonitor(Node):
    """Watch a fleet on the documented topics (docs/ros.md, "The fleet").

    Parameters
    ----------
    agv_ids : sequence of str
    graph : GuidePathGraph
    node_name : str
    recorder : agv_graph_control.recording.RunRecorder, optional
    sim_time : bool
        On simulated time (``use_sim_time``): its times (`now`, the records', the visits', the
        freshness of the region statuses) follow ``/clock``.
    clock_bound : float
        Bound (s) on the difference between the region supervisors' clocks, for the ownership
        checks (`control.region_control.ownership_findings`).
    liveness : tuple of float, optional
        ``(separation, window)``: judge deadlock and livelock as the simulator does
        (`control.progress_watch.ProgressWatch`, on the monitor's clock); the snapshot's
        ``liveness`` then says what it found.
    """

    def __init__(self, agv_ids, graph, node_name: str = "fleet_monitor", recorder=None, sim_time: bool = False,
                 clock_bound: float = CLOCK_BOUND, liveness: tuple | None = None):
        # recorder: a `recording.RunRecorder` (agv run --record): every state, stop and order
        # event it receives, written from the monitor's spin thread only.
        self.recorder = recorder
        self.sim_time = bool(sim_time)
        self.clock_bound = float(clock_bound)
        self._t0 = None if self.sim_time else time.monotonic()  # on simulated time: the first /clock
        self._stopped = {}
        self.agv_ids = list(agv_ids)
        self.graph = graph
        self.liveness = None if liveness is None else ProgressWatch(self.agv_ids, graph, *liveness)
        context = rclpy.Context()
        rclpy.init(args=[], context=context, signal_handler_options=SignalHandlerOptions.NO)
        try:
            from rclpy.parameter import Parameter

            super().__init__(node_name, context=context,
                             parameter_overrides=[Parameter("use_sim_time", value=self.sim_time)])
        except BaseException:
            rclpy.try_shutdown(context=context)
            raise
        self._lock = threading.Lock()
        self.watch = SeparationWatch(graph)
        self.states: dict = {}
        self.visits: dict = {a: [] for a in self.agv_ids}   # stations where an AGV stood still
        self.stops: dict = {a: 0 for a in self.agv_ids}     # protective stops, summed over restarts
        self._stop_base: dict = {a: 0 for a in self.agv_ids}
        self._stop_last: dict = {a: 0 for a in self.agv_ids}
        self.vehicle_status: dict = {}
        self.traffic: dict | None = None
        # Region supervisors: the latest status of each, and the checks of ownership made on
        # every one received (an AGV commanded by two regions at once, or owned by none; and the
        # apparent cases, two lists of different ages naming one AGV, counted with a few examples).
        self.regions: dict = {}
        self._region_seen: dict = {}
        self._traffic_seen: float | None = None
        self.ownership = {"checks": 0, "two_commanders": [], "no_owner": [], "owners": {}, "apparent": 0,
                          "apparent_examples": [], "apparent_no_owner": 0}
        self.orders: dict | None = None
        # The latest order replies and progress events (bounded: a monitor may run for days).
        self.replies: collections.deque = collections.deque(maxlen=MAX_KEPT)
        self.progress: collections.deque = collections.deque(maxlen=MAX_KEPT)
        self.state_count = 0
        self._vertex_of = {}
        for name, e in graph.edges.items():
            self._vertex_of[name] = (e.tail, e.head, float(e.length))
        for a in self.agv_ids:
            self.create_subscription(JointState, topics.state_topic(a), lambda m, a=a: self._on_state(a, m),
                                     QOS["sensor_record"])
            self.create_subscription(String, topics.status_topic(a), lambda m, a=a: self._on_status(a, m),
                                     QOS["latched"])
        # A deep queue: with one supervisor per region several publishers share the topic, and a
        # depth of 1 would let one region's status overwrite another's before it is read.
        self.create_subscription(String, topics.FLEET_STATUS, self._on_traffic, QOS["event"])
        self.create_subscription(String, topics.FLEET_ORDER_STATUS, self._on_orders, QOS["latched"])
        self.create_subscription(String, topics.FLEET_ORDER_REPLY, self._on_reply, QOS["event"])
        self.create_subscription(String, topics.FLEET_PROGRESS, self._on_progress, QOS["event"])
        self.order_pub = self.create_publisher(String, topics.FLEET_ORDERS, QOS["command"])
        self._executor = SingleThreadedExecutor(context=context)
        self._executor.add_node(self)
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._spin, name=f"{node_name}-spin", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._closing.is_set() and self.context.ok():
            self._executor.spin_once(timeout_sec=0.05)

    # ------------------------------------------------------------------ time
    def seconds(self) -> float:
        """The monitor's clock (`common.node_seconds`): simulated seconds on simulated time."""
        return node_seconds(self)

    def now(self) -> float:
        """Seconds since the monitor's first reading of its clock (the records' ``t``)."""
        s = self.seconds()
        if self._t0 is None:
            if s <= 0.0:  # simulated time, no /clock yet
                return 0.0
            self._t0 = s
        return s - self._t0

    def elapsed(self, start: float, wall_now: float) -> float:
        """The run's time since ``start``: wall seconds (``wall_now - start``, monotonic), or on
        simulated time the simulated seconds since the monitor's first ``/clock``."""
        return self.now() if self.sim_time else wall_now - start

    # ------------------------------------------------------------------ callbacks
    def _on_state(self, a: str, msg: JointState) -> None:
        try:
            # Checked as the traffic supervisors and the vehicles check it (on the layout, finite, its
            # own frame_id) and not from the future: a state none of them takes is no AGV's.
            st = check_not_ahead(state_from_message(a, msg, self.graph),
                                 self.get_clock().now().nanoseconds * 1e-9, OBSERVER_AHEAD)
        except StateError:
            return
        if st.edge not in self._vertex_of:
            return
        with self._lock:
            self.state_count += 1
            self.states[a] = st
            self.watch.add(st)
            t = self._liveness_time()
            if t is not None:
                self.liveness.on_state(a, st.edge, st.position, t)
            if self.recorder is not None:
                self.recorder.write("vehicle_state", self.now(),
                                    {"agv_id": a, "edge": st.edge, "position": st.position,
                                     "velocity": st.velocity, "stamp": st.stamp})
            tail, head, length = self._vertex_of[st.edge]
            v = tail if st.position <= 1e-3 else head if st.position >= length - 1e-3 else None
            if v is not None and abs(st.velocity) <= 1e-3:
                seen = self.visits[a]
                if not seen or seen[-1][0] != v:
                    seen.append((v, self.seconds()))

    def _on_status(self, a: str, msg: String) -> None:
        try:
            d = json.loads(msg.data)
        except (ValueError, RecursionError):
            return
        if not isinstance(d, dict):
            return
        n = d.get(_V_STOPS)
        with self._lock:
            if type(n) is not int or n < 0:   # no counter, or not one: the last count stands
                n = self._stop_last[a]
            if n < self._stop_last[a]:       # a restarted vehicle counts from 0 again
                self._stop_base[a] += self._stop_last[a]
            self._stop_last[a] = n
            self.stops[a] = self._stop_base[a] + n
            self.vehicle_status[a] = d
            stopped = d.get(_V_STATE) == "protective_stop"
            if self.recorder is not None and stopped != self._stopped.get(a, False):
                self.recorder.write("protective_stop", self.now(),
                                    {"agv_id": a, "reason": str(d.get(_V_REASON) or ""), "active": stopped,
                                     "stop_kind": d.get(_V_STOP_KIND)})
            self._stopped[a] = stopped

    def _on_traffic(self, msg: String) -> None:
        # A traffic status as its schema has it (control.payloads.FLEET_STATUS: an object, each
        # declared field of its type, every AGV's entry an object): the view and the run's
        # summary read it, and one "true" on /fleet/status ended agv run.
        d, _why = FLEET_STATUS.parse(msg.data)
        if d is None or not all(isinstance(v, dict) for v in (d.get(FLEET_STATUS.key("agvs")) or {}).values()):
            return
        if (d.get(_F_REGION) is not None and not (
                type(d[_F_REGION]) is int and 0 <= d[_F_REGION] < 1000
                and type(d.get(_F_REGIONS, 1)) is int)):
            return   # not a traffic status (an object; a region's numbers are whole numbers)
        with self._lock:
            if d.get(_F_REGION) is None:
                self.traffic = d
                self._traffic_seen = self.seconds()
                self._pending(d)
                return
            self.regions[d[_F_REGION]] = d
            self._region_seen[d[_F_REGION]] = self.seconds()
            k = d.get(_F_REGIONS, 1)
            merged = dict(self.regions.get(0) or d)
            merged[_F_STARTED] = len(self.regions) >= k and all(x.get(_F_STARTED) for x in self.regions.values())
            merged[_F_REGIONS] = {str(r): x for r, x in sorted(self.regions.items())}
            self.traffic = merged
            if merged[_F_STARTED]:
                self._check_ownership()
                self._pending(merged)

    def _pending(self, status: dict) -> None:
        # Which AGVs have an order and are not dwelling, for the liveness checks (a started fleet only).
        t = self._liveness_time()
        if t is None or not status.get(_F_STARTED):
            return
        agvs = status.get(_F_AGVS) or {}
        self.liveness.on_agvs({a: d.get(_A_ORDER) is not None and not d.get(_A_DWELLING)
                               for a, d in agvs.items()}, t)

    def _liveness_time(self) -> float | None:
        # The liveness clock: None without a watch, or on simulated time before the first /clock
        # (its 0, then the clock's start time, would read as a standstill of that long).
        if self.liveness is None:
            return None
        t = self.seconds()
        return t if t > 0.0 else None

    def _check_ownership(self) -> None:
        """On the latest status of every region: no AGV commanded by two, every AGV owned (the
        owner: the region holding it at the highest epoch, `control.handover.owner`).

        Only when every region's status is recent (at most `STATUS_FRESH` s old, statuses come at
        2 Hz): a killed region's last status is stale, and a restarted one's may reach this
        monitor after the other region heard from it (its writer is discovered anew). The latest
        statuses were made at different times and arrive in any order (DDS orders the samples of
        one writer, not those of two): two commanders, or no owner, are counted only for intervals
        that truly overlap (`control.region_control.ownership_findings`, within `clock_bound`).
        """
        o = self.ownership
        t = self.seconds()
        if any(t - seen > STATUS_FRESH for seen in self._region_seen.values()):
            return
        o["checks"] += 1
        now = round(t, 3)
        found = ownership_findings(self.regions, self.agv_ids, self.clock_bound)
        best = found["owners"]
        for a, rs, intervals in found["two_commanders"]:
            o["two_commanders"].append((now, a, rs, intervals))
        o["apparent"] += len(found["apparent"])
        room = APPARENT_KEPT - len(o["apparent_examples"])
        o["apparent_examples"] += [(now, *x) for x in found["apparent"][:max(room, 0)]]
        o["apparent_no_owner"] += len(found["apparent_no_owner"])
        for a, intervals in found["no_owner"]:
            o["no_owner"].append((now, a, {r: (d.get(_F_OWNED), d.get(_F_STARTED), d.get(_F_RESUMED),
                                               intervals.get(r)) for r, d in self.regions.items()}))
        for a in self.agv_ids:
            if a in best:
                o["owners"].setdefault(a, [])
                if not o["owners"][a] or o["owners"][a][-1] != best[a][1]:
                    o["owners"][a].append(best[a][1])

    def _on_orders(self, msg: String) -> None:
        # The dispatcher's status as its schema has it (control.payloads.ORDER_STATUS), with a
        # whole number per order state: the view and the run's summary add them up.
        d, _why = ORDER_STATUS.parse(msg.data)
        if d is None:
            return
        counts = d.get(_O_COUNTS) or {}
        if not all(type(n) is int and n >= 0 for n in counts.values()) or \
                not all(isinstance(o, dict) for o in d.get(_O_ORDERS) or []):
            return
        with self._lock:
            self.orders = d

    def _on_reply(self, msg: String) -> None:
        try:
            d = json.loads(msg.data)
        except (ValueError, RecursionError):
            return
        with self._lock:
            self.replies.append(d)

    def _on_progress(self, msg: String) -> None:
        try:
            d = json.loads(msg.data)
        except (ValueError, RecursionError):
            return
        with self._lock:
            self.progress.append(d)
            t = self._liveness_time()
            if t is not None and isinstance(d, dict) and isinstance(d.get("agv"), str):
                self.liveness.on_progress(d["agv"], t)
            if self.recorder is not None and isinstance(d, dict):
                self.recorder.write("order_event", self.now(),
                                    {k: d.get(k) for k in _PROGRESS_RECORDED})

    # ------------------------------------------------------------------ reading
    def submit(self, orders) -> None:
        """Publish orders (a dict or a list of dicts) on /fleet/orders."""
        self.order_pub.publish(String(data=json.dumps(orders)))

    def snapshot(self) -> dict:
        with self._lock:
            least = self.watch.least
            orders = self.orders or {}
            counts = orders.get(_O_COUNTS, {})
            return {"min_separation": None if math.isinf(least) else float(least),
                    "protective_stops": int(sum(self.stops.values())),
                    "protective_stops_per_agv": dict(self.stops),
                    "orders_heard": self.orders is not None,   # the dispatcher's order status
                    "orders": counts, "orders_completed": int(counts.get("done", 0)),
                    "orders_failed": int(counts.get("failed", 0)),
                    "orders_refused": int(orders.get(_O_REFUSED, 0) or 0),
                    "traffic": self.traffic, "states": self.state_count,
                    "ownership": {k: (list(v) if isinstance(v, list) else dict(v) if isinstance(v, dict) else v)
                                  for k, v in self.ownership.items()},
                    "agvs_seen": sorted(self.states), "liveness": self._liveness(),
                    "traffic_status_age": self._status_age()}

    def _status_age(self) -> float | None:
        """Seconds since the traffic supervisor's last status (with regions: the stalest region's),
        None before one; statuses come every 0.5 s, so an age above `STATUS_FRESH` is a supervisor
        that stalls, or has died (its last status would otherwise read as running)."""
        now = self.seconds()
        seen = list(self._region_seen.values()) or ([self._traffic_seen] if self._traffic_seen is not None else [])
        return round(now - min(seen), 3) if seen else None

    def _liveness(self) -> dict | None:
        # Called with the lock held (snapshot).
        w = self.liveness
        if w is None:
            return None
        t = self._liveness_time()
        if t is None:   # no clock yet: nothing judged
            return {"window": w.window, "judged": False, "deadlock": False, "livelock": False, "stalled": [],
                    "longest_standstill": (None, 0.0)}
        stalls = w.check(t)
        return {"window": w.window, "judged": w.judged(t), "deadlock": w.deadlock, "livelock": w.livelock,
                "stalled": [(s.agv, s.kind, round(s.seconds, 1)) for s in stalls],
                "longest_standstill": (w.longest.agv or None, round(w.longest.seconds, 1))}

    def order_list(self) -> list:
        with self._lock:
            return list((self.orders or {}).get(_O_ORDERS, []))

    def visits_of(self, a: str) -> list:
        with self._lock:
            return list(self.visits[a])

    def close(self) -> None:
        self._closing.set()
        self._thread.join(timeout=5.0)
        if self.recorder is not None:
            self.recorder.close()
        self._executor.shutdown()
        self.destroy_node()
        rclpy.try_shutdown(context=self.context)
