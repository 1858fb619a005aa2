"""A lifelong dispatcher's queue stays bounded: the oldest finished orders are forgotten, and counted.

Every order ever finished was kept: in the queue, in its file (written on every change) and in
each pass over the queue. At 20,000 orders the file was 5.1 MB and one save took 0.87 s (0.3 MB
and 35 ms at 1,000); a fleet that runs for days slowed down without end.
"""

from __future__ import annotations

import json

import pytest

from agv_graph_control.control.dispatch import ACTIVE, FINISHED, KEEP_FINISHED, OrderQueue
from agv_graph_control.fleet.layout import FleetLayout
from agv_graph_control.graph import load_graph

IDS = ["a0", "a1", "a2"]


@pytest.fixture(scope="module")
def layout():
    return FleetLayout(load_graph("warehouse"))


def _finish_all(q: OrderQueue, t: float, fail_every: int = 0) -> int:
    """Carry every assigned order through to done (every ``fail_every``-th cancelled); orders finished."""
    n = 0
    for o in list(q.orders.values()):
        if o.state != "assigned":
            continue
        n += 1
        if fail_every and int(o.order_id[1:]) % fail_every == 0:
            q.cancel(o.order_id, t)
            continue
        for ev in ("arrived", "picked", "done"):
            assert q.on_progress({"order": o.order_id, "agv": o.agv, "event": ev, "stage": "picking"}, t)
    return n


def test_finished_orders_beyond_keep_finished_are_forgotten_and_counted(layout, tmp_path):
    path = str(tmp_path / "queue.json")
    q = OrderQueue(layout, IDS, path, stream="random:3", in_flight=3, keep_finished=40)
    docked = {a: "dock1" for a in IDS}
    finished, t = 0, 0.0
    while finished < 500:
        t += 1.0
        q.assign(docked, t)
        finished += _finish_all(q, t, fail_every=7)
    kept = [o for o in q.orders.values() if o.state in FINISHED]
    assert len(kept) == 40 and len(q.orders) <= 40 + len(IDS)
    c = q.counts()
    assert c["done"] + c["failed"] == finished == q.generated
    assert q.forgotten["done"] + q.forgotten["failed"] == finished - 40 and q.forgotten["failed"] > 0
    # The latest to finish are the ones kept.
    last = max(int(o.order_id[1:]) for o in kept)
    assert {int(o.order_id[1:]) for o in kept} == set(range(last - 39, last + 1))
    snap = q.snapshot()
    assert snap["counts"] == c and snap["forgotten"] == q.forgotten
    # The file holds what is kept, and a restart counts the forgotten ones still.
    q.save()
    data = json.loads(open(path, encoding="utf-8").read())
    assert len(data["orders"]) == len(q.orders) and data["forgotten"] == q.forgotten
    r = OrderQueue(layout, IDS, path, stream="random:3", in_flight=3, keep_finished=40)
    assert r.counts() == c
    # A smaller keep_finished on restart forgets down to it (the oldest first).
    s = OrderQueue(layout, IDS, path, stream="random:3", in_flight=3, keep_finished=5)
    assert sum(o.state in FINISHED for o in s.orders.values()) == 5 and s.counts() == c
    assert {o.order_id for o in s.orders.values() if o.state in FINISHED} == {f"g{k}" for k in range(last - 4, last + 1)}
    # The automatic ids go on where they were: none is given twice.
    assert q.submit({"pick": "dock2", "drop": "dock3"}, t).order_id == "o1"
    q.assign(docked, t + 1.0)
    assert all(o.order_id not in {f"g{k}" for k in range(1, finished + 1)}
               for o in q.orders.values() if o.generated and o.state in ACTIVE + ("queued",))


def test_orders_failed_by_silent_agvs_can_be_forgotten_in_the_same_pass(layout):
    """check_agvs fails orders while the oldest finished ones are forgotten: no dict changed size."""
    q = OrderQueue(layout, IDS, stream="random:1", in_flight=3, keep_finished=1, agv_timeout=1.0)
    q.assign({a: "dock1" for a in IDS}, 0.0)
    assert q.check_agvs({a: 0.0 for a in IDS}, 10.0)
    assert q.counts()["failed"] == 3 and sum(o.state == "failed" for o in q.orders.values()) == 1


def test_the_stream_passes_a_users_run_of_g_ids_once(layout):
    """The stream's ids skip a user's g1..g500; the cursor walks past them once, not per order."""
    q = OrderQueue(layout, IDS, stream="random:2", in_flight=3)
    for k in range(1, 501):
        q.submit({"pick": "dock2", "drop": "dock3", "id": f"g{k}"}, 0.0)
    looked = []

    class Counting(dict):
        def __contains__(self, key):
            looked.append(key)
            return dict.__contains__(self, key)

    q.orders = Counting(q.orders)
    q.assign({}, 1.0)
    assert [o.order_id for o in q.orders.values() if o.generated] == ["g501", "g502", "g503"]
    assert len(looked) <= 500 + 3 + 3


def test_keep_finished_is_checked(layout):
    assert KEEP_FINISHED == 1000
    with pytest.raises(ValueError, match="keep_finished=-1.*0 or more.*1000"):
        OrderQueue(layout, IDS, keep_finished=-1)


@pytest.mark.parametrize("forgotten", ['[1]', '{"done": -1}', '{"done": "x"}'])
def test_a_queue_file_with_bad_forgotten_counts_is_refused_with_what_to_do(layout, tmp_path, forgotten):
    path = tmp_path / "queue.json"
    path.write_text('{"version": 1, "next_id": 1, "generated": 0, "forgotten": %s, "orders": []}' % forgotten)
    with pytest.raises(ValueError, match="unreadable.*move it away"):
        OrderQueue(layout, IDS, str(path))
