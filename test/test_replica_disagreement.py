"""Two regions' replicas of the fleet method can disagree, and `fleet.replica.ReplicaWatch` finds it.

Two `LiveFleet` replicas of one fleet over simulated vehicles, as two region supervisors run them:
A commands every AGV; B sees the dispatcher's assignments late for some AGVs (a topic delivered
later to one process than to another) and some states one tick old. Without anything done, B
reserves other routes than A, and its step fails over and over (`FieldMethod._progress` meets an
AGV off the route B planned for it: that supervisor would send no commands at all). With the watch
comparing the two replicas' decisions every step and B taking A's replica (`snapshot` /
`restore`, as the traffic node does over `/fleet/replica`) whenever it reports a disagreement or
B's step fails, B fails only in the step a disagreement is found and agrees again at once.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from agv_graph_control.control.fleet_live import LiveFleet
from agv_graph_control.fleet import replica

sys.path.insert(0, str(Path(__file__).parent))
from test_fleet_replica import LiveRun  # noqa: E402


def run_pair(resync: bool, steps=900, seed=1, late=0.5):
    run = LiveRun(agvs=8, seed=seed)
    b = LiveFleet(run.g, run.ids, run.settings)
    b.start(run.t, run.states())
    rng = np.random.default_rng(seed)
    watch = replica.ReplicaWatch()
    prev = run.states()
    seen = {"errors": 0, "found": 0, "resyncs": 0, "reasons": [], "disagreeing_steps": 0,
            "longest": 0, "refused": 0}
    streak = 0
    nv = run.lay.n_vertices
    for step in range(steps):
        states = run.advance()  # the world of test_fleet_replica, driven by run.fleet
        run.assign(run.fleet)
        res = run.fleet.step(run.t, states)
        run.drive(res)
        for a, o in run.queue.assignments().items():
            if o is not None and rng.random() < late:
                b.assign(a, o["order"], o["pick"], o["drop"], o["stage"])
        mixed = {a: (prev[a] if rng.random() < 0.3 else states[a]) for a in run.ids}
        prev = states
        failed = False
        try:
            b.step(run.t - 0.02, mixed)
        except IndexError:
            seen["errors"] += 1
            failed = True
        theirs = replica.parse_decisions(replica.decisions(run.fleet.method, run.ids), run.ids, nv)
        mine = replica.parse_decisions(replica.decisions(b.method, run.ids), run.ids, nv)
        reasons = watch.compare(run.t, "r0", mine, theirs)
        if reasons:
            seen["found"] += 1
            seen["reasons"] += reasons
        streak = streak + 1 if (reasons or failed) else 0
        seen["longest"] = max(seen["longest"], streak)
        seen["disagreeing_steps"] += bool(reasons or failed)
        if resync and (reasons or failed):
            b.restore(run.fleet.snapshot())
            seen["resyncs"] += 1
            after = replica.parse_decisions(replica.decisions(b.method, run.ids), run.ids, nv)
            if replica.ReplicaWatch().compare(run.t, "r0", after, theirs):
                seen["refused"] += 1
    seen["done"] = run.queue.snapshot()["counts"]["done"]
    return seen


def test_replicas_disagree_and_the_watch_finds_it():
    alone = run_pair(resync=False)
    print("\nwithout resync:", {k: v for k, v in alone.items() if k != "reasons"}, alone["reasons"][:2])
    assert alone["found"] > 0 and alone["errors"] > 0
    assert any("reserved along" in r for r in alone["reasons"])


def test_taking_the_lower_regions_replica_ends_each_disagreement_at_once():
    fixed = run_pair(resync=True)
    print("\nwith resync:", {k: v for k, v in fixed.items() if k != "reasons"}, fixed["reasons"][:2])
    assert fixed["resyncs"] > 0
    assert fixed["refused"] == 0           # right after taking the replica, nothing differs
    assert fixed["longest"] <= 2           # found, resynchronised, agreeing again the next step
    assert fixed["errors"] <= fixed["resyncs"]
    assert fixed["done"] >= 8


def test_a_replica_one_step_behind_is_no_disagreement():
    run = LiveRun(agvs=8, seed=2)
    b = LiveFleet(run.g, run.ids, run.settings)
    b.start(run.t, run.states())
    watch = replica.ReplicaWatch()
    nv = run.lay.n_vertices
    found = []
    prev = None
    for step in range(600):
        run.tick([run.fleet])
        now = replica.parse_decisions(replica.decisions(run.fleet.method, run.ids), run.ids, nv)
        if prev is not None:
            found += watch.compare(run.t, "r0", prev, now)
        prev = now
    assert found == []


def test_decisions_from_the_network_are_checked():
    ids = ["a0", "a1"]
    good = {"legs": {"a0": [1, 2, 3]}, "waiting": {"a1": [4, 5]}, "junctions": {"2": ["a0", "a1"]}}
    assert replica.parse_decisions(good, ids, 10)["junctions"] == {2: ("a0", "a1")}
    import pytest

    for bad, why in (({"legs": {}}, "legs, waiting and junctions"),
                     ({**good, "legs": {"zz": [1, 2]}}, "an AGV of the fleet"),
                     ({**good, "legs": {"a0": [1, 99]}}, "not a vertex"),
                     ({**good, "legs": {"a0": [1, True]}}, "not a vertex"),
                     ({**good, "waiting": {"a1": [4]}}, "docked, wanted"),
                     ({**good, "junctions": {"2": ["a0", "a0"]}}, "two distinct"),
                     ({**good, "junctions": {"-1": ["a0", "a1"]}}, "two distinct")):
        with pytest.raises(replica.ReplicaError, match=why):
            replica.parse_decisions(bad, ids, 10)


def test_two_commanding_replicas_resynchronise_without_ping_pong():
    """A commands half the AGVs, B (hearing assignments late, some states old) the other half, as two
    region supervisors do; B takes A's replica on a disagreement, either takes the other's on a
    failed step. Each disagreement ends at once (no region keeps failing or re-asking)."""
    run = LiveRun(agvs=8, seed=2)
    a_fleet, nv = run.fleet, run.lay.n_vertices
    b_fleet = LiveFleet(run.g, run.ids, run.settings)
    b_fleet.start(run.t, run.states())
    own = {"A": set(run.ids[:4]), "B": set(run.ids[4:])}
    rng = np.random.default_rng(2)
    watch = replica.ReplicaWatch()
    prev = run.states()
    resyncs = errors = streak = longest = 0
    for step in range(900):
        for _ in range(2):
            run.t = round(run.t + 0.05, 6)
            for v in run.veh.values():
                v.follow(0.05, 4.0, v.authority_valid(run.t))
        states = run.states()
        stations = {a: a_fleet.agv_status(k)["station"] if a_fleet.order_of(a) is None else None
                    for k, a in enumerate(run.ids)}
        run.queue.assign(stations, run.t)
        run.assign(a_fleet)
        for a, o in run.queue.assignments().items():
            if o is not None and rng.random() < 0.3:
                b_fleet.assign(a, o["order"], o["pick"], o["drop"], o["stage"])
        mixed = {a: (prev[a] if rng.random() < 0.3 else states[a]) for a in run.ids}
        prev = states
        bad = False
        for name, fleet, other, st, t in (("A", a_fleet, b_fleet, states, run.t),
                                          ("B", b_fleet, a_fleet, mixed, run.t - 0.02)):
            try:
                res = fleet.step(t, st, commanded=own[name])
            except IndexError:
                errors += 1
                bad = True
                fleet.restore(other.snapshot())
                resyncs += 1
                continue
            for g in res.grants:
                run.veh[g.agv_id].offer(g.authority, g.speeds, run.t, 4.0)
            for ev in res.events:
                if ev["agv"] in own[name]:
                    run.queue.on_progress(ev, run.t)
        if watch.compare(run.t, "r0", replica.parse_decisions(replica.decisions(b_fleet.method, run.ids), run.ids, nv),
                         replica.parse_decisions(replica.decisions(a_fleet.method, run.ids), run.ids, nv)):
            bad = True
            b_fleet.restore(a_fleet.snapshot())
            resyncs += 1
        streak = streak + 1 if bad else 0
        longest = max(longest, streak)
    print(f"\ntwo commanders: {resyncs} resyncs, {errors} failed steps, longest disagreement {longest} steps, "
          f"{run.queue.snapshot()['counts']['done']} orders done")
    assert resyncs >= 1 and longest <= 2 and errors <= resyncs
    assert run.queue.snapshot()["counts"]["done"] >= 8
