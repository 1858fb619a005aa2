"""``agv run [CONFIG] [--duration T]``: start the ROS 2 system, show the monitor, summarize.

This module parses the options and prints the summary. The config is read and checked by
`agv_graph_control.nodes.run_config` (shared with the launch files; its names are re-exported
here), the ROS part (the node processes, the monitor node, the teardown) is
`agv_graph_control.nodes.runner`.

Each node of the config runs as its own OS process (``python -m
agv_graph_control.nodes.<kind> --ros-args -r __node:=NAME --params-file CONFIG``).
The config is a ROS 2 params file: every top-level key names one node, and the
part of the name before the first ``_`` is its executable (``vehicle_x`` ->
``vehicle``); ``/**`` holds parameters for every node.
"""

from __future__ import annotations

import math
import re

from agv_graph_control.cli._common import RUN_PROG, fail, run_and_print, safety_text
from agv_graph_control.nodes.run_config import (  # noqa: F401  (re-exported: the config readers and checks)
    DEFAULT_CONFIG, NODE_KINDS, ConfigError, check_namespace, check_output_paths, check_parameters, check_run,
    check_system, config_dirs, find_config, known_parameters, launch_nodes, node_params_yaml, parse_remaps,
    read_config, run_settings)


def tail_of_word(word: str, width: int = 96) -> str:
    """The end of the run's word in at most ``width`` characters, cut between symbols.

    Grammar symbols (``(x1)(y2)``) are kept whole, other events (single mode's
    ``goal EDGE@DIST``, space separated) too; '...' marks the cut.
    """
    if len(word) <= width:
        return word
    # single mode's events read "goal EDGE@DIST": one event, two words
    parts = re.findall(r"\([^()]*\)" if word.startswith("(") else r"goal \S+|\S+", word)
    sep = "" if word.startswith("(") else " "
    kept, size = [], 3  # the '...'
    for p in reversed(parts):
        if size + len(p) + len(sep) > width:
            break
        kept.append(p)
        size += len(p) + len(sep)
    return "..." + sep + sep.join(reversed(kept))


def _print_summary(s: dict, out) -> None:
    out.write("\n== agv run summary\n")
    out.write(f"  config            {s['config']}\n")
    if s.get("namespace"):
        out.write(f"  namespace         {s['namespace']}\n")
    up = "" if s.get("startup") is None else f"; counted from the system up, {s['startup']:.1f} s after the start"
    sim = (f" simulated ({s['wall_duration']:.1f} s of wall time)" if s.get("clock") == "simulated" else "")
    out.write(f"  duration          {s['duration']:.1f} s{sim} (ended by {s['ended_by']}{up})\n")
    out.write(f"  docking events    {s['docking_events']}  {tail_of_word(s['word'])}\n")
    ms = s["min_separation"]
    out.write(f"  min separation    {'-' if ms is None else f'{ms:.4f}'} "
              f"(allowed {s['min_separation_allowed']:g})\n")
    out.write(f"  protective stops  supervisor {s['protective_stops']}, vehicles "
              f"{s['vehicle_protective_stops']}\n")
    out.write(f"  refused commands  {s['refused_commands']}\n")
    if s.get("realtime"):
        out.write(f"  scheduling        {', '.join(f'{k} {v}' for k, v in s['realtime'].items())}\n")
    logs = s["logs"] or "removed (the run ended well; --log-dir DIR keeps them)"
    out.write(f"  logs              {logs} (ROS_DOMAIN_ID {s['domain_id']})\n")
    if s["failure"]:
        out.write(f"  FAILURE: {s['failure']}\n")
    out.write(f"  safety            {safety_text(s['safety_violated'], ms, len(s['refused_commands']))}\n")



