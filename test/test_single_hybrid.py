"""The latched hybrid controller: edge transitions are exactly the G-iterates (Proposition
"hybrid"), event-exact times, latching, and the command interface the supervisor wraps."""

import math

import numpy as np
import pytest

from agv_graph_control.graph import load_graph, ygraph
from agv_graph_control.single import BlockError, HybridController, simulate_single
from agv_graph_control.single.random_cases import random_block, random_graph


def _random_start(rng, g):
    e = g.edges[g.edge_names[int(rng.integers(len(g.edges)))]]
    u = rng.uniform()
    d = 0.0 if u < 0.15 else e.length if u < 0.3 else float(rng.uniform(0, e.length))
    return e.name, d


@pytest.mark.slow
def test_random_graphs_blocks_and_starts_follow_G():
    rng = np.random.default_rng(11)
    runs = 0
    for _ in range(150):
        g = random_graph(rng, int(rng.integers(2, 9)), int(rng.integers(0, 5)),
                         parallel=int(rng.integers(0, 2)), loops=int(rng.integers(0, 2)))
        block = random_block(rng, g)
        ctrl = HybridController(g, block, alpha=float(rng.uniform(0.1, 0.9)),
                                capture=float(rng.uniform(0.1, 0.9)),
                                speed=float(rng.uniform(0.3, 2)))
        for _ in range(3):
            start = _random_start(rng, g)
            r = simulate_single(g, None, start, controller=ctrl)
            assert r.match, (block, start, r.edges, r.expected)
            assert r.edges == ctrl.G.edge_orbit(start[0], len(r.edges))
            assert len(r.edges) == ctrl.G.level(start[0]) + 2 * ctrl.G.M + 1 or ctrl.G.M == 1
            if ctrl.G.M > 1:
                assert r.realizes
            assert r.lyapunov_increases == 0
            for p in r.vertices:
                assert p["speed_in"] == pytest.approx(p["speed_out"], rel=1e-12)
                assert p["vertex"] in g.common_vertices(p["from"], p["to"])
            runs += 1
    assert runs == 450


def test_event_times_are_exact_on_the_y_graph():
    r = simulate_single(ygraph(), "e1,e2", ("e2", 0.9), letters=3)
    # state (e2, 1): goal 0.5, capture radius 0.25 -> switch when e2 reaches 0.75
    assert r.visits[0]["t"] == pytest.approx(0.15, abs=1e-14)
    assert r.visits[0]["dist"] == pytest.approx(0.75, abs=1e-14)
    assert r.vertices[0] == pytest.approx({"t": 0.9, "vertex": "v0", "from": "e2", "to": "e1",
                                           "speed_in": 1.0, "speed_out": 1.0})
    assert r.visits[1]["t"] == pytest.approx(1.15, abs=1e-14)
    assert r.visits[1]["edge"] == "e1" and r.visits[1]["dist"] == pytest.approx(0.25)
    assert r.edges == ["e2", "e1", "e2"] == r.expected


def test_single_edge_block_converges_to_its_goal():
    r = simulate_single(load_graph("demo"), "spur_e@2.0", ("left", 1.0), duration=60.0)
    assert r.edges == ["left", "d", "b", "spur_e"] == r.expected
    assert r.final[0] == "spur_e" and r.final[1] == pytest.approx(2.0, abs=1e-6)
    assert r.lyapunov_increases == 0
    # No duration: the approach is exponential, so the run ends within SETTLED of the goal, at
    # the time the field takes to get there (it reported t_end 0 from a start off the goal).
    from agv_graph_control.single.simulate import SETTLED

    r2 = simulate_single(load_graph("demo"), "spur_e@2.0", ("left", 1.0))
    assert r2.converged and r2.final[0] == "spur_e"
    assert abs(r2.final[1] - 2.0) <= SETTLED * (1 + 1e-6)
    assert 0 < r2.t_end < r.t_end and r2.lyapunov_increases == 0
    r3 = simulate_single(load_graph("demo"), "spur_e@2.0", ("spur_e", 0.0))
    assert r3.converged and 0 < r3.t_end < r2.t_end


def test_switch_is_latched():
    h = HybridController(ygraph(), "e1,e2")
    h.reset("e1", 0.1)
    assert h.command("e1", 0.1).state == ("e1", 0)
    c = h.command("e1", 0.3)  # inside the capture ball of the goal 0.5: switch to e2's field
    assert c.switched and c.state == ("e2", 1) and c.speed < 0 and c.next_edge == "e2"
    # on its way back to v0 Phi_(e1) rises above alpha again; the state must not go back
    for s in (0.2, 0.1, 0.01):
        c = h.command("e1", s)
        assert c.state == ("e2", 1) and not c.switched and c.speed < 0
    c = h.command("e1", 0.0)  # at v0: leave on e2
    assert (c.edge, c.vertex, c.speed) == ("e2", "v0", 1.0)


