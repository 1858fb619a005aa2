"""``agv run [CONFIG] [--duration T]``: start the ROS 2 system, show the monitor, summarize.

This module reads and checks the config and prints the summary; the ROS part (the node
processes, the monitor node, the teardown) is `agv_graph_control.nodes.runner`.

Each node of the config runs as its own OS process (``python -m
agv_graph_control.nodes.<kind> --ros-args -r __node:=NAME --params-file CONFIG``).
The config is a ROS 2 params file: every top-level key names one node, and the
part of the name before the first ``_`` is its executable (``vehicle_x`` ->
``vehicle``); ``/**`` holds parameters for every node.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

#: Executables the runner can start.
NODE_KINDS = ("vehicle", "supervisor", "scheduler")
DEFAULT_CONFIG = "circulating"


class ConfigError(ValueError):
    """A run config that cannot be used; the message says what would be right."""


def config_dirs() -> list[Path]:
    """Where named configs are looked up: the source tree, then the installed share folder."""
    dirs = [Path(__file__).resolve().parents[2] / "config",
            Path(sys.prefix) / "share" / "agv_graph_control" / "config"]
    return [d for d in dirs if d.is_dir()]


def find_config(spec: str | None) -> Path:
    """Resolve CONFIG: a path, or the name of a bundled config (``circulating``)."""
    spec = spec or DEFAULT_CONFIG
    p = Path(spec)
    if p.is_file():
        return p
    for d in config_dirs():
        for cand in (d / spec, d / f"{spec}.yaml"):
            if cand.is_file():
                return cand
    names = sorted({c.stem for d in config_dirs() for c in d.glob("*.yaml")})
    raise ConfigError(f"config {spec!r} not found: give a params-file path or one of the bundled "
                      f"configs: {', '.join(names) or '(none installed)'}")


def read_config(path: Path) -> tuple[list[tuple[str, str, dict]], dict]:
    """Nodes ``[(name, kind, params)]`` of a run config, and the ``/**`` parameters."""
    import yaml

    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"cannot read config {path}: {exc}") from None
    if not isinstance(data, dict) or not data:
        raise ConfigError(f"config {path}: expected a ROS params file, a mapping of node names "
                          "to {ros__parameters: {...}}")
    nodes, common = [], {}
    for name, body in data.items():
        if not isinstance(body, dict) or set(body) != {"ros__parameters"} \
                or not isinstance(body["ros__parameters"], dict):
            raise ConfigError(f"config {path}: node {name!r} must hold exactly one key "
                              "'ros__parameters' with a mapping of parameters")
        params = body["ros__parameters"]
        if name == "/**":
            common = params
            continue
        kind = str(name).lstrip("/").split("_")[0]
        if kind not in NODE_KINDS:
            raise ConfigError(f"config {path}: cannot tell the executable of node {name!r}: a node "
                              f"name must start with one of {', '.join(NODE_KINDS)} "
                              "(e.g. vehicle_x, supervisor)")
        nodes.append((str(name).lstrip("/"), kind, params))
    if not any(k == "supervisor" for _, k, _ in nodes):
        raise ConfigError(f"config {path}: no supervisor node; add a 'supervisor' section")
    run_settings(nodes, common, path)
    return nodes, common


def run_settings(nodes, common: dict, path) -> dict:
    """What the runner's monitor needs from the supervisor's parameters, checked.

    Returns ``{"node", "agv_ids", "graph", "min_separation"}`` (``graph`` is the spec as
    written, the node processes load it the same way).

    Raises
    ------
    ConfigError
        Naming the key and the node for an unloadable graph, a bad AGV id or a
        min_separation that is not a non-negative number.
    """
    from agv_graph_control.graph import load_graph
    from agv_graph_control.nodes.topics import check_agv_id

    name, _, sup = next(n for n in nodes if n[1] == "supervisor")

    def get(key, default):
        return sup[key] if key in sup else common.get(key, default)

    where = f"config {path}: node {name!r}"
    ids = get("agv_ids", ["x", "y"])
    if not isinstance(ids, list) or not ids:
        raise ConfigError(f"{where}: agv_ids {ids!r}: give a list of AGV ids, e.g. [x, y]")
    try:
        ids = [check_agv_id(i) for i in ids]
    except ValueError as exc:
        raise ConfigError(f"{where}: agv_ids: {exc}") from None
    if len(set(ids)) != len(ids):
        raise ConfigError(f"{where}: agv_ids {ids}: give distinct ids")
    graph = str(get("graph", "Y"))
    try:
        load_graph(graph)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{where}: graph {graph!r}: {exc}") from None
    raw = get("min_separation", 0.05)
    try:
        if isinstance(raw, bool):
            raise ValueError
        min_sep = float(raw)
        if not (math.isfinite(min_sep) and min_sep >= 0.0):
            raise ValueError
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: min_separation {raw!r}: give a non-negative number of edge "
                          "lengths, e.g. 0.05") from None
    return {"node": name, "agv_ids": ids, "graph": graph, "min_separation": min_sep}


def _print_summary(s: dict, out) -> None:
    out.write("\n== agv run summary\n")
    out.write(f"  config            {s['config']}\n")
    out.write(f"  duration          {s['duration']:.1f} s (ended by {s['ended_by']})\n")
    out.write(f"  docking events    {s['docking_events']}  {s['word'][-96:]}\n")
    ms = s["min_separation"]
    out.write(f"  min separation    {'-' if ms is None else f'{ms:.4f}'} "
              f"(allowed {s['min_separation_allowed']:g})\n")
    out.write(f"  protective stops  supervisor {s['protective_stops']}, vehicles "
              f"{s['vehicle_protective_stops']}\n")
    out.write(f"  refused commands  {s['refused_commands']}\n")
    out.write(f"  logs              {s['logs']} (ROS_DOMAIN_ID {s['domain_id']})\n")
    if s["failure"]:
        out.write(f"  FAILURE: {s['failure']}\n")
    out.write(f"  safety            {'VIOLATED' if s['safety_violated'] else 'ok'}\n")


def _handler(args) -> int:
    if args.duration is not None and not (args.duration > 0 and math.isfinite(args.duration)):
        print(f"agv run: error: --duration {args.duration}: give a positive number of seconds",
              file=sys.stderr)
        return 2
    try:
        config = find_config(args.config)
        nodes, common = read_config(config)
        settings = run_settings(nodes, common, config)
    except ConfigError as exc:
        print(f"agv run: error: {exc}", file=sys.stderr)
        return 2
    from agv_graph_control.nodes.runner import ros_environment, run_system

    try:
        with ros_environment():
            summary = run_system(config, nodes, settings["agv_ids"], settings["graph"],
                                 settings["min_separation"], args.duration,
                                 show=not args.no_monitor and not args.json,
                                 record=args.record, log_dir=args.log_dir)
    except ValueError as exc:  # what the checks above cannot see (e.g. the monitor refusing)
        print(f"agv run: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(summary))
    else:
        _print_summary(summary, sys.stdout)
    return 1 if summary["safety_violated"] or summary["failure"] else 0


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "run", help="start the ROS 2 system (default: the circulating demo) with the monitor",
        description="Start every node of CONFIG as its own process on an isolated ROS_DOMAIN_ID "
        "(unless one is set) with localhost-only discovery, show the monitor, and print a summary "
        "at the end. Exit 1 if safety was violated (separation under min_separation) or a node "
        "died, 2 for a bad config.")
    parser.add_argument("config", nargs="?", default=None,
                        help=f"ROS params file, or a bundled config name (default {DEFAULT_CONFIG})")
    parser.add_argument("--duration", type=float, default=None,
                        help="seconds to run (default: until Ctrl-C)")
    parser.add_argument("--record", metavar="FILE", default=None,
                        help="write states, cspace, events and stops to FILE (JSON lines)")
    parser.add_argument("--no-monitor", action="store_true", help="do not show the live view")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--log-dir", default=None, help="folder for the nodes' logs (default: a new temp folder)")
    parser.set_defaults(func=_handler)
