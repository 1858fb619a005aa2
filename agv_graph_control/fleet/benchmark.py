"""The fleet benchmark: every method on the same instances, throughput against fleet size.

Measuring code (``agv bench fleet``, ``benchmarks/bench_fleet.py``), not used by the
controllers. An instance is (layout, N, order stream, seed); every method runs on it in the
common simulator (`fleet.simulator`) with the same settings, order stream (``random:SEED``),
start stations and checks. For every (layout, method, N) the runs over the seeds are summarized
(mean and spread of the throughput, order times, waits, protective stops, least separation,
collisions, deadlocks) next to the upper bound of `fleet.bounds`.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from .bounds import throughput_bound
from .layout import FleetLayout, LayoutError
from .simulator import FleetSettings, simulate

#: Bounds computed in this process, by (layout, N, settings): the flow LP takes seconds.
_BOUNDS: dict = {}
#: Methods compared by default (the registry's names).
DEFAULT_METHODS = ("field", "zones", "zones_oneway", "prioritized", "pibt")
#: Peers (every method but the field method).
PEERS = ("zones", "zones_oneway", "prioritized", "pibt")


def parse_int_list(text: str, what: str) -> list[int]:
    """``"2,4,8"`` -> [2, 4, 8]; `ValueError` naming ``what`` otherwise."""
    try:
        out = [int(x) for x in str(text).split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"{what} must be a comma-separated list of integers, e.g. 2,4,8, "
                         f"got {text!r}") from None
    if not out or any(v < 1 for v in out):
        raise ValueError(f"{what} must list integers >= 1, got {text!r}")
    return out


def run_instance(layout: FleetLayout, method: str, agvs: int, seed: int,
                 settings: FleetSettings) -> dict:
    """One run: the `FleetResult` as a dict (``refused`` holds the reason if refused)."""
    try:
        r = simulate(layout, method, agvs, orders=f"random:{seed}",
                     settings=replace(settings, seed=seed))
    except LayoutError as exc:
        return {"method": method, "layout": layout.name, "agvs": agvs, "seed": seed,
                "refused": str(exc)}
    out = r.as_dict()
    out["refused"] = None
    return out


def summarize_runs(runs: list[dict], bound: float | None) -> dict:
    """Mean and spread over the seeds of one (layout, method, N)."""
    ok = [r for r in runs if not r.get("refused")]
    base = {"layout": runs[0]["layout"], "method": runs[0]["method"], "agvs": runs[0]["agvs"],
            "seeds": len(runs), "upper_bound": bound}
    if not ok:
        base["refused"] = runs[0]["refused"]
        return base
    thr = np.array([r["throughput"] for r in ok])

    def vals(key):
        return [r[key] for r in ok if r.get(key) is not None]

    mot = vals("mean_order_time")
    mx = vals("max_order_time")
    seps = vals("min_separation")
    base.update({
        "refused": None,
        "throughput": float(thr.mean()),
        "throughput_std": float(thr.std(ddof=1)) if thr.size > 1 else 0.0,
        "throughput_min": float(thr.min()),
        "throughput_max": float(thr.max()),
        "orders_completed": int(sum(r["orders_completed"] for r in ok)),
        "mean_order_time": float(np.mean(mot)) if mot else None,
        "max_order_time": float(np.max(mx)) if mx else None,
        "max_wait": float(max(r["max_wait"] for r in ok)),
        "protective_stops": float(np.mean([r["protective_stops"] for r in ok])),
        "min_separation": float(min(seps)) if seps else None,
        "collisions": int(sum(r["collisions"] for r in ok)),
        "deadlocks": int(sum(bool(r["deadlock"]) for r in ok)),
        "livelocks": int(sum(bool(r["livelock"]) for r in ok)),
        # Runs longer than the window W: only those can show a deadlock or a livelock at all.
        "liveness_judged": int(sum(bool(r.get("liveness_judged")) for r in ok)),
        "window": float(max(r.get("window") or 0.0 for r in ok)),
        "warmup_reached": int(sum(bool(r["warmup_reached"]) for r in ok)),
        # The protocol's window (docs/FLEET-BACKGROUND: at least 20 orders per AGV after the warm-up).
        "window_orders_per_agv": float(min(r["throughput"] * (r["duration"] - r["warmup"]) / r["agvs"]
                                           for r in ok)),
        "wall_time": float(sum(r["wall_time"] for r in ok)),
        # In a window of length W each AGV may complete one order it began before the window, so
        # a run can read up to N / W above the long-run rate bound without a bug.
        "window_allowance": float(np.mean([r["agvs"] / max(r["duration"] - r["warmup"], 1e-9)
                                           for r in ok])),
    })
    base["over_bound"] = bool(bound is not None
                              and thr.mean() > bound * (1 + 1e-9) + base["window_allowance"])
    return base


def bench_fleet(graphs, agvs_list, methods=DEFAULT_METHODS, seeds=5,
                settings: FleetSettings | None = None, progress=None) -> list[dict]:
    """Summaries for every (layout, method, N) over ``seeds`` seeds (0 .. seeds-1).

    Parameters
    ----------
    graphs : sequence of str, GuidePathGraph or FleetLayout
    agvs_list : sequence of int
        Fleet sizes; those above a layout's limit are reported as refused (with the reason).
    methods : sequence of str
    seeds : int
    settings : FleetSettings, optional
    progress : callable(text), optional
    """
    settings = (settings or FleetSettings()).validated()
    rows = []
    for g in graphs:
        layout = g if isinstance(g, FleetLayout) else FleetLayout(g)
        for n in agvs_list:
            why = layout.refusal(n, settings.separation)
            bound = order_bound = None
            if why is None:
                # random:SEED orders: each order's empty trip starts at the last drop of the
                # AGV that takes it (fleet/orders.py), the tighter of the bounds of fleet.bounds.
                key = (layout.name, layout.n_edges, n, settings.max_speed, settings.separation,
                       settings.dwell, settings.max_acceleration)
                if key not in _BOUNDS:
                    _BOUNDS[key] = throughput_bound(
                        layout.graph, layout.station_names, n, settings.max_speed,
                        settings.separation, settings.dwell, settings.max_acceleration,
                        empty_trips="from_drop")
                b = _BOUNDS[key]
                bound, order_bound = b.upper_bound, b.mean_order_time
            for m in methods:
                runs = []
                for seed in range(seeds):
                    t0 = time.perf_counter()
                    runs.append(run_instance(layout, m, n, seed, settings))
                    if progress:
                        r = runs[-1]
                        what = ("refused" if r.get("refused") else
                                f"{r['throughput']:.4f}/s, {r['collisions']} collisions, "
                                f"deadlock {r['deadlock']}, livelock {r['livelock']}")
                        progress(f"{layout.name} N={n} {m} seed {seed}: {what} "
                                 f"({time.perf_counter() - t0:.1f} s)")
                    if runs[-1].get("refused"):
                        break
                row = summarize_runs(runs, bound)
                row["limit"] = layout.limits(settings.separation).max_agvs
                # Least mean order time: loaded leg rest to rest plus both dwells (fleet.bounds).
                row["order_time_lower_bound"] = order_bound
                rows.append(row)
    return rows


def compare(rows: list[dict]) -> list[dict]:
    """The issue's target ratios per layout and N: field over the best peer, over blocking
    zones and over the upper bound (``limit``: the layout's largest admitted fleet)."""
    out = []
    layouts = sorted({r["layout"] for r in rows}, key=[r["layout"] for r in rows].index)
    for lay in layouts:
        sub = [r for r in rows if r["layout"] == lay and not r.get("refused")]
        ns = sorted({r["agvs"] for r in sub})
        limit = sub[0]["limit"] if sub else None
        per_n = []
        for n in ns:
            at = {r["method"]: r for r in sub if r["agvs"] == n}
            if "field" not in at:
                continue
            peers = {m: at[m]["throughput"] for m in PEERS if m in at}
            best = max(peers, key=peers.get) if peers else None
            f = at["field"]["throughput"]
            per_n.append({
                "agvs": n, "field": f, "best_peer": best,
                "best_peer_throughput": peers.get(best) if best else None,
                "field_over_best_peer": (f / peers[best]) if best and peers[best] > 0 else None,
                "field_over_zones": (f / peers["zones"]) if peers.get("zones") else None,
                "field_over_bound": (f / at["field"]["upper_bound"]) if at["field"]["upper_bound"] else None,
            })
        out.append({"layout": lay, "limit": limit, "per_n": per_n})
    return out


def format_table(rows: list[dict]) -> str:
    """Markdown table: one line per (layout, N, method)."""
    head = ("| layout | N | method | throughput (orders/s) | spread (min-max) | upper bound | "
            "mean / max order time (s) | order time bound (s) | max wait (s) | protective stops | "
            "least sep. (m) | collisions | deadlocks |")
    lines = [head, "|" + "---|" * 13]
    for r in rows:
        if r.get("refused"):
            lines.append(f"| {r['layout']} | {r['agvs']} | {r['method']} | refused | | | | | | | | | |")
            continue
        ub = "" if r["upper_bound"] is None else f"{r['upper_bound']:.4f}"
        mot = "-" if r["mean_order_time"] is None else f"{r['mean_order_time']:.1f}"
        mx = "-" if r["max_order_time"] is None else f"{r['max_order_time']:.1f}"
        sep = "-" if r["min_separation"] is None else f"{r['min_separation']:.2f}"
        ob = "-" if r.get("order_time_lower_bound") is None else f"{r['order_time_lower_bound']:.1f}"
        lines.append(
            f"| {r['layout']} | {r['agvs']} | {r['method']} | {r['throughput']:.4f} ± "
            f"{r['throughput_std']:.4f} | {r['throughput_min']:.4f}-{r['throughput_max']:.4f} | {ub} | "
            f"{mot} / {mx} | {ob} | {r['max_wait']:.1f} | {r['protective_stops']:.1f} | {sep} | "
            f"{r['collisions']} | {deadlocks_text(r)} |")
    return "\n".join(lines)


def deadlocks_text(row: dict) -> str:
    """A row's deadlocks for the tables: the count over the runs long enough to show one (longer
    than the window W); ``not judged`` when no run was (its zero would say nothing)."""
    judged = row.get("liveness_judged", row.get("seeds"))
    if not judged:
        return f"not judged (runs < W = {row['window']:.0f} s)" if row.get("window") else "not judged"
    if judged < row.get("seeds", judged):
        return f"{row['deadlocks']} ({judged} of {row['seeds']} runs judged)"
    return str(row["deadlocks"])


def format_comparison(comp: list[dict]) -> str:
    """Markdown table of the target ratios."""
    lines = ["| layout | N | field | best peer | field / best peer | field / zones | field / bound |",
             "|---|---|---|---|---|---|---|"]

    def f(x, fmt="{:.2f}"):
        return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else fmt.format(x)

    for c in comp:
        for p in c["per_n"]:
            lines.append(f"| {c['layout']} | {p['agvs']} | {p['field']:.4f} | {p['best_peer'] or '-'} "
                         f"({f(p['best_peer_throughput'], '{:.4f}')}) | {f(p['field_over_best_peer'])} | "
                         f"{f(p['field_over_zones'])} | {f(p['field_over_bound'])} |")
    return "\n".join(lines)
