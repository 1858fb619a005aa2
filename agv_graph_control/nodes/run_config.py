"""Run configs (ROS 2 params files of a system): found, read and checked before anything starts.

Pure Python (no rclpy): what ``agv run`` (`agv_graph_control.cli.run`), the launch files
(``launch/*.py``) and the testing API (`agv_graph_control.testing`) share, so that each of them
imports it downward. A config is a ROS 2 params file: every top-level key names one node, and
the part of the name before the first ``_`` is its executable (``vehicle_x`` -> ``vehicle``);
``/**`` holds parameters for every node. The parameter names a section may set are its
executable's typed settings (`agv_graph_control.nodes.parameters`).
"""

from __future__ import annotations

import difflib
import math
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path


class ConfigError(ValueError):
    """A run config that cannot be used; the message says what would be right."""


#: Executables the runner can start.
NODE_KINDS = ("vehicle", "supervisor", "scheduler", "vda5050agv", "clock")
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
    if "vertices" in data or "levels" in data:
        raise ConfigError(f"config {path} is a guide-path graph (it has 'vertices' or 'levels'), not a ROS "
                          "params file: give a run config (e.g. single_demo, fleet_demo) whose nodes name "
                          "the graph in their 'graph' parameter, or inspect it with 'agv graph show'")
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
    from agv_graph_control.control.settings import BUILTIN_PARAMETERS

    for name, kind, params in nodes:
        known = known_parameters(kind)
        for key in params:
            if key not in known:
                raise ConfigError(f"config {path}: node {name!r}: unknown parameter {key!r}; "
                                  f"{_nearest(key, known)}a {kind} has: {', '.join(sorted(known - BUILTIN_PARAMETERS))}")
    known = frozenset().union(*(known_parameters(k) for _, k, _ in nodes))
    for key in common:
        if key not in known:
            raise ConfigError(f"config {path}: '/**': parameter {key!r} is declared by none of the "
                              f"nodes ({', '.join(sorted({k for _, k, _ in nodes}))}); "
                              f"{_nearest(key, known)}known: {', '.join(sorted(known - BUILTIN_PARAMETERS))}")
    check_ranges(nodes, common, path)


def check_ranges(nodes, common: dict, path) -> None:
    """Refuse a number outside its parameter's range (`control.settings.ParameterSpec`), and a
    string where a list of strings belongs, before any node starts: the nodes refuse them at
    start-up (exit 2, the latter with rclpy's bare "expecting type 'STRING_ARRAY'"), but the
    simulated VDA 5050 AGV is no ROS node, and a NaN or negative deceleration there made a run
    that stood still and said ok.

    Raises
    ------
    ConfigError
        Naming the node (or '/**'), the parameter, its value and its range.
    """
    from agv_graph_control.control.modes import MODES
    from agv_graph_control.nodes.parameters import NODE_SETTINGS

    for name, kind, params in nodes:
        mode = params.get("mode")
        if kind == "supervisor" and mode is not None and mode not in MODES:
            import difflib

            near = difflib.get_close_matches(str(mode), sorted(MODES), n=1)
            raise ConfigError(f"config {path}: node {name!r}: mode {mode!r} is no mode"
                              f"{f'; did you mean {near[0]!r}?' if near else ''} (modes: {', '.join(sorted(MODES))})")
        specs = {sp.name: sp for sp in NODE_SETTINGS[kind].specs()}
        for where, values in ((repr(name), params), ("'/**'", common)):
            for key, value in values.items():
                if key in specs and not (where == "'/**'" and key in params):
                    kind_of = specs[key].type_name
                    if kind_of == "string[]" and not isinstance(value, (list, type(None))):
                        hint = f": write it as a list, {key}: [{value!r}]" if isinstance(value, str) else ""
                        raise ConfigError(f"config {path}: node {where}: parameter {key} is a list of strings, "
                                          f"got {value!r}{hint}")
                    if kind_of in ("double", "integer") and (isinstance(value, (bool, str)) or
                                                           not isinstance(value, (int, float, type(None)))):
                        raise ConfigError(f"config {path}: node {where}: parameter {key} is a number ({kind_of}), "
                                          f"got {value!r}: write a number, e.g. {key}: {specs[key].default!r}")
                    try:
                        specs[key].check(value)
                    except ValueError as exc:
                        raise ConfigError(f"config {path}: node {where}: {exc}") from None


