"""The ``dispatcher`` node: transport orders of the fleet, their assignment and states."""

from __future__ import annotations

import json
import math
import sys

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from std_msgs.msg import String
from std_srvs.srv import Trigger

from agv_graph_control.control.dispatch import (check_service, MAX_ID_CHARS, MAX_MESSAGE_CHARS, MAX_ORDERS_PER_MESSAGE, OrderQueue,
                                                OrderRefused)
from agv_graph_control.control.payloads import FLEET_STATUS
from agv_graph_control.control.settings import DispatcherSettings, help_text
from agv_graph_control.fleet.layout import FleetLayout
from agv_graph_control.nodes import topics
from agv_graph_control.nodes.common import QOS, LogThrottle, main_for
from agv_graph_control.nodes.managed import ManagedNode

#: The /fleet/status keys the dispatcher reads (control.payloads.FLEET_STATUS).
_STATUS_AGVS, _STATUS_STARTED = FLEET_STATUS.key("agvs"), FLEET_STATUS.key("started")
_STATUS_REGION = FLEET_STATUS.key("region")

DESCRIPTION = """dispatcher: transport orders of the fleet (agv_graph_control).

Takes orders {"pick": STATION, "drop": STATION, "id": optional} on /fleet/orders (a
JSON String, volatile: `ros2 topic pub` works) and on the request/reply pair
/fleet/order_request -> /fleet/order_reply (the same JSON with a "request_id"; the
reply says accepted or the reason of the refusal). {"cancel": ID} fails an order.
An id is a non-empty string or an integer; without one the order gets the next free
o<N>. Impossible orders (unknown station, pick = drop, drop unreachable, an id taken
or not an id, an unknown key) are refused with the reason. Queued orders go to idle
AGVs by linear_sum_assignment on the along-graph distance to the pick station;
states: queued, assigned, picking, carrying, done, failed (with the reason). The
queue is persisted to queue_file on every change: a restarted dispatcher loses
nothing. The service /fleet/report (std_srvs/Trigger) returns the queue as JSON.

usage: dispatcher [--help] --ros-args [-p NAME:=VALUE ...] [--params-file FILE]

%s

topics: subscribes /fleet/orders, /fleet/order_request, /fleet/progress, /fleet/status;
publishes /fleet/assignments, /fleet/order_status, /fleet/order_reply, /diagnostics;
service /fleet/report. See docs/ros.md.
"""


def _echoed(value) -> str | int | float | None:
    """``value`` as the order reply may echo it: a string or a finite number, else None.

    A refused order's id or request id can be anything (an object, NaN); the reply stays
    within its schema (`control.payloads.ORDER_REPLY`) and strict JSON.
    """
    if isinstance(value, str):
        return value if len(value) <= MAX_ID_CHARS else None   # a refused long id is not sent back
    if isinstance(value, int) and not isinstance(value, bool):
        return value if len(str(value)) <= MAX_ID_CHARS else None
    return value if isinstance(value, float) and math.isfinite(value) else None


