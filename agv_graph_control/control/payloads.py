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


#: JSON type names (as the docs tables name them) -> the Python types of `Field.types`.
_TYPES = {"string": (str,), "integer": (int,), "number": NUMBER, "boolean": (bool,), "array": (list,),
          "object": (dict,)}
#: Abbreviations of the ``modes`` column: the Y-graph modes and the word modes.
_MODES = {"Y": "circulating, navigate, pattern, blocking_zones", "WORD": "pattern, blocking_zones"}


def _table(text: str) -> tuple:
    """The fields of a payload from its table, one field a line: ``name | type | meaning``, and for
    ``cspace`` ``| modes`` (the supervisor modes that publish it; ``Y``, ``WORD`` as in `_MODES`).

    A type is a JSON type name of `_TYPES`, or several joined by `` or ``. The docs tables
    (`markdown_table`) are generated back from these fields.
    """
    fields = []
    for line in text.strip("\n").splitlines():
        parts = [p.strip() for p in line.split(" | ")]
        if len(parts) not in (3, 4):
            raise ValueError(f"payload table row {line!r}: use 'name | type | meaning [| modes]'")
        name, types, meaning = parts[:3]
        modes = ", ".join(_MODES.get(m.strip(), m.strip()) for m in parts[3].split(",")) if len(parts) == 4 else ""
        fields.append(Field(name, sum((_TYPES[t] for t in types.split(" or ")), ()), meaning, modes))
    return tuple(fields)


CSPACE = Payload("cspace", "supervisor", _table("""
t                   | number           | time since the supervisor started (s)
mode                | string           | the supervisor's mode
agv_ids             | array            | the AGVs it controls
positions           | object           | id -> [edge, distance] of each AGV's latest state (null before the first)
stop                | string           | why the mode is not running (a protective stop or waiting), null while running
stop_kind           | string           | the stop's `control.stops.StopKind` value, null while running
stops               | integer          | protective stops so far
events              | integer          | docking events so far
last_symbol         | string           | the symbol docked last, null before the first event
scale               | number           | common factor of the commanded speeds: time_scale, lowered so that no AGV exceeds max_speed
min_separation_seen | number           | least separation of the states received, each judged at its stamp; null before one could be judged
min_separation      | number           | the protective-stop distance (parameter)
refused_states      | integer          | states refused (malformed or off the graph)
accepted_goal       | string           | the goal taken last, as sent, or null
last_refusal        | object           | `goal`, `reason`, `t` of the last goal refused, or null
separation          | number           | separation of the states brought to one time (once every state arrived)
error               | string           | why the mode's status could not be computed (instead of its fields)
cell                | string           | cell of the configuration: `D12`...`D13` or `fin1`...`fin3` | Y
fin                 | boolean          | true on a fin (both AGVs on the interior of one edge) | Y
r                   | number           | radius of the configuration on the disc D (null on fins) | Y
theta               | number           | angle on the disc D (null on fins) | Y
Phi                 | number           | the field's Lyapunov function, null where undefined | Y, single
symbol              | string           | the symbol docked now, or null | Y
field_mode          | integer          | the field's held discrete mode, or null | Y
goal                | string or object | navigate: the goal `x=EDGE:DIST,y=EDGE:DIST`; single: `edge`, `dist` of the current goal | navigate, single
goal_distance       | number           | product distance to the goal | navigate
arrived             | boolean          | true once at the goal | navigate
word                | string           | the word realized now (canonical spelling), or null | WORD
pending_word        | string           | a word whose field is being built, or null | WORD
goal_error          | string           | why the last word's field failed to build, or null | WORD
block               | array            | the block of edges being realized | single
levels              | array            | the levels of the block's partition (lists of edges) | single
unreachable         | array            | edges the block cannot reach | single
state               | array            | the hybrid state, or null before the first step | single
level               | integer          | level of the current edge | single
alpha               | number           | the hybrid controller's alpha | single
letters             | integer          | letters observed so far | single
observed            | array            | the last letters observed | single
expected            | array            | the last letters expected | single
match               | boolean          | true while the observed letters are the expected ones | single
"""))

EVENT = Payload("event", "supervisor", _table("""
symbol   | string  | the symbol entered, e.g. `(x1y2)`
index    | integer | its index k (disc angle k pi/6)
t        | number  | time since the supervisor started (s)
inferred | boolean | a double dock passed between two samples (inferred, not sampled)
n        | integer | running count of events
"""))

