"""Region supervisors without ROS: two replicas of the live fleet controller, each commanding its own
AGVs, handing them over at the border through a lossy, duplicating, reordering wire; one region
killed and restarted from its state file and the other region's replica."""

from __future__ import annotations

import numpy as np
import pytest

from agv_graph_control.control.fleet_live import LiveFleet, YieldRule, ball, live_settings
from agv_graph_control.control.handover import owner
from agv_graph_control.control.kinematics import VehicleKinematics
from agv_graph_control.control.region_control import (RegionControl, decode, encode, HandoverMessageError,
                                                       ownership_findings)
from agv_graph_control.control.regions import explicit_partition, partition
from agv_graph_control.control.dispatch import OrderQueue
from agv_graph_control.control.stamped_state import SeparationWatch, StampedState, tables
from agv_graph_control.fleet.layout import FleetLayout
from agv_graph_control.fleet.simulator import docked_positions, start_stations
from agv_graph_control.graph import load_graph


def run_regions(tmp_path, agvs=6, duration=150.0, seed=0, loss=0.3, kill=None, vehicle_dt=0.05, k=2,
                state_lag=None, grant_delay=None, rule=YieldRule.PAIRWISE, layout="warehouse", late=None):
    """Two region supervisors over simulated vehicles; the wire loses ``loss`` of the hand-over
    messages, duplicates 20 % and delays each by 0-3 steps (reordering). ``kill``: (start, length)
    of region 1's death; it restarts from its state file and region 0's snapshot. ``state_lag``:
    region -> how many vehicle steps old the states it sees are (default 0: every region sees the
    newest); ``grant_delay``: region -> (low, high) of the uniform delay of its authorities to the
    vehicles (default 0.03 s). ``late``: (region, seconds): that region's supervisor comes up that
    long after the others' fresh start and joins the running fleet as the traffic node does
    (`TrafficNode._try_join`): every 0.1 s it holds one status of every other region (any of its
    last 2 s, the node's STATUS_CURRENT, each drawn at random: statuses of several writers arrive
    in any order and age), asks `RegionControl.join_refusal` with the union of their ``owned`` and
    the vehicles' held-authority stamps, and, once it says None, takes the replica of a running
    region (drawn at random): at once (made after that region's last step, as the node's answer
    between two steps) or at the next control step (one step old: the answer arrived after that
    region stepped again), when the refusal is asked again; then it restores the replica and calls
    `RegionControl.join`.
    Until then its controller hears every authority (`LiveFleet.record`) and answers no hand-over
    message (`receive` before the start: nothing). ``layout``: the graph (a name in config/graphs).

    Returns a dict of what was seen.
    """
    rng = np.random.default_rng(seed)
    g = load_graph(layout)
    ids = [f"a{i}" for i in range(agvs)]
    settings = live_settings(max_speed=2.0, max_acceleration=1.0, deceleration=4.0, dwell=1.0)
    lay = FleetLayout(g)
    part = partition(lay, k)
    edge, dist = docked_positions(lay, start_stations(lay, agvs, seed))
    veh = {a: VehicleKinematics(g, lay.edge_names[edge[k]], float(dist[k]), 2.0) for k, a in enumerate(ids)}
    t = 1000.0
    states = {a: (StampedState(a, v.edge, v.position, 0.0, t), 0.0) for a, v in veh.items()}
    plain = {a: s for a, (s, _) in states.items()}

    def new_region(r):
        fleet = LiveFleet(g, ids, settings)
        # The yield rule as the traffic node sets it (PAIRWISE); LOWEST_REGION: the rule before.
        fleet.yield_rule = rule if rule is not YieldRule.LOWEST_REGION or r == 0 else YieldRule.OFF
        ctl = RegionControl(lay, part, r, ids, settings.validity, tmp_path / f"region{r}.json")
        return fleet, ctl

    regions = {}
    late_r, late_after = (None, 0.0) if late is None else (int(late[0]), float(late[1]))
    for r in range(k):
        fleet, ctl = new_region(r)
        if r != late_r:
            fleet.start(t, states)
            ctl.start(plain, t)
        regions[r] = [fleet, ctl]
    jrng = np.random.default_rng(seed + 2000)   # the late region's draws: the scenario stays the same
    join = {"replica": None, "due": None, "refusals": [], "taken": None, "at": None, "from": None}
    queue = OrderQueue(lay, ids, stream="random:3", in_flight=agvs)
    watch = SeparationWatch(g)
    wire, pending = [], []
    seen = {"owners": {a: set() for a in ids}, "handovers": 0, "done": 0, "commanded_by_two": 0,
            "no_owner": 0, "moved_while_dead": set(), "stood_while_dead": set(), "moved_after": set(),
            "lost": 0, "both_commanded": [], "apparent": 0, "findings": [],
            "took": {a: [] for a in ids}, "back_to_older": [], "unowned_before_join": set(),
            "commanded_without_owner": set(), "moved_after_join": set(), "done_after_join": [],
            "owner_ties": set()}
    lag = {r: int((state_lag or {}).get(r, 0)) for r in range(k)}
    history = []
    # Each region's statuses of the last 0.8 s: a watcher holding, of every region, one of them
    # (any age: statuses of two writers arrive in any order) must find no two commanders and no
    # AGV without an owner (`ownership_findings`), where two lists naming one AGV are common.
    made = {r: [] for r in range(k)}
    heard = {r: [] for r in range(k)}   # the last 2 s of them: what a late region may hold (STATUS_CURRENT)
    pick = np.random.default_rng(seed + 1000)   # its own draws: the scenario stays the same
    dead = False
    dead_owned = set()
    pos_at_kill = {}
    per_step = int(round(0.1 / vehicle_dt))
    for step in range(int(duration / vehicle_dt)):
        t = round(t + vehicle_dt, 6)
        rel = t - 1000.0
        for a, v in veh.items():
            v.follow(vehicle_dt, 4.0, v.authority_valid(t))
            states[a] = (StampedState(a, v.edge, v.position, v.velocity, t), v.held_stamp)
            watch.add(states[a][0])
        history = history[-max(lag.values()):] + [dict(states)] if max(lag.values()) else [dict(states)]
        for _, gr, r_from, epoch in sorted([p for p in pending if p[0] <= t], key=lambda p: p[0]):
            if veh[gr.agv_id].offer(gr.authority, gr.speeds, t, 4.0) is None:
                took = seen["took"][gr.agv_id]
                if took and epoch < took[-1][2]:
                    # The vehicle took an authority of an older owner after one of a newer owner.
                    seen["back_to_older"].append((gr.agv_id, t, took[-1], (r_from, gr.authority.stamp, epoch)))
                took.append((r_from, gr.authority.stamp, epoch))
            for r, (fleet, _) in regions.items():
                if not (dead and r == 1):
                    fleet.record(gr.agv_id, gr.authority)   # also a late region's, before it joins
        pending = [p for p in pending if p[0] > t]
        if kill and not dead and kill[0] <= rel < kill[0] + kill[1]:
            dead = True
            dead_owned = set(regions[1][1].side.owned)
            pos_at_kill = {a: (veh[a].edge, veh[a].position) for a in ids}
        if dead and "settled" not in seen and rel >= kill[0] + 2.0:
            # 2 s after the kill every authority region 1 granted has expired: its AGVs stand.
            seen["settled"] = {a: (veh[a].edge, veh[a].position) for a in ids}
        if dead and rel >= kill[0] + kill[1]:
            dead = False
            for a in ids:
                moved = (veh[a].edge, veh[a].position) != seen["settled"][a]
                (seen["moved_while_dead"] if moved else seen["stood_while_dead"]).add(a)
            # Restart: ownership from the state file, the method from region 0's replica.
            fleet, ctl = new_region(1)
            assert ctl.load()
            fleet.restore(regions[0][0].snapshot())
            regions[1] = [fleet, ctl]
            seen["resumed_owned"] = set(ctl.side.owned)
            seen["restart_step"] = step
            pos_at_kill = {a: (veh[a].edge, veh[a].position) for a in ids}
        if step % per_step:
            continue
        plain = {a: s for a, (s, _) in states.items()}
        seen_by = {r: history[max(0, len(history) - 1 - lag[r])] for r in range(k)}
        plain_by = {r: {a: s for a, (s, _) in x.items()} for r, x in seen_by.items()}
        # The wire: deliver what is due (shuffled, some lost, some twice).
        due = [w for w in wire if w[0] <= step]
        wire = [w for w in wire if w[0] > step]
        rng.shuffle(due)
        if late_r is not None and join["at"] is None and rel >= late_after:
            _try_join(regions, late_r, heard, seen_by[late_r], t, step, per_step, settings, jrng, join)
            if join["at"] is not None:
                seen["join"] = join
                seen["at_join"] = {a: (veh[a].edge, veh[a].position) for a in ids}
        live = {r: v for r, v in regions.items() if not (dead and r == 1) and v[1].started}
        for _, text in due:
            if rng.random() < loss:
                seen["lost"] += 1
                continue
            to, m = decode(text)
            for _ in range(2 if rng.random() < 0.2 else 1):
                for r, (fleet, ctl) in live.items():
                    for back_to, answer in ctl.receive(to, m, t, plain_by[r]):
                        wire.append((step + per_step * int(rng.integers(1, 4)), encode(back_to, answer)))
        ref = next(f for f, _ in live.values())   # region 0's replica, or the first running one
        stations = {a: ref.agv_status(k)["station"] if ref.order_of(a) is None else None
                    for k, a in enumerate(ids)}
        queue.assign(stations, t)
        commanders = {a: [] for a in ids}
        for r, (fleet, ctl) in live.items():
            for a, o in queue.assignments().items():
                if o is not None:
                    fleet.assign(a, o["order"], o["pick"], o["drop"], o["stage"])
            for to, m in ctl.plan(t, plain_by[r]) + ctl.outbox(t):
                wire.append((step + per_step * int(rng.integers(1, 4)), encode(to, m)))
            mine = ctl.commanding(t)   # with since when, for the yield rule's hand-over guards
            for a in mine:
                commanders[a].append(r)
            res = fleet.step(t, seen_by[r], commanded=mine)
            ctl.note_commands([gr.agv_id for gr in res.grants], t)
            lo, hi = (grant_delay or {}).get(r, (0.03, 0.03))
            pending += [(t + (lo if hi == lo else float(pick.uniform(lo, hi))), gr, r, ctl.side.owned.get(gr.agv_id, -1))
                        for gr in res.grants]
            for ev in res.events:
                if ev["agv"] in ctl.side.owned:
                    queue.on_progress(ev, t)
                    seen["done"] += ev["event"] == "done"
                    if ev["event"] == "done" and join["at"] is not None:
                        seen["done_after_join"].append((ev["agv"], r))
        seen["commanded_by_two"] += sum(len(c) > 1 for c in commanders.values())
        for r, (_, ctl) in live.items():
            made[r] = made[r][-7:] + [ctl.status(t)]
            heard[r] = heard[r][-19:] + [made[r][-1]]
        if not dead and "restart_step" not in seen:
            found = ownership_findings({r: x[int(pick.integers(len(x)))] for r, x in made.items() if x}, ids)
            # Before a late region joins, the AGVs docked in it have no owner (nobody commands them).
            seen["findings"] += found["two_commanders"] + (found["no_owner"] if late_r is None or join["at"] else [])
            seen["apparent"] += len(found["apparent"]) + len(found["apparent_no_owner"])
        sides = [ctl.side for _, ctl in regions.values()]
        if late_r is not None and join["at"] is not None:
            for a in ids:   # exactly one owner: the highest epoch held by one region only
                epochs = [x.owned[a] for x in sides if a in x.owned]
                if epochs and epochs.count(max(epochs)) > 1:
                    seen["owner_ties"].add(a)
        for a in ids:
            o = owner(a, sides)
            if o is None and late_r is not None and join["at"] is None:
                seen["unowned_before_join"].add(a)
                if veh[a].held_stamp > 0.0:
                    seen["commanded_without_owner"].add(a)   # the join's premise broken
            elif o is None:
                seen["no_owner"] += 1
            else:
                seen["owners"][a].add(o)
        if join["at"] is not None:
            for a in join["taken"]:
                if (veh[a].edge, veh[a].position) != seen["at_join"][a]:
                    seen["moved_after_join"].add(a)
        if "restart_step" in seen:
            for a in seen["resumed_owned"]:
                if (veh[a].edge, veh[a].position) != pos_at_kill[a]:
                    seen["moved_after"].add(a)
    seen["handovers"] = sum(ctl.handovers_in for _, ctl in regions.values())
    seen["least"] = watch.least
    seen["min_separation"] = settings.min_separation
    seen["dead_owned"] = dead_owned
    seen["queue"] = queue
    return seen


