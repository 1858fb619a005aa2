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


def _draw_layout(ax, layout, separation: float, regions: bool = True):
    from .graph_plot import ONE_WAY_COLOR

    graph = layout.graph
    one_way = {layout.edge_names[k] for k in np.flatnonzero(layout.one_way)}
    for name, xy in zip(graph.edges, _edges_xy(graph)):
        lane = name in one_way
        ax.plot(xy[:, 0], xy[:, 1], "-", color=ONE_WAY_COLOR if lane else "#bbbbbb", lw=2.2,
                solid_capstyle="round", zorder=1)
        if lane:  # its one direction, tail to head, as `agv plot graph` draws it
            m = len(xy) // 2
            ax.annotate("", xy=xy[m + 1], xytext=xy[m - 1],
                        arrowprops={"arrowstyle": "-|>", "color": ONE_WAY_COLOR, "lw": 1.2, "mutation_scale": 14},
                        zorder=2)
    for v in (layout.junctions if regions else ()):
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
    if np.any(layout.one_way):
        from .graph_plot import ONE_WAY_COLOR

        ax.plot([], [], "-", lw=2.2, color=ONE_WAY_COLOR, label="one-way lane (arrow: its direction)")
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, -0.1), ncol=4 if np.any(layout.one_way) else 3,
              frameon=False, fontsize=8)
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
    least = ("least separation -" if result.min_separation is None  # never two on one edge
             else f"least separation {result.min_separation:.2f} m")
    stuck = "".join(f", {w.upper()}" for w in result.stuck)
    fig.suptitle(f"{result.method} on {layout.name}: {result.agvs} AGVs, {result.orders_completed} "
                 f"orders in {result.duration:.0f} s, {result.collisions} collisions, {least}{stuck}",
                 fontsize=10, color="firebrick" if stuck else "black")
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


def fleet_recording_series(recording, graph, step: float = 0.5) -> dict:
    """What `plot_fleet_recording` draws, from a fleet recording (``agv run FLEET --record``).

    Returns
    -------
    dict
        ``paths`` (agv -> (x, y) arrays of its recorded positions), ``t`` and ``least`` (the least
        along-graph distance between any two AGVs, each at its latest recorded state, every
        ``step`` s), ``stops`` (agv -> [(t_start, t_end, reason)]) and ``done`` (times of
        ``done`` order events).
    """
    from agv_graph_control.control.stamped_state import tables

    tab = tables(graph)
    series = recording.vehicle_series()
    paths = {}
    for a, s in series.items():
        xy = np.array([graph.position_xy(e, float(p))[:2] for e, p in zip(s["edge"], s["position"])
                       if e in graph.edges and np.isfinite(p)])
        paths[a] = xy.reshape(-1, 2)
    t_all = [t for s in series.values() for t in s["t"]]
    ts, least = [], []
    if len(series) >= 2 and t_all:
        ids = sorted(series)
        idx = {a: 0 for a in ids}
        for t in np.arange(min(t_all), max(t_all) + 1e-9, step):
            pos = {}
            for a in ids:
                s = series[a]
                while idx[a] + 1 < len(s["t"]) and s["t"][idx[a] + 1] <= t:
                    idx[a] += 1
                if s["t"][idx[a]] <= t and s["edge"][idx[a]] in graph.edges:
                    pos[a] = (s["edge"][idx[a]], float(s["position"][idx[a]]))
            if len(pos) < 2:
                continue
            names = sorted(pos)
            best = min(tab.distance(*pos[a], *pos[b]) for i, a in enumerate(names) for b in names[i + 1:])
            ts.append(float(t))
            least.append(best)
    stops: dict = {}
    open_at: dict = {}
    end = max(t_all) if t_all else 0.0
    for r in recording.of_kind("protective_stop"):
        a = r.get("agv_id")
        if a is None or (r["active"] and r.get("stop_kind") == "halt"):
            continue   # braking to rest before the node exits (the run's end): no protective stop, as the summary counts
        if r["active"] and a not in open_at:
            open_at[a] = (float(r["t"]), str(r.get("reason", "")))
        elif not r["active"] and a in open_at:
            t0, why = open_at.pop(a)
            stops.setdefault(a, []).append((t0, float(r["t"]), why))
    for a, (t0, why) in open_at.items():
        stops.setdefault(a, []).append((t0, end, why))
    done = [float(r["t"]) for r in recording.of_kind("order_event") if r.get("event") == "done"]
    return {"paths": paths, "t": np.array(ts), "least": np.array(least), "stops": stops, "done": done}


