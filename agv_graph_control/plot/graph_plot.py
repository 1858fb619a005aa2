"""Picture of a guide-path graph in its planar embedding (the paper's Y-graph figure)."""

from __future__ import annotations

import math

import numpy as np

from ._mpl import EDGE_COLORS, new_figure

#: One-way lanes are drawn in this colour.
ONE_WAY_COLOR = "#e07b00"


def graph_geometry(graph, samples: int = 60):
    """Polylines, label positions and stations of a guide-path graph.

    Parameters
    ----------
    graph : GuidePathGraph

    Returns
    -------
    dict
        ``edges``: list of dicts with ``name``, ``tail``, ``head``, ``xy``
        (polyline, shape (samples, 2), tail to head), ``mid`` (the point at half
        length) and ``direction`` (unit tangent there); ``vertices``: name ->
        (x, y); ``stations``: the vertex names marked as stations (the graph's
        ``stations`` if it declares any, else its leaves, the vertices of
        degree 1, where AGVs dock).
    """
    edges = []
    for name, e in graph.edges.items():
        d = np.linspace(0.0, e.length, samples)
        xy = np.asarray(graph.position_xy(name, d))
        mid = np.asarray(graph.position_xy(name, 0.5 * e.length))
        ahead = np.asarray(graph.position_xy(name, min(e.length, 0.5 * e.length + 1e-3 * e.length)))
        tangent = ahead - mid
        norm = float(np.hypot(*tangent))
        edges.append({"name": name, "tail": e.tail, "head": e.head, "xy": xy, "mid": mid,
                      "direction": tangent / norm if norm > 0 else np.array([1.0, 0.0])})
    declared = getattr(graph, "stations", None)
    if declared:
        stations = [str(s) for s in (declared.keys() if hasattr(declared, "keys") else declared)]
    else:
        stations = [v for v in graph.vertices if graph.degree(v) == 1]
    return {"edges": edges, "vertices": dict(graph.vertices), "stations": stations}


def _free_direction(edges, vertex) -> float:
    """Angle pointing into the widest gap between the edges at a vertex (where its label goes)."""
    angles = []
    for e in edges:
        for end, sl in ((e["tail"], slice(0, 2)), (e["head"], slice(-1, -3, -1))):
            if end == vertex:
                p = e["xy"][sl]
                d = p[1] - p[0]
                if np.hypot(*d) > 0:
                    angles.append(math.atan2(d[1], d[0]))
    if not angles:
        return math.pi / 4
    a = np.sort(np.mod(angles, 2 * math.pi))
    gaps = np.diff(np.r_[a, a[0] + 2 * math.pi])
    k = int(np.argmax(gaps))
    if len(a) == 1:
        return float(a[0] + math.pi)
    return float(a[k] + 0.5 * gaps[k])


def plot_graph(graph=None, ax=None, title: str | None = None, positions=None):
    """Draw a guide-path graph: edges (with their direction, tail to head), vertices, stations.

    Parameters
    ----------
    graph : GuidePathGraph, optional
        Default: the Y-graph.
    ax : matplotlib Axes, optional
        Draw into this axes; default a new figure.
    title : str, optional
    positions : dict, optional
        AGV name -> (edge, distance from tail), drawn as labelled discs.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if graph is None:
        from agv_graph_control.graph.guide_path import ygraph

        graph = ygraph()
    geo = graph_geometry(graph)
    if ax is None:
        fig = new_figure((6.0, 5.6))
        ax = fig.add_subplot(1, 1, 1)
    else:
        fig = ax.figure
    allxy = np.concatenate([e["xy"] for e in geo["edges"]])
    span = float(np.max(np.ptp(allxy, axis=0))) or 1.0
    off = 0.035 * span
    palette = list(EDGE_COLORS.values())
    one_way = set(getattr(graph, "one_way", ()) or ())
    for k, e in enumerate(geo["edges"]):
        color = palette[k % len(palette)] if len(geo["edges"]) <= 3 else "#555555"
        if e["name"] in one_way:
            color = ONE_WAY_COLOR
        ax.plot(e["xy"][:, 0], e["xy"][:, 1], "-", color=color, lw=3, solid_capstyle="round", zorder=1)
        m, t = e["mid"], e["direction"]
        # A one-way lane: two filled arrowheads (its only direction); a two-way edge: one open
        # arrowhead (tail to head, the direction of its positions).
        style = "-|>" if e["name"] in one_way else "->"
        for shift in ((-0.9, 0.9) if e["name"] in one_way else (0.0,)):
            c = m + shift * off * t
            ax.annotate("", xy=c + 0.6 * off * t, xytext=c - 0.6 * off * t,
                        arrowprops={"arrowstyle": style, "color": color, "lw": 1.5, "mutation_scale": 22}, zorder=2)
        normal = np.array([-t[1], t[0]])
        if abs(normal[1]) >= abs(normal[0]):
            ha, va = "center", ("bottom" if normal[1] > 0 else "top")
        else:
            ha, va = ("left" if normal[0] > 0 else "right"), "center"
        big = len(geo["edges"]) <= 6 and len(e["name"]) <= 4
        ax.text(*(m + 0.8 * off * normal), e["name"], color=color, fontsize=12 if big else 8.5, ha=ha,
                va=va, fontweight="bold", zorder=5, bbox={"fc": "white", "ec": "none", "alpha": 0.8, "pad": 0.2})
    stations = set(geo["stations"])
    for v, (x, y) in geo["vertices"].items():
        if v in stations:
            ax.plot(x, y, "s", ms=13, mfc="white", mec="black", mew=1.8, zorder=3)
        else:
            ax.plot(x, y, "o", ms=9, color="black", zorder=3)
        ang = _free_direction(geo["edges"], v)
        d = np.array([math.cos(ang), math.sin(ang)])
        ha = "left" if d[0] > 0.3 else ("right" if d[0] < -0.3 else "center")
        va = "bottom" if d[1] > 0.3 else ("top" if d[1] < -0.3 else "center")
        ax.text(x + 0.9 * off * d[0], y + 0.9 * off * d[1], v, ha=ha, va=va, zorder=4,
                fontsize=12 if len(geo["vertices"]) <= 8 else 8.5)
    if positions:
        for k, (agv, (edge, dist)) in enumerate(positions.items()):
            p = np.asarray(graph.position_xy(edge, dist))
            ax.plot(*p, "o", ms=16, color=f"C{k}", zorder=5)
            ax.text(*p, str(agv), ha="center", va="center", color="white", fontsize=9, zorder=6)
    ax.plot([], [], "s", ms=10, mfc="white", mec="black", label="station (AGVs dock here)")
    ax.plot([], [], "o", ms=7, color="black", label="junction")
    if one_way:
        ax.plot([], [], "-", lw=3, color=ONE_WAY_COLOR, label="one-way lane (arrows: its direction)")
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, -0.14), ncol=3 if one_way else 2, frameon=False,
              fontsize=9)
    ax.set_aspect("equal")
    lo, hi = allxy.min(axis=0) - 3 * off, allxy.max(axis=0) + 3 * off
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_xticks([])
    ax.set_yticks([])
    for s in ax.spines.values():
        s.set_visible(False)
    name = getattr(graph, "name", "") or "guide-path graph"
    ax.set_title(title or (f"{name}: {len(graph.vertices)} vertices, {len(graph.edges)} edges "
                           f"(arrows: tail to head{'; orange: one-way' if one_way else ''})"), fontsize=11)
    return fig
