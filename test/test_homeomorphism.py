"""F, F^-1 and the parity function (MATH.md sections 1 and 9)."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from agv_graph_control.ygraph.configuration import (cell_name, classify, normalize, parse_position,
                                                    separation)
from agv_graph_control.ygraph.homeomorphism import F, F_inverse, F_paper, parity

PI = np.pi

INVERSE_ORACLES = [  # x, y, r, theta (MATH.md 1.3)
    ("e1:0.5", "e2:0.25", 0.5, 0.309098),
    ("e3:0.3", "e2:0.9", 0.9, 1.261698),
    ("v0", "e1:0.7", 0.7, PI),
    ("e2:0.6", "v0", 0.6, 4 * PI / 3),
    ("e2:0.2", "e3:0.8", 0.8, 5.072669),
    ("e1:1.0", "e3:0.4", 1.0, 6.029514),
    ("e2:0.5", "e1:0.5", 0.5, 7 * PI / 6),
]

F_ORACLES = [  # (r, theta) -> x, y
    ((0.5, 0.3), "e1:0.5", "e2:0.241528"),
    ((0.9, 1.2), "e3:0.209973", "e2:0.9"),
    ((1.0, 2.5), "e3:1.0", "e1:0.696551"),
    ((0.4, 3.5), "e2:0.238475", "e1:0.4"),
    ((0.7, 4.4), "e2:0.7", "e3:0.229501"),
    ((0.6, 5.9), "e1:0.6", "e3:0.388638"),
]


@pytest.mark.parametrize("x, y, r, theta", INVERSE_ORACLES)
def test_inverse_oracles(x, y, r, theta):
    ix, a = parse_position(x)
    iy, b = parse_position(y)
    rr, tt = F_inverse(ix, a, iy, b)
    assert rr == pytest.approx(r, abs=1e-6)
    assert tt == pytest.approx(theta, abs=1e-6)


@pytest.mark.parametrize("q, x, y", F_ORACLES)
@pytest.mark.parametrize("impl", [F, F_paper])
def test_forward_oracles(q, x, y, impl):
    ix, a, iy, b = impl(*q)
    ex, ea = parse_position(x)
    ey, eb = parse_position(y)
    assert (int(ix), int(iy)) == (ex, ey)
    assert float(a) == pytest.approx(ea, abs=1e-6)
    assert float(b) == pytest.approx(eb, abs=1e-6)


def _random_disc(n, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(1e-3, 1.0, n), rng.uniform(0.0, 2 * PI, n)


def test_inverse_pair_on_dense_samples():
    r, theta = _random_disc(200_000, 1)
    ix, a, iy, b = F(r, theta)
    rr, tt = F_inverse(ix, a, iy, b)
    assert np.max(np.abs(rr - r)) < 1e-12
    dtheta = np.angle(np.exp(1j * (tt - theta)))
    assert np.max(np.abs(dtheta)) < 1e-12
    # F o F^-1 on random configurations of D, 5 % with x at v0 and 5 % with y at v0
    rng = np.random.default_rng(2)
    n = 200_000
    cix = rng.integers(1, 4, n)
    ciy = (cix - 1 + rng.integers(1, 3, n)) % 3 + 1
    ca, cb = rng.uniform(0, 1, n), rng.uniform(0, 1, n)
    ca[: n // 20] = 0.0
    cb[n // 20: n // 10] = 0.0
    cix2, ca2, ciy2, cb2 = F(*F_inverse(cix, ca, ciy, cb))
    ncix, nca, nciy, ncb = normalize(cix, ca, ciy, cb)
    assert np.array_equal(cix2, ncix) and np.array_equal(ciy2, nciy)
    assert np.max(np.abs(ca2 - nca)) < 1e-12 and np.max(np.abs(cb2 - ncb)) < 1e-12


def test_sector_model_equals_paper_formula():
    r, theta = _random_disc(100_000, 3)
    mine = F(r, theta)
    paper = F_paper(r, theta)
    for m, p in zip(mine, paper):
        assert np.max(np.abs(np.asarray(m, float) - np.asarray(p, float))) < 1e-9


def test_parity_is_the_side_of_the_diagonal():
    r, theta = _random_disc(200_000, 4)
    _, a, _, b = F(r, theta)
    P = parity(theta)
    off = np.abs(a - b) > 1e-9
    assert np.all((P[off] > 0) == (b[off] < a[off]))


def test_inverse_ignores_stale_index_at_v0():
    r1 = F_inverse(2, 0.0, 1, 0.7)
    r2 = F_inverse(0, 0.0, 1, 0.7)
    assert np.allclose(r1, r2) and float(r1[1]) == pytest.approx(PI)


@pytest.mark.parametrize("k", range(12))
def test_continuity_across_special_rays(k):
    """The 6 branch lines (k even) and the 6 lines |x| = |y| (k odd)."""
    ray = k * PI / 6
    for r in (0.2, 0.8, 1.0):
        for eps in (1e-7, 1e-9):
            lo = F(r, ray - eps)
            hi = F(r, ray + eps)
            # positions as points of the graph: compare along-graph distance between them
            d_x = separation(lo[0], lo[1], hi[0], hi[1])
            d_y = separation(lo[2], lo[3], hi[2], hi[3])
            assert d_x < 10 * r * eps and d_y < 10 * r * eps


def test_branch_line_slope_is_analytic():
    """Across a branch line the signed coordinate of the AGV at v0 has slope 1.5 r on both sides."""
    r, h = 0.6, 1e-6
    ray = PI / 3  # x = v0, y on e2
    ix_lo, a_lo, _, _ = F(r, ray - h)
    ix_hi, a_hi, _, _ = F(r, ray + h)
    assert int(ix_lo) == 1 and int(ix_hi) == 3
    assert a_lo / h == pytest.approx(1.5 * r, rel=1e-4)
    assert a_hi / h == pytest.approx(1.5 * r, rel=1e-4)


def test_cells_follow_the_sector_table():
    names = [cell_name(classify(*F(0.5, (n + 0.5) * PI / 3))) for n in range(6)]
    assert names == ["D12", "D32", "D31", "D21", "D23", "D13"]


@settings(max_examples=300, deadline=None)
@given(st.floats(1e-6, 1.0), st.floats(0.0, 2 * PI, exclude_max=True))
def test_property_roundtrip(r, theta):
    ix, a, iy, b = F(r, theta)
    assert max(float(a), float(b)) == pytest.approx(r, rel=1e-12)
    rr, tt = F_inverse(ix, a, iy, b)
    assert float(rr) == pytest.approx(r, rel=1e-12)
    # snapping a distance below VERTEX_TOL to v0 moves theta by at most ~VERTEX_TOL / r
    assert abs(np.angle(np.exp(1j * (float(tt) - theta)))) < 1e-9 + 2e-12 / r
