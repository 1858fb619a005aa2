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

import difflib
import json
import math
import os
import re
import sys
from pathlib import Path

# The parameters each node declares: its typed settings (test_cli_errors checks a running node).
from agv_graph_control.cli._common import ConfigError, check_output_paths  # noqa: F401  (re-exported)
from agv_graph_control.control.settings import BUILTIN_PARAMETERS, SupervisorSettings
from agv_graph_control.nodes.parameters import known_parameters  # noqa: F401  (re-exported)

#: Executables the runner can start.
NODE_KINDS = ("vehicle", "supervisor", "scheduler", "vda5050agv")
#: A ``vda5050agv_<id>`` section is a simulated VDA 5050 AGV instead of a vehicle node (not a
#: ROS node: `agv vda5050 agv`, its parameters `vda5050.settings.Vda5050AgvSettings`); the runner
#: adds a broker and one ``vda5050_bridge`` node.
DEFAULT_CONFIG = "circulating"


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
    except UnicodeDecodeError as exc:
        raise ConfigError(f"cannot read config {path}: it is not UTF-8 text (byte {exc.start}: "
                          f"{exc.reason}); give a ROS params file (YAML, UTF-8)") from None
    except (OSError, yaml.YAMLError, RecursionError) as exc:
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


#: Parameters every rclpy node declares itself.
_BUILTIN_PARAMETERS = BUILTIN_PARAMETERS
#: One token of a ROS namespace.
_NS_TOKEN = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
#: Strings that the ROS params-file parser (YAML 1.1) reads as booleans unless quoted.
_ROS_BOOLEANS = frozenset("y Y yes Yes YES n N no No NO true True TRUE false False FALSE on On ON off Off OFF"
                          .split())


def _nearest(name: str, known) -> str:
    close = difflib.get_close_matches(str(name), sorted(known), n=1, cutoff=0.5)
    return f"did you mean {close[0]!r}? " if close else ""


def check_parameters(nodes, common: dict, path) -> None:
    """Refuse parameters no node of the config declares (a misspelling would run on the default).

    Raises
    ------
    ConfigError
        Naming the node, the unknown parameter and the nearest known one.
    """
    for name, kind, params in nodes:
        known = known_parameters(kind)
        for key in params:
            if key not in known:
                raise ConfigError(f"config {path}: node {name!r}: unknown parameter {key!r}; "
                                  f"{_nearest(key, known)}a {kind} has: {', '.join(sorted(known - _BUILTIN_PARAMETERS))}")
    known = frozenset().union(*(known_parameters(k) for _, k, _ in nodes))
    for key in common:
        if key not in known:
            raise ConfigError(f"config {path}: '/**': parameter {key!r} is declared by none of the "
                              f"nodes ({', '.join(sorted({k for _, k, _ in nodes}))}); "
                              f"{_nearest(key, known)}known: {', '.join(sorted(known - _BUILTIN_PARAMETERS))}")