VEHICLE_STATUS = Payload("vehicle_status", "vehicle", _table("""
agv_id             | string  | the vehicle
state              | string  | `waiting` (no authority that covers it, or held at rest by its authority for 0.5 s), `moving`, `protective_stop` or `inactive` (lifecycle: braking to rest, commands ignored) (`control.stops.VehicleState`)
reason             | string  | why, for people (null while moving freely)
stop_kind          | string  | in a protective stop: `peer`, `command timeout`, `authority expired` or `halt` (`control.stops.VehicleStop`); null otherwise
edge               | string  | the edge it is on
position           | number  | distance from the edge's tail
commands           | integer | commands taken
refused            | integer | malformed commands (dropped)
outdated           | integer | duplicate and reordered commands (dropped)
expired            | integer | authorities expired on arrival (dropped)
not_covering       | integer | authorities that do not cover the vehicle (it brakes)
last_refusal       | string  | why the last command was refused, or null
resumed            | boolean | started from its state file
protective_stops   | integer | protective stops so far (braking to rest before the node exits, `stop_kind` `halt`, is not counted)
authority          | object  | the authority held: `limit`, `expiry`, `edges`; or null
peers              | array   | the peers it watches
state_file_errors  | integer | failed writes of the state file
lifecycle          | string  | the managed node's lifecycle state: `inactive`, `active`, `finalized`...
commands_ignored   | integer | commands that came while inactive (ignored)
cmd_rate_hz        | number  | accepted commands per second over the last 5 s
cmd_latency_ms_p50 | number  | median state-to-command latency over the last 5 s (ms), or null
cmd_latency_ms_p99 | number  | 99th percentile of that latency (ms), or null
realtime           | string  | its process's scheduling: `fifo 40`, `other`, or `other (fifo 40 refused: WHY)` (parameter `realtime_priority`, docs/ros.md "Real-time scheduling")
"""))

SCHEDULER_STATUS = Payload("scheduler_status", "scheduler", _table("""
current         | object  | the current job: `id`, `word`, `repetitions`, `done`, `letters_seen`; or null
pending         | array   | the jobs waiting, each as `current`
finished        | array   | the jobs completed, each as `current`
refused         | integer | jobs refused so far
idle            | boolean | the current job is complete and nothing is pending (its word stays the goal)
goal            | string  | the word goal published last
last_refusal    | object  | `job`, `error` (the grammar's message), `suggestions` (close realizable words); or null
last_event      | string  | the docking symbol seen last
refused_events  | integer | docking events ignored so far: malformed (not a JSON object, a `symbol` that is not a string) or not one of the twelve symbols
uptime          | number  | seconds since the node started
supervisor_goal | string  | the goal the supervisor's echo says it took
goal_resends    | integer | times the goal was sent again (the supervisor had not taken it)
lifecycle       | string  | the managed node's lifecycle state: `inactive` (no goal sent, no event counted), `active`...
"""))

GOAL_ECHO = Payload("goal_echo", "supervisor", _table("""
mode           | string  | the supervisor's mode
goal           | string  | the goal taken last, as sent (the latest goal, for late joiners), or null
goals_accepted | integer | goals taken so far
refusals       | integer | goals refused so far
last_refusal   | object  | `goal` (the input), `reason`, `t` of the last goal refused, or null
"""))

# The fleet (docs/ros.md, "The fleet over ROS 2"): dispatcher and traffic supervisor.

ORDER_REPLY = Payload("order_reply", "dispatcher", _table("""
request_id | string or number | the request's `request_id` (null for an order sent on /fleet/orders)
accepted   | boolean          | true if the order (or the cancel) was taken
order      | string or number | the order's id (as sent, for a refused one), or null
state      | string           | the order's state once taken, or null
reason     | string           | why it was refused, or the order's reason; or null
"""))

ORDER_STATUS = Payload("order_status", "dispatcher", _table("""
counts    | object  | order state -> number of orders in it (`done`, `failed`: every one so far, the forgotten ones too)
refused   | integer | orders refused so far
generated | integer | orders the stream generated so far
forgotten | object  | `done`, `failed` -> finished orders no longer kept (the oldest beyond parameter `keep_finished`)
orders    | array   | the latest orders: `id`, `pick`, `drop`, `state`, `agv`, `reason`, `history`
"""))

ASSIGNMENTS = Payload("assignments", "dispatcher", _table("""
seq  | integer | sequence number, raised on every change
agvs | object  | AGV id -> `order`, `pick`, `drop`, `stage` (`to_pick` or `to_drop`), or null
"""))

PROGRESS = Payload("progress", "traffic", _table("""
agv     | string | the AGV
order   | string | its order
event   | string | `arrived`, `picked` or `done`
stage   | string | the order's stage after the event
station | string | the station it is at
t       | number | time since the fleet started (s)
"""))

