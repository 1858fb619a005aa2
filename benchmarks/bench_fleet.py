"""Regenerate docs/fleet.md: throughput against fleet size for every fleet method on the shipped layouts.

Run by ``make bench`` (``.venv/bin/python benchmarks/bench_fleet.py``). Every method (field,
zones, prioritized, pibt) runs in the common simulator on the same instances (layout, N,
``random:SEED`` orders, start stations, seeds 0..S-1) with the default settings of
`FleetSettings`; the table gives the mean over the seeds with the spread, the upper bound of
`fleet.bounds`, and the targets of the issue. Options: ``--seeds S --duration T --out FILE
--json FILE --figure PATH --layouts NAME:N1,N2,... ...`` (``--quick``: 2 seeds, short runs).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)

from agv_graph_control.fleet.benchmark import (DEFAULT_METHODS, PEERS, bench_fleet, compare,  # noqa: E402
                                               format_comparison, format_table)
from agv_graph_control.fleet.simulator import FleetSettings  # noqa: E402

#: Layouts and fleet sizes of the committed page (each layout up to its limit).
DEFAULT_LAYOUTS = ("warehouse:2,8,20,53", "loop_spurs:2,8,15", "open_rmf_example:1")


def machine() -> str:
    cpu = platform.processor() or "unknown CPU"
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import numpy
    import scipy

    return (f"{platform.system()} {platform.release()} on {platform.machine()}, {cpu}, "
            f"{os.cpu_count()} logical CPUs; Python {platform.python_version()}, numpy {numpy.__version__}, "
            f"scipy {scipy.__version__}")


def findings(rows, comp) -> list[str]:
    """The targets, measured: where they hold and where they are missed, by how much."""
    out = []
    for c in comp:
        lay, per, limit = c["layout"], c["per_n"], c["limit"]
        if not per:
            continue
        worse = [p for p in per if p["field_over_best_peer"] is not None and p["field_over_best_peer"] < 1.0]
        if worse:
            out.append(f"* **{lay}**: field is below the best peer at N = "
                       + ", ".join(f"{p['agvs']} ({p['best_peer']}: field/peer = "
                                   f"{p['field_over_best_peer']:.{3 if p['field_over_best_peer'] > 0.995 else 2}f})"
                                   for p in worse) + ".")
        else:
            out.append(f"* **{lay}**: field is at least the best peer at every measured N "
                       f"(lowest ratio {min(p['field_over_best_peer'] for p in per if p['field_over_best_peer']):.2f})."
                       if any(p["field_over_best_peer"] for p in per) else f"* **{lay}**: no peer ratio.")
        top = per[-1]
        if limit is not None and limit <= 1:
            out.append(f"  The layout admits one AGV (limit {limit}): nothing to coordinate, the 1.3x target "
                       "at the highest density does not apply.")
        elif top["field_over_zones"] is not None:
            verdict = "meets" if top["field_over_zones"] >= 1.3 else "misses"
            out.append(f"  At the highest measured density (N = {top['agvs']}, limit {limit}) field/zones = "
                       f"{top['field_over_zones']:.2f}: {verdict} the 1.3x target.")
        low = [p for p in per if limit and p["agvs"] < limit / 2 and p["field_over_bound"] is not None]
        if low:
            bad = [p for p in low if p["field_over_bound"] < 0.8]
            if bad:
                out.append("  Below half the limit field reaches " + ", ".join(
                    f"{p['field_over_bound']:.0%} of the bound at N = {p['agvs']}" for p in bad)
                    + " (target: within 20 %).")
            else:
                out.append("  Below half the limit field is within 20 % of the upper bound at every measured N.")
    bad = [r for r in rows if not r.get("refused") and (r["collisions"] or r["deadlocks"])]
    unjudged = [r for r in rows if not r.get("refused") and not r.get("liveness_judged", r["seeds"])]
    if bad:
        out.append("* Collisions or deadlocks: " + "; ".join(
            f"{r['layout']} N={r['agvs']} {r['method']}: {r['collisions']} collisions, {r['deadlocks']} deadlocks"
            for r in bad) + ".")
    elif unjudged:
        windows = sorted({(r["layout"], round(r.get("window") or 0.0)) for r in unjudged})
        out.append("* No collision in any run of any method. Deadlocks and livelocks are judged only in runs "
                   "longer than the window W (" + ", ".join(f"{lay} {w} s" for lay, w in windows) + "): "
                   f"{len(unjudged)} of {len(rows)} rows here are shorter (`not judged`); the longer runs "
                   "below judge them.")
    else:
        out.append("* No collision and no deadlock in any run of any method.")
    live = [r for r in rows if not r.get("refused") and r.get("livelocks")]
    if live:
        out.append("* Livelock flags (some order without progress for the window W while AGVs move): " + "; ".join(
            f"{r['layout']} N={r['agvs']} {r['method']}: {r['livelocks']} of {r['seeds']} runs" for r in live) + ".")
    over = [r for r in rows if not r.get("refused") and r.get("over_bound")]
    if over:
        out.append("* ABOVE THE UPPER BOUND (a bug): " + ", ".join(
            f"{r['layout']} N={r['agvs']} {r['method']}" for r in over))
    near = [r for r in rows if not r.get("refused") and not r.get("over_bound") and r.get("upper_bound")
            and r["throughput"] > r["upper_bound"] * (1 + 1e-9)]
    if near:
        out.append("* Above the upper bound by less than the window's boundary term N/W (each AGV may "
                   "complete one order it began before the window; the bound is a long-run rate, and a "
                   "row is a bug only above bound + N/W): " + ", ".join(
                       f"{r['layout']} N={r['agvs']} {r['method']} ({r['throughput']:.4f} against "
                       f"{r['upper_bound']:.4f} + {r['window_allowance']:.4f})" for r in near) + ".")
    return out


#: The rows measured by the background's protocol (``--duration 5400 --layouts ... --json`` this
#: file), shown on the page in their own section when the file exists.
LONG_JSON = os.path.join(HERE, "fleet_results_protocol.json")
#: The command that measured them (shown with them).
LONG_COMMAND = ("benchmarks/bench_fleet.py --duration 5400 --layouts warehouse:2,8,20 --json W.json --long-json '' "
                "--out /tmp/w.md --figure /tmp/w` and the same with `--layouts loop_spurs:2,4,8 --json L.json` "
                "beside it (one process per layout on the 2-core machine), their rows merged into "
                "`benchmarks/fleet_results_protocol.json")
#: Orders per AGV the protocol's window must hold (docs/FLEET-BACKGROUND.md section 1).
PROTOCOL_WINDOW_ORDERS = 20


def with_judgement(rows: list[dict], duration: float | None) -> list[dict]:
    """Give rows measured before the benchmark counted them their ``window`` W (the layout's,
    `fleet.simulator.default_window`) and ``liveness_judged`` (the runs longer than W)."""
    from agv_graph_control.fleet.layout import FleetLayout
    from agv_graph_control.fleet.simulator import FleetSettings, default_window

    for r in rows:
        if "liveness_judged" in r or r.get("refused") or duration is None:
            continue
        w = default_window(FleetLayout(r.get("layout_spec") or r["layout"]), FleetSettings(duration=duration))
        r["window"] = w
        r["liveness_judged"] = r["seeds"] if duration > w else 0
    return rows


def _rows_of(path: str) -> tuple[dict, list[dict]]:
    """The JSON of rows at ``path`` ({} if there is none) and its rows that were not refused."""
    if not path or not os.path.exists(path):
        return {}, []
    with open(path, encoding="utf-8") as fh:
        data = json.load(fh)
    return data, [r for r in data.get("rows") or [] if not r.get("refused")]


def long_runs(path: str) -> list[str]:
    """The page's section of the protocol's runs from the rows in ``path`` (none if it is missing)."""
    data, rows = _rows_of(path)
    if not rows:
        return []
    with_judgement(rows, data.get("duration"))
    comp = compare(rows)
    runs = sum(r["seeds"] for r in rows)
    warm = sum(r.get("warmup_reached", 0) for r in rows)
    window = [r["window_orders_per_agv"] for r in rows if r.get("window_orders_per_agv") is not None]
    short = [f"{r['layout_spec']} N = {r['agvs']} {r['method']} ({r['window_orders_per_agv']:.1f})"
             for r in rows if r.get("window_orders_per_agv", PROTOCOL_WINDOW_ORDERS) < PROTOCOL_WINDOW_ORDERS]
    held = (f"The window held {min(window):.1f} to {max(window):.1f} orders per AGV (the fewest in any run "
            "of a row)" if window else "The window's orders were not recorded")
    held += (f"; below {PROTOCOL_WINDOW_ORDERS} in: " + ", ".join(short) + "." if short
             else f": at least {PROTOCOL_WINDOW_ORDERS} in every run, as the protocol asks.")
    return [
        f"## The protocol's runs: {data['duration']:g} s, seeds 0..{data['seeds'] - 1}",
        "",
        f"The rows of `{os.path.relpath(path, REPO)}`, measured by `{LONG_COMMAND}`: runs meant to meet "
        "the protocol of docs/FLEET-BACKGROUND.md (a warm-up until every AGV has completed "
        f"two orders, then a window of at least {PROTOCOL_WINDOW_ORDERS} orders per AGV), on the fleet "
        f"sizes below half the layouts' limits and loop_spurs N = 8 and 15 (its limit; `--layouts loop_spurs:15`, run on 2026-12-16). The warm-up was reached in {warm} of "
        f"{runs} runs. {held} Where these and the 400 s rows above differ, these are the better estimate.",
        "",
        format_table(rows),
        "",
        format_comparison(comp),
        "",
        # These runs stop below the layouts' limits: the line on the highest density is the 400 s one.
        *[line for line in findings(rows, comp) if "highest measured density" not in line],
        "",
    ]


#: Rows of 1,200 s runs at the layouts' limits (``--duration 1200 --layouts loop_spurs:15 warehouse:53``).
DENSE_JSON = os.path.join(HERE, "fleet_results_dense_1200s.json")


def best_estimates(rows: list[dict], paths: list[str]) -> tuple[list[dict], dict]:
    """Per (layout, N) the rows of the longest runs that have the field method and a peer:
    those of the JSON files in ``paths`` (longer runs first), else ``rows``. Returns the rows
    and, per (layout, N), the duration they were measured with."""
    sets = sorted(((data.get("duration"), rows) for data, rows in map(_rows_of, paths)),
                  key=lambda d: -(d[0] or 0))
    chosen, source = [], {}
    everything = rows + [r for _, cand in sets for r in cand]
    layouts = list(dict.fromkeys(r["layout"] for r in everything))
    keys = sorted({(r["layout"], r["agvs"]) for r in everything},
                  key=lambda k: (layouts.index(k[0]), k[1]))
    for key in keys:
        for duration, cand in sets:
            at = [r for r in cand if (r["layout"], r["agvs"]) == key]
            if any(r["method"] == "field" for r in at) and any(r["method"] in PEERS for r in at):
                chosen += at
                source[key] = duration
                break
        else:
            chosen += [r for r in rows if (r["layout"], r["agvs"]) == key]
            source[key] = None
    return chosen, source


def verdict(rows: list[dict], duration: float, paths: list[str]) -> list[str]:
    """The page's section on the targets from the best estimate of every row."""
    best, source = best_estimates(rows, paths)
    comp = compare(best)
    by = {}
    for key, d in source.items():
        by.setdefault(d or duration, []).append(f"{key[0]} N = {key[1]}")
    where = "; ".join(f"{d:g} s: " + ", ".join(v) for d, v in sorted(by.items(), key=lambda x: -x[0]))
    return [
        "## The targets, from the longest runs of every row",
        "",
        "Every (layout, N) from its longest runs that have the field method and a peer (the protocol's "
        "5,400 s runs below, the 1,200 s runs at the limits in "
        f"`{os.path.relpath(DENSE_JSON, REPO)}`, else the table above): {where}.",
        "",
        format_comparison(comp),
        "",
        *findings(best, comp),
        "",
    ]