class DispatcherNode(ManagedNode):
    """Thin ROS adapter over `agv_graph_control.control.dispatch.OrderQueue`.

    A managed node (`agv_graph_control.nodes.managed`): its parameters (and the queue file) are
    read at configure; inactive, it takes orders and follows the orders in flight but assigns
    none (the queued ones wait for activation).
    """

    def __init__(self, **kwargs):
        # Every parameter: control.settings.DispatcherSettings (default, range, unit, meaning).
        super().__init__("dispatcher", DispatcherSettings, **kwargs)

    def configure(self) -> None:
        """Read the parameters and the queue file (lifecycle configure)."""
        from agv_graph_control.control.kinematics import check_state_file
        from agv_graph_control.graph import load_graph

        st = self.settings
        path, stream = st.queue_file, st.stream
        self.agv_ids = [topics.check_agv_id(i) for i in st.agv_ids]
        try:
            check_state_file(path)  # the same checks: the folder exists and is writable
        except ValueError as exc:
            raise ValueError(str(exc).replace("state_file", "queue_file")) from None
        self.layout = FleetLayout(load_graph(st.graph))
        self.queue = OrderQueue(self.layout, self.agv_ids, path, stream, st.in_flight, st.agv_timeout,
                                st.keep_finished)
        self._due = LogThrottle()  # refusals logged at most once a second (each one is in its reply)
        if self.queue.resumed:
            c = self.queue.counts()
            self.get_logger().info(f"resuming from {path}: " + ", ".join(f"{k} {v}" for k, v in c.items()))
        self.stations = {}
        self.last_seen = {}
        self.service = None   # what can be served while AGVs are out of service (the traffic status)
        self.seq = 0
        self.save_errors = 0
        self._assigned = None
        self.assign_pub = self.create_publisher(String, topics.FLEET_ASSIGNMENTS, QOS["latched"])
        self.status_pub = self.create_publisher(String, topics.FLEET_ORDER_STATUS, QOS["latched"])
        self.reply_pub = self.create_publisher(String, topics.FLEET_ORDER_REPLY, QOS["event"])
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, QOS["diagnostics"])
        self.create_subscription(String, topics.FLEET_ORDERS, self.on_orders, QOS["command_queue"])
        self.create_subscription(String, topics.FLEET_ORDER_REQUEST, self.on_orders, QOS["command_queue"])
        self.create_subscription(String, topics.FLEET_PROGRESS, self.on_progress, QOS["event"])
        self.region_started = {}   # regions: region -> whether its latest status says started
        self.create_subscription(String, topics.FLEET_STATUS, self.on_traffic, QOS["latched"])
        self.create_service(Trigger, topics.FLEET_REPORT_SERVICE, self.on_report)
        self.create_timer(0.5, self.tick)
        self.create_timer(1.0, self.publish_diagnostics)
        self.changed(force=True)
        self.get_logger().info(f"dispatcher for {len(self.agv_ids)} AGVs on {self.layout.name}, "
                               f"{len(self.layout.stations)} stations, queue file {path or '(none)'}, "
                               f"stream {stream or '(none)'}")

    def clock(self) -> float:
        """The ROS clock (s): simulated time with ``use_sim_time``, else the system clock. Order
        times and the traffic node's ``last_seen`` (its clock too) are compared on it."""
        return self.get_clock().now().nanoseconds * 1e-9

    # ------------------------------------------------------------------ inputs
    def on_orders(self, msg: String) -> None:
        t = self.clock()
        if len(msg.data) > MAX_MESSAGE_CHARS:   # refused unread: the work per message is bounded
            self.queue.refused += 1
            self._reply(None, False, None, f"message of {len(msg.data)} characters refused unread: at most "
                        f"{MAX_MESSAGE_CHARS}; send fewer orders per message")
            return
        try:
            data = json.loads(msg.data)
        except (ValueError, RecursionError) as exc:  # RecursionError: brackets nested too deep
            self.queue.refused += 1
            self._reply(None, False, None, f"not JSON ({exc}); send {{\"pick\": STATION, \"drop\": STATION}}")
            return
        items = data if isinstance(data, list) else [data]
        if not items:   # a request-reply client still learns that nothing was taken
            self.queue.refused += 1
            self._reply(None, False, None, "an empty list: send an order {\"pick\": STATION, \"drop\": STATION} "
                        "or a list of them")
            return
        if len(items) > MAX_ORDERS_PER_MESSAGE:
            self.queue.refused += 1
            self._reply(None, False, None, f"message of {len(items)} orders refused: at most "
                        f"{MAX_ORDERS_PER_MESSAGE} per message")
            return
        for item in items:
            rid = _echoed(item.get("request_id")) if isinstance(item, dict) else None
            try:
                o = self.queue.request(item, t)
            except OrderRefused as exc:
                if self._due("refused", 1.0):
                    # A refused cancel is no refused order (`refused` counts those).
                    what = ("cancel refused" if isinstance(item, dict) and "cancel" in item
                            else f"order refused ({self.queue.refused} so far)")
                    self.get_logger().warning(f"{what}: {exc}")
                sent = item.get("cancel", item.get("id")) if isinstance(item, dict) else None
                self._reply(rid, False, _echoed(sent), str(exc))
                continue
            self.get_logger().info(f"order {o.order_id} {o.pick} -> {o.drop}: {o.state}")
            self._reply(rid, True, o.order_id, o.reason, o.state)
        self.changed()

    def _reply(self, rid, ok: bool, order, reason, state=None) -> None:
        self.reply_pub.publish(String(data=json.dumps({"request_id": rid, "accepted": ok, "order": order,
                                                       "state": state, "reason": reason})))

    def on_progress(self, msg: String) -> None:
        try:
            ev = json.loads(msg.data)
        except (ValueError, RecursionError):
            return
        if isinstance(ev, dict) and self.queue.on_progress(ev, self.clock()):
            o = self.queue.orders[str(ev["order"])]
            self.get_logger().info(f"order {o.order_id} ({o.agv}): {o.state}")
            self.changed()

    def on_traffic(self, msg: String) -> None:
        # With regions every region publishes a status of every AGV (each runs a replica): the
        # latest of a started region is taken, and one of a region not started (one coming up
        # late) counts only when no region has started. Else a region waiting to join would
        # empty the table twice a second, in step with this node's tick, and no order be assigned.
        try:
            data = json.loads(msg.data)
            started = bool(data.get(_STATUS_STARTED))
            region = data.get(_STATUS_REGION)
            if region is not None:
                if type(region) is not int or not 0 <= region < 1000:
                    return
                self.region_started[region] = started
                if not started and any(self.region_started.values()):
                    return
            agvs = data[_STATUS_AGVS] if started else {}
            stations = {a: (d.get("station") if d.get("order") is None and not d.get("dwelling") else None)
                        for a, d in agvs.items()}
        except (ValueError, RecursionError, KeyError, TypeError, AttributeError):
            return
        self.stations = stations
        self.last_seen = {a: d.get("last_seen") for a, d in agvs.items() if d.get("last_seen")}
        self.service = check_service(data.get("service")) if started else None

    def on_report(self, request, response):
        response.success = True
        response.message = json.dumps(self.queue.snapshot(limit=100000))
        return response

    # ------------------------------------------------------------------ assignment
    def tick(self) -> None:
        t = self.clock()
        before = {k for k, o in self.queue.orders.items() if o.state == "failed"}
        changed = self.queue.check_agvs(self.last_seen, t)
        if changed:
            for k, o in self.queue.orders.items():
                if o.state == "failed" and k not in before:
                    self.get_logger().warning(f"order {o.order_id} ({o.agv}): failed: {o.reason}")
        if self.active:  # inactive (lifecycle): queued orders wait
            changed |= self.queue.assign(self.stations, t, self.service)
        if changed:
            # Taken until the traffic supervisor reports again (no AGV gets two orders).
            for a, v in self.queue.assignments().items():
                if v is not None:
                    self.stations[a] = None
            self.changed()

    def changed(self, force: bool = False) -> None:
        """Persist the queue, publish the order status and (if they changed) the assignments."""
        try:
            self.queue.save()
        except OSError as exc:
            self.save_errors += 1
            self.get_logger().warning(f"cannot save the queue to {self.queue.path} ({exc}); "
                                      f"{self.save_errors} failed write(s), still running",
                                      throttle_duration_sec=5.0)
        table = self.queue.assignments()
        if force or table != self._assigned:
            self._assigned = table
            self.seq += 1
            self.assign_pub.publish(String(data=json.dumps({"seq": self.seq, "agvs": table})))
        self.status_pub.publish(String(data=json.dumps(self.queue.snapshot())))

    def diagnostics(self) -> dict:
        """The values of the dispatcher's diagnostic status (`control.payloads.DISPATCHER_DIAGNOSTICS`)."""
        return {**self.queue.counts(), "refused": self.queue.refused, "lifecycle": self.lifecycle_state}

    def publish_diagnostics(self) -> None:
        st = DiagnosticStatus()
        st.name = "agv_graph_control/dispatcher"
        st.hardware_id = "dispatcher"
        c = self.queue.counts()
        st.level = DiagnosticStatus.WARN if self.save_errors else DiagnosticStatus.OK
        st.message = ", ".join(f"{k} {v}" for k, v in c.items()) + ("" if self.active else
                                                                     "; inactive (lifecycle): assigning none")
        st.values = [KeyValue(key=k, value=str(v)) for k, v in self.diagnostics().items()]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self.diag_pub.publish(arr)


def main(args=None) -> int:
    """Entry point of the ``dispatcher`` executable."""
    return main_for(DispatcherNode, DESCRIPTION % help_text(DispatcherSettings), args)


if __name__ == "__main__":
    sys.exit(main())
