"""The JSON payloads are defined once (control/payloads.py): docs tables, and real payloads checked.

The payloads are built by the nodes' own code (`SupervisorNode.cspace`, `publish_event`,
`goal_status`, `diagnostics`, `VehicleNode.status`, `SchedulerNode.publish_status`) run on a stand-in for the
node, or by the pure code the fleet's nodes publish (`OrderQueue.snapshot`,
`RegionControl.status`, `region_control.encode`, the traffic node's replica exchange on a
stand-in): no ROS graph, no process. The dispatcher's
and the traffic node's own payloads are checked in test_fleet_traffic_node, the progress
events in test_fleet_live.
"""

from __future__ import annotations

import collections
import json
import re
import time
import types
from pathlib import Path

import pytest

from agv_graph_control.control.docking import DockingEvent
from agv_graph_control.control.kinematics import VehicleKinematics
from agv_graph_control.control.modes import make_controller
from agv_graph_control.control.payloads import (CSPACE, EVENT, FLEET_STATUS, GOAL_ECHO, HANDOVER, ORDER_STATUS,
                                                PAYLOADS, SCHEDULER_STATUS, SUPERVISOR_DIAGNOSTICS, VEHICLE_STATUS, Field,
                                                Payload, markdown_table)
from agv_graph_control.control.stamped_state import StampedState
from agv_graph_control.control.stops import StopKind, VehicleStop
from agv_graph_control.grammar.jobs import JobQueue
from agv_graph_control.graph import load_graph, ygraph

ROS_MD = Path(__file__).resolve().parents[1] / "docs" / "ros.md"


def _nodes(name):
    return pytest.importorskip(f"agv_graph_control.nodes.{name}")


class _Pub:
    def __init__(self):
        self.sent = []

    def publish(self, msg):
        self.sent.append(json.loads(msg.data))


_LOG = types.SimpleNamespace(info=lambda *a, **k: None, warning=lambda *a, **k: None, error=lambda *a, **k: None)


@pytest.mark.parametrize("name", sorted(PAYLOADS))
def test_the_docs_hold_the_generated_table(name):
    text = ROS_MD.read_text()
    found = re.findall(rf"<!-- payload: {name} [^\n]*-->\n(.*?)\n<!-- /payload -->", text, re.S)
    assert len(found) == 1, f"docs/ros.md needs exactly one '<!-- payload: {name} ... -->' table"
    assert found[0] == markdown_table(PAYLOADS[name]), (
        f"docs/ros.md's {name} table is not the generated one: paste markdown_table(PAYLOADS[{name!r}]) "
        "(agv_graph_control.control.payloads)")


def test_the_schema_refuses_what_it_does_not_declare():
    p = Payload("p", "me", (Field("n", (int,), "a count"), Field("x", (int, float), "a number"),
                            Field("ok", (bool,), "a flag")))
    assert p.problems({"n": 1, "x": 0.5, "ok": True}) == [] and p.problems({"n": None}) == []
    assert p.problems({"n": True}) == ["p: 'n' is True, not integer"]  # a bool is not a number
    assert p.problems({"x": "1"}) == ["p: 'x' is '1', not number"]
    assert p.problems({"other": 1}) == ["p: key 'other' is not declared in control.payloads"]
    assert p.problems({"other": 1}, extra_ok=True) == []
    assert p.parse('{"n": 2, "other": [1]}') == ({"n": 2, "other": [1]}, None)
    assert p.parse('{"n": "2"}') == (None, "'n' is '2'")
    assert p.parse("[1]") == (None, "a JSON list, not an object")
    assert p.parse("{") == (None, "not JSON (JSONDecodeError)")
    assert p.parse('{"x": 1}', required=("n",)) == (None, "no 'n'")
    with pytest.raises(KeyError, match="payload p has no field 'm'; its fields: n, x, ok"):
        p.key("m")
    with pytest.raises(ValueError, match="declared twice"):
        Payload("q", "me", (Field("n", (int,), ""), Field("n", (int,), "")))


