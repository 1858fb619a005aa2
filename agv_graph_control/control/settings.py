"""Typed settings of the ROS nodes: every parameter's default, range, unit and meaning, once.

Pure Python (no rclpy). One frozen dataclass per node (`SupervisorSettings`,
`VehicleSettings`, `SchedulerSettings`, `MonitorSettings`, the fleet's `TrafficSettings` and
`DispatcherSettings`, the test-only `FaultRelaySettings`; the VDA 5050 bridge's and simulated
AGV's are `agv_graph_control.vda5050.settings`); each field is a ROS parameter
made with `parameter` (default, range, unit, description). From them come the nodes'
``declare_parameter`` calls with their descriptors and ranges (`nodes.common.declare_settings`),
the parameter list of each executable's ``--help`` (`help_text`), the run-config check of
unknown names (`agv_graph_control.nodes.parameters.known_parameters`, used by ``agv run``), the
fleet config's defaults (`agv_graph_control.nodes.fleet_config`) and the tables of docs/*.md
(`markdown_table`; test_settings checks that the docs hold exactly these tables).

The safety threshold ``min_separation`` (the protective stop, the authorities' distance) is
apart from every design separation of a mode: ``pattern_separation`` (the time-tuned lap)
and ``zone_separation`` (the blocking-zone layout).
"""

from __future__ import annotations

import dataclasses
import math
import textwrap
from dataclasses import dataclass

from agv_graph_control.control.dispatch import KEEP_FINISHED
from agv_graph_control.control.fleet_live import LiveSettings
from agv_graph_control.control.movement_authority import DEFAULT_MIN_SEPARATION, DEFAULT_VALIDITY
from agv_graph_control.control.realtime import DEFAULT_PRIORITY, MAX_PRIORITY
from agv_graph_control.fleet.simulator import FleetSettings
from agv_graph_control.grammar.symbols import DOCK_TOL

#: Parameters every rclpy node declares itself (accepted in a run config for every node).
BUILTIN_PARAMETERS = frozenset({"use_sim_time", "start_type_description_service"})
#: The two AGVs of the Y-graph systems, and their graph.
PAIR_IDS = ("x", "y")
PAIR_GRAPH = "Y"
#: The ``realtime_priority`` parameter's text, for every control node (`control.realtime`).
_REALTIME_TEXT = ("the process's scheduling, applied once its nodes are made: SCHED_FIFO at this real-time "
                  "priority on every thread, best effort (refused: one warning, normal priority); 0: normal "
                  "scheduling (docs/ros.md, \"Real-time scheduling\"). A process of several nodes takes the "
                  "highest")


def _realtime_parameter():
    return parameter(DEFAULT_PRIORITY, _REALTIME_TEXT, "", 0, MAX_PRIORITY)


#: A fleet node's AGVs and layout when none are given.
FLEET_IDS = ("a0", "a1")
FLEET_GRAPH = "warehouse"


@dataclass(frozen=True)
class ParameterSpec:
    """One ROS parameter of a node.

    Attributes
    ----------
    name : str
    default : bool, int, float, str or tuple of str
        A tuple is a ``string[]`` parameter.
    description : str
        What it means (the descriptor, ``--help`` and docs/ros.md all show this text).
    unit : str
        Empty for none.
    lo, hi : float or None
        The closed range of a number (the descriptor's range; rclpy refuses a value outside).
    """

    name: str
    default: object
    description: str
    unit: str = ""
    lo: float | None = None
    hi: float | None = None

    @property
    def type_name(self) -> str:
        """The ROS type: ``bool``, ``integer``, ``double``, ``string`` or ``string[]``."""
        d = self.default
        if isinstance(d, bool):
            return "bool"
        if isinstance(d, int):
            return "integer"
        if isinstance(d, float):
            return "double"
        if isinstance(d, tuple):
            return "string[]"
        return "string"

    def check(self, value) -> None:
        """Raise ValueError if ``value`` is outside the range (what rclpy refuses too)."""
        if self.lo is None or isinstance(value, bool) or not isinstance(value, (int, float)):
            return
        if not (math.isfinite(value) and self.lo <= value <= self.hi):
            raise ValueError(f"parameter {self.name} out of range: {value:.10g} is not in "
                             f"[{self.lo:g}, {self.hi:g}]{' ' + self.unit if self.unit else ''}")

    def range_text(self) -> str:
        return "" if self.lo is None else f"[{self.lo:g}, {self.hi:g}]"

    def default_text(self) -> str:
        d = self.default
        if isinstance(d, tuple):
            return "[" + ", ".join(d) + "]"
        if isinstance(d, str):
            return d if d else '""'
        if isinstance(d, bool):
            return str(d).lower()
        return f"{d:g}" if isinstance(d, float) else str(d)


