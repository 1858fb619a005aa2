"""The fleet controller's replica (`fleet.replica`, `LiveFleet.snapshot` / `restore`): validated JSON,
never a pickle. A restored copy continues exactly as the original; hostile or broken replicas are
refused whole, naming the field, and leave the controller as it was."""

from __future__ import annotations

import base64
import json
import pickle

import numpy as np
import pytest

from agv_graph_control.control.dispatch import OrderQueue
from agv_graph_control.control.fleet_live import LiveFleet, live_settings
from agv_graph_control.control.kinematics import VehicleKinematics
from agv_graph_control.control.stamped_state import StampedState, tables
from agv_graph_control.fleet import replica
from agv_graph_control.fleet.layout import FleetLayout
from agv_graph_control.fleet.simulator import docked_positions, start_stations
from agv_graph_control.graph import load_graph

SETTINGS = dict(max_speed=2.0, max_acceleration=1.0, deceleration=4.0, dwell=1.0)


class LiveRun:
    """A live fleet controller over simulated vehicles (commands delivered the next tick)."""

    def __init__(self, agvs=6, seed=0, method="field", staging=True):
        self.g = load_graph("warehouse")
        self.ids = [f"a{i}" for i in range(agvs)]
        self.settings = live_settings(method=method, staging=staging, **SETTINGS)
        self.lay = FleetLayout(self.g)
        edge, dist = docked_positions(self.lay, start_stations(self.lay, agvs, seed))
        self.veh = {a: VehicleKinematics(self.g, self.lay.edge_names[edge[k]], float(dist[k]), 2.0)
                    for k, a in enumerate(self.ids)}
        self.t = 1000.0
        self.fleet = LiveFleet(self.g, self.ids, self.settings)
        self.fleet.start(self.t, self.states())
        self.queue = OrderQueue(self.lay, self.ids, stream="random:3", in_flight=agvs)
        self.tab = tables(self.g)
        self.least = np.inf   # least distance of two vehicles at any 0.05 s of `advance`

    def states(self):
        return {a: (StampedState(a, v.edge, v.position, v.velocity, self.t), v.held_stamp) for a, v in self.veh.items()}

    def assign(self, fleet):
        for a, o in self.queue.assignments().items():
            if o is not None:
                fleet.assign(a, o["order"], o["pick"], o["drop"], o["stage"])

    def advance(self):
        """0.1 s of the world: the vehicles move (``least`` kept over every 0.05 s) and the queue
        assigns the AGVs idle at stations; returns the states the fleets step on."""
        for _ in range(2):
            self.t = round(self.t + 0.05, 6)
            for v in self.veh.values():
                v.follow(0.05, 4.0, v.authority_valid(self.t))
            vs = list(self.veh.values())
            self.least = min([self.least] + [self.tab.distance(p.edge, p.position, q.edge, q.position)
                                             for i, p in enumerate(vs) for q in vs[i + 1:]])
        states = self.states()
        stations = {a: self.fleet.agv_status(k)["station"] if self.fleet.order_of(a) is None else None
                    for k, a in enumerate(self.ids)}
        self.queue.assign(stations, self.t)
        return states

    def drive(self, res):
        """The driving fleet's step acts on the world: its grants go to the vehicles, its events to
        the queue."""
        for g in res.grants:
            self.veh[g.agv_id].offer(g.authority, g.speeds, self.t, 4.0)
        for ev in res.events:
            self.queue.on_progress(ev, self.t)

    def tick(self, fleets):
        """0.1 s: the vehicles move, every fleet steps on the same states; the first one's grants
        and events drive the world. Returns each fleet's (agv, authority route) list."""
        states = self.advance()
        out = []
        for k, fleet in enumerate(fleets):
            self.assign(fleet)
            res = fleet.step(self.t, states)
            out.append([(g.agv_id, g.authority.to_lists(), g.speeds) for g in res.grants])
            if k == 0:
                self.drive(res)
        return out


@pytest.fixture(scope="module")
def running():
    """A run 40 s in (AGVs in flight, routes reserved, junctions admitted)."""
    run = LiveRun()
    for _ in range(400):
        run.tick([run.fleet])
    assert run.fleet.method.in_flight.any()
    return run


