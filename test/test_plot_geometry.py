"""The geometry behind the pictures (not the pixels): cells, gluing, fins, zones, orbits."""

import math

import numpy as np
import pytest

from agv_graph_control.plot import geometry as geo
from agv_graph_control.ygraph.configuration import SECTOR_CELLS
from agv_graph_control.ygraph.field import ConfigurationField, FieldValue
from agv_graph_control.ygraph.homeomorphism import F, F_inverse
from agv_graph_control.ygraph.pushforward import push_forward

PI = math.pi
EPS = 1e-7


def _angdiff(a, b):
    """Signed difference of angles, in (-pi, pi]."""
    return (np.asarray(a) - np.asarray(b) + PI) % (2 * PI) - PI


def _xy(ix, a, iy, b):
    X, Y, Z = geo.embed_configuration(ix, a, iy, b)
    return np.array([float(X), float(Y), float(Z)])


def test_hexagon_boundary_is_r_equal_1():
    th = np.linspace(0, 2 * PI, 1201)
    X, Y = geo.hexagon_point(np.ones_like(th), th)
    normals = np.array([[math.cos(n * PI / 3), math.sin(n * PI / 3)] for n in range(6)])
    support = np.max(np.column_stack([X, Y]) @ normals.T, axis=1)
    np.testing.assert_allclose(support, 1.0, atol=1e-12)  # on the hexagon with edge midpoints at 1
    # Cell corners |x| = |y| = 1 are the hexagon vertices, at the odd multiples of pi/6.
    for i, j, _ in SECTOR_CELLS:
        p = _xy(i, 1.0, j, 1.0)
        assert math.hypot(p[0], p[1]) == pytest.approx(1 / math.cos(PI / 6))
        k = round(math.atan2(p[1], p[0]) % (2 * PI) / (PI / 6))
        assert k % 2 == 1


def test_cells_are_squares_mapped_linearly_on_each_side_of_the_diagonal():
    rng = np.random.default_rng(1)
    for i, j, _ in SECTOR_CELLS:
        u = rng.uniform(0.01, 1, (200, 2))
        v = rng.uniform(0.01, 1, (200, 2))
        same_side = (u[:, 0] < u[:, 1]) == (v[:, 0] < v[:, 1])
        u, v = u[same_side], v[same_side]
        m = 0.5 * (u + v)
        pu = np.array(geo.embed_configuration(i, u[:, 0], j, u[:, 1]))
        pv = np.array(geo.embed_configuration(i, v[:, 0], j, v[:, 1]))
        pm = np.array(geo.embed_configuration(i, m[:, 0], j, m[:, 1]))
        np.testing.assert_allclose(pm, 0.5 * (pu + pv), atol=1e-12)


def test_embedding_uses_F_inverse_oracles():
    # MATH.md 1.3: x = e1:0.5, y = e2:0.25 has r = 0.5, theta = 0.309098.
    X, Y = geo.disc_point(*F_inverse(1, 0.5, 2, 0.25))
    assert float(np.hypot(X, Y)) == pytest.approx(0.5)
    assert math.atan2(float(Y), float(X)) == pytest.approx(0.309098, abs=1e-6)
    r, th = F_inverse(3, 0.3, 2, 0.9)
    assert float(th) == pytest.approx(1.261698, abs=1e-6)
    p = _xy(3, 0.3, 2, 0.9)
    assert math.atan2(p[1], p[0]) % (2 * PI) // (PI / 3) == 1  # in sector 1, cell D32


def test_cells_sit_in_their_sectors_and_labels_follow_F():
    assert geo.cell_names() == ["D12", "D32", "D31", "D21", "D23", "D13"]
    for n, (i, j, _) in enumerate(SECTOR_CELLS):
        poly = geo.cell_polygon(n)
        np.testing.assert_allclose(poly[0], 0.0)  # the removed collision at the centre
        ang = np.arctan2(poly[1:, 1], poly[1:, 0])
        np.testing.assert_allclose(_angdiff(ang, np.array([n, n + 0.5, n + 1]) * PI / 3), 0.0, atol=1e-12)
        p = _xy(i, 0.6, j, 0.4)
        assert n * PI / 3 < math.atan2(p[1], p[0]) % (2 * PI) < (n + 1) * PI / 3


# MATH.md section 9: D12 -(y=0)- D13 -(x=0)- D23 -(y=0)- D21 -(x=0)- D31 -(y=0)- D32 -(x=0)- D12
GLUING = [("D12", "y", "D13"), ("D13", "x", "D23"), ("D23", "y", "D21"), ("D21", "x", "D31"),
          ("D31", "y", "D32"), ("D32", "x", "D12")]


