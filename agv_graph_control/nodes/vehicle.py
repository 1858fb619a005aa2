"""The ``vehicle`` node: one AGV moving along the edges of a guide-path graph."""

from __future__ import annotations

import collections
import json
import sys
import time

import numpy as np

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from agv_graph_control.nodes import topics
from agv_graph_control.nodes.common import QOS, declare, main_for, refuse_changes
from agv_graph_control.control.kinematics import (CommandError, VehicleKinematics, check_state_file,
                                                   load_state, motion_from_lists, save_state)

#: Shortest time between two writes of the state file while the vehicle moves (s).
SAVE_PERIOD = 0.05

DESCRIPTION = """vehicle: one AGV on a guide-path graph (agv_graph_control).

Integrates the commanded velocity along its edge (saturated at max_speed), takes
the commanded next edge at a vertex, publishes its state at rate_hz, refuses
malformed commands (counted), stops after command_timeout without a valid
command, and saves its position to state_file when it changes (at most every
0.05 s, and at shutdown; a failed write is warned about, the vehicle keeps running).

usage: vehicle [--help] --ros-args [-r __node:=NAME] [-p NAME:=VALUE ...] [--params-file FILE]

parameters (read at start-up):
  agv_id            string  AGV id, topic token (default x)
  graph             string  'Y' or a graph YAML path (default Y)
  initial_edge      string  start edge (default e1); ignored when state_file exists
  initial_position  double  start distance from the edge's tail (default 0.5)
  max_speed         double  speed limit, edge lengths per second, (0, 100] (default 1.0)
  rate_hz           double  integration and state rate, [1, 2000] (default 50)
  command_timeout   double  seconds without a valid command before a protective stop,
                            (0, 3600] (default 0.5)
  state_file        string  JSON file holding the position ('' = none); its folder must
                            exist and be writable

topics: publishes /agv/<id>/state (JointState), /agv/<id>/status (String JSON),
/diagnostics; subscribes /agv/<id>/cmd (JointState) and /agv/<id>/displace (JointState:
a perturbation, the vehicle jumps to name=[edge], position=[distance]). See docs/ros.md.
"""


