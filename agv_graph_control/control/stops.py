"""Why the supervisor is not running its mode: typed stop kinds (pure Python, no rclpy).

The supervisor publishes its stop on ``/agv/cspace`` as ``stop`` (the reason, for people)
and ``stop_kind`` (a `StopKind` value, for programs): the monitor, the probe and the
diagnostics tell waiting from a protective stop by the kind, not by the reason's wording.
"""

from __future__ import annotations

import enum


class StopKind(str, enum.Enum):
    """The kinds of stop of the supervisor (the value is what ``stop_kind`` carries)."""

    #: Not every vehicle's state has arrived yet: zero commands, not a protective stop.
    WAITING = "waiting"
    #: The mode waits for its goal (a word not given or still being built): zero commands.
    WAITING_FOR_GOAL = "waiting for goal"
    #: A vehicle's state is older than ``state_timeout`` (stamp or arrival): protective stop.
    STALE = "stale"
    #: Two AGVs closer than ``min_separation`` (a displacement): the AGVs are moved apart.
    SEPARATION = "separation"
    #: The mode cannot command this configuration (its `ModeError`): protective stop.
    MODE = "mode"
    #: A controller failed (a ValueError of its own): protective stop, resumed when a step succeeds.
    CONTROLLER = "controller error"
    #: Two writers publish one AGV's state topic (`control.stamped_state.WriterWatch`): its true
    #: states cannot be told from forged or duplicated ones: protective stop.
    CONFLICTING_STATES = "conflicting states"
    #: The node is ending (the runner lost, SIGINT, SIGTERM): every vehicle stopped before exit.
    HALT = "halt"
    #: The supervisor is not active (lifecycle configured or deactivated): standstill authorities
    #: to every vehicle, a controlled stop (not a protective one).
    INACTIVE = "inactive"

    @property
    def waiting(self) -> bool:
        """True for the kinds that are waiting, not a protective stop."""
        return self in (StopKind.WAITING, StopKind.WAITING_FOR_GOAL, StopKind.INACTIVE)

    @classmethod
    def is_protective(cls, kind, reason=None) -> bool:
        """Whether a published stop (``stop_kind`` and ``stop`` of ``/agv/cspace``) is a protective stop.

        No reason means no stop; an unknown or missing kind counts as protective (fail safe).
        """
        if reason is None and kind is None:
            return False
        try:
            return not cls(kind).waiting
        except ValueError:
            return True


#: Seconds at rest under an authority that keeps the vehicle there before its status says
#: ``waiting`` instead of ``moving`` (a turn at a dock's end, at rest for one tick, stays ``moving``).
HELD_AFTER = 0.5


class VehicleState(str, enum.Enum):
    """The ``state`` of a vehicle's status (``/agv/<id>/status``); the value is what the JSON carries."""

    #: No movement authority yet (or none that covers the vehicle), or one that has held the
    #: vehicle at rest for `HELD_AFTER` seconds (its limit reached, or speed 0 where it stands): at
    #: rest, not a protective stop.
    WAITING = "waiting"
    #: Following its authority (possibly braking, when the latest does not cover it).
    MOVING = "moving"
    #: Braking to rest on the vehicle's own decision; ``stop_kind`` says why.
    PROTECTIVE_STOP = "protective_stop"
    #: A managed node not active (lifecycle configured or deactivated): brakes to rest on its
    #: route and ignores commands, a controlled stop (not a protective one).
    INACTIVE = "inactive"


class VehicleStop(str, enum.Enum):
    """Why a vehicle makes its own protective stop (``stop_kind`` of its status; ``reason`` is for people)."""

    #: A peer's predicted separation falls below ``min_separation`` within the stopping distance.
    PEER = "peer"
    #: No valid command for ``command_timeout``.
    COMMAND_TIMEOUT = "command timeout"
    #: The movement authority expired (commands fresh, but none renewed it).
    AUTHORITY_EXPIRED = "authority expired"
    #: The node is ending (the runner lost, SIGINT, SIGTERM): braking to rest before exit.
    HALT = "halt"
