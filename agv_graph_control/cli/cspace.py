"""``agv cspace``: where a configuration of two AGVs on the Y-graph sits in the configuration space."""

from __future__ import annotations

from agv_graph_control.cli._common import fail, print_json


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "cspace", help="locate a configuration (x, y) in the configuration space",
        description="Classify a configuration of two AGVs on the Y-graph: its cell D_ij or fin, disc "
                    "coordinates (r, theta) under F^-1, the circulating flow's Lyapunov function Phi, "
                    "the along-graph separation and the docking symbol. EDGE is e1, e2 or e3 and DIST "
                    "the distance from the central vertex v0 in [0, 1]; 'v0' alone is the vertex.")
    p.add_argument("--x", required=True, metavar="EDGE:DIST", help="position of AGV x, e.g. e1:0.5 or v0")
    p.add_argument("--y", required=True, metavar="EDGE:DIST", help="position of AGV y, e.g. e2:0.25")
    p.add_argument("--dock-tol", type=float, default=1e-3, help="docking tolerance (default 1e-3)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def describe(x: str, y: str, dock_tol: float = 1e-3) -> dict:
    """The cspace report of a configuration given as two position strings (raises ValueError)."""
    import numpy as np

    from agv_graph_control.grammar.symbols import SYMBOLS, docked_symbol
    from agv_graph_control.ygraph.circulating_flow import circulating_lyapunov
    from agv_graph_control.ygraph.configuration import (cell_name, classify, fin_order, is_collision,
                                                        normalize, parse_position, separation)
    from agv_graph_control.ygraph.homeomorphism import F_inverse

    # Snapped once, so that every line of the report (cell, branch line, edge) sees one point.
    ix, a, iy, b = (v.item() for v in normalize(*parse_position(x), *parse_position(y)))
    if is_collision(ix, a, iy, b):
        raise ValueError(f"x = {x} and y = {y} are the same point: that is a collision, not a configuration")
    code = int(classify(ix, a, iy, b))
    r, theta = F_inverse(ix, a, iy, b)
    fin = code >= 6
    sym = int(docked_symbol(ix, a, iy, b, dock_tol))
    return {
        "x": {"edge": f"e{ix}" if ix else None, "distance": a},
        "y": {"edge": f"e{iy}" if iy else None, "distance": b},
        "cell": cell_name(code),
        "fin_order": fin_order(code),
        "on_branch_line": bool(ix == 0 or iy == 0),
        "r": None if fin else float(r),
        "theta": None if fin else float(theta),
        "theta_over_pi": None if fin else float(theta / np.pi),
        "phi": float(circulating_lyapunov(ix, a, iy, b)),
        "separation": float(separation(ix, a, iy, b)),
        "symbol": SYMBOLS[sym] if sym >= 0 else None,
    }


def run(args) -> int:
    if not (0 <= args.dock_tol < 1):
        return fail(f"--dock-tol must be in [0, 1) (got {args.dock_tol})", args.json)
    try:
        rep = describe(args.x, args.y, args.dock_tol)
    except ValueError as exc:
        return fail(str(exc), args.json)
    if args.json:
        print_json(rep)
        return 0
    where = rep["cell"] + (f" ({rep['fin_order']})" if rep["fin_order"] else "")
    print(f"x = {args.x}, y = {args.y}")
    print(f"  cell        {where}{'  (on a branch line: one AGV at v0)' if rep['on_branch_line'] else ''}")
    if rep["r"] is not None:
        print(f"  disc        r = {rep['r']:.6f}, theta = {rep['theta']:.6f} rad ({rep['theta_over_pi']:.6f} pi)")
    else:
        print("  disc        none: fins are not part of the disc D (both AGVs on one edge)")
    print(f"  Phi         {rep['phi']:.6f}  (circulating flow's Lyapunov function)")
    print(f"  separation  {rep['separation']:.6f}  (along the graph)")
    print(f"  symbol      {rep['symbol'] or 'none (no AGV docked)'}")
    return 0
