"""`SystemProbe` as a service client when answers are lost.

Fast DDS drops a service response when the server has not matched the client's response
reader within 100 ms (ros2/rmw_fastrtps#390), which a busy machine does to a new client: the
lifecycle tests saw ``no answer from /supervisor/get_state within 30 s`` under load 10-14. An
answer that never comes within the probe's ``attempt`` is the same to the probe as a lost one,
so a server that withholds its first answer (a multi-threaded executor keeps its other
services answering) stands in for the loss here.
"""

from __future__ import annotations

import threading
import time

import pytest

rclpy = pytest.importorskip("rclpy")

from lifecycle_msgs.msg import State, Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetState  # noqa: E402
from rclpy.callback_groups import ReentrantCallbackGroup  # noqa: E402
from rclpy.executors import MultiThreadedExecutor  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from agv_graph_control.testing import SystemProbe  # noqa: E402

pytestmark = pytest.mark.timeout(120)


class LateServer:
    """A node ``late`` whose first answer of each service comes only after ``hold`` s.

    ``trigger`` counts its requests; ``change_state`` makes the transition at once (its
    answer is what is held back) and ``get_state`` always answers at once, as a lifecycle
    node does. ``refuse`` makes every transition fail (the state stays).
    """

    GOALS = {Transition.TRANSITION_CONFIGURE: ("unconfigured", "inactive"),
             Transition.TRANSITION_ACTIVATE: ("inactive", "active")}

    def __init__(self, hold: float, refuse: bool = False):
        self.hold, self.refuse = hold, refuse
        self.state = "unconfigured"
        self.requests = {"trigger": 0, "change_state": 0}
        self.closing = threading.Event()
        self.busy = 0
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("late", context=self.context)
        group = ReentrantCallbackGroup()
        self.node.create_service(Trigger, "late/trigger", self.on_trigger, callback_group=group)
        self.node.create_service(ChangeState, "late/change_state", self.on_change, callback_group=group)
        self.node.create_service(GetState, "late/get_state", self.on_get, callback_group=group)
        self.executor = MultiThreadedExecutor(num_threads=3, context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _first_is_late(self, kind: str) -> None:
        self.requests[kind] += 1
        if self.requests[kind] == 1:
            self.busy += 1
            self.closing.wait(self.hold)   # ended early by close
            self.busy -= 1

    def on_trigger(self, request, response):
        n = self.requests["trigger"] + 1
        self._first_is_late("trigger")
        response.success, response.message = True, f"request {n}"
        return response

    def on_change(self, request, response):
        start, goal = self.GOALS[request.transition.id]
        ok = self.state == start and not self.refuse
        if ok:
            self.state = goal
        self._first_is_late("change_state")
        response.success = ok
        return response

    def on_get(self, request, response):
        response.current_state = State(label=self.state)
        return response

    def close(self) -> None:
        self.closing.set()
        end = time.monotonic() + 5.0
        while self.busy and time.monotonic() < end:   # the held answers go out before the node goes
            time.sleep(0.05)
        time.sleep(0.2)
        self.executor.shutdown(timeout_sec=5.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self.thread.join(timeout=5.0)


@pytest.fixture
def late(ros_env):
    servers = []

    def make(**kw):
        servers.append(LateServer(**kw))
        return servers[-1]

    yield make
    for s in servers:
        s.close()


def test_a_query_whose_answer_is_late_is_asked_again(late, ros_probe):
    server = late(hold=60.0)
    # Within 8 s, though the first answer would take 60: one request waited for would time out.
    answer = ros_probe.call(Trigger, "/late/trigger", Trigger.Request(), timeout=8.0, attempt=1.0)
    # The second request's answer came first: the late one was not waited for.
    assert answer.message == "request 2"
    assert server.requests["trigger"] == 2
    # The probe keeps its client: a second call is answered at once by the same server.
    assert ros_probe.call(Trigger, "/late/trigger", Trigger.Request(), timeout=30.0).message == "request 3"


def test_a_transition_whose_answer_is_late_is_judged_by_the_state_and_not_sent_again(late, ros_probe):
    server = late(hold=60.0)
    assert ros_probe.change_lifecycle_state("/late", Transition.TRANSITION_CONFIGURE, timeout=8.0, attempt=1.0)
    assert server.requests["change_state"] == 1 and server.state == "inactive"
    assert ros_probe.lifecycle_state("/late") == "inactive"
    # The next transition's answer is on time.
    assert ros_probe.change_lifecycle_state("/late", Transition.TRANSITION_ACTIVATE, timeout=30.0, attempt=1.0)
    assert server.requests["change_state"] == 2 and server.state == "active"


def test_a_refused_transition_whose_answer_is_late_is_false(late, ros_probe):
    server = late(hold=60.0, refuse=True)
    assert not ros_probe.change_lifecycle_state("/late", Transition.TRANSITION_CONFIGURE, timeout=8.0,
                                                attempt=1.0)
    assert server.requests["change_state"] == 1 and server.state == "unconfigured"


def test_no_server_is_a_timeout_naming_the_service(ros_probe):
    with pytest.raises(TimeoutError, match="/nobody/trigger"):
        ros_probe.call(Trigger, "/nobody/trigger", Trigger.Request(), timeout=1.0)
