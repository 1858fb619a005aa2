"""``agv simulate fleet``: N AGVs with lifelong transport orders on a guide-path graph."""

from __future__ import annotations

import math
import sys

from ._common import fail, print_json


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "fleet", help="N AGVs with lifelong transport orders on any layout (docs/fleet_design.md)",
        description="Simulate a fleet of N AGVs on a guide-path graph with a closed stream of "
        "transport orders, under one of the fleet methods, in the common simulator with its "
        "collision, deadlock and livelock checks (docs/fleet_design.md). Exit 0 when the run was "
        "safe and live, 1 when it had a collision, a deadlock or a livelock, 2 on a refused "
        "graph, fleet size, station, order or parameter. A deadlock or livelock is no progress "
        "for the window W (five longest orders, in the output): only a run longer than W can "
        "show one (the JSON's liveness_judged).")
    parser.add_argument("--graph", required=True, metavar="FILE|NAME",
                        help="a YAML layout (native or Open-RMF) or a bundled name such as "
                        "'warehouse', 'loop_spurs', 'demo'")
    parser.add_argument("--agvs", type=int, required=True, metavar="N", help="fleet size")
    parser.add_argument("--duration", type=float, default=600.0, metavar="T",
                        help="simulated time in seconds, rounded to a whole number of steps (default "
                        "600; the JSON's duration is the time simulated)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the start stations (default 0)")
    add_run_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print JSON")
    parser.set_defaults(func=run)


def add_run_arguments(parser, orders_default: str | None = "random:0") -> None:
    """The options of a fleet run besides graph, fleet size, duration and seed (shared with
    ``agv plot fleet``, so that a picture can show any run ``agv simulate fleet`` makes)."""
    parser.add_argument("--level", default=None, help="Open-RMF level to import")
    parser.add_argument("--orders", default=orders_default, metavar="random:SEED|FILE",
                        help="order stream: uniform random pairs of stations (default "
                        f"{orders_default or 'random:SEED with --seed'}), or a YAML file with "
                        "'orders: [[PICK, DROP], ...]' (run once, N in flight) or 'agvs: [[S1, "
                        "S2, S3, S4, ...], ...]' (one sequence of an even number of stations "
                        "per AGV, read as the orders (S1, S2), (S3, S4), ... and repeated)")
    parser.add_argument("--method", default="field",
                        help="field (default), zones, zones_oneway, prioritized or pibt (pibt "
                        "is complete only where every two adjacent vertices lie on a cycle: "
                        "on a tree it can deadlock, and the run reports it)")
    parser.add_argument("--separation", type=float, default=1.0, metavar="D",
                        help="least along-graph distance between AGVs, delta (default 1 m)")
    parser.add_argument("--dwell", type=float, default=2.0, metavar="T",
                        help="dwell at each pick and drop station (default 2 s)")
    parser.add_argument("--speed", type=float, default=1.0, help="v_max (default 1 m/s)")
    parser.add_argument("--acceleration", type=float, default=0.5,
                        help="acceleration limit (default 0.5 m/s^2; 0: none)")
    parser.add_argument("--time-step", type=float, default=0.1, help="step (default 0.1 s)")
    parser.add_argument("--fairness", type=float, default=None, metavar="F",
                        help="field, zones and zones_oneway: the fairness time T_f in longest "
                        "orders, after which the oldest waiting leg is served first (default 1; "
                        "larger: more throughput in a dense fleet, longer worst waits, "
                        "docs/fleet_design.md 4.3 and section 6)")


#: The methods that have the fairness rule (docs/fleet_design.md 4.3, docs/fleet_peers.md).
FAIR_METHODS = ("field", "zones", "zones_oneway")


def _pair_frequencies(spec, layout):
    """Probabilities of (pick, drop) pairs of an order file (None: uniform)."""
    import numpy as np

    if spec.kind == "random":
        return None
    s = len(layout.stations)
    p = np.zeros((s, s))
    if spec.kind == "pairs":
        for a, b in spec.pairs:
            p[a, b] += 1
    else:
        for seq in spec.sequences:
            for k in range(0, len(seq), 2):
                p[seq[k], seq[k + 1]] += 1
    return p / p.sum()


class RunRefused(ValueError):
    """A fleet run's options refused; the message says what is wrong and what would be right."""