def _try_join(regions, late, heard, states, t, step, per_step, settings, rng, join):
    """One control step of the late region before it has joined, as `TrafficNode._try_join`: the
    others' statuses (one of each, of any age among their last), the refusal, the replica asked for
    and restored, the join. Fills ``join`` (``at``: the time it joined)."""
    fleet, ctl = regions[late]
    others = [r for r in regions if r != late]
    held = {r: heard[r][int(rng.integers(len(heard[r])))] for r in others}
    elsewhere = set().union(*(set(d["owned"]) for d in held.values()))
    epochs = {}
    for d in held.values():
        for a, e in d["epochs"].items():
            epochs[a] = max(e, epochs.get(a, -1))
    why = ctl.join_refusal(states, elsewhere, t, settings.validity + 1.0)
    if why is not None:
        join["refusals"].append((t, why))
        return
    if join["replica"] is None:
        src = others[int(rng.integers(len(others)))]
        join["replica"], join["from"] = regions[src][0].snapshot(), src
        join["due"] = step + per_step * int(rng.integers(0, 2))
    if step < join["due"]:
        return
    fleet.restore(join["replica"])
    plain = {a: s for a, (s, _) in states.items()}
    join["taken"] = ctl.join(plain, elsewhere, t, epochs)
    join["at"], join["elsewhere"] = t, elsewhere
    # AGVs of other regions located here at the join: the join must leave them to their owners.
    join["passed_over"] = sorted(a for a, s in plain.items() if ctl.location(s) == late and a not in join["taken"])


