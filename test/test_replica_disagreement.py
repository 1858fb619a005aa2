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
import pytest

from agv_graph_control.fleet.simulator import FleetMethodError

from agv_graph_control.control.fleet_live import LiveFleet, YieldRule
from agv_graph_control.fleet import replica

sys.path.insert(0, str(Path(__file__).parent))
from test_fleet_replica import LiveRun  # noqa: E402


def run_pair(resync: bool, steps=900, seed=1, late=0.5):
    run = LiveRun(agvs=8, seed=seed, staging=False)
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
        except FleetMethodError:   # off the route it holds (field_method._progress)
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


@pytest.mark.slow
def test_replicas_disagree_and_the_watch_finds_it():
    alone = run_pair(resync=False)
    print("\nwithout resync:", {k: v for k, v in alone.items() if k != "reasons"}, alone["reasons"][:2])
    assert alone["found"] > 0 and alone["errors"] > 0
    assert any("reserved along" in r for r in alone["reasons"])


@pytest.mark.slow
def test_taking_the_lower_regions_replica_ends_each_disagreement_at_once():
    fixed = run_pair(resync=True)
    print("\nwith resync:", {k: v for k, v in fixed.items() if k != "reasons"}, fixed["reasons"][:2])
    assert fixed["resyncs"] > 0
    assert fixed["refused"] == 0           # right after taking the replica, nothing differs
    assert fixed["longest"] <= 2           # found, resynchronised, agreeing again the next step
    assert fixed["errors"] <= fixed["resyncs"]
    assert fixed["done"] >= 8


def test_a_replica_one_step_behind_is_no_disagreement():
    run = LiveRun(agvs=8, seed=2, staging=False)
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


def two_commanders(seed, rule=YieldRule.PAIRWISE, steps=900):
    """A commands half the AGVs, B (hearing assignments late, some states old) the other half, as two
    region supervisors do; B takes A's replica on a disagreement, either takes the other's on a
    failed step, each keeping its own AGVs (``keep``, as the traffic node does). A is the lower
    region; ``rule``: the yield rule of `LiveFleet.claims` in both (``LOWEST_REGION``: in A only,
    the rule before regions6). Returns the counts and the least separation of any two vehicles
    over the run."""
    run = LiveRun(agvs=8, seed=seed, staging=False)
    a_fleet, nv = run.fleet, run.lay.n_vertices
    a_fleet.yield_rule = rule
    b_fleet = LiveFleet(run.g, run.ids, run.settings)
    b_fleet.yield_rule = YieldRule.OFF if rule is YieldRule.LOWEST_REGION else rule
    b_fleet.start(run.t, run.states())
    own = {"A": set(run.ids[:4]), "B": set(run.ids[4:])}
    rng = np.random.default_rng(seed)
    watch = replica.ReplicaWatch()
    prev = run.states()
    resyncs = errors = streak = longest = 0
    for step in range(steps):
        states = run.advance()   # a_fleet is run.fleet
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
            except FleetMethodError:   # off the route it holds (field_method._progress)
                errors += 1
                bad = True
                fleet.restore(other.snapshot(), keep=own[name], own_decides=name == "A")   # as the node does
                resyncs += 1
                continue
            for g in res.grants:
                run.veh[g.agv_id].offer(g.authority, g.speeds, run.t, 4.0)
            for ev in res.events:
                if ev["agv"] in own[name]:
                    run.queue.on_progress(ev, run.t)
        if watch.compare(run.t, "r0", replica.parse_decisions(replica.decisions(b_fleet.method, run.ids), run.ids, nv),
                         replica.parse_decisions(replica.decisions(a_fleet.method, run.ids), run.ids, nv)):
            # Both take the other's view of the AGVs the other commands (keeping their own).
            bad = True
            a_snap, b_snap = a_fleet.snapshot(), b_fleet.snapshot()
            b_fleet.restore(a_snap, keep=own["B"], own_decides=False)
            a_fleet.restore(b_snap, keep=own["A"], own_decides=True)   # A is the lower region
            resyncs += 2
        streak = streak + 1 if bad else 0
        longest = max(longest, streak)
    return {"resyncs": resyncs, "errors": errors, "longest": longest, "least": run.least,
            "done": run.queue.snapshot()["counts"]["done"], "floor": run.settings.min_separation}


