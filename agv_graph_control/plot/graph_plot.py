"""Picture of a guide-path graph in its planar embedding (the paper's Y-graph figure)."""

from __future__ import annotations

import numpy as np

from ._mpl import EDGE_COLORS, new_figure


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
    for k, e in enumerate(geo["edges"]):
        color = palette[k % len(palette)] if len(geo["edges"]) <= 3 else "#555555"
        ax.plot(e["xy"][:, 0], e["xy"][:, 1], "-", color=color, lw=3, solid_capstyle="round", zorder=1)
        m, t = e["mid"], e["direction"]
        ax.annotate("", xy=m + 0.6 * off * t, xytext=m - 0.6 * off * t,
                    arrowprops={"arrowstyle": "-|>", "color": color, "lw": 1.5, "mutation_scale": 22}, zorder=2)
        normal = np.array([-t[1], t[0]])
        ax.text(*(m + 1.3 * off * normal), e["name"], color=color, fontsize=12, ha="center",
                va="center", fontweight="bold", zorder=4)
    stations = set(geo["stations"])
    for v, (x, y) in geo["vertices"].items():
        if v in stations:
            ax.plot(x, y, "s", ms=13, mfc="white", mec="black", mew=1.8, zorder=3)
        else:
            ax.plot(x, y, "o", ms=9, color="black", zorder=3)
        ax.text(x + off, y + off, v, fontsize=12, ha="left", va="bottom", zorder=4)
    if positions:
        for k, (agv, (edge, dist)) in enumerate(positions.items()):
            p = np.asarray(graph.position_xy(edge, dist))
            ax.plot(*p, "o", ms=16, color=f"C{k}", zorder=5)
            ax.text(*p, str(agv), ha="center", va="center", color="white", fontsize=9, zorder=6)
    ax.plot([], [], "s", ms=10, mfc="white", mec="black", label="station (AGVs dock here)")
    ax.plot([], [], "o", ms=7, color="black", label="junction")
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, -0.14), ncol=2, frameon=False, fontsize=9)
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
                           "(arrows: tail to head)"), fontsize=11)
    return fig
