"""Geometry behind the pictures: where cells, fins, branch lines and docking zones are drawn.

Pure numpy (no matplotlib), so that the geometry of every figure can be tested
without looking at pixels. Positions are computed from the package's own
homeomorphism F^-1 (MATH.md section 1), never copied from the paper.

Two planar models of the unfinned part D are used:

* the **disc**: (r, theta) drawn as r (cos theta, sin theta), the coordinates of
  the fields (MATH.md section 1.1);
* the **hexagon**: the same (r, theta) drawn piecewise-linearly, so that each
  cell D_ij (a unit square with the origin removed) becomes a kite of the
  regular hexagon: its corner |x| = |y| = 1 at a hexagon vertex (angle
  (2n + 1) pi/6), its two axes on the spokes to the edge midpoints (angles
  n pi/3, the branch lines), and r = max(|x|, |y|) = 1 on the hexagon boundary.
  This is the paper's "hexagon-shaped complex built from six squares".

The fins are drawn in R^3 on the spokes they are attached to: a fin point with
the near AGV at distance s and the far one at distance d (s < d) sits at the
spoke point of radius d, at height +s for the fins with |x| < |y| and -s for
those with |y| < |x| (so that the three fins of each kind alternate, up and
down, around the disc).
"""

from __future__ import annotations

import math

import numpy as np

from agv_graph_control.ygraph.configuration import CELL_NAMES, SECTOR_CELLS, is_fin, normalize
from agv_graph_control.ygraph.homeomorphism import F_inverse

TWO_PI = 2.0 * math.pi


def cell_names() -> list:
    """Names of the six cells in disc-sector order n = 0..5 (sector [n pi/3, (n+1) pi/3])."""
    return list(CELL_NAMES[:6])


def disc_point(r, theta):
    """Planar disc model: (r cos theta, r sin theta)."""
    r = np.asarray(r, dtype=float)
    theta = np.asarray(theta, dtype=float)
    return r * np.cos(theta), r * np.sin(theta)


def hexagon_point(r, theta):
    """Piecewise-linear hexagon model of the disc point (r, theta).

    Within sector n, write alpha = theta - n pi/3 in [0, pi/3]. For alpha <= pi/6
    the point is r (M_n + tan(3 alpha/2) (V_n - M_n)), with M_n the unit spoke
    end at angle n pi/3 and V_n the hexagon vertex at angle n pi/3 + pi/6; the
    other half-sector is the mirror image. The square coordinates (|x|, |y|) of
    the cell are then mapped linearly on each side of |x| = |y|.

    Returns
    -------
    X, Y : ndarray
    """
    r, theta = np.broadcast_arrays(np.asarray(r, dtype=float), np.asarray(theta, dtype=float))
    t = np.mod(theta, TWO_PI)
    n = np.minimum(np.floor(t / (math.pi / 3.0)), 5.0)
    alpha = t - n * math.pi / 3.0
    lower = alpha <= math.pi / 6.0
    spoke = np.where(lower, n, n + 1.0) * (math.pi / 3.0)
    beta = np.where(lower, alpha, math.pi / 3.0 - alpha)  # distance in angle from that spoke
    along = np.tan(1.5 * beta) * math.tan(math.pi / 6.0)  # |V - M| = tan(pi/6) for unit M
    sgn = np.where(lower, 1.0, -1.0)
    X = r * (np.cos(spoke) - sgn * along * np.sin(spoke))
    Y = r * (np.sin(spoke) + sgn * along * np.cos(spoke))
    return X, Y


def hexagon_boundary(samples_per_side: int = 2):
    """Closed polyline of the hexagon r = 1, from angle -pi/6 counterclockwise."""
    k = np.arange(6 * samples_per_side + 1)
    theta = -math.pi / 6.0 + k * (math.pi / 3.0) / samples_per_side
    return hexagon_point(np.ones_like(theta), theta)


def branch_lines():
    """The six branch lines (one AGV at v0), from F^-1.

    Returns
    -------
    list of dict
        In counterclockwise order, each with ``angle`` (from F^-1), ``label``
        in the paper's notation ("(e1,0)": x on e1, y at v0; "(0,e2)": x at v0,
        y on e2), ``at_v0`` ("x" or "y") and ``edge`` (the other AGV's edge).
    """
    out = []
    for i in (1, 2, 3):
        _, th = F_inverse(i, 0.5, 0, 0.0)
        out.append({"angle": float(th), "label": f"(e{i},0)", "at_v0": "y", "edge": i})
        _, th = F_inverse(0, 0.0, i, 0.5)
        out.append({"angle": float(th), "label": f"(0,e{i})", "at_v0": "x", "edge": i})
    return sorted(out, key=lambda d: d["angle"])


