"""``agv simulate KIND``: event-exact simulations from the math core."""

from __future__ import annotations

import importlib

KIND_MODULES = (
    "agv_graph_control.cli.simulate_circulating",
    "agv_graph_control.cli.simulate_pattern",
    "agv_graph_control.cli.simulate_single",
    "agv_graph_control.cli.simulate_navigate",
    "agv_graph_control.cli.simulate_fleet",
)


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "simulate", help="simulate a field or controller (no ROS needed)",
        description="Simulate a field or controller on the configuration space.")
    kinds = parser.add_subparsers(dest="kind", metavar="KIND")
    for name in KIND_MODULES:
        importlib.import_module(name).register(kinds)
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])
