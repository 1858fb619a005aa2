"""``agv simulate single``: one AGV realizing a block on any guide-path graph."""

from __future__ import annotations

import json
import math
import sys

from agv_graph_control.cli._common import fail


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "single", help="one AGV on any graph: hybrid edge point fields realizing a block",
        description="Simulate one AGV under the latched hybrid controller (paper section 2) "
        "and compare the observed edge sequence with the iterates of the graph controller G. "
        "Exit 0 when they are equal, 1 when not, 2 on a refused graph, block or parameter.")
    parser.add_argument("--graph", default="Y",
                        help="'Y' (default), a YAML file (native or Open-RMF) or a bundled "
                        "layout name such as 'demo'")
    parser.add_argument("--level", default=None, help="Open-RMF level to import")
    parser.add_argument("--allow-disconnected", action="store_true",
                        help="accept a disconnected graph (the part that cannot reach the block "
                        "is reported)")
    parser.add_argument("--pattern", required=True, metavar="EDGE,EDGE,...",
                        help="the block: a closed legal cycle of edges; EDGE@DIST sets a goal")
    parser.add_argument("--start", default=None, metavar="EDGE:DIST",
                        help="start position (distance from the edge's tail) or a vertex name; "
                        "default: the graph's first vertex")
    parser.add_argument("--duration", type=float, default=None,
                        help=f"simulated time to run (at most {MAX_DURATION:g})")
    parser.add_argument("--letters", type=int, default=None,
                        help="stop after this many observed edges (default: start level + "
                        f"2 blocks + 1, when no --duration; at most {MAX_LETTERS})")
    parser.add_argument("--speed", type=float, default=1.0, help="cruise speed (default 1)")
    parser.add_argument("--alpha", type=float, default=0.5, help="switching level in (0, 1)")
    parser.add_argument("--capture", type=float, default=0.5,
                        help="capture radius as a fraction of goal-to-end distance, in (0, 1)")
    parser.add_argument("--goal-fraction", type=float, default=0.5,
                        help="default goal position as a fraction of each edge, in (0, 1)")
    parser.add_argument("--samples", type=float, default=None, metavar="DT",
                        help="include the trajectory in the JSON, samples at most DT apart (each stretch "
                        "between two events evenly divided) and at every event")
    parser.add_argument("--json", action="store_true", help="print JSON")
    parser.set_defaults(func=run)


#: Bounds of a run (its every event is kept): 1e7 time units ran for minutes and 400 MB.
MAX_DURATION = 1e5
MAX_LETTERS = 100_000


def _fail(args, message: str) -> int:
    return fail(message, args.json)


def run(args) -> int:
    from agv_graph_control.graph import GraphError, load_graph
    from agv_graph_control.single import BlockError, HybridController, simulate_single

    try:
        graph = load_graph(args.graph, allow_disconnected=args.allow_disconnected,
                           level=args.level)
    except GraphError as exc:
        hint = (" (--allow-disconnected simulates it anyway; the part that cannot reach the block is reported)"
                if "disconnected" in str(exc) else "")
        return _fail(args, f"graph refused: {exc}{hint}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        return _fail(args, f"--duration must be a positive finite number, got {args.duration}")
    if args.letters is not None and args.letters < 1:
        return _fail(args, f"--letters must be at least 1, got {args.letters}")
    if args.duration is not None and args.duration > MAX_DURATION:
        return _fail(args, f"--duration {args.duration:g}: at most {MAX_DURATION:g} (the run is kept in memory; "
                     "the block repeats after its first laps, so --letters says more)")
    if args.letters is not None and args.letters > MAX_LETTERS:
        return _fail(args, f"--letters {args.letters}: at most {MAX_LETTERS}")
    if args.samples is not None and not args.samples > 0:
        return _fail(args, f"--samples must be positive, got {args.samples}")
    try:
        ctrl = HybridController(graph, args.pattern, speed=args.speed, alpha=args.alpha,
                                capture=args.capture, goal_fraction=args.goal_fraction)
    except BlockError as exc:
        return _fail(args, f"pattern refused: {exc}")
    except ValueError as exc:
        return _fail(args, str(exc))
    text = args.start or graph.vertex_names[0]
    try:
        start = graph.parse_position(text)
        if text in graph.vertices:
            # a vertex: start on its incident edge of least level (the field points into it),
            # the first of them from which no one-way lane is driven head to tail
            cands = sorted((e for e in graph.edges_at(text) if e in ctrl.G.partition.level_of),
                           key=ctrl.G.partition.level_of.get)
            ends = [(e, 0.0 if graph.edges[e].tail == text else graph.edges[e].length) for e in cands]
            start = next((p for p in ends if ctrl.one_way_breach(ctrl.G.initial_state(p[0]), p[1]) is None),
                         ends[0] if ends else start)
        ctrl.G.level(start[0])
        ctrl.reset(*start)   # refuses a start from which a one-way lane would be driven head to tail
    except (GraphError, BlockError) as exc:
        return _fail(args, f"start refused: {exc}")
    run_ = simulate_single(graph, None, start, duration=args.duration, letters=args.letters,
                           sample_dt=args.samples, controller=ctrl)
    out = {"graph": graph.name, "block": list(ctrl.G.block),
           "start": {"edge": start[0], "dist": start[1]},
           "levels": [list(lv) for lv in ctrl.G.partition.levels],
           "unreachable": list(ctrl.G.unreachable), **run_.to_dict()}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"graph {graph.name}: block {' '.join(ctrl.G.block)}")
        for p, lv in enumerate(ctrl.G.partition.levels):
            print(f"  level {p}: {' '.join(lv)}")
        if ctrl.G.unreachable:
            print(f"  cannot reach the block from: {' '.join(ctrl.G.unreachable)}")
        print(f"start {start[0]}:{start[1]:g}")
        print(f"observed : {' '.join(run_.edges)}")
        print(f"expected : {' '.join(run_.expected)}")
        print(f"match    : {run_.match}   realizes block: {run_.realizes}   "
              f"Lyapunov increases: {run_.lyapunov_increases}")
        for v in run_.visits:
            print(f"  t={v['t']:.4f}  goal visit on {v['edge']} at {v['dist']:.4f} -> "
                  f"{v['next'][0]}")
        print(f"t_end {run_.t_end:g}, final {run_.final[0]}:{run_.final[1]:.6g}"
              + (" (at rest on the goal)" if run_.converged else ""))
    return 0 if run_.match else 1
