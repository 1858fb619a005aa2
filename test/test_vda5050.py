"""VDA 5050 core (no ROS, no broker): schemas, sequencing, refusals, the authority -> order mapping.

The simulated AGV and the bridge's core are wired together here by plain function calls, the
messages encoded and decoded as on the wire.
"""

from __future__ import annotations

import json
import random

import pytest

from agv_graph_control.control.kinematics import Motion
from agv_graph_control.control.movement_authority import (TOL, default_deceleration, grant, point_to_region,
                                                          route_speeds)
from agv_graph_control.graph import load_graph
from agv_graph_control.vda5050.agv import SimulatedAgv
from agv_graph_control.vda5050.bridge import VdaVehicle
from agv_graph_control.vda5050.mapping import locate_directed
from agv_graph_control.vda5050.protocol import (Header, MessageError, Sequencer, decode, encode,
                                                 format_timestamp, parse_timestamp, parse_topic, topic_name)
from agv_graph_control.vda5050.schemas import SCHEMAS, TOPICS, schema_errors

G = load_graph("Y")
DEC = default_deceleration(1.0)
T0 = 1_800_000_000.0


class Loop:
    """One simulated AGV and the bridge's `VdaVehicle` for it, messages passed by hand."""

    def __init__(self, edge="e1", position=0.5):
        self.t = T0
        self.agv = SimulatedAgv(G, "acme", "x", edge, position, 1.0, DEC, "Y")
        self.br = VdaVehicle("x", G, "acme", "x", DEC, map_id="Y")
        self.br.broker_back()
        self.refusals = []
        self.deliver(self.br.on_message("connection", encode(self.agv.connection("ONLINE", self.t)), self.t)[0])
        self.state()

    def deliver(self, out):
        for topic, msg in out:
            why = self.agv.on_message(topic, encode(msg), self.t)
            if why:
                self.refusals.append(why)

    def state(self):
        out, why = self.br.on_message("state", encode(self.agv.state(self.t)), self.t)
        assert why is None, why
        self.deliver(out)
        return self.br.state_for_supervisor()

    def step(self, dt=0.02):
        self.t += dt
        self.agv.step(dt)
        self.deliver(self.br.tick(self.t))
        return self.state()

    def command(self, motion, claims=None):
        got = self.br.state_for_supervisor()
        assert got is not None
        st, _ = got
        a, m = grant(G, st, motion, claims or {}, 0.1, 0.5, DEC, 1.0)
        out, why = self.br.offer(a, route_speeds(a, m), self.t)
        self.deliver(out)
        return a, why, out


def order_msg(header, order_id="o1", update=0, nodes=None, edges=None):
    nodes = nodes if nodes is not None else [
        {"nodeId": "e1@0.5", "sequenceId": 0, "released": True, "actions": []},
        {"nodeId": "e1@0.8", "sequenceId": 2, "released": True, "actions": []}]
    edges = edges if edges is not None else [
        {"edgeId": "e1", "sequenceId": 1, "released": True, "startNodeId": nodes[0]["nodeId"],
         "endNodeId": nodes[-1]["nodeId"], "maxSpeed": 0.5, "actions": []}]
    return {**header.make("order", T0), "orderId": order_id, "orderUpdateId": update, "nodes": nodes, "edges": edges}


# ---------------------------------------------------------------------- framing
def test_topic_names_follow_interface_version_manufacturer_serial_topic():
    assert topic_name("uagv", "acme", "x", "order") == "uagv/v2/acme/x/order"
    assert parse_topic("uagv/v2/acme/x/state") == ("uagv", "v2", "acme", "x", "state")
    with pytest.raises(ValueError, match="MQTT topic level"):
        topic_name("uagv", "ac/me", "x", "order")
    with pytest.raises(ValueError, match="unknown VDA 5050 topic"):
        topic_name("uagv", "acme", "x", "orders")
    with pytest.raises(MessageError, match="topic"):
        parse_topic("uagv/v2/acme/x/y/state")


def test_timestamps_round_trip_and_bad_ones_are_refused():
    assert parse_timestamp(format_timestamp(T0 + 0.123456)) == pytest.approx(T0 + 0.123456, abs=1e-6)
    assert parse_timestamp("1991-03-11T11:40:03.12Z") == pytest.approx(668691603.12)
    for bad in ("2026-12-15 10:00:00", "yesterday", 17):
        with pytest.raises(MessageError, match="ISO 8601"):
            parse_timestamp(bad)


def test_every_message_the_agv_and_the_bridge_send_is_valid_and_every_schema_is_checked():
    loop = Loop()
    agv = loop.agv
    sent = {"state": agv.state(T0), "connection": agv.connection("ONLINE", T0),
            "visualization": agv.visualization(T0), "factsheet": agv.factsheet(T0, 0.02)}
    loop.step()
    _, _, out = loop.command(Motion("e1", 0.5))
    kinds = {k: m for k, m in out}
    assert "order" in kinds
    sent["order"] = kinds["order"]
    sent["instantActions"] = loop.br._action("stopPause", T0)[1]
    assert set(sent) == set(TOPICS) == set(SCHEMAS)
    for topic, msg in sent.items():
        assert schema_errors(topic, msg) == [], topic
        decode(topic, encode(msg))
    # A required field missing, a wrong enum, a wrong type: each named.
    bad = dict(sent["state"])
    del bad["driving"]
    assert any("'driving' is a required property" in e for e in schema_errors("state", bad))
    bad = dict(sent["connection"], connectionState="GONE")
    assert any(e.startswith("connectionState:") for e in schema_errors("connection", bad))
    bad = json.loads(json.dumps(sent["order"]))
    bad["nodes"][0]["sequenceId"] = "zero"
    assert any(e.startswith("nodes[0].sequenceId:") for e in schema_errors("order", bad))


