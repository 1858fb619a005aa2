"""``agv simulate circulating``: the circulating flow from random starts."""

from __future__ import annotations

from agv_graph_control.cli._common import (add_batch_arguments, check_batch_arguments, fail, print_json,
                                           print_summary, run_batch)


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
    from agv_graph_control.ygraph.circulating_flow import CirculatingFlow

    msg = check_batch_arguments(args)
    if msg:
        return fail(msg, args.json)
    _, summary, elapsed = run_batch(CirculatingFlow(), args)
    if args.json:
        print_json(summary)
    else:
        print_summary(f"circulating flow: {args.starts} starts, {args.duration:g} time units each", summary, elapsed)
    return 1 if summary["collisions"] else 0
