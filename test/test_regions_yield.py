"""The yield rule between regions with three regions (`LiveFleet.claims`, `YieldRule`; docs/ros.md,
"Regions", the yield rule), and its hand-over guards.

Pure: three replicas of the live controller over simulated vehicles, each commanding its third of
the AGVs (fixed, as the two commanders of `test_replica_disagreement.py`), all on the same states.
With the rule of before (only region 0 shrinks the claims of standing foreign AGVs) two AGVs of
regions 1 and 2 standing in each other's envelope wait for each other for good; with the pairwise
rule (in a grant to a, a standing foreign b later in the fleet's order claims only its position)
the fleet goes on. The separation floor holds at every vehicle step of both.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from agv_graph_control.control.fleet_live import ClaimBook, LiveFleet, YieldRule
from agv_graph_control.control.handover import RegionSide
from agv_graph_control.control.movement_authority import MovementAuthority, Segment
from agv_graph_control.control.stamped_state import StampedState, tables

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_fleet_replica import LiveRun  # noqa: E402


def k_commanders(seed: int, k: int, rule: YieldRule, steps: int, agvs: int = 8) -> dict:
    """``k`` regions, region r commanding AGVs ``ids[r::k]``; ``LOWEST_REGION`` is set in region 0
    only (as the traffic node set it before), ``PAIRWISE`` in every region. Returns the orders done
    (and the steps they were done at), the least distance of two vehicles over every 0.05 s, the
    floor, and the pairs of standing AGVs of two regions left inside each other's envelope (plus
    the floor) at the end, with their regions."""
    run = LiveRun(agvs=agvs, seed=seed, staging=False)
    fleets = [run.fleet] + [LiveFleet(run.g, run.ids, run.settings) for _ in range(k - 1)]
    for r, f in enumerate(fleets):
        if r:
            f.start(run.t, run.states())
        f.yield_rule = rule if rule is not YieldRule.LOWEST_REGION or r == 0 else YieldRule.OFF
    own = [set(run.ids[r::k]) for r in range(k)]
    region = {a: r for r in range(k) for a in own[r]}
    tab = tables(run.g)
    done_at = []
    for step in range(steps):
        states = run.advance()
        for f in fleets:
            run.assign(f)
        for r, f in enumerate(fleets):
            res = f.step(run.t, states, commanded=own[r])
            for g in res.grants:
                run.veh[g.agv_id].offer(g.authority, g.speeds, run.t, 4.0)
            for ev in res.events:
                if ev["agv"] in own[r]:
                    run.queue.on_progress(ev, run.t)
                    if ev["event"] == "done":
                        done_at.append(step)
    s = run.settings
    reach = run.fleet.envelope_radius(run.t, run.t) + s.min_separation
    veh = run.veh
    stuck = [(a, b, region[a], region[b]) for i, a in enumerate(run.ids) for b in run.ids[i + 1:]
             if region[a] != region[b] and veh[a].velocity == 0.0 and veh[b].velocity == 0.0
             and tab.distance(veh[a].edge, veh[a].position, veh[b].edge, veh[b].position) <= reach + 1e-3]
    return {"done": len(done_at), "done_at": done_at, "least": run.least, "floor": s.min_separation, "stuck": stuck}


def test_three_regions_agvs_standing_in_each_other_s_envelope_do_not_deadlock():
    """Seed 5, 8 AGVs, three regions, 660 steps of 0.1 s. The rule of before: 2 orders, none after
    step 228 (43 s without one), and at the end AGVs of regions 1 and 2 stand 3.3 m apart, inside
    each other's envelope plus the floor (neither region is the lowest: neither shrinks). Pairwise:
    6 orders, 4 of them after step 228. Measured 2026-12-16."""
    old = k_commanders(5, 3, YieldRule.LOWEST_REGION, steps=660)
    new = k_commanders(5, 3, YieldRule.PAIRWISE, steps=660)
    print(f"\nthree regions, seed 5: region 0 only {old}; pairwise {new}")
    assert old["done"] <= 2 and (not old["done_at"] or old["done_at"][-1] < 660 - 400), old
    assert any({ra, rb} == {1, 2} for _, _, ra, rb in old["stuck"]), old["stuck"]
    assert new["done"] >= old["done"] + 3, (old, new)
    last_old = old["done_at"][-1] if old["done_at"] else -1
    assert sum(s > last_old for s in new["done_at"]) >= 2, new
    for out in (old, new):
        assert out["least"] >= out["floor"] - 1e-6, out


def test_an_agv_taken_from_another_region_claims_its_envelope_until_it_holds_a_newer_authority():
    """The hand-over guard of the ledger (`ClaimBook.ledger_claim`): an AGV this region took at
    ``since`` holding an authority that answers a state no newer than ``since`` (plus the clock
    bound) may still take one of its old owner's, which the ledger does not know: it claims its
    envelope, even when the ledger knows the held one; once it holds one stamped later, the ledger's
    claim. `RegionControl.commanding` gives ``since`` only for AGVs taken on a release."""
    run = LiveRun(agvs=2, seed=0, staging=False)
    fleet, (a, b), t = run.fleet, run.ids, run.t
    held = MovementAuthority((Segment("spur4_4w", 1.24, 1.24),), t - 0.05, 0.5)
    fleet.ledgers[b].record(held)
    states = {a: (StampedState(a, "spur4_4e", 1.06, 0.0, t), 0.0),
              b: (StampedState(b, "spur4_4w", 1.24, 0.0, t), held.stamp)}
    point = [("spur4_4w", 1.24, 1.24)]

    def ledger(commanded):
        c = ClaimBook(fleet, states, commanded).ledger_claim(b)[0]
        return None if c is None else sorted(set(c))

    assert ledger({a, b}) == point                     # b's position and the held (point) authority
    assert ledger({a: -np.inf, b: -np.inf}) == point
    assert ledger({a: -np.inf, b: t - 0.5}) == point
    assert ledger({a: -np.inf, b: t - 0.05}) is None
    c = fleet.claims(a, states, 10.0, {a: -np.inf, b: t - 0.05})[b]
    assert c != point and any(e == "spur4_4e" for e, _, _ in c)   # the envelope, reaching a
    # Since when: from the release (the old owner's last command), never for the initial AGVs.
    side = RegionSide("r1", 0.0)
    side.take_initial("x", 5.0)
    from agv_graph_control.control.handover import Message
    side.receive(Message("release", "y", 1, "r0", 7.0), 7.2)
    assert side.commands("x", 8.0) and side.commands("y", 8.0)
    assert "x" not in side.start_at and side.commanding_since("y") == 7.2