def test_header_ids_must_increase_per_topic_and_a_restarted_sender_starts_again():
    seq = Sequencer()
    h = Header("acme", "x")
    m0, m1, m2 = (dict(h.make("state", T0 + k), _t=T0 + k) for k in range(3))
    assert seq.check("state", m1) is None
    assert "duplicate" in seq.check("state", dict(m1))
    assert "out of order" in seq.check("state", m0)
    assert seq.check("order", dict(m0)) is None  # per topic
    assert seq.check("state", m2) is None
    restarted = dict(Header("acme", "x").make("state", T0 + 10), _t=T0 + 10)
    assert seq.check("state", restarted) is None
    replayed = dict(restarted, headerId=0, _t=T0 + 5)  # an older "restart": a replay
    assert "duplicate" in seq.check("state", replayed)


def test_decode_refuses_junk_other_agvs_and_other_versions():
    h = Header("acme", "x")
    with pytest.raises(MessageError, match="not JSON"):
        decode("order", b"{nope")
    with pytest.raises(MessageError, match="JSON object"):
        decode("order", b"[1, 2]")
    with pytest.raises(MessageError, match="schema violation"):
        decode("order", encode({**h.make("order", T0), "orderId": "o"}))
    with pytest.raises(MessageError, match="serialNumber 'x' is not this AGV's"):
        decode("order", encode(order_msg(h)), "acme", "z")
    with pytest.raises(MessageError, match="major version 2"):
        decode("order", encode(dict(order_msg(h), version="1.1.0")))


# ---------------------------------------------------------------------- the AGV refuses
def test_refused_orders_never_move_the_agv_and_say_why():
    agv = SimulatedAgv(G, "acme", "x", "e1", 0.5, 1.0, DEC, "Y")
    h = Header("acme", "x")

    def run(msg, topic="order"):
        why = agv.on_message(topic, encode(msg) if isinstance(msg, dict) else msg, T0)
        for _ in range(10):
            agv.step(0.02)
        return why

    cases = [
        (b"not json", "not JSON"),
        ({**h.make("order", T0), "orderId": "o1"}, "schema violation"),
        (order_msg(h, nodes=[{"nodeId": "e1@0.9", "sequenceId": 0, "released": True, "actions": []},
                             {"nodeId": "e1@0.95", "sequenceId": 2, "released": True, "actions": []}]),
         "first node e1@0.9 is 0.4 from the AGV"),
        (order_msg(h, nodes=[{"nodeId": "e1@0.5", "sequenceId": 0, "released": True, "actions": []},
                             {"nodeId": "v2", "sequenceId": 2, "released": True, "actions": []}]),
         "node v2 is not on edge e1"),
        (order_msg(h, nodes=[{"nodeId": "e1@0.5", "sequenceId": 0, "released": True, "actions": []},
                             {"nodeId": "e1@0.8", "sequenceId": 1, "released": True, "actions": []}]),
         "alternate by sequenceId"),
    ]
    for msg, reason in cases:
        why = run(msg)
        assert why is not None and reason in why, (why, reason)
        assert (agv.kin.edge, agv.kin.position) == ("e1", 0.5)
    assert [e["errorType"] for e in agv.state(T0)["errors"]][-2:] == ["orderError", "orderError"]
    # A replayed header is refused even when the order itself is fine.
    good = order_msg(h)
    assert run(dict(good, headerId=0)) is not None and (agv.kin.edge, agv.kin.position) == ("e1", 0.5)
    assert run(good) is None
    assert agv.kin.position == pytest.approx(0.5 + 10 * 0.02 * 0.5)
    # Same orderId: an older update is refused, a repeated one discarded, one that does not
    # start at the last base node refused; a new orderId while the order is active refused.
    up_nodes = [{"nodeId": "e1@0.8", "sequenceId": 2, "released": True, "actions": []},
                {"nodeId": "v1", "sequenceId": 4, "released": True, "actions": []}]
    up_edges = [{"edgeId": "e1", "sequenceId": 3, "released": True, "startNodeId": "e1@0.8", "endNodeId": "v1",
                 "maxSpeed": 0.5, "actions": []}]
    up2 = order_msg(h, update=2, nodes=up_nodes, edges=up_edges)
    assert run(up2) is None
    pos = agv.kin.position
    assert "orderUpdateId 1 is older" in run(order_msg(h, update=1, nodes=up2["nodes"], edges=up2["edges"]))
    assert run(dict(up2, headerId=h.make("order", T0)["headerId"])) is None  # same update: discarded
    bad_stitch = order_msg(h, update=3, nodes=[dict(n, sequenceId=n["sequenceId"] + 2) for n in up_nodes],
                           edges=[dict(up_edges[0], sequenceId=5)])
    assert "must start at the last base node" in run(bad_stitch)
    assert "still active" in run(order_msg(h, order_id="o2"))
    assert agv.kin.position > pos  # only the accepted base moved it
    assert agv.state(T0)["orderUpdateId"] == 2


