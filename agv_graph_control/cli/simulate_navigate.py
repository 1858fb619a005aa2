"""``agv simulate navigate``: the navigation field from random starts to a goal pair."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from agv_graph_control.cli._common import (ProgressBar, add_batch_arguments, check_batch_arguments, fail,
                                           print_json)


@dataclass
class NavigationRuns:
    """Outcome of :func:`run_navigation` for n starts.

    Attributes
    ----------
    arrived : ndarray of bool (n,)
        Runs that came within the field's ``arrival_tol`` of the goal.
    arrival_time : ndarray (n,)
        Time of arrival (located as an event), NaN for runs that did not arrive.
    collided : ndarray of bool (n,)
        Runs whose separation reached 0.
    min_separation : ndarray (n,)
        Smallest along-graph separation along each run.
    lyapunov_increases : ndarray of int (n,)
        Steps where Phi rose by more than 1e-9.
    ix, a, iy, b : ndarray (n,)
        Final configurations (the arrival configuration for arrived runs).
    t : ndarray (n,)
        Time each run ended.
    """

    arrived: np.ndarray
    arrival_time: np.ndarray
    collided: np.ndarray
    min_separation: np.ndarray
    lyapunov_increases: np.ndarray
    ix: np.ndarray
    a: np.ndarray
    iy: np.ndarray
    b: np.ndarray
    t: np.ndarray


def run_navigation(field, ix, a, iy, b, duration: float, *, max_step: float | None = None,
                   chunk: float = 5.0, progress=None) -> NavigationRuns:
    """Simulate a navigation field until every run arrives, collides or reaches ``duration``.

    The semiflow simulator runs in chunks of ``chunk`` time units; runs that arrived or
    collided leave the batch. Arrival is the zero of the field's guard
    ``goal distance - arrival_tol``, which the simulator locates exactly, so the
    arrival time is that of the step ending on it.

    Parameters
    ----------
    field : agv_graph_control.ygraph.navigation.NavigationField
    ix, a, iy, b : array_like
        Initial configurations.
    duration : float
        Longest simulated time per run.
    max_step : float, optional
        Largest integration step (default: ``field.step_limit()``).
    chunk : float
        Simulated time between checks for arrival.
    progress : callable, optional
        Called with the fraction of ``duration`` done.

    Returns
    -------
    NavigationRuns
    """
    from agv_graph_control.sim.semiflow import simulate
    from agv_graph_control.ygraph.configuration import normalize, separation

    if max_step is None:
        max_step = field.step_limit()
    ix, a, iy, b = (np.array(v).ravel() for v in normalize(ix, a, iy, b))
    a, b = a.astype(float), b.astype(float)
    n = a.size
    tol = field.arrival_tol
    arrived = field.goal_distance(ix, a, iy, b) <= tol
    arrival_time = np.where(arrived, 0.0, np.nan)
    collided = np.zeros(n, dtype=bool)
    sep_min = np.asarray(separation(ix, a, iy, b), float).copy()
    lyap_up = np.zeros(n, dtype=np.int64)
    t = np.zeros(n)
    now = 0.0
    while now < duration - 1e-12:
        act = np.nonzero(~arrived & ~collided)[0]
        if act.size == 0:
            break
        h = min(chunk, duration - now)
        res = simulate(field, ix[act], a[act], iy[act], b[act], h, max_step=max_step, record=True, t0=now)
        for j, k in enumerate(act):
            if res.mode[j] == 1:
                tr = res.trajectory[j]
                d = field.goal_distance(tr[:, 1].astype(np.int64), tr[:, 2], tr[:, 3].astype(np.int64), tr[:, 4])
                arrived[k] = True
                arrival_time[k] = tr[np.nonzero(d <= tol * (1 + 1e-9))[0][0], 0]
        ix[act], a[act], iy[act], b[act] = res.ix, res.a, res.iy, res.b
        t[act] = res.t
        collided[act] = res.collided
        sep_min[act] = np.minimum(sep_min[act], res.min_separation)
        lyap_up[act] += res.lyapunov_increases
        now += h
        if progress is not None:
            progress(now / duration)
    return NavigationRuns(arrived, arrival_time, collided, sep_min, lyap_up, ix, a, iy, b, t)


def saddle_distance(field, ix, a, iy, b):
    """Distance in the disc from each configuration on D to the saddle (NaN on fins)."""
    from agv_graph_control.ygraph.homeomorphism import F_inverse

    r_s, t_s, _ = field.saddle()
    r, t = F_inverse(ix, a, iy, b)
    return np.hypot(r * np.cos(t) - r_s * math.cos(t_s), r * np.sin(t) - r_s * math.sin(t_s))


def summarize_navigation(field, runs: NavigationRuns, extra: dict | None = None,
                         start_separation=None) -> dict:
    """The JSON summary: ``runs``, ``arrived``, ``collisions``, ``min_separation``,
    ``max_arrival_time`` (None if no run arrived) and the rest documented in docs/navigation.md."""
    r_s, t_s, phi_s = field.saddle()
    stuck = ~runs.arrived & ~runs.collided
    ds = saddle_distance(field, runs.ix[stuck], runs.a[stuck], runs.iy[stuck], runs.b[stuck])
    times = runs.arrival_time[runs.arrived]
    out = {
        "goal": str(field.goal),
        "k": field.k,
        "arrival_tol": field.arrival_tol,
        "runs": int(runs.arrived.size),
        "arrived": int(np.count_nonzero(runs.arrived)),
        "not_arrived": int(np.count_nonzero(stuck)),
        "not_arrived_near_saddle": int(np.count_nonzero(np.nan_to_num(ds, nan=np.inf) < 1e-3)),
        "collisions": int(np.count_nonzero(runs.collided)),
        "min_separation": float(np.min(runs.min_separation)),
        "min_start_separation": None if start_separation is None else float(np.min(start_separation)),
        "lyapunov_increases": int(np.sum(runs.lyapunov_increases)),
        "max_arrival_time": float(np.max(times)) if times.size else None,
        "median_arrival_time": float(np.median(times)) if times.size else None,
        "saddle": {"r": r_s, "theta": t_s, "phi": phi_s},
    }
    if extra:
        out.update(extra)
    return out


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "navigate", help="the navigation function: both AGVs to a goal pair, from random starts",
        description="Simulate the navigation field of MATH.md section 6.2 event-exactly from N random "
                    "starts, at least a third of them on the fins, until every run reaches the goal pair; "
                    "report arrivals, collisions, the minimum separation, Phi increases and the longest "
                    "arrival time. Exit code 0 when every run arrived without collision and Phi never "
                    "rose, 1 otherwise, 2 for a refused goal or option.")
    p.add_argument("--goal", required=True, metavar="x=EDGE:DIST,y=EDGE:DIST",
                   help="the goal pair, the AGVs on different edges with distances in (0, 1), "
                        "e.g. x=e1:0.6,y=e3:0.3")
    add_batch_arguments(p, starts=100, duration=300.0)
    p.add_argument("--k", type=float, default=3.0, help="exponent kappa of the navigation function (default 3)")
    p.add_argument("--tol", type=float, default=1e-3,
                   help="arrival tolerance: product distance to the goal (default 1e-3)")
    p.add_argument("--max-speed", type=float, default=None, metavar="V",
                   help="rescale the gradient so that no AGV moves faster than V (same orbits; "
                        "default: the pure gradient)")
    p.add_argument("--max-step", type=float, default=None,
                   help="largest integration step (default: min(0.02, 1/rate), rate = the field's "
                        "contraction rate at the goal)")
    p.set_defaults(func=run)


def run(args) -> int:
    from agv_graph_control.sim.batch import random_starts
    from agv_graph_control.ygraph.navigation import NavigationField

    msg = check_batch_arguments(args)
    if msg:
        return fail(msg, args.json)
    if args.max_step is not None and not (0 < args.max_step <= 0.5):
        return fail(f"--max-step must be in (0, 0.5] (got {args.max_step})", args.json)
    if not (0 < args.tol < 1):
        return fail(f"--tol must be in (0, 1), e.g. 1e-3 (got {args.tol})", args.json)
    if not (args.k > 0 and math.isfinite(args.k)):
        return fail(f"--k must be a positive number, e.g. 3 (got {args.k})", args.json)
    if args.max_speed is not None and not (args.max_speed > 0 and math.isfinite(args.max_speed)):
        return fail(f"--max-speed must be a positive speed (got {args.max_speed})", args.json)
    try:
        field = NavigationField.from_string(args.goal, args.k, max_speed=args.max_speed,
                                            arrival_tol=args.tol)
    except ValueError as exc:
        return fail(str(exc), args.json)
    max_step = field.step_limit() if args.max_step is None else args.max_step
    ix, a, iy, b = random_starts(args.starts, args.seed)
    bar = ProgressBar("simulating", enabled=not args.json)
    start = time.monotonic()
    runs = run_navigation(field, ix, a, iy, b, args.duration, max_step=max_step, progress=bar)
    bar.close()
    from agv_graph_control.ygraph.configuration import separation

    summary = summarize_navigation(field, runs, {"field": "navigate", "duration": args.duration,
                                                 "seed": args.seed, "max_speed": args.max_speed,
                                                 "max_step": max_step},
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
