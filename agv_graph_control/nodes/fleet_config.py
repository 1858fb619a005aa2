"""Fleet configs (``agv run FLEET_CONFIG``, ``launch/fleet_launch.py``): read and checked, pure Python.

A fleet config has a top-level ``fleet:`` section. ``agv run`` (`agv_graph_control.cli.run_fleet`),
the fleet launch file and the benchmarks read it here, each importing downward.

A fleet config is not a params file (eight or more vehicles would be eight near-identical
sections): it names the layout, the fleet size and the settings once, and the runner
writes the params file the nodes read (`agv_graph_control.nodes.fleet_runner.plan`).

.. code-block:: yaml

    fleet:
      graph: warehouse        # a bundled layout name or a graph YAML path
      agvs: 8                 # or a list of ids
      seed: 0                 # start stations, as `agv simulate fleet --seed`
      method: field
      separation: 1.0         # delta of the fleet controller (m)
      min_separation: 0.8     # floor kept by the movement authorities (m)
      max_speed: 1.0
      max_acceleration: 0.5
      deceleration: 2.0       # the vehicles' braking
      dwell: 2.0
      control_rate: 10.0
      validity: 0.5
      out_of_service_after: 5.0  # an AGV silent this long is routed around, not waited for
      vehicle_rate: 20.0
      vehicles_per_process: 4
      regions: 1              # traffic supervisors, one per region (or a list of vertex-name lists)
      vehicle_kind: node      # vda5050: simulated VDA 5050 AGVs behind one bridge (docs/vda5050.md)
      real_time_factor: null  # a number: every node on simulated time (use_sim_time), a clock node
                              # publishing /clock that many times as fast as real time
    orders:
      stream: random:1        # generated orders ('' for none)
      in_flight: 8            # generated orders kept queued or active
      list: []                # explicit orders [[PICK, DROP], ...], submitted at start
    run:
      duration: 120           # default of --duration

The keys that are parameters of the ``traffic`` or ``dispatcher`` node (``separation``,
``control_rate``, ``in_flight``...) default to the node's default (`control.settings`).
"""

from __future__ import annotations

import math
from pathlib import Path

from agv_graph_control.control.settings import DispatcherSettings, TrafficSettings, VehicleSettings
from agv_graph_control.fleet.simulator import FleetSettings

#: Keys of each section and their defaults: the traffic node's and the dispatcher's parameters of
#: the same names (`control.settings`), and the keys of the fleet config alone.
FLEET_DEFAULTS = {"graph": TrafficSettings.graph, "agvs": 8, "seed": FleetSettings.seed,
                  **{k: getattr(TrafficSettings, k) for k in (
                      "method", "separation", "min_separation", "max_speed", "max_acceleration",
                      "deceleration", "dwell", "control_rate", "validity")},
                  "vehicle_rate": 20.0, "vehicles_per_process": 1,
                  "command_timeout": VehicleSettings.command_timeout, "vehicle_min_separation": 0.5,
                  "state_timeout": TrafficSettings.state_timeout,
                  "out_of_service_after": TrafficSettings.out_of_service_after, "regions": 1, "vehicle_kind": "node",
                  "real_time_factor": None}
#: ``fleet.vehicle_kind``: vehicle nodes, or simulated VDA 5050 AGVs behind one bridge (docs/vda5050.md).
VEHICLE_KINDS = ("node", "vda5050")
ORDER_DEFAULTS = {"stream": DispatcherSettings.stream, "in_flight": DispatcherSettings.in_flight, "list": [],
                  "agv_timeout": DispatcherSettings.agv_timeout}
RUN_DEFAULTS = {"duration": None}


class FleetConfigError(ValueError):
    """A fleet config that cannot be used; the message says what would be right."""


def is_fleet_config(path: Path) -> bool:
    """True if ``path`` is a YAML mapping with a top-level ``fleet`` key."""
    import yaml

    try:
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError, yaml.YAMLError):
        return False
    return isinstance(data, dict) and "fleet" in data


def _section(data: dict, key: str, defaults: dict, where: str) -> dict:
    body = data.get(key) or {}
    if not isinstance(body, dict):
        raise FleetConfigError(f"{where}: '{key}' must be a mapping")
    unknown = set(body) - set(defaults)
    if unknown:
        import difflib

        bad = sorted(unknown)[0]
        near = difflib.get_close_matches(bad, sorted(defaults), n=1)
        raise FleetConfigError(f"{where}: '{key}.{bad}' is not a setting"
                               f"{f'; did you mean {near[0]!r}?' if near else ''} ({key} has: "
                               f"{', '.join(sorted(defaults))})")
    return {**defaults, **body}