def _supervisor(controller, mode, agv_ids, positions, graph):
    sup = _nodes("supervisor").SupervisorNode
    now = time.monotonic()
    latest = {i: (StampedState(i, e, d, 0.0, 1.0), 0.0, None, now) for i, (e, d) in zip(agv_ids, positions)}
    node = types.SimpleNamespace(
        mode=mode, agv_ids=agv_ids, latest=latest, stop_reason=None, _stop_kind=None, stops=0, events=[],
        scale=1.0, min_sep_seen=float("inf"), min_separation=0.05, refused_states=0, accepted_goal=None,
        last_refusal=None, controller=controller, graph=graph, t0=now, events_pub=_Pub(),
        get_logger=lambda: _LOG, seconds=time.monotonic)
    for name in ("now", "positions", "states", "separation", "cspace", "publish_event"):
        setattr(node, name, getattr(sup, name).__get__(node))
    return node


MODES = [
    ("circulating", {}, [("e1", 0.5), ("e2", 0.25)]),
    ("navigate", {"goal": "x=e1:0.6,y=e3:0.3"}, [("e1", 0.5), ("e2", 0.25)]),
    ("pattern", {"goal": "(x1)(y2)(x3y2)"}, [("e1", 0.5), ("e2", 0.25)]),
    ("pattern", {"goal": ""}, [("e1", 0.5), ("e2", 0.25)]),  # waiting for a word
    ("blocking_zones", {"goal": "(x1)(y1)"}, [("e1", 0.5), ("e2", 0.25)]),
    ("single", {"goal": "spur_n,top,right,spur_e,b,a", "agv_ids": ["x"]}, [("spur_w", 0.3)]),
]


@pytest.mark.parametrize("mode, params, positions", MODES, ids=[f"{m}-{p.get('goal')!r}" for m, p, _ in MODES])
def test_the_supervisor_payloads_match_the_schema(mode, params, positions):
    graph = load_graph("demo") if mode == "single" else ygraph()
    agv_ids = params.get("agv_ids", ["x", "y"])
    controller = make_controller(mode, {"graph": graph, **params, "agv_ids": agv_ids})
    node = _supervisor(controller, mode, agv_ids, positions, graph)
    controller.step(0.0, positions)
    controller.step(0.05, positions)
    d = node.cspace()
    assert CSPACE.problems(d) == [], d
    declared_for_all = {f.name for f in CSPACE.fields if not f.modes} - {"error"}
    assert declared_for_all <= set(d), declared_for_all - set(d)
    # Every field of this mode is declared for it (the docs' modes column is right).
    for key in d:
        modes = CSPACE.field(key).modes
        assert not modes or mode in modes.split(", "), (key, modes)
    node.stop_reason, node._stop_kind, node.stops = "state of x stale", StopKind.STALE, 1
    node.accepted_goal = params.get("goal") or None
    node.last_refusal = {"goal": "bad", "reason": "why", "t": 1.5}
    node.publish_event(DockingEvent(1.25, 3, True))
    node.min_sep_seen = 0.3
    d = node.cspace()
    assert CSPACE.problems(d) == [] and d["stop_kind"] == "stale" and d["last_symbol"] == "(x3y2)"
    assert CSPACE.parse(json.dumps(d)) == (d, None)  # what the monitor reads
    [event] = node.events_pub.sent
    assert EVENT.problems(event) == [] and set(event) == {f.name for f in EVENT.fields}
    assert EVENT.parse(json.dumps(event), required=("symbol",)) == (event, None)


def test_the_vehicle_status_matches_the_schema():
    veh = _nodes("vehicle").VehicleNode
    from agv_graph_control.control.movement_authority import MovementAuthority, Segment

    graph = ygraph()
    kin = VehicleKinematics(graph, "e1", 0.3, 1.0)
    node = types.SimpleNamespace(agv_id="x", mode="waiting", reason="no command received yet", stop_kind=None,
                                 kin=kin, accepted=0, refused=0, outdated=0, expired=0, unfit=0,
                                 last_refusal=None, resumed=False, protective_stops=0, peer_states={},
                                 save_errors=0, _latency=collections.deque(), lifecycle_state="active",
                                 commands_ignored=0, seconds=time.monotonic)
    node.command_stats = veh.command_stats.__get__(node)
    node.peers = lambda: list(node.peer_states.items())
    d = veh.status(node)
    assert VEHICLE_STATUS.problems(d) == [] and set(d) == {f.name for f in VEHICLE_STATUS.fields}
    kin.offer(MovementAuthority((Segment("e1", 0.3, 1.0),), 1.0, 5.0), [1.0], 1.0, 4.0)
    now = time.monotonic()
    node._latency.extend([(now - 0.2, 0.004), (now - 0.1, 0.006), (now, 0.005)])
    node.mode, node.reason, node.stop_kind = "protective_stop", "peer y too close: ...", VehicleStop.PEER
    node.last_refusal, node.peer_states = "command for edge 'e9': not an edge", {"y": None}
    d = veh.status(node)
    assert VEHICLE_STATUS.problems(d) == [] and d["stop_kind"] == "peer" and d["authority"]["edges"]
    assert VEHICLE_STATUS.parse(json.dumps(d)) == (d, None)


