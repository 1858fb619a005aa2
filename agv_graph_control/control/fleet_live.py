"""The fleet controller on live stamped states: the ROS traffic supervisor's pure core.

The traffic supervisor (`agv_graph_control.nodes.traffic`) runs the *same* fleet method the
simulator runs (`agv_graph_control.fleet.simulator.METHODS`, default ``field``); this module
is the adapter between that method and the ROS world, in place of the simulator:

* every control step it builds a `FleetState` from the latest stamped state of every AGV
  (positions as stamped, never extrapolated: another AGV only ever is further along its
  route than its last state says, so the budgets of the following field stay conservative),
  runs the orders exactly as the simulator does (arrival at the goal station, the dwell, the
  next leg) and asks the method for a `Command`;
* it turns each AGV's command (a signed speed along its edge and the edge to take at the
  vertex ahead) into a `Motion` and grants it as a *movement authority*
  (`agv_graph_control.control.movement_authority.grant`) against the claims of the other
  AGVs, so that two AGVs stay at least ``min_separation`` apart for any delay, loss or
  reordering of messages and any stall of the supervisor: a vehicle that hears nothing
  stops within the authority it holds. ``min_separation`` is set below the fleet's
  separation delta: the field keeps delta in the nominal timing, the authorities keep
  ``min_separation`` whatever the timing.

Orders come from outside (the dispatcher): `assign` gives an AGV an order (pick and drop
stations and the stage it is at); `step` returns the order events (arrived, picked, done)
for the dispatcher.
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from agv_graph_control.control.kinematics import Motion
from agv_graph_control.control.movement_authority import (AuthorityLedger, MovementAuthority,
                                                          grant, route_speeds)
from agv_graph_control.control.stamped_state import StampedState, tables
from agv_graph_control.fleet.layout import FleetLayout, LayoutError
from agv_graph_control.fleet.peer_execution import LIVE_NODE_TOL
from agv_graph_control.fleet.simulator import (FleetSettings, FleetState, default_window,
                                               make_method)

#: A position this close (m) to an end of its edge counts as at that vertex.
SNAP_TOL = 1e-3
#: Below this speed (m/s) an AGV at its goal counts as arrived.
ARRIVE_SPEED = 1e-3
#: The methods executed by holds of delta-grid nodes (`fleet.peer_execution`).
HOLD_METHODS = ("pibt", "prioritized")
#: Stages of an AGV's order.
STAGES = ("to_pick", "picking", "to_drop", "dropping")


class YieldRule(enum.Enum):
    """Which foreign AGVs standing near an AGV of this region claim less than their envelope.

    docs/ros.md, "Regions", the yield rule: a standing foreign AGV ``b`` claims only its stamped
    position (or a small ball) in a grant to this region's AGV ``a`` when the rule's conditions
    hold (`LiveFleet._stands_for`); which pairs ``(a, b)`` it applies to:

    * ``OFF``: none (a single supervisor, or envelopes only);
    * ``PAIRWISE``: every pair in which ``a`` comes before ``b`` in the fleet's order of AGVs
      (every region of several: the traffic node's choice). No region needs to know who
      commands ``b``: for any two AGVs only the grants to the earlier one may shrink the later
      one's claim, whichever regions command them, through hand-overs, dead regions and stale
      statuses alike;
    * ``LOWEST_REGION``: every foreign ``b`` (the rule before issue 16's regions6, set only in
      region 0 of several; kept to measure against: with three or more regions two AGVs of two
      higher regions can still deadlock).
    """

    OFF = "off"
    PAIRWISE = "pairwise"
    LOWEST_REGION = "lowest_region"


class FleetStartError(RuntimeError):
    """The fleet cannot start yet (a state missing, an AGV not docked at a station)."""


@dataclass(frozen=True)
class LiveSettings:
    """Settings of the live fleet controller.

    Attributes
    ----------
    fleet : FleetSettings
        The fleet method's settings (separation delta, v_max, acceleration, dwell, time
        step = the control period).
    min_separation : float
        The movement authorities' floor (m): below the fleet separation, so that the
        authorities intervene only when the timing is off.
    validity : float
        Seconds an authority is valid after the stamp of the state it answers.
    deceleration : float
        The vehicles' braking deceleration (m/s^2), at least the fleet's acceleration limit.
    state_timeout : float
        A state older than this (s) is taken as standing still (its AGV is not commanded).
    out_of_service_after : float
        A state older than this (s) makes its AGV *out of service* for the method
        (`FleetState.out_of_service`, docs/fleet_design.md 4.9): the others are routed around it
        and nobody waits for it, until it is heard again.
    out_of_service : bool
        Whether AGVs are marked out of service at all. Off where several regions run the
        controller (as staging): each region would judge the silence from its own view of the
        states, and the regions' replicas of the method would then differ.
    method : str
        The fleet method (a name of ``fleet.simulator.METHODS``).
    staging : bool
        The field method's staging (docs/fleet_design.md 4.5). Off where several regions run the
        controller: each picks a free station for its own AGVs from its own view, two regions may
        pick the same one, and their merged replicas then break the hold of goal stations.
    """

    fleet: FleetSettings = field(default_factory=FleetSettings)
    min_separation: float = 0.8
    validity: float = 0.5
    deceleration: float = 2.0
    state_timeout: float = 0.5
    out_of_service_after: float = 5.0
    out_of_service: bool = True
    method: str = "field"
    staging: bool = True

    def validated(self) -> "LiveSettings":
        """Check every field; `ValueError` naming the bad one and the right range."""
        f = self.fleet.validated()
        if not (0.0 < self.min_separation <= f.separation):
            raise ValueError(f"min_separation {self.min_separation!r}: give a positive distance at most "
                             f"the fleet separation {f.separation:g}")
        if not (0.0 < self.validity <= 60.0):
            raise ValueError(f"validity {self.validity!r}: give seconds in (0, 60]")
        accel = f.max_acceleration or 0.0
        if not (math.isfinite(self.deceleration) and self.deceleration >= accel and self.deceleration > 0):
            raise ValueError(f"deceleration {self.deceleration!r}: give at least the fleet's acceleration "
                             f"limit {accel:g} m/s^2")
        if not (self.state_timeout > 0.0):
            raise ValueError(f"state_timeout {self.state_timeout!r}: give a positive number of seconds")
        if not (self.state_timeout <= self.out_of_service_after <= 3600.0):
            raise ValueError(f"out_of_service_after {self.out_of_service_after!r}: give seconds from "
                             f"state_timeout ({self.state_timeout:g}) to 3600")
        return self


@dataclass
class Order:
    """The order an AGV carries out: ids and station vertices, and its stage."""

    order_id: str
    pick: int
    drop: int
    stage: str = "to_pick"


@dataclass
class Grant:
    """One AGV's command of one step: its authority, the motion and the route speeds."""

    agv_id: str
    authority: MovementAuthority
    motion: Motion
    speeds: list
    state: StampedState


