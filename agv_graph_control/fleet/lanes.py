"""Lanes: the following field, a barrier on the free distance ahead (docs/fleet_design.md 4.1).

Every AGV in flight gets a *budget* beta, the distance it may still cover before it must have
stopped (gap to the AGV ahead minus delta, distance to a stop line or to its goal). The speed
is the largest one whose discrete braking distance fits into the budget, so that the AGV can
always stop in time whatever the obstacle does (except move backwards).
"""

from __future__ import annotations

import numpy as np


def rest_to_rest_time(distance, max_speed: float, accel: float | None):
    """Least time to cover ``distance`` from rest to rest at speeds up to ``max_speed``.

    Parameters
    ----------
    distance : float or array_like
        Distances along the graph (m), >= 0.
    max_speed : float
        v_max (m/s).
    accel : float or None
        Acceleration and braking limit a (m/s^2); None: speeds change at once.

    Returns
    -------
    numpy.ndarray or float
        ``d / v + v / a`` when the AGV reaches v_max (``d >= v^2 / a``), else ``2 sqrt(d / a)``;
        ``d / v`` without an acceleration limit.
    """
    d = np.maximum(np.asarray(distance, dtype=float), 0.0)
    v = float(max_speed)
    if accel is None:
        return d / v
    return np.where(d >= v * v / accel, d / v + v / accel, 2.0 * np.sqrt(d / accel))


def braking_distance(v, accel: float | None, dt: float):
    """Distance covered from speed ``v`` when the speed is lowered by ``accel dt`` every step.

    ``B(v) = dt * sum_{k >= 1} max(v - k accel dt, 0)``; 0 without an acceleration limit (the
    speed then drops to 0 in one step, after the step's own displacement).
    """
    v = np.maximum(np.asarray(v, dtype=float), 0.0)
    if accel is None:
        return np.zeros_like(v)
    step = accel * dt
    m = np.floor(v / step)
    return dt * (m * v - step * m * (m + 1.0) / 2.0)


def largest_speed_within(budget, accel: float | None, dt: float):
    """Largest w >= 0 with ``braking_distance(w) <= budget`` (inf without an acceleration limit)."""
    beta = np.maximum(np.asarray(budget, dtype=float), 0.0)
    if accel is None:
        return np.full_like(beta, np.inf)
    step = accel * dt
    m = np.floor((1.0 + np.sqrt(1.0 + 8.0 * beta / (step * dt))) / 2.0)
    m = np.maximum(m, 1.0)
    return np.minimum((m + 1.0) * step, beta / (dt * m) + step * (m + 1.0) / 2.0)


def barrier_speed(speed, budget, max_speed: float, accel: float | None, dt: float):
    """The following field: the largest admissible speed for the step (docs/fleet_design.md Lemma 1).

    Parameters
    ----------
    speed : array_like
        Current speeds along the route (>= 0).
    budget : array_like
        Free distance ahead (may be negative when already too close: the AGV then brakes).
    max_speed, accel, dt : float
        v_max, the acceleration limit (None: none) and the step.

    Returns
    -------
    ndarray
        ``v'`` in ``[0, v_max]``, at most ``speed + accel dt``, with ``v' dt + B(v') <= budget``
        (the largest such speed; by Lemma 1 it is >= ``speed - accel dt`` whenever the budget
        held at the previous step).
    """
    v = np.maximum(np.asarray(speed, dtype=float), 0.0)
    # A margin below the simulator's vertex tolerance (1e-9): a budget that ends at a vertex
    # (a goal) must leave the AGV within that tolerance of it, whatever the rounding.
    beta = np.asarray(budget, dtype=float) - 5e-10
    if accel is None:
        return np.clip(beta / dt, 0.0, max_speed)
    step = accel * dt
    # v' dt + B(v') = B(v' + accel dt): fit v' + accel dt into the budget.
    cap = largest_speed_within(beta, accel, dt) - step
    out = np.minimum(np.minimum(cap, v + step), max_speed)
    # No harder than the limit allows (equal up to rounding when the budget held before).
    return np.maximum(out, np.maximum(v - step, 0.0))


def horizon(separation: float, max_speed: float, accel: float | None, dt: float) -> float:
    """Look-ahead distance beyond delta that covers every budget an AGV can need.

    ``B(v_max + accel dt) + v_max dt`` plus a step of margin: an obstacle first seen at this
    distance still leaves the braking distance (docs/fleet_design.md 4.1).
    """
    extra = float(braking_distance(max_speed + (accel or 0.0) * dt, accel, dt))
    return extra + 2.0 * max_speed * dt
