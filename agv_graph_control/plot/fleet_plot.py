"""Pictures of fleets: a layout with AGVs, routes and junction regions; a recorded run as a
picture and a GIF; throughput against fleet size for the benchmark (docs/fleet.md)."""

from __future__ import annotations

import math

import numpy as np

from ._mpl import new_figure

#: Colour of each method in the benchmark plot.
METHOD_COLORS = {"field": "#1b9e77", "zones": "#d95f02", "prioritized": "#7570b3", "pibt": "#e7298a"}


def _edges_xy(graph, samples: int = 24):
    out = []
    for name, e in graph.edges.items():
        d = np.linspace(0.0, e.length, samples)
        out.append(np.asarray(graph.position_xy(name, d)))
    return out


def _draw_layout(ax, layout, separation: float):
    graph = layout.graph
    for xy in _edges_xy(graph):
        ax.plot(xy[:, 0], xy[:, 1], "-", color="#bbbbbb", lw=2.2, solid_capstyle="round", zorder=1)
    for v in layout.junctions:
        x, y = graph.vertices[graph.vertex_names[v]]
        ax.add_patch(_circle(ax, (x, y), separation, fc="#fdd49e", ec="#e6550d", lw=0.8, alpha=0.6, zorder=0))
    for v in layout.stations:
        x, y = graph.vertices[graph.vertex_names[v]]
        ax.plot(x, y, "s", ms=6, mfc="white", mec="black", mew=1.0, zorder=2)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    for s in ax.spines.values():
        s.set_visible(False)


def _circle(ax, xy, r, **kw):
    from matplotlib.patches import Circle

    return Circle(xy, r, **kw)


def _route_xy(layout, edge: int, dist: float, goal: int):
    """Planar polyline from a position to the goal vertex along a shortest route."""
    graph = layout.graph
    if goal < 0:
        return None
    tail, head = int(layout.tail[edge]), int(layout.head[edge])
    to_head = layout.length[edge] - dist + layout.distance[head, goal]
    to_tail = dist + layout.distance[tail, goal]
    ename = graph.edge_names[edge]
    if not (math.isfinite(to_head) or math.isfinite(to_tail)):
        return None
    if to_head <= to_tail:
        first = np.asarray(graph.position_xy(ename, np.linspace(dist, layout.length[edge], 8)))
        start = head
    else:
        first = np.asarray(graph.position_xy(ename, np.linspace(dist, 0.0, 8)))
        start = tail
    pts = [first]
    verts = layout.route(start, goal)
    for a, b in zip(verts[:-1], verts[1:]):
        arc = layout.arc_between(a, b)
        e, fwd = arc // 2, arc % 2 == 0
        d = np.linspace(0.0, layout.length[e], 8)
        pts.append(np.asarray(graph.position_xy(graph.edge_names[e], d if fwd else d[::-1])))
    return np.concatenate(pts)


def plot_fleet_frame(layout, edge, dist, goal, separation: float = 1.0, ax=None, title: str = "",
                     routes: bool = True):
    """A layout with the AGVs (numbered discs), their routes to their goals and the junction
    regions (discs of radius delta around the junctions).

    Parameters
    ----------
    layout : FleetLayout
    edge, dist, goal : array_like, shape (N,)
        Positions (edge index, distance from tail) and goal vertices (-1: none).
    separation : float
    """
    if ax is None:
        fig = new_figure((7.5, 6.2))
        ax = fig.add_subplot(1, 1, 1)
    else:
        fig = ax.figure
    _draw_layout(ax, layout, separation)
    graph = layout.graph
    edge, dist, goal = np.asarray(edge), np.asarray(dist), np.asarray(goal)
    n = len(edge)
    for i in range(n):
        color = f"C{i % 10}"
        if routes:
            r = _route_xy(layout, int(edge[i]), float(dist[i]), int(goal[i]))
            if r is not None:
                ax.plot(r[:, 0], r[:, 1], "-", color=color, lw=1.4, alpha=0.55, zorder=3)
                ax.plot(*r[-1], "*", color=color, ms=11, zorder=4)
        p = np.asarray(graph.position_xy(int(edge[i]), float(dist[i])))
        ax.plot(*p, "o", ms=11 if n <= 20 else 8, color=color, mec="black", mew=0.6, zorder=5)
        if n <= 20:
            ax.text(*p, str(i), ha="center", va="center", color="white", fontsize=7, zorder=6)
    ax.plot([], [], "s", ms=6, mfc="white", mec="black", label="station")
    ax.plot([], [], "o", ms=9, color="#fdd49e", mec="#e6550d", label="junction region (radius delta)")
    ax.plot([], [], "*", ms=9, color="C0", label="goal (route drawn)")
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, -0.1), ncol=3, frameon=False, fontsize=8)
    ax.set_title(title or f"{layout.name}: {n} AGVs", fontsize=10)
    return fig


