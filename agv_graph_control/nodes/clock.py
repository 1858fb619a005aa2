"""The ``clock`` node: the simulated time of a ``use_sim_time`` run, on ``/clock``."""

from __future__ import annotations

import sys

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg

from agv_graph_control.control.settings import ClockSettings, help_text
from agv_graph_control.nodes.common import QOS, declare_settings, main_for, refuse_changes

#: The ROS time topic (absolute: every node's time source listens to /clock, in any namespace).
CLOCK_TOPIC = "/clock"

DESCRIPTION = """clock: the simulated time of a use_sim_time run (agv_graph_control).

Publishes rosgraph_msgs/Clock on /clock, rate_hz messages per wall-clock second, each
advancing the time by real_time_factor / rate_hz from start_time. Nodes started with
use_sim_time:=true take their time from it: their timers, stamps, watchdogs and the
vehicles' integration all run on it, real_time_factor times as fast as the wall clock.
The steps are fixed: on a machine too busy for rate_hz the simulated time slows down
rather than jumps. Its own timer runs on the steady wall clock, whatever use_sim_time.

usage: clock [--help] --ros-args [-p NAME:=VALUE ...] [--params-file FILE]

%s

topics: publishes /clock (rosgraph_msgs/Clock). See docs/ros.md, "Simulated time".
"""


class ClockNode(Node):
    """Fixed steps of simulated time on /clock, timed by the steady clock."""

    def __init__(self, **kwargs):
        super().__init__("clock", **kwargs)
        # Every parameter: control.settings.ClockSettings (default, range, unit, meaning).
        st = self.settings = declare_settings(self, ClockSettings)
        refuse_changes(self)
        self.step_ns = int(round(st.real_time_factor / st.rate_hz * 1e9))
        self.time_ns = int(round(st.start_time * 1e9))
        self.published = 0
        self.pub = self.create_publisher(ClockMsg, CLOCK_TOPIC, QOS["clock"])
        self.create_timer(1.0 / st.rate_hz, self.tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.tick()
        self.get_logger().info(f"simulated time from {st.start_time:g} s, {st.real_time_factor:g} x real "
                               f"time, steps of {self.step_ns * 1e-6:g} ms at {st.rate_hz:g} Hz")

    def now_seconds(self) -> float:
        """The simulated time published last (s)."""
        return self.time_ns * 1e-9

    def tick(self) -> None:
        msg = ClockMsg()
        msg.clock.sec, msg.clock.nanosec = divmod(self.time_ns, 1_000_000_000)
        self.pub.publish(msg)
        self.published += 1
        self.time_ns += self.step_ns


def main(args=None) -> int:
    """Entry point of the ``clock`` executable."""
    return main_for(ClockNode, DESCRIPTION % help_text(ClockSettings), args)


if __name__ == "__main__":
    sys.exit(main())