def test_instant_actions_pause_resume_and_cancel():
    agv = SimulatedAgv(G, "acme", "x", "e1", 0.5, 1.0, DEC, "Y")
    h = Header("acme", "x")
    assert agv.on_message("order", encode(order_msg(h)), T0) is None

    def act(kind):
        return agv.on_message("instantActions", encode({**h.make("instantActions", T0), "actions": [
            {"actionId": f"a{kind}", "actionType": kind, "blockingType": "HARD"}]}), T0)

    agv.step(0.1)
    assert act("stopPause") is None
    for _ in range(20):
        agv.step(0.02)
    here = agv.kin.position
    agv.step(0.1)
    assert agv.kin.position == here and agv.state(T0)["paused"]
    act("startPause")
    agv.step(0.1)
    assert agv.kin.position > here
    act("cancelOrder")
    for _ in range(20):
        agv.step(0.02)
    st = agv.state(T0)
    assert st["nodeStates"] == [] and st["edgeStates"] == [] and not st["driving"]
    assert any(a["actionType"] == "cancelOrder" and a["actionStatus"] == "FINISHED" for a in st["actionStates"])
    act("liftFork")
    assert agv.state(T0)["actionStates"][-1]["actionStatus"] == "FAILED"


# ---------------------------------------------------------------------- the mapping
def test_an_authority_becomes_an_order_whose_base_ends_at_the_limit_and_updates_extend_it():
    loop = Loop("e1", 0.5)
    a, why, out = loop.command(Motion("e1", -1.0, "e2", 1.0))
    assert why is None
    (kind, order), = [o for o in out if o[0] == "order"]
    base = [n for n in order["nodes"] if n["released"]]
    horizon = [n for n in order["nodes"] if not n["released"]]
    assert base[0]["nodeId"] == "e1@0.5" and base[0]["sequenceId"] == 0
    lead = 1.0 * loop.br.lead_time + 1.0 / (2 * DEC)
    assert base[-1]["nodeId"] == f"e1@{0.5 - lead!r}"
    # The horizon is the rest of the route: to v0 and along e2 up to the authority's limit, then to v2.
    assert [n["nodeId"] for n in horizon][0] == "v0"
    assert horizon[-1]["nodeId"] == "v2" and a.limit[0] == "e2"
    assert [e["sequenceId"] for e in order["edges"]] == [n["sequenceId"] + 1 for n in order["nodes"][:-1]]
    assert all(e["maxSpeed"] == 1.0 for e in order["edges"])
    for _ in range(5):
        loop.step()
    a2, why, out = loop.command(Motion("e1", -1.0, "e2", 1.0))
    (kind, update), = [o for o in out if o[0] == "order"]
    assert update["orderId"] == order["orderId"] and update["orderUpdateId"] == 1
    assert update["nodes"][0]["nodeId"] == base[-1]["nodeId"]
    assert update["nodes"][0]["sequenceId"] == base[-1]["sequenceId"]
    assert loop.refusals == []
    assert loop.agv.state(loop.t)["orderUpdateId"] == 1


def test_the_agv_state_becomes_the_stamped_state_with_the_held_stamp():
    loop = Loop("e1", 0.5)
    a, _, _ = loop.command(Motion("e1", 1.0))
    got = None
    for _ in range(10):
        got = loop.step()
    st, held = got
    assert held == a.stamp or held > a.stamp - 1  # the stamp of an authority it was given
    assert st.edge == loop.agv.kin.edge and st.position == pytest.approx(loop.agv.kin.position, abs=1e-9)
    assert st.velocity == pytest.approx(loop.agv.kin.velocity) and st.velocity > 0
    assert st.stamp == pytest.approx(loop.t, abs=1e-6)


def test_a_shorter_authority_cancels_the_order_and_an_expired_one_pauses():
    loop = Loop("e1", 0.2)
    loop.command(Motion("e1", 1.0))
    for _ in range(5):
        loop.step()
        loop.command(Motion("e1", 1.0))
    # Another AGV's claim just ahead: the new authority ends short of the released base.
    claims = {"y": [("e1", 0.42, 0.42)]}
    loop.step()
    a, why, out = loop.command(Motion("e1", 1.0), claims)
    assert why is not None and "short of" in why and [m["actions"][0]["actionType"] for k, m in out] == ["cancelOrder"]
    for _ in range(20):
        loop.step()
    assert loop.br.planner.order_id is None and loop.br.held is None
    assert loop.agv.kin.velocity == 0.0 and loop.agv.kin.position < 0.42 - 0.1 + 0.11
    # Resumes with a new order; then no more commands: the authority expires -> stopPause.
    a, why, out = loop.command(Motion("e1", 1.0))
    assert why is None and [k for k, _ in out] == ["order"]
    assert out[0][1]["orderId"] != "x-1"
    pauses = 0
    for _ in range(40):
        loop.step()
        pauses = loop.br.counts["expiry_pauses"]
    assert pauses == 1 and loop.agv.paused and loop.agv.kin.velocity == 0.0
    assert loop.agv.kin.position <= a.limit[1] + TOL


