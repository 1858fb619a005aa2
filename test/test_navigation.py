"""Navigation function of MATH.md section 6.2: disc model, fins, push-forward, goals."""

import math

import numpy as np
import pytest
from scipy.optimize import root

from agv_graph_control.ygraph.homeomorphism import F, F_inverse
from agv_graph_control.ygraph.navigation import (
    BRANCH_ANGLE_X_AT_V0, BRANCH_ANGLE_Y_AT_V0, FinGoalModel, NavigationField, disc_field, disc_gradient, disc_potential, fin_field, fin_potential,
    goal_distance, parse_goal, ray_potential, saddle_point, validate_goal)

GOALS = [("e1:0.6", "e3:0.3"), ("e2:0.5", "e1:0.25"), ("e3:0.9", "e2:0.1"),
         ("e1:0.05", "e2:0.3"), ("e2:0.4", "e3:0.8"), ("e3:0.7", "e1:0.7")]


def random_disc(rng, n, rmin=0.02, rmax=0.98):
    r = rng.uniform(rmin, rmax, n)
    t = rng.uniform(0, 2 * np.pi, n)
    return r * np.cos(t), r * np.sin(t)


# ---------------------------------------------------------------- oracles (MATH.md 6.2)

def test_saddle_oracle():
    goal = validate_goal("e1:0.6", "e3:0.3")
    assert goal.r == pytest.approx(0.6, abs=1e-12)
    assert goal.theta == pytest.approx(5.974087, abs=1e-6)
    r, theta, phi = saddle_point(goal.q, 3)
    assert r == pytest.approx(0.266789, abs=1e-6)
    assert theta == pytest.approx(2.832494, abs=1e-6)
    assert phi == pytest.approx(0.952860, abs=1e-6)
    ix, a, iy, b = F(r, theta)
    assert (int(ix), int(iy)) == (3, 1)
    assert float(a) == pytest.approx(0.133394, abs=1e-6)
    assert float(b) == pytest.approx(0.266789, abs=1e-6)
    gx, gy = disc_gradient(r * math.cos(theta), r * math.sin(theta), goal.q, 3)
    assert math.hypot(float(gx), float(gy)) < 1e-9


def test_fin_oracle():
    field = NavigationField("e1:0.6", "e3:0.3", k=3)
    assert float(field.lyapunov(2, 0.3, 2, 0.6)) == pytest.approx(0.880688, abs=1e-6)
    v = field.velocity(2, 0.3, 2, 0.6)
    assert float(v.da) == pytest.approx(-0.397705, abs=1e-6)
    assert float(v.db) == pytest.approx(-0.052211, abs=1e-6)
    # The mirror fin (|y| < |x|, y nearer v0) is the same formula with the roles swapped.
    w = field.velocity(2, 0.6, 2, 0.3)
    p, _ = ray_potential(0.6, 4 * math.pi / 3, field.goal_q, 3)
    assert float(w.db) == pytest.approx(-(1 - float(p)) / 0.6, rel=1e-12)


# ---------------------------------------------------------------- disc model

def test_disc_potential_range_and_boundary():
    rng = np.random.default_rng(1)
    for gx_, gy_ in GOALS:
        q = validate_goal(gx_, gy_).q
        qx, qy = random_disc(rng, 5000, 1e-3, 1.0)
        p = disc_potential(qx, qy, q)
        assert np.all((p >= 0) & (p <= 1 + 1e-12))
        t = rng.uniform(0, 2 * np.pi, 200)
        assert np.allclose(disc_potential(np.cos(t), np.sin(t), q), 1.0, atol=1e-12)
        assert float(disc_potential(0.0, 0.0, q)) == pytest.approx(1.0, abs=1e-15)
        assert float(disc_potential(q[0], q[1], q)) == 0.0


def test_disc_gradient_matches_finite_differences():
    rng = np.random.default_rng(2)
    h = 1e-6
    for k in (1, 2, 3, 5):
        q = validate_goal("e2:0.5", "e1:0.25").q
        qx, qy = random_disc(rng, 500)
        gx, gy = disc_gradient(qx, qy, q, k)
        fx = (disc_potential(qx + h, qy, q, k) - disc_potential(qx - h, qy, q, k)) / (2 * h)
        fy = (disc_potential(qx, qy + h, q, k) - disc_potential(qx, qy - h, q, k)) / (2 * h)
        assert np.max(np.abs(gx - fx)) < 1e-6
        assert np.max(np.abs(gy - fy)) < 1e-6


