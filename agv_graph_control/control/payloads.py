"""The JSON payloads of the system's status topics, defined once (pure Python, no rclpy).

Each `Payload` lists its fields: name, the JSON types its value may have (null is always
allowed) and what it means. Everything else is generated from it or checked against it:

* the field tables of docs/ros.md, between ``<!-- payload: NAME -->`` markers
  (`markdown_table`; test_control_payloads checks that the docs hold exactly these tables);
* the monitor's type checks (`Payload.parse`: a message with a field of another type is
  counted and skipped) and the field names the monitors (``monitor``, ``fleet_monitor``), the
  scheduler, the dispatcher and the tests' probe read
  (`Payload.key`, which refuses a name the payload does not declare);
* test_control_payloads builds real payloads with the nodes' own code and checks each
  against its schema (`Payload.problems`: undeclared keys, wrong types).

The payloads are named, not bound to topics: ``cspace`` is ``/agv/cspace``, ``event`` one
message of ``/agv/events``, ``vehicle_status`` ``/agv/<id>/status`` of a vehicle node,
``scheduler_status`` ``/agv/scheduler/status`` and ``goal_echo`` ``/agv/supervisor/goal``; of
the fleet, ``order_reply``, ``order_status``, ``assignments``, ``progress``, ``fleet_status``,
``handover``, ``replica_request`` and ``replica`` are ``/fleet/<name>`` (``fleet_status`` is ``/fleet/status``), ``nodes/topics``
holds the topic names.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

#: JSON number (a bool is not one).
NUMBER = (int, float)

_TYPE_NAMES = {str: "string", int: "integer", float: "number", bool: "boolean", list: "array", dict: "object"}


@dataclass(frozen=True)
class Field:
    """One key of a JSON payload.

    Attributes
    ----------
    name : str
        The key.
    types : tuple of type
        The Python types of the value once decoded (``str``, ``int``, ``float``, ``bool``,
        ``list``, ``dict``); null is always allowed.
    meaning : str
        What it means (one sentence, for the docs table).
    modes : str
        For ``cspace``: the supervisor modes that publish it ("" for every mode).
    """

    name: str
    types: tuple
    meaning: str
    modes: str = ""

    @property
    def type_text(self) -> str:
        """The JSON type(s) as the docs name them."""
        names = [_TYPE_NAMES[t] for t in self.types]
        if names == ["integer", "number"]:
            names = ["number"]
        return " or ".join(names)

    def accepts(self, value) -> bool:
        """True if ``value`` (decoded JSON) is null or of one of `types` (a bool only if bool is listed)."""
        if value is None:
            return True
        if isinstance(value, bool):
            return bool in self.types
        return isinstance(value, self.types)


@dataclass(frozen=True)
class Payload:
    """A JSON object published on one topic: its fields, in the order of the docs table."""

    name: str
    publisher: str
    fields: tuple

    def __post_init__(self):
        names = [f.name for f in self.fields]
        if len(set(names)) != len(names):
            raise ValueError(f"payload {self.name}: a field is declared twice")

    def _declared(self, key: str) -> Field | None:
        """The field of ``key``: the one of that name, or a template ``prefix_<id>`` it fills."""
        for f in self.fields:
            if f.name == key:
                return f
        for f in self.fields:
            if f.name.endswith("<id>") and key.startswith(f.name[:-4]) and len(key) > len(f.name) - 4:
                return f
        return None

    def field(self, name: str) -> Field:
        """The declared field ``name`` (or the template ``prefix_<id>`` it fills); KeyError
        naming the payload otherwise."""
        f = self._declared(name)
        if f is not None:
            return f
        raise KeyError(f"payload {self.name} has no field {name!r}; its fields: "
                       f"{', '.join(f.name for f in self.fields)}")

    def key(self, name: str) -> str:
        """``name``, once checked to be a declared field (readers name keys through this)."""
        return self.field(name).name

    @property
    def types(self) -> dict:
        """Field name -> accepted types (the form `parse` checks)."""
        return {f.name: f.types for f in self.fields}

    def problems(self, obj: dict, extra_ok: bool = False) -> list[str]:
        """What in ``obj`` disagrees with the schema: undeclared keys (unless ``extra_ok``), wrong types."""
        if not isinstance(obj, dict):
            return [f"{self.name}: a JSON {type(obj).__name__}, not an object"]
        out = []
        for key, value in obj.items():
            f = self._declared(key)
            if f is None:
                if not extra_ok:
                    out.append(f"{self.name}: key {key!r} is not declared in control.payloads")
            elif not f.accepts(value):
                out.append(f"{self.name}: {key!r} is {value!r}, not {f.type_text}")
        return out

    def parse(self, text: str, required=()) -> tuple[dict | None, str | None]:
        """Decode a message that must be a JSON object; ``(object, None)`` or ``(None, why)``.

        Declared fields must have their types (null is allowed); undeclared keys are kept (a
        newer publisher may add some); keys in ``required`` must be present and not null.
        """
        try:
            d = json.loads(text)
        except (ValueError, RecursionError) as exc:
            return None, f"not JSON ({type(exc).__name__})"
        if not isinstance(d, dict):
            return None, f"a JSON {type(d).__name__}, not an object"
        for key in required:
            if d.get(self.key(key)) is None:
                return None, f"no {key!r}"
        for f in self.fields:
            if not f.accepts(d.get(f.name)):
                return None, f"{f.name!r} is {d.get(f.name)!r}"
        return d, None


def _f(name, types, meaning, modes=""):
    return Field(name, types if isinstance(types, tuple) else (types,), meaning, modes)


_Y = "circulating, navigate, pattern, blocking_zones"
_WORD = "pattern, blocking_zones"

CSPACE = Payload("cspace", "supervisor", (
    _f("t", NUMBER, "time since the supervisor started (s)"),
    _f("mode", str, "the supervisor's mode"),
    _f("agv_ids", list, "the AGVs it controls"),
    _f("positions", dict, "id -> [edge, distance] of each AGV's latest state (null before the first)"),
    _f("stop", str, "why the mode is not running (a protective stop or waiting), null while running"),
    _f("stop_kind", str, "the stop's `control.stops.StopKind` value, null while running"),
    _f("stops", int, "protective stops so far"),
    _f("events", int, "docking events so far"),
    _f("last_symbol", str, "the symbol docked last, null before the first event"),
    _f("scale", NUMBER, "common factor of the commanded speeds: time_scale, lowered so that no AGV exceeds max_speed"),
    _f("min_separation_seen", NUMBER, "least separation of the states received, each judged at its stamp; null before one could be judged"),
    _f("min_separation", NUMBER, "the protective-stop distance (parameter)"),
    _f("refused_states", int, "states refused (malformed or off the graph)"),
    _f("accepted_goal", str, "the goal taken last, as sent, or null"),
    _f("last_refusal", dict, "`goal`, `reason`, `t` of the last goal refused, or null"),
    _f("separation", NUMBER, "separation of the states brought to one time (once every state arrived)"),
    _f("error", str, "why the mode's status could not be computed (instead of its fields)"),
    _f("cell", str, "cell of the configuration: `D12`...`D13` or `fin1`...`fin3`", _Y),
    _f("fin", bool, "true on a fin (both AGVs on the interior of one edge)", _Y),
    _f("r", NUMBER, "radius of the configuration on the disc D (null on fins)", _Y),
    _f("theta", NUMBER, "angle on the disc D (null on fins)", _Y),
    _f("Phi", NUMBER, "the field's Lyapunov function, null where undefined", _Y + ", single"),
    _f("symbol", str, "the symbol docked now, or null", _Y),
    _f("field_mode", int, "the field's held discrete mode, or null", _Y),
    _f("goal", (str, dict), "navigate: the goal `x=EDGE:DIST,y=EDGE:DIST`; single: `edge`, `dist` of the "
                            "current goal", "navigate, single"),
    _f("goal_distance", NUMBER, "product distance to the goal", "navigate"),
    _f("arrived", bool, "true once at the goal", "navigate"),
    _f("word", str, "the word realized now (canonical spelling), or null", _WORD),
    _f("pending_word", str, "a word whose field is being built, or null", _WORD),
    _f("goal_error", str, "why the last word's field failed to build, or null", _WORD),
    _f("block", list, "the block of edges being realized", "single"),
    _f("levels", list, "the levels of the block's partition (lists of edges)", "single"),
    _f("unreachable", list, "edges the block cannot reach", "single"),
    _f("state", list, "the hybrid state, or null before the first step", "single"),
    _f("level", int, "level of the current edge", "single"),
    _f("alpha", NUMBER, "the hybrid controller's alpha", "single"),
    _f("letters", int, "letters observed so far", "single"),
    _f("observed", list, "the last letters observed", "single"),
    _f("expected", list, "the last letters expected", "single"),
    _f("match", bool, "true while the observed letters are the expected ones", "single"),
))

EVENT = Payload("event", "supervisor", (
    _f("symbol", str, "the symbol entered, e.g. `(x1y2)`"),
    _f("index", int, "its index k (disc angle k pi/6)"),
    _f("t", NUMBER, "time since the supervisor started (s)"),
    _f("inferred", bool, "a double dock passed between two samples (inferred, not sampled)"),
    _f("n", int, "running count of events"),
))

VEHICLE_STATUS = Payload("vehicle_status", "vehicle", (
    _f("agv_id", str, "the vehicle"),
    _f("state", str, "`waiting`, `moving`, `protective_stop` or `inactive` (lifecycle: braking to rest, commands "
                     "ignored) (`control.stops.VehicleState`)"),
    _f("reason", str, "why, for people (null while moving freely)"),
    _f("stop_kind", str, "in a protective stop: `peer`, `command timeout`, `authority expired` or `halt` "
                         "(`control.stops.VehicleStop`); null otherwise"),
    _f("edge", str, "the edge it is on"),
    _f("position", NUMBER, "distance from the edge's tail"),
    _f("commands", int, "commands taken"),
    _f("refused", int, "malformed commands (dropped)"),
    _f("outdated", int, "duplicate and reordered commands (dropped)"),
    _f("expired", int, "authorities expired on arrival (dropped)"),
    _f("not_covering", int, "authorities that do not cover the vehicle (it brakes)"),
    _f("last_refusal", str, "why the last command was refused, or null"),
    _f("resumed", bool, "started from its state file"),
    _f("protective_stops", int, "protective stops so far"),
    _f("authority", dict, "the authority held: `limit`, `expiry`, `edges`; or null"),
    _f("peers", list, "the peers it watches"),
    _f("state_file_errors", int, "failed writes of the state file"),
    _f("lifecycle", str, "the managed node's lifecycle state: `inactive`, `active`, `finalized`..."),
    _f("commands_ignored", int, "commands that came while inactive (ignored)"),
    _f("cmd_rate_hz", NUMBER, "accepted commands per second over the last 5 s"),
    _f("cmd_latency_ms_p50", NUMBER, "median state-to-command latency over the last 5 s (ms), or null"),
    _f("cmd_latency_ms_p99", NUMBER, "99th percentile of that latency (ms), or null"),
))

SCHEDULER_STATUS = Payload("scheduler_status", "scheduler", (
    _f("current", dict, "the current job: `id`, `word`, `repetitions`, `done`, `letters_seen`; or null"),
    _f("pending", list, "the jobs waiting, each as `current`"),
    _f("finished", list, "the jobs completed, each as `current`"),
    _f("refused", int, "jobs refused so far"),
    _f("idle", bool, "the current job is complete and nothing is pending (its word stays the goal)"),
    _f("goal", str, "the word goal published last"),
    _f("last_refusal", dict, "`job`, `error` (the grammar's message), `suggestions` (close realizable words); "
                             "or null"),
    _f("last_event", str, "the docking symbol seen last"),
    _f("uptime", NUMBER, "seconds since the node started"),
    _f("supervisor_goal", str, "the goal the supervisor's echo says it took"),
    _f("goal_resends", int, "times the goal was sent again (the supervisor had not taken it)"),
    _f("lifecycle", str, "the managed node's lifecycle state: `inactive` (no goal sent, no event counted), "
                         "`active`..."),
))

GOAL_ECHO = Payload("goal_echo", "supervisor", (
    _f("mode", str, "the supervisor's mode"),
    _f("goal", str, "the goal taken last, as sent (the latest goal, for late joiners), or null"),
    _f("goals_accepted", int, "goals taken so far"),
    _f("refusals", int, "goals refused so far"),
    _f("last_refusal", dict, "`goal` (the input), `reason`, `t` of the last goal refused, or null"),
))

# The fleet (docs/ros.md, "The fleet over ROS 2"): dispatcher and traffic supervisor.
_ID = (str, int, float)

ORDER_REPLY = Payload("order_reply", "dispatcher", (
    _f("request_id", _ID, "the request's `request_id` (null for an order sent on /fleet/orders)"),
    _f("accepted", bool, "true if the order (or the cancel) was taken"),
    _f("order", _ID, "the order's id (as sent, for a refused one), or null"),
    _f("state", str, "the order's state once taken, or null"),
    _f("reason", str, "why it was refused, or the order's reason; or null"),
))

ORDER_STATUS = Payload("order_status", "dispatcher", (
    _f("counts", dict, "order state -> number of orders in it"),
    _f("refused", int, "orders refused so far"),
    _f("generated", int, "orders the stream generated so far"),
    _f("orders", list, "the latest orders: `id`, `pick`, `drop`, `state`, `agv`, `reason`, `history`"),
))

ASSIGNMENTS = Payload("assignments", "dispatcher", (
    _f("seq", int, "sequence number, raised on every change"),
    _f("agvs", dict, "AGV id -> `order`, `pick`, `drop`, `stage` (`to_pick` or `to_drop`), or null"),
))

PROGRESS = Payload("progress", "traffic", (
    _f("agv", str, "the AGV"),
    _f("order", str, "its order"),
    _f("event", str, "`arrived`, `picked` or `done`"),
    _f("stage", str, "the order's stage after the event"),
    _f("station", str, "the station it is at"),
    _f("t", NUMBER, "time since the fleet started (s)"),
))

FLEET_STATUS = Payload("fleet_status", "traffic", (
    _f("started", bool, "true once every AGV was docked at a station and the fleet method started"),
    _f("reason", str, "why it has not started, or null"),
    _f("steps", int, "control steps so far"),
    _f("step_errors", int, "control steps that raised (the AGVs then stop)"),
    _f("events", int, "progress events published"),
    _f("agvs", dict, "AGV id -> `order`, `stage`, `goal`, `station`, `dwelling`, `last_seen`, and once a state "
                     "came `edge`, `position`, `velocity`, `state_age`"),
    _f("control_rate_hz", NUMBER, "control steps per second"),
    _f("step_ms_p50", NUMBER, "median control step time (ms), or null"),
    _f("step_ms_p99", NUMBER, "99th percentile of the step time (ms), or null"),
    _f("state_to_command_ms_p50", NUMBER, "median time from a state's arrival to its command (ms), or null"),
    _f("state_to_command_ms_p99", NUMBER, "99th percentile of that time (ms), or null"),
    _f("method", dict, "the fleet method's counters (empty before the start)"),
    _f("region", int, "regions only: this supervisor's region"),
    _f("regions", int, "regions only: the number of regions"),
    _f("owned", dict, "regions only: AGV id -> epoch of the AGVs this region owns"),
    _f("commanding", list, "regions only: the AGVs it commands now"),
    _f("offering", dict, "regions only: AGV id -> hand-over offered (target region, epoch)"),
    _f("releasing", dict, "regions only: AGV id -> hand-over being released (target region, epoch)"),
    _f("handovers_in", int, "regions only: AGVs taken over so far"),
    _f("handovers_out", int, "regions only: AGVs handed over so far"),
    _f("resumed", bool, "regions only: started from its state file"),
    _f("handover_dropped", int, "regions only: hand-over messages dropped (malformed or not addressed here)"),
    _f("handover_refused", int, "regions only: hand-over messages refused"),
    _f("replicas_sent", int, "regions only: controller replicas sent to a resuming region"),
    _f("node", str, "regions only: the node's name"),
    _f("lifecycle", str, "the managed node's lifecycle state: `inactive` (standstill authorities only), "
                         "`active`..."),
))

HANDOVER = Payload("handover", "traffic", (
    _f("kind", str, "`offer`, `accept`, `release`, `ack` or `abort`"),
    _f("agv", str, "the AGV handed over"),
    _f("epoch", int, "the ownership epoch the message is about"),
    _f("sender", str, "the sending region, `rK`"),
    _f("to", str, "the region it is addressed to, `rJ`"),
    _f("t", NUMBER, "for a release: the time of the sender's last command to the AGV"),
))

REPLICA_REQUEST = Payload("replica_request", "traffic", (
    _f("from", str, "the resuming region asking for a replica of the controller, `rK`"),
))

REPLICA = Payload("replica", "traffic", (
    _f("to", str, "the region that asked, `rK`"),
    _f("from", str, "the running region that answers, `rJ`"),
    _f("data", str, "the controller's replica as JSON text (`LiveFleet.snapshot`, `fleet/replica.py`: typed arrays, every field checked before use)"),
))

# The values of a diagnostic status (`/diagnostics`), before they become strings (`n/a` for null;
# `nodes.common.diagnostic_values`). A vehicle's values are its `VEHICLE_STATUS`.
SUPERVISOR_DIAGNOSTICS = Payload("supervisor_diagnostics", "supervisor", (
    _f("mode", str, "the supervisor's mode"),
    _f("stops", int, "protective stops so far"),
    _f("events", int, "docking events so far"),
    _f("scale", NUMBER, "common factor of the commanded speeds"),
    _f("min_separation", NUMBER, "the protective-stop distance (parameter)"),
    _f("min_separation_seen", NUMBER, "least separation of the states received, each judged at its stamp; null before one"),
    _f("control_steps", int, "control steps so far"),
    _f("step_latency_ms_p50", NUMBER, "median time from a state's receipt to its command's publication (ms), or null"),
    _f("step_latency_ms_p99", NUMBER, "99th percentile of that time (ms), or null"),
    _f("state_age_<id>", str, "age (s) of AGV <id>'s latest state by its stamp, `never` before one"),
    _f("state_arrival_age_<id>", str, "seconds since AGV <id>'s latest state arrived, `never` before one"),
    _f("refused_states", int, "states refused (malformed or off the graph)"),
    _f("goal_error", str, "why the last word's field failed to build (only after a failure)"),
    _f("goal", str, "modes with a goal: the goal taken last, or null"),
    _f("goal_refusals", int, "modes with a goal: goals refused so far"),
    _f("last_refusal", str, "modes with a goal: `'INPUT' at t=T: REASON` of the last refusal, or null"),
))

# The dispatcher's: how many orders are in each state, and the refused. The states are
# `control.dispatch.ORDER_STATES` (not imported: this module stays light for every node;
# test_control_payloads checks they agree).
_ORDER_STATES = ("queued", "assigned", "picking", "carrying", "done", "failed")
DISPATCHER_DIAGNOSTICS = Payload("dispatcher_diagnostics", "dispatcher", tuple(
    _f(state, int, f"orders {state} now") for state in _ORDER_STATES) + (
    _f("refused", int, "orders refused so far"),
    _f("lifecycle", str, "the managed node's lifecycle state: `inactive` (assigning none), `active`, ..."),
))

# The traffic node's: the flat fields of its `fleet_status` (every one but the objects and arrays).
TRAFFIC_DIAGNOSTICS = Payload("traffic_diagnostics", "traffic", tuple(
    f for f in FLEET_STATUS.fields if not set(f.types) & {dict, list}))

#: name -> payload.
PAYLOADS = {p.name: p for p in (CSPACE, EVENT, VEHICLE_STATUS, SCHEDULER_STATUS, GOAL_ECHO, ORDER_REPLY,
                                ORDER_STATUS, ASSIGNMENTS, PROGRESS, FLEET_STATUS, HANDOVER, REPLICA_REQUEST,
                                REPLICA, SUPERVISOR_DIAGNOSTICS, DISPATCHER_DIAGNOSTICS, TRAFFIC_DIAGNOSTICS)}


def event_symbol(event: dict):
    """The docking symbol of an ``event`` payload: its index where the index and the name agree
    (the supervisor's detector sends both), else the name as sent (a hand-written event, or one
    that is not a docking symbol: mode single's goal visits), for `grammar.symbols.symbol_index`.

    The index is taken by a lookup of its name, not by parsing the name back.
    """
    from agv_graph_control.grammar.symbols import SYMBOLS

    k, name = event.get(EVENT.key("index")), event.get(EVENT.key("symbol"))
    if isinstance(k, int) and not isinstance(k, bool) and 0 <= k < len(SYMBOLS) and SYMBOLS[k] == name:
        return k
    return name


def markdown_table(payload: Payload) -> str:
    """The docs table of ``payload`` (docs/ros.md holds it between ``<!-- payload: NAME -->`` markers)."""
    with_modes = any(f.modes for f in payload.fields)
    head = "| field | type | meaning |" + (" modes |" if with_modes else "")
    rule = "|---|---|---|" + ("---|" if with_modes else "")
    rows = []
    for f in payload.fields:
        row = f"| `{f.name}` | {f.type_text} | {f.meaning} |"
        if with_modes:
            row += f" {f.modes or 'all'} |"
        rows.append(row)
    return "\n".join([head, rule, *rows])