def test_two_regions_hand_agvs_over_under_loss_with_one_owner_and_the_separation_kept(tmp_path):
    seen = run_regions(tmp_path, agvs=6, duration=60.0, seed=0, loss=0.3)
    assert seen["lost"] > 0
    assert seen["least"] >= seen["min_separation"] - 1e-9, seen["least"]
    assert seen["commanded_by_two"] == 0 and seen["no_owner"] == 0
    # The regions' statuses, combined at random ages, show no overlap, where the lists alone would.
    assert seen["findings"] == [] and seen["apparent"] > 0, (seen["findings"][:3], seen["apparent"])
    # No vehicle took an authority of an older owner after one of a newer owner.
    assert seen["back_to_older"] == [] and all(seen["took"].values())


def test_a_lagging_region_and_late_authorities_never_send_a_vehicle_back_to_its_old_owner(tmp_path):
    """Region 1 sees every state 0.15 s late and region 0's authorities reach the vehicles 0.01-0.15 s
    after they were granted (reordered against region 1's): the vehicles take authorities newest
    stamp first (`VehicleKinematics.offer`), and the authorities they take of successive owners are
    never back to an older one, the separation holds, no two commanders, every hand-over done."""
    seen = run_regions(tmp_path, agvs=6, duration=40.0, seed=0, loss=0.3, state_lag={1: 3},
                       grant_delay={0: (0.01, 0.15)})
    assert seen["least"] >= seen["min_separation"] - 1e-9, seen["least"]
    assert seen["commanded_by_two"] == 0 and seen["no_owner"] == 0 and seen["findings"] == []
    assert seen["handovers"] >= 2, seen["handovers"]
    assert seen["back_to_older"] == [], seen["back_to_older"][:3]
    # Both regions' authorities reached vehicles handed over between them.
    assert any(len({r for r, _, _ in took}) == 2 for took in seen["took"].values()), seen["took"]
    assert seen["handovers"] >= 1
    assert any(len(o) == 2 for o in seen["owners"].values()), seen["owners"]
    assert seen["done"] >= 2, seen["done"]