def _step_loop(ctrl, start, dt, n_letters, t_max=500.0):
    """A supervisor-like loop: command at each tick, integrate with the vehicle's rule."""
    g = ctrl.graph
    edge, s = start
    ctrl.reset(edge, s)
    t = 0.0
    while len(ctrl.observed) < n_letters and t < t_max:
        c = ctrl.command(edge, s)
        if c.vertex is not None and c.edge != edge:   # at a vertex, leaving on another edge
            s = 0.0 if g.edges[c.edge].tail == c.vertex else g.edges[c.edge].length
        edge = c.edge
        L = g.edges[edge].length
        s_new = s + c.speed * dt
        if (s_new < 0 or s_new > L) and c.next_edge is not None:
            over = (-s_new if s_new < 0 else s_new - L) / abs(c.speed)
            v = g.edges[edge].tail if s_new < 0 else g.edges[edge].head
            edge = c.next_edge
            ne = g.edges[edge]
            s = (0.0 if ne.tail == v else ne.length) + c.next_speed * over
        else:
            s = min(max(s_new, 0.0), L)
        t += dt
    ctrl.command(edge, s)
    return list(ctrl.observed)


def test_sampled_command_loop_follows_G_on_the_demo_layout():
    g = load_graph("demo")
    ctrl = HybridController(g, "spur_n,top,right,spur_e,b,a")
    for start in [("spur_w", 0.3), ("bottom", 3.0), ("a", 0.0), ("diag", 2.0), ("spur_e", 2.5)]:
        seen = _step_loop(ctrl, start, dt=0.02, n_letters=14)
        assert seen == ctrl.G.edge_orbit(start[0], len(seen)), start


@pytest.mark.slow
def test_sampled_command_loop_follows_G_on_random_graphs():
    rng = np.random.default_rng(5)
    for _ in range(25):
        g = random_graph(rng, int(rng.integers(3, 8)), int(rng.integers(0, 4)))
        ctrl = HybridController(g, random_block(rng, g))
        start = _random_start(rng, g)
        dt = 0.05 * float(g.lengths.min())
        seen = _step_loop(ctrl, start, dt=dt, n_letters=ctrl.G.level(start[0]) + 2 * ctrl.G.M + 1)
        assert seen == ctrl.G.edge_orbit(start[0], len(seen))


def test_moved_by_hand_reinitializes():
    h = HybridController(load_graph("demo"), "a,c")
    h.reset("a", 1.0)
    c = h.command("right", 0.2)  # far from N(a): restart from the AGV's edge
    assert c.reinitialized and c.state.edge == "right"


@pytest.mark.parametrize("kw, message", [
    ({"alpha": 1.0}, r"alpha must lie strictly between 0 and 1, got 1.0"),
    ({"capture": 0.0}, r"capture must lie strictly between 0 and 1"),
    ({"goal_fraction": 1.5}, r"goal_fraction must lie strictly between 0 and 1"),
    ({"speed": -1.0}, r"speed must be a positive finite number"),
    ({"speed": math.inf}, r"speed must be a positive finite number"),
])
def test_parameters_refused(kw, message):
    with pytest.raises(ValueError, match=message):
        HybridController(ygraph(), "e1,e2", **kw)


def test_bad_block_refused_by_controller():
    with pytest.raises(BlockError, match=r"edges 'a' and 'spur_e' do not meet"):
        HybridController(load_graph("demo"), "a,spur_e,b")


# ---------------------------------------------------------------------- one-way lanes
def _ring(tmp_path, one_way="[ab, bc, cd, da]"):
    path = tmp_path / "ring.yaml"
    path.write_text("vertices: {A: [0, 0], B: [1, 0], C: [1, 1], D: [0, 1]}\n"
                    f"edges: {{ab: [A, B], bc: [B, C], cd: [C, D], da: [D, A]}}\none_way: {one_way}\n")
    return load_graph(str(path))


