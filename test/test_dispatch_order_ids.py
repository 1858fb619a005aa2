"""Order ids of the fleet dispatcher: automatic ids never collide, bad ids and unknown keys are refused.

A user's order with id ``"o3"`` (the dispatcher's own scheme) made every later order without
an id refused ("order id 'o3' is already taken"): the automatic ids were ``o<count>``, blind to
the ids users had taken. And ids such as 3.5, NaN or an object, and unknown keys, were taken.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from agv_graph_control.control.dispatch import (CANCEL_KEYS, ORDER_KEYS, OrderQueue, OrderRefused,
                                                check_order_id, parse_order)
from agv_graph_control.fleet.layout import FleetLayout
from agv_graph_control.graph import load_graph

ORDER = {"pick": "r0_1e", "drop": "dock1"}


@pytest.fixture(scope="module")
def layout():
    return FleetLayout(load_graph("warehouse"))


# ---------------------------------------------------------------------- automatic ids
def test_a_user_id_of_the_automatic_scheme_blocks_no_later_order(layout):
    """The user's reproduction: o1 (automatic), "o3" (the user's), then four orders without an id."""
    q = OrderQueue(layout, ["a0", "a1"])
    assert q.submit(ORDER, 0.0).order_id == "o1"
    assert q.submit({**ORDER, "id": "o3"}, 1.0).order_id == "o3"
    ids = [q.submit(ORDER, 2.0 + k).order_id for k in range(4)]
    assert ids == ["o4", "o5", "o6", "o7"]   # o<orders so far + 1>, the taken skipped
    assert q.refused == 0 and len(q.orders) == 6


def test_automatic_ids_never_collide_whatever_the_users_send(layout):
    """Random interleavings of orders without an id and user ids of every kind (some taken
    again, some of the automatic schemes, integers): no order without an id is refused, no id is
    given twice, and a user id already known is the only refusal."""
    rng = np.random.default_rng(7)
    pool = [f"o{k}" for k in range(1, 15)] + [f"g{k}" for k in range(1, 5)] + list(range(1, 6)) + ["mine"]
    for trial in range(30):
        q = OrderQueue(layout, ["a0"], stream="random:1", in_flight=int(rng.integers(0, 4)))
        accepted = []
        for step in range(40):
            if step % 7 == 3:
                q.assign({}, float(step))   # the stream tops up its generated orders
                continue
            cid = None if rng.random() < 0.5 else pool[int(rng.integers(len(pool)))]
            known = cid is not None and str(cid) in q.orders
            data = dict(ORDER) if cid is None else {**ORDER, "id": cid}
            if known:
                with pytest.raises(OrderRefused, match="already taken"):
                    q.submit(data, float(step))
            else:
                o = q.submit(data, float(step))
                assert cid is None or o.order_id == str(cid)
                accepted.append(o.order_id)
        assert len(accepted) == len(set(accepted)), trial
        # Nothing overwritten: every order accepted is still the user's, every generated one is there.
        assert all(not q.orders[k].generated for k in accepted), trial
        assert len(q.orders) == len(accepted) + q.generated, trial


def test_the_stream_skips_user_ids_and_counts_only_its_own_orders(layout):
    """A user order "g1" was overwritten by the stream's g1 (lost) and counted as one of the
    stream's orders in flight."""
    q = OrderQueue(layout, ["a0", "a1"], stream="random:4", in_flight=2)
    mine = q.submit({"pick": "dock2", "drop": "dock3", "id": "g1"}, 0.0)
    q.assign({}, 1.0)
    assert q.orders["g1"] is mine and (mine.pick, mine.drop) == ("dock2", "dock3")
    generated = [o for o in q.orders.values() if o.generated]
    assert [o.order_id for o in generated] == ["g2", "g3"] and q.generated == 2
    # The stream's draws are those of a queue without the user's order (only the ids moved).
    ref = OrderQueue(layout, ["a0", "a1"], stream="random:4", in_flight=2)
    ref.assign({}, 1.0)
    assert [(o.pick, o.drop) for o in generated] == [(o.pick, o.drop) for o in ref.orders.values()]


