"""``agv bench patterns``: T*, our pattern periods and blocking-zone control, side by side;
``agv bench fleet``: the fleet methods against fleet size, with the throughput upper bound."""

from __future__ import annotations

import sys

from agv_graph_control.cli._common import error
from agv_graph_control.cli.bench_fleet_ros import ROS_SPREAD, ROS_VEHICLES_PER_PROCESS


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "bench", help="benchmarks (T*, pattern periods, blocking zones)",
        description="Benchmarks of the math core.")
    kinds = parser.add_subparsers(dest="bench", metavar="BENCH")
    p = kinds.add_parser(
        "patterns", help="T*, our pattern period and blocking-zone periods for each word",
        description="For each word: the time-optimal bound T* (exact grid search, with its convergence), "
                    "the period of our pattern field at speed limit 1 (simulation), and, for each junction "
                    "radius, the reactive blocking-zone controller and the best any zone controller could "
                    "do. Periods are in edge-length time units (speed limit 1).")
    p.add_argument("--words", metavar="FILE",
                   help="one word per line ('#' comments allowed); default: the built-in benchmark words "
                        "(benchmarks/words.txt)")
    p.add_argument("--dwell", "--tau", dest="tau", type=float, default=0.5,
                   help="dwell per letter, tau (default 0.5; --tau is the old name)")
    p.add_argument("--separation", type=float, default=0.1,
                   help="least along-graph distance delta between the AGVs (default 0.1)")
    p.add_argument("--radii", type=float, nargs="+", default=None, metavar="R",
                   help="junction radii of the blocking zones (default 0.1 0.3)")
    p.add_argument("--grid-levels", "--levels", dest="levels", type=int, default=3,
                   help="nested grids per search (h = 1/10, 1/20, ...; default 3; --levels is the old name)")
    p.add_argument("--no-pattern", action="store_true", help="skip the pattern-field simulations (fast)")
    p.add_argument("--ros", action="store_true",
                   help="also run each valued word over ROS (vehicle and supervisor processes, mode pattern, "
                        "tuning time_optimal, 200 Hz) and measure its settled lap")
    p.add_argument("--ros-duration", type=float, default=40.0,
                   help="seconds of each ROS run (default 40)")
    p.add_argument("--json", action="store_true", help="print a JSON list of rows")
    p.set_defaults(func=run_patterns)
    f = kinds.add_parser(
        "fleet", help="fleet methods against fleet size, with the throughput upper bound",
        description="Run every method (the field method and its peers: blocking zones, prioritized "
                    "planning, PIBT) on the same instances of each layout (random:SEED orders, seeds "
                    "0..S-1) and print throughput (mean and spread over the seeds), order times, waits, "
                    "protective stops, least separation, collisions, deadlocks and the upper bound.")
    f.add_argument("--graph", action="append", required=True, metavar="FILE",
                   help="a layout: YAML or Open-RMF file, or a bundled name (repeatable)")
    f.add_argument("--agvs", default="2,4,8,16,32",
                   help="comma-separated fleet sizes (default 2,4,8,16,32; sizes above a layout's "
                        "limit, and layouts or settings a run refuses, are reported as refused with the "
                        "reason; exit 2 when every row is refused)")
    f.add_argument("--methods", default="field,zones,prioritized,pibt",
                   help="comma-separated methods (default field,zones,prioritized,pibt; also "
                        "zones_oneway: blocking zones on the field method's one-way circulation)")
    f.add_argument("--seeds", type=int, default=5, help="seeds per instance (default 5)")
    f.add_argument("--duration", type=float, default=600.0, help="simulated seconds per run (default 600)")
    f.add_argument("--separation", type=float, default=None, help="delta in metres (default 1)")
    f.add_argument("--dwell", type=float, default=None, help="dwell at each station in seconds (default 2)")
    f.add_argument("--json", action="store_true", help="print a JSON list of rows")
    f.add_argument("--ros", action="store_true",
                   help="run the field method as the ROS fleet (traffic supervisor, dispatcher, vehicles) "
                   "for --duration wall seconds per size, against the simulated run of the same instance")
    f.add_argument("--vehicles-per-process", type=int, default=None, metavar="K",
                   help=f"with --ros: vehicle nodes per process (default {ROS_VEHICLES_PER_PROCESS})")
    f.add_argument("--spread", type=int, default=None, metavar="K",
                   help="with --ros: simulated runs per size that each hold one AGV for 0.3 s once, "
                   f"to show how much the simulated count itself moves (default {ROS_SPREAD}; 0: none)")
    f.set_defaults(func=run_fleet)

    p = kinds.add_parser(
        "faults", help="every mode under every fault, over ROS: separation, stops, recovery",
        description="The fault campaign (docs/reliability.md): for each mode x fault one short ROS run "
                    "through the fault relay; least true separation, violations, protective stops, time "
                    "to stop and to recover, throughput loss against the fault-free run. About 25 s per "
                    "run. Results are merged into --results, and --doc is rewritten from all of them.")
    p.add_argument("--modes", default="", help="comma list of modes (default: all: circulating, pattern, "
                   "blocking_zones, navigate, single)")
    p.add_argument("--runs", type=int, default=1, help="runs of each cell, added to those in --results "
                   "(default 1)")
    p.add_argument("--fresh", action="store_true", help="first drop the runs stored in --results for the "
                   "cells measured now (after a change of the product)")
    p.add_argument("--faults", default="", help="comma list of faults (default: all; see docs/reliability.md)")
    p.add_argument("--results", default="benchmarks/faults.json", metavar="FILE",
                   help="JSON file the runs are merged into (default benchmarks/faults.json; '' for none)")
    p.add_argument("--doc", default="", metavar="FILE",
                   help="write the report (e.g. docs/reliability.md) from every run in --results")
    p.add_argument("--json", action="store_true", help="print the rows of this campaign as JSON")
    p.set_defaults(func=run_faults)
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])


