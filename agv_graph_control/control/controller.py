"""The supervisor's controller interface: what every mode implements (pure Python, no rclpy).

The supervisor's loop knows only `Controller`: positions (and the velocities reported with
them) in, one `Motion` per AGV out
(`ControlOutput`). A controller names the kind of goal it takes at run time (`GoalKind`);
the ROS side (`agv_graph_control.nodes.topics.goal_topic`) maps the kind to a topic.
"""

from __future__ import annotations

import enum
from abc import ABC, abstractmethod
from dataclasses import dataclass


class GoalKind(str, enum.Enum):
    """The goals a controller accepts at run time (each has one topic, docs/ros.md)."""

    #: Two goal positions, ``"x=e1:0.6,y=e3:0.3"`` (mode ``navigate``).
    NAVIGATION = "navigation"
    #: A word, ``"(x1)(y2)"`` (modes ``pattern``, ``blocking_zones``).
    WORD = "word"
    #: A block of edges, ``"a,b,c"`` (mode ``single``).
    BLOCK = "block"


class ModeError(ValueError):
    """A mode, its goal or its graph is unusable; the message says what would be right."""


@dataclass
class ControlOutput:
    """What a controller returns for one control step.

    Attributes
    ----------
    motions : list of Motion
        One per AGV, in ``agv_ids`` order, unscaled (the supervisor scales them).
    events : list of DockingEvent
        Grammar symbols entered since the previous step.
    separation : float
        Smallest along-graph distance between two AGVs at the step's positions.
    separation_rate : float or None
        d(separation)/dt under ``motions`` (None where the controller cannot say).
    waiting : str or None
        Why the controller cannot command yet (its goal is missing or being built): the
        supervisor then sends zero commands and reports ``StopKind.WAITING_FOR_GOAL``, not a
        protective stop. None when ``motions`` are to be run.
    """

    motions: list
    events: list
    separation: float
    separation_rate: float | None = None
    waiting: str | None = None


class Controller(ABC):
    """Interface of a supervisor mode (see the module docstring)."""

    #: Number of AGVs the mode controls, None for any.
    n_agvs: int | None = None
    #: The kind of goal `set_goal` takes at run time, None for none (``nodes/topics`` maps it to
    #: the topic the supervisor forwards to `set_goal`: the core names no topic).
    goal_kind: GoalKind | None = None

    @abstractmethod
    def step(self, t: float, positions, velocities=None) -> ControlOutput:
        """Motions for the AGVs at ``positions`` (list of (edge, dist)) at time ``t``.

        ``velocities`` are the velocities the AGVs reported with those positions (their stamped
        states), in ``positions`` order: signed along each AGV's edge, positive towards its head,
        edge lengths per unit of ``t``; None where the caller has none. A controller that predicts
        (mode ``pattern``'s predictive commands) uses them so that a vehicle that stands is not
        predicted to move on; the others ignore them.
        """

    @abstractmethod
    def separation(self, positions) -> float:
        """Smallest along-graph distance between two AGVs."""

    def status(self, positions) -> dict:
        """Configuration-space state for the ``/agv/cspace`` topic (JSON-serializable)."""
        return {}

    def parse_goal(self, text: str):
        """The goal of ``text`` in the form `set_goal` takes, parsed once at the boundary.

        The text itself by default; a word mode returns a parsed
        `~agv_graph_control.grammar.words.Word`. Raises `ModeError` if it is malformed.
        """
        return text

    def set_goal(self, text: str) -> None:
        """Accept a goal (mode-specific text, or what `parse_goal` made of it); raise `ModeError` if it is malformed."""
        raise ModeError(f"mode {type(self).__name__} takes no goal")