def test_a_restart_keeps_the_ids_free_of_collisions(layout, tmp_path):
    path = str(tmp_path / "queue.json")
    q = OrderQueue(layout, ["a0"], path, stream="random:2", in_flight=1)
    q.submit({**ORDER, "id": "o2"}, 0.0)
    q.submit({**ORDER, "id": "g2"}, 0.0)
    q.assign({}, 0.0)
    q.save()
    r = OrderQueue(layout, ["a0"], path, stream="random:2", in_flight=1)
    assert r.resumed and {k: o.generated for k, o in r.orders.items()} == {"o2": False, "g2": False, "g1": True}
    assert r.submit(ORDER, 1.0).order_id == "o3"
    r.orders["g1"].set("done", 2.0)
    r.assign({}, 2.0)
    assert [k for k, o in r.orders.items() if o.generated] == ["g1", "g3"]


def test_a_queue_file_of_before_the_generated_flag_still_loads(layout, tmp_path):
    path = tmp_path / "old.json"
    old = {"version": 1, "next_id": 2, "generated": 1, "orders": [
        {"order_id": "o1", "pick": "r0_1e", "drop": "dock1", "state": "queued", "agv": None, "reason": None,
         "submitted": 0.0, "history": [["queued", 0.0]]},
        {"order_id": "g1", "pick": "dock2", "drop": "dock3", "state": "queued", "agv": None, "reason": None,
         "submitted": 0.0, "history": [["queued", 0.0]]}]}
    path.write_text(json.dumps(old))
    q = OrderQueue(layout, ["a0"], str(path), stream="random:2", in_flight=1)
    assert {k: o.generated for k, o in q.orders.items()} == {"o1": False, "g1": True}
    assert not q.assign({}, 1.0)   # g1 is the stream's order in flight: nothing more generated


# ---------------------------------------------------------------------- validation
@pytest.mark.parametrize("text", ['3.5', 'NaN', 'Infinity', '{"a": 1}', '[1]', 'true', '""', '"  "'])
def test_ids_that_are_not_ids_are_refused_with_what_would_be_right(layout, text):
    q = OrderQueue(layout, ["a0"])
    with pytest.raises(OrderRefused, match="is not an order id") as err:
        q.submit(f'{{"pick": "r0_1e", "drop": "dock1", "id": {text}}}', 0.0)
    assert 'non-empty string (e.g. "o7") or an integer' in str(err.value)
    assert "leave \"id\" out" in str(err.value)
    assert q.orders == {} and q.refused == 1
    assert q.submit(ORDER, 1.0).order_id == "o1"   # the queue goes on


@pytest.mark.parametrize("text", ['"a\\nb"', '"tab\\there"', '"\\u0007"'])
def test_ids_with_control_characters_are_refused(layout, text):
    """A newline in an id broke the dispatcher's log lines (the id is echoed everywhere)."""
    q = OrderQueue(layout, ["a0"])
    with pytest.raises(OrderRefused, match="holds control characters"):
        q.submit(f'{{"pick": "r0_1e", "drop": "dock1", "id": {text}}}', 0.0)
    assert q.submit({**ORDER, "id": "ünï-code"}, 1.0).order_id == "ünï-code"   # letters of any script


@pytest.mark.parametrize("pick, words", [("null", "null is not a station name"), ('["d1"]', '["d1"] is not a station'),
                                          ("true", "true is not a station name"), ("1.5", "1.5 is not a station")])
def test_a_station_that_is_no_name_is_refused_naming_the_value(layout, pick, words):
    q = OrderQueue(layout, ["a0"])
    with pytest.raises(OrderRefused, match=rf"pick: {re.escape(words)}.*give the name of a station as a string"):
        q.submit(f'{{"pick": {pick}, "drop": "dock1"}}', 0.0)