def _graph_signature(graph) -> list:
    """A graph's edges as ``(name, tail, head, length)``: two graphs with one are the same layout."""
    return sorted((name, e.tail, e.head, round(float(e.length), 12)) for name, e in graph.edges.items())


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
    from agv_graph_control.control.settings import VehicleSettings as V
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

        agv_id = get("agv_id", V.agv_id)
        if isinstance(agv_id, bool):
            raise ConfigError(f"{where}: node {name!r}: agv_id is read as the boolean {agv_id} (YAML "
                              "reads yes, no, on, off, true, false unquoted as booleans); quote the "
                              "id, e.g. agv_id: 'y'")
        agv_id = str(agv_id)
        own = str(get("graph", V.graph))
        if own != str(settings["graph"]):
            try:
                other = load_graph(own)
            except (OSError, ValueError) as exc:
                raise ConfigError(f"{where}: node {name!r}: graph {own!r}: {exc}") from None
            if _graph_signature(other) != _graph_signature(graph):
                raise ConfigError(f"{where}: node {name!r} runs on graph {own!r}, the supervisor on "
                                  f"{settings['graph']!r}, and they differ (edges, ends or lengths): "
                                  "positions would mean other places to each; give every node the same "
                                  "graph (set it once under '/**')")
        peers = get("peers", V.peers) or ()
        strangers = [str(p) for p in peers if str(p) not in ids]   # its own id is skipped by the vehicle
        if strangers:
            raise ConfigError(f"{where}: node {name!r} watches peers {', '.join(map(repr, strangers))}, "
                              f"which are not the other AGVs of the supervisor ({', '.join(ids)}): its own "
                              "protective stop would watch no real vehicle there; give peers from "
                              f"{', '.join(i for i in ids if i != agv_id)}, or none to watch every vehicle")
        if agv_id not in ids:
            raise ConfigError(f"{where}: node {name!r} has agv_id {agv_id!r}, but the supervisor drives "
                              f"{', '.join(ids)}: it would never be commanded and the supervisor would "
                              f"wait for the others forever; set agv_id to one of {', '.join(ids)} or "
                              f"add {agv_id!r} to the supervisor's agv_ids")
        state_file = str(get("state_file", V.state_file) or "")
        try:
            saved = load_state(state_file, graph)
            edge, position = saved if saved is not None else graph.check_position(
                str(get("initial_edge", V.initial_edge)), float(get("initial_position", V.initial_position)))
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


def peer_params(me: str, ids: list) -> dict:
    """The parameters by which vehicle ``me`` watches the run's other AGVs ``ids``: ``peers``, or
    for a lone vehicle ``discover_peers`` false (rcl's params files hold no empty list)."""
    others = [i for i in ids if i != me]
    return {"peers": others} if others else {"discover_peers": False}


def with_peers(nodes: list, common: dict, ids: list) -> list:
    """``nodes`` (``[(name, kind, params)]``) with each vehicle's ``peers`` set to the supervisor's
    other AGVs (``ids``) where the config leaves it empty (in its section and in ``/**``).

    A vehicle with no peers watches every ``/agv/<id>/state`` of its namespace, so one message
    on a made-up id would become an obstacle that never moves (a silent peer stays where it
    was last seen): in a run whose AGVs are known, the vehicles watch those and only those (a
    lone vehicle none: ``discover_peers`` false, unless the config sets it).
    """
    from agv_graph_control.control.settings import VehicleSettings

    out = []
    for name, kind, params in nodes:
        if kind == "vehicle" and not params.get("peers", common.get("peers")):
            me = str(params.get("agv_id", common.get("agv_id", VehicleSettings.agv_id)))
            watch = peer_params(me, ids)
            if "peers" in watch or not ("discover_peers" in params or "discover_peers" in common):
                params = {**params, **watch}   # a lone vehicle's discover_peers: the config's, if it sets one
        out.append((name, kind, params))
    return out


def managed_kinds() -> frozenset:
    """The executables that are managed (lifecycle) nodes: those with an ``autostart`` parameter."""
    from agv_graph_control.nodes.parameters import NODE_SETTINGS

    return frozenset(k for k, cls in NODE_SETTINGS.items() if "autostart" in cls.names())


def with_autostart(nodes, autostart: bool):
    """``nodes`` with ``autostart`` set in every managed node's section when it is false (else as given)."""
    if autostart:
        return nodes
    managed = managed_kinds()
    return [(name, kind, {**params, "autostart": False} if kind in managed else params)
            for name, kind, params in nodes]


def parse_bool(text, what: str) -> bool:
    """A launch argument or option read as a boolean (``true``/``false``, any case)."""
    if isinstance(text, bool):
        return text
    t = str(text).strip().lower()
    if t in ("true", "1", "yes", "on"):
        return True
    if t in ("false", "0", "no", "off"):
        return False
    raise ConfigError(f"{what}: {text!r} is not a boolean; give true or false")