def test_three_regions_hand_agvs_over_under_loss_with_one_owner_and_the_separation_kept(tmp_path):
    seen = run_regions(tmp_path, agvs=6, duration=60.0, seed=0, loss=0.3, k=3)
    assert seen["lost"] > 0
    assert seen["least"] >= seen["min_separation"] - 1e-9, seen["least"]
    assert seen["commanded_by_two"] == 0 and seen["no_owner"] == 0
    assert seen["findings"] == [] and seen["apparent"] > 0, (seen["findings"][:3], seen["apparent"])
    assert seen["back_to_older"] == []
    owners = {r for o in seen["owners"].values() for r in o}
    assert owners == {"r0", "r1", "r2"}, seen["owners"]          # every region commanded AGVs
    assert sum(len(o) >= 2 for o in seen["owners"].values()) >= 2, seen["owners"]
    assert seen["done"] >= 2, seen["done"]


def test_a_killed_region_stops_its_agvs_the_other_goes_on_and_the_restart_resumes(tmp_path):
    seen = run_regions(tmp_path, agvs=6, duration=50.0, seed=1, loss=0.2, kill=(20.0, 8.0))
    assert seen["least"] >= seen["min_separation"] - 1e-9, seen["least"]
    assert seen["commanded_by_two"] == 0 and seen["no_owner"] == 0
    # The dead region's AGVs stood still once their authorities expired (2 s after the kill on),
    # the restart took them back from the state file, the other region's AGVs went on, and the
    # restarted region's moved again.
    assert seen["dead_owned"], "region 1 owned no AGV when it was killed"
    assert seen["resumed_owned"] == seen["dead_owned"]
    assert seen["dead_owned"] <= seen["stood_while_dead"], seen
    assert seen["moved_while_dead"] - seen["dead_owned"], seen
    assert seen["moved_after"], seen