def diagonal_angles():
    """Disc angles of the six lines |x| = |y| (one per cell), from F^-1, in sector order."""
    return [float(F_inverse(i, 0.5, j, 0.5)[1]) for i, j, _ in SECTOR_CELLS]


def cell_polygon(n: int):
    """Hexagon-model kite of sector n: spoke end, vertex, next spoke end around the puncture.

    Returns
    -------
    ndarray, shape (4, 2)
        Vertices (origin, M_n, V_n, M_{n+1}); the origin is the removed collision.
    """
    th = np.array([0.0, n * math.pi / 3, n * math.pi / 3 + math.pi / 6, (n + 1) * math.pi / 3])
    X, Y = hexagon_point(np.array([0.0, 1.0, 1.0, 1.0]), th)
    return np.column_stack([X, Y])


def cell_grid_lines(levels=(0.25, 0.5, 0.75), samples: int = 41, model: str = "hexagon"):
    """Lines of constant |x| and constant |y| in each cell, mapped by F^-1.

    Returns
    -------
    list of dict
        Each with ``cell`` (name), ``coordinate`` ("|x|" or "|y|"), ``level``
        and ``X``, ``Y`` (the polyline in the chosen planar model).
    """
    point = hexagon_point if model == "hexagon" else disc_point
    s = np.linspace(0.0, 1.0, samples)
    out = []
    for i, j, _ in SECTOR_CELLS:
        for level in levels:
            for coord, (a, b) in (("|x|", (np.full_like(s, level), s)), ("|y|", (s, np.full_like(s, level)))):
                r, th = F_inverse(np.full_like(s, i, dtype=int), a, np.full_like(s, j, dtype=int), b)
                X, Y = point(r, th)
                out.append({"cell": f"D{i}{j}", "coordinate": coord, "level": level, "X": X, "Y": Y})
    return out


def zone_geometry(model: str = "hexagon", label_radius: float = 1.22):
    """The 12 docking zones on the boundary r = 1 (MATH.md section 2).

    Parameters
    ----------
    model : {"hexagon", "disc"}
    label_radius : float
        Distance of each label from the centre, along its zone angle.

    Returns
    -------
    list of dict
        For k = 0..11: ``k``, ``name`` (from ``grammar.symbols``), ``angle``
        (k pi/6), ``kind`` ("point" for the double docks (x i y j), "arc" for
        the single docks (x i), (y j)), ``X``, ``Y`` (the point, or the open
        arc ((k-1) pi/6, (k+1) pi/6) as a polyline) and ``label_xy``.
    """
    from agv_graph_control.grammar.symbols import SYMBOLS, symbol_angle

    point = hexagon_point if model == "hexagon" else disc_point
    out = []
    for k, name in enumerate(SYMBOLS):
        angle = float(symbol_angle(k))
        if k % 2:
            X, Y = point(1.0, angle)
            X, Y = np.atleast_1d(X), np.atleast_1d(Y)
            kind = "point"
        else:
            th = np.linspace(angle - math.pi / 6, angle + math.pi / 6, 25)
            X, Y = point(np.ones_like(th), th)
            kind = "arc"
        out.append({"k": k, "name": name, "angle": angle, "kind": kind, "X": X, "Y": Y,
                    "label_xy": (label_radius * math.cos(angle), label_radius * math.sin(angle))})
    return out


def fin_attachments():
    """Where the six fins are glued to D (MATH.md sections 6.2 and 9), from F^-1.

    The fin {iota(x) = iota(y) = i, |x| < |y|} is glued along the branch line
    "x at v0, y on e_i"; the fin with |y| < |x| along "y at v0, x on e_i".

    Returns
    -------
    list of dict
        Each with ``edge`` i, ``nearer`` ("x" if |x| < |y|, else "y"),
        ``name`` (e.g. "fin1 |x|<|y|"), ``angle`` of the branch line.
    """
    out = []
    for i in (1, 2, 3):
        for nearer in ("x", "y"):
            if nearer == "x":
                _, th = F_inverse(0, 0.0, i, 0.5)
                name = f"fin{i} |x|<|y|"
            else:
                _, th = F_inverse(i, 0.5, 0, 0.0)
                name = f"fin{i} |y|<|x|"
            out.append({"edge": i, "nearer": nearer, "name": name, "angle": float(th),
                        "up": 1.0 if nearer == "x" else -1.0})
    return out


