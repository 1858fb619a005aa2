"""The ``traffic`` node: the fleet traffic supervisor (one region: the whole layout)."""

from __future__ import annotations

import collections
import json
import sys
import time

import numpy as np

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, String
from visualization_msgs.msg import Marker, MarkerArray

from agv_graph_control.control.fleet_live import FleetStartError, LiveFleet, live_settings
from agv_graph_control.control.settings import TrafficSettings, help_text
from agv_graph_control.control.stamped_state import StateError
from agv_graph_control.fleet.layout import LayoutError
from agv_graph_control.nodes import topics
from agv_graph_control.nodes.common import (LogThrottle, QOS, declare_settings, held_authority, main_for,
                                            refuse_changes, state_from_message)

DESCRIPTION = """traffic: the fleet traffic supervisor (agv_graph_control).

Runs the fleet controller of `agv simulate fleet` (the same method object, default
'field': lanes, junction regions with the Y-graph navigation function, route
reservations) on the AGVs' stamped states, every 1/control_rate s, and sends each AGV
a movement authority granted against the other AGVs' claims, so that any two stay
min_separation apart whatever the delays. Takes orders from the dispatcher
(/fleet/assignments), runs the dwell at the pick and drop stations, reports progress
(/fleet/progress). Starts when every AGV is docked at its own station.

usage: traffic [--help] --ros-args [-p NAME:=VALUE ...] [--params-file FILE]

%s

topics: subscribes /agv/<id>/state, /fleet/assignments; publishes /agv/<id>/cmd,
/fleet/progress, /fleet/status, /diagnostics. See docs/ros.md.
"""


#: AGV colours in the fleet markers, by the stage of its order (None: no order).
STAGE_COLORS = {None: (0.55, 0.55, 0.55), "to_pick": (0.15, 0.35, 0.85), "picking": (0.1, 0.7, 0.8),
                "to_drop": (0.9, 0.5, 0.1), "dropping": (0.85, 0.75, 0.1)}
#: Points per route segment in the authority markers.
SEGMENT_POINTS = 6