def prepare_run(args):
    """Parse a fleet run's options once: ``(layout, method, orders spec, settings)``.

    Raises
    ------
    RunRefused
        For a bad option, graph, fleet size or order, with the reason.
    """
    from agv_graph_control.fleet import (FleetLayout, FleetSettings, OrderError, make_method,
                                         parse_orders)
    from agv_graph_control.graph import GraphError, load_graph

    for name in ("duration", "separation", "speed", "time_step"):
        value = getattr(args, name)
        if not (math.isfinite(value) and value > 0):
            raise RunRefused(f"--{name.replace('_', '-')} must be a positive number, got {value}")
    if not (math.isfinite(args.dwell) and args.dwell >= 0):
        raise RunRefused(f"--dwell must be a finite number >= 0, got {args.dwell}")
    if not (math.isfinite(args.acceleration) and args.acceleration >= 0):
        raise RunRefused(f"--acceleration must be a finite number >= 0 (0: no limit), got "
                         f"{args.acceleration}")
    try:
        layout = FleetLayout(load_graph(args.graph, level=args.level))
    except GraphError as exc:
        raise RunRefused(f"graph refused: {exc}") from None
    options = {}
    if args.fairness is not None:
        if args.method not in FAIR_METHODS:
            raise RunRefused(f"--fairness applies to the methods with the fairness rule "
                             f"({', '.join(FAIR_METHODS)}), not to {args.method}")
        options["fairness"] = args.fairness
    try:
        method = make_method(args.method, **options)
    except ValueError as exc:
        raise RunRefused(str(exc)) from None
    try:
        settings = FleetSettings(separation=args.separation, max_speed=args.speed,
                                 max_acceleration=args.acceleration or None, dwell=args.dwell,
                                 time_step=args.time_step, duration=args.duration,
                                 seed=args.seed).validated()
    except ValueError as exc:
        raise RunRefused(f"settings refused: {exc}") from None
    why = layout.refusal(args.agvs, args.separation)
    if why is not None:
        raise RunRefused(why)
    orders = args.orders if args.orders is not None else f"random:{args.seed}"
    try:
        spec = parse_orders(orders, layout, args.agvs)
    except OrderError as exc:
        raise RunRefused(f"orders refused: {exc}") from None
    return layout, method, spec, settings


def run(args) -> int:
    from agv_graph_control.fleet import LayoutError, OrderError, Simulator

    as_json = args.json
    try:
        layout, method, spec, settings = prepare_run(args)
        sim = Simulator(layout, method, args.agvs, spec, settings)
    except (RunRefused, LayoutError, OrderError) as exc:
        return fail(str(exc), as_json)
    result = sim.run()
    result.upper_bound_throughput = _upper_bound(layout, args, spec)
    out = result.as_dict()
    if as_json:
        print_json(out)
    else:
        _print(out)
    bad = result.collisions > 0 or result.deadlock or result.livelock
    return 1 if bad else 0


def _upper_bound(layout, args, spec):
    from agv_graph_control.fleet.bounds import cycle_bound, throughput_bound

    if spec.kind == "sequences":
        # Each AGV repeats its own sequence at its own rate: the pairs' mix is not the file's.
        return cycle_bound(layout.station_distances(), spec.sequences, args.speed, args.dwell,
                           args.acceleration or None)
    bound = throughput_bound(layout.graph, layout.station_names, args.agvs, args.speed,
                             args.separation, args.dwell, args.acceleration or None,
                             pairs=_pair_frequencies(spec, layout),
                             # random:SEED: the AGV that completes an order takes the next one
                             # (fleet/orders.py), its empty trip starts at its last drop.
                             empty_trips="from_drop" if spec.kind == "random" else "free")
    return float(bound.upper_bound)


def _of_listed(out: dict) -> str:
    listed = out["orders_listed"]
    if listed is None:
        return ""
    if out["all_orders_completed_at"] is not None:
        return (f" of the file's {listed}, the last at t = {out['all_orders_completed_at']:.1f} s "
                "(the fleet idled after it)")
    if out["deadlock"] or out["livelock"]:   # waiting longer would not finish them
        return f" of the file's {listed} ({listed - out['orders_completed']} still open at the end)"
    return (f" of the file's {listed} ({listed - out['orders_completed']} still open at the end: "
            "give a longer --duration)")


def _print(out: dict) -> None:
    def num(v, fmt="{:.3f}"):
        return "-" if v is None else fmt.format(v)

    lines = [
        f"fleet: {out['agvs']} AGVs, method {out['method']}, layout {out['layout']}, "
        f"{out['duration']:g} s simulated in {out['wall_time']:.1f} s",
        f"  orders completed  {out['orders_completed']}" + _of_listed(out),
        f"  throughput        {num(out['throughput'], '{:.4f}')} orders/s after warm-up "
        f"{out['warmup']:.0f} s (upper bound {num(out['upper_bound_throughput'], '{:.4f}')})",
        *([] if out["warmup_reached"] else [
            "                    warm-up not reached (an AGV completed fewer than two orders): "
            "a short window can read above the bound" + (
                "" if out["all_orders_completed_at"] is not None else "; give a longer --duration")]),
        f"  mean order time   {num(out['mean_order_time'], '{:.1f}')} s "
        f"(max {num(out['max_order_time'], '{:.1f}')} s), max wait {out['max_wait']:.1f} s",
        f"  collisions        {out['collisions']}, least separation "
        f"{num(out['min_separation'])} (delta {out['separation']:g})",
        f"  deadlock          {'YES' if out['deadlock'] else 'no'}, livelock "
        f"{'YES' if out['livelock'] else 'no'} (window {out['window']:.6g} s)",
        *([] if out["liveness_judged"] else [
            "                    not judged: the run is not longer than the window (no progress "
            f"for {out['window']:.6g} s is a deadlock); give --duration above it"]),
    ]
    print("\n".join(lines), file=sys.stdout)
