"""The ROS fleet's pure core: the live fleet controller over simulated vehicles, the order queue."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agv_graph_control.control.dispatch import OrderQueue, OrderRefused, check_service, parse_order
from agv_graph_control.control.fleet_live import LiveFleet, live_settings
from agv_graph_control.control.kinematics import VehicleKinematics
from agv_graph_control.control.stamped_state import SeparationWatch, StampedState
from agv_graph_control.fleet.layout import FleetLayout, LayoutError
from agv_graph_control.fleet.simulator import docked_positions, start_stations
from agv_graph_control.graph import load_graph


def run_live(agvs=6, duration=120.0, delay=0.03, vehicle_dt=0.05, seed=0, order_seed=1, stall=None,
             method="field", silent=None, seen=None, crashed=(), service=True, **live):
    """LiveFleet driving `VehicleKinematics` vehicles with commands delayed by ``delay`` s.

    ``stall``: (start, length) of a stall of the supervisor (no control step at all).
    ``silent``: (agv id, start, length): that vehicle's states are not heard meanwhile (it drives
    on what it holds). ``seen``: a list that gets (t, whether the field method has blocked edges,
    i.e. sees an AGV out of service) per step. ``crashed``: (start, agv ids): those vehicles stop
    where they are at ``start`` and are never heard again (a vehicle process killed for good).
    ``service``: the queue is given what the fleet can still serve (`LiveFleet.service`), as the
    dispatcher is by the traffic status.
    Returns (done events, least separation, fleet, queue).
    """
    g = load_graph("warehouse")
    ids = [f"a{i}" for i in range(agvs)]
    fleet = LiveFleet(g, ids, live_settings(method=method, **live))
    lay = fleet.layout
    edge, dist = docked_positions(lay, start_stations(lay, agvs, seed))
    veh = {a: VehicleKinematics(g, lay.edge_names[edge[k]], float(dist[k]), 1.0) for k, a in enumerate(ids)}
    queue = OrderQueue(lay, ids, stream=f"random:{order_seed}", in_flight=agvs)
    t = 1000.0
    watch = SeparationWatch(g)
    states = {a: (StampedState(a, v.edge, v.position, 0.0, t), 0.0) for a, v in veh.items()}
    fleet.start(t, states)
    pending, done = [], []
    per_step = int(round(0.1 / vehicle_dt))
    for step in range(int(duration / vehicle_dt)):
        t = round(t + vehicle_dt, 6)
        for a, v in veh.items():
            if crashed and a in crashed[1] and t - 1000.0 >= crashed[0]:
                continue   # stands where it stopped, and says nothing
            v.follow(vehicle_dt, 2.0, v.authority_valid(t))
            if silent and a == silent[0] and silent[1] <= t - 1000.0 < silent[1] + silent[2]:
                watch.add(StampedState(a, v.edge, v.position, v.velocity, t))
                continue
            states[a] = (StampedState(a, v.edge, v.position, v.velocity, t), v.held_stamp)
            watch.add(states[a][0])
        for td, gr in [p for p in pending if p[0] <= t]:
            veh[gr.agv_id].offer(gr.authority, gr.speeds, t, 2.0)
        pending = [p for p in pending if p[0] > t]
        if stall and stall[0] <= t - 1000.0 < stall[0] + stall[1]:
            continue
        if step % per_step == 0:
            stations = {a: fleet.agv_status(k)["station"] if fleet.order_of(a) is None else None
                        for k, a in enumerate(ids)}
            queue.check_agvs({a: states[a][0].stamp for a in ids}, t)
            # As the dispatcher reads it: through the JSON of the traffic status.
            svc = check_service(json.loads(json.dumps(fleet.service()))) if service else None
            queue.assign(stations, t, svc)
            for a, o in queue.assignments().items():
                if o is not None:
                    fleet.assign(a, o["order"], o["pick"], o["drop"], o["stage"])
                else:
                    fleet.assign(a, None)
            res = fleet.step(t, states)
            if seen is not None:
                seen.append((t - 1000.0, fleet.method._blocked is not None))
            pending += [(t + delay, gr) for gr in res.grants]
            for ev in res.events:
                queue.on_progress(ev, t)
                if ev["event"] == "done":
                    done.append(ev)
    return done, watch.least, fleet, queue


def test_live_fleet_completes_orders_and_keeps_the_separation_with_delayed_commands():
    done, least, fleet, queue = run_live(agvs=6, duration=150.0, delay=0.03)
    assert len(done) >= 3
    assert least >= fleet.settings.min_separation - 1e-9
    # The queue saw every order through its states, in order, on the AGV that did it.
    finished = [o for o in queue.orders.values() if o.state == "done"]
    assert len(finished) == len(done)
    for o in finished:
        assert [s for s, _ in o.history] == ["queued", "assigned", "picking", "carrying", "done"]
    assert {(e["order"], e["agv"]) for e in done} == {(o.order_id, o.agv) for o in finished}
    # The events are /fleet/progress messages: each as control.payloads declares it.
    from agv_graph_control.control.payloads import PROGRESS

    assert all(PROGRESS.problems(e) == [] and set(e) == {f.name for f in PROGRESS.fields} for e in done)


@pytest.mark.parametrize("method", ["pibt", "prioritized", "zones"])
def test_every_method_runs_live_on_vehicles_that_stop_a_little_late(method):
    """Over ROS the hold-based peers froze the whole fleet within seconds (0 orders in 120 s, at the
    authorities' floor): a vehicle stops a little past where its budget ended, since its state was
    old by then, and their executor, which took a node as reached only within 1e-6 m, lost it."""
    done, least, fleet, queue = run_live(agvs=8, duration=120.0, delay=0.03, method=method)
    assert len(done) >= 4, (method, fleet.statistics())
    assert least >= fleet.settings.min_separation - 1e-9
    assert fleet.statistics().get("hold_violations", 0) == 0


def test_a_vehicle_gone_silent_is_out_of_service_for_the_method_until_it_is_heard_again():
    # a0 is not heard from 20 s to 45 s: it stops within its authority; after
    # out_of_service_after the method routes around it (its edges blocked), and once it is heard
    # again it is in service and the fleet goes on.
    seen = []
    done, least, fleet, _ = run_live(agvs=6, duration=90.0, silent=("a0", 20.0, 25.0), seen=seen)
    assert least >= fleet.settings.min_separation - 1e-9
    after = fleet.settings.out_of_service_after
    out = [t for t, blocked in seen if blocked]
    assert out and min(out) == pytest.approx(20.0 + after, abs=0.2) and max(out) < 45.0
    assert not any(blocked for t, blocked in seen if t < 20.0 + after - 0.2 or t > 45.2)
    assert len(done) >= 2
    # With regions the marking is off (each region would judge the silence from its own states).
    seen = []
    done, least, fleet, _ = run_live(agvs=6, duration=50.0, silent=("a0", 20.0, 25.0), seen=seen,
                                     out_of_service=False)
    assert least >= fleet.settings.min_separation - 1e-9 and not any(blocked for _, blocked in seen)


def test_the_fleet_goes_on_serving_what_it_can_while_vehicles_are_out_of_service_for_good():
    """Four of eight vehicles killed for good (helper, session 22, over ROS with 1 and 3 regions
    alike; and in the simulator): the four others stood still from then on, for 150 s and more,
    their orders' stations held by the dead AGVs or cut off by them. The dispatcher now gives an
    AGV only an order it can serve and takes back the order of one that waits docked for a leg it
    cannot serve; the orders it cannot serve stay queued, none is lost."""
    dead = ("a0", "a1", "a2", "a3")
    runs = {}
    for service in (False, True):
        done, least, fleet, queue = run_live(agvs=8, duration=400.0, crashed=(50.0, dead), service=service)
        assert least >= fleet.settings.min_separation - 1e-9
        after = [e for e in done if float(e["t"]) > 50.0 + 30.0 and e["agv"] not in dead]
        runs[service] = (len(after), queue)
    assert runs[True][0] >= 2 * max(runs[False][0], 1), {k: v[0] for k, v in runs.items()}
    queue = runs[True][1]
    # Nothing lost: every order is queued, under way, done or failed (the dead AGVs' own, with the reason).
    states = [o.state for o in queue.orders.values()]
    assert set(states) <= {"queued", "assigned", "picking", "carrying", "done", "failed"}
    assert len(queue.orders) == queue.generated and not any(queue.forgotten.values())   # none vanished
    failed = [o for o in queue.orders.values() if o.state == "failed"]
    assert failed and all(o.agv in dead and "silent" in o.reason for o in failed)
    put_back = [o for o in queue.orders.values() if any(r == "queued" for r, _ in o.history[1:])]
    assert all(o.reason and o.reason.startswith("put back") for o in put_back if o.state == "queued")


def test_the_order_queue_gives_only_orders_that_can_be_served(layout):
    st = list(layout.station_names)
    q = OrderQueue(layout, ["a", "b"])
    for pick, drop in ((st[0], st[1]), (st[2], st[3]), (st[4], st[5])):
        q.submit({"pick": pick, "drop": drop}, 0.0)
    groups = {s: 0 for s in st}
    groups[st[2]] = 7   # cut off
    service = check_service({"held": [st[4]], "groups": groups, "waiting": []})
    assert q.assign({"a": st[10], "b": st[11]}, 1.0, service)
    given = {o.pick: o.agv for o in q.orders.values() if o.state == "assigned"}
    assert set(given) == {st[0]}   # the cut-off pick and the held one stay queued
    # b was given nothing it can serve; an AGV in a group of its own gets nothing.
    assert not q.assign({"b": st[2]}, 2.0, check_service({"held": [], "groups": groups, "waiting": []}))
    # The AGV that waits docked for a leg it cannot serve gets its order taken back.
    a_order = next(o for o in q.orders.values() if o.state == "assigned")
    assert q.assign({}, 3.0, check_service({"held": [], "groups": {s: 0 for s in st}, "waiting": [a_order.agv]}))
    assert a_order.state in ("queued", "assigned") and a_order.history[-2][0] in ("queued", "assigned")
    assert any(r == "queued" for r, _ in a_order.history[1:])
    # Without the traffic supervisor's word (null, malformed), every order counts as servable.
    for bad in (None, [], {"held": "x", "groups": {}, "waiting": []}, {"held": [], "groups": {"a": 1.5}, "waiting": []}):
        assert check_service(bad) is None


@pytest.mark.slow
def test_a_stalled_supervisor_stops_the_fleet_within_its_authorities():
    # The supervisor sends nothing for 5 s in mid-run: the vehicles stop on their
    # authorities (no separation below the floor), and the fleet carries on afterwards.
    done, least, fleet, _ = run_live(agvs=6, duration=120.0, delay=0.2, stall=(40.0, 5.0))
    assert least >= fleet.settings.min_separation - 1e-9
    assert len(done) >= 1


def test_the_fleet_refuses_what_the_layout_refuses():
    g = load_graph("warehouse")
    with pytest.raises(LayoutError, match="stations"):
        LiveFleet(g, [f"a{i}" for i in range(60)], live_settings())
    with pytest.raises(ValueError, match="min_separation"):
        live_settings(min_separation=2.0)


def test_start_needs_every_agv_docked_at_its_own_station():
    g = load_graph("warehouse")
    fleet = LiveFleet(g, ["a0", "a1"], live_settings())
    assert "waiting for the states of a1" in fleet.start_refusal(
        {"a0": (StampedState("a0", "spur0_1e", 2.5, 0.0, 1.0), 0.0)})
    mid = {"a0": (StampedState("a0", "spur0_1e", 1.0, 0.0, 1.0), 0.0),
           "a1": (StampedState("a1", "spur0_1w", 2.5, 0.0, 1.0), 0.0)}
    assert "not docked at a station" in fleet.start_refusal(mid)
    # The traffic node reports statistics on a timer, also while it waits to start.
    assert fleet.statistics() == {}


# ---------------------------------------------------------------------- the order queue
@pytest.fixture(scope="module")
def layout():
    return FleetLayout(load_graph("warehouse"))


def test_impossible_orders_are_refused_with_the_reason(layout):
    with pytest.raises(OrderRefused, match="not JSON"):
        parse_order("{pick", layout)
    with pytest.raises(OrderRefused, match="pick"):
        parse_order({"drop": "dock0"}, layout)
    with pytest.raises(OrderRefused, match="nowhere"):
        parse_order({"pick": "nowhere", "drop": "dock0"}, layout)
    with pytest.raises(OrderRefused, match="same station"):
        parse_order({"pick": "dock0", "drop": "dock0"}, layout)
    assert parse_order({"pick": "dock0", "drop": "r0_1e", "id": 7}, layout) == ("dock0", "r0_1e", "7")


def test_queue_states_assignment_and_a_restart_that_loses_nothing(layout, tmp_path):
    path = str(tmp_path / "queue.json")
    q = OrderQueue(layout, ["a0", "a1"], path)
    o1 = q.submit(json.dumps({"pick": "r0_1e", "drop": "dock0"}), 1.0)
    o2 = q.submit({"pick": "r5_4w", "drop": "dock5", "id": "mine"}, 1.0)
    with pytest.raises(OrderRefused, match="already taken"):
        q.submit({"pick": "r5_4w", "drop": "dock5", "id": "mine"}, 1.0)
    # a0 docked next to r0_1e, a1 next to r5_4w: the assignment follows the distances.
    assert q.assign({"a0": "r0_1w", "a1": "r5_4e"}, 2.0)
    assert (o1.agv, o2.agv) == ("a0", "a1")
    assert q.assignments()["a0"] == {"order": o1.order_id, "pick": "r0_1e", "drop": "dock0",
                                     "stage": "to_pick"}
    assert q.on_progress({"agv": "a0", "order": o1.order_id, "event": "arrived", "stage": "picking"}, 3.0)
    assert q.on_progress({"agv": "a0", "order": o1.order_id, "event": "picked"}, 4.0)
    assert not q.on_progress({"agv": "a1", "order": o1.order_id, "event": "done"}, 4.5)  # not its AGV
    assert q.assignments()["a0"]["stage"] == "to_drop"
    q.cancel("mine", 5.0)
    q.save()
    # A restart: the same orders, states and histories.
    r = OrderQueue(layout, ["a0", "a1"], path)
    assert r.resumed
    assert {k: (o.state, o.agv, o.reason, o.history) for k, o in r.orders.items()} == \
        {k: (o.state, o.agv, o.reason, o.history) for k, o in q.orders.items()}
    assert r.orders["mine"].state == "failed" and r.orders["mine"].reason == "cancelled by request"
    assert r.on_progress({"agv": "a0", "order": o1.order_id, "event": "done"}, 6.0)
    assert r.orders[o1.order_id].state == "done"
    assert r.submit({"pick": "dock1", "drop": "dock2"}, 7.0).order_id == "o3"


def test_silent_agvs_fail_their_orders_with_the_reason(layout):
    q = OrderQueue(layout, ["a0"], agv_timeout=10.0)
    o = q.submit({"pick": "dock1", "drop": "dock2"}, 0.0)
    q.assign({"a0": "dock0"}, 0.0)
    assert not q.check_agvs({"a0": 0.0}, 5.0)
    assert q.check_agvs({"a0": 0.0}, 11.0)
    assert o.state == "failed" and "silent" in o.reason


def test_a_silent_agv_is_given_no_order_until_it_is_heard_again(layout):
    """It used to be given the next one, which then failed: orders lost while live AGVs stood idle."""
    q = OrderQueue(layout, ["a0", "a1"], agv_timeout=5.0)
    q.check_agvs({"a0": 0.0, "a1": 14.0}, 15.0)          # a0 silent for 15 s, a1 heard just now
    o = q.submit({"pick": "dock1", "drop": "dock2"}, 15.0)
    q.assign({"a0": "dock0", "a1": "dock3"}, 15.0)
    assert o.agv == "a1" and o.state == "assigned"
    o2 = q.submit({"pick": "dock2", "drop": "dock4"}, 15.5)
    q.check_agvs({"a0": 0.0, "a1": 15.5}, 15.5)
    q.assign({"a0": "dock0", "a1": None}, 15.5)            # a1 busy, a0 still silent: o2 waits
    assert o2.state == "queued"
    q.check_agvs({"a0": 16.0, "a1": 16.0}, 16.0)           # a0 heard again
    q.assign({"a0": "dock0", "a1": None}, 16.0)
    assert o2.agv == "a0" and o2.state == "assigned"


def test_the_order_stream_replays_after_a_restart(layout, tmp_path):
    path = str(tmp_path / "q.json")
    q = OrderQueue(layout, ["a0", "a1"], path, stream="random:4", in_flight=2)
    q.assign({}, 0.0)
    first = [(o.pick, o.drop) for o in q.orders.values()]
    for o in list(q.orders.values()):
        o.set("done", 1.0)
    q.assign({}, 1.0)
    q.save()
    r = OrderQueue(layout, ["a0", "a1"], path, stream="random:4", in_flight=2)
    for o in list(r.orders.values()):
        o.set("done", 2.0)
    r.assign({}, 2.0)
    ref = OrderQueue(layout, ["a0", "a1"], stream="random:4", in_flight=6)
    ref.assign({}, 0.0)
    assert [(o.pick, o.drop) for o in r.orders.values()] == [(o.pick, o.drop) for o in ref.orders.values()]
    assert [(o.pick, o.drop) for o in r.orders.values()][:2] == first
    assert np.all([o.order_id.startswith("g") for o in r.orders.values()])


# ---------------------------------------------------------------------- regions
@pytest.mark.parametrize("name, k", [("warehouse", 1), ("warehouse", 3), ("warehouse", 5), ("loop_spurs", 2)])
def test_regions_partition_every_vertex_and_edge_into_connected_regions(name, k):
    from agv_graph_control.control.regions import partition

    lay = FleetLayout(load_graph(name))
    p = partition(lay, k)
    assert p.k == k and np.all(p.vertex_region >= 0)
    assert sorted(set(p.vertex_region.tolist())) == list(range(k))
    for r in range(k):
        verts = set(np.flatnonzero(p.vertex_region == r).tolist())
        # Connected through its own edges (an edge belongs to its tail's region).
        inner = [(int(a), int(b)) for a, b, er in zip(lay.tail, lay.head, p.edge_region)
                 if er == r and a in verts and b in verts]
        seen, todo = {int(p.seeds[r])}, [int(p.seeds[r])]
        while todo:
            u = todo.pop()
            for a, b in inner:
                for x, y in ((a, b), (b, a)):
                    if x == u and y not in seen:
                        seen.add(y)
                        todo.append(y)
        assert seen == verts, (r, verts - seen)
    assert (p.border.sum() == 0) == (k == 1)
    with pytest.raises(ValueError, match="regions"):
        partition(lay, 10 ** 4)


# ---------------------------------------------------------------------- hand-over between regions
@pytest.mark.parametrize("seed", range(6))
def test_handover_never_two_commanders_and_always_one_owner_under_loss(seed):
    from agv_graph_control.control.handover import RegionSide, owner

    rng = np.random.default_rng(seed)
    dt, validity = 0.1, 0.5
    sides = {"A": RegionSide("A", validity), "B": RegionSide("B", validity)}
    sides["A"].take_initial("x")
    wire = []  # (deliver at step, to, message)
    handovers = [(5, "A", "B"), (150, "B", "A"), (300, "A", "B")]
    abort_at = 8 if seed == 0 else None  # seed 0: A takes its first offer back before any accept
    commanded = {"A": 0, "B": 0}
    first_b = []
    for step in range(500):
        t = step * dt
        for at, frm, to in handovers:
            if step == at and sides[frm].owns("x") and "x" not in sides[frm].offering:
                sides[frm].offer("x", to)
        if step == abort_at and "x" in sides["A"].offering:
            m = sides["A"].abort("x")
            wire.append((step + 1, "B", m))
        for name, s in sides.items():
            for to, m in s.outbox(t):
                wire.append((step + int(rng.integers(0, 4)), to, m))
        due = [w for w in wire if w[0] <= step]
        wire = [w for w in wire if w[0] > step]
        rng.shuffle(due)
        for _, to, m in due:
            if rng.random() < 0.4:
                continue  # lost
            copies = 2 if rng.random() < 0.2 else 1
            for _ in range(copies):
                for back_to, answer in sides[to].receive(m, t):
                    wire.append((step + int(rng.integers(0, 4)), back_to, answer))
        now = [n for n, s in sides.items() if s.commands("x", t)]
        assert len(now) <= 1, (step, now)
        for n in now:
            sides[n].note_command("x", t)
            commanded[n] += 1
            if n == "B" and not first_b:
                first_b.append(step)
        assert owner("x", sides.values()) in ("A", "B")
        # A supervisor that commands is the owner (the token holder).
        for n in now:
            assert owner("x", sides.values()) == n
    # Every hand-over completed: A -> B -> A -> B (seed 0: the first one aborted, then A -> B).
    assert owner("x", sides.values()) == "B" and sides["B"].commands("x", 500 * dt)
    assert commanded["A"] > 0 and commanded["B"] > 0
    assert len(first_b) == 1 and first_b[0] >= (300 if abort_at else 5)
