"""The blocking zones of the Y-graph: their layout, its one check, and routes over them.

`check_zone_layout` refuses a layout that cannot keep the AGVs apart or leaves no room for the
gate (`control.blocking_zones.BlockingZoneController` and mode ``blocking_zones`` use it);
`ZoneLayout` names the zone of a point (J, the junction zone, within ``radius`` of v0; the
edges beyond it in ``segments`` zones each) and the zones a straight leg enters; `_Route`,
`_legs`, `_advance` are the legs an AGV drives along, shared by the live controller and the
baseline's grid simulator (`baselines.blocking_zones`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Zone id of the junction zone.
JUNCTION = 0


#: How `check_zone_layout` names the values in its messages: the controller's own arguments.
ARGUMENT_NAMES = {"separation": "separation", "junction_radius": "junction radius", "gate": "gate",
                  "dock_tol": "docking tolerance"}


def check_zone_layout(separation: float, junction_radius: float, gate: float, dock_tol: float,
                      min_separation: float | None = None, names: dict | None = None) -> None:
    """Refuse a zone layout that cannot keep the AGVs apart or leaves no room for the gate.

    The one check of a blocking-zone layout, used by `BlockingZoneController` and, at
    start-up, by the supervisor's mode ``blocking_zones`` (`agv_graph_control.control.modes`),
    which names the values by their parameters.

    Parameters
    ----------
    separation : float
        delta, the separation the layout is designed for.
    junction_radius : float
        Radius of the junction zone J: at least ``separation`` (and ``min_separation``).
    gate, dock_tol : float
        The gate before a dock must lie between the docking tolerance and the edge length
        beyond J, ``1 - junction_radius``.
    min_separation : float, optional
        The protective-stop distance of a live system, checked against the radius too.
    names : dict, optional
        How the messages name ``separation``, ``junction_radius``, ``gate``, ``dock_tol``
        (default `ARGUMENT_NAMES`).

    Raises
    ------
    ValueError
        Naming the value that is wrong and what would be right.
    """
    n = {**ARGUMENT_NAMES, **(names or {})}
    r, radius = n["junction_radius"], float(junction_radius)
    if min_separation is not None and radius < min_separation:
        raise ValueError(f"{r} {radius:g} is below min_separation {min_separation:g}: two AGVs just outside "
                         "the junction zone on different edges would be closer than min_separation; set "
                         f"{r} >= {min_separation:g} (or lower min_separation)")
    if radius < separation:
        raise ValueError(f"{r} {radius:g} is below {n['separation']} {separation:g}, the separation the zone "
                         "layout is designed for: one AGV in the junction zone and one just outside it could "
                         f"be closer than that; set {r} >= {separation:g} (or lower {n['separation']})")
    if not dock_tol < gate < 1.0 - radius:
        fix = (f"lower {n['dock_tol']}" if not dock_tol < gate else f"set {r} below {1.0 - gate:g}")
        raise ValueError(f"{r} {radius:g} leaves no room for the {n['gate']} {gate:g}: it must lie between "
                         f"{n['dock_tol']} {dock_tol:g} and the edge length beyond the junction zone, "
                         f"{1.0 - radius:g}; {fix}")


class ZoneLayout:
    """The blocking zones of the Y-graph: J (radius ``radius``) and ``segments`` zones per edge beyond it."""

    def __init__(self, radius: float, segments: int = 1, tol: float = 1e-9):
        if not 0 <= radius < 1:
            raise ValueError(f"junction radius must be in [0, 1) edge lengths, got {radius}")
        if segments < 1:
            raise ValueError(f"segments per edge must be >= 1, got {segments}")
        self.radius, self.segments, self.tol = float(radius), int(segments), tol
        self.bounds = [self.radius + j * (1.0 - self.radius) / segments for j in range(segments)]

    def zone(self, edge: int, dist: float) -> int:
        """Zone id of a point: 0 for J, 1 + (edge - 1) segments + s for segment s of an edge."""
        if edge == 0 or dist <= self.radius + self.tol:
            return JUNCTION
        s = sum(1 for b in self.bounds[1:] if dist > b + self.tol)
        return 1 + (edge - 1) * self.segments + s

    def crossings(self, edge: int, d0: float, d1: float):
        """Zone entries on a straight leg of ``edge`` from d0 to d1: list of (distance along the leg, zone)."""
        tol = self.tol
        out = []
        if d1 > d0:
            for b in self.bounds:
                if d0 - tol <= b < d1 - tol:
                    out.append((b - d0, self.zone(edge, b + 10 * tol)))
        elif d1 < d0:
            for b in reversed(self.bounds):
                if d1 - tol <= b < d0 - tol:
                    out.append((d0 - b, self.zone(edge, b)))
        return out


@dataclass
class _Route:
    """Where an AGV is going: legs (edge, d0, d1) and how far along them it may go now."""

    legs: list
    stop: float
    target: tuple

    @property
    def length(self) -> float:
        return sum(abs(d1 - d0) for _, d0, d1 in self.legs)


def _legs(pos, target):
    e, d = pos
    te, td = target
    if e == 0 or e == te:
        return [(te, d, td)] if abs(td - d) > 0 else []
    return [(e, d, 0.0), (te, 0.0, td)]


def _advance(route: _Route, step: float):
    """Position after moving ``step`` along the route."""
    for e, d0, d1 in route.legs:
        L = abs(d1 - d0)
        if step <= L:
            d = d0 + math.copysign(step, d1 - d0)
            return (e, d) if d > 0 else (0, 0.0)
        step -= L
    e, _, d1 = route.legs[-1]
    return (e, d1)
