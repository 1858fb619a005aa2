"""Movement authorities: message layout, routes, clipping, the vehicle's braking, the ledger,
and separation under random delay, loss, duplication and reordering (a pure simulation)."""

from __future__ import annotations

import math
import random

import pytest

from agv_graph_control.control.kinematics import Motion, VehicleKinematics
from agv_graph_control.control.movement_authority import (AuthorityError, AuthorityLedger, MovementAuthority,
                                                          Segment, authority_from_lists, grant,
                                                          region_distance, route_speeds, separating_speed,
                                                          stopping_distance)
from agv_graph_control.control.stamped_state import StampedState, separation_at_common_time
from agv_graph_control.graph import load_graph

DECEL = 8.0


@pytest.fixture(scope="module")
def Y():
    return load_graph("Y")


def test_stopping_distance():
    assert stopping_distance(1.0, 8.0) == pytest.approx(1 / 16)
    assert stopping_distance(0.5, math.inf) == 0.0


def test_authority_round_trips_through_the_message_lists(Y):
    a = MovementAuthority((Segment("e1", 0.5, 0.0), Segment("e3", 0.0, 0.2)), 12.5, 0.4)
    names, positions, effort = a.to_lists()
    assert (names, positions, effort) == (["e1", "e3"], [0.5, 0.0, 0.0, 0.2], [0.4])
    b = authority_from_lists(names, positions, effort, 12.5, Y)
    assert b == a and b.expiry == pytest.approx(12.9) and b.limit == ("e3", 0.2)
    assert b.length == pytest.approx(0.7)


@pytest.mark.parametrize("names, positions, effort, words", [
    (["e1"], [], [0.4], "carries no movement authority"),
    (["e1"], [0.1], [0.4], "2 positions \\(from, to\\) per route edge"),
    (["e1"], [0.1, 0.5], [], "validity as effort"),
    (["e1"], [0.1, 0.5], [float("nan")], "validity nan"),
    (["e1"], [0.1, 5.0], [0.4], "route distance 5.0 is off edge 'e1'"),
    (["e1", "e2"], [0.1, 0.5, 0.0, 0.3], [0.4], "'e1' and 'e2' do not join"),
    (["e1", "e2", "e3"], [0.1, 0.0, 0.0, 1.0, 1.0, 0.0], [0.4], "1 to 2 route edges"),
])
def test_malformed_authorities_are_refused(Y, names, positions, effort, words):
    with pytest.raises(AuthorityError, match=words):
        authority_from_lists(names, positions, effort, 1.0, Y)


def _state(i, edge, pos, vel=0.0, stamp=1.0):
    return StampedState(i, edge, pos, vel, stamp)


def test_grant_runs_through_the_junction_when_the_other_agv_is_far(Y):
    a, m = grant(Y, _state("x", "e1", 0.5, -1.0), Motion("e1", -1.0, "e3", 1.0), {"y": [("e2", 0.2, 0.2)]},
                 0.05, 0.5, DECEL, 1.0)
    assert a.segments == (Segment("e1", 0.5, 0.0), Segment("e3", 0.0, pytest.approx(0.0625)))
    assert m.next_edge == "e3" and route_speeds(a, m) == [-1.0, 1.0]


def test_grant_stops_short_of_another_claim(Y):
    # y 0.02 from v0 on e2: x may come no closer than 0.05 to it, so it stops 0.03 before v0.
    a, m = grant(Y, _state("x", "e1", 0.5, -1.0), Motion("e1", -1.0, "e3", 1.0), {"y": [("e2", 0.02, 0.02)]},
                 0.05, 0.5, DECEL, 1.0)
    assert a.segments == (Segment("e1", 0.5, pytest.approx(0.03)),)
    assert m.next_edge is None
    assert region_distance(Y, a.intervals(), [("e2", 0.02, 0.02)]) == pytest.approx(0.05)