def plot_fleet_recording(recording, title: str | None = None):
    """Draw a recorded fleet run: every AGV's path on the layout, the least separation over time
    (with the authorities' floor), each AGV's protective stops and the orders done.

    Parameters
    ----------
    recording : Recording
        Read from a file written by ``agv run FLEET_CONFIG --record FILE`` (header ``fleet``), or by
        ``agv run CONFIG --record FILE`` on a layout other than the Y-graph (mode ``single``): the
        same panels without the junction regions and orders.

    Returns
    -------
    matplotlib.figure.Figure
        ``fig.agv_fleet_run`` holds `fleet_recording_series`.
    """
    from agv_graph_control.fleet.layout import FleetLayout
    from agv_graph_control.graph import load_graph

    hdr = recording.header
    layout = FleetLayout(load_graph(str(hdr["graph"])))
    graph = layout.graph
    g = fleet_recording_series(recording, graph)
    fleet = bool(hdr.get("fleet"))
    fig = new_figure((14.0, 7.0))
    ax = fig.add_axes([0.03, 0.08, 0.46, 0.84])
    _draw_layout(ax, layout, float(hdr.get("separation", 1.0)), regions=fleet)
    ids = sorted(g["paths"])
    for k, a in enumerate(ids):
        xy = g["paths"][a]
        if len(xy):
            color = f"C{k % 10}"
            ax.plot(xy[:, 0], xy[:, 1], "-", color=color, lw=1.2, alpha=0.7, zorder=3, label=a)
            ax.plot(*xy[0], "o", color="white", mec=color, ms=7, zorder=4)
            ax.plot(*xy[-1], "s", color=color, ms=6, zorder=4)
    ax.set_aspect("equal")
    ax.axis("off")
    if 0 < len(ids) <= 20:
        ax.legend(loc="lower center", bbox_to_anchor=(0.5, -0.08), ncol=min(len(ids), 8), frameon=False,
                  fontsize=8)
    what = (f"Recorded fleet run on {hdr['graph']}: {len(ids)} AGVs, {hdr.get('regions', 1)} region(s)" if fleet
            else f"Recorded run on {hdr['graph']} ({hdr.get('config', '')}): {len(ids)} AGV{'s' * (len(ids) != 1)}")
    ax.set_title(title or f"{what}\npaths (white dot: start, square: end)", fontsize=10)
    a1 = fig.add_axes([0.56, 0.56, 0.41, 0.36])
    if len(g["t"]):
        a1.plot(g["t"], g["least"], "-", color="#1b9e77", lw=1.4, label="least separation")
    floor = hdr.get("min_separation")
    if floor is not None:
        a1.axhline(float(floor), color="#d62728", ls="--", lw=1.0, label=f"authorities' floor {float(floor):g} m")
    for t in g["done"]:
        a1.axvline(t, color="#999999", lw=0.6, alpha=0.6)
    a1.set_ylabel("m")
    if len(hdr.get("agv_ids") or ids) < 2:
        a1.text(0.5, 0.5, "one AGV: no separation to judge", ha="center", va="center", transform=a1.transAxes)
    a1.set_title("least along-graph distance between two AGVs" + (" (grey: an order done)" if fleet else ""),
                 fontsize=9)
    a1.legend(fontsize=8, loc="upper right")
    a2 = fig.add_axes([0.56, 0.08, 0.41, 0.36], sharex=a1)
    for k, a in enumerate(ids):
        for t0, t1, _why in g["stops"].get(a, []):
            a2.plot([t0, max(t1, t0 + 0.1)], [k, k], "-", color="#d62728", lw=5, solid_capstyle="butt")
    a2.set_yticks(range(len(ids)))
    a2.set_yticklabels(ids, fontsize=7)
    a2.set_xlabel("time [s]")
    ts = [float(r["t"]) for r in recording.records if "t" in r]
    if ts and max(ts) > min(ts):   # the run's span, also where no separation was judged (one AGV)
        a1.set_xlim(min(ts), max(ts))
    a2.set_title(f"protective stops ({sum(len(v) for v in g['stops'].values())})", fontsize=9)
    fig.agv_fleet_run = g
    return fig
