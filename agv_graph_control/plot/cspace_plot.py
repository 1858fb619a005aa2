"""Pictures of the configuration space of two AGVs on the Y-graph.

* :func:`plot_cspace`: C embedded in R^3 as Theorem thm_Space describes it, the
  punctured hexagonal disc D of six cells with the six triangular fins standing
  on the branch lines (the paper's fig_pin5).
* :func:`plot_cells`: the coordinate system on D, six squares glued along the
  axes (fig_Coords left), and the twelve docking zones on its boundary
  (fig_Zones).
"""

from __future__ import annotations

import math

import numpy as np

from . import geometry as geo
from ._mpl import CELL_COLORS, COLLISION_COLOR, EDGE_COLORS, new_figure


def _cell_label_point(n: int, radius: float = 0.55):
    th = n * math.pi / 3 + math.pi / 6
    return geo.hexagon_point(radius, th)


def plot_cspace(elev: float = 30.0, azim: float = -75.0, show_grid: bool = True):
    """The configuration space C embedded in R^3 (Theorem thm_Space, the paper's fig_pin5).

    The unfinned part D lies in the plane z = 0 as the punctured hexagon of six
    cells D_ij; the fin {iota(x) = iota(y) = i, |x| < |y|} stands on the branch
    line "x at v0, y on e_i", pointing up, and the fin with |y| < |x| on "y at
    v0, x on e_i", pointing down; the height is the nearer AGV's distance from
    v0, the position along the spoke the farther one's. Dashed red: the
    diagonal |x| = |y| of each fin and the centre x = y = v0, the collisions,
    which are not part of C.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    fig = new_figure((9.0, 7.6))
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    # Painter's order for a view from above (elev > 0): fins below D, D, fins above D, then labels.
    ax.computed_zorder = elev <= 0
    names = geo.cell_names()
    cells = [np.column_stack([geo.cell_polygon(n), np.zeros(4)]) for n in range(6)]
    ax.add_collection3d(Poly3DCollection(cells, facecolor=CELL_COLORS, edgecolor="#444444", lw=0.8,
                                         alpha=0.85, zorder=2))
    for n in range(6):
        lx, ly = _cell_label_point(n)
        ax.text(float(lx), float(ly), 0.0, names[n], ha="center", va="center", fontsize=11,
                fontweight="bold", zorder=10)
    if show_grid:
        lines = [np.column_stack([g["X"], g["Y"], np.zeros_like(g["X"])]) for g in geo.cell_grid_lines()]
        ax.add_collection3d(Line3DCollection(lines, colors="#777777", lw=0.4, alpha=0.7, zorder=3))
    for up in (-1.0, 1.0):
        fins = [f for f in geo.fin_attachments() if f["up"] == up]
        tris = [geo.fin_triangle(f["angle"], f["up"]) for f in fins]
        colors = [EDGE_COLORS[f["edge"]] for f in fins]
        ax.add_collection3d(Poly3DCollection(tris, facecolor=colors, edgecolor=colors, lw=1.0, alpha=0.5,
                                             zorder=1 if up < 0 else 4))
        for f, tri, color in zip(fins, tris, colors):
            ax.plot(*tri[[0, 2]].T, "--", color=COLLISION_COLOR, lw=2.0, zorder=1.5 if up < 0 else 5)
            c = tri.mean(axis=0) + np.array([0.0, 0.0, 0.1 * f["up"]])
            near = f["nearer"]
            ax.text(*c, f"fin{f['edge']}\n|{near}|<|{'y' if near == 'x' else 'x'}|", ha="center",
                    va="center", fontsize=8, color=color, fontweight="bold", zorder=11,
                    bbox={"fc": "white", "ec": "none", "alpha": 0.7, "pad": 0.6})
    for bl in geo.branch_lines():
        ex, ey = geo.hexagon_point(1.0, bl["angle"])
        ax.plot([0, float(ex)], [0, float(ey)], [0, 0], color="black", lw=1.6, zorder=3.5)
        ax.text(1.2 * float(ex), 1.2 * float(ey), 0.0, bl["label"], ha="center", va="center", fontsize=9,
                bbox={"fc": "white", "ec": "none", "alpha": 0.7, "pad": 0.5}, zorder=12)
    ax.scatter([0], [0], [0], s=70, facecolor="white", edgecolor=COLLISION_COLOR, linewidth=1.8, zorder=12)
    bx, by = geo.hexagon_boundary()
    ax.plot(bx, by, np.zeros_like(bx), color="black", lw=1.2, zorder=3.5)
    ax.set_xlim(-1.15, 1.15)
    ax.set_ylim(-1.15, 1.15)
    ax.set_zlim(-1.05, 1.05)
    ax.set_box_aspect((2.3, 2.3, 2.1), zoom=1.35)
    ax.view_init(elev=elev, azim=azim)
    ax.set_axis_off()
    ax.set_title("Configuration space of two AGVs on the Y-graph: the punctured disc D (six cells D_ij,\n"
                 "one AGV on e_i, the other on e_j) with six fins (both AGVs on one edge) on the branch lines",
                 fontsize=10)
    fig.text(0.5, 0.04, "Branch line (e_i,0): x on e_i, y at v0; (0,e_j): x at v0, y on e_j.  "
             "Boundary of D: an AGV docked.  Red: collisions (not in C).", ha="center", fontsize=8.5)
    return fig


def plot_cells(levels=(0.25, 0.5, 0.75)):
    """The coordinate system on D and the twelve docking zones (fig_Coords left, fig_Zones).

    Left: the six cells D_ij, each the square (|x|, |y|) in [0,1]^2 minus the
    origin, drawn as kites of a hexagon and glued along the branch lines; thin
    lines are constant |x| (solid) and constant |y| (dotted), dashed lines the
    diagonals |x| = |y|. Right: the boundary r = max(|x|, |y|) = 1 split into the
    twelve docking zones of the grammar, labelled at their angles k pi/6
    (MATH.md section 2): the arcs are single docks, the corners double docks.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = new_figure((13.0, 6.4))
    axl = fig.add_subplot(1, 2, 1)
    axr = fig.add_subplot(1, 2, 2)
    names = geo.cell_names()
    for ax in (axl, axr):
        for n in range(6):
            poly = geo.cell_polygon(n)
            ax.fill(poly[:, 0], poly[:, 1], color=CELL_COLORS[n], alpha=0.55 if ax is axl else 0.25, lw=0)
        bx, by = geo.hexagon_boundary()
        ax.plot(bx, by, color="black", lw=1.0)
        ax.plot(0, 0, "o", ms=8, mfc="white", mec=COLLISION_COLOR, mew=1.8, zorder=5)
        ax.set_aspect("equal")
        ax.set_xlim(-1.55, 1.55)
        ax.set_ylim(-1.5, 1.5)
        ax.set_axis_off()
    for g in geo.cell_grid_lines(levels):
        axl.plot(g["X"], g["Y"], "-" if g["coordinate"] == "|x|" else ":", color="#555555", lw=0.7)
    for n, th in enumerate(geo.diagonal_angles()):
        X, Y = geo.hexagon_point(np.array([0.0, 1.0]), th)
        axl.plot(X, Y, "--", color="#333333", lw=1.0)
        tx, ty = geo.hexagon_point(0.8, th)
        rot = (math.degrees(th) + 90.0) % 180.0 - 90.0
        axl.text(float(tx), float(ty), "|x|=|y|", fontsize=7, ha="center", va="center", rotation=rot,
                 bbox={"fc": "white", "ec": "none", "pad": 0.5, "alpha": 0.8})
        lx, ly = _cell_label_point(n, 0.42)
        axl.text(float(lx), float(ly), names[n], ha="center", va="center", fontsize=12, fontweight="bold")
    for bl in geo.branch_lines():
        X, Y = geo.hexagon_point(np.array([0.0, 1.0]), bl["angle"])
        axl.plot(X, Y, color="black", lw=2.0)
        c, s = math.cos(bl["angle"]), math.sin(bl["angle"])
        axl.text(1.2 * c, 1.2 * s, bl["label"], ha="center", va="center", fontsize=11)
        axr.plot(X, Y, color="#999999", lw=0.8)
    axl.set_title("Coordinates on D: six squares (|x|, |y|) glued along the branch lines\n"
                  "solid: |x| = const, dotted: |y| = const; (e_i,0) = x on e_i with y at v0", fontsize=10)
    for z in geo.zone_geometry(label_radius=1.33):
        if z["kind"] == "arc":
            axr.plot(z["X"], z["Y"], "-", lw=5, color=EDGE_COLORS[1 + (z["k"] // 2) % 3], alpha=0.85,
                     solid_capstyle="butt")
            mx, my = geo.hexagon_point(1.0, z["angle"])
            axr.plot(float(mx), float(my), "|", ms=8, color="black")
        else:
            axr.plot(z["X"], z["Y"], "o", ms=9, color="black", zorder=6)
        axr.text(*z["label_xy"], z["name"], ha="center", va="center", fontsize=11,
                 fontweight="bold" if z["kind"] == "point" else "normal")
    axr.annotate("", xy=geo.disc_point(0.45, math.radians(100)), xytext=geo.disc_point(0.45, math.radians(20)),
                 arrowprops={"arrowstyle": "-|>", "connectionstyle": "arc3,rad=0.35", "color": "#444444"})
    axr.text(0.0, -0.12, "cyclic order\n(increasing theta)", ha="center", va="top", fontsize=8, color="#444444")
    axr.set_title("The twelve docking zones on the boundary of D (an AGV docked)\n"
                  "arcs: one AGV docked (x i), (y j); corners: both docked (x i y j)", fontsize=10)
    return fig