def test_grant_below_min_separation_allows_only_moving_away(Y):
    claim = {"y": [("e1", 0.52, 0.52)]}
    towards, _ = grant(Y, _state("x", "e1", 0.5), Motion("e1", 1.0), claim, 0.05, 0.5, DECEL, 1.0)
    assert towards.length == pytest.approx(0.0, abs=1e-8)
    away, _ = grant(Y, _state("x", "e1", 0.5), Motion("e1", -1.0), claim, 0.05, 0.5, DECEL, 1.0)
    assert away.length == pytest.approx(0.5)  # to v0: the motion names no next edge


def test_grant_inside_or_on_another_claim_allows_no_route_into_it(Y):
    # x stands inside y's claim (a late state, an overlap at start): a radius of "no closer than
    # now" is 0 there, which must not mean "no constraint" (it granted a route through y).
    inside = {"y": [("e1", 0.4, 0.9)]}
    for speed in (1.0, -1.0):
        a, _ = grant(Y, _state("x", "e1", 0.5), Motion("e1", speed), inside, 0.05, 0.5, DECEL, 1.0)
        assert a.length == pytest.approx(0.0, abs=1e-8), speed
    # On the claim's end: into it refused, away from it granted.
    end = {"y": [("e1", 0.5, 0.9)]}
    into, _ = grant(Y, _state("x", "e1", 0.5), Motion("e1", 1.0), end, 0.05, 0.5, DECEL, 1.0)
    assert into.length == pytest.approx(0.0, abs=1e-8)
    away, _ = grant(Y, _state("x", "e1", 0.5), Motion("e1", -1.0), end, 0.05, 0.5, DECEL, 1.0)
    assert away.length == pytest.approx(0.5)
    # At the junction, on a claim that reaches v0 along e2: onto e2 refused, out along e1 granted.
    at_v0 = {"y": [("e2", 0.0, 0.3)]}
    onto, _ = grant(Y, _state("x", "e1", 0.0), Motion("e2", 1.0), at_v0, 0.05, 0.5, DECEL, 1.0)
    assert onto.length == pytest.approx(0.0, abs=1e-8)
    out, _ = grant(Y, _state("x", "e1", 0.0), Motion("e1", 1.0), at_v0, 0.05, 0.5, DECEL, 1.0)
    assert out.length > 0.4


def test_vehicle_stops_at_or_before_the_limit_and_brakes_at_its_deceleration(Y):
    k = VehicleKinematics(Y, "e1", 0.1, max_speed=1.0)
    a = MovementAuthority((Segment("e1", 0.1, 0.6),), 1.0, 10.0)
    assert k.offer(a, [1.0], 1.0, DECEL) is None
    trace = []
    for _ in range(400):
        k.follow(0.005, DECEL)
        trace.append((k.position, k.velocity))
    assert max(p for p, _ in trace) <= 0.6 + 1e-12
    assert k.position == pytest.approx(0.6, abs=1e-3) and k.velocity == 0.0
    speeds = [v for _, v in trace]
    assert max(speeds) == pytest.approx(1.0)
    # Braking from 1.0 takes at least 1/DECEL seconds: no faster than the deceleration.
    drops = [a - b for a, b in zip(speeds[:-1], speeds[1:])]
    assert max(drops[:-1]) <= DECEL * 0.005 + 1e-9


def test_vehicle_brakes_within_its_stopping_distance_without_go(Y):
    k = VehicleKinematics(Y, "e2", 0.1, max_speed=1.0)
    k.offer(MovementAuthority((Segment("e2", 0.1, 1.0),), 1.0, 10.0), [1.0], 1.0, DECEL)
    for _ in range(50):
        k.follow(0.005, DECEL)
    start = k.position
    assert k.velocity == pytest.approx(1.0)
    while k.velocity > 0:
        k.follow(0.005, DECEL, go=False)
    assert k.position - start <= stopping_distance(1.0, DECEL) + 0.005