def test_polar_field_is_disc_metric_gradient():
    rng = np.random.default_rng(3)
    q = validate_goal("e1:0.6", "e3:0.3").q
    r = rng.uniform(0.05, 0.95, 300)
    t = rng.uniform(0, 2 * np.pi, 300)
    rdot, tdot = disc_field(r, t, q)
    h = 1e-6
    pr = (disc_potential((r + h) * np.cos(t), (r + h) * np.sin(t), q)
          - disc_potential((r - h) * np.cos(t), (r - h) * np.sin(t), q)) / (2 * h)
    pt = (disc_potential(r * np.cos(t + h), r * np.sin(t + h), q)
          - disc_potential(r * np.cos(t - h), r * np.sin(t - h), q)) / (2 * h)
    assert np.max(np.abs(rdot + pr)) < 1e-6
    assert np.max(np.abs(tdot + pt / r ** 2)) < 1e-5


def _critical_points(q, k, rng):
    """Zeros of grad phi in the punctured disc, found from a grid of starts."""
    def fun(z):
        gx, gy = disc_gradient(z[0], z[1], q, k)
        return [float(gx), float(gy)]

    found = []
    rr, tt = np.meshgrid(np.linspace(0.08, 0.95, 9), np.linspace(0, 2 * np.pi, 16, endpoint=False))
    starts = np.column_stack([(rr * np.cos(tt)).ravel(), (rr * np.sin(tt)).ravel()])
    for z0 in starts:
        sol = root(fun, z0, method="hybr", tol=1e-13)
        z = sol.x
        if not sol.success or not (0.02 < np.hypot(*z) < 0.999) or np.hypot(*fun(z)) > 1e-9:
            continue
        if all(np.hypot(*(z - f)) > 1e-6 for f in found):
            found.append(z)
    return found


def _hessian(q, k, z, h=1e-5):
    H = np.zeros((2, 2))
    for j, e in enumerate(np.eye(2)):
        gp = np.array(disc_gradient(*(z + h * e), q, k), dtype=float)
        gm = np.array(disc_gradient(*(z - h * e), q, k), dtype=float)
        H[:, j] = (gp - gm) / (2 * h)
    return H


@pytest.mark.parametrize("k", [1, 2, 3, 5])
def test_one_minimum_one_saddle(k):
    rng = np.random.default_rng(10 + k)
    for gx_, gy_ in GOALS[:3]:
        goal = validate_goal(gx_, gy_)
        pts = _critical_points(goal.q, k, rng)
        kinds = sorted(int(np.sum(np.linalg.eigvalsh(_hessian(goal.q, k, z)) > 0)) for z in pts)
        assert kinds == [1, 2], (gx_, gy_, k, pts)  # one saddle (1 positive eigenvalue), one minimum
        minimum = [z for z in pts if np.all(np.linalg.eigvalsh(_hessian(goal.q, k, z)) > 0)][0]
        assert np.hypot(*(minimum - np.array(goal.q))) < 1e-8
        saddle = [z for z in pts if np.any(np.linalg.eigvalsh(_hessian(goal.q, k, z)) < 0)][0]
        r_s, t_s, _ = saddle_point(goal.q, k)
        assert np.hypot(*(saddle - r_s * np.array([math.cos(t_s), math.sin(t_s)]))) < 1e-8
    # The origin is a non-degenerate maximum.
    assert np.all(np.linalg.eigvalsh(_hessian(goal.q, k, np.zeros(2), 1e-4)) < 0)


# ---------------------------------------------------------------- fins

def test_fin_potential_properties():
    rng = np.random.default_rng(4)
    for gx_, gy_ in GOALS:
        q = validate_goal(gx_, gy_).q
        for angle in (0, math.pi / 3, 2 * math.pi / 3, math.pi, 4 * math.pi / 3, 5 * math.pi / 3):
            far = rng.uniform(0.01, 1.0, 2000)
            near = far * rng.uniform(0, 1, 2000)
            p0, _ = ray_potential(far, angle, q)
            # continuous with Phi_D on the attaching branch line
            assert np.allclose(fin_potential(0 * far, far, angle, q), p0, atol=1e-15)
            assert np.allclose(fin_potential(far * (1 - 1e-12), far, angle, q), 1, atol=1e-11)
            phi = fin_potential(near, far, angle, q)
            assert np.all((phi >= p0 - 1e-15) & (phi <= 1 + 1e-15))
            # barrier: Phi_fin <= c < 1 keeps near/far <= c
            assert np.all(near / far <= phi + 1e-12)
            d_near, d_far = fin_field(near, far, angle, q)
            assert np.all(d_near <= -(1 - phi) + 1e-12)
            # it is the negative Euclidean gradient
            h = 1e-7
            fd = (fin_potential(near + h, far, angle, q) - fin_potential(near - h, far, angle, q)) / (2 * h)
            ok = (near > h) & (near + h < far)
            assert np.max(np.abs(d_near[ok] + fd[ok])) < 1e-5