def test_the_scheduler_status_matches_the_schema():
    sched = _nodes("scheduler").SchedulerNode
    from agv_graph_control.grammar.words import WordError

    queue = JobQueue()
    node = types.SimpleNamespace(queue=queue, published_goal=None, last_refusal=None, last_event=None,
                                 refused_events=0, started=time.monotonic(), seconds=time.monotonic, supervisor_goal=None, goal_resends=0,
                                 status_pub=_Pub(), get_logger=lambda: _LOG, lifecycle_state="active")
    sched.publish_status(node)
    queue.submit("(x1)(y2)*2")
    queue.submit("(x1)(y1)")
    node.published_goal, node.last_event = queue.goal.text, "(x1)"
    node.supervisor_goal, node.goal_resends = {"goal": "(x1)(y2)"}, 1
    try:
        queue.submit("(x1)(x1)")
    except WordError as exc:
        sched._refuse(node, "(x1)(x1)", exc)
    sched.publish_status(node)
    for d in node.status_pub.sent:
        assert SCHEDULER_STATUS.problems(d) == [], d
        assert set(d) == {f.name for f in SCHEDULER_STATUS.fields}
    assert node.status_pub.sent[-1]["last_refusal"]["job"] == "(x1)(x1)"


def test_the_goal_echo_matches_the_schema():
    sup = _nodes("supervisor").SupervisorNode
    node = types.SimpleNamespace(mode="pattern", accepted_goal=None, goals_accepted=0, goal_refusals=0,
                                 last_refusal=None)
    d = sup.goal_status(node)
    assert GOAL_ECHO.problems(d) == [] and set(d) == {f.name for f in GOAL_ECHO.fields}
    node.accepted_goal, node.goals_accepted, node.goal_refusals = "(x1)(y2)", 2, 1
    node.last_refusal = {"goal": "(x1)(x1)", "reason": "a letter twice", "t": 3.5}
    d = sup.goal_status(node)
    assert GOAL_ECHO.problems(d) == [] and GOAL_ECHO.parse(json.dumps(d)) == (d, None)


def test_the_fleet_payloads_of_the_pure_core_match_the_schema():
    from agv_graph_control.control.dispatch import OrderQueue
    from agv_graph_control.control.handover import Message
    from agv_graph_control.control.region_control import RegionControl, encode
    from agv_graph_control.control.regions import partition
    from agv_graph_control.fleet.layout import FleetLayout

    lay = FleetLayout(load_graph("warehouse"))
    ids = ["a0", "a1"]
    queue = OrderQueue(lay, ids)
    queue.submit({"pick": "r0_1e", "drop": "dock1"}, 1.0)
    snap = queue.snapshot()
    assert ORDER_STATUS.problems(snap) == [] and set(snap) == {f.name for f in ORDER_STATUS.fields}
    region = RegionControl(lay, partition(lay, 2), 0, ids, 0.5)
    region.start({"a0": StampedState("a0", lay.edge_names[0], 0.0, 0.0, 1.0),
                  "a1": StampedState("a1", lay.edge_names[1], 0.0, 0.0, 1.0)})
    status = region.status(1.0)
    assert FLEET_STATUS.problems(status) == [], status
    assert all(FLEET_STATUS.field(k).meaning.startswith("regions only") for k in status)
    msg = json.loads(encode("r1", Message("release", "a0", 3, "r0", 2.5)))
    assert HANDOVER.problems(msg) == [] and set(msg) == {f.name for f in HANDOVER.fields}


