"""Topic names and QoS of the ROS system: the contract of docs/ros.md (pure Python).

QoS names used here: ``sensor`` (best effort, volatile, keep last 5; the monitors read it
with ``sensor_record``, keep last 250), ``command``
(reliable, volatile, keep last 1; the vehicle subscribes with ``command_queue``, keep
last 100, so that a flood of bad commands cannot push out a good one), ``event`` (reliable, transient local, keep
last 100), ``latched`` (reliable, transient local, keep last 1), ``diagnostics``
(reliable, volatile, keep last 10: what diagnostic_aggregator and rqt expect), ``input``
(reliable, volatile, keep last 10: the user inputs, so that a plain ``ros2 topic pub``, which
publishes volatile, matches; a transient-local publisher matches it too).

The names below are those in the root namespace. The nodes create every ``/agv/...`` topic
under its relative name (`relative`), so that a node namespace (``agv run --namespace NS``,
``-r __ns:=/NS``) puts it under ``/NS/agv/...``; ``/diagnostics`` stays absolute (the
convention of diagnostic_aggregator), its statuses named after the node's namespace.
"""

from __future__ import annotations

import re

#: Valid AGV ids: they become topic name tokens.
AGV_ID_PATTERN = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")

CSPACE = "/agv/cspace"
EVENTS = "/agv/events"
MARKERS = "/agv/markers"
DIAGNOSTICS = "/diagnostics"
NAV_GOAL = "/agv/nav_goal"
PATTERN = "/agv/pattern"
# The scheduler node.
WORD_GOAL = "/agv/word_goal"
SCHEDULER_JOBS = "/agv/scheduler/jobs"
SCHEDULER_STATUS = "/agv/scheduler/status"
# The supervisor's goal echo: the goal it accepted last and its last refusal (latched).
SUPERVISOR_GOAL = "/agv/supervisor/goal"


def relative(name: str) -> str:
    """The name a node creates a topic under: ``/agv/...`` relative (a namespace applies), others as given."""
    return name[1:] if name.startswith("/agv/") else name


#: The topic of each kind of run-time goal (`agv_graph_control.control.controller.GoalKind`).
GOAL_TOPICS = {"navigation": NAV_GOAL, "word": WORD_GOAL, "block": PATTERN}


def goal_topic(kind) -> str | None:
    """The topic (std_msgs/String, latched) a controller's goal ``kind`` arrives on; None for none."""
    return None if kind is None else GOAL_TOPICS[getattr(kind, "value", kind)]


def state_topic(agv_id: str) -> str:
    """The vehicle's state: ``/agv/<id>/state``."""
    return f"/agv/{agv_id}/state"


def command_topic(agv_id: str) -> str:
    """The vehicle's command: ``/agv/<id>/cmd``."""
    return f"/agv/{agv_id}/cmd"


def displace_topic(agv_id: str) -> str:
    """Perturbations of the vehicle (tests and demos): ``/agv/<id>/displace``."""
    return f"/agv/{agv_id}/displace"


def status_topic(agv_id: str) -> str:
    """The vehicle's status (JSON): ``/agv/<id>/status``."""
    return f"/agv/{agv_id}/status"


def check_agv_id(agv_id: str) -> str:
    """Return ``agv_id`` if it can name topics; ValueError saying what is allowed otherwise."""
    if not AGV_ID_PATTERN.match(str(agv_id)):
        raise ValueError(f"agv_id {agv_id!r}: must start with a letter and contain only letters, "
                         "digits and '_' (it becomes part of the topic /agv/<id>/state)")
    return str(agv_id)


def check_agv_ids(agv_ids) -> list[str]:
    """The ids, each checked by `check_agv_id`; ValueError if one is bad or two are the same."""
    ids = [check_agv_id(i) for i in agv_ids]
    if len(set(ids)) != len(ids):
        raise ValueError(f"{ids}: give distinct ids")
    return ids


#: (topic, type, QoS name, publisher, meaning): the table of docs/ros.md.
TOPIC_TABLE = (
    ("/agv/<id>/state", "sensor_msgs/msg/JointState", "sensor (the monitors read it with sensor_record)", "vehicle",
     "position of AGV <id>: name=[edge], position=[distance from the edge's tail], "
     "velocity=[signed speed, + towards the head], effort=[stamp (s) of the movement authority "
     "it holds, 0 for none]; header.stamp = when it was there; at rate_hz"),
    ("/agv/<id>/cmd", "sensor_msgs/msg/JointState", "command (vehicle: command_queue)", "supervisor",
     "motion and movement authority for AGV <id>: name=[edge] or [edge, next edge] (the route), "
     "velocity=[signed speed per route edge], position=[from, to per route edge: the route runs "
     "along name[k] from position[2k] to position[2k+1], the last 'to' is the limit], "
     "effort=[validity s]; header.stamp = stamp of the state it answers, expiry = stamp + validity; "
     "one per received state"),
    ("/agv/<id>/displace", "sensor_msgs/msg/JointState", "command", "user",
     "perturbation (tests, demos): the vehicle jumps to name=[edge], position=[distance from the "
     "edge's tail] and waits for the next command; refused with a warning if not on the graph"),
    ("/agv/<id>/status", "std_msgs/msg/String", "latched", "vehicle",
     "JSON: moving / waiting / protective_stop, reason, counts of commands taken, refused, "
     "outdated, expired and not covering the vehicle, the authority held, the peers watched"),
    (CSPACE, "std_msgs/msg/String", "latched", "supervisor",
     "JSON: configuration-space state (cell or fin, r, theta, Phi, separation, symbol), "
     "positions, protective stop reason and count; at cspace_rate_hz and on every stop/resume"),
    (EVENTS, "std_msgs/msg/String", "event", "supervisor",
     "JSON per docking event: symbol entered, its index k, time t (s since start), inferred"),
    (MARKERS, "visualization_msgs/msg/MarkerArray", "latched", "supervisor",
     "the graph (edges, vertices) and the AGVs for RViz, frame 'map'"),
    (DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", "diagnostics", "supervisor, vehicle",
     "standard diagnostics, 1 Hz: stops, separation, state ages, refused commands"),
    (NAV_GOAL, "std_msgs/msg/String", "input", "user",
     "goal of mode navigate, 'x=EDGE:DIST,y=EDGE:DIST'"),
    (PATTERN, "std_msgs/msg/String", "input", "user", "block of mode single, e.g. 'a,b,c'"),
    (WORD_GOAL, "std_msgs/msg/String", "input (scheduler publishes latched)", "scheduler, user",
     "word goal of modes pattern and blocking_zones, e.g. '(x1)(y2)(x3y2)'"),
    (SUPERVISOR_GOAL, "std_msgs/msg/String", "latched", "supervisor",
     "JSON: goal (the goal accepted last, or null), goals_accepted, refusals, last_refusal "
     "({goal, reason, t} or null); on start and on every goal received"),
    (SCHEDULER_JOBS, "std_msgs/msg/String", "input", "user",
     "jobs: 'WORD', 'WORD*N', 'N*WORD' or JSON {\"word\": ..., \"repetitions\": N}"),
    (SCHEDULER_STATUS, "std_msgs/msg/String", "latched", "scheduler",
     "JSON: current, pending and finished jobs, refusals with the grammar's message, idle"),
)

