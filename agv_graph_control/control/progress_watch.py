"""Deadlock and livelock of a running fleet, judged as the simulator judges them.

The common simulator (`fleet.simulator`, docs/fleet_design.md section 3) calls a run deadlocked
when an AGV with an order, not dwelling, has not advanced by delta along the graph for the
window W, and livelocked when an AGV's order has made no progress (no arrival at a station) for W
while the AGV kept advancing. `ProgressWatch` applies the same two definitions to what a running
fleet publishes: the AGVs' stamped states (how far each advanced), the traffic supervisor's
status (which AGVs have an order and are not dwelling) and its progress events (arrivals, picks,
drops). It keeps a few numbers per AGV: its work per message is bounded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Stall:
    """An AGV that has an order and has not progressed: who, for how long, which kind.

    Attributes
    ----------
    agv : str
    kind : str
        ``"standstill"``: not advanced by delta for ``seconds``; ``"no_progress"``: advanced, but
        its order has had no event for ``seconds``.
    seconds : float
    """

    agv: str
    kind: str
    seconds: float


class ProgressWatch:
    """The simulator's deadlock and livelock checks on a live fleet.

    Parameters
    ----------
    agv_ids : sequence of str
    graph : GuidePathGraph
        The layout's graph: how far an AGV advanced between two states on neighbouring edges.
    separation : float
        delta (m): an AGV has advanced once it has moved this far along the graph.
    window : float
        W (s): no advance for W with an order is a deadlock; no progress of the order for W while
        advancing is a livelock (`fleet.simulator.default_window` is the simulator's default).
    """

    def __init__(self, agv_ids, graph, separation: float, window: float):
        if not (math.isfinite(separation) and separation > 0 and math.isfinite(window) and window > 0):
            raise ValueError(f"separation and window must be positive numbers, got {separation!r}, {window!r}")
        self.separation = float(separation)
        self.window = float(window)
        self._graph = graph
        self._last: dict = {}                       # agv -> (edge, position) of its latest state
        self._odometer = {a: 0.0 for a in agv_ids}  # along-graph distance since its last mark
        self._pending = {a: False for a in agv_ids}  # an order, not dwelling (traffic status)
        self._mark: dict = {}                       # agv -> when it last advanced by delta (or was not pending)
        self._progress: dict = {}                   # agv -> when its order last progressed (or it had none)
        self._started: float | None = None
        self._latest = -math.inf                    # the latest time given: a clock that goes back restarts
        self.deadlock = False
        self.livelock = False
        self.longest = Stall("", "standstill", 0.0)  # the longest standstill with an order seen

    def _advance(self, a: str, edge: str, position: float) -> float:
        """How far ``a`` moved along the graph since its latest state (`GuidePathGraph.distance`)."""
        last = self._last.get(a)
        self._last[a] = (edge, position)
        return 0.0 if last is None else float(self._graph.distance(last, (edge, position)))

    def _now(self, t: float) -> None:
        """Take ``t`` as now; a clock that went back (a simulated clock restarted) restarts every
        AGV's clocks there, so that no standstill is measured across the jump."""
        if t < self._latest:
            for a in self._pending:
                if a in self._mark:
                    self._mark[a] = t
                if a in self._progress:
                    self._progress[a] = t
            self._started = t
        self._latest = t

    def on_state(self, a: str, edge: str, position: float, t: float) -> None:
        """A state of ``a`` on ``edge`` at ``position`` (m from its tail), heard at ``t``."""
        if a not in self._odometer or edge not in self._graph.edges:
            return
        self._now(t)
        self._odometer[a] += self._advance(a, edge, float(position))
        if self._odometer[a] >= self.separation:
            self._odometer[a] = 0.0
            self._mark[a] = t

    def on_agvs(self, pending: dict, t: float) -> None:
        """The traffic status at ``t``: AGV id -> whether it has an order and is not dwelling."""
        self._now(t)
        if self._started is None:
            self._started = t
        for a in self._pending:
            if a not in pending:
                continue
            busy = bool(pending[a])
            if not busy or not self._pending[a]:
                # Not pending, or pending since this status: its clocks start now (the simulator
                # restarts them at every step an AGV has no order or dwells; statuses come at 2 Hz).
                self._mark[a] = t
                self._odometer[a] = 0.0
                self._progress[a] = t
            self._pending[a] = busy

    def on_progress(self, a: str, t: float) -> None:
        """A progress event of ``a``'s order (arrived, picked, done) at ``t``."""
        if a in self._pending:
            self._now(t)
            self._progress[a] = t

    def check(self, t: float) -> list[Stall]:
        """Update the deadlock and livelock flags at ``t``; the AGVs stalled for W now."""
        self._now(t)
        stalls = []
        for a, busy in self._pending.items():
            if not busy or a not in self._mark:
                continue
            still = t - self._mark[a]
            quiet = t - self._progress.get(a, t)
            if still > self.longest.seconds:
                self.longest = Stall(a, "standstill", still)
            if still > self.window:
                self.deadlock = True
                stalls.append(Stall(a, "standstill", still))
            elif quiet > self.window:
                self.livelock = True
                stalls.append(Stall(a, "no_progress", quiet))
        return stalls

    def judged(self, t: float) -> bool:
        """Whether the watch has seen the fleet for longer than W (before that neither flag can be set)."""
        return self._started is not None and t - self._started > self.window