def check_system(nodes, common: dict, settings: dict, path) -> list[dict]:
    """Check, before anything starts, that the vehicles fit the supervisor and each other.

    Every AGV id of the supervisor has exactly one vehicle and every vehicle's id is the
    supervisor's; no two vehicles share a state file; every start position (the state
    file's, if it exists) is on the graph, and any two are at least ``min_separation``
    apart; ``min_separation`` is not longer than the shortest edge.

    Returns
    -------
    list of dict
        Per vehicle: ``node``, ``agv_id``, ``edge``, ``position``, ``state_file``.

    Raises
    ------
    ConfigError
        Saying which nodes and values are wrong and what would be right.
    """
    from agv_graph_control.control.kinematics import load_state
    from agv_graph_control.graph import load_graph

    graph = load_graph(settings["graph"])
    min_sep, ids = settings["min_separation"], settings["agv_ids"]
    where = f"config {path}"
    shortest = min(e.length for e in graph.edges.values())
    if min_sep > shortest:
        raise ConfigError(f"{where}: min_separation {min_sep:g} is longer than the shortest edge "
                          f"({shortest:g}) of graph {settings['graph']!r}: no two AGVs could pass each "
                          f"other's ends; give at most {shortest:g}")
    vehicles = []
    for name, kind, params in nodes:
        if kind not in ("vehicle", "vda5050agv"):
            continue

        def get(key, default, params=params):
            return params[key] if key in params else common.get(key, default)

        agv_id = get("agv_id", "x")
        if isinstance(agv_id, bool):
            raise ConfigError(f"{where}: node {name!r}: agv_id is read as the boolean {agv_id} (YAML "
                              "reads yes, no, on, off, true, false unquoted as booleans); quote the "
                              "id, e.g. agv_id: 'y'")
        agv_id = str(agv_id)
        if agv_id not in ids:
            raise ConfigError(f"{where}: node {name!r} has agv_id {agv_id!r}, but the supervisor drives "
                              f"{', '.join(ids)}: it would never be commanded and the supervisor would "
                              f"wait for the others forever; set agv_id to one of {', '.join(ids)} or "
                              f"add {agv_id!r} to the supervisor's agv_ids")
        state_file = str(get("state_file", "") or "")
        try:
            saved = load_state(state_file, graph)
            edge, position = saved if saved is not None else graph.check_position(
                str(get("initial_edge", "e1")), float(get("initial_position", 0.5)))
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{where}: node {name!r}: start position: {exc}") from None
        vehicles.append({"node": name, "agv_id": agv_id, "edge": edge, "position": float(position),
                         "state_file": state_file, "from_state_file": saved is not None})
    for agv_id in ids:
        mine = [v["node"] for v in vehicles if v["agv_id"] == agv_id]
        if len(mine) != 1:
            raise ConfigError(f"{where}: the supervisor drives {agv_id!r}, but "
                              f"{'no vehicle has' if not mine else ', '.join(mine) + ' all have'} "
                              f"agv_id {agv_id!r}; give exactly one vehicle node (e.g. vehicle_{agv_id}) "
                              f"agv_id {agv_id!r}")
    files = {}
    for v in vehicles:
        if v["state_file"]:
            key = os.path.realpath(v["state_file"])
            if key in files:
                raise ConfigError(f"{where}: nodes {files[key]!r} and {v['node']!r} share the state_file "
                                  f"{v['state_file']}: both would resume at one position (a collision); "
                                  "give each vehicle its own file")
            files[key] = v["node"]
    for k, v in enumerate(vehicles):
        for w in vehicles[k + 1:]:
            d = float(graph.distance((v["edge"], v["position"]), (w["edge"], w["position"])))
            if d < min_sep or d == 0.0:
                src = lambda u: (f" (from its state file {u['state_file']})"  # noqa: E731
                                 if u["from_state_file"] else "")
                raise ConfigError(
                    f"{where}: {v['node']} starts at {v['edge']}:{v['position']:g}{src(v)} and "
                    f"{w['node']} at {w['edge']}:{w['position']:g}{src(w)}, {d:.4g} apart"
                    f"{' (a collision)' if d == 0.0 else ''}, under min_separation {min_sep:g}; "
                    f"start them at least {min_sep:g} apart")
    return vehicles


def check_namespace(namespace: str | None) -> str:
    """``NS`` or ``a/b`` as an absolute ROS namespace (``/NS``); '' for none; ConfigError if invalid."""
    ns = str(namespace or "").strip("/")
    if not ns:
        return ""
    if not all(_NS_TOKEN.match(t) for t in ns.split("/")):
        raise ConfigError(f"--namespace {namespace!r}: give ROS name tokens separated by '/', each a "
                          "letter or '_' followed by letters, digits and '_', e.g. fleet_a or site1/fleet_a")
    return "/" + ns


def node_params_yaml(nodes, common: dict, namespace: str = "") -> str:
    """The config as the node processes read it: strings the ROS parser would take for booleans quoted.

    PyYAML (the runner's reader) reads ``[x, y]`` as two strings, the ROS params-file
    parser reads the ``y`` as a boolean; writing the file the nodes read with such
    strings quoted makes both read the same values. With a ``namespace`` (``/NS``, see
    `check_namespace`) each node's section is keyed by its fully qualified name
    (``/NS/vehicle_x``): a bare ``vehicle_x`` matches only the node in the root namespace.
    """
    import yaml

    class Dumper(yaml.SafeDumper):
        pass

    def represent_str(dumper, value):
        style = "'" if value in _ROS_BOOLEANS else None
        return dumper.represent_scalar("tag:yaml.org,2002:str", value, style=style)

    Dumper.add_representer(str, represent_str)
    data = {}
    if common:
        data["/**"] = {"ros__parameters": dict(common)}
    for name, _, params in nodes:
        data[f"{namespace}/{name}" if namespace else name] = {"ros__parameters": dict(params)}
    return yaml.dump(data, Dumper=Dumper, sort_keys=False, default_flow_style=False)