# The fleet (docs/ros.md, "The fleet"): traffic supervisor, dispatcher, orders.
FLEET_ORDERS = "/fleet/orders"
FLEET_ORDER_REQUEST = "/fleet/order_request"
FLEET_ORDER_REPLY = "/fleet/order_reply"
FLEET_ORDER_STATUS = "/fleet/order_status"
FLEET_ASSIGNMENTS = "/fleet/assignments"
FLEET_PROGRESS = "/fleet/progress"
FLEET_STATUS = "/fleet/status"
FLEET_REPORT_SERVICE = "/fleet/report"

#: (topic, type, QoS name, publisher, meaning) of the fleet: the table of docs/ros.md.
FLEET_TOPIC_TABLE = (
    (FLEET_ORDERS, "std_msgs/msg/String", "command (subscriber: volatile, reliable)", "user",
     "JSON order {\"pick\": STATION, \"drop\": STATION, \"id\": optional}, a list of them, or "
     "{\"cancel\": ID}; the answer goes to /fleet/order_reply"),
    (FLEET_ORDER_REQUEST, "std_msgs/msg/String", "command", "user",
     "the request half of the order service: the same JSON with a \"request_id\""),
    (FLEET_ORDER_REPLY, "std_msgs/msg/String", "event", "dispatcher",
     "JSON {\"request_id\", \"accepted\", \"order\", \"state\", \"reason\"} per order received"),
    (FLEET_ORDER_STATUS, "std_msgs/msg/String", "latched", "dispatcher",
     "JSON: counts per state and the latest orders with state, AGV, reason and history"),
    (FLEET_ASSIGNMENTS, "std_msgs/msg/String", "latched", "dispatcher",
     "JSON {\"seq\", \"agvs\": {id: {order, pick, drop, stage} or null}}"),
    (FLEET_PROGRESS, "std_msgs/msg/String", "event", "traffic",
     "JSON per order event: agv, order, event (arrived, picked, done), stage, station, t"),
    (FLEET_STATUS, "std_msgs/msg/String", "latched", "traffic",
     "JSON at 2 Hz: started, per AGV (order, stage, goal, station, edge, position, state_age), "
     "control loop rate, step and state-to-command latency percentiles"),
    (FLEET_REPORT_SERVICE, "std_srvs/srv/Trigger", "service", "dispatcher",
     "the queue as JSON in the response's message"),
    ("/fleet/markers", "visualization_msgs/msg/MarkerArray", "latched", "traffic",
     "2 Hz, frame 'map': layout, stations, junction regions, AGVs coloured by their order's stage, "
     "their movement authorities and lines to their goals"),
    ("/fleet/handover", "std_msgs/msg/String", "handover", "traffic (regions)",
     "JSON {kind: offer/accept/release/ack/abort, agv, epoch, sender, to, t} between region supervisors"),
    ("/fleet/replica_request", "std_msgs/msg/String", "handover", "traffic (regions)",
     "JSON {from}: a resuming region asks for a replica of the fleet controller"),
    ("/fleet/replica", "std_msgs/msg/String", "handover", "traffic (regions)",
     "JSON {to, from, data}: data the controller's replica, JSON text of fleet.replica (validated, never a pickle)"),
    ("/fleet/decisions", "std_msgs/msg/String", "handover", "traffic (regions)",
     "JSON {from, t, decisions: {legs, waiting, junctions}} at 2 Hz: the replica's decisions, compared by the others"),
)
FLEET_MARKERS = "/fleet/markers"
#: Between the region supervisors (``traffic`` with regions > 1): the hand-over messages (JSON,
#: `agv_graph_control.control.region_control.encode`), a restarted region's request for a replica
#: of the fleet controller and the answers (docs/ros.md, "Regions").
FLEET_HANDOVER = "/fleet/handover"
FLEET_REPLICA_REQUEST = "/fleet/replica_request"
FLEET_REPLICA = "/fleet/replica"
#: Each region's decisions (`fleet.replica.decisions`), 2 Hz, compared by the others.
FLEET_DECISIONS = "/fleet/decisions"
