"""``agv bench fleet --ros``: argument checks and printing (the runs: `agv_graph_control.nodes.fleet_bench`)."""

from __future__ import annotations

import math
import sys

#: Defaults of ``agv bench fleet --ros``: vehicle nodes per process, and perturbed simulated runs.
ROS_VEHICLES_PER_PROCESS = 4
ROS_SPREAD = 8


def run(args) -> int:
    from agv_graph_control.cli._common import fail, print_json
    from agv_graph_control.fleet.benchmark import parse_int_list

    try:
        sizes = parse_int_list(args.agvs, "--agvs")
    except ValueError as exc:
        return fail(str(exc), args.json)
    if len(args.graph) != 1:
        return fail("--ros runs one layout: give --graph once", args.json)
    if not (math.isfinite(args.duration) and args.duration > 0):
        return fail(f"--duration {args.duration}: give a positive number of seconds", args.json)
    k = ROS_VEHICLES_PER_PROCESS if args.vehicles_per_process is None else args.vehicles_per_process
    spread = ROS_SPREAD if args.spread is None else args.spread
    if k < 1:
        return fail(f"--vehicles-per-process {k}: give a whole number >= 1", args.json)
    if spread < 0:
        return fail(f"--spread {spread}: give a whole number >= 0 (0: no perturbed runs)", args.json)
    from agv_graph_control.nodes.fleet_config import FleetConfigError
    from agv_graph_control.nodes.fleet_bench import bench_fleet_ros, format_rows

    def progress(text):
        print(text, file=sys.stderr, flush=True)

    import tempfile
    from pathlib import Path

    import yaml

    from agv_graph_control.nodes.fleet_config import read_fleet_config

    specs = []
    try:
        with tempfile.TemporaryDirectory(prefix="agv-fleet-bench-") as tmp:
            for n in sizes:
                cfg = Path(tmp) / f"fleet{n}.yaml"
                cfg.write_text(yaml.safe_dump({"fleet": {"graph": args.graph[0], "agvs": int(n), "seed": 0,
                                                         "vehicles_per_process": k},
                                               "orders": {"stream": "random:1", "in_flight": int(n)}}))
                specs.append(read_fleet_config(cfg))
    except FleetConfigError as exc:
        return fail(str(exc), args.json)
    rows = bench_fleet_ros(specs, args.duration, seed=0, order_seed=1, spread=spread, progress=progress)
    if args.json:
        print_json(rows)
    else:
        print(format_rows(rows))
    return 1 if any(r["safety_violated"] or r["failure"] for r in rows) else 0