def launch_nodes(spec: str, namespace: str = "", autostart="true") -> list[tuple[str, str, str, str | None]]:
    """What the launch files start for config ``spec`` (a path or a bundled name) under ``namespace``.

    Returns ``[(name, executable, params_file, namespace)]``: the config checked as ``agv run``
    checks it, written as the nodes read it (`node_params_yaml`, strings the ROS parser
    would take for booleans quoted) into a new file in the temporary folder, each node
    section keyed ``/**/NAME`` so that it applies in any namespace (``namespace:=NS`` and an
    enclosing PushRosNamespace alike). ``namespace`` is relative (``NS``), None for none.
    ``autostart`` false (``autostart:=false``) starts the managed nodes (vehicles, supervisor,
    scheduler) unconfigured, for ``ros2 lifecycle set`` (docs/ros.md, "Managed nodes").
    """
    import tempfile

    path = find_config(spec)
    nodes, common = read_config(path)
    settings = run_settings(nodes, common, path)
    check_parameters(nodes, common, path)
    check_system(nodes, common, settings, path)
    ns = check_namespace(namespace).lstrip("/") or None
    vda = [name for name, kind, _ in nodes if kind == "vda5050agv"]
    if vda:
        raise ConfigError(f"config {path}: {', '.join(vda)} are simulated VDA 5050 AGVs, not ROS nodes: a launch "
                          "file cannot start them (they need an MQTT broker and the vda5050_bridge node, which "
                          f"agv run starts): run agv run {spec}")
    nodes = with_autostart(with_peers(nodes, common, settings["agv_ids"]), parse_bool(autostart, "autostart"))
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
    from agv_graph_control.control.settings import SupervisorSettings
    from agv_graph_control.graph import load_graph
    from agv_graph_control.nodes.topics import check_agv_ids

    name, _, sup = next(n for n in nodes if n[1] == "supervisor")

    def get(key, default):
        return sup[key] if key in sup else common.get(key, default)

    where = f"config {path}: node {name!r}"
    defaults = SupervisorSettings()
    ids = get("agv_ids", list(defaults.agv_ids))
    if not isinstance(ids, list) or not ids:
        raise ConfigError(f"{where}: agv_ids {ids!r}: give a list of AGV ids, e.g. [x, y]")
    try:
        ids = check_agv_ids(ids)
    except ValueError as exc:
        raise ConfigError(f"{where}: agv_ids: {exc}") from None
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




def check_output_paths(record: str | None, log_dir: str | None) -> None:
    """Refuse, before anything starts, a recording or log folder that cannot be written."""
    if record:
        folder = os.path.dirname(os.path.abspath(record))
        if os.path.isdir(record):
            raise ConfigError(f"--record {record}: is a folder; give a file path, e.g. "
                              f"{os.path.join(record, 'run.jsonl')}")
        if not os.path.isdir(folder):
            raise ConfigError(f"--record {record}: folder {folder} does not exist; create it or give a "
                              "file in an existing folder")
        if not os.access(folder, os.W_OK):
            raise ConfigError(f"--record {record}: folder {folder} is not writable; give a file in a "
                              "writable folder")
    if log_dir:
        try:
            os.makedirs(log_dir, exist_ok=True)
            probe = os.path.join(log_dir, f".agv-write-test-{os.getpid()}")
            with open(probe, "w", encoding="utf-8"):
                pass
            os.remove(probe)
        except OSError as exc:
            raise ConfigError(f"--log-dir {log_dir}: cannot write there ({exc.strerror or exc}); give a "
                              "writable folder (it is created if missing)") from None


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


@dataclass(frozen=True)
class CheckedRun:
    """A run config read and checked (`check_run`): what `agv_graph_control.nodes.runner.run_checked` starts."""

    path: Path
    nodes: list
    common: dict
    settings: dict
    namespace: str
    remaps: dict

    def node_params(self) -> str:
        """The params file the nodes read (`node_params_yaml`, under the namespace)."""
        return node_params_yaml(self.nodes, self.common, self.namespace)

    def sim_time(self) -> bool:
        """True when the supervisor runs on simulated time (``use_sim_time`` in its section or in
        ``/**``): the runner's monitor and ``--duration`` then follow ``/clock`` too."""
        sup = next(p for _, k, p in self.nodes if k == "supervisor")
        return parse_bool(sup.get("use_sim_time", self.common.get("use_sim_time", False)), "use_sim_time")


def check_run(path: Path, record: str | None = None, log_dir: str | None = None, namespace: str | None = None,
              remap_rules=()) -> CheckedRun:
    """Every check of ``agv run`` before anything starts, in its order: the config (`read_config`,
    `run_settings`, `check_parameters`, `check_system`), the output paths, the namespace, the remaps.

    Raises
    ------
    ConfigError
        The first check that fails, saying what would be right.
    """
    nodes, common = read_config(path)
    settings = run_settings(nodes, common, path)
    check_parameters(nodes, common, path)
    check_system(nodes, common, settings, path)
    check_output_paths(record, log_dir)
    ns = check_namespace(namespace)
    remaps = parse_remaps(remap_rules, [n for n, _, _ in nodes])
    run = CheckedRun(Path(path), with_peers(nodes, common, settings["agv_ids"]), common, settings, ns, remaps)
    # A use_sim_time that is not a boolean is refused here, before anything starts.
    if run.sim_time() and any(k == "vda5050agv" for _, k, _ in nodes):
        raise ConfigError(f"config {path}: use_sim_time with simulated VDA 5050 AGVs (vda5050agv_* sections): "
                          "they run on the wall clock, as real VDA 5050 AGVs do (their MQTT loop has no /clock); set "
                          "use_sim_time false, or run vehicle nodes (vehicle_<id> sections, e.g. "
                          "config/circulating_sim_time.yaml) for simulated time")
    return run


def known_parameters(kind: str) -> frozenset:
    """Parameter names a config section of ``kind`` may set (`agv_graph_control.nodes.parameters`)."""
    from agv_graph_control.nodes.parameters import known_parameters as known

    return known(kind)
