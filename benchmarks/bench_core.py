#!/usr/bin/env python3
"""Measure the math core: field evaluations per second and batch-simulation throughput.

Prints measured figures only. Usage:

    python benchmarks/bench_core.py [--configs 100000] [--starts 10000] [--duration 40]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from agv_graph_control.sim.batch import random_starts
from agv_graph_control.sim.semiflow import simulate
from agv_graph_control.ygraph.circulating_flow import CirculatingFlow
from agv_graph_control.ygraph.disc_field import DiscField
from agv_graph_control.ygraph.homeomorphism import F_inverse


def best_of(fn, repeat=3):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", type=int, default=100_000, help="configurations per vectorized evaluation")
    ap.add_argument("--loop", type=int, default=5_000, help="configurations evaluated one by one")
    ap.add_argument("--starts", type=int, default=10_000)
    ap.add_argument("--duration", type=float, default=40.0)
    args = ap.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"numpy {np.__version__}")
    ix, a, iy, b = random_starts(args.configs, seed=1)
    fields = {"circulating flow": CirculatingFlow(),
              "disc rotation pushed forward": DiscField(lambda r, th: (r * (1 - r), 0.5 + 0 * r))}
    for name, fld in fields.items():
        t_vec = best_of(lambda: fld.velocity(ix, a, iy, b))
        m = args.loop
        t_loop = best_of(lambda: [fld.velocity(int(ix[k]), float(a[k]), int(iy[k]), float(b[k]))
                                  for k in range(m)], repeat=1)
        vec_rate = args.configs / t_vec
        loop_rate = m / t_loop
        print(f"{name}: vectorized {vec_rate:,.0f} evaluations/s, Python loop {loop_rate:,.0f} evaluations/s, "
              f"ratio {vec_rate / loop_rate:,.0f}x")
    t_inv = best_of(lambda: F_inverse(ix, a, iy, b))
    print(f"F^-1: {args.configs / t_inv:,.0f} configurations/s")
    s_ix, s_a, s_iy, s_b = random_starts(args.starts, seed=2)
    t0 = time.perf_counter()
    res = simulate(CirculatingFlow(), s_ix, s_a, s_iy, s_b, args.duration)
    dt = time.perf_counter() - t0
    n_events = sum(len(e) for e in res.events) + sum(len(p) for p in res.passages)
    print(f"batch: {args.starts} random starts (a third on fins), circulating flow, {args.duration:g} time units, "
          f"event-exact: {dt:.2f} s wall, {res.steps} iterations, {n_events} events, "
          f"{args.starts * args.duration / dt:,.0f} run-time-units/s, collisions {int(res.collided.sum())}")


if __name__ == "__main__":
    main()
