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
    edge_in = {r: next(e for e in lay.edge_names if probe.location(StampedState("a0", e, 0.0, 0.0, 0.0)) == r)
               for r in (0, 1)}
    return lay, part, edge_in


def test_a_late_region_takes_its_unowned_agvs_and_none_another_region_owns(two_regions):
    lay, part, edge_in = two_regions
    at = {"a0": StampedState("a0", edge_in[0], 0.0, 0.0, 1.0), "a1": StampedState("a1", edge_in[0], 0.0, 0.0, 1.0),
          "a2": StampedState("a2", edge_in[1], 0.0, 0.0, 1.0), "a3": StampedState("a3", edge_in[1], 0.0, 0.0, 1.0)}
    r0 = RegionControl(lay, part, 0, IDS, 0.5)
    r0.start(at, 1.0)                       # region 0 starts alone: a0, a1
    assert set(r0.side.owned) == {"a0", "a1"}
    # a1 drives into region 1 while region 1 is down: region 0 keeps it (its offer goes unanswered).
    at["a1"] = StampedState("a1", edge_in[1], 0.0, 1.0, 5.0)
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
    lay, part, edge_in = two_regions
    at = {a: StampedState(a, edge_in[1 if a in ("a2", "a3") else 0], 0.0, 0.0, 1.0) for a in IDS}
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
