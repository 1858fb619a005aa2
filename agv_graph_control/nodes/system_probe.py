"""``SystemProbe``: a test-side rclpy node that watches and drives a running AGV system.

Public through `agv_graph_control.testing`. The probe runs in its own rclpy Context (so
that it coexists with any other node in the process), spins itself in a background
thread, and subscribes to the documented topics (docs/ros.md): every vehicle's state and
status, ``/agv/cspace``, ``/agv/events`` and ``/agv/scheduler/status``. Every wait has a
deadline and raises `TimeoutError` naming what was seen instead.
"""

from __future__ import annotations

import dataclasses
import json
import math
import threading
import time
from typing import Callable, Sequence

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from agv_graph_control.control.stamped_state import SeparationWatch, StampedState, StateError
from agv_graph_control.control.payloads import CSPACE, EVENT, VEHICLE_STATUS
from agv_graph_control.control.stops import StopKind, VehicleState
from agv_graph_control.graph import load_graph
from agv_graph_control.nodes import topics
from agv_graph_control.nodes.common import QOS, state_from_message
from agv_graph_control.process_client import wait_until

#: The topic each mode reads its run-time goal from (``set_goal``); test_testing_api checks
#: it against the topics of the controllers' own ``goal_kind``.
GOAL_TOPICS = {"navigate": topics.NAV_GOAL, "single": topics.PATTERN,
               "pattern": topics.WORD_GOAL, "blocking_zones": topics.WORD_GOAL}
#: Seconds `publish_job`, `set_goal` and `displace` wait for a subscriber by default.
SUBSCRIBER_TIMEOUT = 10.0
#: Seconds `call` and the lifecycle methods wait in all, and for one answer before asking again.
SERVICE_TIMEOUT = 30.0
SERVICE_ATTEMPT = 5.0
#: The state each lifecycle transition (lifecycle_msgs/Transition id) ends in when it succeeds.
TRANSITION_GOALS = {1: "inactive", 2: "unconfigured", 3: "active", 4: "inactive",
                    5: "finalized", 6: "finalized", 7: "finalized"}


@dataclasses.dataclass(frozen=True)
class Stop:
    """One protective stop seen by the probe.

    Attributes
    ----------
    source : str
        ``"supervisor"`` (from ``/agv/cspace``) or the AGV id (from its status).
    reason : str
        The stop reason as published.
    t : float
        Receipt time (``time.monotonic()``).
    kind : str or None
        The ``stop_kind`` as published: a `~agv_graph_control.control.stops.StopKind` value for the
        supervisor, a `~agv_graph_control.control.stops.VehicleStop` value for a vehicle (None if
        the message had none).
    """

    source: str
    reason: str
    t: float
    kind: str | None = None


#: The field names read here, from their schemas (control.payloads).
_STATE, _REASON, _VEHICLE_KIND = (VEHICLE_STATUS.key(k) for k in ("state", "reason", "stop_kind"))
_STOP, _STOP_KIND = CSPACE.key("stop"), CSPACE.key("stop_kind")
_SYMBOL = EVENT.key("symbol")


def _json_object(text: str) -> dict | None:
    try:
        value = json.loads(text)
    except (ValueError, RecursionError):
        return None
    return value if isinstance(value, dict) else None