@dataclass
class StepResult:
    """What one control step produced."""

    grants: list
    events: list
    step_time: float


class LiveFleet:
    """A fleet method driving live AGVs through movement authorities.

    Parameters
    ----------
    graph : GuidePathGraph
        The layout's graph (the vehicles' graph: edge names are the topics' names).
    agv_ids : sequence of str
    settings : LiveSettings

    Raises
    ------
    LayoutError
        The layout or the method refuses the fleet (the message says why).
    """

    #: Test, for each grant, only the AGVs that may come within its reach (`ClaimBook`, an index of
    #: the positions by edge); False: every other AGV (the all-pairs test). The claims are the same.
    claim_index = True
    #: Bound (s) on the difference between the clocks of the regions and the vehicles (the
    #: vehicles' default ``clock_bound``): the yield rule's hand-over guards (`_stands_for`,
    #: `ClaimBook.ledger_claim`) keep this much margin, three times where three clocks meet.
    clock_bound = 0.005

    def __init__(self, graph, agv_ids, settings: LiveSettings | None = None):
        self.settings = s = (settings or LiveSettings()).validated()
        self.graph = graph
        self.layout = FleetLayout(graph)
        self.ids = list(agv_ids)
        self.n = n = len(self.ids)
        self.slot = {a: k for k, a in enumerate(self.ids)}
        why = self.layout.refusal(n, s.fleet.separation)
        self.method = self._new_method()
        if why is None:
            why = self.method.refusal(self.layout, n, s.fleet)
        if why is not None:
            raise LayoutError(why)
        self.edge_index = {name: k for k, name in enumerate(self.layout.edge_names)}
        self.vertex_index = {name: k for k, name in enumerate(self.layout.vertex_names)}
        self.orders: list[Order | None] = [None] * n
        self.finished: set = set()                   # order ids done here (never taken again)
        self.goal = np.full(n, -1, dtype=int)
        self.dwelling = np.zeros(n, dtype=bool)
        self.dwell_end = np.zeros(n)
        self.ledgers = {a: AuthorityLedger() for a in self.ids}
        self.answered = {a: 0.0 for a in self.ids}   # stamp of the last state answered
        self.started = False
        self.t0 = 0.0
        self.docked = np.full(n, -1, dtype=int)      # station vertex each AGV last docked at
        self.steps = 0
        self._last_state = None   # the FleetState of the last step (`service`)
        # Regions: which standing foreign AGVs claim only their position (`claims`; docs/ros.md
        # "Regions", the yield rule). The traffic node sets PAIRWISE in every region of several.
        self.yield_rule = YieldRule.OFF
        self._born = None      # the states' time of this controller's first grant call
        self.window = default_window(self.layout, s.fleet)
        tables(graph)

    # ------------------------------------------------------------------ set-up
    def _arrays(self, states):
        edge = np.empty(self.n, dtype=int)
        dist = np.empty(self.n)
        speed = np.empty(self.n)
        lay = self.layout
        for k, a in enumerate(self.ids):
            st = states[a][0]
            e = self.edge_index[st.edge]
            d = float(st.position)
            if d <= SNAP_TOL:
                d = 0.0
            elif d >= lay.length[e] - SNAP_TOL:
                d = float(lay.length[e])
            edge[k], dist[k], speed[k] = e, d, float(st.velocity)
        return edge, dist, speed

    def start_refusal(self, states) -> str | None:
        """Why the fleet cannot start from ``states`` (agv_id -> (StampedState, held)), or None."""
        missing = [a for a in self.ids if states.get(a) is None]
        if missing:
            return f"waiting for the states of {', '.join(missing)}"
        edge, dist, _ = self._arrays(states)
        state = FleetState(self.layout, self.settings.fleet, edge, dist)
        here = state.at_vertex()
        off = [a for a, v in zip(self.ids, here)
               if v < 0 or self.layout.station_of_vertex[v] < 0]
        if off:
            return (f"AGV(s) {', '.join(off)} not docked at a station: the fleet starts with every AGV "
                    "docked at its own station (move them there, or delete their state files)")
        if len(set(here.tolist())) < self.n:
            return "two AGVs are docked at one station"
        return None

    def start(self, t: float, states) -> None:
        """Reset the method from ``states`` (every AGV docked at its own station).

        Raises
        ------
        FleetStartError
            Saying why it cannot start (`start_refusal`).
        """
        why = self.start_refusal(states)
        if why is not None:
            raise FleetStartError(why)
        edge, dist, speed = self._arrays(states)
        state = FleetState(self.layout, self.settings.fleet, edge, dist)
        state.goal[:] = self.goal
        self.docked = state.at_vertex().copy()
        self.method.reset(self.layout, state, self.settings.fleet)
        self.t0 = float(t)
        self.started = True

    # ------------------------------------------------------------------ orders
    def station(self, name: str) -> int:
        """Vertex index of station ``name``; `LayoutError` listing stations if it is none."""
        return int(self.layout.stations[self.layout.station_index(name)])

    def assign(self, agv_id: str, order_id: str | None, pick: str | None = None, drop: str | None = None,
               stage: str = "to_pick") -> None:
        """Give ``agv_id`` an order (or none: ``order_id`` None).

        The AGV's own progress wins over a stale assignment of the same order: a stage is
        never set back.
        """
        k = self.slot[agv_id]
        cur = self.orders[k]
        if order_id is None:
            if cur is not None and not self.dwelling[k]:
                self.orders[k] = None
                self.goal[k] = -1
            return
        if order_id in self.finished:
            return
        if stage not in STAGES:
            raise ValueError(f"stage {stage!r}: one of {', '.join(STAGES)}")
        if cur is not None and cur.order_id == order_id:
            if self.dwelling[k] or STAGES.index(stage) <= STAGES.index(cur.stage):
                return
            cur.stage = stage
        else:
            if cur is not None and self.dwelling[k]:
                return  # finish the dwell of the current order first
            cur = self.orders[k] = Order(order_id, self.station(pick), self.station(drop), stage)
        if cur.stage in ("picking", "dropping"):
            cur.stage = "to_pick" if cur.stage == "picking" else "to_drop"  # dwell again
        self.goal[k] = cur.pick if cur.stage == "to_pick" else cur.drop

    def order_of(self, agv_id: str) -> Order | None:
        return self.orders[self.slot[agv_id]]

    def _orders(self, t: float, state: FleetState) -> list:
        """Dwell ends and arrivals, as the simulator runs them; the events."""
        events = []
        lay = self.layout
        for k in np.flatnonzero(self.dwelling & (t >= self.dwell_end)):
            self.dwelling[k] = False
            o = self.orders[k]
            if o is None:
                continue
            if o.stage == "picking":
                o.stage = "to_drop"
                self.goal[k] = o.drop
                events.append(self._event(k, o, "picked", o.pick, t))
            elif o.stage == "dropping":
                events.append(self._event(k, o, "done", o.drop, t))
                self.finished.add(o.order_id)
                self.orders[k] = None
                self.goal[k] = -1
        here = state.at_vertex()
        for k in np.flatnonzero(here >= 0):
            if lay.station_of_vertex[here[k]] >= 0 and abs(state.speed[k]) <= ARRIVE_SPEED:
                self.docked[k] = here[k]
        arrive = np.flatnonzero(~self.dwelling & (self.goal >= 0) & (here == self.goal)
                                & (np.abs(state.speed) <= ARRIVE_SPEED))
        for k in arrive:
            o = self.orders[k]
            self.dwelling[k] = True
            self.dwell_end[k] = t + self.settings.fleet.dwell
            o.stage = "picking" if o.stage == "to_pick" else "dropping"
            events.append(self._event(k, o, "arrived", int(here[k]), t))
        return events

    def _event(self, k: int, o: Order, kind: str, vertex: int, t: float) -> dict:
        return {"agv": self.ids[k], "order": o.order_id, "event": kind, "stage": o.stage,
                "station": self.layout.vertex_names[vertex], "t": round(t - self.t0, 3)}

    # ------------------------------------------------------------------ control
    def step(self, t: float, states, now_state_time: float | None = None,
             commanded=None) -> StepResult:
        """One control step at time ``t`` (s, the states' clock).

        Parameters
        ----------
        states : mapping agv_id -> (StampedState, held stamp)
            The latest state of every AGV and the stamp of the authority it reports holding.
        now_state_time : float, optional
            Now on the states' clock (default ``t``): a state older than ``state_timeout``
            is not answered.
        commanded : set of str, or mapping str -> float, optional
            The AGVs this supervisor grants authorities to (default: all). The others are
            commanded by other supervisors (regions): their claims are their envelopes
            (`envelope_radius`), whatever those supervisors grant concurrently. A mapping gives,
            for each, the time (the states' clock) since which this supervisor has commanded it
            without a break, ``-inf`` when no other supervisor ever did
            (`RegionControl.commanding`); a set means ``-inf`` for all. The yield rule's
            hand-over guards use it (`_stands_for`, `ClaimBook.ledger_claim`).

        Returns
        -------
        StepResult
            The grants for the commanded AGVs whose state is new since the last step, and the
            order events (of every AGV: the caller publishes those of its own).
        """
        c0 = time.perf_counter()
        s = self.settings
        now = t if now_state_time is None else now_state_time
        if self._born is None:
            self._born = now
        for a in self.ids:
            st, held = states[a]
            self.ledgers[a].update(st, held)
        edge, dist, speed = self._arrays(states)
        age = np.array([now - states[a][0].stamp for a in self.ids])
        speed[age > s.state_timeout] = 0.0  # silent: taken to stand where it was
        state = FleetState(self.layout, s.fleet, edge, dist)
        state.speed[:] = speed
        state.out_of_service[:] = (age > s.out_of_service_after) if s.out_of_service else False
        state.t = round(t - self.t0, 6)
        events = self._orders(t, state)
        state.goal[:] = self.goal
        state.dwelling[:] = self.dwelling
        cmd = self.method.command(state.t, state)
        self._last_state = state
        self._last_command = (np.asarray(cmd.speed, dtype=float).copy(), np.asarray(cmd.next_edge).copy())
        self.steps += 1
        grants = []
        mine = set(self.ids) if commanded is None else set(commanded)
        book = None
        for k, a in enumerate(self.ids):
            st = self._to_answer(a, states, now) if a in mine else None
            if st is None:
                continue
            motion = self._motion(k, st, float(cmd.speed[k]), int(cmd.next_edge[k]))
            book = book or ClaimBook(self, states, mine if commanded is None else commanded)
            grants.append(self._grant(a, st, motion, states, mine, book))
        return StepResult(grants, events, time.perf_counter() - c0)

    def grant_now(self, agvs, states, now_state_time: float, commanded=None) -> list:
        """Grants for ``agvs`` between two steps, from the method's last command (no method step).

        A region that has just taken an AGV over (the release arrived) answers it at once
        instead of at its next step: the old owner stopped commanding it at the accept, and every
        period the vehicle waits for the new owner eats into its authority's validity (an
        authority that expires first is a protective stop). The grant is made as in `step`,
        against the current claims and envelopes, from the AGV's latest stamped state: as safe as
        any other; only the motion asked for is the method's decision of the last step.

        Returns
        -------
        list of Grant
            For each of ``agvs`` commanded here, with a state newer than the last one answered
            and not older than ``state_timeout``.
        """
        if not self.started or getattr(self, "_last_command", None) is None:
            return []
        speed, nxt = self._last_command
        mine = self._claims_from(states, commanded, now_state_time)
        if mine is None:
            return []
        out = []
        book = None
        for a in agvs:
            if a not in mine or a not in self.slot:
                continue
            st = self._to_answer(a, states, now_state_time)
            if st is None:
                continue
            k = self.slot[a]
            motion = self._motion(k, st, float(speed[k]), int(nxt[k]))
            book = book or ClaimBook(self, states, mine if commanded is None else commanded)
            out.append(self._grant(a, st, motion, states, mine, book))
        return out

    def _to_answer(self, a: str, states, now_state_time: float) -> StampedState | None:
        """``a``'s state if it is newer than the last one answered and not older than
        ``state_timeout`` (it is then the one answered); None otherwise."""
        st = states[a][0]
        if st.stamp <= self.answered[a] or now_state_time - st.stamp > self.settings.state_timeout:
            return None
        self.answered[a] = st.stamp
        return st

    def _claims_from(self, states, commanded, now: float) -> set | None:
        """The AGVs commanded here, after every AGV's ledger took its state; None while an AGV has
        no state yet (the claims need them all)."""
        if any(states.get(a) is None for a in self.ids):
            return None
        if self._born is None:
            self._born = now
        for a in self.ids:
            self.ledgers[a].update(*states[a])
        return set(self.ids) if commanded is None else set(commanded)

    def standstill(self, states, now_state_time: float, commanded=None) -> list:
        """Standstill grants (the route to brake on, no motion) for the commanded AGVs, no method step.

        What the traffic node sends while it is inactive (lifecycle): each AGV commanded here with a
        state newer than the last one answered (and not older than ``state_timeout``) gets an
        authority for ``Motion(edge, 0)``, granted against the others' claims as in `step`.

        Returns
        -------
        list of Grant
            Empty unless every AGV has a state (the claims need them all).
        """
        mine = self._claims_from(states, commanded, now_state_time)
        if mine is None:
            return []
        out = []
        book = None
        for a in self.ids:
            st = self._to_answer(a, states, now_state_time) if a in mine else None
            if st is None:
                continue
            book = book or ClaimBook(self, states, mine if commanded is None else commanded)
            out.append(self._grant(a, st, Motion(st.edge, 0.0), states, mine, book))
        return out

    def _motion(self, k: int, st: StampedState, speed: float, nxt: int) -> Motion:
        if self.dwelling[k] or speed == 0.0:
            return Motion(st.edge, 0.0)
        lay = self.layout
        if nxt < 0:
            return Motion(st.edge, speed)
        e = self.edge_index[st.edge]
        vertex = lay.head[e] if speed > 0 else lay.tail[e]
        nspeed = abs(speed) if lay.tail[nxt] == vertex else -abs(speed)
        return Motion(st.edge, speed, lay.edge_names[nxt], nspeed)

    def envelope_radius(self, stamp: float, other_stamp: float) -> float:
        """How far from its stamped position another AGV may claim while an authority lives.

        An authority granted now from a state stamped ``stamp`` lives until ``stamp +
        validity``. Any authority another supervisor grants the other AGV (state stamped
        ``other_stamp``) and that is valid in that time answers a state stamped in
        ``[other_stamp - validity, stamp + validity]``, where the AGV is at most ``v_max``
        times that span from its stamped position, and extends at most ``v_max validity +
        v_max^2 / (2 deceleration)`` from it (`movement_authority.grant`: ahead, and behind
        against the motion).
        """
        s = self.settings
        v = s.fleet.max_speed
        span = max(s.validity, stamp + s.validity - other_stamp)
        return v * span + v * s.validity + v * v / (2.0 * s.deceleration) + 1e-6

    def claims(self, agv_id: str, states, reach: float, commanded=None, book: "ClaimBook | None" = None) -> dict:
        """The claims of the other AGVs that may come within ``reach`` of ``agv_id``'s position.

        An AGV this supervisor commands claims what its ledger says (`AuthorityLedger.claim`).
        An AGV it does not command (``commanded`` names the ones it does; default all), or one
        that holds an authority the ledger does not know, claims its *envelope*: every point
        within `envelope_radius` of its stamped position. So an authority granted here keeps
        ``min_separation`` from whatever a concurrent supervisor grants (docs/ros.md, "Regions").
        A claim is left out only when the triangle inequality proves it farther than
        ``reach`` (its extent around its AGV's position bounded from its intervals' ends).

        ``book``: the step's `ClaimBook` of these ``states`` (its commanded set is used, not
        ``commanded``); each AGV's ledger claim is then computed once per step, and only the AGVs
        it lists as possibly within reach are tested (the same result as testing every AGV).
        """
        if book is None:
            book = ClaimBook(self, states, commanded)
        tab = tables(self.graph)
        st = states[agv_id][0]
        mine = book.mine
        out = {}
        for b in book.candidates(agv_id, st, reach):
            sb, held = states[b]
            own = mine is None or b in mine
            c, ext = book.ledger_claim(b) if own else (None, 0.0)
            d = tab.distance(st.edge, st.position, sb.edge, sb.position)
            rho = self._stands_for(agv_id, st, b, sb, held, book) if c is None and not own else None
            if rho is not None:
                if d - rho > reach:
                    continue
                c = [(sb.edge, sb.position, sb.position)] if rho == 0.0 else ball(self.graph, sb.edge, sb.position, rho)
            if c is None:
                # The envelope: every point within r of b's stamped position, so it comes within
                # reach unless d - r > reach (kept then even when b itself is farther than reach).
                r = self.envelope_radius(st.stamp, sb.stamp)
                if d - r <= reach:
                    out[b] = ball(self.graph, sb.edge, sb.position, r)
                continue
            if rho is not None:
                ext = 0.0 if rho == 0.0 else _extent(tab, sb, c)
            if d - ext <= reach:
                out[b] = c
        return out

    def _stands_for(self, a: str, st: StampedState, b: str, sb: StampedState, held: float,
                    book: "ClaimBook") -> float | None:
        """The radius foreign AGV ``b`` claims around its stamped position against a grant to ``a``
        answering ``st`` under the yield rule, or None for its whole envelope.

        The yield rule between regions (docs/ros.md, "Regions"), for the pairs `yield_rule` names
        (``PAIRWISE``: ``a`` before ``b`` in the fleet's order, so that no grant to ``b`` ever
        shrinks ``a``'s claim). (1) ``b`` stands (velocity 0 at ``sb``); (3) this region knows no
        authority of its own for ``b`` still valid (one granted before a hand-over); (4) this
        region has commanded ``a`` since at least ``validity + 3 clock_bound`` before ``st``, and
        this controller has run that long (no authority granted by an earlier commander of ``a``,
        cut against ``a``'s ledger there, nor one of its own from before a restart, lives now).
        Every authority ``b`` may follow from ``sb`` on that lives while the grant does (stamped at
        or after ``st.stamp - validity``) was then cut by its region against ``a``'s envelope, or
        pins ``b`` where it stands. An older one (possible only if ``held`` is older than
        ``st.stamp - validity`` and ``sb`` older than ``st.stamp``) expires before ``st.stamp``:
        ``b`` covers at most ``v_max (st.stamp - sb.stamp)`` on it and then brakes, so the radius
        is that plus the stopping distance (0 when no such authority can exist).
        """
        rule = self.yield_rule
        if rule is YieldRule.OFF or sb.velocity != 0.0:
            return None
        if rule is YieldRule.PAIRWISE and self.slot[b] < self.slot[a]:
            return None
        s = self.settings
        since = max(book.since.get(a, -math.inf), -math.inf if self._born is None else self._born)
        if st.stamp < since + s.validity + 3.0 * self.clock_bound:
            return None
        if any(x.expiry > sb.stamp for x in self.ledgers[b].granted.values()):
            return None
        if held > 0.0 and held >= st.stamp - s.validity or sb.stamp >= st.stamp:
            return 0.0
        v = s.fleet.max_speed
        rho = v * (st.stamp - sb.stamp) + v * v / (2.0 * s.deceleration) + 1e-6
        return rho if rho < self.envelope_radius(st.stamp, sb.stamp) else None

    def record(self, agv_id: str, authority: MovementAuthority) -> None:
        """Note an authority another supervisor granted ``agv_id`` (heard on its command topic)."""
        if agv_id in self.ledgers:
            self.ledgers[agv_id].record(authority)

    # ------------------------------------------------------------------ snapshot
    def snapshot(self) -> bytes:
        """The controller's state (the method's included) as JSON text (UTF-8), for `restore`.

        The format is `agv_graph_control.fleet.replica` (plain values and typed arrays, never a
        pickle: a replica crosses the network). The layout and the graph are not in it (a
        fingerprint is: `restore` takes them from the restoring side, which must run the same
        layout and settings); the ledgers are not either (a restored supervisor takes every
        held authority as unknown until it grants one).

        Raises
        ------
        ReplicaError
            The method has no replica format (`fleet.replica.replicable`), or the fleet has not
            started.
        """
        from agv_graph_control.fleet import replica

        if not self.started:
            raise replica.ReplicaError("the fleet has not started: nothing to replicate")
        d = {"format": replica.FORMAT, "version": replica.VERSION,
             "layout": replica.layout_fingerprint(self.layout), "ids": list(self.ids),
             "method": self.method.name, "settings": self._settings_fingerprint(),
             "fleet": {"orders": [None if o is None else [o.order_id, int(o.pick), int(o.drop), o.stage]
                                  for o in self.orders],
                       "finished": sorted(self.finished),
                       "goal": replica.encode_array(self.goal), "dwelling": replica.encode_array(self.dwelling),
                       "dwell_end": replica.encode_array(self.dwell_end),
                       "docked": replica.encode_array(self.docked),
                       "t0": float(self.t0), "steps": int(self.steps)},
             "state": replica.method_state(self.method)}
        return replica.dumps(d).encode("utf-8")

    def _settings_fingerprint(self) -> dict:
        f = self.settings.fleet
        return {"separation": f.separation, "max_speed": f.max_speed, "max_acceleration": f.max_acceleration,
                "dwell": f.dwell, "time_step": f.time_step, "method": self.settings.method}

    def _new_method(self):
        s = self.settings
        # No creep (docs/fleet_design.md 4.6): live, a docked AGV stays on its station vertex, where
        # the regions, the replicas and a fresh start locate the docked AGVs. No holding (4.7), so no
        # giving way (4.8): its claims are not in the replica format the regions exchange.
        if s.method == "field":
            return make_method(s.method, staging=s.staging, creep=False, hold=False)
        if s.method in HOLD_METHODS:
            # Their execution holds delta-grid nodes exactly; a vehicle stops a little past where
            # its budget ended (its state was old by then), and with the simulator's tolerance the
            # executor lost it: the whole fleet stood at the authorities' floor.
            return make_method(s.method, node_tol=LIVE_NODE_TOL * s.fleet.separation)
        return make_method(s.method)

    def _fresh_method(self):
        """A new method reset on this layout from a docked start (the template a replica fills)."""
        from agv_graph_control.fleet.simulator import docked_positions, start_stations

        m = self._new_method()
        edge, dist = docked_positions(self.layout, start_stations(self.layout, self.n, 0))
        m.reset(self.layout, FleetState(self.layout, self.settings.fleet, edge, dist), self.settings.fleet)
        return m

    def restore(self, data, keep=(), own_decides: bool = False) -> None:
        """Continue from a `snapshot` (this supervisor's own, or another region's replica).

        Every field is parsed and checked (`fleet.replica`) before anything changes: a replica
        refused leaves this controller as it was. ``keep``: AGVs whose state (order, dwell,
        route, admissions) stays this controller's own (a region resynchronising with another
        takes that region's view of the AGVs it commands and keeps its own of the others:
        `fleet.replica.keep_own`); only when already started. ``own_decides``: with ``keep``,
        this region is lower than the replica's, so its own order of a junction pair of AGVs of
        the two regions is kept (`fleet.replica.junction_pairs`).

        Raises
        ------
        ValueError
            (`fleet.replica.ReplicaError`) The snapshot is of another fleet, layout or settings,
            or malformed; the message names the field.
        """
        from agv_graph_control.fleet import replica as rp

        d = rp.loads(data)
        lay = self.layout
        if d.get("layout") != rp.layout_fingerprint(lay):
            raise rp.ReplicaError(f"the replica is of layout {d.get('layout')!r}, this supervisor runs "
                                  f"{rp.layout_fingerprint(lay)!r}")
        if d.get("ids") != self.ids:
            raise rp.ReplicaError(f"the replica is of AGVs {str(d.get('ids'))[:200]}, this fleet is {self.ids}")
        if d.get("method") != self.method.name or d.get("settings") != self._settings_fingerprint():
            raise rp.ReplicaError(f"the replica runs method {d.get('method')!r} with settings "
                                  f"{str(d.get('settings'))[:200]}, this supervisor {self.method.name!r} with "
                                  f"{self._settings_fingerprint()}: run every region with the same settings")
        f = d.get("fleet")
        if not isinstance(f, dict):
            raise rp.ReplicaError("fleet: expected an object")
        n, nv = self.n, lay.n_vertices
        station = set(int(v) for v in lay.stations)
        orders = f.get("orders")
        if not isinstance(orders, list) or len(orders) != n:
            raise rp.ReplicaError(f"fleet.orders: expected a list of {n} orders or nulls")
        new_orders = []
        for k, o in enumerate(orders):
            if o is None:
                new_orders.append(None)
                continue
            if (not isinstance(o, list) or len(o) != 4 or not isinstance(o[0], str) or len(o[0]) > 200
                    or any(isinstance(x, bool) or not isinstance(x, int) or x not in station for x in o[1:3])
                    or o[3] not in STAGES):
                raise rp.ReplicaError(f"fleet.orders[{k}]: {str(o)[:120]}, expected [order id, pick station "
                                      f"vertex, drop station vertex, stage ({', '.join(STAGES)})]")
            new_orders.append(Order(o[0], int(o[1]), int(o[2]), o[3]))
        finished = f.get("finished")
        if not isinstance(finished, list) or len(finished) > 10_000_000 or not all(
                isinstance(x, str) and len(x) <= 200 for x in finished):
            raise rp.ReplicaError("fleet.finished: expected a list of order ids")
        goal = rp.decode_array(f.get("goal"), "fleet.goal", "i8", 1, n)
        dwelling = rp.decode_array(f.get("dwelling"), "fleet.dwelling", "b1", 1, n)
        dwell_end = rp.decode_array(f.get("dwell_end"), "fleet.dwell_end", "f8", 1, n)
        docked = rp.decode_array(f.get("docked"), "fleet.docked", "i8", 1, n)
        for name, a in (("goal", goal), ("dwelling", dwelling), ("dwell_end", dwell_end), ("docked", docked)):
            if a.shape != (n,):
                raise rp.ReplicaError(f"fleet.{name}: {a.size} values, expected {n}")
        for name, a in (("goal", goal), ("docked", docked)):
            if np.any((a < -1) | (a >= nv)):
                raise rp.ReplicaError(f"fleet.{name}: a vertex index out of 0..{nv - 1} (or -1)")
        if not np.all(np.isfinite(dwell_end)):
            raise rp.ReplicaError("fleet.dwell_end: every value must be finite")
        t0 = rp.finite("fleet.t0", f.get("t0"))
        steps = f.get("steps")
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
            raise rp.ReplicaError(f"fleet.steps: {steps!r}, expected a whole number >= 0")
        method = self._fresh_method()
        rp.load_method_state(method, d.get("state"), n)
        kept = [self.slot[a] for a in keep if a in self.slot] if self.started else []
        if kept:
            rp.keep_own(method, self.method, kept, own_decides)
            for k in kept:
                new_orders[k] = self.orders[k]
                goal[k], dwelling[k], dwell_end[k], docked[k] = (self.goal[k], self.dwelling[k],
                                                                  self.dwell_end[k], self.docked[k])
        done = set(finished) | (self.finished if kept else set())
        self.method, self.orders, self.finished = method, new_orders, done
        self.goal, self.dwelling, self.dwell_end = goal, dwelling, dwell_end
        self.docked, self.t0, self.steps = docked, t0, steps
        self.started = True

    def _grant(self, a: str, st: StampedState, motion: Motion, states, commanded=None,
               book: ClaimBook | None = None) -> Grant:
        s = self.settings
        v = s.fleet.max_speed
        reach = v * s.validity + v * v / (2.0 * s.deceleration) + 2 * abs(st.velocity) * s.validity \
            + s.min_separation + 1e-6
        claims = self.claims(a, states, reach, commanded, book)
        try:
            authority, motion = grant(self.graph, st, motion, claims, s.min_separation, s.validity,
                                      s.deceleration, v)
        except ValueError:
            # A motion that cannot start from the stamped position (it crossed a vertex since
            # the method looked): stand still this step.
            authority, motion = grant(self.graph, st, Motion(st.edge, 0.0), claims, s.min_separation,
                                      s.validity, s.deceleration, v)
        self.ledgers[a].record(authority)
        if book is not None:
            book.refresh(a)
        return Grant(a, authority, motion, route_speeds(authority, motion), st)

    # ------------------------------------------------------------------ reporting
    def agv_status(self, k: int) -> dict:
        o = self.orders[k]
        dv = int(self.docked[k])
        return {"order": None if o is None else o.order_id, "stage": None if o is None else o.stage,
                "goal": None if self.goal[k] < 0 else self.layout.vertex_names[self.goal[k]],
                "station": None if dv < 0 else self.layout.vertex_names[dv],
                "dwelling": bool(self.dwelling[k])}

    def service(self) -> dict | None:
        """While AGVs are out of service (docs/fleet_design.md 4.9), what can still be served:
        ``held`` (the stations an AGV out of service holds), ``groups`` (station -> label: an
        order can be served by an AGV docked at a station of the same label as its pick and drop)
        and ``waiting`` (the docked AGVs whose current leg cannot be served until those AGVs are
        back); None while every AGV is in service, before the start, or for a method that does
        not route around AGVs out of service (`FieldMethod.service`)."""
        fn = getattr(self.method, "service", None)
        state = self._last_state
        if fn is None or state is None or not self.started:
            return None
        out = fn(state)
        if out is None:
            return None
        held, group, waiting = out
        names = self.layout.vertex_names
        return {"held": sorted(names[v] for v in held),
                "groups": {names[v]: int(group[v]) for v in self.layout.stations},
                "waiting": sorted(self.ids[k] for k in waiting)}

    def statistics(self) -> dict:
        """The method's counters; empty until `start` (the method is reset only there)."""
        return dict(self.method.statistics()) if self.started else {}