def launch_nodes(spec: str, namespace: str = "") -> list[tuple[str, str, str, str | None]]:
    """What the launch files start for config ``spec`` (a path or a bundled name) under ``namespace``.

    Returns ``[(name, executable, params_file, namespace)]``: the config checked as ``agv run``
    checks it, written as the nodes read it (`node_params_yaml`, strings the ROS parser
    would take for booleans quoted) into a new file in the temporary folder, each node
    section keyed ``/**/NAME`` so that it applies in any namespace (``namespace:=NS`` and an
    enclosing PushRosNamespace alike). ``namespace`` is relative (``NS``), None for none.
    """
    import tempfile

    path = find_config(spec)
    nodes, common = read_config(path)
    settings = run_settings(nodes, common, path)
    check_parameters(nodes, common, path)
    check_system(nodes, common, settings, path)
    ns = check_namespace(namespace).lstrip("/") or None
    fd, params = tempfile.mkstemp(prefix=f"agv-launch-{path.stem}-", suffix=".yaml")
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(node_params_yaml(nodes, common, "/**"))
    return [(name, kind, params, ns) for name, kind, _ in nodes]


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
    defaults = SupervisorSettings()
    ids = get("agv_ids", list(defaults.agv_ids))
    if not isinstance(ids, list) or not ids:
        raise ConfigError(f"{where}: agv_ids {ids!r}: give a list of AGV ids, e.g. [x, y]")
    try:
        ids = [check_agv_id(i) for i in ids]
    except ValueError as exc:
        raise ConfigError(f"{where}: agv_ids: {exc}") from None
    if len(set(ids)) != len(ids):
        raise ConfigError(f"{where}: agv_ids {ids}: give distinct ids")
    graph = str(get("graph", defaults.graph))
    try:
        load_graph(graph)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{where}: graph {graph!r}: {exc}") from None
    raw = get("min_separation", defaults.min_separation)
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
    out.write(f"  duration          {s['duration']:.1f} s (ended by {s['ended_by']})\n")
    out.write(f"  docking events    {s['docking_events']}  {tail_of_word(s['word'])}\n")
    ms = s["min_separation"]
    out.write(f"  min separation    {'-' if ms is None else f'{ms:.4f}'} "
              f"(allowed {s['min_separation_allowed']:g})\n")
    out.write(f"  protective stops  supervisor {s['protective_stops']}, vehicles "
              f"{s['vehicle_protective_stops']}\n")
    out.write(f"  refused commands  {s['refused_commands']}\n")
    logs = s["logs"] or "removed (the run ended well; --log-dir DIR keeps them)"
    out.write(f"  logs              {logs} (ROS_DOMAIN_ID {s['domain_id']})\n")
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
    except ConfigError as exc:
        print(f"agv run: error: {exc}", file=sys.stderr)
        return 2
    from agv_graph_control.cli import run_fleet

    if run_fleet.is_fleet_config(config):  # a fleet config (docs/fleet.md, "The fleet over ROS 2")
        return run_fleet.handle(args, config)
    if getattr(args, "vehicles_per_process", None) is not None:
        print("agv run: error: --vehicles-per-process applies to fleet configs (a top-level 'fleet:' "
              "section, e.g. config/fleet_demo.yaml)", file=sys.stderr)
        return 2
    try:
        nodes, common = read_config(config)
        settings = run_settings(nodes, common, config)
        check_parameters(nodes, common, config)
        check_system(nodes, common, settings, config)
        check_output_paths(args.record, args.log_dir)
        namespace = check_namespace(getattr(args, "namespace", None))
        remaps = parse_remaps(getattr(args, "remap", ()), [n for n, _, _ in nodes])
    except ConfigError as exc:
        print(f"agv run: error: {exc}", file=sys.stderr)
        return 2
    from agv_graph_control.nodes.runner import ros_environment, run_system

    try:
        with ros_environment():
            summary = run_system(config, nodes, settings["agv_ids"], settings["graph"],
                                 settings["min_separation"], args.duration,
                                 show=not args.no_monitor and not args.json,
                                 record=args.record, log_dir=args.log_dir,
                                 node_params=node_params_yaml(nodes, common, namespace), remaps=remaps,
                                 namespace=namespace)
    except (ValueError, OSError) as exc:  # what the checks above cannot see (e.g. the monitor refusing)
        print(f"agv run: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(summary))
    else:
        _print_summary(summary, sys.stdout)
    if summary.get("refused_to_start") and not summary["safety_violated"]:
        print(f"agv run: error: a node refused to start: {summary['failure']}", file=sys.stderr)
        return 2
    return 1 if summary["safety_violated"] or summary["failure"] else 0


def parse_remaps(rules, names) -> dict:
    """``NODE:FROM:=TO`` rules (``--remap``) as ``{node: [FROM:=TO, ...]}``, checked."""
    out = {}
    for rule in rules or ():
        node, sep, mapping = str(rule).partition(":")
        src, eq, dst = mapping.partition(":=")
        if not sep or not eq or not src or not dst:
            raise ConfigError(f"--remap {rule!r}: write NODE:FROM:=TO, e.g. supervisor:/agv/x/cmd:=/agv/x/cmd_raw")
        if node not in names:
            raise ConfigError(f"--remap {rule!r}: no node {node!r} in the config; nodes: {', '.join(names)}")
        out.setdefault(node, []).append(f"{src}:={dst}")
    return out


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
                        help="seconds to run (default: until Ctrl-C)")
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
                        help="fleet configs: run K vehicle nodes per process on a multi-threaded "
                        "executor (default: the config's vehicles_per_process)")
    parser.add_argument("--namespace", default=None, metavar="NS",
                        help="run every node and topic under the ROS namespace NS (/NS/agv/...), so that "
                        "several systems share one ROS_DOMAIN_ID without cross-talk (/diagnostics stays "
                        "global, its statuses named /NS/...)")
    parser.set_defaults(func=_handler)