def test_a_broken_connection_makes_the_state_stale_and_the_resume_is_clean():
    loop = Loop("e1", 0.2)
    loop.command(Motion("e1", 1.0))
    loop.step()
    will = loop.agv.connection("CONNECTIONBROKEN", loop.t)
    will["headerId"] = 0  # a last will carries the headerId of its connect: taken all the same
    out, why = loop.br.on_message("connection", encode(will), loop.t)
    assert why is None and [m["actions"][0]["actionType"] for _, m in out] == ["stopPause"]
    loop.deliver(out)
    assert loop.step() is None  # no state for the supervisor: it sees it go stale
    loop.br.on_message("connection", encode(loop.agv.connection("ONLINE", loop.t)), loop.t)
    # The order left from before the break is cancelled before states flow again.
    assert loop.step() is None
    for _ in range(20):
        if loop.step() is not None:
            break
    st, held = loop.br.state_for_supervisor()
    assert held == 0.0 and loop.br.planner.order_id is None and not loop.agv.has_order
    a, why, out = loop.command(Motion("e1", 1.0))
    assert why is None and [k for k, _ in out] == ["order", "instantActions"]  # new order, startPause


def test_invalid_state_messages_are_refused_and_not_forwarded():
    loop = Loop("e1", 0.5)
    st0 = loop.br.state_for_supervisor()
    msg = loop.agv.state(loop.t + 0.02)
    msg["lastNodeSequenceId"] = -1
    out, why = loop.br.on_message("state", encode(msg), loop.t + 0.02)
    assert "schema violation" in why and "lastNodeSequenceId" in why
    msg = loop.agv.state(loop.t + 0.04)
    msg["agvPosition"]["x"] += 1.0
    out, why = loop.br.on_message("state", encode(msg), loop.t + 0.04)
    assert "off the guide-path graph" in why
    assert loop.br.state_for_supervisor() == st0
    assert loop.br.status()["refused"] == 2


def test_a_state_or_an_authority_from_the_future_is_refused_and_the_true_ones_go_on():
    """Taken, one state stamped ahead would make every true state after it read as old, one
    authority stamped after the AGV's last state every true authority after it as outdated."""
    from agv_graph_control.control.movement_authority import MovementAuthority, Segment

    loop = Loop("e1", 0.5)
    st0 = loop.br.state_for_supervisor()
    msg = loop.agv.state(loop.t + 1000.0)          # the AGV's clock 1000 s ahead (or a forged state)
    out, why = loop.br.on_message("state", encode(msg), loop.t)
    assert why is not None and "ahead of this node's clock" in why
    assert loop.br.state_for_supervisor() == st0
    st, _ = loop.step()                              # the true states go on
    assert st.stamp == pytest.approx(loop.t, abs=1e-6)
    forged = MovementAuthority((Segment("e1", 0.4, 1.0),), loop.t + 1000.0, 0.5)
    out, why = loop.br.offer(forged, [0.5], loop.t)
    assert out == [] and "answers no state this bridge forwarded" in why
    a, why, out = loop.command(Motion("e1", 1.0))  # a true one after it is taken
    assert why is None and out


@pytest.mark.parametrize("seed", range(6))
def test_the_agv_stays_on_the_route_of_the_authority_the_bridge_holds(seed):
    """Random speeds, stops and claims: the AGV is always inside the held authority's route."""
    rng = random.Random(seed)
    loop = Loop("e1", 0.5)
    speed = -0.8
    for k in range(300):
        got = loop.step(rng.choice((0.01, 0.02, 0.03)))
        st, held = got
        if loop.br.held is not None:
            a = loop.br.held
            off = point_to_region(G, loop.agv.kin.edge, loop.agv.kin.position, a.intervals())
            assert off <= 1e-9, (k, a, loop.agv.kin.edge, loop.agv.kin.position)
        if rng.random() < 0.15:
            speed = rng.choice((-1.0, -0.5, -0.1, 0.0, 0.3, 1.0))
        claims = {"y": [("e3", 0.3, 0.3)]} if rng.random() < 0.2 else {}
        if rng.random() < 0.9:  # some commands are lost
            if st.edge == "e1":
                m = Motion("e1", speed, "e2", abs(speed)) if speed < 0 else Motion("e1", speed)
            else:
                m = Motion(st.edge, speed)
            loop.command(m, claims)
    assert loop.refusals == [], loop.refusals[:3]
    assert loop.br.counts["orders"] > 10


def test_a_lost_order_update_is_noticed_and_the_order_restarted():
    from agv_graph_control.vda5050.bridge import ACK_TIMEOUT

    loop = Loop("e1", 0.2)
    loop.command(Motion("e1", 1.0))
    for _ in range(3):
        loop.step()
        loop.command(Motion("e1", 1.0))
    real = loop.deliver
    loop.deliver = lambda out: real([o for o in out if o[0] != "order"])  # updates lost on the way
    for _ in range(int(ACK_TIMEOUT / 0.02) + 10):
        loop.step()
        loop.command(Motion("e1", 1.0))
    assert loop.br.counts["orders_not_taken"] >= 1 and "not taken by the AGV" in loop.br.last_refusal
    loop.deliver = real
    for _ in range(30):
        loop.step()
        loop.command(Motion("e1", 1.0))
    assert loop.agv.kin.velocity > 0 and loop.agv.order_id == loop.br.planner.order_id != "x-1"


