"""Navigation field along simulated orbits, and ``agv simulate navigate``."""

import json
import math

import numpy as np
import pytest

from agv_graph_control.cli.main import main
from agv_graph_control.sim.navigation_batch import run_navigation, saddle_distance
from agv_graph_control.sim.batch import random_starts
from agv_graph_control.sim.semiflow import simulate
from agv_graph_control.ygraph.configuration import is_fin
from agv_graph_control.ygraph.homeomorphism import F
from agv_graph_control.ygraph.navigation import NavigationField, saddle_point

GOALS = [("e1:0.6", "e3:0.3"), ("e2:0.5", "e1:0.25"), ("e3:0.9", "e2:0.1"), ("e1:0.05", "e2:0.3")]
FIN_GOALS = [("e2:0.3", "e2:0.6"), ("e1:0.8", "e1:0.2"), ("e3:0.05", "e3:0.9")]
#: The goals `make test` runs from random starts (two on edges, one on a fin); the others are
#: the `extended` tier's (docs/testing.md).
SWEPT = [pytest.param(g) if g in (GOALS[0], GOALS[3], FIN_GOALS[0]) else pytest.param(g, marks=pytest.mark.extended)
         for g in GOALS + FIN_GOALS]


@pytest.mark.slow
@pytest.mark.parametrize("goal", SWEPT)
def test_random_starts_arrive_safely(goal):
    """A third of the starts on fins: all arrive, none collides, Phi never rises."""
    field = NavigationField(*goal, max_speed=1.0)
    ix, a, iy, b = random_starts(36, seed=7)
    assert np.count_nonzero(is_fin(ix, iy)) >= 12
    runs = run_navigation(field, ix, a, iy, b, 60.0)
    assert runs.arrived.all(), runs.arrival_time
    assert not runs.collided.any()
    assert runs.lyapunov_increases.sum() == 0
    assert np.all(runs.min_separation > 0)
    assert np.all(field.goal_distance(runs.ix, runs.a, runs.iy, runs.b) <= field.arrival_tol * (1 + 1e-6))
    assert np.all(runs.arrival_time > 0)


@pytest.mark.slow
def test_pure_gradient_arrives_and_phi_monotone_along_samples():
    field = NavigationField("e1:0.6", "e3:0.3")
    ix, a, iy, b = random_starts(12, seed=3)
    res = simulate(field, ix, a, iy, b, 80.0, max_step=0.05, record=True)
    assert not res.collided.any()
    assert res.lyapunov_increases.sum() == 0
    assert np.all(field.goal_distance(res.ix, res.a, res.iy, res.b) < 1e-9)
    for tr in res.trajectory:
        phi = field.lyapunov(tr[:, 1].astype(int), tr[:, 2], tr[:, 3].astype(int), tr[:, 4])
        assert np.all(np.diff(phi) <= 1e-12)
        assert np.all((phi >= 0) & (phi < 1))


@pytest.mark.slow
@pytest.mark.parametrize("goal", FIN_GOALS[:2])
def test_fin_goal_pure_gradient_enters_the_goal_fin(goal):
    field = NavigationField(*goal)
    ix, a, iy, b = random_starts(12, seed=4)
    runs = run_navigation(field, ix, a, iy, b, 120.0)
    assert runs.arrived.all() and not runs.collided.any()
    assert runs.lyapunov_increases.sum() == 0
    g = field.goal
    assert np.all((runs.ix == g.ix) & (runs.iy == g.iy))
    assert np.all((runs.a < runs.b) == (g.a < g.b))


@pytest.mark.slow
def test_rescaled_field_has_the_same_orbits():
    slow = NavigationField("e2:0.5", "e1:0.25")
    fast = NavigationField("e2:0.5", "e1:0.25", max_speed=1.0)
    ix, a, iy, b = random_starts(6, seed=11)
    r1 = run_navigation(slow, ix, a, iy, b, 300.0)
    r2 = run_navigation(fast, ix, a, iy, b, 60.0)
    assert r1.arrived.all() and r2.arrived.all()
    assert np.allclose(r1.min_separation, r2.min_separation, atol=1e-6)
    v = fast.velocity(ix, a, iy, b)
    assert np.all(np.maximum(np.abs(v.da), np.abs(v.db)) <= 1.0 + 1e-12)


@pytest.mark.slow
def test_paper_fin_example_exits():
    """MATH.md 6.2: the paper's colliding fin start leaves the fin at t = 1.2008, |y| = 0.5829."""
    field = NavigationField("e1:0.05", "e2:0.30")
    res = simulate(field, 2, 0.827, 2, 0.954, 2.0, max_step=0.01)
    t_exit, who, old, new = res.passages[0][0]
    assert (who, old) == ("x", 2)
    assert t_exit == pytest.approx(1.2008, abs=1e-4)
    res = simulate(field, 2, 0.827, 2, 0.954, t_exit, max_step=0.01)
    assert float(res.b[0]) == pytest.approx(0.5829, abs=1e-4)
    assert not res.collided.any()


@pytest.mark.slow
def test_fin_exit_time_bound():
    """The near AGV runs in at speed >= 1 - Phi_fin(0): exit by |x0| / (1 - Phi_fin(0))."""
    field = NavigationField("e2:0.4", "e3:0.8")
    rng = np.random.default_rng(9)
    far = rng.uniform(0.1, 0.9, 60)
    near = far * rng.uniform(0.05, 0.95, 60)
    edge = rng.integers(1, 4, 60)
    x_near = rng.random(60) < 0.5
    a = np.where(x_near, near, far)
    b = np.where(x_near, far, near)
    phi0 = field.lyapunov(edge, a, edge, b)
    bound = near / (1 - phi0)
    keep = np.nonzero(bound < 12)[0][:10]  # long bounds only cost simulated time
    assert keep.size == 10
    edge, a, b, x_near, bound = edge[keep], a[keep], b[keep], x_near[keep], bound[keep]
    res = simulate(field, edge, a, edge, b, float(bound.max()) + 0.1, max_step=0.02)
    for k in range(10):
        t_exit, who, old, _ = res.passages[k][0]
        assert who == ("x" if x_near[k] else "y") and old == edge[k]
        assert t_exit <= bound[k]


