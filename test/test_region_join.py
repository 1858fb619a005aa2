"""A region that comes up after another region's fresh start joins the running fleet
(`RegionControl.join`, `RegionControl.join_refusal`): it takes the AGVs located in its region that
no other region owns, never one another region owns, and waits while an AGV in its region holds a
young authority that no region's status accounts for."""

import pytest

from agv_graph_control.control.region_control import RegionControl, ownership_findings
from agv_graph_control.control.regions import partition
from agv_graph_control.control.stamped_state import StampedState
from agv_graph_control.fleet.layout import FleetLayout
from agv_graph_control.graph import load_graph

IDS = ["a0", "a1", "a2", "a3"]


@pytest.fixture(scope="module")
def two_regions():
    lay = FleetLayout(load_graph("warehouse"))
    part = partition(lay, 2)
    probe = RegionControl(lay, part, 0, IDS, 0.5)
    # A station per region, as (edge, position) of an edge ending there: an AGV there is docked.
    dock = {}
    for k, e in enumerate(lay.edge_names):
        for v, pos in ((lay.tail[k], 0.0), (lay.head[k], float(lay.length[k]))):
            r = probe.location(StampedState("a0", e, pos, 0.0, 0.0))
            if lay.station_of_vertex[v] >= 0 and r not in dock and int(part.vertex_region[v]) == r:
                dock[r] = (e, pos)
    assert set(dock) == {0, 1}, dock
    return lay, part, dock


def test_a_late_region_takes_its_unowned_agvs_and_none_another_region_owns(two_regions):
    lay, part, dock = two_regions
    at = {"a0": StampedState("a0", *dock[0], 0.0, 1.0), "a1": StampedState("a1", *dock[0], 0.0, 1.0),
          "a2": StampedState("a2", *dock[1], 0.0, 1.0), "a3": StampedState("a3", *dock[1], 0.0, 1.0)}
    r0 = RegionControl(lay, part, 0, IDS, 0.5)
    r0.start(at, 1.0)                       # region 0 starts alone: a0, a1
    assert set(r0.side.owned) == {"a0", "a1"}
    # a1 drives into region 1 while region 1 is down: region 0 keeps it (its offer goes unanswered).
    at["a1"] = StampedState("a1", *dock[1], 1.0, 5.0)
    r0.plan(5.0, at)
    assert "a1" in r0.side.offering and "a1" in r0.side.owned
    r1 = RegionControl(lay, part, 1, IDS, 0.5)
    elsewhere = set(r0.status(5.0)["owned"])
    held = {"a0": 5.0, "a1": 5.0, "a2": 0.0, "a3": 0.0}   # a0, a1 commanded now; a2, a3 never
    states = {a: (at[a], held[a]) for a in IDS}
    assert r1.join_refusal(states, elsewhere, 5.1, 1.5) is None
    assert r1.join(at, elsewhere, 5.1) == ["a2", "a3"]
    assert r1.started and r1.joined and r1.status(5.1)["joined"]
    found = ownership_findings({0: r0.status(5.2), 1: r1.status(5.2)}, IDS)
    assert found["two_commanders"] == [] and found["no_owner"] == [], found
    # Once region 1 runs, region 0's offer of a1 is accepted: the usual hand-over.
    wire = r0.outbox(5.3)
    t = 5.3
    for _ in range(6):
        t += 0.1
        wire = [x for to, m in wire for x in {"r0": r0, "r1": r1}[to].receive(to, m, t, at)]
    assert "a1" in r1.side.owned and "a1" not in r0.side.owned


