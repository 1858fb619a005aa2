"""Options of the ``monitor`` executable and of ``agv monitor`` (no rclpy: ``agv --help`` stays fast)."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of the ``monitor`` executable and of ``agv monitor``."""
    parser.add_argument("--once", action="store_true",
                        help="print one snapshot 1 s after every vehicle (state and status) and the "
                        "supervisor were heard (so that the rates mean something), then exit (exit 1 "
                        "after --timeout without them)")
    parser.add_argument("--json", action="store_true", help="print snapshots as JSON, one per line")
    parser.add_argument("--timeout", type=float, default=10.0,
                        help="with --once: seconds to wait for the system; with --use-sim-time: wall seconds "
                        "to wait for the first /clock (default 10)")
    parser.add_argument("--duration", type=float, default=None,
                        help="stop after this many seconds, simulated ones with --use-sim-time, counted from "
                        "the first /clock (default: until Ctrl-C)")
    parser.add_argument("--use-sim-time", action=argparse.BooleanOptionalAction, default=None,
                        help="take the time from /clock (use_sim_time, as the nodes of a simulated-time run): "
                        "--duration, t and the rates in simulated seconds (default: the wall clock; with "
                        "--fleet: simulated when the config sets fleet.real_time_factor; the monitor "
                        "executable also takes --ros-args -p use_sim_time:=true)")
    parser.add_argument("--refresh", type=float, default=5.0,
                        help="view refreshes per second (default 5)")
    parser.add_argument("--record", metavar="FILE", default=None,
                        help="write what is received to FILE as JSON lines (agv_graph_control.recording)")
    from agv_graph_control.control.settings import MonitorSettings as M

    parser.add_argument("--namespace", default=None, metavar="NS",
                        help="watch the system run under the ROS namespace NS (agv run --namespace NS: "
                        "/NS/agv/...; the monitor executable also takes --ros-args -r __ns:=/NS)")
    parser.add_argument("--agv-ids", default=",".join(M.agv_ids), help="comma-separated AGV ids (default %(default)s)")
    parser.add_argument("--graph", default=M.graph, help="'Y' or a graph YAML path (default %(default)s)")
