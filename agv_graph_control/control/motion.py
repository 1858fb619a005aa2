"""A commanded motion and its reading from a command message's lists (pure Python).

`Motion` is what a controller asks of one vehicle: a signed speed along one edge (positive
towards the head) and, optionally, the edge to continue on at the vertex it heads for.
Below `control.kinematics` and `control.movement_authority`, which both use it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


class CommandError(ValueError):
    """A command the vehicle refuses; the message says what is wrong."""


@dataclass(frozen=True)
class Motion:
    """A commanded motion.

    Attributes
    ----------
    edge : str
        Edge to move along (the current edge, or an edge incident to the
        vertex the vehicle is at).
    speed : float
        Signed speed along ``edge``, positive towards its head, edge lengths per second.
    next_edge : str or None
        Edge to take on reaching the vertex the motion heads for; None: stop there.
    next_speed : float
        Signed speed along ``next_edge`` (it must point away from that vertex).
    """

    edge: str
    speed: float
    next_edge: str | None = None
    next_speed: float = 0.0


def _finite(value, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise CommandError(f"{what} {value!r} is not a number") from None
    if not math.isfinite(v):
        raise CommandError(f"{what} is {v}; a speed must be a finite number")
    return v


def motion_from_lists(names, velocities) -> Motion:
    """Read a `Motion` from a command's name and velocity lists (``JointState`` layout).

    ``names = [edge]`` or ``[edge, next_edge]``; ``velocities`` of the same length.

    Raises
    ------
    CommandError
        On a wrong length, an empty name or a non-finite speed.
    """
    names = list(names)
    velocities = list(velocities)
    if len(names) not in (1, 2):
        raise CommandError(f"a command names 1 edge (or 2: edge, next edge), got {len(names)}: {names}")
    if len(velocities) != len(names):
        raise CommandError(f"a command needs one velocity per edge name: {len(names)} names "
                           f"{names} but {len(velocities)} velocities")
    if any(not str(n) for n in names):
        raise CommandError(f"a command has an empty edge name: {names}")
    speed = _finite(velocities[0], f"speed on {names[0]}")
    if len(names) == 1:
        return Motion(str(names[0]), speed)
    return Motion(str(names[0]), speed, str(names[1]), _finite(velocities[1], f"speed on {names[1]}"))
