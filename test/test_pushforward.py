"""The corrected push-forward of MATH.md section 3."""

import numpy as np
import pytest

from agv_graph_control.sim.semiflow import simulate
from agv_graph_control.ygraph.configuration import parse_position
from agv_graph_control.ygraph.disc_field import DiscField
from agv_graph_control.ygraph.homeomorphism import F
from agv_graph_control.ygraph.pushforward import pull_back, push_forward

ORACLES = [  # x, y, corrected (d|x|/dt, d|y|/dt) for (rdot, thetadot) = (0.2, 0.5)
    ("e1:0.5", "e2:0.25", (0.200000, 0.568750)),
    ("e1:0.3", "e2:0.6", (-0.462500, 0.200000)),
    ("e3:0.3", "e2:0.9", (0.816667, 0.200000)),
    ("e3:0.8", "e2:0.4", (0.200000, -0.650000)),
]


@pytest.mark.parametrize("x, y, expected", ORACLES)
def test_oracles(x, y, expected):
    ix, a = parse_position(x)
    iy, b = parse_position(y)
    da, db, _, _ = push_forward(ix, a, iy, b, 0.2, 0.5)
    assert (float(da), float(db)) == pytest.approx(expected, abs=1e-6)


def _signed_state(ix, a, iy, b):
    return ix, a, iy, b


def test_matches_finite_differences_of_F():
    rng = np.random.default_rng(0)
    n = 20_000
    r = rng.uniform(0.05, 0.95, n)
    th = rng.uniform(0, 2 * np.pi, n)
    rdot = rng.normal(size=n)
    thdot = rng.normal(size=n)
    h = 1e-7
    ix0, a0, iy0, b0 = F(r, th)
    ix1, a1, iy1, b1 = F(r + h * rdot, th + h * thdot)
    same = (ix0 == ix1) & (iy0 == iy1) & (ix0 != 0) & (iy0 != 0)
    da, db, _, _ = push_forward(ix0, a0, iy0, b0, rdot, thdot)
    fd_a = (a1 - a0) / h
    fd_b = (b1 - b0) / h
    # away from the kink |x| = |y| the one-sided finite difference is the derivative
    ok = same & (np.abs(a0 - b0) > 1e-4)
    assert ok.sum() > 0.9 * n
    assert np.max(np.abs(fd_a[ok] - da[ok])) < 1e-4
    assert np.max(np.abs(fd_b[ok] - db[ok])) < 1e-4


def test_normal_component_continuous_on_the_diagonal():
    for ix, iy in [(1, 2), (3, 2), (3, 1), (2, 1), (2, 3), (1, 3)]:
        for s in (0.2, 0.7):
            up = push_forward(ix, s, iy, s, 0.3, 0.8, side=1)
            lo = push_forward(ix, s, iy, s, 0.3, 0.8, side=-1)
            n_up = float(up[1] - up[0])
            n_lo = float(lo[1] - lo[0])
            assert n_up == pytest.approx(n_lo, abs=1e-12)
            sig = 1 if iy == ix % 3 + 1 else -1
            assert n_up == pytest.approx(3 * sig * 0.8 * s, abs=1e-12)


@pytest.mark.parametrize("thetadot", [0.5, -0.5])
def test_branch_line_semiflow(thetadot):
    """The AGV at v0 leaves at (3/2)|thetadot| r on the edge of the cell on the sgn(thetadot) side."""
    da, db, ex, ey = push_forward(0, 0.0, 2, 0.7, 0.0, thetadot)
    assert float(da) == pytest.approx(1.5 * abs(thetadot) * 0.7)
    assert int(ex) == (3 if thetadot > 0 else 1)
    da, db, ex, ey = push_forward(1, 0.7, 0, 0.0, 0.0, thetadot)
    assert float(db) == pytest.approx(1.5 * abs(thetadot) * 0.7)
    assert int(ey) == (2 if thetadot > 0 else 3)
    # arriving side: the AGV comes in at the same speed
    side_in = push_forward(1 if thetadot > 0 else 3, 1e-9, 2, 0.7, 0.0, thetadot)
    assert float(side_in[0]) == pytest.approx(-1.5 * abs(thetadot) * 0.7, rel=1e-6)


def test_pull_back_inverts_push_forward():
    rng = np.random.default_rng(5)
    r = rng.uniform(0.1, 1, 1000)
    th = rng.uniform(0, 2 * np.pi, 1000)
    ix, a, iy, b = F(r, th)
    keep = (ix != 0) & (iy != 0)
    rd, tdot = rng.normal(size=1000), rng.normal(size=1000)
    da, db, _, _ = push_forward(ix, a, iy, b, rd, tdot)
    r2, t2 = pull_back(ix, a, iy, b, da, db)
    assert np.allclose(r2[keep], rd[keep]) and np.allclose(t2[keep], tdot[keep])


@pytest.mark.slow
def test_rotation_field_integrates_to_the_exact_disc_solution():
    """rdot = r(1-r), thetadot = 0.5 pushed forward and integrated with vertex events (MATH.md 3)."""
    field = DiscField(lambda r, th: (r * (1 - r), 0.5 + 0 * r))
    rng = np.random.default_rng(0)
    r0 = rng.uniform(0.05, 1.0, 20)
    th0 = rng.uniform(0, 2 * np.pi, 20)
    T = 30.0
    res = simulate(field, *F(r0, th0), T)
    L = r0 * np.exp(T) / (1 - r0 + r0 * np.exp(T))
    ix, a, iy, b = F(L, th0 + 0.5 * T)
    assert np.array_equal(res.ix, ix) and np.array_equal(res.iy, iy)
    assert np.max(np.abs(res.a - a)) < 1e-6 and np.max(np.abs(res.b - b)) < 1e-6
    assert not res.collided.any()