def run_fleet(args) -> int:
    if getattr(args, "ros", False):
        from agv_graph_control.cli.bench_fleet_ros import run

        return run(args)
    from dataclasses import replace

    from agv_graph_control.cli._common import fail, print_json
    from agv_graph_control.fleet.benchmark import (bench_fleet, compare, format_comparison,
                                                   format_table, parse_int_list)
    from agv_graph_control.fleet.simulator import METHODS, FleetSettings
    from agv_graph_control.graph import GraphError

    try:

        agvs = parse_int_list(args.agvs, "--agvs")
    except ValueError as exc:
        return fail(str(exc), args.json)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in methods if m not in METHODS]
    if not methods or unknown:
        return fail(f"--methods: unknown {unknown or methods}; choose from {', '.join(METHODS)}", args.json)
    twice = sorted({m for m in methods if methods.count(m) > 1})
    if twice:
        return fail(f"--methods: {', '.join(twice)} given twice; name each method once", args.json)
    if not args.ros:
        given = [o for o, v in (("--vehicles-per-process", args.vehicles_per_process), ("--spread", args.spread))
                 if v is not None]
        if given:
            return fail(f"{', '.join(given)} only appl{'y' if len(given) > 1 else 'ies'} with --ros (the ROS "
                        "fleet); add --ros or leave "
                        f"{'them' if len(given) > 1 else 'it'} out", args.json)
    if not 1 <= args.seeds <= 100:
        return fail(f"--seeds must be 1..100, got {args.seeds}", args.json)
    settings = FleetSettings(duration=args.duration)
    over = {k: v for k, v in (("separation", args.separation), ("dwell", args.dwell)) if v is not None}
    try:
        settings = replace(settings, **over).validated()
    except ValueError as exc:
        msg = str(exc)
        if msg.split(" ", 1)[0] in ("duration", "separation", "dwell"):
            msg = "--" + msg  # the option's name, as `agv simulate fleet` says it
        return fail(msg, args.json)
    from agv_graph_control.fleet.layout import FleetLayout

    layouts = []
    for g in args.graph:
        try:
            layouts.append(FleetLayout(g))
        except (GraphError, ValueError) as exc:
            return fail(f"--graph {g}: {exc}", args.json)

    def progress(text):
        if sys.stderr.isatty():
            print(text, file=sys.stderr)

    rows = bench_fleet(layouts, agvs, methods, args.seeds, settings, progress)
    # Nothing could run (every row refused: the layout, its stations, the separation): exit 2.
    code = 2 if rows and all(r.get("refused") for r in rows) else 0
    if args.json:
        print_json(rows)
        return code
    print(f"delta = {settings.separation:g} m, v_max = {settings.max_speed:g} m/s, "
          f"a_max = {settings.max_acceleration} m/s^2, dwell = {settings.dwell:g} s, "
          f"{settings.duration:g} s per run, seeds 0..{args.seeds - 1}")
    print(format_table(rows))
    if "field" in methods:
        print()
        print(format_comparison(compare(rows)))
    refused = [r for r in rows if r.get("refused")]
    if refused:
        print("\nRefused:")
        for r in refused:
            print(f"- {r['layout']} N = {r['agvs']} {r['method']}: {r['refused']}")
    if code:
        error("no run could be made: every row was refused (the reasons above)")
    return code


