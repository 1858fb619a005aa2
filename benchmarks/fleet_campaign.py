"""The fleet safety campaign: seeded random instances, collisions and deadlocks per method.

Instance k (seed k): a random layout of 10 to 300 edges (`fleet.random_layouts`: grids of aisles
with spurs, rings with chords and spurs, random planar graphs), a fleet size N drawn
log-uniformly from 2 to the layout's limit, the order stream ``random:k``, and random
perturbations (stops and slow-downs of random AGVs, `simulator.random_perturbations`). The
field method runs on every instance, each peer on every ``--peer-every``-th. A run is screened
with a deadlock (and livelock) window W = ``--window`` s; a flagged run is run again for
``--confirm`` times longer with the simulator's own window (3 (2 D / v_max + 2 tau)) and is
counted as a deadlock (livelock) only if that run flags it too. Collisions are counted in
every run at every step.

    .venv/bin/python benchmarks/fleet_campaign.py --minutes 5 [--start K] [--json FILE] [--out FILE]

Runs instances until the time budget is spent and prints (and writes) the counts: instances,
collisions, deadlocks, livelocks, errors, orders completed, per method.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import traceback
from dataclasses import replace

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)

import numpy as np  # noqa: E402

from agv_graph_control.fleet.layout import FleetLayout, LayoutError  # noqa: E402
from agv_graph_control.fleet.random_layouts import random_layout  # noqa: E402
from agv_graph_control.fleet.simulator import (FleetSettings, Simulator, make_method,  # noqa: E402
                                               random_perturbations)

METHODS = ("field", "zones", "prioritized", "pibt")


def instance(k: int, duration: float):
    """Layout, N, perturbations of instance k (all from seed k)."""
    rng = np.random.default_rng([k, 2026])
    graph = random_layout(k)
    layout = FleetLayout(graph)
    limit = layout.limits(1.0).max_agvs
    if limit < 2:
        return layout, 0, ()
    n = int(round(math.exp(rng.uniform(math.log(2), math.log(limit)))))
    n = min(max(n, 2), limit)
    perturb = random_perturbations(rng, n, duration, count=int(rng.integers(0, 4)))
    return layout, n, perturb


def run(layout, method, n, k, settings, perturb):
    sim = Simulator(layout, make_method(method), n, f"random:{k}", settings, perturb)
    return sim.run()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=5.0, help="time budget (default 5)")
    ap.add_argument("--start", type=int, default=0, help="first instance seed (default 0)")
    ap.add_argument("--count", type=int, default=10_000, help="most instances (default 10000)")
    ap.add_argument("--duration", type=float, default=120.0, help="simulated seconds per run (default 120)")
    ap.add_argument("--window", type=float, default=60.0, help="screening deadlock window W in s (default 60)")
    ap.add_argument("--confirm", type=float, default=4.0,
                    help="a flagged run is rerun this many times longer with the default window (default 4)")
    ap.add_argument("--peer-every", type=int, default=4, help="run the peers on every k-th instance (default 4)")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--json", default=os.path.join(HERE, "fleet_campaign.json"))
    ap.add_argument("--out", default=os.path.join(REPO, "docs", "fleet_campaign.md"))
    args = ap.parse_args(argv)
    methods = [m for m in args.methods.split(",") if m]
    settings = FleetSettings(duration=args.duration, window=args.window)
    stats = {m: {"instances": 0, "collision_runs": 0, "collisions": 0, "deadlocks": 0, "flagged": 0,
                 "livelocks": 0, "errors": 0, "orders": 0, "agv_seconds": 0.0, "min_separation": math.inf}
             for m in methods}
    examples: dict[str, list] = {m: [] for m in methods}
    sizes = {"edges": [], "agvs": []}
    refused = 0
    t_end = time.monotonic() + 60.0 * args.minutes
    k = args.start
    done = 0
    while time.monotonic() < t_end and done < args.count:
        try:
            layout, n, perturb = instance(k, args.duration)
        except (LayoutError, ValueError):
            refused += 1
            k += 1
            continue
        if n < 2 or layout.refusal(n, settings.separation):
            refused += 1
            k += 1
            continue
        sizes["edges"].append(layout.n_edges)
        sizes["agvs"].append(n)
        for m in methods:
            if m != "field" and (done % args.peer_every):
                continue
            if time.monotonic() >= t_end:
                break
            st = stats[m]
            st["instances"] += 1
            try:
                r = run(layout, m, n, k, replace(settings, seed=k), perturb)
            except Exception:  # noqa: BLE001 - every failure of a method is counted and shown
                st["errors"] += 1
                if len(examples[m]) < 5:
                    examples[m].append({"instance": k, "error": traceback.format_exc(limit=3)})
                continue
            st["orders"] += r.orders_completed
            st["agv_seconds"] += n * r.duration
            if r.min_separation is not None:
                st["min_separation"] = min(st["min_separation"], r.min_separation)
            if r.collisions:
                st["collision_runs"] += 1
                st["collisions"] += r.collisions
                if len(examples[m]) < 5:
                    examples[m].append({"instance": k, "edges": layout.n_edges, "agvs": n,
                                        "collisions": r.collisions})
            if r.deadlock or r.livelock:
                st["flagged"] += 1
                long = replace(settings, seed=k, duration=args.duration * args.confirm, window=None)
                try:
                    r2 = run(layout, m, n, k, long, perturb)
                    confirmed, live = r2.deadlock, r2.livelock
                except Exception:  # noqa: BLE001
                    confirmed, live = True, False
                st["livelocks"] += int(live)
                if confirmed:
                    st["deadlocks"] += 1
                    if len(examples[m]) < 5:
                        examples[m].append({"instance": k, "edges": layout.n_edges, "agvs": n,
                                            "deadlock": True})
        done += 1
        k += 1
        if done % 10 == 0:
            print(f"{done} instances (seed {k - 1}): " + "; ".join(
                f"{m} {s['instances']} runs, {s['collision_runs']} with collisions, {s['deadlocks']} deadlocks"
                for m, s in stats.items()), flush=True)
    for s in stats.values():
        if not math.isfinite(s["min_separation"]):
            s["min_separation"] = None
    summary = {"first_seed": args.start, "last_seed": k - 1, "instances": done, "refused_instances": refused,
               "duration": args.duration, "window": args.window, "minutes": args.minutes,
               "edges": [int(min(sizes["edges"], default=0)), int(max(sizes["edges"], default=0))],
               "agvs": [int(min(sizes["agvs"], default=0)), int(max(sizes["agvs"], default=0))],
               "methods": stats, "examples": examples}
    with open(args.json, "w", encoding="utf-8") as fh:
        json.dump(summary, fh, indent=1)
    lines = ["# Fleet safety campaign", "",
             "Generated by `benchmarks/fleet_campaign.py` (not part of `make bench`: it runs as long as its",
             f"time budget). Seeded random instances {args.start}..{k - 1}: random layouts of "
             f"{summary['edges'][0]} to {summary['edges'][1]} edges (grids of aisles with spurs, rings with chords",
             f"and spurs, random planar graphs), N from {summary['agvs'][0]} to {summary['agvs'][1]} (log-uniform "
             "from 2 to each layout's limit), random orders and 0 to 3 random perturbations (stops and",
             f"slow-downs) per instance, {args.duration:g} s per run. Screening deadlock window {args.window:g} s; "
             f"a flagged run (deadlock or livelock) is rerun {args.confirm:g} times longer with the simulator's window",
             f"and counted only if flagged again. {done} instances in {args.minutes:g} minutes (the target of the issue is 10,000;",
             f"{refused} drawn instances were refused by the layout limits).", "",
             "| method | runs | runs with collisions | collisions | deadlocks (confirmed / flagged) | livelocks | errors | orders | least separation (m) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for m, s in stats.items():
        sep = "-" if s["min_separation"] is None else f"{s['min_separation']:.3f}"
        lines.append(f"| {m} | {s['instances']} | {s['collision_runs']} | {s['collisions']} | "
                     f"{s['deadlocks']} / {s['flagged']} | {s['livelocks']} | {s['errors']} | {s['orders']} | {sep} |")
    lines.append("")
    for m, ex in examples.items():
        if ex:
            lines.append(f"{m}: first failures: " + "; ".join(
                json.dumps({a: b for a, b in e.items() if a != "error"}) + (" error" if "error" in e else "")
                for e in ex))
    lines.append("")
    with open(args.out, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