def test_two_commanding_replicas_resynchronise_without_ping_pong():
    """Each disagreement between two commanding replicas ends at once (no region keeps failing or
    re-asking). Seed 4: 2 resyncs, 7 orders (11 before every foreign envelope within reach was
    claimed, docs/ros.md "Claims across regions")."""
    out = two_commanders(4)
    print(f"\ntwo commanders: {out}")
    assert out["resyncs"] >= 1 and out["longest"] <= 2 and out["errors"] <= out["resyncs"]
    assert out["done"] >= 6
    assert out["least"] >= out["floor"] - 1e-6


@pytest.mark.parametrize("seed", [2, 5])
def test_two_regions_agvs_standing_in_each_other_s_envelope_do_not_deadlock(seed):
    """Seeds 2 and 5 of the two commanders: two AGVs of different regions come to stand 2.27 m apart
    (seed 2: on the two spurs of junction a4_4, both wanting the aisle), each inside the other's
    2.5 m envelope. With every foreign AGV claiming its whole envelope neither region can grant a
    move (4 and 3 orders done, none after step 608 / 653 of 900; 4 and 2 since every envelope
    within reach is claimed). With the yield rule (the lower
    region claims only the position of a standing foreign AGV whose held authority is fresh,
    `LiveFleet.claims`) the lower region's AGV passes, the other follows: 7 and 5 orders (against
    4 and 2), and no two vehicles ever closer than the authorities' floor."""
    old = two_commanders(seed, rule=YieldRule.OFF)
    new = two_commanders(seed)
    print(f"\nseed {seed}: envelopes only {old}; yield rule {new}")
    assert old["done"] <= 4                      # the deadlock this rule ends
    assert new["done"] >= old["done"] + 3 and new["errors"] <= new["resyncs"]
    assert new["least"] >= new["floor"] - 1e-6


def test_a_resync_keeps_the_routes_of_the_agvs_the_region_commands():
    """The other region's replica has another route for an AGV this region drives (past the point
    where the routes part): taken whole, the next step fails on it; taken with ``keep`` (the
    region's own AGVs, `fleet.replica.keep_own`), the step runs and the AGV keeps its route."""
    run = LiveRun(agvs=6, seed=1, staging=False)
    a_fleet = run.fleet
    b = None
    for step in range(600):
        before = a_fleet.method.in_flight.copy()
        run.tick([a_fleet])
        new = np.flatnonzero(a_fleet.method.in_flight & ~before)
        if len(new) and step > 20 and len(a_fleet.method.route_arcs_store[int(new[0])]) >= 6:
            b = int(new[0])
            break
    assert b is not None
    m = a_fleet.method
    route, verts = m.route_arcs_store[b].copy(), m.route_v[b, :m.route_len[b] + 1].copy()
    for _ in range(400):
        run.tick([a_fleet])
        if m.k[b] >= 4 or not m.in_flight[b]:
            break
    assert m.in_flight[b] and m.k[b] >= 1
    # The other region's replica: the same, but b's leg reserved along a route avoiding its lane.
    other = LiveFleet(run.g, run.ids, run.settings)
    other.restore(a_fleet.snapshot())
    om = other.method
    kb = int(om.k[b])
    allowed = om.arc_allowed.copy()
    om.arc_allowed[[route[kb], route[kb] ^ 1]] = False
    alt = om._detour(int(verts[0]), int(verts[-1]))
    om.arc_allowed[:] = allowed
    assert alt is not None and list(alt) != list(verts)
    np.add.at(om.arc_count, route[kb:int(om.route_len[b])], -1)
    om.in_flight[b] = False
    om._grant(b, alt, om._route_arcs(alt), 0.0)
    theirs = other.snapshot()
    mine = a_fleet.snapshot()
    for _ in range(2):
        run.t = round(run.t + 0.05, 6)
        for v in run.veh.values():
            v.follow(0.05, 4.0, v.authority_valid(run.t))
    states = run.states()
    whole = LiveFleet(run.g, run.ids, run.settings)
    whole.restore(mine)
    whole.restore(theirs)
    held = whole.snapshot()
    with pytest.raises(FleetMethodError, match="past the end of the route"):
        whole.step(run.t, states)
    # Refused before any arc was released: the controller is the one it was, and its replica is one
    # another region takes (advanced past the route's end, it was refused: "a route of 9 arcs at
    # index 9", and two regions that both failed refused each other's for ever).
    assert whole.snapshot() == held
    LiveFleet(run.g, run.ids, run.settings).restore(whole.snapshot())
    kept = LiveFleet(run.g, run.ids, run.settings)
    kept.restore(mine)
    kept.restore(theirs, keep={run.ids[b]})
    # Everything else is the other region's.
    w = min(kept.method.route_v.shape[1], om.route_v.shape[1])
    for j in set(range(len(run.ids))) - {b}:
        assert list(kept.method.route_v[j, :w]) == list(om.route_v[j, :w])
    kept.step(run.t, states)
    assert list(kept.method.route_v[b, :kept.method.route_len[b] + 1]) == list(verts)
    assert kept.method.invariant_violations() == []