def test_the_supervisor_diagnostics_match_the_schema():
    sup = _nodes("supervisor").SupervisorNode
    now = time.monotonic()
    node = types.SimpleNamespace(
        mode="pattern", stops=1, events=[1, 2], scale=0.5, min_separation=0.05, min_sep_seen=float("inf"),
        steps=10, _step_latency=collections.deque(), clock=lambda: 2.0, seconds=time.monotonic, refused_states=0, last_goal_error=None,
        goal_pub=None, accepted_goal=None, goal_refusals=0, last_refusal=None,
        latest={"x": (StampedState("x", "e1", 0.5, 0.0, 1.5), 0.0, None, now), "y": None})
    node.step_latency_ms = sup.step_latency_ms.__get__(node)
    d = sup.diagnostics(node)
    assert SUPERVISOR_DIAGNOSTICS.problems(d) == [], d
    assert d["state_age_x"] == "0.5000" and d["state_age_y"] == "never" and "goal" not in d
    node.goal_pub, node.accepted_goal, node.goal_refusals = object(), "(x1)(y2)", 1
    node.last_refusal, node.last_goal_error = {"goal": "(x1)(x1)", "reason": "twice", "t": 2.0}, "no field"
    node._step_latency.extend([0.002, 0.003])
    node.min_sep_seen = 0.4
    d = sup.diagnostics(node)
    assert SUPERVISOR_DIAGNOSTICS.problems(d) == [], d
    declared = {f.name for f in SUPERVISOR_DIAGNOSTICS.fields}
    assert {SUPERVISOR_DIAGNOSTICS.field(k).name for k in d} == declared  # every field, templates filled
    with pytest.raises(KeyError):
        SUPERVISOR_DIAGNOSTICS.field("state_age_")  # a template needs its id


def test_an_event_names_its_symbol_by_index_where_index_and_name_agree():
    from agv_graph_control.control.payloads import event_symbol

    assert event_symbol({"symbol": "(x3y2)", "index": 3}) == 3  # the detector's event: no parse
    assert event_symbol({"symbol": "(x1)"}) == "(x1)"  # hand-written: the name, parsed downstream
    assert event_symbol({"symbol": "(x1)", "index": 3}) == "(x1)"  # disagreeing: the name, as before
    assert event_symbol({"symbol": "goal top@0.5", "index": 1}) == "goal top@0.5"  # mode single's visit
    assert event_symbol({"symbol": "(x1)", "index": True}) == "(x1)"


def test_the_replica_exchange_matches_the_schema():
    from std_msgs.msg import String

    from agv_graph_control.control.payloads import REPLICA, REPLICA_REQUEST

    traffic = _nodes("traffic").TrafficNode
    region = types.SimpleNamespace(name="r1")
    # A restarted region asks for a replica (its states are in, no replica yet)...
    asking = types.SimpleNamespace(agv_ids=["a0"], region=region, resume_wait=30.0, replica_request_pub=_Pub(),
                                   resume={"replica": None, "since": None, "asked": None}, seconds=time.monotonic)
    assert "waiting for another region's replica" in traffic._try_resume(asking, 0.0, {"a0": object()})
    [request] = asking.replica_request_pub.sent
    assert REPLICA_REQUEST.problems(request) == [] and set(request) == {"from"}
    # ... and a running region answers it.
    clock = [100.0]
    running = types.SimpleNamespace(region=types.SimpleNamespace(name="r0"), resume=None, replicas_sent=0,
                                    fleet=types.SimpleNamespace(started=True, snapshot=lambda: b"state"),
                                    replica_pub=_Pub(), _region_names={"r1", "r2"}, _replica_answered={},
                                    replica_requests_ignored=0, seconds=lambda: clock[0])
    traffic.on_replica_request(running, String(data=json.dumps(request)))
    [replica] = running.replica_pub.sent
    assert REPLICA.problems(replica) == [] and set(replica) == {f.name for f in REPLICA.fields}
    assert replica["to"] == "r1" and running.replicas_sent == 1
    # Hostile or repeated requests cost no snapshot: a name that is no other region of the
    # partition, and the same region again within REPLICA_ANSWER_INTERVAL, are not answered.
    for who in ("r9", "x", "r0"):
        traffic.on_replica_request(running, String(data=json.dumps({"from": who})))
    for _ in range(1000):
        traffic.on_replica_request(running, String(data=json.dumps(request)))
    assert running.replicas_sent == 1 and running.replica_requests_ignored == 1002  # r0 is itself: skipped
    traffic.on_replica_request(running, String(data=json.dumps({"from": "r2"})))  # another region: answered
    clock[0] += _nodes("traffic").REPLICA_ANSWER_INTERVAL
    traffic.on_replica_request(running, String(data=json.dumps(request)))  # r1 asks again later: answered
    assert running.replicas_sent == 3 and [m["to"] for m in running.replica_pub.sent] == ["r1", "r2", "r1"]


