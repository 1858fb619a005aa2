"""The circulating flow (MATH.md section 5): oracles, safety, Lyapunov, the limit cycle."""

import numpy as np
import pytest

from agv_graph_control.grammar.symbols import SYMBOLS
from agv_graph_control.sim.batch import random_starts, summarize
from agv_graph_control.sim.semiflow import canonical_rotation, last_lap, simulate
from agv_graph_control.ygraph.circulating_flow import CirculatingFlow, circulating_lyapunov, exact_solution
from agv_graph_control.ygraph.configuration import is_fin, parse_position, separation

FLOW = CirculatingFlow()

ORACLES = [  # start x, start y, t, x, y (MATH.md 5.4)
    ("e1:0.5", "e2:0.25", 0.5, "e1:0.622459", "e2:0.530930"),
    ("e1:0.5", "e2:0.25", 1.0, "e1:0.474281", "e2:0.731059"),
    ("e1:0.5", "e2:0.25", 3.0, "e3:0.952574", "e2:0.607441"),
    ("e1:0.5", "e2:0.25", 10.0, "e1:0.366190", "e3:0.999955"),
    ("e2:0.3", "e2:0.6", 0.5, "e3:0.028752", "e2:0.712071"),
    ("e2:0.3", "e2:0.6", 3.0, "e3:0.967875", "e1:0.468467"),
    ("v0", "e1:0.4", 1.0, "e2:0.523137", "e1:0.644405"),
]


def _cfg(x, y):
    ix, a = parse_position(x)
    iy, b = parse_position(y)
    return ix, a, iy, b


@pytest.mark.parametrize("x0, y0, t, x1, y1", ORACLES)
def test_exact_solution_oracles(x0, y0, t, x1, y1):
    ex = exact_solution(*_cfg(x0, y0), t)
    want = _cfg(x1, y1)
    assert (ex[0], ex[2]) == (want[0], want[2])
    assert ex[1] == pytest.approx(want[1], abs=1e-6) and ex[3] == pytest.approx(want[3], abs=1e-6)


@pytest.mark.parametrize("x0, y0, t, x1, y1", ORACLES)
def test_integrator_matches_exact_solution(x0, y0, t, x1, y1):
    res = simulate(FLOW, *_cfg(x0, y0), t)
    ex = exact_solution(*_cfg(x0, y0), t)
    assert (int(res.ix[0]), int(res.iy[0])) == (ex[0], ex[2])
    assert abs(res.a[0] - ex[1]) < 1e-6 and abs(res.b[0] - ex[3]) < 1e-6


@pytest.mark.slow
def test_batch_agrees_with_closed_form():
    ix, a, iy, b = random_starts(60, seed=11)
    res = simulate(FLOW, ix, a, iy, b, 20.0)
    for k in range(60):
        ex = exact_solution(ix[k], a[k], iy[k], b[k], 20.0)
        assert (int(res.ix[k]), int(res.iy[k])) == (ex[0], ex[2])
        assert abs(res.a[k] - ex[1]) < 1e-8 and abs(res.b[k] - ex[3]) < 1e-8


@pytest.fixture(scope="module")
def long_batch():
    ix, a, iy, b = random_starts(300, seed=3)
    # 46 time units: every one of the 300 starts has docked the twelve symbols in the figure order
    # twice, at the lap 12, by 32.9 (measured; median 29.3), one lap and a margin after.
    return (ix, a, iy, b), simulate(FLOW, ix, a, iy, b, 46.0)


@pytest.mark.slow
def test_random_starts_never_collide_and_phi_never_increases(long_batch):
    (ix, a, iy, b), res = long_batch
    assert np.count_nonzero(is_fin(ix, iy)) >= 100
    assert not res.collided.any()
    assert res.lyapunov_increases.sum() == 0
    # diagonal repelling in the sense of Phi: sep(t) >= 1 - Phi(0)
    rho0 = 1 - circulating_lyapunov(ix, a, iy, b)
    assert np.all(res.min_separation >= rho0 - 1e-9)


@pytest.mark.slow
def test_late_docking_sequence_is_the_figure_order(long_batch):
    _, res = long_batch
    for ev in res.events:
        cycle, period = last_lap(ev)
        assert [SYMBOLS[k] for k in canonical_rotation(cycle)] == list(SYMBOLS)
        assert period == pytest.approx(12.0, abs=1e-3)