#: The section of the page that `agv bench fleet --ros` measures, kept when the page is rebuilt.
ROS_SECTION = "## The fleet over ROS 2"


def kept_ros_section(path: str) -> str:
    """The page's ROS section (from its heading to the end), as it stands in ``path``, or ""."""
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except OSError:
        return ""
    at = text.find("\n" + ROS_SECTION)
    return "" if at < 0 else text[at:].rstrip("\n") + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--layouts", nargs="+", default=list(DEFAULT_LAYOUTS), metavar="NAME:N1,N2",
                    help="layouts with their fleet sizes (default: %(default)s)")
    ap.add_argument("--methods", default=",".join(DEFAULT_METHODS))
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--duration", type=float, default=400.0)
    ap.add_argument("--out", default=os.path.join(REPO, "docs", "fleet.md"))
    ap.add_argument("--json", default=os.path.join(HERE, "fleet_results.json"))
    ap.add_argument("--figure", default=os.path.join(REPO, "docs", "figures", "fleet_throughput"))
    ap.add_argument("--long-json", default=LONG_JSON,
                    help="rows of longer runs shown in their own section (default: %(default)s; '' for none)")
    ap.add_argument("--dense-json", default=DENSE_JSON,
                    help="rows of 1,200 s runs at the layouts' limits, used by the page's verdict "
                         "(default: %(default)s; '' for none)")
    ap.add_argument("--resume", action="store_true",
                    help="keep the rows of --json already measured with the same settings")
    ap.add_argument("--quick", action="store_true", help="2 seeds of 200 s (a smoke run)")
    ap.add_argument("--minutes", type=float, default=None,
                    help="start no new row after this many minutes (run the rest with --resume)")
    ap.add_argument("--page-only", action="store_true",
                    help="write the page from the rows of --json measured with the same settings, "
                         "running nothing (a missing row is left out)")
    args = ap.parse_args(argv)
    if args.quick:
        args.seeds, args.duration = 2, 200.0
    settings = FleetSettings(duration=args.duration)
    methods = [m for m in args.methods.split(",") if m]
    done = []
    if (args.resume or args.page_only) and os.path.exists(args.json):
        with open(args.json, encoding="utf-8") as fh:
            old = json.load(fh)
        if old.get("duration") == args.duration and old.get("seeds") == args.seeds:
            done = old["rows"]
    t0 = time.perf_counter()
    skipped = False
    missing = 0
    rows = []
    for spec in args.layouts:
        name, _, ns = spec.partition(":")
        agvs = [int(x) for x in ns.split(",") if x]
        for n in agvs:
            for m in methods:
                have = [r for r in done if r["layout_spec"] == name and r["agvs"] == n and r["method"] == m]
                if have:
                    rows.append(have[0])
                    continue
                if args.page_only:
                    missing += 1
                    continue
                if args.minutes is not None and time.perf_counter() - t0 > 60.0 * args.minutes:
                    skipped = True
                    continue
                new = bench_fleet([name], [n], [m], args.seeds, settings,
                                  progress=lambda s: print(s, flush=True))
                for r in new:
                    r["layout_spec"] = name
                rows.extend(new)
                with open(args.json, "w", encoding="utf-8") as fh:
                    json.dump({"duration": args.duration, "seeds": args.seeds, "rows": rows + [
                        r for r in done if r not in rows]}, fh, indent=1)
    if skipped:
        print(f"time budget of {args.minutes:g} minutes spent; continue with --resume", flush=True)
        return 0
    with_judgement(rows, args.duration)
    spec_order = [s.partition(":")[0] for s in args.layouts]
    rows.sort(key=lambda r: (spec_order.index(r["layout_spec"]), r["agvs"],
                             methods.index(r["method"]) if r["method"] in methods else 99))
    comp = compare(rows)
    table = format_table(rows)
    ctable = format_comparison(comp)
    print(table)
    print(ctable)
    from agv_graph_control.plot import _mpl
    from agv_graph_control.plot.fleet_plot import plot_throughput

    fig = plot_throughput(rows)
    png, _ = _mpl.save_figure(fig, args.figure)
    # One recorded run as a picture: the field method with 12 AGVs on the warehouse.
    from agv_graph_control.fleet import FleetLayout, Simulator, make_method
    from agv_graph_control.plot.fleet_plot import plot_fleet_run

    lay = FleetLayout("warehouse")
    run = Simulator(lay, make_method("field"), 12, "random:0", FleetSettings(duration=90.0),
                    record_every=1.0).run()
    run_png, _ = _mpl.save_figure(plot_fleet_run(lay, run, frames=3),
                                  os.path.join(os.path.dirname(args.figure), "fleet_run"))
    run_rel = os.path.relpath(run_png, os.path.dirname(args.out))
    rel = os.path.relpath(png, os.path.dirname(args.out))
    s = settings
    page = [
        "# Fleet benchmark: throughput against fleet size",
        "",
        "Generated by `make bench` (`benchmarks/bench_fleet.py`); do not edit by hand. Every method runs in",
        "the common simulator (`agv_graph_control/fleet/simulator.py`) on the same instances: layout, fleet",
        "size N, order stream `random:SEED` (uniform over ordered pairs of distinct stations, closed system,",
        "N orders in flight, assignment by `linear_sum_assignment`), start stations, seeds "
        f"0..{args.seeds - 1}; the same collision, deadlock and livelock checks (docs/fleet_design.md section 3).",
        f"Settings: delta = {s.separation:g} m, v_max = {s.max_speed:g} m/s, a_max = {s.max_acceleration} m/s², "
        f"dwell = {s.dwell:g} s, step {s.time_step:g} s, {args.duration:g} s per run; throughput counts the orders "
        "completed after the warm-up (every AGV has completed two orders, at most half the run).",
        "",
        "Methods: **field** (docs/fleet_design.md); **zones** (`fleet/zones.py`: openTCS-style exclusive junction",
        "blocks and lane segments claimed ahead along the route and released behind, shortest routes on the",
        "two-way lanes, route reservations with direction consistency and a cycle capacity per strongly",
        "connected set of reserved lanes from the zones' own hold bound, the field method's evictions and",
        "fairness rule: docs/fleet_peers.md); **zones_oneway** (the same zones on the field method's one-way",
        "circulation, so that field and zones differ only at the junctions; both evict, on one-way lanes,",
        "only to a station on the way while AGVs are in flight, docs/fleet_design.md 4.3); **prioritized**",
        "(`fleet/prioritized.py`: space-time reservation table on the delta-grid, planning rounds, execution",
        "by an action dependency graph); **pibt** (`fleet/pibt.py`: synchronous PIBT steps with aging priorities",
        "on the delta-grid, executed by an action dependency graph). The upper bound is the least of the",
        "no-interaction, station and multicommodity-flow bounds of `fleet/bounds.py` (lane capacity v/delta,",
        "station capacity, dead-end branches, fleet size) with `empty_trips=\"from_drop\"`: in this closed",
        "system the AGV that completes an order takes the next one, so every order's empty trip starts at",
        "that AGV's last drop (1.8 to 1.9 times lower than letting empty trips be free, docs/fleet_peers.md);",
        "the order time bound is the loaded leg rest to rest plus both dwells (the measured order time also",
        "holds the empty leg to the pick). The field method runs with its defaults (`orientation=\"auto\"`:",
        "two-way lanes up to 0.4 AGVs per station, the one-way circulation above; fairness time T_f one",
        "longest order, as for the zones peers; staging: an AGV whose route cannot be granted yet",
        "waits at a free station nearer its goal when that saves time, docs/fleet_design.md 4.5;",
        "holding: an AGV whose route meets a reservation head-on drives to the junction before the",
        "opposed lane and waits there, its route's rest claimed, 4.7; giving way: the AGVs in flight",
        "that such a route meets head-on hold short instead, so that the docked AGV goes first, when",
        "that saves time, 4.8). Where the field method loses time, measured: docs/fleet_design.md",
        "section 6.",
        "",
        "Protocol deviation: the background asks for a window of at least 20 orders per AGV after a",
        "warm-up of two orders per AGV. With orders of 90 to 150 s that is about an hour of simulated time",
        "per run; the runs of the first table are shorter (see Settings), so the warm-up is cut at half the",
        "run and the window holds a few orders per AGV: the spread column shows what that costs. The",
        "section \"The protocol's runs\" below has runs that meet the protocol on the fleet sizes below",
        "half the layouts' limits; where the two differ, those are the better estimate.",
        "",
        f"![throughput against N]({rel})",
        "",
        f"![a recorded run]({run_rel})",
        "",
        "A recorded run (`agv plot fleet --graph warehouse --agvs 12 --method field --duration 90`): the",
        "junction regions (discs of radius delta), the stations (squares), the AGVs and their shortest",
        "routes to their goals (stars).",
        "",
        "## Measured",
        "",
        table,
        "",
        "## The targets",
        "",
        ctable,
        "",
        *findings(rows, comp),
        "",
        *verdict(rows, args.duration, [p for p in (args.long_json, args.dense_json) if p]),
        *long_runs(args.long_json),
        "Why the targets are missed where they are, measured: docs/fleet_design.md section 6 (\"The",
        "targets on the shipped layouts\").",
        "",
        "The safety campaign on seeded random layouts (collisions and deadlocks per method) is",
        "`benchmarks/fleet_campaign.py`, its last result `docs/fleet_campaign.md`; the peers, the bounds",
        "and their proofs: `docs/fleet_peers.md`.",
        "",
        f"Measured on {machine()}, {datetime.date.today().isoformat()}"
        + ((f" (page rebuilt from the rows of {os.path.relpath(args.json, REPO)}, measured in pieces with "
            "--resume; " + (f"{missing} rows not measured are left out)." if missing else
                            "every row measured).")) if args.page_only else
           f", in {time.perf_counter() - t0:.0f} s of wall time for the runs not resumed (the machine "
           "was shared with other jobs)."),
        "",
    ]
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    kept = kept_ros_section(args.out)
    with open(args.out, "w", encoding="utf-8") as fh:
        fh.write("\n".join(page) + kept)
    print(f"wrote {args.out} and {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
