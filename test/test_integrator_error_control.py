"""The semiflow integrator controls its error; stiff goals are refused or bounded (issue 11, bugs 2 and 3).

Bug 2: with a fixed RK4 step of 0.02 (= ``step_limit()``), the navigation field's fin
near a dock (speeds of 36 and more) was overshot: goal x=e1:0.6,y=e3:0.3, start
x=e1:0.999,y=e1:0.3 "collided" at t = 0.0173 after one step, although
Phi_fin <= Phi_fin(0) < 1 forbids it (MATH.md 6.2). Bug 3: fin goals a hair from
collision (e3:0.3 / e3:0.3000001) gave a step of 5e-15 and a run that never ended.
"""

import json

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from agv_graph_control.cli.main import main
from agv_graph_control.control.modes import ModeError, make_controller
from agv_graph_control.graph.yaml_io import load_graph
from agv_graph_control.sim.batch import random_starts
from agv_graph_control.sim.navigation_batch import run_navigation, summarize_navigation
from agv_graph_control.sim.semiflow import simulate
from agv_graph_control.ygraph.circulating_flow import CirculatingFlow
from agv_graph_control.ygraph.navigation import NavigationField, validate_goal

ISSUE_GOAL = "x=e1:0.6,y=e3:0.3"
ISSUE_START = (1, 0.999, 1, 0.3)
# scipy DOP853 (rtol 1e-12) on the fin piece: y reaches v0 at t = 0.30298906 with |x| = 0.74161153
FIN_EXIT_TIME, FIN_EXIT_X = 0.30298906, 0.74161153


def test_issue_start_leaves_the_fin_without_collision():
    field = NavigationField.from_string(ISSUE_GOAL)
    assert field.step_limit() == 0.02
    res = simulate(field, *ISSUE_START, 0.5, max_step=field.step_limit(), record=True)
    assert not res.collided[0]
    assert res.lyapunov_increases[0] == 0
    assert res.rejected_steps > 0  # the error control shortened steps near the dock
    t_exit, who, _, _ = res.passages[0][0]
    assert who == "y" and t_exit == pytest.approx(FIN_EXIT_TIME, abs=1e-5)
    tr = res.trajectory[0]
    at = np.argmin(np.abs(tr[:, 0] - t_exit))
    assert tr[at, 2] == pytest.approx(FIN_EXIT_X, abs=1e-5)


def test_result_does_not_depend_on_the_step_limit():
    """Fixed RK4 steps of 0.002 ended this run 3e-4 away from those of 0.02."""
    field = NavigationField.from_string(ISSUE_GOAL)
    ends = [simulate(field, *ISSUE_START, 0.5, max_step=h) for h in (0.02, 0.002)]
    assert (ends[0].ix[0], ends[0].iy[0]) == (ends[1].ix[0], ends[1].iy[0])
    assert abs(ends[0].a[0] - ends[1].a[0]) < 1e-5 and abs(ends[0].b[0] - ends[1].b[0]) < 1e-5


def dock_fin_starts(n, seed):
    """Fin starts with the farther AGV near its dock, where the fin field is stiff."""
    rng = np.random.default_rng(seed)
    edge = rng.integers(1, 4, n)
    far = rng.uniform(0.95, 0.9999, n)
    near = far * rng.uniform(0.05, 0.95, n)
    x_far = rng.random(n) < 0.5
    return edge, np.where(x_far, far, near), edge, np.where(x_far, near, far)


@pytest.mark.parametrize("goal", ["x=e1:0.6,y=e3:0.3", "x=e3:0.9,y=e2:0.1", "x=e2:0.3,y=e2:0.6"])
def test_300_dock_fin_starts_never_collide_and_phi_never_rises(goal):
    # With fixed RK4 steps, goal x=e1:0.6,y=e3:0.3 collided once and x=e3:0.9,y=e2:0.1 once
    # (with 3 Phi increases) from these starts.
    field = NavigationField.from_string(goal)
    res = simulate(field, *dock_fin_starts(300, 1), 1.0, max_step=field.step_limit())
    assert res.collided.sum() == 0
    assert res.lyapunov_increases.sum() == 0
    assert not res.stalled.any()


def test_300_random_fin_starts_with_default_settings():
    field = NavigationField.from_string(ISSUE_GOAL)
    ix, a, iy, b = random_starts(300, seed=5, fin_fraction=1.0)
    runs = run_navigation(field, ix, a, iy, b, 1.0)
    assert runs.collided.sum() == 0 and runs.lyapunov_increases.sum() == 0 and not runs.stalled.any()


def test_smooth_field_keeps_the_largest_step():
    """The circulating flow is smooth and slow: the error control never shortens its steps."""
    res = simulate(CirculatingFlow(), *random_starts(50, seed=4), 4.0, max_step=0.02)
    assert res.rejected_steps == 0
    assert not res.stalled.any()