class SystemProbe(Node):
    """Watch and drive the AGV system on the documented topics.

    Parameters
    ----------
    agv_ids : sequence of str
        The AGVs whose state and status topics to subscribe to.
    graph : str
        ``"Y"`` or a graph YAML path (for the separations).
    mode : str, optional
        The supervisor's mode, for `set_goal` (default: read from ``/agv/cspace``).
    domain_id : int, optional
        The ROS domain of the probe's own Context (default: ``ROS_DOMAIN_ID``).
    node_name : str
        The probe's node name.
    namespace : str, optional
        The probe's node namespace: the ``/agv/...`` topics it names are taken relative to it
        (``/agv/cspace`` is ``/NS/agv/cspace`` under namespace ``NS``, as for the nodes).

    Notes
    -----
    Call `close` when done (`agv_graph_control.testing.AgvSystem` does). ``check``, if set
    to a callable, is called on every poll of every wait and may raise to end it early
    (the system uses it to report a node process that died).
    """

    def __init__(self, agv_ids: Sequence[str] = ("x", "y"), graph: str = "Y", mode: str | None = None,
                 *, domain_id: int | None = None, node_name: str = "system_probe", namespace: str = ""):
        self.agv_ids = [topics.check_agv_id(i) for i in agv_ids]
        self.graph = load_graph(graph)
        self.mode = mode
        self.check: Callable[[], None] | None = None
        context = rclpy.Context()
        rclpy.init(args=[], context=context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        try:
            super().__init__(node_name, namespace=namespace, context=context)
        except BaseException:
            rclpy.try_shutdown(context=context)
            raise
        self._lock = threading.Lock()
        self._messages: dict[str, list] = {}
        self._probe_publishers: dict[str, object] = {}
        self._service_clients: dict[str, object] = {}
        self._latest: dict[str, StampedState] = {}
        self._min_separation: float | None = None
        self._separations: list[float] = []
        self._watch = SeparationWatch(self.graph)
        self._stops: list[Stop] = []
        self._stopped: dict[str, bool] = {}
        for i in self.agv_ids:
            self.subscribe(JointState, topics.state_topic(i), "sensor_record",
                           lambda m, i=i: self._on_state(i, m))
            self.subscribe(String, topics.status_topic(i), "latched", lambda m, i=i: self._on_status(i, m))
        self.subscribe(String, topics.CSPACE, "latched", self._on_cspace)
        self.subscribe(String, topics.EVENTS, "event")
        self.subscribe(String, topics.SCHEDULER_STATUS, "latched")
        self._probe_executor = SingleThreadedExecutor(context=context)
        self._probe_executor.add_node(self)
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._spin, name=f"{node_name}-spin", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._closing.is_set() and self.context.ok():
            self._probe_executor.spin_once(timeout_sec=0.05)

    # ------------------------------------------------------------------ raw topics
    def subscribe(self, msg_type, topic: str, qos: str, callback=None) -> None:
        """Record every message of ``topic`` as ``(receipt time, message)`` (see `get`).

        ``qos`` names a profile of `agv_graph_control.nodes.common.QOS`. Subscribing twice to
        one topic is a no-op. ``callback(msg)``, optional, runs after the message is recorded.
        A ``/agv/...`` name is subscribed relative (the probe's namespace applies) and kept
        under the name given.
        """
        with self._lock:
            if topic in self._messages:
                return
            self._messages[topic] = []

        def on_message(msg, topic=topic):
            with self._lock:
                self._messages[topic].append((time.monotonic(), msg))
            if callback is not None:
                callback(msg)

        self.create_subscription(msg_type, topics.relative(topic), on_message, QOS[qos])

    def publisher(self, msg_type, topic: str, qos: str):
        """A publisher on ``topic`` (one per topic, kept)."""
        if topic not in self._probe_publishers:
            self._probe_publishers[topic] = self.create_publisher(msg_type, topics.relative(topic), QOS[qos])
        return self._probe_publishers[topic]

    def get(self, topic: str) -> list:
        """``[(receipt time, message)]`` received on ``topic`` so far."""
        with self._lock:
            return list(self._messages.get(topic, []))

    def json(self, topic: str) -> list:
        """The JSON objects received on a String ``topic`` (anything else is skipped)."""
        return [d for d in (_json_object(m.data) for _, m in self.get(topic)) if d is not None]

    # ------------------------------------------------------------------ callbacks
    def _on_state(self, agv_id: str, msg: JointState) -> None:
        try:
            state = state_from_message(agv_id, msg)  # unchecked: the probe keeps what it sees
        except StateError:
            return
        with self._lock:
            self._latest[agv_id] = state
            if state.edge not in self.graph.edges or not all(map(math.isfinite, (state.position, state.velocity))):
                return  # a state off the graph: not a separation
            d = self._watch.add(state)
            if math.isinf(d):
                return
            self._separations.append(d)
            if self._min_separation is None or d < self._min_separation:
                self._min_separation = d

    def _on_status(self, agv_id: str, msg: String) -> None:
        d = _json_object(msg.data) or {}
        self._note_stop(agv_id, d.get(_STATE) == VehicleState.PROTECTIVE_STOP.value, d.get(_REASON),
                        d.get(_VEHICLE_KIND))

    def _on_cspace(self, msg: String) -> None:
        d = _json_object(msg.data) or {}
        stop, kind = d.get(_STOP), d.get(_STOP_KIND)
        self._note_stop("supervisor", StopKind.is_protective(kind, stop), stop, kind)

    def _note_stop(self, source: str, active: bool, reason, kind=None) -> None:
        with self._lock:
            if active and not self._stopped.get(source):
                self._stops.append(Stop(source, str(reason or ""), time.monotonic(),
                                        kind if isinstance(kind, str) else None))
            self._stopped[source] = active

    # ------------------------------------------------------------------ views
    def events(self) -> list[dict]:
        """The docking events received on ``/agv/events`` (JSON objects with a ``symbol``), in order."""
        return [e for e in self.json(topics.EVENTS) if _SYMBOL in e]

    def symbols(self) -> list[str]:
        """The docking symbols received so far, in order."""
        return [str(e[_SYMBOL]) for e in self.events()]

    def cspace(self) -> dict | None:
        """The latest configuration-space state (``/agv/cspace``), or None before the first."""
        got = self.json(topics.CSPACE)
        return got[-1] if got else None

    def states(self) -> dict[str, StampedState]:
        """The latest stamped state of each AGV heard from."""
        with self._lock:
            return dict(self._latest)

    def positions(self) -> dict[str, tuple[str, float]]:
        """The latest ``(edge, distance from the edge's tail)`` of each AGV heard from."""
        return {i: (s.edge, s.position) for i, s in self.states().items()}

    def min_separation(self) -> float | None:
        """The least along-graph separation of the sampled trajectories seen so far.

        Each state received is judged at its own stamp against the other AGVs' positions
        interpolated between their states around that stamp
        (`agv_graph_control.control.stamped_state.SeparationWatch`, as the supervisor, the
        monitor and recordings judge it), so a state delivered late on a busy machine is not
        mistaken for a near miss. None until a separation could be judged.
        """
        with self._lock:
            return self._min_separation

    def separations(self) -> list[float]:
        """Every separation `min_separation` has taken the least of, in order of receipt."""
        with self._lock:
            return list(self._separations)

    def stops(self) -> list[Stop]:
        """The protective stops seen, in order: the supervisor's and each vehicle's own."""
        with self._lock:
            return list(self._stops)

    def statuses(self) -> dict[str, dict]:
        """The latest status (JSON) of each vehicle heard from."""
        out = {}
        for i in self.agv_ids:
            got = self.json(topics.status_topic(i))
            if got:
                out[i] = got[-1]
        return out

    def scheduler_status(self) -> dict | None:
        """The latest ``/agv/scheduler/status``, or None."""
        got = self.json(topics.SCHEDULER_STATUS)
        return got[-1] if got else None

    def describe(self) -> str:
        """What the probe has seen, in one line (the text of every `TimeoutError`)."""
        syms = self.symbols()
        shown = " ".join(syms[-12:]) + (f" (last 12 of {len(syms)})" if len(syms) > 12 else "")
        cs = self.cspace()
        cs_text = "none" if cs is None else (f"cell {cs.get('cell', '-')}, stop {cs.get('stop')!r}, "
                                             f"stops {cs.get('stops', 0)}")
        # Position, speed, how many states and how long ago the last came, and the vehicle's
        # status: tells a vehicle that stopped from one whose states stopped coming.
        latest, statuses, now = self.states(), self.statuses(), time.monotonic()
        parts = []
        for i in self.agv_ids:
            got = self.get(topics.state_topic(i))
            if i not in latest or not got:
                parts.append(f"{i} none")
                continue
            s, status = latest[i], statuses.get(i, {})
            parts.append(f"{i} {s.edge}:{s.position:.3f} v {s.velocity:.3f} ({len(got)} states, last "
                         f"{now - got[-1][0]:.1f} s ago, status {status.get(_STATE, '-')})")
        states = ", ".join(parts)
        sep = self.min_separation()
        return (f"{len(syms)} docking events [{shown}]; cspace {cs_text}; states {states}; "
                f"min separation {'-' if sep is None else f'{sep:.4f}'}; stops {len(self.stops())}")

    # ------------------------------------------------------------------ waits
    def wait_for(self, predicate: Callable[[], object], timeout: float, what: str):
        """Poll ``predicate()`` until truthy and return its value; TimeoutError after ``timeout`` s."""
        return wait_until(predicate, timeout, what, self.describe, check=self.check)

    def wait_for_events(self, n: int, timeout: float) -> list[str]:
        """Wait until ``n`` docking events have arrived; return every symbol so far, in order."""
        def enough():
            syms = self.symbols()
            return (syms,) if len(syms) >= n else None  # truthy also for n = 0

        return self.wait_for(enough, timeout, f"{n} docking events")[0]

    def wait_for_symbol(self, symbol: str, timeout: float, after: int = 0) -> int:
        """Wait for a docking event ``symbol`` at or after position ``after`` of the event list.

        Returns its position in `symbols` (so ``after=len(probe.symbols())`` waits for a
        new one).
        """
        def found():
            syms = self.symbols()
            for k in range(after, len(syms)):
                if syms[k] == symbol:
                    return k + 1  # truthy even for position 0
            return None

        return self.wait_for(found, timeout, f"docking symbol {symbol} (event {after} on)") - 1

    def wait_for_cspace(self, timeout: float) -> dict:
        """Wait for a configuration-space state; return it."""
        return self.wait_for(self.cspace, timeout, "a configuration-space state on /agv/cspace")

    def wait_ready(self, timeout: float) -> None:
        """Wait until every AGV's state, a configuration-space state and (with two AGVs or more)
        a judged separation have arrived: `min_separation` is a number from then on."""
        def ready():
            return (self.cspace() is not None and set(self.agv_ids) <= set(self.states())
                    and (len(self.agv_ids) < 2 or self.min_separation() is not None))

        sep = ", a judged separation" if len(self.agv_ids) >= 2 else ""
        self.wait_for(ready, timeout, f"the states of {', '.join(self.agv_ids)}{sep} and /agv/cspace")

    def wait_for_separation(self, timeout: float) -> float:
        """Wait until every state stamped before this call has been judged; return `min_separation`.

        The states come on their own topics, in any order with the docking events, statuses and
        everything else: right after a wait for something else, states stamped before it may
        still be on their way, and the least separation of that time not judged yet. This waits
        until every AGV has a state stamped at or after the call (each AGV's states arrive in
        order, so every earlier one has come and been judged against the others), then returns
        the least separation of the whole run so far. Every AGV must be publishing its state
        (a stopped vehicle does; a killed or frozen one makes this time out).

        Raises
        ------
        ValueError
            With fewer than two AGVs (there is no separation).
        TimeoutError
            If some AGV's states stamped after the call do not come within ``timeout`` s.
        """
        if len(self.agv_ids) < 2:
            raise ValueError(f"a separation needs two AGVs; this probe watches {', '.join(self.agv_ids)}")
        since = self.get_clock().now().nanoseconds * 1e-9

        def judged():
            sep, states = self.min_separation(), self.states()
            if sep is None or not all(i in states and states[i].stamp >= since for i in self.agv_ids):
                return None
            return (sep,)  # truthy even for a separation of 0

        return self.wait_for(judged, timeout, f"the states of {', '.join(self.agv_ids)} stamped from "
                                              f"now on (a separation judged up to now)")[0]

    # ------------------------------------------------------------------ sending
    def _send(self, msg_type, topic: str, qos: str, msg, timeout: float) -> None:
        pub = self.publisher(msg_type, topic, qos)
        self.wait_for(lambda: pub.get_subscription_count() > 0, timeout, f"a subscriber on {topic}")
        pub.publish(msg)

    def publish_job(self, text: str, timeout: float = SUBSCRIBER_TIMEOUT) -> None:
        """Queue a job on ``/agv/scheduler/jobs`` (``WORD``, ``WORD*N``, or JSON); needs a scheduler."""
        self._send(String, topics.SCHEDULER_JOBS, "event", String(data=str(text)), timeout)

    def set_goal(self, text: str, timeout: float = SUBSCRIBER_TIMEOUT, wait: bool = True) -> None:
        """Send the supervisor's mode a goal: ``navigate`` ``x=e1:0.6,y=e3:0.3``, ``single``
        a block ``a,b,c``, ``pattern``/``blocking_zones`` a word.

        With ``wait`` (the default) it returns once the supervisor's goal echo
        (``/agv/supervisor/goal``) says the goal was taken, and raises ValueError with the
        supervisor's reason if it was refused (a refusal used to show only in its log). A word
        whose field then fails to build in the background is reported there later.
        """
        mode = self.mode or self.wait_for_cspace(timeout).get("mode")
        if mode not in GOAL_TOPICS:
            raise ValueError(f"mode {mode!r} takes no goal; modes with a goal: {', '.join(sorted(GOAL_TOPICS))}")
        text = str(text)
        if not wait:
            self._send(String, GOAL_TOPICS[mode], "latched", String(data=text), timeout)
            return
        echo = topics.SUPERVISOR_GOAL
        self.subscribe(String, echo, "latched")
        before = self.wait_for(lambda: (self.json(echo) or [None])[-1], timeout, f"the supervisor's goal echo on {echo}")
        seen = len(self.get(echo))
        self._send(String, GOAL_TOPICS[mode], "latched", String(data=text), timeout)

        def answer():
            for d in self.json(echo)[seen:] if len(self.get(echo)) > seen else []:
                refused = d.get("refusals", 0) > before.get("refusals", 0)
                last = d.get("last_refusal") or {}
                if refused and last.get("goal") in (text, text[:1097] + "..."):
                    return ("refused", last.get("reason"))
                if d.get("goals_accepted", 0) > before.get("goals_accepted", 0) or d.get("goal") == text:
                    return ("accepted", None)
            return None

        verdict, reason = self.wait_for(answer, timeout, f"the supervisor's answer to goal {text!r}")
        if verdict == "refused":
            raise ValueError(f"goal {text!r} refused by the supervisor (mode {mode}): {reason}")

    def displace(self, agv_id: str, position: str, timeout: float = SUBSCRIBER_TIMEOUT) -> None:
        """Move AGV ``agv_id`` to ``"EDGE:DIST"`` at once (a perturbation, ``/agv/<id>/displace``)."""
        if agv_id not in self.agv_ids:
            raise ValueError(f"AGV {agv_id!r} is not one of this system's: {', '.join(self.agv_ids)}")
        edge, dist = self.graph.parse_position(position)
        self._send(JointState, topics.displace_topic(topics.check_agv_id(agv_id)), "command",
                   JointState(name=[edge], position=[float(dist)]), timeout)

    # ------------------------------------------------------------------ services
    def _client(self, srv_type, name: str, timeout: float):
        """The probe's one client of service ``name``, once the service is there."""
        with self._lock:
            client = self._service_clients.get(name)
            if client is None:
                client = self._service_clients[name] = self.create_client(srv_type, name)
        if not client.wait_for_service(timeout_sec=max(timeout, 0.0)):
            raise TimeoutError(f"service {name} not available within {timeout:g} s")
        return client

    def _answer(self, client, request, timeout: float):
        future = client.call_async(request)
        end = time.monotonic() + timeout
        while not future.done() and time.monotonic() < end:
            time.sleep(0.01)
        if future.done():
            return future.result()
        client.remove_pending_request(future)
        return None

    def call(self, srv_type, name: str, request, timeout: float = SERVICE_TIMEOUT,
             attempt: float = SERVICE_ATTEMPT):
        """The response of service ``name`` (relative to the probe's namespace) to ``request``.

        A request that may be sent twice (a query, setting a parameter): Fast DDS drops a
        response when the server has not yet matched the client's response reader (it waits
        100 ms; ros2/rmw_fastrtps#390), which a busy machine does to a new client. So the probe
        keeps one client per service, and asks again when ``attempt`` s pass without an answer,
        until ``timeout``. Lifecycle transitions are not to be repeated: use
        `change_lifecycle_state`.
        """
        end = time.monotonic() + timeout
        client = self._client(srv_type, name, timeout)
        while True:
            left = end - time.monotonic()
            answer = self._answer(client, request, min(attempt, max(left, 0.0)))
            if answer is not None:
                return answer
            if time.monotonic() >= end:
                raise TimeoutError(f"no answer from {name} within {timeout:g} s")

    def lifecycle_state(self, node: str, timeout: float = SERVICE_TIMEOUT) -> str:
        """The label of managed node ``node``'s lifecycle state (``unconfigured``, ``active``, ...)."""
        from lifecycle_msgs.srv import GetState

        return self.call(GetState, f"{node}/get_state", GetState.Request(), timeout).current_state.label

    def change_lifecycle_state(self, node: str, transition: int, timeout: float = SERVICE_TIMEOUT,
                               attempt: float = SERVICE_ATTEMPT) -> bool:
        """Ask managed node ``node`` for a transition (a lifecycle_msgs/Transition id); True if made.

        Sent once (a transition repeated would be refused, or made twice). If its answer is
        lost (see `call`), the node's state decides: made once it is the transition's goal
        state; not made if it is still where it started ``attempt`` s later (a refused or failed
        transition). After a shutdown, a node whose lifecycle services are gone has shut down.
        """
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        end = time.monotonic() + timeout
        name = f"{node}/change_state"
        client = self._client(ChangeState, name, timeout)
        start = self.lifecycle_state(node, timeout)
        answer = self._answer(client, ChangeState.Request(transition=Transition(id=transition)),
                              min(attempt, max(end - time.monotonic(), 0.0)))
        if answer is not None:
            return bool(answer.success)
        goal = TRANSITION_GOALS.get(transition)
        unchanged_since = time.monotonic()
        while time.monotonic() < end:
            try:
                now = self.lifecycle_state(node, min(attempt, max(end - time.monotonic(), 0.0)))
            except TimeoutError:
                if goal == "finalized" and not self.service_is_ready_for(f"{node}/get_state"):
                    return True
                continue
            if now == goal:
                return True
            if now != start:
                unchanged_since = time.monotonic()   # transitional: still going
            elif time.monotonic() - unchanged_since >= attempt:
                return False
            time.sleep(0.05)
        raise TimeoutError(f"no answer from {name} within {timeout:g} s, and {node} is still {start!r}")

    def service_is_ready_for(self, name: str) -> bool:
        """Whether some node serves ``name`` now (by the probe's view of the graph)."""
        with self._lock:
            client = self._service_clients.get(name)
        return client is not None and client.service_is_ready()

    # ------------------------------------------------------------------ end
    def close(self) -> None:
        """Stop spinning, destroy the node and shut its Context down (idempotent)."""
        if self._closing.is_set():
            return
        self._closing.set()
        self._thread.join(timeout=5.0)
        if self._thread.is_alive():
            # A busy machine can keep spin_once in a callback for long: shutting the Context down
            # wakes its wait; destroying the node under a thread still waiting on it can hang.
            rclpy.try_shutdown(context=self.context)
            self._thread.join(timeout=10.0)
            if self._thread.is_alive():
                return  # a daemon thread: it ends with the process
        self._probe_executor.shutdown(timeout_sec=5.0)
        for client in self._service_clients.values():
            self.destroy_client(client)
        self.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> "SystemProbe":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