def test_a_lost_cancel_order_is_sent_again():
    from agv_graph_control.vda5050.bridge import ACK_TIMEOUT

    loop = Loop("e1", 0.2)
    for _ in range(5):
        loop.command(Motion("e1", 1.0))
        loop.step()
    real = loop.deliver
    loop.deliver = lambda out: real([o for o in out if o[0] != "instantActions"])  # lost on the way
    a, why, out = loop.command(Motion("e1", 1.0), {"y": [("e1", 0.42, 0.42)]})
    assert "short of" in why and loop.br.cancel_id is not None
    for _ in range(int(ACK_TIMEOUT / 0.02) + 5):
        loop.step()
    resent = loop.br.counts["cancels_resent"]
    assert resent >= 1 and loop.agv.has_order and loop.br.held is not None  # sent again, lost again
    loop.deliver = real
    for _ in range(int(ACK_TIMEOUT / 0.02) + 30):
        loop.step()
    assert loop.br.counts["cancels_resent"] > resent and loop.br.cancel_id is None and not loop.agv.has_order
    assert loop.br.held is None
    a, why, out = loop.command(Motion("e1", 1.0))  # a new order (and startPause: the expiry's pause)
    assert why is None and [k for k, _ in out][:1] == ["order"] and loop.refusals == []


def test_hold_brings_the_agv_to_rest_takes_no_authority_and_resume_starts_a_new_order():
    # The bridge node's lifecycle deactivation (and its state before the first activation).
    loop = Loop("e1", 0.2)
    for _ in range(5):
        loop.command(Motion("e1", 1.0))
        loop.step()
    assert loop.agv.kin.velocity > 0.0 and loop.agv.has_order
    held = loop.br.held
    out = loop.br.hold(loop.t)
    assert [m["actions"][0]["actionType"] for _, m in out] == ["stopPause", "cancelOrder"]
    loop.deliver(out)
    assert loop.br.mode == "inactive" and "braking" in loop.br.reason and not loop.br.at_rest()
    # Inactive: no authority taken, no order sent, however many come.
    for _ in range(30):
        got = loop.step()
        assert got is not None  # its states still go to the supervisor
        a, why, out = loop.command(Motion("e1", 1.0))
        assert out == [] and "inactive" in why
        assert loop.agv.kin.position <= held.limit[1] + TOL  # never past the authority held at the hold
    assert loop.br.counts["commands_ignored"] == 30
    assert loop.agv.kin.velocity == 0.0 and not loop.agv.has_order and loop.br.at_rest()
    assert loop.br.held is None and loop.br.state_for_supervisor()[1] == 0.0  # holds nothing
    assert loop.br.mode == "inactive" and "at rest" in loop.br.reason
    rest = loop.agv.kin.position
    for _ in range(10):
        loop.step()
    assert loop.agv.kin.position == rest
    # Resumed: the next authority is a new order from where it stands, and startPause.
    loop.br.resume()
    a, why, out = loop.command(Motion("e1", 1.0))
    assert why is None and [k for k, _ in out] == ["order", "instantActions"], out
    assert out[0][1]["orderUpdateId"] == 0 and out[1][1]["actions"][0]["actionType"] == "startPause"
    for _ in range(5):
        loop.step()
        loop.command(Motion("e1", 1.0))
    assert loop.agv.kin.position > rest and loop.refusals == []


def test_hold_of_an_agv_without_an_order_only_pauses_it_and_offline_sends_nothing():
    loop = Loop("e1", 0.5)
    out = loop.br.hold(loop.t)
    assert [m["actions"][0]["actionType"] for _, m in out] == ["stopPause"] and loop.br.at_rest()
    loop.br.broker_lost()
    assert loop.br.hold(loop.t) == [] and loop.br.at_rest()  # nothing can be sent; resync on return


def test_a_cancel_that_failed_for_lack_of_an_order_is_sent_again_when_the_order_arrives_after_it():
    loop = Loop("e1", 0.2)
    real = loop.deliver
    late = []
    loop.deliver = late.extend  # the first order is late on the way
    a, why, out = loop.command(Motion("e1", 1.0))
    assert why is None and [k for k, _ in out] == ["order"]
    loop.deliver = real
    loop.deliver(loop.br.hold(loop.t))  # stopPause, cancelOrder: the AGV has no order yet -> FAILED
    loop.deliver(late)                  # ... and then the order arrives
    assert loop.agv.has_order
    for _ in range(10):
        loop.step()
    assert loop.br.counts["cancels_resent"] >= 1 and loop.br.cancel_id is None
    assert not loop.agv.has_order and loop.agv.kin.velocity == 0.0 and loop.br.at_rest()


