"""``agv simulate navigate``: the navigation field from random starts to a goal pair."""

from __future__ import annotations

import math
import time

from agv_graph_control.cli._common import (ProgressBar, add_batch_arguments, check_batch_arguments, fail,
                                           print_json)
from agv_graph_control.sim.navigation_batch import MAX_STEPS_PER_RUN, run_navigation, summarize_navigation

#: Default of --min-separation: the supervisor's min_separation default (nodes/supervisor.py).
DEFAULT_MIN_SEPARATION = 0.05


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "navigate", help="the navigation function: both AGVs to a goal pair, from random starts",
        description="Simulate the navigation field of MATH.md section 6.2 event-exactly from N random "
                    "starts, at least a third of them on the fins, until every run reaches the goal pair; "
                    "report arrivals, collisions, the minimum separation, Phi increases and the longest "
                    "arrival time. A goal with the AGVs closer than --min-separation is refused; every run "
                    "takes at most --max-steps integration steps (then it counts as stalled). Exit code 0 "
                    "when every run arrived without collision and Phi never rose, 1 otherwise, 2 for a "
                    "refused goal or option.")
    p.add_argument("--goal", required=True, metavar="x=EDGE:DIST,y=EDGE:DIST",
                   help="the goal pair, distances in (0, 1), the AGVs on different edges or on one "
                        "(a goal on a fin, docs/navigation.md), e.g. x=e1:0.6,y=e3:0.3 or x=e2:0.3,y=e2:0.6")
    add_batch_arguments(p, starts=100, duration=300.0)
    p.add_argument("--k", type=float, default=3.0, help="exponent kappa of the navigation function (default 3)")
    p.add_argument("--tol", type=float, default=1e-3,
                   help="arrival tolerance: product distance to the goal (default 1e-3)")
    p.add_argument("--max-speed", type=float, default=None, metavar="V",
                   help="rescale the gradient so that no AGV moves faster than V (same orbits; "
                        "default: the pure gradient)")
    p.add_argument("--max-step", type=float, default=None,
                   help="largest integration step (default: min(0.02, 1/rate), rate = the field's "
                        "contraction rate at the goal; the integrator shortens steps further to "
                        "control its error)")
    p.add_argument("--min-separation", type=float, default=DEFAULT_MIN_SEPARATION, metavar="D",
                   help="refuse goals with the AGVs closer than D along the graph (default "
                        f"{DEFAULT_MIN_SEPARATION:g}, the supervisor's min_separation)")
    p.add_argument("--max-steps", type=int, default=MAX_STEPS_PER_RUN, metavar="N",
                   help=f"integration steps allowed per run before it stalls (default {MAX_STEPS_PER_RUN})")
    p.set_defaults(func=run)


def run(args) -> int:
    from agv_graph_control.sim.batch import random_starts
    from agv_graph_control.ygraph.navigation import NavigationField

    msg = check_batch_arguments(args)
    if msg:
        return fail(msg, args.json)
    if not (0 < args.tol < 1):
        return fail(f"--tol must be in (0, 1), e.g. 1e-3 (got {args.tol})", args.json)
    if not (args.k > 0 and math.isfinite(args.k)):
        return fail(f"--k must be a positive number, e.g. 3 (got {args.k})", args.json)
    if args.max_speed is not None and not (args.max_speed > 0 and math.isfinite(args.max_speed)):
        return fail(f"--max-speed must be a positive speed (got {args.max_speed})", args.json)
    if not (0 <= args.min_separation < 1):
        return fail(f"--min-separation must be in [0, 1), e.g. {DEFAULT_MIN_SEPARATION:g} "
                    f"(got {args.min_separation})", args.json)
    if args.max_steps < 1:
        return fail(f"--max-steps must be a positive number of steps, e.g. {MAX_STEPS_PER_RUN} "
                    f"(got {args.max_steps})", args.json)
    try:
        field = NavigationField.from_string(args.goal, args.k, max_speed=args.max_speed,
                                            arrival_tol=args.tol, min_separation=args.min_separation)
    except ValueError as exc:
        return fail(str(exc), args.json)
    max_step = field.step_limit() if args.max_step is None else args.max_step
    ix, a, iy, b = random_starts(args.starts, args.seed)
    bar = ProgressBar("simulating", enabled=not args.json)
    start = time.monotonic()
    runs = run_navigation(field, ix, a, iy, b, args.duration, max_step=max_step, progress=bar,
                          max_steps=args.max_steps)
    bar.close()
    from agv_graph_control.ygraph.configuration import separation

    summary = summarize_navigation(field, runs, {"field": "navigate", "duration": args.duration,
                                                 "seed": args.seed, "max_speed": args.max_speed,
                                                 "max_step": max_step, "goal_min_separation": args.min_separation,
                                                 "max_steps": args.max_steps},
                                   start_separation=separation(ix, a, iy, b))
    if args.json:
        print_json(summary)
    else:
        print(f"navigation to {summary['goal']} (k = {field.k:g}): {args.starts} starts, "
              f"up to {args.duration:g} time units each")
        print(f"  runs                {summary['runs']}")
        print(f"  arrived             {summary['arrived']}  (within {field.arrival_tol:g} of the goal)")
        print(f"  not arrived         {summary['not_arrived']}  "
              f"({summary['not_arrived_near_saddle']} of them within 1e-3 of the saddle)")
        if summary["stalled"]:
            print(f"  stalled             {summary['stalled']}  (used the {args.max_steps} steps of --max-steps "
                  "before arriving: the goal's well needs very short steps; raise --max-steps, or choose "
                  "a goal with the AGVs farther apart)")
        print(f"  collisions          {summary['collisions']}")
        print(f"  min separation      {summary['min_separation']:.6g}  "
              f"(smallest at a start: {summary['min_start_separation']:.6g})")
        print(f"  Phi increases       {summary['lyapunov_increases']}")
        if summary["max_arrival_time"] is not None:
            print(f"  arrival time        median {summary['median_arrival_time']:.6g}, "
                  f"max {summary['max_arrival_time']:.6g}")
        s = summary["saddle"]
        print(f"  saddle              r = {s['r']:.6f}, theta = {s['theta']:.6f}, Phi = {s['phi']:.6f}")
        print(f"  wall time           {time.monotonic() - start:.2f} s")
    ok = summary["collisions"] == 0 and summary["lyapunov_increases"] == 0 and summary["not_arrived"] == 0
    return 0 if ok else 1