def test_vehicle_takes_only_newer_unexpired_authorities_that_cover_it(Y):
    k = VehicleKinematics(Y, "e1", 0.5, max_speed=1.0)
    a = MovementAuthority((Segment("e1", 0.5, 0.9),), 2.0, 0.5)
    assert k.offer(a, [1.0], 2.1, DECEL) is None and k.held_stamp == 2.0
    assert k.offer(a, [1.0], 2.1, DECEL) == "outdated"
    assert k.offer(MovementAuthority((Segment("e1", 0.5, 0.9),), 1.5, 0.5), [1.0], 2.1, DECEL) == "outdated"
    assert k.offer(MovementAuthority((Segment("e1", 0.5, 0.9),), 3.0, 0.5), [1.0], 3.6, DECEL) == "expired"
    why = k.offer(MovementAuthority((Segment("e2", 0.2, 0.9),), 3.0, 0.5), [1.0], 3.1, DECEL)
    assert "does not cover the vehicle at e1:0.5" in why and k.brake_request
    assert not k.authority_valid(3.1)
    assert "points against its route" in k.offer(MovementAuthority((Segment("e1", 0.5, 0.9),), 3.0, 0.5),
                                                 [-1.0], 3.1, DECEL)


def test_ledger_claims_the_reachable_part_and_forgets_the_rest(Y):
    led = AuthorityLedger()
    a1 = MovementAuthority((Segment("e1", 0.2, 0.6),), 1.0, 0.5)
    a2 = MovementAuthority((Segment("e1", 0.3, 0.7),), 1.02, 0.5)
    led.record(a1)
    led.record(a2)
    s = _state("x", "e1", 0.35, 1.0, 1.04)
    # It holds a1 (at 0.35, moving on): the part of a1 ahead, and all of a2 (it may still take it).
    claim = led.claim(Y, s, 1.0)
    assert ("e1", 0.35, 0.35) in claim and ("e1", pytest.approx(0.35), 0.6) in claim and ("e1", 0.3, 0.7) in claim
    led.update(s, 1.02)
    assert list(led.granted) == [1.02]
    assert led.claim(Y, s, 7.0) is None  # an authority it did not grant: unknown


def test_separating_speed_moves_apart(Y):
    assert separating_speed(Y, "e1", 0.5, [("e1", 0.6)], 0, 0.3) == -0.3
    assert separating_speed(Y, "e1", 0.6, [("e1", 0.5)], 1, 0.3) == 0.3
    assert separating_speed(Y, "e1", 0.5, [("e1", 0.5)], 0, 0.3) == -0.3
    assert separating_speed(Y, "e1", 0.5, [("e1", 0.5)], 1, 0.3) == 0.3
    assert separating_speed(Y, "e1", 0.1, [("e2", 0.1)], 0, 0.3) == 0.3


# ---------------------------------------------------------------------- a faulty network, simulated
class _Net:
    """Messages delayed (with jitter), lost, duplicated and reordered."""

    def __init__(self, rng, loss, delay):
        self.rng, self.loss, self.delay = rng, loss, delay
        self.queue = []

    def send(self, t, dest, msg):
        if self.rng.random() < self.loss:
            return
        for _ in range(2 if self.rng.random() < 0.1 else 1):
            self.queue.append((t + self.rng.uniform(0.0, self.delay), dest, msg))

    def due(self, t):
        ready = [m for m in self.queue if m[0] <= t]
        self.queue = [m for m in self.queue if m[0] > t]
        self.rng.shuffle(ready)
        return ready