def _decided(fleet, ids, nv):
    return replica.parse_decisions(replica.decisions(fleet.method, ids), ids, nv)


@pytest.mark.parametrize("owners", ["mixed", "both_lower", "both_higher"])
def test_two_regions_merging_each_other_s_replica_agree_on_a_junction_pair(owners):
    """Two regions' replicas disagree on the passage order of one junction (two AGVs admitted, in
    opposite orders); each takes the other's replica keeping its own AGVs, as the traffic nodes do.
    They must end with one order: the owner's if both AGVs are one region's, the lower region's
    (r0, A) if one AGV is each region's (`fleet.replica.junction_pairs`). Without that rule the
    mixed pair is swapped (each keeps its own AGV's place and takes the other's), and they disagree."""
    run = LiveRun(agvs=8, seed=2, staging=False)
    nv, ids = run.lay.n_vertices, run.ids
    reg = run.fleet.method.regions
    v = None
    for _ in range(1500):
        run.tick([run.fleet])
        both = np.flatnonzero((reg.first >= 0) & (reg.second >= 0))
        if both.size:
            v = int(both[0])
            break
    assert v is not None, "no junction with two AGVs admitted"
    i, j = int(reg.first[v]), int(reg.second[v])        # A's order: i then j
    rest = [k for k in range(len(ids)) if k not in (i, j)]
    own_a = {"mixed": {i}, "both_lower": {i, j}, "both_higher": set()}[owners] | set(rest[:3])
    own_b = set(range(len(ids))) - own_a
    a_snap = run.fleet.snapshot()
    # B's replica: the same, the pair in the opposite order.
    b = LiveFleet(run.g, ids, run.settings)
    b.restore(a_snap)
    b.method.regions.first[v], b.method.regions.second[v] = j, i
    a = LiveFleet(run.g, ids, run.settings)
    a.restore(a_snap)
    watch = replica.ReplicaWatch()
    assert watch.compare(run.t, "r1", _decided(a, ids, nv), _decided(b, ids, nv))   # they disagree
    b_snap = b.snapshot()
    b.restore(a_snap, keep={ids[k] for k in own_b}, own_decides=False)   # B (r1) takes A's
    a.restore(b_snap, keep={ids[k] for k in own_a}, own_decides=True)    # A (r0) takes B's
    mine, theirs = _decided(a, ids, nv), _decided(b, ids, nv)
    assert replica.ReplicaWatch().compare(run.t, "r1", mine, theirs) == []
    want = {"mixed": (i, j), "both_lower": (i, j), "both_higher": (j, i)}[owners]
    assert mine["junctions"][v] == theirs["junctions"][v] == (ids[want[0]], ids[want[1]])
    assert a.method.invariant_violations() == [] and b.method.invariant_violations() == []