def test_a_step_below_min_step_stalls_the_run():
    field = NavigationField.from_string(ISSUE_GOAL)
    res = simulate(field, [1, 1], [0.999, 0.5], [1, 2], [0.3, 0.25], 0.5, max_step=0.02, min_step=0.005)
    assert list(res.stalled) == [True, False]  # the stiff fin start, not the start on D
    assert res.t[0] < 0.5 and res.t[1] == pytest.approx(0.5)
    assert not res.collided.any()


def test_max_steps_bounds_each_run():
    res = simulate(CirculatingFlow(), [1, 2], [0.5, 0.3], [2, 3], [0.25, 0.6], 10.0, max_step=0.02, max_steps=[7, 10 ** 6])
    assert list(res.stalled) == [True, False]
    assert res.run_steps[0] == 7 and res.t[0] < 1.0 and res.t[1] == pytest.approx(10.0)


HAIR_GOAL = "x=e3:0.3,y=e3:0.3000001"


def test_hair_close_goal_is_bounded_by_the_step_budget():
    """Accepted with min_separation 0, its step is 5e-15: the runs stall after the budget."""
    field = NavigationField.from_string(HAIR_GOAL, min_separation=0.0)
    assert field.step_limit() < 1e-14
    runs = run_navigation(field, *random_starts(3, seed=0), 300.0, max_steps=150)
    assert runs.stalled.all() and not runs.arrived.any()
    assert runs.steps.max() == 150
    summary = summarize_navigation(field, runs)
    assert summary["stalled"] == 3 and summary["max_steps_per_run"] == 150


@pytest.mark.parametrize("goal, sep", [(HAIR_GOAL, "1e-07"), ("x=e1:0.5,y=e1:0.52", "0.02"),
                                       ("x=e1:0.01,y=e2:0.02", "0.03")])
def test_goals_closer_than_the_separation_are_refused(goal, sep):
    with pytest.raises(ValueError, match=f"{sep} apart along the graph, closer than the separation 0.05"):
        NavigationField.from_string(goal, min_separation=0.05)


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 3), st.integers(0, 2), st.floats(0.01, 0.94), st.floats(0.001, 0.05),
       st.floats(0.01, 0.2))
def test_the_suggested_goal_is_accepted(ix, shift, a, gap, min_separation):
    iy = ix if shift == 0 else (ix - 1 + shift) % 3 + 1
    b = a + gap if ix == iy else max(gap - a, 0.001)
    if ix == iy and abs(a - b) >= min_separation or ix != iy and a + b >= min_separation:
        return
    with pytest.raises(ValueError) as info:
        validate_goal((ix, a), (iy, b), min_separation)
    suggestion = str(info.value).rsplit("e.g. ", 1)[1]
    goal = NavigationField.from_string(suggestion, min_separation=min_separation * (1 - 1e-5)).goal
    assert (goal.ix, goal.iy) == (ix, iy)


def test_cli_refuses_a_hair_close_goal(capsys):
    code = main(["simulate", "navigate", "--goal", HAIR_GOAL, "--starts", "2"])
    err = capsys.readouterr().err
    assert code == 2
    assert "closer than the separation 0.05" in err and "e.g. x=e3:0.3,y=e3:0.35" in err


def test_cli_bounds_an_accepted_stiff_goal(capsys):
    code = main(["simulate", "navigate", "--goal", HAIR_GOAL, "--starts", "2", "--min-separation", "0",
                 "--max-steps", "40", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 1
    assert out["stalled"] == 2 and out["max_steps_per_run"] == 40 and out["arrived"] == 0


@pytest.mark.parametrize("option", [["--min-separation", "-0.1"], ["--max-steps", "0"]])
def test_cli_refuses_bad_bounds(option, capsys):
    assert main(["simulate", "navigate", "--goal", ISSUE_GOAL, *option]) == 2


def test_mode_navigate_refuses_goals_closer_than_min_separation():
    params = {"graph": load_graph("Y"), "dock_tol": 1e-3, "min_separation": 0.05}
    with pytest.raises(ModeError, match="closer than the separation 0.05"):
        make_controller("navigate", {**params, "goal": "x=e1:0.5,y=e1:0.52"})
    ctrl = make_controller("navigate", {**params, "goal": ISSUE_GOAL})
    with pytest.raises(ModeError, match="e.g. x=e3:0.3,y=e3:0.35"):
        ctrl.set_goal(HAIR_GOAL)
    assert str(ctrl.field.goal) == ISSUE_GOAL  # the running goal is kept


def test_an_event_is_not_located_again_at_a_docking_threshold():
    """The tuned cycle at omega 2 left a run one rounding unit above the docking threshold
    1 - dock_tol after locating it, and the next step located the same crossing again, in
    steps of 1e-16 forever (found by test_properties_grammar)."""
    from agv_graph_control.patterns.tuned_cycle import word_cycle

    res = simulate(word_cycle("(x1)(y2)(x3)", omega=2.0), *random_starts(2, seed=0), 3.0, max_steps=2000)
    assert not res.stalled.any() and res.t == pytest.approx([3.0, 3.0])
    assert res.run_steps.max() < 1000