@pytest.mark.parametrize("seed, loss, delay", [(1, 0.0, 0.0), (2, 0.3, 0.1), (3, 0.8, 0.25), (4, 0.3, 0.6)])
def test_separation_holds_for_an_adversarial_controller_on_a_faulty_network(Y, seed, loss, delay):
    """The controller drives the AGVs at each other at full speed; authorities keep them apart."""
    rng = random.Random(seed)
    m, validity, dt, rate = 0.05, 0.3, 0.002, 0.02
    veh = {"x": VehicleKinematics(Y, "e1", 0.6, 1.0), "y": VehicleKinematics(Y, "e2", 0.6, 1.0)}
    ledgers = {i: AuthorityLedger() for i in veh}
    latest = {}
    net = _Net(rng, loss, delay)
    least = math.inf
    t, next_state = 1.0, 1.0
    for _ in range(int(6.0 / dt)):
        t += dt
        for _, dest, msg in net.due(t):
            if dest == "supervisor":
                i, st, held = msg
                if i in latest and st.stamp <= latest[i][0].stamp:
                    continue
                latest[i] = (st, held)
                ledgers[i].update(st, held)
                if len(latest) < 2:
                    continue
                j = "y" if i == "x" else "x"
                claims = {j: ledgers[j].claim(Y, *latest[j])}
                if claims[j] is None:
                    continue
                # Adversarial: towards the other AGV through v0 (x: e1 -> e2, y: e2 -> e1), reversing at times.
                sign = -1.0 if (t % 2.0) < 1.6 else 1.0
                motion = Motion(st.edge, sign, ("e2" if i == "x" else "e1") if sign < 0 else None, 1.0)
                if st.position <= 1e-9 and st.edge in ("e1", "e2"):
                    motion = Motion("e2" if i == "x" else "e1", 1.0)
                a, mo = grant(Y, st, motion, claims, m, validity, DECEL, 1.0)
                ledgers[i].record(a)
                net.send(t, i, (a, route_speeds(a, mo)))
            else:
                a, speeds = msg
                veh[dest].offer(a, speeds, t, DECEL)
        for i, k in veh.items():
            k.follow(dt, DECEL, go=k.authority_valid(t))
        if t >= next_state:
            next_state += rate
            for i, k in veh.items():
                net.send(t, "supervisor", (i, StampedState(i, k.edge, k.position, k.velocity, t), k.held_stamp))
        true = separation_at_common_time({i: StampedState(i, k.edge, k.position, 0.0, t) for i, k in veh.items()}, Y)
        least = min(least, true)
    assert least >= m - 1e-9, least
    assert least < 0.3  # they did come close (from 1.2): the controller pushed them together


def test_route_speeds_follow_the_route_also_for_a_turn_onto_the_same_edge(Y):
    # The navigation field turns at v0 back onto the edge it came from.
    st = _state("x", "e2", 0.5, 1.0)
    a, m = grant(Y, st, Motion("e2", -0.1, "e2", 0.7), {}, 0.05, 0.5, DECEL, 1.0)
    assert [s.edge for s in a.segments] == ["e2", "e2"] and a.segments[1].start == 0.0
    assert route_speeds(a, m) == [-0.1, 0.7]
    # A point route (at a station, told to go on) stands.
    a, m = grant(Y, _state("x", "e1", 1.0), Motion("e1", 0.5), {}, 0.05, 0.5, DECEL, 1.0)
    assert a.length == 0.0 and route_speeds(a, m) == [0.0]


# ---------------------------------------------------------------------- what authorities cost in period
def test_the_horizon_sets_the_route_length_and_the_validity_the_expiry(Y):
    st = _state("x", "e1", 0.2, 1.0)
    long_, _ = grant(Y, st, Motion("e1", 1.0), {}, 0.05, 0.5, DECEL, 1.0)
    short, _ = grant(Y, st, Motion("e1", 1.0), {}, 0.05, 0.5, DECEL, 1.0, horizon=0.04)
    assert long_.length == pytest.approx(0.5 + 1 / 16)
    assert short.length == pytest.approx(0.04 + 1 / 16)
    assert short.expiry == long_.expiry == pytest.approx(1.5)
    # a horizon beyond the validity is the validity: a route is never travelled after it expires
    capped, _ = grant(Y, st, Motion("e1", 1.0), {}, 0.05, 0.3, DECEL, 1.0, horizon=2.0)
    assert capped.length == pytest.approx(0.3 + 1 / 16)
    with pytest.raises(ValueError, match="horizon"):
        grant(Y, st, Motion("e1", 1.0), {}, 0.05, 0.5, DECEL, 1.0, horizon=float("nan"))