@pytest.mark.parametrize("c1, at_v0, c2", GLUING)
def test_six_cells_meet_along_the_six_branch_lines(c1, at_v0, c2):
    (i1, j1), (i2, j2) = (int(c1[1]), int(c1[2])), (int(c2[1]), int(c2[2]))
    s = np.linspace(0.05, 1.0, 20)
    if at_v0 == "y":
        assert i1 == i2
        p1 = np.array(geo.embed_configuration(i1, s, j1, EPS))
        p2 = np.array(geo.embed_configuration(i2, s, j2, EPS))
        line = np.array(geo.embed_configuration(i1, s, 0, 0.0))
        label = f"(e{i1},0)"
    else:
        assert j1 == j2
        p1 = np.array(geo.embed_configuration(i1, EPS, j1, s))
        p2 = np.array(geo.embed_configuration(i2, EPS, j2, s))
        line = np.array(geo.embed_configuration(0, 0.0, j1, s))
        label = f"(0,e{j1})"
    np.testing.assert_allclose(p1, line, atol=1e-5)
    np.testing.assert_allclose(p2, line, atol=1e-5)
    # The line is one of the six drawn branch lines, between the two cells' sectors.
    ang = math.atan2(line[1, -1], line[0, -1])
    match = [b for b in geo.branch_lines() if abs(_angdiff(b["angle"], ang)) < 1e-9]
    assert [b["label"] for b in match] == [label]
    n1 = geo.cell_names().index(c1)
    n2 = geo.cell_names().index(c2)
    assert (n1 - n2) % 6 == 1  # F's ccw order is the reverse of the gluing chain


def test_branch_lines_in_ccw_order_match_E4():
    assert [b["label"] for b in geo.branch_lines()] == ["(e1,0)", "(0,e2)", "(e3,0)", "(0,e1)", "(e2,0)", "(0,e3)"]
    np.testing.assert_allclose([b["angle"] for b in geo.branch_lines()], np.arange(6) * PI / 3, atol=1e-12)
    np.testing.assert_allclose(geo.diagonal_angles(), PI / 6 + np.arange(6) * PI / 3, atol=1e-12)


# MATH.md section 6.2: fin |x|<|y| on e_i glued at theta_i = pi/3, pi, 5pi/3 for i = 2, 1, 3;
# fin |y|<|x| at theta_i = 0, 2pi/3, 4pi/3 for i = 1, 3, 2.
FIN_ANGLES = {(2, "x"): PI / 3, (1, "x"): PI, (3, "x"): 5 * PI / 3,
              (1, "y"): 0.0, (3, "y"): 2 * PI / 3, (2, "y"): 4 * PI / 3}


def test_fins_are_attached_where_MATH_md_says():
    att = geo.fin_attachments()
    assert len(att) == 6 and len({round(f["angle"], 9) for f in att}) == 6
    for f in att:
        assert f["angle"] == pytest.approx(FIN_ANGLES[(f["edge"], f["nearer"])], abs=1e-12)
    d = np.linspace(0.05, 1.0, 15)
    for (i, nearer), angle in FIN_ANGLES.items():
        if nearer == "x":
            on_fin = np.array(geo.embed_configuration(i, EPS, i, d))
            on_line = np.array(geo.embed_configuration(0, 0.0, i, d))
            inside = np.array(geo.embed_configuration(i, 0.5 * d, i, d))
        else:
            on_fin = np.array(geo.embed_configuration(i, d, i, EPS))
            on_line = np.array(geo.embed_configuration(i, d, 0, 0.0))
            inside = np.array(geo.embed_configuration(i, d, i, 0.5 * d))
        np.testing.assert_allclose(on_fin, on_line, atol=1e-6)  # the fin meets D on its branch line
        np.testing.assert_allclose(_angdiff(np.arctan2(on_line[1], on_line[0]), angle), 0.0, atol=1e-9)
        assert np.all(on_line[2] == 0) and np.all(np.abs(inside[2]) > 0)  # fins leave the plane of D
        tri = geo.fin_triangle(angle, 1.0 if nearer == "x" else -1.0)
        np.testing.assert_allclose(tri[1, :2], on_line[:2, -1], atol=1e-12)


def test_embedding_is_injective_on_random_configurations():
    rng = np.random.default_rng(7)
    n = 900
    ix = rng.integers(1, 4, n)
    iy = np.where(rng.random(n) < 0.3, ix, rng.integers(1, 4, n))
    a = rng.uniform(0, 1, n)
    b = rng.uniform(0, 1, n)
    a[:40] = 0.0
    b[40:80] = 0.0
    b[:40] = np.maximum(b[:40], 0.01)
    a[40:80] = np.maximum(a[40:80], 0.01)
    fin = (ix == iy) & (a > 0) & (b > 0)
    keep = ~(fin & (np.abs(a - b) < 1e-3))
    ix, a, iy, b = ix[keep], a[keep], iy[keep], b[keep]
    P = np.column_stack(geo.embed_configuration(ix, a, iy, b))
    assert np.all(np.isfinite(P))
    gap = np.linalg.norm(P[:, None, :] - P[None, :, :], axis=2)
    same = (np.abs(a[:, None] - a[None, :]) < 1e-15) & (np.abs(b[:, None] - b[None, :]) < 1e-15)
    np.fill_diagonal(gap, np.inf)
    assert np.min(gap[~same]) > 1e-6


