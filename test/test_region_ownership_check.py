"""The fleet monitor's ownership check on the latest status of every region (pure, no ROS graph).

The statuses of two regions reach the monitor from two DDS writers, in any order and at different
ages: the old owner's status made before a hand-over can be the latest one received beside the
new owner's made after it. Both list the AGV as commanded; the AGV had one commander at every
instant. The check counts two commanders (or no owner) only for intervals that overlap
(`control.region_control.ownership_findings`); these statuses are the kind that made
test_ros_fleet_regions_hosts fail once on a loaded machine (``two_commanders: [[44149.931, 'a3',
[0, 2]]]``).
"""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from agv_graph_control.control.region_control import ownership_findings
from agv_graph_control.nodes.fleet_monitor import CLOCK_BOUND, FleetMonitor

IDS = ["a0", "a3"]


def status(region, stamp, owned, commanding, since, unowned):
    return {"region": region, "regions": 3, "started": True, "resumed": False, "stamp": stamp,
            "owned": owned, "commanding": commanding, "commanding_since": since, "unowned_since": unowned}


def check(regions, clock_bound=CLOCK_BOUND):
    """The monitor's own check (`FleetMonitor._check_ownership`) on these latest statuses, all
    received just now."""
    import time

    m = SimpleNamespace(regions=regions, _region_seen={r: time.monotonic() for r in regions}, agv_ids=IDS,
                        clock_bound=clock_bound, seconds=time.monotonic,
                        ownership={"checks": 0, "two_commanders": [], "no_owner": [], "owners": {}, "apparent": 0,
                                   "apparent_examples": [], "apparent_no_owner": 0})
    FleetMonitor._check_ownership(m)
    assert m.ownership["checks"] == 1
    return m.ownership


def test_two_statuses_of_different_ages_are_not_two_commanders():
    # Region 2 commanded a3 from 10.0; its status at 100.0 is the latest the monitor has (the one it
    # made at 100.3, after the accept, is still on its way). Region 0 took a3 on the release at
    # 100.35 and says so at 100.4.
    old = status(2, 100.0, {"a3": 1}, ["a3"], {"a3": 10.0}, {"a0": 0.0})
    new = status(0, 100.4, {"a0": 0, "a3": 2}, ["a0", "a3"], {"a0": 0.0, "a3": 100.35}, {})
    own = check({2: old, 0: new})
    assert own["two_commanders"] == [] and own["no_owner"] == [], own
    assert own["apparent"] == 1 and own["apparent_examples"][0][1] == "a3", own
    assert own["owners"] == {"a0": [0], "a3": [0]}


def test_commanding_intervals_that_overlap_are_two_commanders():
    # Region 0 says it commands a3 since 99.9, region 2 still commanded it at 100.0: 0.1 s of two.
    old = status(2, 100.0, {"a3": 1}, ["a3"], {"a3": 10.0}, {"a0": 0.0})
    new = status(0, 100.4, {"a0": 0, "a3": 2}, ["a0", "a3"], {"a0": 0.0, "a3": 99.9}, {})
    own = check({2: old, 0: new})
    (_, agv, regions, intervals), = own["two_commanders"]
    assert (agv, regions) == ("a3", [0, 2]) and intervals == {0: [99.9, 100.4], 2: [10.0, 100.0]}
    # An overlap within the bound on the regions' clocks is not counted; beyond it, it is.
    near = status(0, 100.4, {"a0": 0, "a3": 2}, ["a0", "a3"], {"a0": 0.0, "a3": 99.997}, {})
    assert check({2: old, 0: near}, clock_bound=0.005)["two_commanders"] == []
    assert len(check({2: old, 0: near}, clock_bound=0.0)["two_commanders"]) == 1


def test_statuses_without_the_intervals_are_checked_as_before():
    # A status without `stamp` and `commanding_since` holds at every time: two lists naming one AGV
    # are two commanders (the check of a supervisor that does not report them stays as strict).
    a = {"region": 0, "started": True, "owned": {"a0": 0, "a3": 2}, "commanding": ["a0", "a3"]}
    b = {"region": 2, "started": True, "owned": {"a3": 1}, "commanding": ["a3"]}
    assert [x[1:3] for x in check({0: a, 2: b})["two_commanders"]] == [("a3", [0, 2])]