FLEET_STATUS = Payload("fleet_status", "traffic", _table("""
started                 | boolean | true once every AGV was docked at a station and the fleet method started
reason                  | string  | why it has not started, or null
steps                   | integer | control steps so far
step_errors             | integer | control steps that raised (the AGVs then stop)
conflict                | string  | why every AGV is held now: two writers publish an AGV's state topic (a forged or a duplicated vehicle), or null
events                  | integer | progress events published
agvs                    | object  | AGV id -> `order`, `stage`, `goal`, `station`, `dwelling`, `last_seen`, and once a state came `edge`, `position`, `velocity`, `state_age`
control_rate_hz         | number  | control steps per second
step_ms_p50             | number  | median control step time (ms), or null
step_ms_p99             | number  | 99th percentile of the step time (ms), or null
state_to_command_ms_p50 | number  | median time from a state's arrival to its command (ms), or null
state_to_command_ms_p99 | number  | 99th percentile of that time (ms), or null
method                  | object  | the fleet method's counters (empty before the start)
service                 | object  | while AGVs are out of service (the field method routes around them): `held` (stations an AGV out of service holds), `groups` (station -> label: an AGV docked at a station serves an order whose pick and drop have its label) and `waiting` (docked AGVs whose leg cannot be served until those AGVs are back); null otherwise
region                  | integer | regions only: this supervisor's region
regions                 | integer | regions only: the number of regions
owned                   | object  | regions only: AGV id -> epoch of the AGVs this region owns
commanding              | array   | regions only: the AGVs it commands now
stamp                   | number  | regions only: the time (s, the supervisor's clock) at which this status was made
commanding_since        | object  | regions only: AGV id -> since when (s) it commands it without a break, for every AGV in `commanding`
unowned_since           | object  | regions only: AGV id -> since when (s) it has not owned it, for every AGV not in `owned`
offering                | object  | regions only: AGV id -> hand-over offered (target region, epoch)
releasing               | object  | regions only: AGV id -> hand-over being released (target region, epoch)
handovers_in            | integer | regions only: AGVs taken over so far
handovers_out           | integer | regions only: AGVs handed over so far
resumed                 | boolean | regions only: started from its state file
joined                  | boolean | regions only: started by joining a fleet other regions had started (it took the AGVs in its region that no region owned)
epochs                  | object  | regions only: AGV id -> the highest epoch this region has held or offered it at (a joining region takes an AGV above every one reported)
handover_dropped        | integer | regions only: hand-over messages dropped (malformed or not addressed here)
handover_refused        | integer | regions only: hand-over messages refused
replicas_sent           | integer | regions only: controller replicas sent to a resuming region
replica_requests_ignored | integer | regions only: replica requests not answered (not from another region of the partition, or within 0.25 s of the last answer to it)
node                    | string  | regions only: the node's name
lifecycle               | string           | the managed node's lifecycle state: `inactive` (standstill authorities only), `active`...
realtime                | string  | its process's scheduling: `fifo 40`, `other`, or `other (fifo 40 refused: WHY)` (parameter `realtime_priority`)
"""))

HANDOVER = Payload("handover", "traffic", _table("""
kind   | string  | `offer`, `accept`, `release`, `ack` or `abort`
agv    | string  | the AGV handed over
epoch  | integer | the ownership epoch the message is about
sender | string  | the sending region, `rK`
to     | string  | the region it is addressed to, `rJ`
t      | number  | for a release: the time of the sender's last command to the AGV
"""))

REPLICA_REQUEST = Payload("replica_request", "traffic", _table("""
from | string | the resuming region asking for a replica of the controller, `rK`
"""))

REPLICA = Payload("replica", "traffic", _table("""
to   | string | the region that asked, `rK`
from | string | the running region that answers, `rJ`
data | string | the controller's replica as JSON text (`LiveFleet.snapshot`, `fleet/replica.py`: typed arrays, every field checked before use)
"""))

# The values of a diagnostic status (`/diagnostics`), before they become strings (`n/a` for null;
# `nodes.common.diagnostic_values`). A vehicle's values are its `VEHICLE_STATUS`.
SUPERVISOR_DIAGNOSTICS = Payload("supervisor_diagnostics", "supervisor", _table("""
mode                   | string  | the supervisor's mode
stops                  | integer | protective stops so far
events                 | integer | docking events so far
scale                  | number  | common factor of the commanded speeds
min_separation         | number  | the protective-stop distance (parameter)
min_separation_seen    | number  | least separation of the states received, each judged at its stamp; null before one
control_steps          | integer | control steps so far
step_latency_ms_p50    | number  | median time from a state's receipt to its command's publication (ms), or null
step_latency_ms_p99    | number  | 99th percentile of that time (ms), or null
state_age_<id>         | string  | age (s) of AGV <id>'s latest state by its stamp, `never` before one
state_arrival_age_<id> | string  | seconds since AGV <id>'s latest state arrived, `never` before one
refused_states         | integer | states refused (malformed or off the graph)
goal_error             | string  | why the last word's field failed to build (only after a failure)
goal                   | string  | modes with a goal: the goal taken last, or null
goal_refusals          | integer | modes with a goal: goals refused so far
last_refusal           | string  | modes with a goal: `'INPUT' at t=T: REASON` of the last refusal, or null
realtime               | string  | its process's scheduling: `fifo 40`, `other`, or `other (fifo 40 refused: WHY)` (parameter `realtime_priority`)
"""))

# The dispatcher's: how many orders are in each state, and the refused. The states are
# `control.dispatch.ORDER_STATES` (not imported: this module stays light for every node;
# test_control_payloads checks they agree).
_ORDER_STATES = ("queued", "assigned", "picking", "carrying", "done", "failed")
DISPATCHER_DIAGNOSTICS = Payload("dispatcher_diagnostics", "dispatcher", tuple(
    Field(state, (int,), f"orders {state} so far" if state in ("done", "failed") else f"orders {state} now")
    for state in _ORDER_STATES) + _table("""
refused | integer | orders refused so far
lifecycle | string  | the managed node's lifecycle state: `inactive` (assigning none), `active`, ...
"""))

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