class TrafficNode(Node):
    """Thin ROS adapter over `agv_graph_control.control.fleet_live.LiveFleet`."""

    def __init__(self, **kwargs):
        super().__init__("traffic", **kwargs)
        from agv_graph_control.graph import load_graph

        # Every parameter: control.settings.TrafficSettings (default, range, unit, meaning).
        st = self.settings = declare_settings(self, TrafficSettings)
        self.rate = st.control_rate
        refuse_changes(self)
        self.agv_ids = [topics.check_agv_id(i) for i in st.agv_ids]
        if len(set(self.agv_ids)) != len(self.agv_ids):
            raise ValueError(f"agv_ids {self.agv_ids}: give distinct ids")
        self.graph = load_graph(st.graph)
        try:
            settings = live_settings(separation=st.separation, max_speed=st.max_speed,
                                     max_acceleration=st.max_acceleration, dwell=st.dwell,
                                     time_step=1.0 / self.rate, min_separation=st.min_separation,
                                     validity=st.validity, deceleration=st.deceleration,
                                     state_timeout=st.state_timeout, method=st.method)
            self.fleet = LiveFleet(self.graph, self.agv_ids, settings)
        except LayoutError as exc:
            raise ValueError(f"the fleet is refused: {exc}") from None
        self.latest = {i: None for i in self.agv_ids}   # id -> (StampedState, held, header stamp, mono)
        self.last_seen = {i: None for i in self.agv_ids}
        self.refused_states = 0
        self.start_reason = "waiting for the states of every AGV"
        self._due = LogThrottle()  # per-key log throttle
        self._step_times = collections.deque(maxlen=1000)
        self._latency = collections.deque(maxlen=4000)   # state receipt -> command publication (s)
        self._periods = collections.deque(maxlen=1000)
        self._last_step = None
        self.events = 0
        self.step_errors = 0
        self.assignment_seq = None
        self.assignments = {}
        self.cmd_pubs = {i: self.create_publisher(JointState, topics.command_topic(i), QOS["command"])
                         for i in self.agv_ids}
        for i in self.agv_ids:
            self.create_subscription(JointState, topics.state_topic(i),
                                     lambda m, i=i: self.on_state(i, m), QOS["sensor"])
        self.create_subscription(String, topics.FLEET_ASSIGNMENTS, self.on_assignments, QOS["latched"])
        self.progress_pub = self.create_publisher(String, topics.FLEET_PROGRESS, QOS["event"])
        self.status_pub = self.create_publisher(String, topics.FLEET_STATUS, QOS["latched"])
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, QOS["diagnostics"])
        self.marker_pub = self.create_publisher(MarkerArray, topics.FLEET_MARKERS, QOS["latched"])
        self.last_authority = {}
        self.create_timer(1.0 / self.rate, self.step)
        self.create_timer(0.5, self.publish_markers)
        self.create_timer(0.5, self.publish_status)
        self.create_timer(1.0, self.publish_diagnostics)
        self.get_logger().info(f"traffic: {len(self.agv_ids)} AGVs on {self.graph.name or st.graph}, method "
                               f"{st.method}, separation {st.separation:g} m (authorities {st.min_separation:g} m), "
                               f"{self.rate:g} Hz")

    def clock(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # ------------------------------------------------------------------ inputs
    def on_state(self, agv_id: str, msg: JointState) -> None:
        try:
            st = state_from_message(agv_id, msg, self.graph)
        except StateError as exc:
            self.refused_states += 1
            if self._due("state", 1.0):
                self.get_logger().warning(f"refused state of {agv_id}: {exc}")
            return
        old = self.latest[agv_id]
        if old is not None and st.stamp <= old[0].stamp:
            return
        held = held_authority(msg)
        self.latest[agv_id] = (st, held, msg.header.stamp, time.perf_counter())
        self.last_seen[agv_id] = time.time()

    def on_assignments(self, msg: String) -> None:
        try:
            data = json.loads(msg.data)
            self._apply(data["agvs"])
            self.assignments = data["agvs"]
            self.assignment_seq = data.get("seq")
        except (ValueError, KeyError, TypeError, AttributeError, LayoutError) as exc:
            self.get_logger().warning(f"refused assignments: {exc}")

    def _apply(self, table) -> None:
        """Give the fleet the dispatcher's orders (idempotent: applied again every step, so
        that an order that arrived during a dwell is taken when the dwell ends)."""
        for agv, a in table.items():
                if agv not in self.fleet.slot:
                    continue
                if a is None:
                    self.fleet.assign(agv, None)
                else:
                    self.fleet.assign(agv, str(a["order"]), str(a["pick"]), str(a["drop"]),
                                      str(a.get("stage", "to_pick")))

    # ------------------------------------------------------------------ control
    def step(self) -> None:
        mono = time.perf_counter()
        if self._last_step is not None:
            self._periods.append(mono - self._last_step)
        self._last_step = mono
        states = {i: (v[0], v[1]) for i, v in self.latest.items() if v is not None}
        now = self.clock()
        if not self.fleet.started:
            why = self.fleet.start_refusal(states)
            if why is None:
                try:
                    self.fleet.start(now, states)
                except FleetStartError as exc:
                    why = str(exc)
            if why is not None:
                self.start_reason = why
                if self._due("start", 5.0):
                    self.get_logger().info(f"not started: {why}")
                return
            self.start_reason = None
            self.get_logger().info("every AGV docked at its own station: the fleet starts")
        try:
            self._apply(self.assignments)
        except (ValueError, KeyError, TypeError, AttributeError, LayoutError):
            pass  # reported when it arrived
        try:
            result = self.fleet.step(now, states)
        except Exception as exc:  # a bug of the method: no command this step, the vehicles stop on
            # their authorities; keep running and say so (a dead supervisor would say less)
            self.step_errors += 1
            if self._due("step_error", 1.0):
                self.get_logger().error(f"control step failed ({type(exc).__name__}: {exc}); no commands "
                                        f"this step ({self.step_errors} so far)")
            return
        for g in result.grants:
            msg = JointState()
            msg.header.stamp = self.latest[g.agv_id][2]
            msg.name, msg.position, msg.effort = g.authority.to_lists()
            msg.velocity = g.speeds
            self.cmd_pubs[g.agv_id].publish(msg)
            self.last_authority[g.agv_id] = g.authority
        t_pub = time.perf_counter()
        for g in result.grants:
            self._latency.append(t_pub - self.latest[g.agv_id][3])
        for ev in result.events:
            self.events += 1
            self.progress_pub.publish(String(data=json.dumps(ev)))
        self._step_times.append(time.perf_counter() - mono)

    # ------------------------------------------------------------------ reporting
    def loop_stats(self) -> dict:
        def pct(q, xs):
            return None if not xs else round(float(np.percentile(np.fromiter(xs, float), q)) * 1e3, 3)

        per = list(self._periods)
        return {"control_rate_hz": round(len(per) / sum(per), 3) if per and sum(per) > 0 else 0.0,
                "step_ms_p50": pct(50, self._step_times), "step_ms_p99": pct(99, self._step_times),
                "state_to_command_ms_p50": pct(50, self._latency),
                "state_to_command_ms_p99": pct(99, self._latency)}

    def status(self) -> dict:
        now = self.clock()
        agvs = {}
        for k, i in enumerate(self.agv_ids):
            v = self.latest[i]
            d = self.fleet.agv_status(k)
            if v is not None:
                d.update(edge=v[0].edge, position=round(v[0].position, 4),
                         velocity=round(v[0].velocity, 4), state_age=round(now - v[0].stamp, 3))
            d["last_seen"] = self.last_seen[i]
            agvs[i] = d
        return {"started": self.fleet.started, "reason": self.start_reason, "steps": self.fleet.steps,
                "step_errors": self.step_errors,
                "events": self.events, "agvs": agvs, **self.loop_stats(),
                "method": self.fleet.statistics()}

    def publish_status(self) -> None:
        self.status_pub.publish(String(data=json.dumps(self.status())))

    def publish_diagnostics(self) -> None:
        st = DiagnosticStatus()
        st.name = "agv_graph_control/traffic"
        st.hardware_id = "traffic"
        if not self.fleet.started:
            st.level, st.message = DiagnosticStatus.WARN, f"not started: {self.start_reason}"
        else:
            st.level, st.message = DiagnosticStatus.OK, f"{self.fleet.steps} steps"
        flat = {k: v for k, v in self.status().items() if k not in ("agvs", "method")}
        st.values = [KeyValue(key=k, value=str(v)) for k, v in flat.items()]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self.diag_pub.publish(arr)


    def markers(self) -> MarkerArray:
        """The fleet for RViz (frame 'map'): layout, stations, junction regions, AGVs coloured by
        their order's stage, their labels, their movement authorities and lines to their goals."""
        arr = MarkerArray()
        stamp = self.get_clock().now().to_msg()
        g, lay = self.graph, self.fleet.layout

        def marker(ns, mid, mtype, scale, rgb, alpha=1.0):
            m = Marker()
            m.header.frame_id = "map"
            m.header.stamp = stamp
            m.ns, m.id, m.type, m.action = ns, mid, mtype, Marker.ADD
            m.pose.orientation.w = 1.0
            m.scale.x = m.scale.y = m.scale.z = float(scale)
            m.color = ColorRGBA(r=rgb[0], g=rgb[1], b=rgb[2], a=alpha)
            return m

        def pt(x, y, z=0.0):
            return Point(x=float(x), y=float(y), z=float(z))

        edges = marker("layout", 0, Marker.LINE_LIST, 0.08, (0.5, 0.5, 0.5))
        for e in g.edges.values():
            pts = e.points
            for p, q in zip(pts[:-1], pts[1:]):
                edges.points += [pt(*p[:2]), pt(*q[:2])]
        stations = marker("stations", 0, Marker.CUBE_LIST, 0.5, (0.3, 0.3, 0.3))
        stations.points = [pt(*g.vertices[n][:2]) for n in lay.station_names]
        regions = marker("junction_regions", 0, Marker.SPHERE_LIST, 2 * self.fleet.settings.fleet.separation,
                         (0.6, 0.2, 0.6), 0.25)
        regions.scale.z = 0.05
        regions.points = [pt(*g.vertices[lay.vertex_names[v]][:2]) for v in lay.junctions]
        arr.markers = [edges, stations, regions]
        auth = marker("authorities", 0, Marker.LINE_LIST, 0.2, (0.1, 0.6, 0.2), 0.8)
        goals = marker("goals", 0, Marker.LINE_LIST, 0.05, (0.2, 0.2, 0.2), 0.6)
        for k, i in enumerate(self.agv_ids):
            v = self.latest[i]
            if v is None:
                continue
            st = self.fleet.agv_status(k)
            x, y = g.position_xy(v[0].edge, v[0].position)[:2]
            body = marker("agvs", k, Marker.SPHERE, 0.8, STAGE_COLORS.get(st["stage"], STAGE_COLORS[None]))
            body.pose.position = pt(x, y, 0.4)
            label = marker("agv_labels", k, Marker.TEXT_VIEW_FACING, 0.6, (0.0, 0.0, 0.0))
            label.pose.position = pt(x, y, 1.2)
            label.text = f"{i} {st['order'] or ''}".strip()
            arr.markers += [body, label]
            if st["goal"] is not None:
                goals.points += [pt(x, y), pt(*g.vertices[st["goal"]][:2])]
            a = self.last_authority.get(i)
            if a is not None:
                for seg in a.segments:
                    ps = [g.position_xy(seg.edge, seg.start + (seg.end - seg.start) * j / SEGMENT_POINTS)[:2]
                          for j in range(SEGMENT_POINTS + 1)]
                    for p, q in zip(ps[:-1], ps[1:]):
                        auth.points += [pt(*p, 0.1), pt(*q, 0.1)]
        arr.markers += [auth, goals]
        return arr

    def publish_markers(self) -> None:
        self.marker_pub.publish(self.markers())


def main(args=None) -> int:
    """Entry point of the ``traffic`` executable."""
    return main_for(TrafficNode, DESCRIPTION % help_text(TrafficSettings), args)


if __name__ == "__main__":
    sys.exit(main())