def test_the_envelope_ball_and_the_partition_refusals():
    g = load_graph("warehouse")
    lay = FleetLayout(g)
    tab = tables(g)
    e = lay.edge_names[0]
    reg = ball(g, e, 0.5, 3.0)
    rng = np.random.default_rng(0)
    names = list(lay.edge_names)
    for _ in range(300):
        f = names[int(rng.integers(len(names)))]
        p = float(rng.uniform(0.0, tab.ends[f][2]))
        inside = any(n == f and lo - 1e-9 <= p <= hi + 1e-9 for n, lo, hi in reg)
        assert inside == (tab.distance(e, 0.5, f, p) <= 3.0 + 1e-9) or abs(tab.distance(e, 0.5, f, p) - 3.0) < 1e-6
    p2 = partition(lay, 2)
    groups = [[lay.vertex_names[v] for v in np.flatnonzero(p2.vertex_region == r)] for r in range(2)]
    ex = explicit_partition(lay, groups)
    assert np.array_equal(ex.vertex_region, p2.vertex_region) and np.array_equal(ex.border, p2.border)
    with pytest.raises(ValueError, match="not a vertex"):
        explicit_partition(lay, [groups[0] + ["nowhere"], groups[1]])
    with pytest.raises(ValueError, match="in no region"):
        explicit_partition(lay, [groups[0], groups[1][:-1]])
    with pytest.raises(ValueError, match="regions 0 and 1"):
        explicit_partition(lay, [groups[0], groups[1] + groups[0][:1]])
    split = [groups[0][:1] + groups[1][:1], groups[0][1:] + groups[1][1:]]
    with pytest.raises(ValueError, match="not connected"):
        explicit_partition(lay, split)
    with pytest.raises(HandoverMessageError, match="kind"):
        decode('{"kind": "steal", "agv": "a0", "epoch": 1, "sender": "r0", "to": "r1"}')
    with pytest.raises(HandoverMessageError, match="epoch"):
        decode('{"kind": "offer", "agv": "a0", "epoch": -1, "sender": "r0", "to": "r1"}')


def test_a_region_state_file_of_another_region_is_refused(tmp_path):
    g = load_graph("warehouse")
    lay = FleetLayout(g)
    part = partition(lay, 2)
    ids = ["a0", "a1"]
    f = tmp_path / "r.json"
    a = RegionControl(lay, part, 0, ids, 0.5, f)
    a.start({"a0": StampedState("a0", lay.edge_names[0], 0.0, 0.0, 1.0),
             "a1": StampedState("a1", lay.edge_names[1], 0.0, 0.0, 1.0)})
    b = RegionControl(lay, part, 1, ids, 0.5, f)
    with pytest.raises(ValueError, match="region 0 of 2"):
        b.load()
    c = RegionControl(lay, part, 0, ids, 0.5, f)
    assert c.load() and c.side.owned == a.side.owned
    with pytest.raises(ValueError, match="give 0 to 1"):
        RegionControl(lay, part, 2, ids, 0.5)


