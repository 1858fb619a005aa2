"""Speed of the fleet simulator with the field method (docs/fleet_design.md section 6).

Prints, measured on this machine (one core, one process):

1. 200 AGVs on a 1,000-edge layout (a 20 x 20 grid of 6 m aisles with 240 dock spurs): the
   simulated time per second of wall time (the real-time factor) and the time per step;
2. the time per step against N from 10 to 500 on a 1,680-edge layout (24 x 24 grid, a dock
   on every vertex), with a least-squares line through the points and its R^2.

Usage: ``python benchmarks/fleet_perf.py [--json] [--duration T] [--warm T] [--sizes 10,...]
[--part headline|scaling|both]``. Times are CPU times of the process (``time.process_time``).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from agv_graph_control.fleet import FleetLayout, FleetSettings, Simulator
from agv_graph_control.fleet.field_method import FieldMethod
from agv_graph_control.graph import GuidePathGraph


def grid_layout(rows: int, cols: int, spurs: int | None = None, spacing: float = 6.0,
                spur: float = 3.0) -> GuidePathGraph:
    """A grid of two-way aisles with ``spurs`` dead-end docks (default: one per vertex)."""
    verts, edges = {}, []
    for r in range(rows):
        for c in range(cols):
            verts[f"v{r}_{c}"] = (c * spacing, r * spacing)
    for r in range(rows):
        for c in range(cols):
            if c + 1 < cols:
                edges.append((f"h{r}_{c}", f"v{r}_{c}", f"v{r}_{c + 1}"))
            if r + 1 < rows:
                edges.append((f"u{r}_{c}", f"v{r}_{c}", f"v{r + 1}_{c}"))
    cells = [(r, c) for r in range(rows) for c in range(cols)]
    if spurs is not None:
        pick = np.random.default_rng(0).permutation(len(cells))[:spurs]
        cells = [cells[k] for k in sorted(pick)]
    for r, c in cells:
        verts[f"d{r}_{c}"] = (c * spacing + spur / 1.4142, r * spacing + spur / 1.4142)
        edges.append((f"s{r}_{c}", f"v{r}_{c}", f"d{r}_{c}", spur))
    return GuidePathGraph(verts, edges, name=f"grid{rows}x{cols}")


def measure(layout: FleetLayout, agvs: int, duration: float, warm: float = 10.0) -> dict:
    """Wall time per step of the field method after ``warm`` simulated seconds."""
    settings = FleetSettings(duration=duration + warm, seed=1)
    sim = Simulator(layout, FieldMethod(), agvs, "random:1", settings)
    warm_steps = int(round(warm / settings.time_step))
    for _ in range(warm_steps):
        sim.step()
    steps = int(round(duration / settings.time_step))
    t0 = time.process_time()
    for _ in range(steps):
        sim.step()
    cpu = time.process_time() - t0
    res = sim.result()
    return {"agvs": agvs, "edges": layout.n_edges, "steps": steps, "cpu_s": cpu,
            "step_ms": 1e3 * cpu / steps, "real_time_factor": duration / cpu,
            "orders_completed": res.orders_completed, "collisions": res.collisions}


def plot_scaling(out: dict, figure: str) -> int:
    """Step time against N with the least-squares line (PNG and SVG at ``figure``)."""
    from agv_graph_control.plot._mpl import new_figure, save_figure

    rows = out["scaling"]
    n = np.array([r["agvs"] for r in rows], dtype=float)
    y = np.array([r["step_ms"] for r in rows])
    fig = new_figure((5.0, 3.6))
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(n, y, "o-", label="field method, measured")
    if out.get("fit_ms_per_agv") is not None:
        xs = np.linspace(0, n.max(), 50)
        ax.plot(xs, out["fit_intercept_ms"] + out["fit_ms_per_agv"] * xs, "k--", lw=1,
                label=f"least squares (R$^2$ = {out['fit_r2']:.2f})")
    ax.axhline(5.0, color="r", lw=0.8, ls=":", label="20x real time (5 ms per 0.1 s step)")
    ax.set_xlabel("AGVs N")
    ax.set_ylabel("CPU time per step (ms)")
    ax.set_title(f"step time against N, {out['scaling_layout_edges']} edges", fontsize=10)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    png, _ = save_figure(fig, figure)
    print(f"wrote {png}")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0,
                        help="simulated seconds measured per point (default 60)")
    parser.add_argument("--warm", type=float, default=10.0,
                        help="simulated seconds run before each measurement (default 10)")
    parser.add_argument("--sizes", default="10,20,50,100,200,350,500")
    parser.add_argument("--part", choices=("headline", "scaling", "both"), default="both",
                        help="measure only the 200-AGV headline or only the scaling series")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--plot-from", metavar="JSON",
                        help="draw the step time against N from the --json output of a scaling "
                             "run (into --figure), running nothing")
    parser.add_argument("--figure", default="docs/figures/fleet_step_time",
                        help="figure path without extension (default docs/figures/fleet_step_time)")
    args = parser.parse_args()
    if args.plot_from:
        with open(args.plot_from, encoding="utf-8") as fh:
            return plot_scaling(json.load(fh), args.figure)
    out = {}
    if args.part != "scaling":
        big = FleetLayout(grid_layout(20, 20, spurs=240))
        out["headline"] = measure(big, 200, args.duration, args.warm)
    if args.part != "headline":
        scale = FleetLayout(grid_layout(24, 24))
        sizes = [int(s) for s in args.sizes.split(",")]
        rows = [measure(scale, n, args.duration / 2, args.warm) for n in sizes]
        out.update(scaling_layout_edges=scale.n_edges, scaling=rows)
        if len(rows) >= 2:
            n = np.array([r["agvs"] for r in rows], dtype=float)
            y = np.array([r["step_ms"] for r in rows])
            slope, icpt = np.polyfit(n, y, 1)
            r2 = 1.0 - np.sum((y - (slope * n + icpt)) ** 2) / np.sum((y - y.mean()) ** 2)
            out.update(fit_ms_per_agv=slope, fit_intercept_ms=icpt, fit_r2=r2)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    head = out.get("headline")
    if head:
        print(f"200 AGVs on {head['edges']} edges: {head['step_ms']:.2f} ms per 0.1 s step, "
              f"{head['real_time_factor']:.1f}x real time (CPU time of one process)")
    if "scaling" not in out:
        return 0
    rows, slope, icpt, r2 = out["scaling"], out.get("fit_ms_per_agv"), out.get(
        "fit_intercept_ms"), out.get("fit_r2")
    print(f"step time against N on {out['scaling_layout_edges']} edges:")
    for r in rows:
        print(f"  N = {r['agvs']:4d}: {r['step_ms']:7.2f} ms per step, "
              f"{r['real_time_factor']:6.1f}x real time, {r['collisions']} collisions")
    if slope is not None:
        print(f"least-squares line: {icpt:.2f} ms + {slope * 1e3:.2f} us per AGV "
              f"(R^2 = {r2:.3f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
