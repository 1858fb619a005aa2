"""The vehicle's protective stop skips far peers with the result the full check gives (no ROS started).

`VehicleNode.peer_hazard` compares the vehicle's braking motion with every peer's stamped state
at `PEER_SAMPLES` instants; its prefilter skips a peer whose along-graph distance, less what both
can travel until the vehicle could stop (and the clock bound and sampling slack), still clears
``min_separation`` (docs/ros.md, "Peer watching"). Over random vehicles on the warehouse layout
(moving on a two-edge authority or standing, commanded or not) and random peers (near and far,
fresh, late and silent, either direction): the answer with the prefilter is the answer without
it, hazards occur, and the prefilter leaves most peers unsampled.
"""

from __future__ import annotations

import random
from types import SimpleNamespace

import pytest

pytest.importorskip("rclpy")

from agv_graph_control.control import stamped_state  # noqa: E402
from agv_graph_control.control.kinematics import VehicleKinematics  # noqa: E402
from agv_graph_control.control.movement_authority import authority_from_lists  # noqa: E402
from agv_graph_control.graph import load_graph  # noqa: E402
from agv_graph_control.nodes import vehicle as vehicle_module  # noqa: E402
from agv_graph_control.nodes.vehicle import VehicleNode  # noqa: E402


def _vehicle(rng, graph, names, now):
    e = graph.edges[rng.choice(names)]
    forward = rng.random() < 0.5
    pos = rng.uniform(0.0, e.length)
    end_vertex = e.head if forward else e.tail
    nxt = [n for n, f in graph.edges.items() if end_vertex in (f.tail, f.head) and n != e.name]
    kin = VehicleKinematics(graph, e.name, pos, 1.0)
    if rng.random() < 0.85 and nxt:
        f = graph.edges[rng.choice(nxt)]
        first = [pos, e.length] if forward else [pos, 0.0]
        second = [0.0, f.length] if f.tail == end_vertex else [f.length, 0.0]
        a = authority_from_lists([e.name, f.name], first + second, [0.5], now - rng.uniform(0.0, 0.1), graph)
        speeds = [1.0 if forward else -1.0, 1.0 if f.tail == end_vertex else -1.0]   # signed along each edge
        assert kin.offer(a, speeds, now, 2.0) is None
        kin.route_speed = rng.uniform(0.0, 1.0)
    return kin


def _peers(rng, graph, names, kin, now):
    out = []
    for j in range(rng.randrange(1, 9)):
        if j == 0:   # one near: on the vehicle's edge or one next to it
            near = [n for n, f in graph.edges.items()
                    if {f.tail, f.head} & {graph.edges[kin.edge].tail, graph.edges[kin.edge].head}]
            e = graph.edges[rng.choice(near)]
        else:
            e = graph.edges[rng.choice(names)]
        stamp = now - rng.choice([rng.uniform(-0.005, 0.1), rng.uniform(0.1, 0.6), rng.uniform(1.0, 3.0)])
        out.append((f"p{j}", stamped_state.StampedState(f"p{j}", e.name, rng.uniform(0.0, e.length),
                                                         rng.uniform(-1.0, 1.0), stamp)))
    return out


def test_the_prefilter_gives_the_full_check_s_answer_and_skips_most_peers(monkeypatch):
    graph = load_graph("warehouse")
    names = list(graph.edges)
    calls = {"n": 0}
    real = vehicle_module.bring_to_time

    def counted(*args, **kwargs):
        calls["n"] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(vehicle_module, "bring_to_time", counted)
    rng = random.Random(7)
    hazards, sampled = 0, {True: 0, False: 0}
    for case in range(1500):
        now = 1000.0 + case
        kin = _vehicle(rng, graph, names, now)
        peers = _peers(rng, graph, names, kin, now)
        answers = {}
        for on in (True, False):
            me = SimpleNamespace(kin=kin, graph=graph, max_speed=1.0, deceleration=2.0,
                                 min_separation=rng.choice([0.5, 0.8]) if on else me.min_separation,
                                 peer_timeout=1.0, clock_bound=0.005, peer_prefilter=on,
                                 peers=lambda p=peers: p, peer_conflict=lambda: None)
            go, dt = case % 5 != 0, 0.05
            calls["n"] = 0
            answers[on] = VehicleNode.peer_hazard(me, now, dt, go)
            sampled[on] += calls["n"]
        assert answers[True] == answers[False], (case, answers)
        hazards += answers[False] is not None
    print(f"\n{hazards} hazards in 1500 cases; peer samples brought to time: {sampled[True]} with the "
          f"prefilter, {sampled[False]} without")
    assert hazards >= 50
    assert sampled[True] < 0.5 * sampled[False]
