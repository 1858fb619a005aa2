"""The fleet safety campaign: seeded random instances, collisions and deadlocks per method.

Instance k (seed k): a random layout of 10 to 300 edges (`fleet.random_layouts`: grids of aisles
with spurs, rings with chords and spurs, random planar graphs), a fleet size N drawn
log-uniformly from 2 to the layout's limit, the order stream ``random:k``, and random
perturbations (stops and slow-downs of random AGVs, `simulator.random_perturbations`). Every
instance gets a short run (``--duration``) of the field method in which collisions are counted
and the invariants of its deadlock proof are checked after every step
(`FieldMethod.invariant_violations`); every ``--long-every``-th instance also a long run of 1.2
times the simulator's deadlock window W (five longest orders), which sees a deadlock or a
livelock by the definition of docs/fleet_design.md 3. The peers get short runs on every
``--peer-every``-th instance.

    .venv/bin/python benchmarks/fleet_campaign.py --minutes 5 [--resume] [--json FILE] [--out FILE]

With ``--resume`` it continues the campaign stored in the JSON (from its next seed, adding to
its counts), so that a long campaign runs in pieces under the shared lock. Every piece records
the commit it ran on (``code`` in the JSON: first seed and commit of each piece).

With ``--long-only`` it runs only the long runs (every ``--long-every``-th instance, field
method) and keeps them in their own JSON (``--long-json``, resumable the same way): a re-check
of the long runs after a change to the method, without the short runs.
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
from agv_graph_control.fleet.random_layouts import random_layout, with_one_way_lanes  # noqa: E402
from agv_graph_control.fleet.simulator import (FleetSettings, Simulator, default_window,  # noqa: E402
                                               make_method, random_perturbations)

METHODS = ("field", "zones", "prioritized", "pibt")


def instance(k: int, duration: float, one_way: bool = False):
    """Layout, N, perturbations of instance k (all from seed k); with ``one_way`` a random part
    of its lanes declared one-way (`with_one_way_lanes`, seed k)."""
    rng = np.random.default_rng([k, 2026])
    graph = random_layout(k)
    if one_way:
        graph = with_one_way_lanes(graph, k)
    layout = FleetLayout(graph)
    limit = layout.limits(1.0).max_agvs
    if limit < 2:
        return layout, 0, ()
    n = int(round(math.exp(rng.uniform(math.log(2), math.log(limit)))))
    n = min(max(n, 2), limit)
    perturb = random_perturbations(rng, n, duration, count=int(rng.integers(0, 4)))
    return layout, n, perturb


def admitted_instance(k: int, duration: float, separation: float, one_way: bool = False):
    """Instance k as `instance` gives it, or None when it is refused (no layout, fewer than two
    AGVs, or the layout's limits)."""
    try:
        layout, n, perturb = instance(k, duration, one_way)
        if n < 2 or layout.refusal(n, separation) is not None:
            return None
    except (LayoutError, ValueError):
        return None
    return layout, n, perturb


def long_settings(layout, n, k, settings, count):
    """Settings and perturbations of instance k's long run: 1.2 deadlock windows, its own
    perturbations (seed [k, 7])."""
    w = default_window(layout, settings)
    long = replace(settings, seed=k, duration=1.2 * w)
    return long, random_perturbations(np.random.default_rng([k, 7]), n, long.duration, count=count)


def run(layout, method, n, k, settings, perturb, check_invariants=False):
    """One run; with ``check_invariants`` (field method) the invariants of docs/fleet_design.md
    4.3 are checked after every step. Returns the result and the violations found."""
    m = make_method(method)
    sim = Simulator(layout, m, n, f"random:{k}", settings, perturb)
    bad: list[str] = []
    steps = int(round(settings.duration / settings.time_step))
    for _ in range(steps):
        sim.step()
        if check_invariants:
            v = m.invariant_violations()
            if v:
                bad.append(f"t={sim.state.t:.1f}: " + "; ".join(v))
    return sim.result(), bad


def commit() -> str:
    """The commit of the code that runs (with ``+dirty`` when it differs from it), or '?'."""
    import subprocess

    try:
        head = subprocess.run(["git", "-C", REPO, "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", REPO, "status", "--porcelain", "--untracked-files=no",
                                "agv_graph_control", "benchmarks/fleet_campaign.py"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "?"
    return (head or "?") + ("+dirty" if dirty else "")


def long_run(layout, n, k, settings, count):
    """The long run of instance k: 1.2 deadlock windows, its own perturbations (seed [k, 7])."""
    long, perturb_long = long_settings(layout, n, k, settings, count)
    r, _ = run(layout, "field", n, k, long, perturb_long)
    return r


def long_only(args) -> int:
    """Only the long runs (``--long-only``): every ``--long-every``-th instance, field method."""
    settings = FleetSettings(duration=args.duration)
    st = {"first_seed": args.start, "next_seed": args.start, "long_every": args.long_every,
          "duration": args.duration, "runs": 0, "refused_instances": 0, "deadlocks": 0,
          "livelocks": 0, "collisions": 0, "collision_runs": 0, "errors": 0, "orders": 0,
          "min_separation": None, "max_wait_over_window": 0.0, "worst": None, "failures": [],
          "minutes": 0.0, "code": [], "one_way": args.one_way}
    if args.resume and os.path.exists(args.long_json):
        with open(args.long_json, encoding="utf-8") as fh:
            st = json.load(fh)
        st.setdefault("one_way", False)
        for key in ("long_every", "duration", "one_way"):
            if st.get(key) != getattr(args, key):
                raise SystemExit(f"--resume: the stored long runs used --{key.replace('_', '-')} "
                                 f"{st.get(key)}, not {getattr(args, key)}; give the same or a new --long-json")
    st["code"].append([st["next_seed"], commit()])
    cpu0 = time.process_time()
    minutes0 = st["minutes"]
    t_end = time.monotonic() + 60.0 * args.minutes
    k = st["next_seed"]
    k += (-k) % args.long_every
    last = args.start + args.count
    while time.monotonic() < t_end and k < last:
        inst = admitted_instance(k, args.duration, settings.separation, args.one_way)
        if inst is None:
            st["refused_instances"] += 1
        else:
            layout, n, perturb = inst
            try:
                r = long_run(layout, n, k, settings, len(perturb))
            except Exception:  # noqa: BLE001 - every failure is counted and shown
                st["errors"] += 1
                st["failures"].append({"instance": k, "error": traceback.format_exc(limit=3)})
            else:
                st["runs"] += 1
                st["orders"] += r.orders_completed
                st["deadlocks"] += int(r.deadlock)
                st["livelocks"] += int(r.livelock)
                st["collisions"] += r.collisions
                st["collision_runs"] += int(r.collisions > 0)
                if r.min_separation is not None:
                    st["min_separation"] = min(r.min_separation, st["min_separation"] or math.inf)
                ratio = r.max_wait / r.window
                if ratio > st["max_wait_over_window"]:
                    st["max_wait_over_window"] = ratio
                    st["worst"] = {"instance": k, "edges": layout.n_edges, "agvs": n,
                                   "max_wait": r.max_wait, "window": r.window,
                                   "orders": r.orders_completed}
                if r.deadlock or r.livelock or r.collisions:
                    st["failures"].append({"instance": k, "edges": layout.n_edges, "agvs": n,
                                           "deadlock": r.deadlock, "livelock": r.livelock,
                                           "collisions": r.collisions, "max_wait": r.max_wait,
                                           "window": r.window})
                print(f"long run {k}: {layout.n_edges} edges, N = {n}, {r.orders_completed} orders, "
                      f"max wait {r.max_wait:.0f} s of W = {r.window:.0f} s, deadlock {r.deadlock}, "
                      f"livelock {r.livelock}, collisions {r.collisions}", flush=True)
        k += args.long_every
        st["next_seed"] = k
        st["minutes"] = round(minutes0 + (time.process_time() - cpu0) / 60.0, 2)
        with open(args.long_json, "w", encoding="utf-8") as fh:
            json.dump(st, fh)
    print(json.dumps({a: b for a, b in st.items() if a != "failures"}))
    return 0


def new_stats():
    return {"instances": 0, "collision_runs": 0, "collisions": 0, "invariant_runs": 0,
            "long_runs": 0, "deadlocks": 0, "livelocks": 0, "errors": 0, "orders": 0,
            "agv_seconds": 0.0, "min_separation": math.inf}


def write_report(args, stats, examples, sizes, refused, done, k, minutes=0.0, first=0,
                 code=None) -> None:
    """Write the JSON (the state a ``--resume`` continues from) and the markdown page."""
    import copy

    stats = copy.deepcopy(stats)
    for st in stats.values():
        if not math.isfinite(st["min_separation"]):
            st["min_separation"] = None
    summary = {"first_seed": first, "last_seed": k - 1, "next_seed": k, "instances": done,
               "refused_instances": refused, "duration": args.duration,
               "long_every": args.long_every, "peer_every": args.peer_every,
               "one_way": args.one_way, "minutes": round(minutes, 2),
               "edges": [int(min(sizes["edges"], default=0)), int(max(sizes["edges"], default=0))],
               "agvs": [int(min(sizes["agvs"], default=0)), int(max(sizes["agvs"], default=0))],
               "sizes": sizes, "methods": stats, "examples": examples, "code": code or []}
    with open(args.json, "w", encoding="utf-8") as fh:
        json.dump(summary, fh)
    f = stats.get("field", new_stats())
    one_way = ["", "**One-way lanes**: every layout has a random part (20 to 100 %, drawn per instance) of its",
               "non-spur lanes declared one-way (`with_one_way_lanes`: the directions of a seeded Robbins",
               "orientation, so every station still reaches every other); the field method keeps them and",
               "orients the rest as usual.", ""] if args.one_way else [""]
    lines = ["# Fleet safety campaign" + (" on layouts with one-way lanes" if args.one_way else ""), "",
             "Generated by `benchmarks/fleet_campaign.py` (not part of `make bench`; it runs in resumable",
             "pieces under the shared lock: `flock /tmp/agv-heavy.lock .venv/bin/python benchmarks/fleet_campaign.py",
             "--minutes 5 --resume`). Instance k (seed k): a random layout (`fleet/random_layouts.py`: grids of",
             "aisles with spurs, rings with chords and spurs, random planar graphs), N log-uniform from 2 to the",
             "layout's limit, orders `random:k`, 0 to 3 random stops and slow-downs. Default settings",
             "(delta = 1 m, v_max = 1 m/s, a = 0.5 m/s^2, tau = 2 s, dt = 0.1 s).", *one_way,
             f"* **{done} instances** (seeds {first if isinstance(first, str) else f'{first}..{k - 1}'}; "
             f"{refused} drawn instances refused by the layout",
             f"  limits), layouts of {summary['edges'][0]} to {summary['edges'][1]} edges, N from "
             f"{summary['agvs'][0]} to {summary['agvs'][1]}; {minutes:.0f} minutes of CPU. The target of the",
             ("  issue, 10,000 instances, is met on docs/fleet_campaign.md (two-way lanes); this campaign"
              " adds one-way lanes." if args.one_way else
              "  issue is 10,000 instances." + (" Met." if done >= 10_000 else f" Missed: {done} of 10,000 (time).")),
             f"* **Short runs** ({args.duration:g} s, every instance): collisions counted at every step, and for",
             "  the field method the invariants its deadlock proof rests on (docs/fleet_design.md 4.3: no lane",
             "  reserved both ways, the cycle capacity of the reserved lanes, at most two AGVs per junction",
             "  region, every AGV in flight holds its goal) checked after every step.",
             f"* **Long runs** (every {args.long_every}-th instance, field method): 1.2 times the deadlock window",
             *(["  W = 5 (2 T(D) + 2 tau) of the simulator, T(D) the rest-to-rest time of the largest station",
                "  distance D at v_max and the acceleration limit, so that a deadlock or a livelock",
                "  (docs/fleet_design.md 3) would be seen."] if args.one_way else [
               "  W = 5 (2 D / v_max + 2 tau) of the simulator, D the largest station distance (as it was when they ran;",
               "  since 2026-12-16 W counts each leg's acceleration too, 20 s more at these settings), so that a deadlock",
               "  or a livelock (docs/fleet_design.md 3) would be seen."]),
             f"* Peers: short runs on every {args.peer_every}-th instance (collisions, errors).", "",
             "| method | short runs | runs with collisions | collisions | runs with invariant violations | long runs | deadlocks | livelocks | errors | orders | least separation (m) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for m, st in stats.items():
        sep = "-" if st["min_separation"] is None else f"{st['min_separation']:.3f}"
        inv = st["invariant_runs"] if m == "field" else "-"
        lng = st["long_runs"] if m == "field" else "-"
        dl = st["deadlocks"] if m == "field" else "-"
        ll = st["livelocks"] if m == "field" else "-"
        lines.append(f"| {m} | {st['instances']} | {st['collision_runs']} | {st['collisions']} | {inv} | "
                     f"{lng} | {dl} | {ll} | {st['errors']} | {st['orders']} | {sep} |")
    lines.append("")
    for m, ex in examples.items():
        if ex:
            lines.append(f"{m}: first failures: " + "; ".join(
                json.dumps({a: b for a, b in e.items() if a != "error"}) + (" error" if "error" in e else "")
                for e in ex))
    lines.append("")
    if code:
        lines.append("Code: " + "; ".join(f"from seed {a}: commit {c}" for a, c in code) + ".")
        lines.append("")
    long_json = None if args.one_way else getattr(args, "long_json", None)  # the main campaign's
    if long_json and os.path.exists(long_json):
        with open(long_json, encoding="utf-8") as fh:
            lj = json.load(fh)
        sep = "-" if lj["min_separation"] is None else f"{lj['min_separation']:.3f}"
        lines += [f"**Long runs re-checked alone** (`--long-only`, seeds {lj['first_seed']}..{lj['next_seed'] - lj['long_every']}, "
                  f"every {lj['long_every']}-th; code: "
                  + "; ".join(f"from seed {a}: commit {c}" for a, c in lj["code"]) + f"): {lj['runs']} long runs "
                  f"({lj['refused_instances']} instances refused), {lj['deadlocks']} deadlocks, "
                  f"{lj['livelocks']} livelocks, {lj['collisions']} collisions, {lj['errors']} errors, "
                  f"{lj['orders']} orders, least separation {sep} m; longest wait "
                  f"{lj['max_wait_over_window']:.2f} W" + (f" (instance {lj['worst']['instance']}: "
                                                           f"{lj['worst']['agvs']} AGVs, {lj['worst']['edges']} edges, "
                                                           f"{lj['worst']['max_wait']:.0f} s of W = {lj['worst']['window']:.0f} s)"
                                                           if lj["worst"] else "") + ".", ""]
        for f in lj["failures"][:5]:
            lines.append("long-only failure: " + json.dumps({a: b for a, b in f.items() if a != "error"})
                         + (" error" if "error" in f else ""))
        lines.append("")
    notes = os.path.join(HERE, "fleet_campaign_notes.md")
    if os.path.exists(notes) and not args.one_way:  # the notes are the two-way campaign's
        with open(notes, encoding="utf-8") as fh:
            lines.append(fh.read().rstrip() + "\n")
    with open(args.out, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines))


def merge(args) -> int:
    """Sum campaigns run as parallel pieces (distinct seeds) into one JSON and one page."""
    parts = []
    for path in args.merge:
        with open(path, encoding="utf-8") as fh:
            parts.append(json.load(fh))
    for p in parts:
        p.setdefault("one_way", False)
    for key in ("duration", "long_every", "peer_every", "one_way"):
        if len({p.get(key) for p in parts}) != 1:
            raise SystemExit(f"--merge: the campaigns differ in {key}; merge only like with like")
    args.one_way = parts[0]["one_way"]
    args.duration, args.long_every, args.peer_every = (parts[0][k] for k in
                                                       ("duration", "long_every", "peer_every"))
    stats: dict = {}
    examples: dict = {}
    sizes = {"edges": [], "agvs": []}
    for p in parts:
        for m, st in p["methods"].items():
            acc = stats.setdefault(m, new_stats())
            for key, v in st.items():
                if key == "min_separation":
                    if v is not None:
                        acc[key] = min(acc[key], v)
                else:
                    acc[key] += v
        for m, ex in p["examples"].items():
            examples.setdefault(m, []).extend(ex)
        for key in sizes:
            sizes[key].extend(p["sizes"][key])
    seeds = ", ".join(f"{p['first_seed']}..{p['last_seed']}" for p in parts)
    write_report(args, stats, examples, sizes, sum(p["refused_instances"] for p in parts),
                 sum(p["instances"] for p in parts), parts[0]["next_seed"],
                 sum(p["minutes"] for p in parts), seeds, [c for p in parts for c in p.get("code", [])])
    with open(args.out, encoding="utf-8") as fh:
        print(fh.read())
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=5.0, help="time budget of this piece (default 5)")
    ap.add_argument("--start", type=int, default=0, help="first instance seed (default 0)")
    ap.add_argument("--count", type=int, default=10_000, help="most instances in all (default 10000)")
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds of a short run (default 60)")
    ap.add_argument("--long-every", type=int, default=10,
                    help="a long run (1.2 deadlock windows) on every k-th instance (default 10)")
    ap.add_argument("--peer-every", type=int, default=10, help="run the peers on every k-th instance (default 10)")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--json", default=os.path.join(HERE, "fleet_campaign.json"))
    ap.add_argument("--out", default=os.path.join(REPO, "docs", "fleet_campaign.md"))
    ap.add_argument("--resume", action="store_true",
                    help="continue the campaign stored in --json (next seed, counts added)")
    ap.add_argument("--long-only", action="store_true",
                    help="run only the long runs (every --long-every-th instance, field method) into "
                         "--long-json, resumable with --resume; the page (--out) is not rewritten")
    ap.add_argument("--long-json", default=os.path.join(HERE, "fleet_campaign_long.json"))
    ap.add_argument("--one-way", action="store_true",
                    help="declare a random part of every layout's lanes one-way "
                         "(with_one_way_lanes); give its own --json and --out")
    ap.add_argument("--merge", nargs="+", metavar="JSON",
                    help="write the page (--out) and --json from the sum of these campaigns "
                         "(pieces run in parallel with distinct --start seeds), running nothing")
    args = ap.parse_args(argv)
    if args.merge:
        return merge(args)
    if args.long_only:
        return long_only(args)
    methods = [m for m in args.methods.split(",") if m]
    settings = FleetSettings(duration=args.duration)
    stats = {m: new_stats() for m in methods}
    examples: dict[str, list] = {m: [] for m in methods}
    sizes = {"edges": [], "agvs": []}
    refused = 0
    k = first = args.start
    done = 0
    minutes = 0.0
    code: list = []
    if args.resume and os.path.exists(args.json):
        with open(args.json, encoding="utf-8") as fh:
            old = json.load(fh)
        old.setdefault("one_way", False)
        for key in ("duration", "long_every", "peer_every", "one_way"):
            if old.get(key) != getattr(args, key):
                raise SystemExit(f"--resume: the stored campaign ran with --{key.replace('_', '-')} "
                                 f"{old.get(key)}, not {getattr(args, key)}; give the same or a new --json")
        for m, st in old["methods"].items():
            if m in stats:
                st["min_separation"] = math.inf if st["min_separation"] is None else st["min_separation"]
                stats[m] = st
        examples.update({m: e for m, e in old["examples"].items() if m in examples})
        sizes = old.get("sizes", sizes)
        refused, done, minutes = old["refused_instances"], old["instances"], old.get("minutes", 0.0)
        k, first = old["next_seed"], old["first_seed"]
        code = old.get("code", [])
    code.append([k, commit()])
    cpu0 = time.process_time()
    t_end = time.monotonic() + 60.0 * args.minutes

    def record(m, st, r, layout, n, kk, bad=()):
        st["orders"] += r.orders_completed
        st["agv_seconds"] += n * r.duration
        if r.min_separation is not None:
            st["min_separation"] = min(st["min_separation"], r.min_separation)
        if r.collisions:
            st["collision_runs"] += 1
            st["collisions"] += r.collisions
            if len(examples[m]) < 5:
                examples[m].append({"instance": kk, "edges": layout.n_edges, "agvs": n,
                                    "collisions": r.collisions})
        if bad:
            st["invariant_runs"] += 1
            if len(examples[m]) < 5:
                examples[m].append({"instance": kk, "edges": layout.n_edges, "agvs": n,
                                    "invariant": bad[0]})

    while time.monotonic() < t_end and done < args.count:
        try:
            layout, n, perturb = instance(k, args.duration, args.one_way)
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
            if m != "field" and (k % args.peer_every):
                continue
            st = stats[m]
            st["instances"] += 1
            try:
                r, bad = run(layout, m, n, k, replace(settings, seed=k), perturb,
                             check_invariants=(m == "field"))
                record(m, st, r, layout, n, k, bad)
                if m == "field" and k % args.long_every == 0:
                    r2 = long_run(layout, n, k, settings, len(perturb))
                    st["long_runs"] += 1
                    record(m, st, r2, layout, n, k)
                    st["deadlocks"] += int(r2.deadlock)
                    st["livelocks"] += int(r2.livelock)
                    if (r2.deadlock or r2.livelock) and len(examples[m]) < 5:
                        examples[m].append({"instance": k, "edges": layout.n_edges, "agvs": n,
                                            "deadlock": r2.deadlock, "livelock": r2.livelock})
            except Exception:  # noqa: BLE001 - every failure of a method is counted and shown
                st["errors"] += 1
                if len(examples[m]) < 5:
                    examples[m].append({"instance": k, "error": traceback.format_exc(limit=3)})
        done += 1
        k += 1
        if done % 20 == 0:
            write_report(args, stats, examples, sizes, refused, done, k,
                         minutes + (time.process_time() - cpu0) / 60.0, first, code)
        if done % 100 == 0:
            print(f"{done} instances (seed {k - 1}): " + "; ".join(
                f"{m} {s['instances']} runs, {s['collision_runs']} with collisions, {s['deadlocks']} deadlocks"
                for m, s in stats.items()), flush=True)
    write_report(args, stats, examples, sizes, refused, done, k,
                 minutes + (time.process_time() - cpu0) / 60.0, first, code)
    with open(args.out, encoding="utf-8") as fh:
        print(fh.read())
    return 0


if __name__ == "__main__":
    sys.exit(main())