def test_the_dispatcher_diagnostics_name_the_queues_order_states():
    from agv_graph_control.control.dispatch import ORDER_STATES
    from agv_graph_control.control.payloads import DISPATCHER_DIAGNOSTICS

    assert tuple(f.name for f in DISPATCHER_DIAGNOSTICS.fields) == ORDER_STATES + ("refused", "lifecycle")


def test_the_scheduler_ignores_malformed_docking_events_and_counts_them():
    """One `{"symbol": null}` on /agv/events killed the scheduler (TypeError), and with it `agv run`;
    numbers were taken as symbols (`{"symbol": 0}`, `{"symbol": 6}` made a repetition of (x1)(y1))."""
    from std_msgs.msg import String

    from agv_graph_control.nodes.common import LogThrottle

    sched = _nodes("scheduler").SchedulerNode
    queue = JobQueue()
    queue.submit("(x1)(y1)*2")
    node = types.SimpleNamespace(active=True, queue=queue, refused_events=0, last_event=None, _due=LogThrottle(),
                                 get_logger=lambda: _LOG, publish_goal=lambda: None, publish_status=lambda: None,
                                 progress_text=lambda changes: "")
    for bad in ('{"symbol": null}', '{"symbol": 0}', '{"symbol": 6}', '{"symbol": [1]}', '{"symbol": {}}',
                '{"symbol": 1e400}', '{"symbol": true}', '{"symbol": "(zz)"}', '[]', 'not json', '{}'):
        sched.on_event(node, String(data=bad))
    assert node.refused_events == 11 and queue.current.done == 0 and node.last_event is None
    for good in ('{"symbol": "(x1)"}', '{"symbol": "(y1)", "index": 6}', '{"symbol": "(x1)"}'):
        sched.on_event(node, String(data=good))
    assert node.refused_events == 11 and queue.current.done == 1 and node.last_event == "(x1)"


def test_the_scheduler_resends_a_lost_goal_but_respects_a_later_override():
    """The scheduler sends its word goal again while the supervisor's echo lacks it (a goal
    published before the supervisor's volatile subscription matched), not once the supervisor
    took it and then took another goal (a user's word goal straight to it), and again to a
    restarted supervisor (its count of goals taken starts again)."""
    from std_msgs.msg import String

    sched = _nodes("scheduler").SchedulerNode
    sent = []
    node = types.SimpleNamespace(active=True, published_goal="(x1)(y2)", supervisor_goal=None, _sent_at=-1e9,
                                 _taken_as=None, goal_resends=0, get_logger=lambda: _LOG, seconds=time.monotonic,
                                 goal_pub=types.SimpleNamespace(publish=lambda m: sent.append(m.data)))
    node.resend_goal = lambda: sched.resend_goal(node)

    def echo(goal, accepted):
        node._sent_at = -1e9  # past the grace after a send
        sched.on_supervisor_goal(node, String(data=json.dumps({"mode": "pattern", "goal": goal,
                                                                "goals_accepted": accepted, "refusals": 0,
                                                                "last_refusal": None})))

    echo(None, 0)
    assert sent == ["(x1)(y2)"]                   # lost: sent again
    echo("(x1)(y2)", 1)
    assert sent == ["(x1)(y2)"] and node._taken_as == 1
    echo("(x1y2)(x2y1)", 2)                       # a user's goal taken after it: respected
    echo("(x1y2)(x2y1)", 2)
    assert sent == ["(x1)(y2)"]
    echo("(x1)(x3y2)", 1)                         # a restarted supervisor, its own default goal
    assert sent == ["(x1)(y2)", "(x1)(y2)"]
