"""Topic names and QoS of the ROS system: the contract of docs/ros.md (pure Python).

QoS names used here: ``sensor`` (best effort, volatile, keep last 5), ``command``
(reliable, volatile, keep last 1; the vehicle subscribes with ``command_queue``, keep
last 100, so that a flood of bad commands cannot push out a good one), ``event`` (reliable, transient local, keep
last 100), ``latched`` (reliable, transient local, keep last 1), ``diagnostics``
(reliable, volatile, keep last 10: what diagnostic_aggregator and rqt expect).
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
