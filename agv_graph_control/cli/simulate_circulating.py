"""``agv simulate circulating``: the circulating flow from random starts."""

from __future__ import annotations

import time

from agv_graph_control.cli._common import (ProgressBar, add_batch_arguments, check_batch_arguments, fail,
                                           print_json, print_summary)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "circulating", help="the circulating flow (the two AGVs dance through all 12 docking states)",
        description="Simulate the circulating flow (MATH.md section 5) event-exactly from N random "
                    "starts, at least a third of them on the fins, and report collisions, the minimum "
                    "separation, Lyapunov increases, the docking cycle of the last lap and its period.")
    add_batch_arguments(p, starts=100, duration=60.0)
    p.add_argument("--max-step", type=float, default=0.02, help="largest integration step (default 0.02)")
    p.set_defaults(func=run)


def run(args) -> int:
    from agv_graph_control.sim.batch import random_starts, summarize
    from agv_graph_control.sim.semiflow import simulate
    from agv_graph_control.ygraph.circulating_flow import CirculatingFlow

    msg = check_batch_arguments(args)
    if msg:
        return fail(msg, args.json)
    if not (0 < args.max_step <= 0.5):
        return fail(f"--max-step must be in (0, 0.5] (got {args.max_step})", args.json)
    ix, a, iy, b = random_starts(args.starts, args.seed)
    bar = ProgressBar("simulating", enabled=not args.json)
    start = time.monotonic()
    result = simulate(CirculatingFlow(), ix, a, iy, b, args.duration, max_step=args.max_step, progress=bar)
    bar.close()
    summary = summarize(result, {"field": "circulating", "duration": args.duration, "seed": args.seed})
    if args.json:
        print_json(summary)
    else:
        print_summary(f"circulating flow: {args.starts} starts, {args.duration:g} time units each",
                      summary, time.monotonic() - start)
    return 1 if summary["collisions"] else 0