def test_zone_labels_sit_at_the_angles_of_MATH_md_section_2():
    names = ["(x1)", "(x1y2)", "(y2)", "(x3y2)", "(x3)", "(x3y1)",
             "(y1)", "(x2y1)", "(x2)", "(x2y3)", "(y3)", "(x1y3)"]
    for model in ("hexagon", "disc"):
        zones = geo.zone_geometry(model=model)
        assert [z["name"] for z in zones] == names
        for k, z in enumerate(zones):
            lx, ly = z["label_xy"]
            assert math.atan2(ly, lx) % (2 * PI) == pytest.approx(k * PI / 6, abs=1e-12)
            if k % 2:
                assert z["kind"] == "point" and len(z["X"]) == 1
                assert math.atan2(z["Y"][0], z["X"][0]) % (2 * PI) == pytest.approx(k * PI / 6)
            else:
                assert z["kind"] == "arc"
                ang = np.arctan2(z["Y"], z["X"])
                assert abs(_angdiff(ang[0], (k - 1) * PI / 6)) < 1e-12  # the open arc ((k-1) pi/6,
                assert abs(_angdiff(ang[-1], (k + 1) * PI / 6)) < 1e-12  # (k+1) pi/6)
                assert np.all(np.abs(_angdiff(ang, k * PI / 6)) <= PI / 6 + 1e-12)
            # The zone is where that symbol is docked: check through F at the zone's centre.
            from agv_graph_control.grammar.symbols import docked_symbol

            assert int(docked_symbol(*F(1.0, k * PI / 6))) == k


class _Rotation(ConfigurationField):
    """Push-forward of the constant disc field (rdot, thetadot) = (0.2, 0.5)."""

    def evaluate(self, ix, a, iy, b, side, mode):
        da, db, ex, ey = push_forward(ix, a, iy, b, 0.2, 0.5, side=side)
        return FieldValue(da, db, ex, ey)


def test_disc_velocity_inverts_the_push_forward():
    rng = np.random.default_rng(3)
    r = rng.uniform(0.05, 1, 500)
    th = rng.uniform(0, 2 * PI, 500)
    rdot, thdot = geo.disc_velocity(_Rotation(), r, th)
    np.testing.assert_allclose(rdot, 0.2, atol=1e-9)
    np.testing.assert_allclose(thdot, 0.5, atol=1e-9)


@pytest.mark.slow
def test_circulating_orbit_passes_the_zones_in_the_figure_order():
    from agv_graph_control.plot.field_plot import simulate_orbits
    from agv_graph_control.ygraph.circulating_flow import CirculatingFlow

    orbits = simulate_orbits(CirculatingFlow(), [(1, 0.12, 2, 0.05), (2, 0.3, 2, 0.6)], 30.0)
    for o in orbits:
        ks = [k for _, k in o["events"]]
        assert len(ks) >= 13
        assert all((k2 - k1) % 12 == 1 for k1, k2 in zip(ks, ks[1:]))
        for (t, k), (ex, ey) in zip(o["events"], o["event_xy"]):
            # The drawn event marker lies on the boundary inside the symbol's zone.
            assert math.hypot(ex, ey) == pytest.approx(1.0, abs=2e-3)
            off = _angdiff(math.atan2(ey, ex), k * PI / 6)
            assert abs(off) <= (PI / 6 if k % 2 == 0 else 0.05) + 1e-6
    assert orbits[1]["fin"][0] and not orbits[1]["fin"][-1]  # the fin start leaves its fin


def test_graph_picture_geometry():
    from agv_graph_control.graph import load_graph
    from agv_graph_control.plot.graph_plot import graph_geometry

    for spec in ("Y", "open_rmf_example"):
        g = load_graph(spec)
        geo_g = graph_geometry(g)
        assert [e["name"] for e in geo_g["edges"]] == list(g.edges)
        for e in geo_g["edges"]:
            edge = g.edges[e["name"]]
            np.testing.assert_allclose(e["xy"][0], g.vertices[edge.tail], atol=1e-12)
            np.testing.assert_allclose(e["xy"][-1], g.vertices[edge.head], atol=1e-12)
            np.testing.assert_allclose(e["mid"], g.position_xy(e["name"], 0.5 * edge.length))
            assert np.hypot(*e["direction"]) == pytest.approx(1.0)
        assert geo_g["stations"] == [v for v in g.vertices if g.degree(v) == 1]
    assert graph_geometry(load_graph("Y"))["stations"] == ["v1", "v2", "v3"]


@pytest.mark.slow
def test_pattern_orbit_docks_the_word_in_order():
    from agv_graph_control.plot.fields import make_field
    from agv_graph_control.plot.field_plot import simulate_orbits

    field, _ = make_field("pattern", "(x1)(y2)(x3)")
    (o,) = simulate_orbits(field, [(1, 0.3, 2, 0.2)], 30.0)
    ks = [k for _, k in o["events"]]
    assert len(ks) >= 6
    assert ks == [(0, 2, 4)[i % 3] for i in range(len(ks))]  # (x1) (y2) (x3) (x1) ...
