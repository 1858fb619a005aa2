"""Supervisor mode ``single``: one AGV on any graph under the latched hybrid controller.

Pure Python (no rclpy): a `agv_graph_control.control.controller.Controller` over
`HybridController`. The block is the supervisor's ``goal`` parameter (``"a,b,c"``;
``EDGE@DIST`` sets a goal) and can be replaced at run time (a goal of kind
`GoalKind.BLOCK`, on ``/agv/pattern``: docs/ros.md). Each hybrid switch is reported on ``/agv/events`` as a goal visit; ``/agv/cspace`` carries the state, the
observed excursion, the G-iterates and whether they agree.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from agv_graph_control.control.controller import ControlOutput, Controller, GoalKind, ModeError
from agv_graph_control.control.kinematics import Motion
from agv_graph_control.single.hybrid_controller import HybridController, OutsideDomainError
from agv_graph_control.single.language import BlockError

#: How many observed letters ``status`` reports (the most recent ones).
STATUS_LETTERS = 64


class GoalVisit(NamedTuple):
    """A hybrid switch, in the shape the supervisor publishes on ``/agv/events``."""

    t: float
    index: int
    inferred: bool
    symbol: str


class SingleModeController(Controller):
    """One AGV realizing a block on any guide-path graph.

    Parameters
    ----------
    graph : GuidePathGraph
    pattern : str
        The block, e.g. ``"spur_n,top,right,spur_e,b,a"``.
    speed : float
        Cruise speed of the edge point fields.
    """

    n_agvs = 1
    goal_kind = GoalKind.BLOCK

    def __init__(self, graph, pattern: str, speed: float = 1.0):
        self.graph = graph
        self.speed = float(speed)
        self.hybrid = self._make(pattern)
        self.pattern = pattern

    def _make(self, pattern: str) -> HybridController:
        if not pattern or not str(pattern).strip():
            raise ModeError("mode single needs a block: set the supervisor parameter 'goal' (or "
                            "send a block at run time) to the edges to visit in turn, a "
                            f"closed legal cycle such as '{','.join(self.graph.edge_names[:2])}'")
        try:
            return HybridController(self.graph, str(pattern), speed=self.speed)
        except BlockError as exc:
            raise ModeError(f"block {pattern!r}: {exc}") from None

    def set_goal(self, text: str) -> None:
        """Replace the block; the new controller starts from the AGV's next position."""
        self.hybrid = self._make(text)
        self.pattern = text

    def step(self, t: float, positions, velocities=None) -> ControlOutput:
        # velocities: unused (the hybrid controller does not predict)
        (edge, dist), = positions
        try:
            c = self.hybrid.command(edge, float(dist))
        except (BlockError, OutsideDomainError) as exc:  # the AGV is where the block cannot be reached
            raise ModeError(str(exc)) from None
        events = []
        if c.switched:
            prev = self.hybrid.switches[-1][0]
            events.append(GoalVisit(t, int(prev.phase), False,
                                    f"goal {prev.edge}@{self.hybrid.fields[prev].goal:.6g}"))
        motion = Motion(c.edge, c.speed, c.next_edge, c.next_speed if c.next_edge else 0.0)
        return ControlOutput(motions=[motion], events=events, separation=math.inf,
                             separation_rate=None)

    def separation(self, positions) -> float:
        """One AGV: nothing to collide with."""
        return math.inf

    def status(self, positions) -> dict:
        h = self.hybrid
        (edge, dist), = positions
        out = {"block": list(h.G.block), "levels": [list(lv) for lv in h.G.partition.levels],
               "unreachable": list(h.G.unreachable)}
        if h.state is None:
            return {**out, "state": None}
        f = h.field
        phi = float(f.lyapunov(edge, float(dist)))
        observed = list(h.observed)
        expected = h.expected()
        return {**out, "state": list(h.state), "level": h.G.level(h.state.edge),
                "goal": {"edge": f.edge, "dist": f.goal},
                "Phi": phi if math.isfinite(phi) else None, "alpha": h.alpha,
                "letters": len(observed), "observed": observed[-STATUS_LETTERS:],
                "expected": expected[-STATUS_LETTERS:], "match": observed == expected}


def make_single_controller(params: dict) -> SingleModeController:
    """Factory of ``mode: single`` (registered by `agv_graph_control.control.modes`).

    ``params`` holds ``graph``, ``goal`` (the block) and ``max_speed``.
    """
    return SingleModeController(params["graph"], params["goal"], speed=float(params["max_speed"]))