@pytest.mark.slow
def test_summary_reports_the_cycle(long_batch):
    _, res = long_batch
    s = summarize(res)
    assert s["cycle"] == list(SYMBOLS) and s["runs_with_cycle"] == 300
    assert s["collisions"] == 0 and s["lyapunov_increases"] == 0
    assert s["period"] == pytest.approx(12.0, abs=1e-3)


@pytest.mark.slow
def test_limit_cycle_schedule_and_period():
    """From (x = v1, y = v0) symbol k is visited at t = k; 6 passages through v0 per period."""
    res = simulate(FLOW, 1, 1.0, 0, 0.0, 48.0)
    passes = [p for p in res.passages[0] if p[3] != 0]
    times = [p[0] for p in passes]
    assert np.allclose(np.diff(times), 2.0, atol=1e-11, rtol=0)
    cycle, period = last_lap(res.events[0])
    assert period == pytest.approx(12.0, abs=1e-11)
    assert sum(1 for t in times if 0 < t <= 12 + 1e-9) == 6
    # y visits v2 -> v1 -> v3 -> v2, x visits v1 -> v3 -> v2 -> v1
    x_edges = [p[3] for p in passes if p[1] == "x"]
    y_edges = [p[3] for p in passes if p[1] == "y"]
    assert x_edges[:3] == [3, 2, 1] and y_edges[:3] == [2, 1, 3]


@pytest.mark.slow
@pytest.mark.parametrize("r0, expected", [(0.01, 13.797), (0.1, 12.653), (0.5, 12.133),
                                          (0.9, 12.016), (0.99, 12.0015), (1.0, 12.0)])
def test_first_lap_return_times(r0, expected):
    """Return time to theta = 0 from (x = r0 e1, y = v0): y leaves v0 again at that moment."""
    res = simulate(FLOW, 1, r0, 0, 0.0, 15.0)
    y_leaves = [p[0] for p in res.passages[0] if p[1] == "y" and p[3] != 0 and p[0] > 0]
    assert y_leaves[2] == pytest.approx(expected, abs=1e-3)


def test_fins_are_left_in_time_below_one():
    rng = np.random.default_rng(7)
    n = 400
    i = rng.integers(1, 4, n)
    a = rng.uniform(0.001, 1, n)
    b = rng.uniform(0.001, 1, n)
    res = simulate(FLOW, i, a, i, b, 1.0)
    assert not np.any(is_fin(res.ix, res.iy))


def test_branch_line_semiflow_speeds():
    """x = v0, y on e2 at 0.7: x moves in at 0.7 on D12 and on the fin, out at 0.7 on D32."""
    assert float(FLOW.velocity(1, 1e-12 + 1e-9, 2, 0.7).da) == pytest.approx(-0.7)
    assert float(FLOW.velocity(2, 1e-9, 2, 0.7).da) == pytest.approx(-0.7)
    v = FLOW.velocity(0, 0.0, 2, 0.7)
    assert float(v.da) == pytest.approx(0.7) and int(v.exit_x) == 3


def test_phi_rate_on_d():
    """dPhi/dt = Phi (Phi - 1) on D."""
    rng = np.random.default_rng(9)
    n = 2000
    ix = rng.integers(1, 4, n)
    iy = (ix - 1 + rng.integers(1, 3, n)) % 3 + 1
    a, b = rng.uniform(0.05, 0.95, n), rng.uniform(0.05, 0.95, n)
    v = FLOW.velocity(ix, a, iy, b)
    h = 1e-7
    phi0 = circulating_lyapunov(ix, a, iy, b)
    phi1 = circulating_lyapunov(ix, a + h * v.da, iy, b + h * v.db)
    ok = np.abs(a - b) > 1e-3
    assert np.allclose(((phi1 - phi0) / h)[ok], (phi0 * (phi0 - 1))[ok], atol=1e-5)


@pytest.mark.slow
def test_separation_is_not_monotone_but_bounded():
    res = simulate(FLOW, 1, 0.5, 2, 0.25, 12.0, record=True)
    tr = res.trajectory[0]
    sep = separation(tr[:, 1].astype(int), tr[:, 2], tr[:, 3].astype(int), tr[:, 4])
    assert np.any(np.diff(sep) < -1e-6)
    assert sep.min() >= 0.5 - 1e-9