def test_an_agv_at_a_dead_end_is_reported_exactly_there_and_driven_on():
    # agvPosition at the dead end of e2 projects to 0.9999999999999998: a dock not yet reached
    # to the supervisor, whose circulating field then waits, with no stop, for the AGV to cover
    # the last 2e-16 (after a broker restart both AGVs stood like that at x1y2 for good).
    loop = Loop("e2", 1.0)
    st, held = loop.br.state_for_supervisor()
    assert (st.edge, st.position, held) == ("e2", 1.0, 0.0)
    a, why, out = loop.command(Motion("e2", -1.0))
    assert why is None and [k for k, _ in out] == ["order"] and out[0][1]["nodes"][0]["nodeId"] == "v2"
    for _ in range(10):
        st, _ = loop.step()
        loop.command(Motion("e2", -1.0))
    assert st.position < 0.95 and loop.refusals == []


def test_a_base_never_stops_a_sliver_short_of_the_limit():
    # 0.0005 short of a dead end (less than MIN_EXTENSION): the last piece is released all the
    # same, and the AGV arrives exactly at the dead end.
    from agv_graph_control.vda5050.mapping import MIN_EXTENSION

    loop = Loop("e2", 1.0 - MIN_EXTENSION / 2)
    a, why, out = loop.command(Motion("e2", 1.0))
    assert why is None and [k for k, _ in out] == ["order"], out
    assert [n["nodeId"] for n in out[0][1]["nodes"] if n["released"]][-1] == "v2"
    for _ in range(20):
        st, _ = loop.step()
        loop.command(Motion("e2", 1.0))
    assert (st.edge, st.position) == ("e2", 1.0) and loop.refusals == []
    # An update too: a base that ends just short of a limit that moved on by less than that.
    from agv_graph_control.control.movement_authority import Segment
    from agv_graph_control.vda5050.mapping import OrderPlanner

    planner = OrderPlanner(G, "Y", "p")
    header = lambda: Header("acme", "x").make("order", T0)  # noqa: E731
    short = [Segment("e2", 0.5, 1.0 - MIN_EXTENSION / 2)]
    assert planner.plan(short, [1.0], 0.0, short[0].length, header) is not None
    full = [Segment("e2", 0.5, 1.0)]
    update = planner.plan(full, [1.0], 0.0, full[0].length, header)
    assert update is not None and update["orderUpdateId"] == 1 and update["nodes"][-1]["nodeId"] == "v2"


def test_the_last_orders_geometry_is_kept_while_the_agv_may_still_name_it():
    loop = Loop("e1", 0.2)
    loop.command(Motion("e1", 1.0))
    for _ in range(3):
        loop.step()
    loop.br.planner.clear()  # as after a cancelled order
    loop.br.planner.plan(loop.br.held.segments, [1.0] * len(loop.br.held.segments), 0.0, 0.1,
                         lambda: loop.br.header.make("order", loop.t))
    assert set(loop.br.planner.geometry) == {"x-1", "x-2"}
    # The AGV has not taken x-2 yet: its state, naming x-1, is still read through x-1's nodes.
    st, _ = loop.step()
    assert loop.agv.order_id == "x-1"
    assert st.velocity > 0 and st.position == pytest.approx(loop.agv.kin.position, abs=1e-9)


def test_the_runner_config_with_vda5050_agvs_is_checked_like_vehicles(tmp_path):
    from agv_graph_control.cli.run import (ConfigError, check_parameters, check_system, find_config,
                                           read_config, run_settings)

    path = find_config("circulating_vda5050")
    nodes, common = read_config(path)
    assert sorted(k for _, k, _ in nodes) == ["supervisor", "vda5050agv", "vda5050agv"]
    settings = run_settings(nodes, common, path)
    check_parameters(nodes, common, path)
    assert [v["agv_id"] for v in check_system(nodes, common, settings, path)] == ["x", "y"]
    bad = tmp_path / "bad.yaml"
    bad.write_text(path.read_text().replace("initial_position: 0.6", "initial_position: 0.25"))
    nodes, common = read_config(bad)
    with pytest.raises(ConfigError, match="under min_separation"):
        check_system(nodes, common, run_settings(nodes, common, bad), bad)
    bad.write_text(path.read_text().replace("initial_edge: \"e1\"\n    initial_position: 0.2",
                                            "initial_edge: \"e1\"\n    state_file: x.json\n    initial_position: 0.2"))
    nodes, common = read_config(bad)
    with pytest.raises(ConfigError, match="unknown parameter 'state_file'"):
        check_parameters(nodes, common, bad)


# ---------------------------------------------------------------------- hostile and odd input
def test_an_order_of_horizon_nodes_only_and_an_update_turning_back_inside_an_edge_are_refused():
    agv = SimulatedAgv(G, "acme", "x", "e1", 0.5, 1.0, DEC, "Y")
    h = Header("acme", "x")
    horizon = order_msg(h, nodes=[{"nodeId": "e1@0.5", "sequenceId": 0, "released": False, "actions": []},
                                  {"nodeId": "e1@0.8", "sequenceId": 2, "released": False, "actions": []}])
    horizon["edges"][0]["released"] = False
    why = agv.on_message("order", encode(horizon), T0)
    assert why is not None and "is a horizon node" in why and not agv.has_order
    assert agv.on_message("order", encode(order_msg(h)), T0) is None          # e1@0.5 -> e1@0.8
    back = order_msg(h, update=1, nodes=[{"nodeId": "e1@0.8", "sequenceId": 2, "released": True, "actions": []},
                                         {"nodeId": "e1@0.6", "sequenceId": 4, "released": True, "actions": []}],
                     edges=[{"edgeId": "e1", "sequenceId": 3, "released": True, "startNodeId": "e1@0.8",
                             "endNodeId": "e1@0.6", "maxSpeed": 0.5, "actions": []}])
    why = agv.on_message("order", encode(back), T0)
    assert why is not None and "turns back" in why and "inside edge e1" in why
    for _ in range(200):
        agv.step(0.02)
    assert agv.kin.position == pytest.approx(0.8) and agv.state(T0)["orderUpdateId"] == 0