@pytest.mark.slow
def test_a_restored_replica_continues_exactly_as_the_original():
    run = LiveRun(agvs=6, seed=1)
    checked = 0
    for step in range(600):
        if step % 150 == 149:
            data = run.fleet.snapshot()
            json.loads(data)  # plain JSON text
            copy = LiveFleet(run.g, run.ids, run.settings)
            copy.restore(data)
            assert copy.snapshot() == data
            # The same states from here on: the same commands, step for step. (The authorities
            # are cut against the ledgers, which a replica does not carry: the copy claims the
            # other AGVs' envelopes until it knows their authorities, so those may differ.)
            for _ in range(50):
                ours, theirs = run.tick([run.fleet, copy])
                assert [g[0] for g in ours] == [g[0] for g in theirs]
                for a, b in zip(run.fleet._last_command, copy._last_command):
                    assert np.array_equal(a, b)
                checked += 1
            continue
        run.tick([run.fleet])
    assert checked == 200
    assert run.fleet.method.stats["grants"] > 6  # routes were reserved during the run


def test_a_pickle_is_never_unpickled(running, tmp_path):
    flag = tmp_path / "ran"

    class Evil:
        def __reduce__(self):
            return (flag.write_text, ("unpickled",))

    before = running.fleet.snapshot()
    for data in (pickle.dumps(Evil()), pickle.dumps({"format": replica.FORMAT})):
        with pytest.raises(replica.ReplicaError, match="UTF-8|not JSON"):
            running.fleet.restore(data)
    assert not flag.exists()
    assert running.fleet.snapshot() == before


def _mutated(data: bytes, change) -> bytes:
    d = json.loads(data)
    change(d)
    return json.dumps(d).encode()


def _set_array(d, path, fn):
    """Replace the array at ``path`` (keys) by fn(array)."""
    box = d
    for k in path[:-1]:
        box = box[k]
    code = box[path[-1]]["dtype"]
    a = np.frombuffer(base64.b64decode(box[path[-1]]["data"]), dtype=replica.DTYPES[code]).reshape(
        box[path[-1]]["shape"]).copy()
    box[path[-1]] = replica.encode_array(fn(a))


def _bump(a, i, v):
    a = a.copy()
    a.flat[i] = v
    return a


BROKEN = [
    ("format", lambda d: d.update(format="pickle"), "format"),
    ("version", lambda d: d.update(version=2), "version"),
    ("layout", lambda d: d["layout"].update(n_edges=3), "layout"),
    ("ids", lambda d: d.update(ids=["x"] * len(d["ids"])), "AGVs"),
    ("settings", lambda d: d["settings"].update(max_speed=9.0), "settings"),
    ("agv index out of range", lambda d: _set_array(d, ["state", "arrays", "holder"], lambda a: _bump(a, 0, 99)),
     "holder"),
    ("vertex index out of range", lambda d: _set_array(d, ["state", "arrays", "docked_at"],
                                                       lambda a: _bump(a, 0, 10 ** 6)), "docked_at"),
    ("wrong shape", lambda d: _set_array(d, ["state", "arrays", "k"], lambda a: a[:-1]), "k"),
    ("wrong dtype", lambda d: _set_array(d, ["state", "arrays", "forward"], lambda a: a.astype(float)), "forward"),
    ("NaN in a finite field", lambda d: _set_array(d, ["state", "arrays", "leg_time"],
                                                   lambda a: _bump(a, 0, np.nan)), "leg_time"),
    ("reservations that are not the routes", lambda d: _set_array(
        d, ["state", "arrays", "arc_count"], lambda a: _bump(a, int(np.argmax(a)), 0)), "arc_count"),
    ("bytes that are not the shape", lambda d: d["fleet"]["goal"].update(shape=[1000]), "goal"),
    ("not base64", lambda d: d["fleet"]["dwell_end"].update(data="!!"), "dwell_end"),
    ("an array field missing", lambda d: d["state"]["arrays"].pop("route_v"), "arrays"),
    ("a stranger array field", lambda d: d["state"]["arrays"].update(evil=replica.encode_array([1])), "arrays"),
    ("an order at no station", lambda d: d["fleet"]["orders"].__setitem__(0, ["o", -5, 0, "to_pick"]), "orders"),
    ("a stage that is none", lambda d: d["fleet"]["orders"].__setitem__(0, ["o", 0, 0, "flying"]), "orders"),
    ("a counter that is a string", lambda d: d["state"]["counts"].update(version="7"), "version"),
    ("a counter that is negative", lambda d: d["state"]["stats"].update(grants=-1), "stats"),
    ("steps a float", lambda d: d["fleet"].update(steps=1.5), "steps"),
    ("t0 not a number", lambda d: d["fleet"].update(t0="1000"), "t0"),
    ("Infinity, not JSON", lambda d: d["fleet"].update(t0=float("inf")), "Infinity"),
]