def _extent(tab, sb: StampedState, claim) -> float:
    """A bound on the distance from ``sb``'s position to any point of ``claim`` (its intervals'
    farther end plus half their length: the triangle inequality)."""
    ext = 0.0
    for e, lo, hi in claim:
        ext = max(ext, max(tab.distance(sb.edge, sb.position, e, lo),
                           tab.distance(sb.edge, sb.position, e, hi)) + 0.5 * (hi - lo))
    return ext


class ClaimBook:
    """The claims of one control step: each AGV's ledger claim computed once, and the AGVs by edge.

    `LiveFleet.claims` tests, for a grant to AGV a, only the AGVs `candidates` lists: those whose
    position is within the grant's reach plus ``cap`` of a's (`near_positions.NearPositions`), and
    every AGV whose claim may extend farther than ``cap`` from its position (``wide``: a long
    ledger claim, or the envelope of an old state). Every other AGV b is farther than reach + cap
    from a, and its claim lies within cap of b's position, so the all-pairs test leaves it out as
    well: the claims are the same (`test/test_claim_index.py` checks it on random instances).

    Valid for one ``states`` mapping while only `LiveFleet._grant` changes the ledgers (it calls
    `refresh` for the AGV it granted to); a ledger that changed otherwise has its claim computed
    again (its version differs) but may be missing from ``wide``: make a new book.
    """

    def __init__(self, fleet: "LiveFleet", states, commanded=None):
        self.fleet, self.states = fleet, states
        self.mine = None if commanded is None else set(commanded)
        # agv -> since when this supervisor commands it, for the AGVs it took from another
        # (`LiveFleet.step`'s ``commanded`` as a mapping; -inf entries are left out).
        self.since = {} if not isinstance(commanded, Mapping) else {
            a: float(x) for a, x in commanded.items() if math.isfinite(float(x))}
        self._claims: dict = {}    # agv -> (ledger version, claim or None, extent)
        # Every AGV's own claim lies within this of its position, but for the ``wide`` ones: twice
        # the envelope of a fresh state (a ledger claim is at most a route, shorter than that).
        self.cap = 2.0 * fleet.envelope_radius(0.0, 0.0)
        ids = fleet.ids
        self.newest = max(states[b][0].stamp for b in ids)
        self.wide: set = set()
        self.near = None
        if fleet.claim_index:
            from agv_graph_control.control.near_positions import NearPositions

            self.near = NearPositions(fleet.layout, [states[b][0].edge for b in ids],
                                      [states[b][0].position for b in ids], fleet.edge_index)
        for b in ids:
            self.refresh(b)

    def ledger_claim(self, b: str) -> tuple:
        """``(claim, extent)`` of ``b``'s ledger (claim None: it holds an authority unknown here).

        An AGV taken from another region (``since``) whose held authority does not answer a state
        stamped after it was taken (plus 3 `LiveFleet.clock_bound`) counts as holding an unknown one:
        it may still take an authority of its old owner, which the ledger does not know (and which
        may have been cut by the yield rule against a claim this region's other AGVs no longer
        keep). Once it holds a newer one, every authority of the old owner is older: never taken.
        """
        led = self.fleet.ledgers[b]
        got = self._claims.get(b)
        if got is None or got[0] != led.version:
            sb, held = self.states[b]
            c = led.claim(self.fleet.graph, sb, held)
            if c is not None and b in self.since and held <= self.since[b] + 3.0 * self.fleet.clock_bound:
                c = None
            got = self._claims[b] = (led.version, c, None if c is None else _extent(tables(self.fleet.graph), sb, c))
        return got[1], got[2]

    def refresh(self, b: str) -> None:
        """Bound how far ``b``'s claim may extend from its position again (its ledger changed)."""
        sb, _ = self.states[b]
        c, ext = self.ledger_claim(b) if self.mine is None or b in self.mine else (None, None)
        # An envelope (or a yield-rule ball, smaller) answers a state at most as new as the newest.
        x = ext if c is not None else self.fleet.envelope_radius(self.newest, sb.stamp)
        if x > self.cap:
            self.wide.add(b)
        else:
            self.wide.discard(b)

    def candidates(self, a: str, st: StampedState, reach: float) -> list:
        """The AGVs other than ``a`` whose claims may come within ``reach`` of ``st``, in fleet order."""
        fleet = self.fleet
        if self.near is None:
            return [b for b in fleet.ids if b != a]
        ids = fleet.ids
        found = {ids[k] for k in self.near.within(st.edge, st.position, reach + self.cap)} | self.wide
        found.discard(a)
        return sorted(found, key=fleet.slot.__getitem__)