def test_the_yield_rule_shrinks_a_foreign_claim_only_when_its_proof_holds():
    """`LiveFleet.claims` with the pairwise rule: in a grant to a, a standing foreign AGV b after a in
    the fleet's order claims its position when its held authority is stamped no earlier than
    ``validity`` before the state the grant answers, or its state is no older than that one; else
    the ball it may still cover on an older authority (``v_max`` times the states' age difference
    plus the stopping distance). Moving, holding an authority this region granted (before a
    hand-over) and still valid, before a in the order, with the rule off, or while a was taken from
    another region less than ``validity`` ago (or the controller runs for less), it claims its
    envelope."""
    from agv_graph_control.control.movement_authority import MovementAuthority, Segment
    from agv_graph_control.control.stamped_state import StampedState

    run = LiveRun(agvs=2, seed=0, staging=False)
    fleet, (a, b), t = run.fleet, run.ids, run.t
    st = StampedState(a, "spur4_4e", 1.06, 0.0, t)
    v = fleet.settings.validity

    def claim(velocity=0.0, held=t - 0.1, rule=YieldRule.PAIRWISE, age=0.0, since=-np.inf, swap=False):
        fleet.yield_rule = rule
        sb = StampedState(b, "spur4_4w", 1.24, velocity, t - age)
        states = {a: (st, 0.0), b: (sb, held)}
        if swap:   # the grant to b (after a in the order), a standing foreign AGV
            sa = StampedState(a, "spur4_4e", 1.06, 0.0, t - age)
            states = {a: (sa, held), b: (StampedState(b, "spur4_4w", 1.24, velocity, t), 0.0)}
            return fleet.claims(b, states, 10.0, commanded={b: since}).get(a)
        return fleet.claims(a, states, 10.0, commanded={a: since}).get(b)

    def reaches_a(c):
        return any(e == "spur4_4e" for e, _, _ in c)

    point = [("spur4_4w", 1.24, 1.24)]
    assert claim() == point
    assert claim(held=t - v) == point
    assert claim(held=0.0) == point and claim(held=t - 0.6) == point        # b's state is as new as a's
    assert claim(rule=YieldRule.LOWEST_REGION) == point
    assert claim(since=t - v - 0.02) == point                                 # a taken over long enough ago
    near = claim(held=t - 0.6, age=0.1)                                       # 0.2 m + 0.5 m of braking
    assert near != point and not reaches_a(near)
    assert max(hi for _, _, hi in near) == pytest.approx(1.24 + 0.7, abs=1e-3)
    for kw in ({"velocity": 0.5}, {"rule": YieldRule.OFF}, {"velocity": 0.5, "held": 0.0},
               {"since": t - 0.1}, {"since": t - v}):
        c = claim(**kw)
        assert c != point and reaches_a(c), kw                                # the envelope reaches a
    # The grant to b, the later AGV: a's claim is never shrunk (pairwise), only in LOWEST_REGION.
    c = claim(swap=True)
    assert c != [("spur4_4e", 1.06, 1.06)] and any(e == "spur4_4w" for e, _, _ in c)
    assert claim(swap=True, rule=YieldRule.LOWEST_REGION) == [("spur4_4e", 1.06, 1.06)]
    # A controller that has run for less than validity (a restarted region): its own authorities
    # of b from before the restart are unknown to it, so no shrinking yet.
    fleet._born = t - 0.1
    assert reaches_a(claim())
    fleet._born = t - v - 0.02
    assert claim() == point
    fleet._born = None
    fleet.ledgers[b].record(MovementAuthority((Segment("spur4_4w", 1.24, 1.24),), t - 0.2, 0.5))
    assert reaches_a(claim())
    fleet.yield_rule = YieldRule.OFF