def test_reaching_the_limit_costs_the_braking_not_a_tick(Y):
    """The step is exact in time: from full speed, the limit 0.1 ahead is reached after
    (0.1 - v^2/2a)/v + v/a, to within one tick, and never passed."""
    for decel in (8.0, 200.0, math.inf):
        k = VehicleKinematics(Y, "e2", 0.2, max_speed=1.0)
        k.offer(MovementAuthority((Segment("e2", 0.2, 1.0),), 1.0, 10.0), [1.0], 1.0, decel)
        k.follow(0.005, decel)
        k.offer(MovementAuthority((Segment("e2", k.position, k.position + 0.1),), 2.0, 10.0), [1.0], 2.0, decel)
        limit, t = k.position + 0.1, 0.0
        while k.velocity > 0.0:
            k.follow(0.005, decel)
            t += 0.005
            assert k.position <= limit + 1e-12
        expected = 0.1 if math.isinf(decel) else (0.1 - 0.5 / decel) + 1.0 / decel
        assert k.position == pytest.approx(limit) and abs(t - expected) <= 0.005 + 1e-9, (decel, t, expected)


def _cross_v0(Y, horizon, decel, steps=100, dt=0.005, m=0.05):
    """A tuned lap's junction crossing at full speed: x (e1:0.1) passes v0 onto e2, y (e3:0.2)
    passes it 0.1 later onto e1 (delta = 0.1 apart). Returns y's least speed and the least
    true separation."""
    x = VehicleKinematics(Y, "e1", 0.1, 1.0)
    y = VehicleKinematics(Y, "e3", 0.2, 1.0)
    veh, led = {"x": x, "y": y}, {"x": AuthorityLedger(), "y": AuthorityLedger()}
    route = {"x": ("e1", "e2"), "y": ("e3", "e1")}
    t, least_speed, least_sep = 1.0, math.inf, math.inf
    for n in range(steps):
        t += dt
        states = {i: (StampedState(i, k.edge, k.position, k.velocity, t), k.held_stamp) for i, k in veh.items()}
        for i, k in veh.items():
            st, held = states[i]
            led[i].update(st, held)
            j = "y" if i == "x" else "x"
            claims = {j: led[j].claim(Y, *states[j])}
            first, then = route[i]
            if st.edge == first and st.position > 1e-9:
                motion = Motion(first, -1.0, then, 1.0)
            else:
                motion = Motion(then, 1.0)
            a, mo = grant(Y, st, motion, claims, m, 0.5, decel, 1.0, horizon=horizon)
            led[i].record(a)
            k.offer(a, route_speeds(a, mo), t, decel)
        for k in veh.values():
            k.follow(dt, decel, go=k.authority_valid(t))
        if n > 1:
            least_speed = min(least_speed, abs(y.velocity))
        least_sep = min(least_sep, separation_at_common_time(
            {i: StampedState(i, k.edge, k.position, 0.0, t) for i, k in veh.items()}, Y))
    assert y.edge == "e1" and x.edge == "e2"  # both crossed
    return least_speed, least_sep


def test_a_junction_crossing_at_the_lap_separation_keeps_full_speed_when_routes_fit_the_slack(Y):
    """x then y through v0, 0.1 apart (a tuned lap's delta) at full speed, min_separation 0.05. y's
    limit stays min_separation behind x's claim, which starts at x: y keeps full speed when its
    stopping distance fits the slack delta - min_separation (decel 200: 0.0025), and brakes when
    it does not (decel 8: 1/16). Separation holds either way."""
    speed, sep = _cross_v0(Y, horizon=0.04, decel=200.0)
    assert speed == pytest.approx(1.0) and sep >= 0.05 - 1e-9
    speed, sep = _cross_v0(Y, horizon=0.04, decel=DECEL, steps=200)
    assert speed < 0.95 and sep >= 0.05 - 1e-9