@pytest.mark.parametrize("text", ['NaN', '{"a": 1}', '[1]', 'true', '""', '"' + "r" * 201 + '"'])
def test_request_ids_that_are_not_ids_are_refused(layout, text):
    """The reply echoes the request id, so that the requester can match it: one it cannot echo
    (an object, NaN, too long) would leave an order queued that nobody knows is theirs."""
    q = OrderQueue(layout, ["a0"])
    with pytest.raises(OrderRefused, match="request_id"):
        q.submit(f'{{"pick": "r0_1e", "drop": "dock1", "request_id": {text}}}', 0.0)
    with pytest.raises(OrderRefused, match="request_id"):
        q.request(json.loads(f'{{"cancel": "o1", "request_id": {text}}}'), 0.0)
    assert q.orders == {}


def test_unknown_keys_are_refused_listing_the_known_ones(layout):
    with pytest.raises(OrderRefused, match='unknown key.*"extra"') as err:
        parse_order({**ORDER, "extra": 1}, layout)
    assert all(f'"{k}"' in str(err.value) for k in ORDER_KEYS)
    with pytest.raises(OrderRefused, match='"pickup"'):
        parse_order({**ORDER, "pickup": "r0_1e"}, layout)


def test_the_documented_order_forms_still_work(layout):
    """docs/ros.md: {"pick", "drop", "id": optional}, the JSON text, a "request_id"; integer ids."""
    assert parse_order(ORDER, layout) == ("r0_1e", "dock1", None)
    assert parse_order(json.dumps({**ORDER, "id": "mine"}), layout) == ("r0_1e", "dock1", "mine")
    assert parse_order({**ORDER, "id": 7, "request_id": "r1"}, layout) == ("r0_1e", "dock1", "7")
    assert parse_order({**ORDER, "id": None}, layout)[2] is None
    assert check_order_id(-3) == "-3" and check_order_id("o 1") == "o 1"
    q = OrderQueue(layout, ["a0"])
    assert q.request({**ORDER, "id": 7, "request_id": 1}, 0.0).order_id == "7"
    with pytest.raises(OrderRefused, match="already taken"):
        q.request({**ORDER, "id": "7"}, 0.0)


def test_cancels_are_checked_as_orders_are(layout):
    q = OrderQueue(layout, ["a0"])
    q.submit({**ORDER, "id": 1}, 0.0)
    q.submit(ORDER, 0.0)
    with pytest.raises(OrderRefused, match='unknown key.*"extra"') as err:
        q.request({"cancel": "o2", "extra": True}, 1.0)
    assert all(f'"{k}"' in str(err.value) for k in CANCEL_KEYS)
    for bad in (3.5, float("nan"), {"a": 1}, ""):
        with pytest.raises(OrderRefused, match="is not an order id"):
            q.request({"cancel": bad}, 1.0)
    with pytest.raises(OrderRefused, match="give the id"):
        q.request({"cancel": None}, 1.0)
    assert [o.state for o in q.orders.values()] == ["queued", "queued"]
    assert q.request({"cancel": 1, "request_id": "c"}, 2.0).state == "failed"
    assert q.request({"cancel": "o2"}, 2.0).reason == "cancelled by request"


