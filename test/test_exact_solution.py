"""The closed-form circulating flow (MATH.md 5.1) against an independent integration, at small radii.

Issue 11, bug 1: the crossing time of a type B/D segment was searched only in [0, 2],
so from small starting distances ``exact_solution`` left the configuration space
(start x = v0, y = e1:0.05, t = 5 gave x = e2:2.124732). The reference here is the
event-exact semiflow integrator with small steps, which shares no code with the
closed form.
"""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from agv_graph_control.sim.semiflow import simulate
from agv_graph_control.ygraph.circulating_flow import CirculatingFlow, exact_solution
from agv_graph_control.ygraph.configuration import is_fin, normalize

FLOW = CirculatingFlow()
REFERENCE_STEP = 0.005


def _logistic(z, t):
    return z * np.exp(t) / (1.0 - z + z * np.exp(t))


def _point_distance(i1, a1, i2, a2):
    """Along-graph distance between two points of the Y-graph (index 0 = v0)."""
    same = (i1 == i2) | (i1 == 0) | (i2 == 0)
    return np.where(same, np.abs(a1 - a2), a1 + a2)


def _reference(starts, t):
    ix, a, iy, b = (np.array(v) for v in zip(*starts))
    res = simulate(FLOW, ix, a, iy, b, t, max_step=REFERENCE_STEP)
    assert not res.collided.any()
    return res


def _check_against_reference(starts, t, tol=1e-7):
    res = _reference(starts, t)
    for k, start in enumerate(starts):
        ex = exact_solution(*start, t)
        assert 0.0 <= ex[1] <= 1.0 and 0.0 <= ex[3] <= 1.0, (start, t, ex)
        assert ex[0] in (0, 1, 2, 3) and ex[2] in (0, 1, 2, 3)
        assert (ex[0], ex[2]) != (0, 0)
        dx = _point_distance(ex[0], ex[1], int(res.ix[k]), res.a[k])
        dy = _point_distance(ex[2], ex[3], int(res.iy[k]), res.b[k])
        assert max(dx, dy) < tol, (start, t, ex, (res.ix[k], res.a[k], res.iy[k], res.b[k]))


def test_issue_examples_stay_on_the_graph():
    ix, a, iy, b = exact_solution(0, 0.0, 1, 0.05, 5.0)
    assert (ix, iy) == (1, 3)
    assert a == pytest.approx(0.057977, abs=1e-6) and b == pytest.approx(0.886508, abs=1e-6)
    ix, a, iy, b = exact_solution(1, 1e-6, 1, 2e-6, 17.3)
    assert 0.0 <= a <= 1.0 and 0.0 <= b <= 1.0


SMALL = (1e-6, 1e-5, 1e-4, 1e-3, 0.01, 0.054)


def _small_starts():
    starts = []
    for r in SMALL:
        starts += [
            (0, 0.0, 1, r),          # x at v0: type B from the start
            (2, r, 0, 0.0),          # y at v0: type D
            (1, 0.5 * r, 2, r),      # D12, |x| < |y|: type A then B
            (2, 0.5 * r, 1, r),      # D21, |x| < |y|: type B
            (1, r, 2, 0.5 * r),      # D12, |y| < |x|: type D
            (3, r, 2, 0.3 * r),      # D32, |y| < |x|: type C then D
            (1, r, 1, 2 * r),        # fin, x nearer v0
            (3, 2 * r, 3, r),        # fin, y nearer v0
        ]
    return starts


@pytest.mark.slow
@pytest.mark.parametrize("t", [5.0, 17.3, 20.0])
def test_small_radius_starts_match_the_semiflow(t):
    _check_against_reference(_small_starts(), t)


@pytest.mark.parametrize("t", [5.0, 20.0])
def test_radius_on_D_is_the_logistic_flow(t):
    """MATH.md 5.1: on D, r = max(|x|, |y|) = L(r0, t) exactly."""
    for start in _small_starts():
        if is_fin(start[0], start[2]):
            continue
        ex = exact_solution(*start, t)
        r0 = max(start[1], start[3])
        assert max(ex[1], ex[3]) == pytest.approx(_logistic(r0, t), rel=1e-9, abs=1e-14)


position = st.tuples(st.integers(1, 3), st.floats(1e-6, 1.0))


@st.composite
def configurations(draw):
    (ix, a), (iy, b) = draw(position), draw(position)
    if draw(st.booleans()):
        a = a * draw(st.floats(1e-6, 1e-2))  # small starting distances
        b = b * draw(st.floats(1e-6, 1e-2))
    if ix == iy and abs(a - b) < 1e-9:
        b = a + 1e-3 if a < 0.5 else a - 1e-3
    return tuple(v.item() if hasattr(v, "item") else v for v in normalize(ix, a, iy, b))


@pytest.mark.slow
@settings(max_examples=8, deadline=None)
@given(st.lists(configurations(), min_size=4, max_size=4), st.floats(0.0, 20.0))
def test_random_starts_match_the_semiflow(starts, t):
    _check_against_reference(starts, t)
