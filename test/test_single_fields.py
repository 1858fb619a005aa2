"""Edge point fields: domain, Lyapunov decrease, semiflow conditions at vertices, closed forms,
and the "prepares" relation."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from agv_graph_control.graph import GuidePathGraph, load_graph
from agv_graph_control.single import EdgePointField, HybridController, prepares
from agv_graph_control.single.random_cases import random_block, random_graph


def _fields(rng, n=60):
    for _ in range(n):
        g = random_graph(rng, int(rng.integers(2, 8)), int(rng.integers(0, 4)),
                         parallel=int(rng.integers(0, 3)), loops=int(rng.integers(0, 2)))
        for e in g.edges.values():
            goal = float(rng.uniform(0.05, 0.95)) * e.length
            yield g, EdgePointField(g, e.name, goal=goal, speed=float(rng.uniform(0.2, 3)),
                                    scale=float(rng.uniform(0.1, 5)))


def test_semiflow_conditions_at_the_vertices_of_the_goal_edge():
    rng = np.random.default_rng(1)
    checked = 0
    for g, f in _fields(rng):
        e = g.edges[f.edge]
        for u in (e.tail, e.head):
            vel = f.vertex_velocities(u)
            outgoing = [n for n, v in vel.items() if v > 0]
            assert outgoing == [f.edge]  # one outgoing edge: the goal edge
            speeds = np.abs(list(vel.values()))
            np.testing.assert_allclose(speeds, speeds[0], rtol=1e-12)  # equal speeds
            phis = [float(f.lyapunov(n, 0.0 if g.edges[n].tail == u else g.edges[n].length))
                    for n in vel]
            np.testing.assert_allclose(phis, phis[0], rtol=1e-12)  # Phi continuous at u
            checked += 1
    assert checked > 300


def test_lyapunov_decreases_along_the_field_and_goal_is_the_only_rest_point():
    rng = np.random.default_rng(2)
    for g, f in _fields(rng, 25):
        names = np.array(g.edge_names)
        ei = rng.integers(len(names), size=200)
        d = rng.uniform(0, 1, 200) * g.lengths[ei]
        inside = f.in_domain(names[ei], d)
        ei, d = ei[inside], d[inside]
        v = f.velocity(ei, d)
        phi = f.lyapunov(ei, d)
        h = 1e-7
        moved = np.clip(d + h * v, 0, g.lengths[ei])
        stays = (moved > 0) & (moved < g.lengths[ei])
        dphi = (f.lyapunov(ei[stays], moved[stays]) - phi[stays]) / h
        expect = -f.scale * f.speed_at(f.goal_distance(ei[stays], d[stays]))
        np.testing.assert_allclose(dphi, expect, rtol=1e-4, atol=1e-6)
        assert np.all(np.abs(v[phi > 1e-9]) > 0)
        assert float(f.velocity(f.edge, f.goal)) == 0.0 and float(f.lyapunov(f.edge, f.goal)) == 0.0


def test_domain_is_the_goal_edge_and_the_open_star():
    g = load_graph("demo")
    f = EdgePointField(g, "a")  # hub - north
    assert f.in_domain("a", 0.0) and f.in_domain("a", 3.0)
    assert f.in_domain("top", 0.0) and f.in_domain("top", 2.999)
    assert not f.in_domain("top", 3.0)            # far end corner_ne is outside N(a)
    assert f.in_domain("right", 1.0) == False      # noqa: E712  (not adjacent to a)
    assert math.isnan(float(f.velocity("left", 1.0)))
    assert f.exit_edge("north") == "a" and f.exit_edge("east") is None
    # from 'top' the route runs to north, then down a to the goal at 1.5
    assert float(f.goal_distance("top", 1.0)) == pytest.approx(1.0 + 1.5)


def test_parallel_edge_split_point():
    g = GuidePathGraph({"A": (0, 0), "B": (2, 0)}, [("e", "A", "B", 2.0), ("p", "A", "B", 3.0)])
    f = EdgePointField(g, "e", goal=1.5, splits={"p": 1.0})
    assert not f.in_domain("p", 1.0)
    assert float(f.velocity("p", 0.9)) < 0 < float(f.velocity("p", 1.1))
    assert float(f.goal_distance("p", 0.9)) == pytest.approx(0.9 + 1.5)
    assert float(f.goal_distance("p", 1.1)) == pytest.approx(1.9 + 0.5)
    with pytest.raises(ValueError, match="do not join both ends"):
        EdgePointField(load_graph("demo"), "a", splits={"b": 1.0})


def test_closed_forms_match_numerical_integration():
    g = load_graph("Y")
    f = EdgePointField(g, "e1", goal=0.5, speed=1.3, ramp=0.2)
    sol = solve_ivp(lambda t, d: -f.speed_at(d), (0, 2.0), [1.4], rtol=1e-10, atol=1e-12,
                    dense_output=True)
    ts = np.linspace(0, 2.0, 41)
    np.testing.assert_allclose(f.distance_after(1.4, ts), sol.sol(ts)[0], rtol=1e-7, atol=1e-9)
    for d1 in (1.0, 0.2, 0.05):
        t1 = f.time_to(1.4, d1)
        assert float(f.distance_after(1.4, t1)) == pytest.approx(d1, rel=1e-12)
    assert f.time_to(0.1, 0.0) == math.inf


def test_every_field_prepares_the_next_one():
    rng = np.random.default_rng(3)
    pairs = 0
    for _ in range(80):
        g = random_graph(rng, int(rng.integers(2, 8)), int(rng.integers(0, 4)),
                         parallel=int(rng.integers(0, 3)), loops=int(rng.integers(0, 2)))
        h = HybridController(g, random_block(rng, g), alpha=float(rng.uniform(0.1, 0.9)),
                             capture=float(rng.uniform(0.1, 0.9)),
                             goal_fraction=float(rng.uniform(0.2, 0.8)))
        for s in h.states:
            nxt = h.G.successor(s)
            if nxt != s:
                assert prepares(h.fields[s], h.fields[nxt], h.alpha)
                pairs += 1
    assert pairs > 200


def test_prepares_is_refused_when_the_goal_is_outside_the_domain():
    g = GuidePathGraph({"0": (0, 0), "1": (1, 0), "2": (2, 0), "3": (3, 0)},
                       [("a", "0", "1"), ("b", "1", "2"), ("c", "2", "3")])
    fa, fb, fc = (EdgePointField(g, n, scale=1.0) for n in "abc")
    assert prepares(fa, fb, 0.25) and prepares(fb, fc, 0.25)
    assert not prepares(fa, fc, 0.25)
    # a level set so large that it reaches vertex 2, the far end of b, is not inside N(a)
    assert not prepares(fb, fa, 0.6)


def test_scalar_and_vectorized_evaluation_agree():
    rng = np.random.default_rng(4)
    for g, f in _fields(rng, 10):
        names = np.array(g.edge_names)
        ei = rng.integers(len(names), size=50)
        d = rng.uniform(0, 1, 50) * g.lengths[ei]
        d[:5] = 0.0
        d[5:10] = g.lengths[ei[5:10]]
        vec = f.velocity(names[ei], d)
        sca = np.array([f.velocity(str(n), float(x)) for n, x in zip(names[ei], d)])
        np.testing.assert_array_equal(np.isnan(vec), np.isnan(sca))
        np.testing.assert_allclose(vec[~np.isnan(vec)], sca[~np.isnan(sca)], rtol=1e-15)
        np.testing.assert_allclose(f.lyapunov(names[ei], d),
                                   [f.lyapunov(str(n), float(x)) for n, x in zip(names[ei], d)],
                                   rtol=1e-15)