def read_fleet_config(path: Path, overrides: dict | None = None) -> dict:
    """The checked fleet spec ``{"fleet", "orders", "run", "ids", "starts", "config"}``.

    Raises
    ------
    FleetConfigError
        Unknown keys, bad numbers, a layout or fleet size the layout refuses (with the
        layout's reason), unknown stations in the order list.
    """
    import yaml

    from agv_graph_control.fleet.layout import FleetLayout, LayoutError
    from agv_graph_control.fleet.simulator import start_stations
    from agv_graph_control.graph import load_graph

    where = f"fleet config {path}"
    try:
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError, yaml.YAMLError) as exc:
        raise FleetConfigError(f"cannot read {where}: {exc}") from None
    if not isinstance(data, dict) or set(data) - {"fleet", "orders", "run"}:
        raise FleetConfigError(f"{where}: top-level keys are fleet, orders and run, got "
                               f"{', '.join(map(str, data)) if isinstance(data, dict) else type(data).__name__}")
    fleet = _section(data, "fleet", FLEET_DEFAULTS, where)
    orders = _section(data, "orders", ORDER_DEFAULTS, where)
    run = _section(data, "run", RUN_DEFAULTS, where)
    fleet.update({k: v for k, v in (overrides or {}).items() if v is not None})
    for k, v in fleet.items():
        if k in ("graph", "method", "agvs", "regions", "vehicle_kind", "real_time_factor"):
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise FleetConfigError(f"{where}: fleet.{k} = {v!r}: give a non-negative number")
    rtf = fleet["real_time_factor"]
    if rtf is not None:
        from agv_graph_control.control.settings import ClockSettings

        lo, hi = next((s.lo, s.hi) for s in ClockSettings.specs() if s.name == "real_time_factor")
        if isinstance(rtf, bool) or not isinstance(rtf, (int, float)) or not lo <= rtf <= hi:
            raise FleetConfigError(f"{where}: fleet.real_time_factor = {rtf!r}: give a number in [{lo:g}, {hi:g}] "
                                   "(simulated seconds per wall second), or null for wall time")
        if fleet["vehicle_kind"] == "vda5050":
            raise FleetConfigError(f"{where}: fleet.real_time_factor needs vehicle_kind node: the simulated "
                                   "VDA 5050 AGVs run on the wall clock, as real VDA 5050 AGVs do (their MQTT "
                                   "loop has no /clock); set real_time_factor null (wall time), or vehicle_kind "
                                   "node for simulated time")
    if fleet["vehicle_kind"] not in VEHICLE_KINDS:
        raise FleetConfigError(f"{where}: fleet.vehicle_kind {fleet['vehicle_kind']!r}: give one of "
                               f"{', '.join(VEHICLE_KINDS)} (vda5050: simulated VDA 5050 AGVs behind one bridge)")
    for key, least in (("vehicles_per_process", 1), ("seed", 0)):
        k = fleet[key]
        if int(k) != k or k < least:
            raise FleetConfigError(f"{where}: fleet.{key} = {k!r}: give a whole number >= {least}")
    d = run["duration"]
    if d is not None and (isinstance(d, bool) or not isinstance(d, (int, float)) or not math.isfinite(d) or d <= 0):
        raise FleetConfigError(f"{where}: run.duration = {d!r}: give a positive number of seconds, or leave it "
                               "out to run until Ctrl-C")
    try:
        graph = load_graph(str(fleet["graph"]))
        layout = FleetLayout(graph)
    except (OSError, ValueError) as exc:
        raise FleetConfigError(f"{where}: graph {fleet['graph']!r}: {exc}") from None
    fleet["partition"] = _regions(fleet["regions"], layout, where)
    from agv_graph_control.fleet.replica import SPECS

    if fleet["partition"] and str(fleet["method"]) not in SPECS:
        raise FleetConfigError(f"{where}: method {fleet['method']!r} cannot run in regions (its state has no "
                               f"replica format for the region supervisors): use method {', '.join(SPECS)}, "
                               "or regions: 1")
    agvs = fleet["agvs"]
    if isinstance(agvs, list):
        odd = [a for a in agvs if isinstance(a, bool) or a is None]
        if odd:
            raise FleetConfigError(f"{where}: fleet.agvs: {odd[0]!r} reads as {'null' if odd[0] is None else 'a boolean'} "
                                   "in YAML (an unquoted yes, no, on, off, true, false or null); quote the id, e.g. "
                                   "\"yes\"")
        ids = [str(a) for a in agvs]
    elif isinstance(agvs, int) and not isinstance(agvs, bool) and agvs >= 1:
        ids = [f"a{i}" for i in range(agvs)]
    else:
        raise FleetConfigError(f"{where}: fleet.agvs {agvs!r}: give a number of AGVs or a list of ids")
    from agv_graph_control.nodes.topics import check_agv_ids

    try:
        ids = check_agv_ids(ids)
    except ValueError as exc:
        raise FleetConfigError(f"{where}: fleet.agvs: {exc}") from None
    why = layout.refusal(len(ids), float(fleet["separation"]))
    if why is not None:   # the layout's reasons name the command line's options: here the config's keys
        raise FleetConfigError(f"{where}: {why.replace('--separation', 'fleet.separation')}")
    if not 0 < fleet["min_separation"] <= fleet["separation"]:
        raise FleetConfigError(f"{where}: min_separation {fleet['min_separation']:g} must be in (0, "
                               f"separation = {fleet['separation']:g}]")
    if not fleet["vehicle_min_separation"] > 0:
        raise FleetConfigError(f"{where}: vehicle_min_separation {fleet['vehicle_min_separation']:g} would turn "
                               "the vehicles' own protective stop off (they would drive into each other on "
                               "a late or forged command): give a positive distance, at most min_separation "
                               f"{fleet['min_separation']:g}")
    if fleet["vehicle_min_separation"] > fleet["min_separation"]:
        raise FleetConfigError(f"{where}: vehicle_min_separation {fleet['vehicle_min_separation']:g} must be "
                               f"at most min_separation {fleet['min_separation']:g} (the vehicles' own stop "
                               "must not fire before the supervisor's floor)")
    from agv_graph_control.control.dispatch import OrderRefused, parse_order

    items = orders["list"] or []
    if not isinstance(items, list):
        raise FleetConfigError(f"{where}: orders.list must be a list of [PICK, DROP]")
    for n, item in enumerate(items):
        if not isinstance(item, (list, tuple)) or len(item) != 2:
            raise FleetConfigError(f"{where}: orders.list[{n}] = {item!r}: write [PICK, DROP]")
        try:
            parse_order({"pick": item[0], "drop": item[1]}, layout)
        except OrderRefused as exc:
            raise FleetConfigError(f"{where}: orders.list[{n}]: {exc}") from None
    inf = orders["in_flight"]
    if isinstance(inf, bool) or not isinstance(inf, int):   # (a negative one: the dispatcher's range check)
        raise FleetConfigError(f"{where}: orders.in_flight {inf!r}: give a whole number of orders, 0 or more")
    if orders["stream"]:
        kind, _, seed = str(orders["stream"]).partition(":")
        if kind != "random" or not seed.lstrip("-").isdigit():
            raise FleetConfigError(f"{where}: orders.stream {orders['stream']!r}: give random:SEED or ''")
    elif isinstance(orders["in_flight"], (int, float)) and not isinstance(orders["in_flight"], bool) \
            and orders["in_flight"] > 0:   # (a bad number: the dispatcher's own check says what is right)
        raise FleetConfigError(f"{where}: orders.in_flight {orders['in_flight']!r} keeps generated orders in "
                               "flight, and there is no orders.stream to generate them: give stream random:SEED, "
                               "or leave in_flight out")
    starts = start_stations(layout, len(ids), int(fleet["seed"]))
    return {"fleet": fleet, "orders": orders, "run": run, "ids": ids, "config": str(path),
            "starts": [layout.station_names[s] for s in starts], "layout": layout.name}


def _regions(value, layout, where: str) -> list | None:
    """Check ``fleet.regions``: a number of regions (computed) or a list of vertex-name lists; the
    partition as lists of vertex names (None for one region)."""
    from agv_graph_control.control.regions import explicit_partition, partition

    try:
        if isinstance(value, list):
            p = explicit_partition(layout, value)
        elif isinstance(value, int) and not isinstance(value, bool):
            p = partition(layout, value)
        else:
            raise ValueError("give a number of regions or a list of regions, each a list of vertex names")
    except ValueError as exc:
        raise FleetConfigError(f"{where}: fleet.regions: {exc}") from None
    if p.k == 1:
        return None
    return [[layout.vertex_names[v] for v in range(layout.n_vertices) if p.vertex_region[v] == r]
            for r in range(p.k)]