def ball(graph, edge: str, position: float, radius: float, edges=None) -> list:
    """Every point within along-graph distance ``radius`` of (edge, position), as a region
    (a list of (edge, lo, hi) intervals, the form of `AuthorityLedger.claim`). ``edges``: the
    edges to look at (default: the point's edge and those with an end within ``radius``; every
    edge of the graph gives the same region, `test_claim_index` checks it)."""
    tab = tables(graph)
    out = []
    if edges is None:
        t0, h0, length0 = tab.ends[edge]
        near = {edge}
        for v, off in ((t0, position), (h0, length0 - position)):
            for u in tab.vertices_within(v, radius - off + 1e-9)[1]:
                near.update(name for name, _ in tab.incident[u])
    else:
        near = set(edges)
    for name in sorted(near, key=tab.edge_rank.__getitem__):
        t, h, length = tab.ends[name]
        dt = tab.distance(edge, position, name, 0.0)
        dh = tab.distance(edge, position, name, length)
        if name == edge:
            out.append((name, max(0.0, position - radius), min(length, position + radius)))
        if dt < radius:
            out.append((name, 0.0, min(length, radius - dt)))
        if dh < radius:
            out.append((name, max(0.0, length - (radius - dh)), length))
    return out


def live_settings(**kwargs) -> LiveSettings:
    """`LiveSettings` from flat keyword arguments (fleet fields and live fields mixed)."""
    fleet_keys = set(FleetSettings.__dataclass_fields__)
    fleet = replace(FleetSettings(), **{k: v for k, v in kwargs.items() if k in fleet_keys})
    live = {k: v for k, v in kwargs.items() if k not in fleet_keys}
    return LiveSettings(fleet=fleet, **live).validated()