def test_oversized_messages_are_refused_before_they_cost_and_the_factsheet_says_the_limits():
    from agv_graph_control.vda5050.agv import MAX_ARRAY_LENS, MAX_MESSAGE_BYTES

    agv = SimulatedAgv(G, "acme", "x", "e1", 0.5, 1.0, DEC, "Y")
    h = Header("acme", "x")
    n = MAX_ARRAY_LENS["order.nodes"] + 1
    nodes = [{"nodeId": f"e1@{0.5 + 0.4 * k / n!r}", "sequenceId": 2 * k, "released": True, "actions": []}
             for k in range(n)]
    edges = [{"edgeId": "e1", "sequenceId": 2 * k + 1, "released": True, "startNodeId": nodes[k]["nodeId"],
              "endNodeId": nodes[k + 1]["nodeId"], "actions": []} for k in range(n - 1)]
    why = agv.on_message("order", encode(order_msg(h, nodes=nodes, edges=edges)), T0)
    assert why is not None and f"{n} nodes" in why and "maxArrayLens" in why and not agv.has_order
    why = agv.on_message("order", b" " * (MAX_MESSAGE_BYTES + 1), T0)
    assert why is not None and "more than this AGV reads" in why
    limits = agv.factsheet(T0, 0.02)["protocolLimits"]["maxArrayLens"]
    assert limits == MAX_ARRAY_LENS
    assert schema_errors("factsheet", agv.factsheet(T0, 0.02)) == []
    assert agv.on_message("order", encode(order_msg(h)), T0) is None   # and a true order still goes


def test_a_station_whose_name_has_an_at_sign_is_that_vertex(tmp_path):
    from agv_graph_control.vda5050.mapping import Point, node_id, resolve_node

    path = tmp_path / "at.yaml"
    path.write_text("name: at\nvertices:\n  hub: [0.0, 0.0]\n  dock@2: [2.0, 0.0]\n"
                    "edges:\n  b: [hub, dock@2, 2.0]\n")
    g = load_graph(str(path))
    assert node_id(g, Point("b", 2.0)) == "dock@2"
    assert resolve_node(g, "dock@2", "b") == Point("b", 2.0)
    agv = SimulatedAgv(g, "acme", "x", "b", 0.0, 1.0, DEC, "at")
    order = order_msg(Header("acme", "x"), nodes=[{"nodeId": "hub", "sequenceId": 0, "released": True, "actions": []},
                                                  {"nodeId": "dock@2", "sequenceId": 2, "released": True, "actions": []}],
                      edges=[{"edgeId": "b", "sequenceId": 1, "released": True, "startNodeId": "hub",
                              "endNodeId": "dock@2", "actions": []}])
    assert agv.on_message("order", encode(order), T0) is None
    for _ in range(400):
        agv.step(0.02)
    assert agv.kin.position == pytest.approx(2.0) and agv.last_node_id == "dock@2"


@pytest.mark.parametrize("change, reason", [
    ({"operatingMode": "MANUAL"}, "operatingMode MANUAL"),
    ({"safetyState": {"eStop": "AUTOACK", "fieldViolation": False}}, "e-stop AUTOACK"),
    ({"safetyState": {"eStop": "NONE", "fieldViolation": True}}, "protective field"),
    ({"errors": [{"errorType": "hardware", "errorLevel": "FATAL", "errorDescription": "drive fault"}]},
     "FATAL: drive fault"),
])
def test_an_agv_not_under_the_master_control_is_stopped_for_the_supervisor_and_gets_no_order(change, reason):
    loop = Loop("e1", 0.5)
    loop.t += 0.02
    msg = {**loop.agv.state(loop.t), **change}
    out, why = loop.br.on_message("state", encode(msg), loop.t)
    assert why is None and out == []
    got = loop.br.state_for_supervisor()
    assert got is not None and got[0].stamp == pytest.approx(loop.t)   # its states still go to the others
    status = loop.br.status()
    assert status["state"] == "protective_stop" and reason in status["reason"]
    a, m = grant(G, got[0], Motion("e1", 1.0), {}, 0.1, 0.5, DEC, 1.0)
    out, why = loop.br.offer(a, route_speeds(a, m), loop.t)
    assert out == [] and reason in why
    loop.step()                                  # back under control (the simulated AGV's own state):
    assert loop.br.resync                        # it may have been moved, so it starts afresh
    loop.step()                                  # (no order left: at once)
    assert loop.br.status()["state"] != "protective_stop"
    _, why, out = loop.command(Motion("e1", 1.0))
    assert why is None and [t for t, _ in out] == ["order"]