def test_a_block_against_one_way_lanes_is_refused_and_one_along_them_runs(tmp_path):
    g = _ring(tmp_path)
    with pytest.raises(BlockError, match=r"the block drives edge .* head to tail .* one-way"):
        HybridController(g, "da,cd,bc,ab")
    ctrl = HybridController(g, "ab,bc,cd,da")
    assert _step_loop(ctrl, ("ab", 0.2), dt=0.01, n_letters=9) == ["ab", "bc", "cd", "da"] * 2 + ["ab"]
    # Started past its goal on a one-way edge it goes on (the next field at once), not back.
    assert ctrl.reset("ab", 0.9) == ctrl.G.successor(ctrl.G.initial_state("ab"))
    assert _step_loop(ctrl, ("ab", 0.9), dt=0.01, n_letters=5) == ["ab", "bc", "cd", "da", "ab"]
    # Only ab one-way: the reversed block still drives it head to tail.
    with pytest.raises(BlockError, match=r"edge ab head to tail"):
        HybridController(_ring(tmp_path, "[ab]"), "da,cd,bc,ab")


def test_a_start_from_which_a_one_way_lane_would_be_driven_backwards_is_refused(tmp_path):
    path = tmp_path / "spur.yaml"
    # A ring a -> b -> c -> a, and a one-way spur s from the ring out to a dead end.
    path.write_text("vertices: {a: [0, 0], b: [1, 0], c: [0, 1], d: [-1, 0]}\n"
                    "edges: {ab: [a, b], bc: [b, c], ca: [c, a], s: [a, d]}\none_way: [ab, bc, ca, s]\n")
    g = load_graph(str(path))
    ctrl = HybridController(g, "ab,bc,ca")
    with pytest.raises(BlockError, match=r"from s:0.5 the AGV would drive edge s head to tail"):
        ctrl.reset("s", 0.5)       # out of the dead end means against the spur's direction
    ctrl.reset("ca", 0.1)
    with pytest.raises(BlockError, match=r"head to tail"):
        ctrl.command("s", 0.5)     # moved there by hand: refused, not driven backwards


@pytest.mark.slow
def test_on_random_graphs_with_one_way_lanes_no_command_drives_one_backwards():
    rng = np.random.default_rng(11)
    ran = 0
    for _ in range(60):
        g = random_graph(rng, int(rng.integers(3, 8)), int(rng.integers(1, 5)))
        g.one_way = frozenset(e for e in g.edge_names if rng.uniform() < 0.4)
        try:
            ctrl = HybridController(g, random_block(rng, g))
            start = _random_start(rng, g)
            ctrl.reset(*start)
        except BlockError:
            continue
        ran += 1
        dt = 0.05 * float(g.lengths.min())
        edge, s = start
        orig = ctrl.command

        def checked(e, d):
            c = orig(e, d)
            assert not (c.edge in g.one_way and c.speed < -1e-12), (c, sorted(g.one_way))
            assert not (c.next_edge in g.one_way and c.next_speed < -1e-12), (c, sorted(g.one_way))
            return c

        ctrl.command = checked
        seen = _step_loop(ctrl, start, dt=dt, n_letters=ctrl.G.level(start[0]) + 2 * ctrl.G.M + 1)
        assert seen == ctrl.G.edge_orbit(start[0], len(seen))
    assert ran >= 10


def test_a_one_way_single_edge_block_holds_its_goal_without_a_refusal(tmp_path):
    """At its goal a field's speed is 0 up to rounding (-1e-15): no motion against the lane."""
    ctrl = HybridController(_ring(tmp_path), "ab")
    ctrl.reset("da", 0.2)
    seen = _step_loop(ctrl, ("da", 0.2), dt=0.01, n_letters=3, t_max=20.0)
    assert seen == ["da", "ab"]
    c = ctrl.command("ab", ctrl.field.goal)
    assert abs(c.speed) < 1e-9


def test_an_agv_pushed_onto_its_block_along_the_lanes_goes_on(tmp_path):
    """Displaced to ab:0.9 while the field of da was active: as a start it goes on, not stuck."""
    ctrl = HybridController(_ring(tmp_path), "ab,bc,cd,da")
    ctrl.reset("da", 0.2)
    c = ctrl.command("ab", 0.9)
    assert c.speed > 0 and c.state.edge in ("ab", "bc")


def test_a_homoclinic_edge_can_be_declared_one_way_by_its_own_name(tmp_path):
    path = tmp_path / "loop.yaml"
    path.write_text("vertices: {A: [0, 0], C: [2, 0]}\n"
                    "edges: {ac: [A, C], loop: {tail: C, head: C, length: 3.0, points: [[3, 1], [2, 2]]}}\n"
                    "one_way: [loop]\n")
    g = load_graph(str(path))
    assert g.one_way == frozenset({"loop.1", "loop.2", "loop.3"})