def parameter(default, description: str, unit: str = "", lo: float | None = None, hi: float | None = None):
    """A settings field that is a ROS parameter (see `ParameterSpec`)."""
    if lo is not None and (isinstance(default, bool) or not isinstance(default, (int, float))):
        raise TypeError(f"a range needs a number parameter, got default {default!r}")
    meta = {"description": description, "unit": unit, "lo": lo, "hi": hi}
    return dataclasses.field(default=default, metadata=meta)


class NodeSettings:
    """Base of the per-node settings: range checks on construction, the parameter specs."""

    #: The executable these settings belong to.
    node: str = ""

    def __post_init__(self):
        for spec in self.specs():
            spec.check(getattr(self, spec.name))

    @classmethod
    def specs(cls) -> tuple[ParameterSpec, ...]:
        """Every parameter of the node, in declaration order."""
        return tuple(ParameterSpec(f.name, f.default, f.metadata["description"], f.metadata["unit"],
                                   f.metadata["lo"], f.metadata["hi"])
                     for f in dataclasses.fields(cls))

    @classmethod
    def names(cls) -> frozenset:
        return frozenset(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_values(cls, values: dict):
        """The settings from declared values (a string[] as a tuple); ValueError out of range."""
        kw = {}
        for spec in cls.specs():
            if spec.name in values:
                v = values[spec.name]
                if spec.type_name == "string[]":
                    v = tuple(str(x) for x in (v or ()))
                elif spec.type_name == "double" and not isinstance(v, bool):
                    v = float(v)
                kw[spec.name] = v
        return cls(**kw)

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


@dataclass(frozen=True)
class VehicleSettings(NodeSettings):
    """Parameters of the ``vehicle`` node."""

    node = "vehicle"

    agv_id: str = parameter(PAIR_IDS[0], "id, topic token: a letter, then letters, digits, `_`")
    graph: str = parameter(PAIR_GRAPH, "`Y` or the path of a graph YAML file")
    initial_edge: str = parameter("e1", "start edge; ignored when `state_file` exists")
    initial_position: float = parameter(0.5, "start distance from the edge's tail; ignored when `state_file` "
                                        "exists", "edge lengths", 0.0, 1e9)
    max_speed: float = parameter(1.0, "speed limit; commands are saturated at it", "edge lengths/s", 1e-6, 100.0)
    deceleration: float = parameter(
        0.0, "braking deceleration a; the stopping distance from speed v is v^2 / (2 a). 0: the one "
        "that stops the vehicle from `max_speed` within 1/16 (8 at `max_speed` 1, 72 at 3)",
        "edge lengths/s^2", 0.0, 1e6)
    rate_hz: float = parameter(50.0, "integration and state rate", "Hz", 1.0, 2000.0)
    command_timeout: float = parameter(0.5, "arrival watchdog: seconds without a valid command before a "
                                       "protective stop (braking)", "s", 1e-3, 3600.0)
    min_separation: float = parameter(DEFAULT_MIN_SEPARATION, "the vehicle's own protective stop below this "
                                      "predicted separation; keep it at or below the supervisor's",
                                      "edge lengths", 0.0, 1e9)
    clock_bound: float = parameter(0.005, "bound on the difference between its clock and the peers' (one "
                                   "machine: 0; across machines: what your time synchronisation "
                                   "guarantees)", "s", 0.0, 60.0)
    peer_timeout: float = parameter(1.0, "a silent peer's last state is extrapolated for at most this long "
                                    "(its own authority expires sooner, so it has stopped by then)",
                                    "s", 0.0, 3600.0)
    peers: tuple = parameter((), "ids of the other vehicles whose states it watches; empty: see "
                             "`discover_peers` (`agv run`, the launch files and fleet configs set the "
                             "supervisor's other AGVs where it is left empty). In "
                             "YAML quote ids such as `y` (`[\"x\", \"y\"]`): unquoted, YAML reads them "
                             "as booleans")
    discover_peers: bool = parameter(True, "with `peers` empty: watch every `/agv/<id>/state` topic found "
                                     "in its namespace (looked for every second); false: watch none (a lone "
                                     "vehicle; `agv run` and fleet configs set it false where the run's AGVs "
                                     "are known, so that a state on a made-up id is no obstacle)")
    state_file: str = parameter("", "JSON file the position is written to (write, then rename) when it "
                                "changes, at most every 0.05 s, and at shutdown; its folder must exist and "
                                "be writable. One vehicle per file (it holds `FILE.lock` while it runs); "
                                "a file written by another AGV is refused at start-up")
    autostart: bool = parameter(True, "managed (lifecycle) node: configure and activate at start; false: "
                                "start unconfigured and wait for `ros2 lifecycle set` (docs/ros.md, "
                                "\"Managed nodes\")")
    realtime_priority: int = _realtime_parameter()


@dataclass(frozen=True)
class SupervisorSettings(NodeSettings):
    """Parameters of the ``supervisor`` node."""

    node = "supervisor"

    mode: str = parameter("circulating", "the controller: `circulating` (MATH.md section 5); `navigate` "
                          "(section 6, a goal of two positions); `pattern` (a realizable word as a limit "
                          "cycle, docs/grammar.md); `blocking_zones` (the baseline, a word); `single` (one "
                          "AGV on any graph, a block); `--help` lists the registered modes")
    graph: str = parameter(PAIR_GRAPH, "`Y` or the path of a graph YAML file (the two-AGV modes need `Y`)")
    agv_ids: tuple = parameter(PAIR_IDS, "vehicles, in the mode's order (x, y)")
    max_speed: float = parameter(1.0, "every AGV's speed limit", "edge lengths/s", 1e-6, 100.0)
    rate_hz: float = parameter(50.0, "stale-state watchdog rate", "Hz", 1.0, 2000.0)
    cspace_rate_hz: float = parameter(20.0, "`/agv/cspace` rate", "Hz", 0.1, 1000.0)
    state_timeout: float = parameter(0.5, "a state is stale when its `header.stamp` is older than this, or "
                                     "when none arrived for this long (arrival watchdog)", "s", 1e-3, 3600.0)
    min_separation: float = parameter(DEFAULT_MIN_SEPARATION, "safety: the least along-graph distance the "
                                      "authorities keep between the AGVs, and the protective stop's "
                                      "threshold (a mode's design separations are apart)",
                                      "edge lengths", 0.0, 1e9)
    authority_validity: float = parameter(DEFAULT_VALIDITY, "seconds an authority is valid after the stamp "
                                          "of the state it answers; a vehicle that hears nothing stops "
                                          "within it (plus its stopping time)", "s", 1e-3, 60.0)
    authority_horizon: float = parameter(0.0, "seconds of travel an authority's route covers ahead, plus the "
                                         "stopping distance (0: `authority_validity`); shorter routes are "
                                         "smaller claims (docs/ros.md, \"Movement authorities and the "
                                         "period\")", "s", 0.0, 60.0)
    deceleration: float = parameter(0.0, "the vehicles' braking deceleration (0: as the vehicles' default, "
                                    "from `max_speed`): sizes the routes; not a safety setting (each vehicle "
                                    "brakes within its route at its own deceleration)",
                                    "edge lengths/s^2", 0.0, 1e6)
    dock_tol: float = parameter(DOCK_TOL, "docked at v_i when on e_i at distance >= 1 - dock_tol",
                                "edge lengths", 1e-9, 0.5)
    goal: str = parameter("", "the mode's goal (navigate: `x=e1:0.6,y=e3:0.3`; pattern, blocking_zones: a "
                          "word such as `(x1)(y2)(x3y2)`; single: a block `a,b,c`); also accepted at run "
                          "time on the mode's goal topic. Without a word, `pattern` and `blocking_zones` "
                          "wait (zero commands)")
    marker_rate_hz: float = parameter(5.0, "`/agv/markers` rate", "Hz", 0.1, 100.0)
    dwell: float = parameter(1.0, "modes `pattern` and `blocking_zones`: field time an AGV stays docked for "
                             "each letter", "field time units", 0.0, 3600.0)
    tuning: str = parameter("chords", "mode `pattern`: `chords` (the chord-switching hybrid controller) or "
                            "`time_optimal` (tracks the word's time-optimal lap, within a few % of T*; the "
                            "chords take over away from it); use `rate_hz` 200 with `time_optimal`")
    pattern_separation: float = parameter(0.1, "mode `pattern`, `time_optimal`: the design separation delta "
                                          "the tuned lap keeps (a multiple of 0.0125); `min_separation` "
                                          "must be at most half of it", "edge lengths", 0.0125, 0.5)
    pattern_swap: float = parameter(0.0025, "mode `pattern`, `time_optimal`: time at full speed of the tuned "
                                    "lap's moves between letters at one corner (x leaving its dock while y "
                                    "reaches its own; the simulation's 2.5 docking tolerances by default); the "
                                    "pair may be seen both docked there, which the word modes' hold on double "
                                    "docks drops; below half `pattern_separation`", "time units", 0.0025, 0.2)
    pattern_lookahead: float = parameter(0.0, "mode `pattern`, `time_optimal`: predictive commands: the "
                                         "field is evaluated where the AGVs will be this long on, under the "
                                         "motions last commanded (an AGV that has reported standing for this "
                                         "long: where it stands; set it to the state-to-actuation delay plus "
                                         "the braking; never into a dock, and no departure from a letter "
                                         "before its dwell: docs/grammar.md, \"Predictive commands\"); 0: "
                                         "at the measured positions", "s", 0.0, 0.5)
    junction_radius: float = parameter(0.1, "mode `blocking_zones`: the junction zone reaches this far along "
                                       "every edge; checked at start-up: >= `min_separation`, >= "
                                       "`zone_separation` and below 0.95", "edge lengths", 0.0, 0.99)
    zone_separation: float = parameter(0.1, "mode `blocking_zones`: the design separation delta the zone "
                                       "layout is made for (`junction_radius` >= it)",
                                       "edge lengths", 0.0, 0.99)
    time_scale: float = parameter(1.0, "field time units per second: the field runs this much faster than "
                                  "real time (speeds still capped at `max_speed`)", "1/s", 0.01, 100.0)
    dock_min_hold: float = parameter(-1.0, "field time a single dock must last to be reported (shorter ones "
                                     "are transients of sampled control: one AGV of a pair docking or leaving "
                                     "before the other); double docks always count; negative: half the "
                                     "`dwell` in modes `pattern` and `blocking_zones`, 0.05 in mode "
                                     "`circulating`; modes `pattern` and `blocking_zones` refuse to start "
                                     "unless it is below `dwell` (or 0)", "field time units", -1.0, 60.0)
    start_gate: str = parameter("", "a topic (relative name, `std_msgs/String`, latched): the mode waits, "
                                "commanding standstill, until a message arrives on it (`agv run --record` "
                                "sets it, so that the recording has the start); empty: no gate")
    autostart: bool = parameter(True, "managed (lifecycle) node: configure and activate at start; false: "
                                "start unconfigured and wait for `ros2 lifecycle set` (docs/ros.md, "
                                "\"Managed nodes\")")
    realtime_priority: int = _realtime_parameter()

    def mode_params(self) -> dict:
        """The mode's parameters (`control.modes.make_controller`), without the graph object."""
        return {"agv_ids": list(self.agv_ids), "goal": self.goal, "dock_tol": self.dock_tol,
                "max_speed": self.max_speed, "dwell": self.dwell, "dock_min_hold": self.dock_min_hold,
                "junction_radius": self.junction_radius, "zone_separation": self.zone_separation,
                "min_separation": self.min_separation, "tuning": self.tuning,
                "pattern_separation": self.pattern_separation, "pattern_swap": self.pattern_swap,
                "pattern_lookahead": self.pattern_lookahead, "time_scale": self.time_scale}


@dataclass(frozen=True)
class SchedulerSettings(NodeSettings):
    """Parameters of the ``scheduler`` node."""

    node = "scheduler"

    jobs: tuple = parameter((), "the initial queue: words with optional counts, e.g. `(x1)(y1)*2`; empty: "
                            "wait for jobs on `/agv/scheduler/jobs`")
    default_repetitions: int = parameter(1, "repetitions of a job given without a count", "", 1, 1_000_000)
    status_period: float = parameter(1.0, "seconds between periodic status messages", "s", 0.05, 3600.0)
    autostart: bool = parameter(True, "managed (lifecycle) node: configure and activate at start; false: "
                                "start unconfigured and wait for `ros2 lifecycle set` (docs/ros.md, "
                                "\"Managed nodes\")")


@dataclass(frozen=True)
class MonitorSettings(NodeSettings):
    """Parameters of the ``monitor`` node (its options are command-line flags, docs/ros.md)."""

    node = "monitor"

    agv_ids: tuple = parameter(PAIR_IDS, "AGV ids to show")
    graph: str = parameter(PAIR_GRAPH, "`Y` or the path of a graph YAML file")


@dataclass(frozen=True)
class TrafficSettings(NodeSettings):
    """Parameters of the fleet's ``traffic`` node; the defaults are the live fleet's
    (`control.fleet_live.LiveSettings`) and the simulator's (`fleet.simulator.FleetSettings`)."""

    node = "traffic"

    agv_ids: tuple = parameter(FLEET_IDS, "the AGVs (ids, topic tokens)")
    graph: str = parameter(FLEET_GRAPH, "the layout: a graph YAML path or a bundled name")
    method: str = parameter(LiveSettings.method, "the fleet method (a name of `fleet.simulator.METHODS`)")
    separation: float = parameter(FleetSettings.separation, "the fleet controller's separation delta",
                                  "m", 1e-6, 1e6)
    min_separation: float = parameter(LiveSettings.min_separation, "the movement authorities' floor, at most "
                                      "`separation` (the field keeps delta in the nominal timing, the "
                                      "authorities this whatever the timing)", "m", 1e-6, 1e6)
    max_speed: float = parameter(FleetSettings.max_speed, "v_max, every AGV's speed limit", "m/s", 1e-6, 100.0)
    max_acceleration: float = parameter(FleetSettings.max_acceleration, "the method's acceleration limit",
                                        "m/s^2", 1e-6, 1e6)
    deceleration: float = parameter(LiveSettings.deceleration, "the vehicles' braking deceleration (at "
                                    "least `max_acceleration`)", "m/s^2", 1e-6, 1e6)
    dwell: float = parameter(FleetSettings.dwell, "dwell at the pick and drop stations", "s", 0.0, 3600.0)
    control_rate: float = parameter(1.0 / FleetSettings.time_step, "control steps per second (the method's "
                                    "time step is its inverse, as in the simulator)", "Hz", 0.5, 200.0)
    validity: float = parameter(LiveSettings.validity, "seconds an authority is valid after the stamp of the "
                                "state it answers", "s", 1e-3, 60.0)
    state_timeout: float = parameter(LiveSettings.state_timeout, "an older state is not answered (its AGV "
                                     "is not commanded)", "s", 1e-3, 3600.0)
    out_of_service_after: float = parameter(LiveSettings.out_of_service_after, "an AGV whose state is older "
                                            "is out of service: the others are routed around it and nobody "
                                            "waits for it, until it is heard again (at least "
                                            "`state_timeout`; not with regions)", "s", 1e-3, 3600.0)
    regions: int = parameter(1, "regions of the layout, one traffic supervisor each (1: the whole layout)",
                             "", 1, 1000)
    region: int = parameter(0, "this supervisor's region, 0 to `regions` - 1", "", 0, 999)
    partition: tuple = parameter((), "an explicit partition: VERTEX=REGION for every vertex; empty: computed "
                                 "(`control.regions.partition`)")
    state_file: str = parameter("", "where the region's ownership and a snapshot of the controller are kept, "
                                "to resume after a restart; empty: nowhere")
    resume_wait: float = parameter(5.0, "on a resume, how long to wait for another region's replica of the "
                                   "controller before using its own snapshot", "s", 0.0, 600.0)
    handover_drop: float = parameter(0.0, "TESTS ONLY: share of the received hand-over messages dropped", "",
                                     0.0, 1.0)
    hear_authorities: bool = parameter(False, "regions: also record the authorities the other regions grant "
                                       "(tighter claims for about a round trip after a hand-over; false: their "
                                       "AGVs claim their envelopes)")
    autostart: bool = parameter(True, "managed (lifecycle) node: configure and activate at start; false: "
                                "start unconfigured and wait for `ros2 lifecycle set` (docs/ros.md, "
                                "\"Managed nodes\")")
    realtime_priority: int = _realtime_parameter()


@dataclass(frozen=True)
class DispatcherSettings(NodeSettings):
    """Parameters of the fleet's ``dispatcher`` node."""

    node = "dispatcher"

    agv_ids: tuple = parameter(FLEET_IDS, "the AGVs (ids, topic tokens)")
    graph: str = parameter(FLEET_GRAPH, "the layout: a graph YAML path or a bundled name")
    queue_file: str = parameter("", "JSON file the queue is persisted to on every change (its folder must "
                                "exist and be writable); empty: none")
    stream: str = parameter("", "`random:SEED` generates orders (a closed system, as `agv simulate fleet "
                            "--orders random:SEED`); empty: none")
    in_flight: int = parameter(0, "generated orders kept queued or active", "", 0, 100000)
    agv_timeout: float = parameter(30.0, "an active order fails when its AGV is silent this long, and a "
                                   "silent AGV is given no order until it is heard again", "s",
                                   0.1, 1e6)
    keep_finished: int = parameter(KEEP_FINISHED, "finished (done, failed) orders kept in the queue, its file "
                                   "and its status, the latest; older ones are forgotten and counted", "", 0,
                                   1000000)
    autostart: bool = parameter(True, "managed (lifecycle) node: configure and activate at start; false: "
                                "start unconfigured and wait for `ros2 lifecycle set` (docs/ros.md, "
                                "\"Managed nodes\")")


@dataclass(frozen=True)
class FaultRelaySettings(NodeSettings):
    """Parameters of the ``fault_relay`` node (tests and the fault campaign only)."""

    node = "fault_relay"

    agv_ids: tuple = parameter(PAIR_IDS, "AGV ids whose topics are relayed")
    links: tuple = parameter(("cmd", "state"), "the relayed links: `cmd` (`/agv/<id>/cmd_raw` -> "
                             "`/agv/<id>/cmd`), `state` (`/agv/<id>/state_raw` -> `/agv/<id>/state`)")
    seed: int = parameter(0, "seed of the links' random generators", "", 0, 2**31 - 1)
    rate_hz: float = parameter(1000.0, "delivery timer of delayed messages", "Hz", 10.0, 5000.0)


@dataclass(frozen=True)
class ClockSettings(NodeSettings):
    """Parameters of the ``clock`` node: the simulated time of a ``use_sim_time`` run."""

    node = "clock"

    real_time_factor: float = parameter(1.0, "simulated seconds per wall-clock second (2: twice as fast as "
                                        "real time)", "", 0.01, 100.0)
    rate_hz: float = parameter(200.0, "`/clock` messages per wall-clock second; each advances the time by "
                               "`real_time_factor` / `rate_hz` (keep that step below the nodes' periods)",
                               "Hz", 1.0, 5000.0)
    start_time: float = parameter(1000.0, "the simulated time of the first message", "s", 1e-3, 1e9)


#: executable -> its settings class, for the nodes of this layer (the whole table, the VDA 5050
#: ones included: `agv_graph_control.nodes.parameters.NODE_SETTINGS`).
CONTROL_SETTINGS = {cls.node: cls for cls in (VehicleSettings, SupervisorSettings, SchedulerSettings,
                                              MonitorSettings, TrafficSettings, DispatcherSettings,
                                              FaultRelaySettings, ClockSettings)}


def help_text(cls, width: int = 96) -> str:
    """The ``parameters`` section of an executable's ``--help``: every parameter, once."""
    lines = ["parameters (read at start-up; --ros-args -p NAME:=VALUE or --params-file FILE):"]
    for s in cls.specs():
        extra = ", ".join(x for x in (s.range_text(), s.unit) if x)
        head = f"  {s.name} ({s.type_name}, default {s.default_text()}{', ' + extra if extra else ''})"
        lines.append(head)
        lines += textwrap.wrap(s.description.replace("`", ""), width, initial_indent="      ",
                               subsequent_indent="      ")
    return "\n".join(lines)


def markdown_table(cls) -> str:
    """The docs/ros.md table of a node's parameters (generated; test_settings compares)."""
    rows = ["| parameter | type | default | range | unit | meaning |", "|---|---|---|---|---|---|"]
    for s in cls.specs():
        rows.append(f"| `{s.name}` | {s.type_name} | `{s.default_text()}` | {s.range_text() or '-'} | "
                    f"{s.unit or '-'} | {s.description} |")
    return "\n".join(rows)