def test_the_field_on_a_fin_is_the_tested_fin_formula():
    """NavigationField's velocity and Phi on a fin are fin_field and fin_potential (issue 12)."""
    rng = np.random.default_rng(6)
    for gx_, gy_ in GOALS[:3]:
        field = NavigationField(gx_, gy_)
        q = field.goal.q
        for e in (1, 2, 3):
            far = rng.uniform(0.05, 0.99, 200)
            near = far * rng.uniform(0.01, 0.99, 200)
            ix = np.full(200, e)
            for x_near in (True, False):
                a, b = (near, far) if x_near else (far, near)
                angle = (BRANCH_ANGLE_X_AT_V0 if x_near else BRANCH_ANGLE_Y_AT_V0)[e]
                v = field.evaluate(ix, a, ix, b, np.ones(200, dtype=np.int64), np.zeros(200, dtype=np.int64))
                d_near, d_far = fin_field(near, far, angle, q)
                np.testing.assert_allclose(v.da if x_near else v.db, d_near, rtol=0, atol=1e-15)
                np.testing.assert_allclose(v.db if x_near else v.da, d_far, rtol=0, atol=1e-15)
                np.testing.assert_allclose(field.lyapunov(ix, a, ix, b), fin_potential(near, far, angle, q),
                                           rtol=0, atol=1e-15)


def test_fin_meets_disc_on_branch_line():
    """At x = v0 the fin and the disc potentials agree (continuity of Phi on C)."""
    field = NavigationField("e2:0.45", "e3:0.7")
    rng = np.random.default_rng(5)
    b = rng.uniform(0.05, 0.99, 300)
    for e in (1, 2, 3):
        on_line = field.lyapunov(0, 0.0, e, b)
        near_fin = field.lyapunov(e, 1e-9, e, b)
        assert np.max(np.abs(on_line - near_fin)) < 1e-7
        on_line_y = field.lyapunov(e, b, 0, 0.0)
        near_fin_y = field.lyapunov(e, b, e, 1e-9)
        assert np.max(np.abs(on_line_y - near_fin_y)) < 1e-7


# ---------------------------------------------------------------- push-forward on D

def _random_unfinned(rng, n):
    ix = rng.integers(1, 4, n)
    iy = (ix + rng.integers(1, 3, n) - 1) % 3 + 1
    return ix, rng.uniform(0.01, 1, n), iy, rng.uniform(0.01, 1, n)


def test_lyapunov_decreases_along_field():
    """dPhi/dt = grad_disc phi . v <= 0; equals -|grad phi|^2 in the disc metric."""
    field = NavigationField("e1:0.6", "e3:0.3")
    rng = np.random.default_rng(6)
    ix, a, iy, b = _random_unfinned(rng, 2000)
    keep = np.abs(a - b) > 1e-3
    ix, a, iy, b = ix[keep], a[keep], iy[keep], b[keep]
    v = field.velocity(ix, a, iy, b)
    h = 1e-7
    dphi = (field.lyapunov(ix, a + h * v.da, iy, b + h * v.db)
            - field.lyapunov(ix, a - h * v.da, iy, b - h * v.db)) / (2 * h)
    r, t = F_inverse(ix, a, iy, b)
    gx, gy = disc_gradient(r * np.cos(t), r * np.sin(t), field.goal_q)
    g2 = gx ** 2 + gy ** 2
    assert np.max(np.abs(dphi + g2) / np.maximum(g2, 1.0)) < 1e-5
    assert np.all(dphi <= 1e-9)


def test_vertex_rule_leaves_on_thetadot_side():
    field = NavigationField("e1:0.6", "e3:0.3")
    b = np.linspace(0.05, 0.95, 50)
    for e in (1, 2, 3):
        v = field.velocity(0, 0.0, e, b)
        r, t = F_inverse(0, 0.0, e, b)
        _, tdot = disc_field(r, t, field.goal_q)
        assert np.all(v.da >= 0)
        moving = v.da > 0
        # ccw (thetadot > 0) from "x = v0, y on e_j" enters D_{j+1, j}; cw enters D_{j-1, j}
        expect = np.where(tdot > 0, e % 3 + 1, (e - 2) % 3 + 1)
        assert np.array_equal(v.exit_x[moving], expect[moving])
        assert np.allclose(v.da, 1.5 * np.abs(tdot) * b, rtol=1e-12)
        # the configuration the AGV moves into lies at theta + thetadot dt in the disc
        dt = 1e-7
        r2, t2 = F_inverse(v.exit_x, v.da * dt, e, b + v.db * dt)
        dth = (t2 - t + np.pi) % (2 * np.pi) - np.pi
        assert np.allclose(dth[moving], tdot[moving] * dt, rtol=1e-4, atol=1e-12)