@pytest.mark.parametrize("what,change,field", BROKEN, ids=[b[0] for b in BROKEN])
def test_a_broken_replica_is_refused_naming_the_field_and_changes_nothing(running, what, change, field):
    good = running.fleet.snapshot()
    bad = _mutated(good, change)
    if what == "reservations that are not the routes":
        assert json.loads(good)["state"]["arrays"]["arc_count"] != json.loads(bad)["state"]["arrays"]["arc_count"]
    target = LiveFleet(running.g, running.ids, running.settings)
    target.restore(good)
    with pytest.raises(replica.ReplicaError, match=field):
        target.restore(bad)
    assert target.snapshot() == good


def test_text_that_is_no_replica_is_refused():
    fleet = LiveFleet(load_graph("warehouse"), ["a0", "a1"], live_settings(**SETTINGS))
    for data, why in ((b"\xff\xfe", "UTF-8"), ("[" * 100000, "not JSON"), ("[1, 2]", "object"),
                      ('{"x": NaN}', "NaN"), ("{" + " " * (replica.MAX_BYTES + 1) + "}", "at most"),
                      ('{"format": "x"}', "format")):
        with pytest.raises(replica.ReplicaError, match=why):
            fleet.restore(data)
    assert not fleet.started


def test_a_method_without_a_replica_format_says_so():
    run = LiveRun(agvs=3, method="zones")
    with pytest.raises(replica.ReplicaError, match="no replica format"):
        run.fleet.snapshot()
    assert not replica.replicable(run.fleet.method) and replica.replicable(LiveRun(agvs=3).fleet.method)


def test_grant_now_answers_a_taken_over_agv_between_steps_as_a_step_would():
    """`LiveFleet.grant_now` (a region answering an AGV it has just taken over): a grant from the
    last command against the current claims, only for commanded AGVs with a state not yet answered."""
    run = LiveRun(agvs=6, seed=1)
    for _ in range(200):
        run.tick([run.fleet])
    moving = [a for a in run.ids if abs(run.veh[a].velocity) > 0.1]
    assert moving
    a = moving[0]
    others = set(run.ids) - {a}
    # The next step answered every AGV but a: a region that did not command a then.
    for _ in range(2):
        run.t = round(run.t + 0.05, 6)
        for v in run.veh.values():
            v.follow(0.05, 4.0, v.authority_valid(run.t))
    states = run.states()
    res = run.fleet.step(run.t, states, commanded=others)
    assert a not in {g.agv_id for g in res.grants}
    assert run.fleet.grant_now([a], states, run.t, commanded=others) == []      # not commanded here
    got = run.fleet.grant_now([a], states, run.t, commanded=set(run.ids))
    assert [g.agv_id for g in got] == [a]
    g = got[0]
    assert g.authority.stamp == states[a][0].stamp
    seg = g.authority.segments[0]
    assert seg.edge == states[a][0].edge and min(seg.start, seg.end) <= states[a][0].position <= max(seg.start, seg.end)
    assert g.motion.speed != 0.0   # it keeps going (the last step's command for it)
    assert run.fleet.grant_now([a], states, run.t) == []                      # that state is answered