def test_a_late_region_waits_for_an_authority_no_status_accounts_for(two_regions):
    lay, part, dock = two_regions
    at = {a: StampedState(a, *dock[1 if a in ("a2", "a3") else 0], 0.0, 1.0) for a in IDS}
    r1 = RegionControl(lay, part, 1, IDS, 0.5)
    # a2 holds an authority 0.2 s old, but the other region's (older) status does not list it.
    states = {a: (at[a], 9.8 if a == "a2" else 0.0) for a in IDS}
    why = r1.join_refusal(states, {"a0", "a1"}, 10.0, 1.5)
    assert why is not None and "a2" in why and "expire" in why
    assert not r1.started
    # Once it is older than the validity (nobody commands a2), or a status names it, it may join.
    assert r1.join_refusal(states, {"a0", "a1"}, 12.0, 1.5) is None
    assert r1.join_refusal(states, {"a0", "a1", "a2"}, 10.0, 1.5) is None
    assert r1.join(at, {"a0", "a1", "a2"}, 10.0) == ["a3"]


def test_a_region_that_lost_its_state_does_not_join_and_says_what_to_do(two_regions):
    """Region 1 ran, was killed and came back without its state file: its AGVs stand where they
    stopped, owned by no region and not docked. The join would take them at a stale epoch, or not at
    all (one it was handing over, now in region 0): it refuses, saying what to do."""
    lay, part, dock = two_regions
    r1 = RegionControl(lay, part, 1, IDS, 0.5)
    mid = 0.5 * float(lay.length[lay.edge_names.index(dock[1][0])])
    at = {a: StampedState(a, *dock[0], 0.0, 1.0) for a in ("a0", "a1")}
    at["a2"] = StampedState("a2", *dock[1], 0.0, 1.0)
    at["a3"] = StampedState("a3", dock[1][0], mid, 0.0, 1.0)          # stopped on an edge
    assert r1.docked(at["a2"])
    assert not r1.docked(at["a3"])
    states = {a: (s, 0.0) for a, s in at.items()}
    why = r1.join_refusal(states, {"a0", "a1"}, 10.0, 1.5)
    assert why is not None and "a3" in why and "state file" in why, why
    # The AGV owned by a region (whose status names it) may stand anywhere.
    assert "a3" not in (r1.join_refusal(states, {"a0", "a1", "a3"}, 10.0, 1.5) or "")


def test_a_joining_region_takes_each_agv_above_the_epochs_reported_so_its_next_hand_over_is_taken():
    """Region 0 once offered x at epoch 1 (`tried`); a region joining with x takes it above the
    epochs the statuses report, so its offer of x back to region 0 is taken there (at epoch 1 it
    would be acknowledged and dropped: x without an owner)."""
    from agv_graph_control.control.handover import RegionSide, owner

    r0 = RegionSide("r0", 0.0)
    r0.take_initial("x", 0.0)
    r0.offer("x", "r1")
    r0.abort("x")
    assert r0.tried == {"x": 1}
    r1 = RegionSide("r1", 0.0)
    r1.take_initial("x", 5.0, epoch=r0.tried["x"] + 1)
    r0.owned.pop("x")                       # x is r1's now (r0 had handed it over)
    r1.offer("x", "r0")
    wire, t, sides = r1.outbox(6.0), 6.0, {"r0": r0, "r1": r1}
    while wire:                             # offer, accept, release, ack
        t += 0.1
        wire = [x for to, m in wire for x in sides[to].receive(m, t)]
    assert owner("x", [r0, r1]) == "r0"


def test_the_status_reports_the_epochs_and_join_takes_above_them(two_regions):
    lay, part, dock = two_regions
    at = {a: StampedState(a, *dock[0 if a in ("a0", "a1") else 1], 0.0, 1.0) for a in IDS}
    r0 = RegionControl(lay, part, 0, IDS, 0.5)
    r0.start(at, 1.0)
    r0.side.tried["a2"] = 4                 # r0 once offered a2 (at epoch 4)
    st = r0.status(2.0)
    assert st["epochs"] == {"a0": 0, "a1": 0, "a2": 4}
    r1 = RegionControl(lay, part, 1, IDS, 0.5)
    assert r1.join(at, set(st["owned"]), 2.0, st["epochs"]) == ["a2", "a3"]
    assert r1.side.owned == {"a2": 5, "a3": 0}