# ---------------------------------------------------------------------- the node
def test_the_dispatcher_node_replies_to_bad_orders_and_loses_none(ros_env):
    """One message with good and bad orders: every reply is within the schema and strict JSON
    (a NaN id was echoed as NaN, an object id as an object), the good orders are all queued."""
    import rclpy
    from rclpy.parameter import Parameter
    from std_msgs.msg import String

    from agv_graph_control.control.payloads import ORDER_REPLY
    from agv_graph_control.nodes.dispatcher import DispatcherNode

    def strict(text):
        return json.loads(text, parse_constant=lambda c: pytest.fail(f"not strict JSON: {c} in {text}"))

    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx)
    node = None
    try:
        node = DispatcherNode(context=ctx, parameter_overrides=[
            Parameter("agv_ids", value=["a0", "a1"]), Parameter("graph", value="warehouse")])
        replies = []
        node.reply_pub.publish = lambda m: replies.append(strict(m.data))
        node.on_orders(String(data='{"pick": "r0_1e", "drop": "dock1", "id": "o3"}'))
        node.on_orders(String(data='[{"pick": "r0_1e", "drop": "dock1", "id": NaN, "request_id": NaN}, '
                                   '{"pick": "r0_1e", "drop": "dock1", "id": {"a": 1}, "request_id": "b"}, '
                                   '{"pick": "r0_1e", "drop": "dock1", "id": 3.5, "request_id": 2}, '
                                   '{"pick": "r0_1e", "drop": "dock1", "extra": 1}, '
                                   '{"cancel": {"a": 1}}, '
                                   '{"pick": "r0_1e", "drop": "dock1"}, {"pick": "r0_1e", "drop": "dock1"}]'))
        node.on_orders(String(data='{"pick": "r0_1e", "drop": "dock1", "request_id": "last"}'))
        assert all(ORDER_REPLY.problems(r) == [] for r in replies), replies
        assert [r["accepted"] for r in replies] == [True] + [False] * 5 + [True] * 3
        assert [r["order"] for r in replies] == ["o3", None, None, 3.5, None, None, "o2", "o4", "o5"]
        assert [r["request_id"] for r in replies] == [None, None, "b", 2, None, None, None, None, "last"]
        assert "request_id NaN is not a request id" in replies[1]["reason"]   # its requester could not match it
        assert all("not an order id" in r["reason"] for r in replies[2:4] + replies[5:6])
        assert '"extra"' in replies[4]["reason"]
        assert sorted(node.queue.orders) == ["o2", "o3", "o4", "o5"] and node.queue.refused == 4
        # Bounded work per message: a huge message is refused unread, a huge id is refused and
        # neither is echoed back whole.
        from agv_graph_control.control.dispatch import MAX_ID_CHARS, MAX_MESSAGE_CHARS

        replies.clear()
        node.on_orders(String(data='{"pick": "r0_1e", "drop": "dock1", "id": "' + "z" * MAX_MESSAGE_CHARS + '"}'))
        node.on_orders(String(data='{"pick": "r0_1e", "drop": "dock1", "id": "' + "z" * (MAX_ID_CHARS + 1) + '"}'))
        assert [r["accepted"] for r in replies] == [False, False]
        assert "refused unread" in replies[0]["reason"] and f"at most {MAX_ID_CHARS}" in replies[1]["reason"]
        assert all(len(json.dumps(r)) < MAX_ID_CHARS + 1000 for r in replies) and replies[1]["order"] is None
        assert sorted(node.queue.orders) == ["o2", "o3", "o4", "o5"]
        # An empty list is answered too: a request-reply client waited for a reply that never came.
        replies.clear()
        node.on_orders(String(data="[]"))
        assert [r["accepted"] for r in replies] == [False] and "an empty list" in replies[0]["reason"]
        # Brackets nested too deep for the JSON reader (a RecursionError, not a ValueError), and an
        # integer id as long as the cap allows text: refused, the node keeps running.
        replies.clear()
        for deep in ("[" * 3000, '{"a":' * 3000):
            node.on_orders(String(data=deep))
            node.on_progress(String(data=deep))
            node.on_traffic(String(data=deep))
        node.on_traffic(String(data='{"started": true, "agvs": [1, 2]}'))
        node.on_orders(String(data='{"pick": "r0_1e", "drop": "dock1", "id": ' + "9" * (MAX_ID_CHARS + 1) + "}"))
        assert [r["accepted"] for r in replies] == [False, False, False]
        assert "not JSON" in replies[0]["reason"] and f"at most {MAX_ID_CHARS}" in replies[2]["reason"]
        assert replies[2]["order"] is None and sorted(node.queue.orders) == ["o2", "o3", "o4", "o5"]
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)