def run_patterns(args) -> int:
    from agv_graph_control.baselines.bench import DEFAULT_WORDS, RADII, bench_words, explain, format_table
    from agv_graph_control.plan.time_optimal import base_grid
    from agv_graph_control.cli._common import fail, print_json

    radii = tuple(args.radii) if args.radii else RADII
    if not args.tau >= 0:
        return fail(f"--dwell (--tau) must be >= 0, got {args.tau}", args.json)
    if not 0 < args.separation < 1:
        return fail(f"--separation must be in (0, 1) edge lengths, got {args.separation}", args.json)
    bad = [r for r in radii if not 0 <= r < 1]
    if bad:
        return fail(f"--radii must be in [0, 1) edge lengths, got {bad}", args.json)
    if not 1 <= args.levels <= 4:
        return fail(f"--grid-levels (--levels) must be 1..4 (each level doubles the grid), got {args.levels}",
                    args.json)
    try:
        base_grid([args.tau, args.separation, *radii])
    except ValueError as exc:
        return fail(f"--dwell, --separation and --radii must lie on a common grid: {exc}", args.json)
    if args.words:
        from agv_graph_control.baselines.bench import read_words
        try:
            words = read_words(args.words)
        except OSError as exc:
            return fail(f"cannot read --words {args.words}: {exc.strerror}", args.json)
        except ValueError as exc:
            return fail(str(exc), args.json)
    else:
        words = list(DEFAULT_WORDS)

    def progress(i, n, w):
        if sys.stderr.isatty():
            print(f"[{i + 1}/{n}] {w}", file=sys.stderr)

    if args.ros and not args.ros_duration >= 10:
        return fail(f"--ros-duration must be at least 10 s (a few laps), got {args.ros_duration}", args.json)
    rows = bench_words(words, args.tau, args.separation, radii, args.levels, not args.no_pattern, progress)
    if args.ros:
        from agv_graph_control.baselines.bench import add_ros_periods

        add_ros_periods(rows, args.tau, args.separation, args.ros_duration, progress)
    if args.json:
        print_json(rows)
        return 0
    print(f"tau = {args.tau:g}, delta = {args.separation:g}, speed limit 1 (periods in time units)")
    print(format_table(rows, radii))
    notes = [(row["word"], explain(row)) for row in rows]
    notes = [(w, e) for w, e in notes if e]
    if notes and not args.no_pattern:
        from agv_graph_control.baselines.bench import TARGET

        print(f"\nMissing the {round((TARGET - 1.0) * 100, 6):g} % target (ours <= {TARGET:g} T*):")
        for w, e in notes:
            print(f"  {w}: {e}")
    return 0


def run_faults(args) -> int:
    """``agv bench faults``: the fault campaign."""
    import json
    from pathlib import Path

    from agv_graph_control import faults as fm

    try:
        from agv_graph_control.nodes import fault_campaign as fc
    except ImportError as exc:
        error(f"needs the ROS 2 Python packages ({exc}); run it with .venv/bin/agv (make venv)")
        return 2
    try:
        modes = [m for m in (s.strip() for s in args.modes.split(",")) if m] or list(fc.MODES)
        bad = [m for m in modes if m not in fc.MODES]
        if bad:
            raise fm.FaultError(f"unknown mode(s) {', '.join(bad)}; known: {', '.join(fc.MODES)}")
        faults = fm.select(args.faults, fm.FAULTS_BY_NAME, "fault")
        if not 1 <= args.runs <= 100:
            raise fm.FaultError(f"--runs {args.runs}: give 1 to 100 runs per cell")
    except fm.FaultError as exc:
        error(str(exc))
        return 2
    results = Path(args.results) if args.results else None
    log = (lambda s: print(s, file=sys.stderr, flush=True)) if args.json else (lambda s: print(s, flush=True))
    import signal

    from agv_graph_control.nodes.runner import ros_environment

    def on_term(signum, frame):  # a timeout's SIGTERM: end the run's processes, keep what was measured
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    try:
        with ros_environment():
            rows = fc.run_campaign(modes, faults, results, log=log, runs=args.runs, fresh=args.fresh)
    except KeyboardInterrupt:
        log("agv bench faults: interrupted; the runs measured so far are in " + str(results))
        return 130
    mine = [r for r in rows if r["mode"] in modes and r["fault"] in {f.name for f in faults}]
    if args.doc:
        doc = Path(args.doc)
        old = doc.read_text(encoding="utf-8") if doc.exists() else ""
        doc.write_text(fm.keep_notes(fm.report_markdown(rows, list(fc.MODES), "make faults", fc.MODE_TEXT,
                                                        fc.WARMUP, fc.WINDOW), old), encoding="utf-8")
        log(f"wrote {args.doc}")
    if args.json:
        print(json.dumps(mine))
    else:
        names = [f.name for f in faults]
        print(fm.markdown_table({(r["mode"], r["fault"]): r for r in mine}, modes, names))
    return 0