def test_a_state_on_another_map_is_refused():
    loop = Loop("e1", 0.5)
    st0 = loop.br.state_for_supervisor()
    loop.t += 0.02
    msg = loop.agv.state(loop.t)
    msg["agvPosition"]["mapId"] = "another_hall"
    _, why = loop.br.on_message("state", encode(msg), loop.t)
    assert why is not None and "map 'another_hall'" in why and "map_id" in why
    assert loop.br.state_for_supervisor() == st0


def test_the_simulated_agv_and_the_bridge_refuse_bad_options_with_exit_2(capsys):
    from agv_graph_control.cli.main import main

    for opts, said in ((["--deceleration", "-5"], "--deceleration -5"), (["--deceleration", "nan"], "nan is not in"),
                       (["--rate-hz", "1e9"], "rate_hz out of range"), (["--port", "70000"], "--port 70000"),
                       (["--max-speed", "0"], "max_speed out of range")):
        assert main(["vda5050", "agv", "--serial", "x", *opts, "--duration", "0.1"]) == 2
        assert said in capsys.readouterr().err
    assert main(["vda5050", "bridge", "--agv-ids", "x", "x"]) == 2
    assert "names x twice" in capsys.readouterr().err


def test_agv_run_refuses_a_vda5050_agv_setting_out_of_range_before_anything_starts(tmp_path):
    from agv_graph_control.cli.run import ConfigError, check_run, find_config

    text = find_config("circulating_vda5050").read_text()
    for value in ("-5.0", ".nan"):
        bad = tmp_path / "bad.yaml"
        bad.write_text(text.replace("    initial_position: 0.2\n", f"    initial_position: 0.2\n    deceleration: {value}\n", 1))
        with pytest.raises(ConfigError, match=r"node 'vda5050agv_x': parameter deceleration out of range"):
            check_run(bad)


def test_agv_run_refuses_a_string_where_a_list_of_strings_belongs(tmp_path):
    from agv_graph_control.cli.run import ConfigError, check_run, find_config

    text = find_config("pattern_demo").read_text()
    import yaml

    data = yaml.safe_load(text)
    data["scheduler"]["ros__parameters"]["jobs"] = "(x1)(y2)"
    bad = tmp_path / "jobs.yaml"
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"node 'scheduler': parameter jobs is a list of strings, got '\(x1\)\(y2\)': "
                                          r"write it as a list, jobs: \['\(x1\)\(y2\)'\]"):
        check_run(bad)


def test_an_agv_driven_by_hand_is_reported_where_it_is_and_starts_afresh_back_under_control():
    from agv_graph_control.vda5050.mapping import Point, xy

    loop = Loop("e1", 0.5)
    _, why, _ = loop.command(Motion("e1", 1.0))
    assert why is None
    for _ in range(5):
        loop.step()
    assert loop.agv.has_order
    loop.t += 0.05
    msg = loop.agv.state(loop.t)                 # MANUAL, pushed by hand onto e3 (its order unchanged)
    x, y = xy(G, Point("e3", 0.5))
    msg.update(operatingMode="MANUAL")
    msg["agvPosition"].update(x=x, y=y)
    _, why = loop.br.on_message("state", encode(msg), loop.t)
    assert why is None
    st, _ = loop.br.state_for_supervisor()
    assert (st.edge, round(float(st.position), 6)) == ("e3", 0.5)   # not where its order's nodes say
    # Back under control (the simulated AGV's own state again): the left-over order is cancelled and
    # nothing is forwarded until it holds none, as after a reconnection; then the true place again.
    got = loop.step()
    assert got is None and loop.br.resync
    for _ in range(50):
        got = loop.step()
        if got is not None:
            break
    assert got is not None and not loop.agv.has_order
    assert (got[0].edge, got[0].position) == (loop.agv.kin.edge, pytest.approx(loop.agv.kin.position))


def test_a_vertex_named_like_a_point_inside_an_edge_is_refused_and_topic_levels_are_checked(tmp_path, capsys):
    from agv_graph_control.cli.main import main

    path = tmp_path / "at.yaml"
    path.write_text('vertices: {"H": [0, 0], "b@2.5": [4, 0], "K": [0, 2]}\nedges: {b: [H, "b@2.5"], c: [H, K]}\n')
    g = load_graph(str(path))
    with pytest.raises(ValueError, match=r"vertex 'b@2.5' .* reads as a point inside an edge"):
        VdaVehicle("x", g, "acme", "x", DEC, map_id="at")
    with pytest.raises(ValueError, match=r"reads as a point inside an edge"):
        SimulatedAgv(g, "acme", "x", "b", 0.5, 1.0, DEC, "at")
    assert main(["vda5050", "agv", "--serial", "x", "--graph", str(path), "--edge", "b", "--position", "0.5"]) == 2
    assert "rename it" in capsys.readouterr().err
    for opts in (["--manufacturer", "a+b"], ["--serial-numbers", "S/1", "S2"], ["--interface", "u#"]):
        assert main(["vda5050", "bridge", *opts]) == 2
        assert "cannot be an MQTT topic level" in capsys.readouterr().err