def test_no_owner_only_when_every_region_did_not_own_it_at_one_time():
    # Region 2 gave a3 up on the ack at 100.5 (its status at 100.6 says so); region 0's latest
    # status, at 100.2, was made before it took a3 on the release at 100.35: no instant without an
    # owner.
    gone = status(2, 100.6, {}, [], {}, {"a0": 0.0, "a3": 100.5})
    before = status(0, 100.2, {"a0": 0}, ["a0"], {"a0": 0.0}, {"a3": 0.0})
    own = check({2: gone, 0: before})
    assert own["no_owner"] == [] and own["apparent_no_owner"] == 1, own
    # Region 0's status at 100.7 still without a3: from 100.5 to 100.6 nobody owned it.
    late = status(0, 100.7, {"a0": 0}, ["a0"], {"a0": 0.0}, {"a3": 0.0})
    (_, agv, detail), = check({2: gone, 0: late})["no_owner"]
    assert agv == "a3" and detail[0][3] == [0.0, 100.7] and detail[2][3] == [100.5, 100.6]


def test_the_region_statuses_of_a_hand_over_give_the_intervals():
    """A hand-over r2 -> r0 through `RegionControl`: every pair of statuses the two regions made
    (any ages) has no two commanders and no instant without an owner, and the old owner's status
    before the accept beside the new owner's after the release is an apparent case."""
    from agv_graph_control.control.regions import partition
    from agv_graph_control.control.region_control import RegionControl
    from agv_graph_control.control.stamped_state import StampedState
    from agv_graph_control.fleet.layout import FleetLayout
    from agv_graph_control.graph import load_graph

    lay = FleetLayout(load_graph("warehouse"))
    part = partition(lay, 2)
    edge_in = {r: next(e for k, e in enumerate(lay.edge_names)
                       if RegionControl(lay, part, r, IDS, 0.5).location(StampedState("a0", e, 0.0, 0.0, 0.0)) == r)
               for r in (0, 1)}
    ctl = {r: RegionControl(lay, part, r, IDS, 0.5) for r in (0, 1)}
    at = {"a0": StampedState("a0", edge_in[0], 0.0, 0.0, 1.0), "a3": StampedState("a3", edge_in[1], 0.0, 0.0, 1.0)}
    for c in ctl.values():
        c.start(at, 1.0)
    made = {0: [ctl[0].status(1.0)], 1: [ctl[1].status(1.0)]}
    at["a3"] = StampedState("a3", edge_in[0], 0.0, 0.0, 2.0)   # a3 crossed into region 0
    t = 2.0
    wire = ctl[1].plan(t, at) + ctl[1].outbox(t)
    for _ in range(6):                                          # offer, accept, release, ack
        t += 0.1
        wire = [x for to, m in wire for x in ctl[int(to[1:])].receive(to, m, t, at)]
        for r in (0, 1):
            made[r].append(ctl[r].status(t))
    assert ctl[0].side.owned.get("a3") == 1 and "a3" not in ctl[1].side.owned
    apparent = 0
    for s0 in made[0]:
        for s1 in made[1]:
            found = ownership_findings({0: s0, 1: s1}, IDS, 0.0)
            assert found["two_commanders"] == [] and found["no_owner"] == [], (s0, s1)
            apparent += len(found["apparent"])
    assert apparent > 0
    # The intervals survive a restart from the state file.
    assert made[0][-1]["commanding_since"]["a3"] > 2.0 and made[1][-1]["unowned_since"]["a3"] > 2.0


@pytest.mark.parametrize("old", [False, True])
def test_the_state_file_keeps_the_intervals(tmp_path, old):
    import json

    from agv_graph_control.control.regions import partition
    from agv_graph_control.control.region_control import RegionControl
    from agv_graph_control.control.stamped_state import StampedState
    from agv_graph_control.fleet.layout import FleetLayout
    from agv_graph_control.graph import load_graph

    lay = FleetLayout(load_graph("warehouse"))
    part = partition(lay, 2)
    f = tmp_path / "r.json"
    a = RegionControl(lay, part, 0, IDS, 0.5, f)
    at = {i: StampedState(i, lay.edge_names[0], 0.0, 0.0, 1.0) for i in IDS}
    a.start(at, 5.0)
    owned = sorted(a.side.owned)
    assert owned, "region 0 owns the AGVs docked on its first edge"
    if old:   # a state file written before the intervals were kept: they hold from the resume on
        d = json.loads(f.read_text())
        del d["since"]
        f.write_text(json.dumps(d))
    b = RegionControl(lay, part, 0, IDS, 0.5, f)
    assert b.load(9.0)
    st = b.status(10.0)
    assert st["stamp"] == 10.0 and sorted(st["commanding"]) == owned
    assert set(st["commanding_since"].values()) == {9.0 if old else 5.0}