class VehicleNode(Node):
    """Thin ROS adapter over `agv_graph_control.control.kinematics.VehicleKinematics`."""

    def __init__(self, **kwargs):
        super().__init__("vehicle", **kwargs)
        from agv_graph_control.graph import load_graph

        self.agv_id = topics.check_agv_id(declare(self, "agv_id", "x", "AGV id (topic token)"))
        spec = declare(self, "graph", "Y", "'Y' or the path of a graph YAML file")
        edge = declare(self, "initial_edge", "e1", "start edge (unless state_file exists)")
        position = declare(self, "initial_position", 0.5, "start distance from the edge's tail",
                           lo=0.0, hi=1e9)
        self.max_speed = declare(self, "max_speed", 1.0, "speed limit (edge lengths per second)",
                                 lo=1e-6, hi=100.0)
        self.rate_hz = declare(self, "rate_hz", 50.0, "integration and state rate (Hz)",
                               lo=1.0, hi=2000.0)
        self.command_timeout = declare(self, "command_timeout", 0.5,
                                       "seconds without a valid command before a protective stop",
                                       lo=1e-3, hi=3600.0)
        self.state_file = declare(self, "state_file", "", "JSON file persisting the position")
        refuse_changes(self)
        self.graph = load_graph(spec)
        check_state_file(self.state_file)
        self.resumed = False
        saved = load_state(self.state_file, self.graph)
        if saved is not None:
            edge, position = saved
            self.resumed = True
            self.get_logger().info(f"resuming from {self.state_file}: {edge}:{position:.6g}")
        else:
            try:
                edge, position = self.graph.check_position(edge, position)
            except ValueError as exc:
                raise ValueError(f"initial_edge/initial_position: {exc}") from None
        self.kin = VehicleKinematics(self.graph, edge, position, self.max_speed)

        self.refused = 0
        self.accepted = 0
        self.last_refusal = None
        self.mode = "waiting"
        self.reason = "no command received yet"
        self._last_cmd = None
        self._last_tick = time.monotonic()
        self._status_text = None
        # (receipt time, state-to-command latency) of the last accepted commands.
        self._latency = collections.deque(maxlen=2000)

        self.state_pub = self.create_publisher(JointState, topics.state_topic(self.agv_id), QOS["sensor"])
        self.status_pub = self.create_publisher(String, topics.status_topic(self.agv_id), QOS["latched"])
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, QOS["diagnostics"])
        self.create_subscription(JointState, topics.command_topic(self.agv_id), self.on_command,
                                 QOS["command"])
        self.create_subscription(JointState, topics.displace_topic(self.agv_id), self.on_displace,
                                 QOS["command"])
        self.displacements = 0
        self._saved = None          # (edge, position) last written to state_file
        self._next_save = 0.0
        self.save_errors = 0
        self.last_save_error = None
        self.create_timer(1.0 / self.rate_hz, self.tick)
        self.create_timer(1.0, self.publish_diagnostics)
        self._save(force=True)
        self.publish_status(force=True)
        self.get_logger().info(f"AGV {self.agv_id} at {self.kin.edge}:{self.kin.position:.6g} on graph "
                               f"{self.graph.name or spec}, max_speed {self.max_speed:g}, "
                               f"{self.rate_hz:g} Hz")

    # ------------------------------------------------------------------ commands
    def on_command(self, msg: JointState) -> None:
        try:
            self.kin.command(motion_from_lists(msg.name, msg.velocity))
        except CommandError as exc:
            self.refused += 1
            self.last_refusal = str(exc)
            self.get_logger().warning(f"refused command #{self.refused}: {exc}; keeping the last "
                                      "valid motion", throttle_duration_sec=1.0)
            self.publish_status()
            return
        self.accepted += 1
        self._last_cmd = time.monotonic()
        sent = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if sent:
            self._latency.append((self._last_cmd, (self.get_clock().now().nanoseconds - sent) * 1e-9))
        if self.mode != "moving":
            if self.mode == "protective_stop":
                self.get_logger().info("valid command received: resuming")
            self.mode, self.reason = "moving", None
            self.publish_status()

    def on_displace(self, msg: JointState) -> None:
        try:
            if len(msg.name) != 1 or len(msg.position) != 1:
                raise ValueError(f"a displacement names one edge and one position, got names {list(msg.name)} "
                                 f"and positions {list(msg.position)}")
            self.kin.displace(msg.name[0], msg.position[0])
        except ValueError as exc:
            self.get_logger().warning(f"refused displacement: {exc}")
            return
        self.displacements += 1
        self._save(force=True)
        self.get_logger().warning(f"displaced to {self.kin.edge}:{self.kin.position:.6g} "
                                  f"(perturbation #{self.displacements})")

    # ------------------------------------------------------------------ integration
    def tick(self) -> None:
        now = time.monotonic()
        dt = min(now - self._last_tick, 5.0 / self.rate_hz)
        self._last_tick = now
        if self.mode == "moving" and now - self._last_cmd > self.command_timeout:
            self.kin.stop()
            self.mode = "protective_stop"
            self.reason = f"no valid command for {self.command_timeout:g} s"
            self.get_logger().warning(f"protective stop: {self.reason}")
            self.publish_status()
        self.kin.step(dt)
        self._save()
        msg = JointState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = self.agv_id
        msg.name = [self.kin.edge]
        msg.position = [self.kin.position]
        msg.velocity = [self.kin.velocity]
        self.state_pub.publish(msg)

    def _save(self, force: bool = False) -> None:
        """Write the position to state_file if it changed, at most every SAVE_PERIOD (unless ``force``).

        A failed write (disk full, folder removed) is counted and warned about (throttled);
        the vehicle keeps running and the next change tries again.
        """
        if not self.state_file:
            return
        here = (self.kin.edge, self.kin.position)
        now = time.monotonic()
        if here == self._saved or (not force and now < self._next_save):
            return
        self._next_save = now + SAVE_PERIOD
        try:
            save_state(self.state_file, self.agv_id, *here)
        except OSError as exc:
            self.save_errors += 1
            self.last_save_error = str(exc)
            self.get_logger().warning(f"cannot save the position to {self.state_file} ({exc}); "
                                      f"{self.save_errors} failed write(s), still running",
                                      throttle_duration_sec=5.0)
            return
        self._saved = here

    # ------------------------------------------------------------------ reporting
    def status(self) -> dict:
        return {"agv_id": self.agv_id, "state": self.mode, "reason": self.reason,
                "edge": self.kin.edge, "position": self.kin.position,
                "commands": self.accepted, "refused": self.refused,
                "last_refusal": self.last_refusal, "resumed": self.resumed,
                "state_file_errors": self.save_errors,
                **self.command_stats()}

    def command_stats(self, window: float = 5.0) -> dict:
        """Rate of accepted commands and their state-to-command latency over the last ``window`` s.

        The latency is measured from the stamp of the state a command answers
        (the supervisor copies it into the command's header) to its receipt here.
        """
        now = time.monotonic()
        recent = [(t, lat) for t, lat in self._latency if now - t <= window]
        if len(recent) < 2:
            return {"cmd_rate_hz": 0.0, "cmd_latency_ms_p50": None, "cmd_latency_ms_p99": None}
        lat = np.array([v for _, v in recent]) * 1e3
        span = recent[-1][0] - recent[0][0]
        return {"cmd_rate_hz": round((len(recent) - 1) / span, 3) if span > 0 else 0.0,
                "cmd_latency_ms_p50": round(float(np.percentile(lat, 50)), 4),
                "cmd_latency_ms_p99": round(float(np.percentile(lat, 99)), 4)}

    def publish_status(self, force: bool = False) -> None:
        d = self.status()
        key = json.dumps({k: d[k] for k in ("state", "reason", "refused", "last_refusal")})
        if force or key != self._status_text:
            self._status_text = key
            self.status_pub.publish(String(data=json.dumps(d)))

    def publish_diagnostics(self) -> None:
        st = DiagnosticStatus()
        st.name = f"agv_graph_control/vehicle/{self.agv_id}"
        st.hardware_id = self.agv_id
        if self.mode == "protective_stop":
            st.level, st.message = DiagnosticStatus.WARN, f"protective stop: {self.reason}"
        elif self.refused:
            st.level, st.message = DiagnosticStatus.WARN, f"{self.refused} command(s) refused"
        else:
            st.level, st.message = DiagnosticStatus.OK, self.mode
        st.values = [KeyValue(key=k, value=str(v)) for k, v in self.status().items()]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self.diag_pub.publish(arr)
        self.publish_status(force=True)

    def close(self) -> None:
        """Save the final position (called on shutdown)."""
        self._save(force=True)


def main(args=None) -> int:
    """Entry point of the ``vehicle`` executable."""
    return main_for(VehicleNode, DESCRIPTION, args)


if __name__ == "__main__":
    sys.exit(main())
