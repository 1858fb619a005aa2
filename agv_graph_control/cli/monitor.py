"""``agv monitor``: live terminal view of a running AGV system (ROS 2).

The options and the view are those of the ``monitor`` node (`agv_graph_control.nodes.monitor`).
"""

from __future__ import annotations

import sys


def _handler(args) -> int:
    try:
        if getattr(args, "fleet", None):
            from agv_graph_control.nodes.fleet_view import run
        else:
            from agv_graph_control.nodes.monitor import run
    except ImportError as exc:  # no rclpy in this Python
        return _needs_ros(exc)(args)
    return run(args)


def _needs_ros(exc):
    def handler(args) -> int:
        print(f"agv monitor: error: needs ROS 2 (rclpy): {exc}; source ROS 2 Jazzy or use the "
              "project's .venv (make venv)", file=sys.stderr)
        return 2
    return handler


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "monitor", help="live view of a running system (positions, separation, cell, events)",
        description="Live terminal view of the ROS 2 AGV system: positions, separation, current "
        "cell and symbol, last docking events, message rates. Listens on the ROS_DOMAIN_ID of "
        "this shell.")
    from agv_graph_control.nodes.monitor_args import add_arguments

    add_arguments(parser)
    parser.add_argument("--fleet", metavar="CONFIG", default=None,
                        help="watch the fleet of this fleet config instead (orders per hour, waits, stops, "
                        "least separation, regions: one line per refresh; with --once, --json, --timeout, "
                        "--duration, --refresh, --record and --use-sim-time; the other options are the "
                        "Y-graph system's)")
    parser.set_defaults(func=_handler)