def test_piece_matches_velocity_and_continues_across_branch_lines():
    field = NavigationField("e1:0.6", "e3:0.3", max_speed=1.0)
    rng = np.random.default_rng(8)
    ix, a, iy, b = _random_unfinned(rng, 400)
    fin_e = rng.integers(1, 4, 100)
    ix = np.concatenate([ix, fin_e, [0, 2]])
    iy = np.concatenate([iy, fin_e, [2, 0]])
    a = np.concatenate([a, rng.uniform(0.01, 0.49, 100), [0.0, 0.4]])
    b = np.concatenate([b, rng.uniform(0.51, 1.0, 100), [0.5, 0.0]])
    side = np.where(a > b, 1, -1)
    v = field.velocity(ix, a, iy, b, side=side)
    da, db = field.piece(ix, iy, side, 0)(a, b)
    assert np.allclose(da, v.da, rtol=1e-12, atol=1e-12)
    assert np.allclose(db, v.db, rtol=1e-12, atol=1e-12)
    # Past the branch line "x = v0, y on e2" the D32 piece is the D12 field, x's sign flipped.
    eps, bb = 1e-4, np.linspace(0.1, 0.9, 9)
    da_c, db_c = field.piece(np.full(9, 3), np.full(9, 2), np.full(9, -1), 0)(np.full(9, -eps), bb)
    w = field.velocity(1, eps, 2, bb, side=-1)
    assert np.allclose(da_c, -w.da, rtol=1e-10)
    assert np.allclose(db_c, w.db, rtol=1e-10)


# ---------------------------------------------------------------- goals on a fin

FIN_GOALS = [("e2:0.3", "e2:0.6"), ("e1:0.8", "e1:0.2"), ("e3:0.05", "e3:0.9"), ("e1:0.5", "e1:0.55")]


@pytest.mark.parametrize("goal", FIN_GOALS)
def test_fin_goal_potential(goal):
    field = NavigationField(*goal)
    m = field.fin_model
    g = field.goal
    assert m is not None and g.on_fin
    assert m.near_is_x == (g.a < g.b)
    assert m.theta_seam == (BRANCH_ANGLE_X_AT_V0 if m.near_is_x else BRANCH_ANGLE_Y_AT_V0)[g.ix]
    assert float(field.lyapunov(g.ix, g.a, g.iy, g.b)) == pytest.approx(0.0, abs=1e-15)
    rng = np.random.default_rng(12)
    # Phi in [0, 1] on D, on every fin; 1 on the rim, at the collision and on the fin diagonals
    ix, a, iy, b = _random_unfinned(rng, 3000)
    phi = field.lyapunov(ix, a, iy, b)
    assert np.all((phi > 0) & (phi <= 1))
    e = rng.integers(1, 4, 3000)
    fa, fb = rng.uniform(0.001, 1, 3000), rng.uniform(0.001, 1, 3000)
    fb = np.where(np.abs(fa - fb) < 1e-6, fb * 0.5, fb)
    phi = field.lyapunov(e, fa, e, fb)
    assert np.all((phi >= 0) & (phi <= 1))
    assert np.allclose(field.lyapunov(1, 1.0, 2, b), 1.0) and np.allclose(field.lyapunov(3, a, 1, 1.0), 1.0)
    t = rng.uniform(0.01, 0.99, 200)
    assert np.allclose(field.lyapunov(g.ix, t, g.ix, t * (1 + 1e-12)), 1.0, atol=1e-9)
    # continuity on the seam: the goal fin meets D
    near0 = (0, 0.0, g.ix, t) if m.near_is_x else (g.ix, t, 0, 0.0)
    near_eps = (g.ix, 1e-9, g.ix, t) if m.near_is_x else (g.ix, t, g.ix, 1e-9)
    assert np.allclose(field.lyapunov(*near0), field.lyapunov(*near_eps), atol=1e-7)
    # on the seam the near AGV leaves v0 into the goal's fin
    v = field.velocity(*near0)
    speed, exit_ = (v.da, v.exit_x) if m.near_is_x else (v.db, v.exit_y)
    assert np.all(speed > 0) and np.all(exit_ == g.ix)


