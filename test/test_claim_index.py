"""The traffic supervisor's claim checks, linear in the fleet size, give the all-pairs answers.

* `NearPositions.within` lists exactly the positions within a radius (up to rounding), on the
  warehouse and on random layouts of each family;
* `forbidden_intervals` and `ball`, which now visit only the edges near the region, give what the
  loop over every edge gives (the reference loops are copied here from before the change);
* `LiveFleet.claims` with the index (`ClaimBook`) gives the claims of the all-pairs test, for
  every AGV of live runs with ledgers, foreign AGVs, old states and unknown authorities, and two
  fleets stepping on the same states, one with the index and one without, grant the same
  authorities at every step;
* the envelope of a foreign AGV farther than the grant's reach, but whose envelope comes within
  it, is claimed (the all-pairs test dropped it; the authority then came within min_separation of
  what the other region may grant).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from agv_graph_control.control.fleet_live import ClaimBook, LiveFleet, YieldRule, ball
from agv_graph_control.control.kinematics import Motion
from agv_graph_control.control.movement_authority import forbidden_intervals, region_distance
from agv_graph_control.control.near_positions import NearPositions
from agv_graph_control.control.stamped_state import StampedState, tables
from agv_graph_control.fleet.layout import FleetLayout
from agv_graph_control.fleet.random_layouts import random_layout
from agv_graph_control.graph import load_graph

sys.path.insert(0, str(Path(__file__).parent))
from test_fleet_replica import LiveRun  # noqa: E402


def _graphs():
    return [load_graph("warehouse")] + [random_layout(seed, 40, kind)
                                        for seed, kind in ((1, "grid"), (2, "ring"), (3, "planar"))]


def _random_point(rng, graph):
    names = graph.edge_names
    e = names[int(rng.integers(len(names)))]
    length = float(graph.edges[e].length)
    r = rng.random()
    return e, (0.0 if r < 0.1 else length if r < 0.2 else float(rng.uniform(0.0, length)))


@pytest.mark.parametrize("k", range(4))
def test_near_positions_lists_exactly_the_positions_within_the_radius(k):
    g = _graphs()[k]
    rng = np.random.default_rng(k)
    lay, tab = FleetLayout(g), tables(g)
    pts = [_random_point(rng, g) for _ in range(150)]
    near = NearPositions(lay, [e for e, _ in pts], [d for _, d in pts])
    hits = 0
    for _ in range(150):
        e, d = _random_point(rng, g)
        dist = [tab.distance(e, d, f, x) for f, x in pts]
        # Random radii, and radii exactly at a position's distance (the boundary is in the ball).
        for radius in (float(rng.uniform(0.0, 12.0)), dist[int(rng.integers(len(pts)))], 0.0):
            got = near.within(e, d, radius)
            want = [j for j, x in enumerate(dist) if x <= radius]
            assert set(want) <= set(got), (e, d, radius)
            assert all(dist[j] <= radius + 1e-6 for j in got), (e, d, radius)
            assert got == sorted(set(got))
            hits += len(want)
    assert hits > 1000   # not vacuous: many positions found


@pytest.mark.parametrize("k", range(4))
def test_forbidden_intervals_and_balls_visit_only_near_edges_with_the_same_result(k):
    g = _graphs()[k]
    rng = np.random.default_rng(10 + k)
    spans = 0
    for _ in range(300):
        region = []
        for _ in range(int(rng.integers(1, 5))):
            e, d = _random_point(rng, g)
            length = float(g.edges[e].length)
            hi = d if rng.random() < 0.3 else min(length, d + float(rng.uniform(0.0, 3.0)))
            region.append((e, d, hi))
        radius = float(rng.choice([0.0, 0.3, 0.8, float(rng.uniform(0.0, 6.0))]))
        every = tables(g).ends   # the loop over every edge that the near edges replace
        got, want = forbidden_intervals(g, region, radius), forbidden_intervals(g, region, radius, edges=every)
        assert got == want and list(got) == list(want)
        spans += sum(map(len, got.values()))
        e, d = _random_point(rng, g)
        assert ball(g, e, d, radius) == ball(g, e, d, radius, edges=every)
    assert spans > 300


def _variants(run, rng, states):
    """The states of a run as the claim checks meet them: all commanded, or a region's share with
    old states, unknown held authorities and the yield rule."""
    yield states, None
    ids = run.ids
    # Some taken from another region lately (since when: the hand-over guards of the yield rule).
    mine = {a: (-np.inf if rng.random() < 0.6 else states[a][0].stamp - float(rng.choice([0.0, 0.3, 2.0])))
            for a in ids if rng.random() < 0.5}
    varied = {}
    for a, (st, held) in states.items():
        age = float(rng.choice([0.0, 0.0, 0.1, 0.4, 1.5]))
        if rng.random() < 0.15:
            held = st.stamp - 0.05          # an authority no ledger here knows
        varied[a] = (StampedState(a, st.edge, st.position, st.velocity, st.stamp - age), held)
    yield varied, mine


@pytest.mark.parametrize("seed", [0, 1])
def test_indexed_claims_are_the_all_pairs_claims(seed):
    """Over a live run of 12 AGVs: at every 4th step, for every AGV and every state variant, the
    claims with the index equal those of the all-pairs test; two fleets, one with the index, step
    on the same states and grant the same authorities every step."""
    run = LiveRun(agvs=12, seed=seed, staging=False)
    plain = LiveFleet(run.g, run.ids, run.settings)
    plain.claim_index = False
    plain.start(run.t, run.states())
    rng = np.random.default_rng(seed)
    s = run.settings
    v = s.fleet.max_speed
    compared = pruned = kept = 0
    for step in range(240):
        ours, theirs = run.tick([run.fleet, plain])
        assert ours == theirs, step
        if step % 4:
            continue
        for states, mine in _variants(run, rng, run.states()):
            for rule in (tuple(YieldRule) if mine is not None else (YieldRule.OFF,)):
                run.fleet.yield_rule = rule
                for a in run.ids:
                    st = states[a][0]
                    for reach in (v * s.validity + v * v / (2 * s.deceleration) + 2 * abs(st.velocity) * s.validity
                                  + s.min_separation + 1e-6, float(rng.uniform(0.0, 8.0))):
                        book = ClaimBook(run.fleet, states, mine)
                        run.fleet.claim_index = False
                        want = run.fleet.claims(a, states, reach, mine)
                        run.fleet.claim_index = True
                        got = run.fleet.claims(a, states, reach, mine, book)
                        assert got == want and list(got) == list(want), (step, a, reach, mine)
                        compared += 1
                        kept += len(want)
                        pruned += len(run.ids) - 1 - len(book.candidates(a, st, reach))
        run.fleet.yield_rule = YieldRule.OFF
    assert compared > 1000 and kept > 500      # claims were found, and compared
    assert pruned > compared * 3               # and the index left most AGVs out


def test_a_foreign_envelope_beyond_the_reach_but_within_it_by_its_radius_is_claimed():
    """a stands on front1 commanded towards b; b, of another region, comes the other way at v_max
    from farther than the grant's reach but closer than reach plus its envelope radius. Its
    envelope is claimed, and a's authority keeps min_separation from it (the all-pairs test
    before left the envelope out: the authority ran 1.5 m towards b, into what b's region may
    grant b)."""
    run = LiveRun(agvs=2, seed=0, staging=False)
    fleet, (a, b), t = run.fleet, run.ids, run.t
    s = fleet.settings
    v = s.fleet.max_speed
    st = StampedState(a, "front1", 1.0, 0.0, t)
    reach = v * s.validity + v * v / (2 * s.deceleration) + s.min_separation + 1e-6
    r = fleet.envelope_radius(t, t)
    d = reach + 0.5 * r
    assert d - r < reach < d and 1.0 + d < 8.0
    sb = StampedState(b, "front1", 1.0 + d, -v, t)
    states = {a: (st, 0.0), b: (sb, 0.0)}
    for index in (True, False):
        fleet.claim_index = index
        assert fleet.claims(a, states, reach, commanded={a}).get(b) == ball(run.g, "front1", 1.0 + d, r)
        g = fleet._grant(a, st, Motion("front1", v), states, {a})
        assert region_distance(run.g, g.authority.intervals(), ball(run.g, "front1", 1.0 + d, r)) \
            >= s.min_separation - 1e-9
        assert g.authority.limit[1] < 1.0 + d - r - s.min_separation + 1e-6
        fleet.ledgers[a].granted.clear()
    fleet.claim_index = True