def _handler(args) -> int:
    if args.duration is not None and not (args.duration > 0 and math.isfinite(args.duration)):
        return fail(f"--duration {args.duration}: give a positive number of seconds", prog=RUN_PROG)
    try:
        config = find_config(args.config)
    except ConfigError as exc:
        return fail(str(exc), prog=RUN_PROG)
    from agv_graph_control.cli import run_fleet

    if run_fleet.is_fleet_config(config):  # a fleet config (docs/fleet.md, "The fleet over ROS 2")
        if getattr(args, "compose", False):
            return fail("--compose applies to run configs (a supervisor and its vehicles); a fleet config "
                        "hosts its vehicles together with --vehicles-per-process K", prog=RUN_PROG)
        if getattr(args, "namespace", None) or getattr(args, "remap", None):
            return fail("--namespace and --remap apply to run configs (a supervisor and its vehicles); a fleet "
                        "config runs on the global names (/fleet/..., /agv/<id>/...): run a second fleet on "
                        "another ROS_DOMAIN_ID", prog=RUN_PROG)
        return run_fleet.handle(args, config)
    if getattr(args, "vehicles_per_process", None) is not None:
        return fail("--vehicles-per-process applies to fleet configs (a top-level 'fleet:' section, "
                    "e.g. config/fleet_demo.yaml)", prog=RUN_PROG)
    try:
        checked = check_run(config, args.record, args.log_dir, getattr(args, "namespace", None),
                            getattr(args, "remap", ()))
    except ConfigError as exc:
        return fail(str(exc), prog=RUN_PROG)
    from agv_graph_control.nodes.runner import COMPOSED_KINDS, exit_code, refusal_message, run_checked

    compose = bool(getattr(args, "compose", False))
    if compose:
        named = sorted(n for n, k, _ in checked.nodes if k in COMPOSED_KINDS and n in (checked.remaps or {}))
        if named:
            return fail(f"--remap names {', '.join(named)}, which --compose puts into one process (where a "
                        "node's own remap rules cannot be given): run without --compose to remap them",
                        prog=RUN_PROG)
    summary = run_and_print(lambda: run_checked(checked, args.duration, show=not args.no_monitor and not args.json,
                                                record=args.record, log_dir=args.log_dir, compose=compose),
                            args.json, _print_summary)
    if summary is None:
        return 2
    code = exit_code(summary)
    if code == 2:
        fail(refusal_message(summary), prog=RUN_PROG)
    return code


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "run", help="start the ROS 2 system (default: the circulating demo) with the monitor",
        description="Start every node of CONFIG as its own process on an isolated ROS_DOMAIN_ID "
        "(unless one is set) with localhost-only discovery, show the monitor, and print a summary "
        "at the end. Exit 1 if safety was violated (separation under min_separation) or a node "
        "died, 2 for a bad config (checked before start: unknown parameters, vehicles that do not "
        "match the supervisor's agv_ids, shared state files, start positions under min_separation) "
        "or a node that refused to start.")
    parser.add_argument("config", nargs="?", default=None,
                        help=f"ROS params file, or a bundled config name (default {DEFAULT_CONFIG})")
    parser.add_argument("--duration", type=float, default=None,
                        help="seconds to run, counted from the system up (every vehicle's state and "
                        "/agv/cspace seen; a system not up within 60 s is a failure); simulated seconds when "
                        "the system runs on use_sim_time (default: until Ctrl-C)")
    parser.add_argument("--record", metavar="FILE", default=None,
                        help="write states, cspace, events and stops to FILE (JSON lines)")
    parser.add_argument("--no-monitor", action="store_true", help="do not show the live view")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--remap", action="append", default=[], metavar="NODE:FROM:=TO",
                        help="remap a topic of one node (repeatable), e.g. to put a fault relay "
                        "between two nodes: supervisor:/agv/x/cmd:=/agv/x/cmd_raw")
    parser.add_argument("--log-dir", default=None, help="folder for the nodes' logs, kept (default: a new temp folder, removed after a run that "
                        "ended well, kept and named in the summary after a failure or a violation)")
    parser.add_argument("--vehicles-per-process", type=int, default=None, metavar="K",
                        help="fleet configs: run K vehicle nodes per process on one executor "
                        "(default: the config's vehicles_per_process)")
    parser.add_argument("--namespace", default=None, metavar="NS",
                        help="run every node and topic under the ROS namespace NS (/NS/agv/...), so that "
                        "several systems share one ROS_DOMAIN_ID without cross-talk (/diagnostics stays "
                        "global, its statuses named /NS/...)")
    parser.add_argument("--compose", action="store_true",
                        help="run the vehicles and the supervisor as nodes of one process (one events "
                        "executor: the shortest state-to-command round trip; a crash of that process "
                        "ends them all, docs/ros.md \"Executors and composition\")")
    parser.set_defaults(func=_handler)