def embed_configuration(ix, a, iy, b, model: str = "hexagon", height: float = 1.0):
    """Embed configurations of C in R^3 (the picture of Theorem thm_Space).

    D goes to the plane z = 0 (hexagon or disc model); a fin point with near
    distance s and far distance d goes to the spoke point of radius d of its
    attaching branch line, at z = height * s (|x| < |y|) or -height * s
    (|y| < |x|). The map is continuous
    (at s = 0 a fin point meets its branch line) and injective on C.

    Returns
    -------
    X, Y, Z : ndarray
        NaN at the collision.
    """
    point = hexagon_point if model == "hexagon" else disc_point
    ix, a, iy, b = normalize(ix, a, iy, b)
    fin = is_fin(ix, iy)
    r, theta = F_inverse(ix, a, iy, b)
    near = np.minimum(a, b)
    far = np.maximum(a, b)
    # The fin is glued where its near AGV is at v0: evaluate F^-1 there.
    fin_r, fin_theta = F_inverse(np.where(a < b, 0, ix), np.where(a < b, 0.0, a),
                                 np.where(a < b, iy, 0), np.where(a < b, b, 0.0))
    r = np.where(fin, far, r)
    theta = np.where(fin, fin_theta, theta)
    X, Y = point(r, theta)
    Z = np.where(fin, height * near * np.where(a < b, 1.0, -1.0), 0.0)
    bad = ~np.isfinite(fin_r) & fin
    return np.where(bad, np.nan, X), np.where(bad, np.nan, Y), np.where(bad | ~np.isfinite(X), np.nan, Z)


def fin_triangle(attachment_angle: float, up: float = 1.0, model: str = "hexagon", height: float = 1.0):
    """Corners of a fin in R^3: (collision at v0, far AGV docked with near at v0, both docked).

    ``up`` is +1 for the fins with |x| < |y| and -1 for the others (see
    :func:`fin_attachments`). The side from the first to the third corner is the
    diagonal |x| = |y| (not in C).
    """
    point = hexagon_point if model == "hexagon" else disc_point
    mx, my = point(1.0, attachment_angle)
    return np.array([[0.0, 0.0, 0.0], [float(mx), float(my), 0.0], [float(mx), float(my), up * height]])


def disc_velocity(field, r, theta):
    """A field's velocity in disc coordinates (rdot, thetadot) on D.

    Inverts the corrected push-forward of MATH.md section 3: on |y| <= |x|,
    rdot = d|x|/dt and d|y|/dt = rdot |y|/|x| + (3/2) sigma thetadot (|x|^2+|y|^2)/|x|;
    on |x| <= |y| the roles are exchanged with a minus sign. Points on a branch
    line (one AGV at v0) give NaN: sample off them.

    Returns
    -------
    rdot, thetadot : ndarray
    """
    from agv_graph_control.ygraph.homeomorphism import F

    r, theta = np.broadcast_arrays(np.asarray(r, dtype=float), np.asarray(theta, dtype=float))
    ix, a, iy, b = F(r, theta)
    v = field.velocity(ix, a, iy, b)
    da = np.asarray(v.da, dtype=float)
    db = np.asarray(v.db, dtype=float)
    t = np.mod(theta, TWO_PI)
    sig = np.where(np.mod(np.floor(3.0 * t / math.pi), 2) == 0, 1.0, -1.0)
    q = 1.5 * sig * (a * a + b * b)
    with np.errstate(divide="ignore", invalid="ignore"):
        lower = b <= a
        rdot = np.where(lower, da, db)
        thetadot = np.where(lower, (db - da * b / a) * a / q, -(da - db * a / b) * b / q)
    on_branch = (ix == 0) | (iy == 0)
    return np.where(on_branch, np.nan, rdot), np.where(on_branch, np.nan, thetadot)


def cartesian_velocity(r, theta, rdot, thetadot):
    """Disc velocity (rdot, thetadot) as a planar vector at r (cos theta, sin theta)."""
    c, s = np.cos(theta), np.sin(theta)
    return rdot * c - r * thetadot * s, rdot * s + r * thetadot * c


def orbit_to_disc(ix, a, iy, b):
    """Split a sampled orbit into its disc part and its fin part.

    Returns
    -------
    dict
        ``r``, ``theta`` (NaN on fins), ``fin`` (bool mask), ``fin_attach``
        (the attaching branch angle on fins, NaN elsewhere), ``near``,
        ``far`` (distances on fins).
    """
    ix, a, iy, b = normalize(ix, a, iy, b)
    fin = is_fin(ix, iy)
    r, theta = F_inverse(ix, a, iy, b)
    _, attach = F_inverse(np.where(a < b, 0, ix), np.where(a < b, 0.0, a),
                          np.where(a < b, iy, 0), np.where(a < b, b, 0.0))
    return {"r": np.where(fin, np.nan, r), "theta": np.where(fin, np.nan, theta), "fin": fin,
            "fin_attach": np.where(fin, attach, np.nan),
            "near": np.minimum(a, b), "far": np.maximum(a, b)}