@pytest.mark.slow
def test_stable_manifold_of_the_saddle():
    """Starts on the disc ray opposite the goal flow into the saddle (the exceptional set)."""
    field = NavigationField("e1:0.6", "e3:0.3")
    r_s, t_s, _ = saddle_point(field.goal_q)
    r = np.array([0.05, 0.5, 0.9])
    ix, a, iy, b = F(r, np.full(3, t_s))
    res = simulate(field, ix, a, iy, b, 25.0, max_step=0.02)
    assert np.all(saddle_distance(field, res.ix, res.a, res.iy, res.b) < 1e-6)
    # just off the ray, the same starts leave the saddle and arrive
    ix, a, iy, b = F(r, np.full(3, t_s + 1e-6))
    runs = run_navigation(field, ix, a, iy, b, 60.0)
    assert runs.arrived.all()


# ---------------------------------------------------------------- CLI

@pytest.mark.slow
def test_cli_json(capsys):
    code = main(["simulate", "navigate", "--goal", "x=e1:0.6,y=e3:0.3", "--starts", "9",
                 "--seed", "2", "--max-speed", "1", "--duration", "60", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    for key in ("runs", "arrived", "collisions", "min_separation", "max_arrival_time"):
        assert key in out
    assert out["runs"] == 9 and out["arrived"] == 9 and out["collisions"] == 0
    assert out["lyapunov_increases"] == 0
    assert 0 < out["max_arrival_time"] <= 60
    assert math.isclose(out["saddle"]["r"], 0.266789, abs_tol=1e-6)


def test_cli_text(capsys):
    code = main(["simulate", "navigate", "--goal", "x=e2:0.5,y=e1:0.25", "--starts", "3",
                 "--max-speed", "1", "--duration", "60"])
    out = capsys.readouterr().out
    assert code == 0
    assert "arrived             3" in out and "collisions          0" in out


def test_cli_short_duration_reports_not_arrived(capsys):
    code = main(["simulate", "navigate", "--goal", "x=e1:0.6,y=e3:0.3", "--starts", "6",
                 "--duration", "0.05", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 1
    assert out["arrived"] + out["not_arrived"] == 6 and out["not_arrived"] > 0


@pytest.mark.slow
def test_cli_fin_goal(capsys):
    code = main(["simulate", "navigate", "--goal", "x=e2:0.3,y=e2:0.6", "--starts", "6",
                 "--max-speed", "1", "--duration", "60", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["arrived"] == 6 and out["collisions"] == 0
    assert out["saddle"]["r"] == pytest.approx(0.6)


@pytest.mark.parametrize("goal,words", [
    ("x=e1:0.3,y=e1:0.3", "collision"),
    ("x=e1:0.3", "both x and y"),
    ("x=e1:1,y=e2:0.5", "end of its edge"),
])
def test_cli_refuses_goal(capsys, goal, words):
    code = main(["simulate", "navigate", "--goal", goal, "--json"])
    cap = capsys.readouterr()
    assert code == 2
    assert words in cap.err
    assert words in json.loads(cap.out)["error"]


@pytest.mark.parametrize("option,value,words", [
    ("--tol", "0", "--tol must be in (0, 1)"),
    ("--k", "-1", "--k must be a positive number"),
    ("--max-speed", "0", "--max-speed must be a positive speed"),
    ("--starts", "0", "--starts must be from 1 to 100000"),
    ("--starts", "100000000", "--starts must be from 1 to 100000"),
    ("--seed", "-1", "--seed must be a non-negative integer"),
    ("--duration", "1e9", "--duration must be a positive number of time units, at most 100000"),
    ("--max-step", "1e-9", "--max-step must be in [1e-05, 0.5]"),
])
def test_cli_refuses_options(capsys, option, value, words):
    code = main(["simulate", "navigate", "--goal", "x=e1:0.6,y=e3:0.3", option, value])
    assert code == 2
    assert words in capsys.readouterr().err


@pytest.mark.slow
def test_arrival_times_are_the_integrators_located_events():
    # the terminal event of the integrator (the arrival mode latched) is the first recorded row
    # within arrival_tol, what run_navigation re-scanned the trajectory for before (issue 12)
    from agv_graph_control.sim.navigation_batch import run_navigation
    from agv_graph_control.sim.semiflow import simulate

    field = NavigationField.from_string("x=e1:0.6,y=e3:0.3", max_speed=1.0)
    ix, a, iy, b = random_starts(8, 4)
    runs = run_navigation(field, ix, a, iy, b, 5.0, chunk=5.0)
    assert runs.arrived.sum() >= 4
    res = simulate(field, ix, a, iy, b, 5.0, max_step=field.step_limit(), record=True)
    for j in range(8):
        tr = res.trajectory[j]
        d = field.goal_distance(tr[:, 1].astype(np.int64), tr[:, 2], tr[:, 3].astype(np.int64), tr[:, 4])
        first = np.nonzero(d <= field.arrival_tol * (1 + 1e-9))[0]
        assert runs.arrived[j] == (first.size > 0)
        if first.size:
            assert runs.arrival_time[j] == tr[first[0], 0] == runs.t[j]