@pytest.mark.parametrize("goal", FIN_GOALS[:2])
def test_fin_goal_d_flow_meets_the_seam_transversally(goal):
    """On both sides of the seam thetadot points at it, with the kink slope of w."""
    m = FinGoalModel(validate_goal(*goal))
    r = np.linspace(0.05, 0.95, 19)
    for d in (1e-3, -1e-3):
        _, tdot = m.disc_field(r, np.full(19, m.theta_seam + d))
        assert np.all(np.sign(tdot) == -np.sign(d))
        assert np.all(np.abs(tdot) > 0.1 * m.B(r)[0] / r ** 2)


@pytest.mark.parametrize("goal", FIN_GOALS[:3])
def test_fin_goal_critical_points(goal):
    """One critical point in D (the saddle), one on the goal fin (the goal)."""
    field = NavigationField(*goal)
    m = field.fin_model
    # D: |grad Psi| on a fine polar grid has its only near-zero at the saddle
    rr, tt = np.meshgrid(np.linspace(0.01, 0.99, 197), np.linspace(0, 2 * np.pi, 720, endpoint=False))
    rdot, tdot = m.disc_field(rr, tt)
    speed = np.hypot(rdot, rr * tdot)
    i = np.unravel_index(np.argmin(speed), speed.shape)
    r_s, t_s, _ = field.saddle()
    assert abs(rr[i] - r_s) < 0.01 and abs((tt[i] - t_s + np.pi) % (2 * np.pi) - np.pi) < 0.01
    far_from_saddle = np.hypot(rr - r_s, ((tt - t_s + np.pi) % (2 * np.pi) - np.pi)) > 0.05
    assert np.min(speed[far_from_saddle]) > 1e-4
    # the goal fin: |grad Phi_T| vanishes only at the goal
    tt2, uu = np.meshgrid(np.linspace(0.01, 0.99, 197), np.linspace(0.0, 0.99, 199))
    d_near, d_far = m.fin_field(uu * tt2, tt2)
    sp = np.hypot(d_near, d_far)
    away = np.hypot(tt2 - m.t_g, uu - m.u_g) > 0.05
    assert np.min(sp[away]) > 1e-4


# ---------------------------------------------------------------- goals

@pytest.mark.parametrize("gx_,gy_,words", [
    ("v0", "v0", "collision"),
    ("e2:0.4", "e2:0.4", "collision"),
    ("v0", "e1:0.5", "at v0"),
    ("e3:0.4", "v0", "at v0"),
    ("e3:0.4", "e1:1e-14", "at v0"),
    ("e1:1.0", "e2:0.5", "end of its edge"),
    ("e1:0.5", "e2:1", "below 1"),
    ("e4:0.5", "e2:0.5", "unknown edge"),
    ("e1:1.5", "e2:0.5", r"outside \[0, 1\]"),
    ("e1", "e2:0.5", "EDGE:DIST"),
])
def test_refused_goals(gx_, gy_, words):
    with pytest.raises(ValueError, match=words):
        NavigationField(gx_, gy_)


def test_parse_goal_and_distance():
    g = parse_goal(" x=e1:0.6 , y=e3:0.3 ")
    assert (g.ix, g.a, g.iy, g.b) == (1, 0.6, 3, 0.3)
    assert str(g) == "x=e1:0.6,y=e3:0.3"
    for same in ("x=e1:0.6 y=e3:0.3", "y=e3:0.3;x=e1:0.6", "e1:0.6 e3:0.3", "e1:0.6,e3:0.3"):
        assert parse_goal(same) == g
    for bad in ("x=e1:0.6", "x=e1:0.6,x=e2:0.3", "e1:0.6", "x=e1:0.6,z=e2:0.1",
                "e1:0.6 e3:0.3 e2:0.1", ""):
        with pytest.raises(ValueError, match="x=EDGE:DIST"):
            parse_goal(bad)
    assert float(goal_distance(1, 0.5, 3, 0.3, g)) == pytest.approx(0.1)
    assert float(goal_distance(2, 0.1, 3, 0.35, g)) == pytest.approx(0.7)
    assert float(goal_distance(0, 0.0, 3, 0.3, g)) == pytest.approx(0.6)
    with pytest.raises(ValueError, match="positive"):
        NavigationField("e1:0.6", "e3:0.3", k=0)