def test_an_agv_that_comes_back_before_the_ack_has_one_owner_and_one_commander():
    # A hands x to B, B's ack is lost; x comes back: B offers it to A, which takes it at a higher
    # epoch while its own release is still unacknowledged. A must command x again, and a late copy
    # of A's old release must not give x back to B.
    from agv_graph_control.control.handover import Message, RegionSide

    a, b = RegionSide("A", 0.0), RegionSide("B", 0.0)
    a.take_initial("x")
    a.offer("x", "B")
    (_, offer1), = a.outbox(0.0)
    (_, accept1), = b.receive(offer1, 0.1)
    (_, release1), = a.receive(accept1, 0.2)
    b.receive(release1, 0.3)            # B owns x at epoch 1; its ack is lost
    assert owner("x", [a, b]) == "B" and b.commands("x", 0.3) and not a.commands("x", 0.3)
    b.offer("x", "A")
    (_, offer2), = b.outbox(1.0)
    (_, accept2), = a.receive(offer2, 1.1)
    (_, release2), = b.receive(accept2, 1.2)
    (_, ack2), = a.receive(release2, 1.3)
    b.receive(ack2, 1.4)
    assert owner("x", [a, b]) == "A" and a.commands("x", 1.4) and not b.commands("x", 1.4)
    assert a.outbox(1.5) == [] and "x" not in b.owned
    # The late copy of A's first release reaches B: acknowledged, not taken.
    assert b.receive(release1, 1.6) == [("A", Message("ack", "x", release1.epoch, "B"))]
    assert "x" not in b.owned and a.commands("x", 1.6)
    a.receive(Message("ack", "x", release1.epoch, "B"), 1.7)
    assert owner("x", [a, b]) == "A" and a.commands("x", 1.7)


#: (layout, regions, the late region, its delay (s), seed, whether an AGV of another region stands
#: in the late region when it joins). Measured 2026-12-16 (30 s runs): the cases marked True have
#: one or more AGVs of another region in the late region at the join (the join must leave them).
LATE_CASES = [
    ("warehouse", 2, 0, 1.5, 0, False),
    ("warehouse", 2, 0, 5.0, 2, True),
    ("warehouse", 2, 1, 8.0, 1, True),
    ("warehouse", 3, 0, 5.0, 1, True),
    ("warehouse", 3, 2, 1.5, 1, False),
    ("warehouse", 3, 2, 8.0, 2, True),
    ("loop_spurs", 2, 0, 8.0, 1, True),
    ("loop_spurs", 2, 1, 1.5, 2, False),
    ("loop_spurs", 3, 0, 5.0, 1, True),
    ("loop_spurs", 3, 2, 5.0, 0, False),
]


#: The cases `make test` runs (one of each layout with an AGV passing over, one without); the
#: others are the `extended` tier's.
LATE_IN_MAKE_TEST = (1, 3, 6, 7)


@pytest.mark.parametrize("layout,k,late,delay,seed,passes_over", [
    pytest.param(*c, id=f"{c[0]}-k{c[1]}-late{c[2]}-{c[3]}s-seed{c[4]}",
                 marks=() if i in LATE_IN_MAKE_TEST else pytest.mark.extended) for i, c in enumerate(LATE_CASES)])
def test_a_region_that_comes_up_late_joins_with_one_owner_per_agv_and_the_separation_kept(
        tmp_path, layout, k, late, delay, seed, passes_over):
    """The join (docs/ros.md, "Regions", "Starting, and a region that comes up late"): the other
    regions start afresh without region ``late``; ``delay`` s later it joins as the node does
    (`_try_join`: statuses of random ages, `join_refusal`, a running region's replica, `join`).
    Before the join the AGVs nobody owns are exactly those docked in the late region, and none of
    them ever holds an authority; the join takes exactly those, and leaves the AGVs of other regions
    that drove in meanwhile to their owners (which hand them over once it answers). At every step
    the separation holds and no AGV has two commanders; after the join every AGV has exactly one
    owner (the region statuses, at random ages, agree), and every AGV it took moves again."""
    seen = run_regions(tmp_path, agvs=6, duration=40.0, seed=seed, loss=0.3, k=k, layout=layout,
                       late=(late, delay))
    assert "join" in seen, "the late region never joined"
    join = seen["join"]
    assert join["at"] - 1000.0 >= delay - 1e-9 and join["refusals"] == [], join["refusals"][:3]
    assert seen["least"] >= seen["min_separation"] - 1e-9, seen["least"]
    assert seen["commanded_by_two"] == 0 and seen["no_owner"] == 0 and seen["owner_ties"] == set(), seen
    assert seen["findings"] == [], seen["findings"][:3]
    assert seen["commanded_without_owner"] == set(), seen["commanded_without_owner"]
    assert set(join["taken"]) == seen["unowned_before_join"] and join["taken"], (join, seen["unowned_before_join"])
    assert not set(join["taken"]) & join["elsewhere"]
    assert bool(join["passed_over"]) == passes_over, join["passed_over"]
    assert set(join["taken"]) <= seen["moved_after_join"], (join["taken"], seen["moved_after_join"])
    assert seen["back_to_older"] == [], seen["back_to_older"][:3]