def plot_fleet_run(layout, result, separation: float = 1.0, frames: int = 4):
    """A recorded run (`FleetResult` with a trajectory) as a strip of ``frames`` snapshots."""
    tr = result.trajectory
    if not tr or not tr["t"]:
        raise ValueError("the run has no recorded trajectory (simulate it with record_every)")
    idx = np.linspace(0, len(tr["t"]) - 1, frames).round().astype(int)
    fig = new_figure((4.2 * frames, 4.4))
    for k, j in enumerate(idx):
        ax = fig.add_subplot(1, frames, k + 1)
        plot_fleet_frame(layout, tr["edge"][j], tr["dist"][j], tr["goal"][j], separation, ax=ax,
                         title=f"t = {tr['t'][j]:.0f} s")
        leg = ax.get_legend()
        if leg is not None:
            handles, labels = ax.get_legend_handles_labels()
            leg.remove()
    fig.legend(handles, labels, loc="lower center", ncol=3, frameon=False, fontsize=9)
    fig.suptitle(f"{result.method} on {layout.name}: {result.agvs} AGVs, {result.orders_completed} "
                 f"orders in {result.duration:.0f} s, {result.collisions} collisions, least "
                 f"separation {result.min_separation if result.min_separation is not None else float('nan'):.2f} m",
                 fontsize=10)
    return fig


def pillow_available() -> bool:
    """True when matplotlib can write GIFs (Pillow is installed)."""
    try:
        import PIL  # noqa: F401
    except ImportError:
        return False
    return True


def animate_fleet_run(layout, result, path, separation: float = 1.0, fps: int = 10,
                      max_frames: int = 300) -> str:
    """Write a recorded run as a GIF (matplotlib's PillowWriter); returns the path.

    Raises
    ------
    RuntimeError
        Pillow is not installed.
    """
    if not pillow_available():
        raise RuntimeError("writing a GIF needs Pillow (pip install pillow); the picture was "
                           "written without the animation")
    from matplotlib.animation import FuncAnimation, PillowWriter

    tr = result.trajectory
    if not tr or not tr["t"]:
        raise ValueError("the run has no recorded trajectory (simulate it with record_every)")
    idx = np.unique(np.linspace(0, len(tr["t"]) - 1, min(max_frames, len(tr["t"]))).round().astype(int))
    fig = new_figure((6.4, 5.4))
    if getattr(fig, "canvas", None) is None or type(fig.canvas).__name__ == "FigureCanvasBase":
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)

    def draw(j):
        ax.clear()
        plot_fleet_frame(layout, tr["edge"][j], tr["dist"][j], tr["goal"][j], separation, ax=ax,
                         title=f"{result.method} on {layout.name}, t = {tr['t'][j]:.0f} s")
        return []

    anim = FuncAnimation(fig, draw, frames=list(idx), blit=False)
    anim.save(str(path), writer=PillowWriter(fps=fps))
    return str(path)


def plot_throughput(rows, layouts=None):
    """Throughput against fleet size, one panel per layout: every method (mean over the
    seeds, bars: min to max) and the upper bound (dashed)."""
    layouts = layouts or list(dict.fromkeys(r["layout"] for r in rows))
    fig = new_figure((4.6 * len(layouts), 4.0))
    for k, lay in enumerate(layouts):
        ax = fig.add_subplot(1, len(layouts), k + 1)
        sub = [r for r in rows if r["layout"] == lay and not r.get("refused")]
        methods = list(dict.fromkeys(r["method"] for r in sub))
        for m in methods:
            pts = sorted((r["agvs"], r["throughput"], r["throughput_min"], r["throughput_max"])
                         for r in sub if r["method"] == m)
            if not pts:
                continue
            x, y, lo, hi = (np.array(v, dtype=float) for v in zip(*pts))
            ax.errorbar(x, y, yerr=[y - lo, hi - y], fmt="o-", ms=4, lw=1.4, capsize=3,
                        color=METHOD_COLORS.get(m), label=m)
        bounds = sorted({(r["agvs"], r["upper_bound"]) for r in sub if r.get("upper_bound") is not None})
        if bounds:
            bx, by = zip(*bounds)
            ax.plot(bx, by, "k--", lw=1.2, label="upper bound")
        ax.set_xscale("log", base=2)
        ax.set_xlabel("AGVs N")
        ax.set_ylabel("throughput (orders / s)")
        ax.set_title(lay, fontsize=10)
        ax.grid(alpha=0.3)
        if k == 0:
            ax.legend(fontsize=8)
    fig.tight_layout()
    return fig
