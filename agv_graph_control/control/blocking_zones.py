"""Blocking-zone control, the industry baseline, as a live controller (mode ``blocking_zones``).

Zones. The junction zone J holds v0 and every point within ``junction_radius``
of it; each edge beyond J is one zone (or ``segments`` equal zones). At most
one AGV holds a zone. An AGV enters only a free zone and holds it until it has
wholly left it. Deadlock-free reservation order: J is reserved only together
with the zone the AGV leaves it by, so no AGV ever waits inside J; an AGV that
must wait stops ``margin`` before the zone it waits for; and when each AGV
needs the edge the other one sits on (a swap), x yields to y by stepping onto
the third edge (the siding) first.

Sequencing. The controller realizes a word letter by letter. In the zone of
letter w_p it waits the dwell tau (the AGV not docked meanwhile moves towards
its next goal); then the AGVs docked in w_p that are not docked at the same
vertex in w_{p+1} leave together, and the AGVs docked in w_{p+1} wait at a
gate ``gate`` before their dock and dock together once every leaving AGV is
off its dock. So no zone other than w_{p+1} is touched in between. An AGV that
is not docked in w_{p+1} parks at the gate of its next dock, unless the other
AGV needs that edge, in which case it parks just outside J on a free edge.

:class:`BlockingZoneController` is a live controller (``observe`` then
``velocity``, like `agv_graph_control.control.live_field.LiveField`; not a pure field). The zones themselves, their one check and the legs an AGV
drives are `agv_graph_control.control.zone_layout` (re-exported here). Its exact grid
simulation and the best period any zone controller could achieve are the baseline's measuring
side, `agv_graph_control.baselines.blocking_zones`.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from agv_graph_control.control.zone_layout import (ARGUMENT_NAMES, JUNCTION, ZoneLayout,  # noqa: F401  (re-exported)
                                                   _advance, _legs, _Route, check_zone_layout)
from agv_graph_control.grammar.symbols import SYMBOLS, symbol_docks
from agv_graph_control.grammar.words import format_word, parse_word
from agv_graph_control.ygraph.configuration import normalize
from agv_graph_control.ygraph.field import FieldValue

#: Zone entries and violations a live controller remembers.
HISTORY = 1000

_SYMBOL_OF = {symbol_docks(k): k for k in range(len(SYMBOLS))}


class BlockingZoneController:
    """The reactive blocking-zone controller for a word (a live controller with latched reservations).

    Not a pure field: its state (phase, reservations, routes) is that of one live pair, updated by
    :meth:`observe`; :meth:`velocity` gives the velocities towards the stop points it planned. It
    has the methods of `agv_graph_control.control.live_field.LiveField` (``mode`` is None: it has
    no latched mode array; ``lyapunov`` is NaN), so `control.modes.YFieldController` drives it.

    Parameters
    ----------
    word : str or sequence of int
        The word to realize, e.g. ``"(x1)(y1)"``.
    dwell : float
        tau, the least time in each letter's zone.
    separation : float
        delta; the junction radius must be at least delta (then one zone per edge keeps the
        AGVs delta apart).
    junction_radius : float
        Radius of J along each edge.
    segments : int
        Zones per edge beyond J.
    speed : float
        Speed limit, edge lengths per time unit.
    gate, margin : float
        Distance before a dock where an AGV waits to dock, and before a zone where it waits for it.
    dock_tol : float
        An AGV is docked at v_i when at distance >= 1 - dock_tol on e_i.
    tol : float
        Position tolerance of the controller's comparisons.
    slow_distance : float
        Within this distance of its stop point an AGV slows down linearly (never below
        10 % of ``speed``); 0 for bang-bang speeds (the exact grid simulation).

    Notes
    -----
    The discrete state (word phase, entry time of the current zone, reserved zones,
    latched siding) lives in the object: call :meth:`observe` at every tick, then
    :meth:`velocity`. It is not a batch field: :meth:`evaluate` follows the plan made by
    the last :meth:`observe` for one system.
    """

    name = "blocking_zones"

    def __init__(self, word, dwell: float = 0.0, separation: float = 0.1, junction_radius: float = 0.1,
                 segments: int = 1, speed: float = 1.0, gate: float = 0.02, margin: float = 0.02,
                 dock_tol: float = 1e-3, tol: float = 1e-6, slow_distance: float = 0.0):
        self.letters = parse_word(word)
        if len(set(self.letters)) != len(self.letters):
            raise ValueError(f"word {format_word(self.letters)} repeats a letter; blocking-zone control "
                             "realizes words of distinct letters")
        if dwell < 0 or speed <= 0:
            raise ValueError(f"dwell must be >= 0 and speed > 0, got dwell {dwell}, speed {speed}")
        check_zone_layout(separation, junction_radius, gate, dock_tol)
        self.layout = ZoneLayout(junction_radius, segments, tol)
        self.dwell, self.separation, self.speed = float(dwell), float(separation), float(speed)
        self.gate, self.margin, self.dock_tol, self.tol = gate, margin, dock_tol, tol
        self.slow_distance = slow_distance
        self.docks = [symbol_docks(k) for k in self.letters]
        self.reset()

    @property
    def text(self) -> str:
        """Canonical spelling of the word."""
        return format_word(self.letters)

    # ----------------------------------------------------------------- state
    #: A live controller has no mode array (the one of `LiveField`).
    mode = None

    def reset(self) -> None:
        """Forget the phase, the reservations and the history."""
        self.phase = None          # index of the letter last reached
        self.t_enter = 0.0         # when its zone was entered
        self.entries = deque(maxlen=HISTORY)     # (time, letter index) of the last zone entries
        self.violations = deque(maxlen=HISTORY)  # (time, symbol) of the last zones touched out of order
        self.ahead = [set(), set()]
        self.siding = [0, 0]
        self.routes = [None, None]
        self._pos = None
        self._symbol = -1

    def held(self, v: int) -> set:
        """Zones held by AGV v (0 = x, 1 = y): the one it is in and those it reserved."""
        e, d = self._pos[v]
        return {self.layout.zone(e, d)} | self.ahead[v]

    def _dock(self, pos) -> int:
        e, d = pos
        return e if e and d >= 1.0 - self.dock_tol else 0

    def _next_dock(self, v: int, start: int):
        """Edge of the first dock of AGV v in the letters after index ``start`` (cyclically)."""
        n = len(self.letters)
        for j in range(1, n + 1):
            e = self.docks[(start + j) % n][v]
            if e:
                return e
        return None

    # --------------------------------------------------------------- observe
    def observe(self, t, ix, a, iy, b, *, normalized: bool = False) -> None:
        """Update the phase, the reservations and the plan from the configuration at time t
        (``normalized``: already normalized, as a live controller's step does once)."""
        if not normalized:
            ix, a, iy, b = normalize(ix, a, iy, b)
        ix, a, iy, b = (np.asarray(z).reshape(()) for z in (ix, a, iy, b))
        pos = [(int(ix), float(a)), (int(iy), float(b))]
        self._pos = pos
        sym = self._symbol_at(pos)
        self._symbol = sym
        n = len(self.letters)
        if self.phase is None:
            self.phase = self.letters.index(sym) if sym in self.letters else -1
            self.t_enter = t
            if sym in self.letters:
                self.entries.append((t, self.phase))
        elif sym >= 0:
            nxt = (self.phase + 1) % n
            if sym == self.letters[nxt]:
                self.phase, self.t_enter = nxt, t
                self.entries.append((t, nxt))
            elif self.phase < 0 or sym != self.letters[self.phase]:
                self.violations.append((t, sym))
        self._plan(t)

    def _symbol_at(self, pos) -> int:
        return _SYMBOL_OF.get((self._dock(pos[0]), self._dock(pos[1])), -1)

    def _plan(self, t) -> None:
        n = len(self.letters)
        p = self.phase
        cur = self.letters[p] if p >= 0 else -1
        nxt = (p + 1) % n
        want = self.docks[nxt]
        dwelling = cur >= 0 and self._symbol == cur and t - self.t_enter < self.dwell - self.tol
        pos = self._pos
        lay = self.layout
        dock_now = [self._dock(pos[0]), self._dock(pos[1])]
        was = self.docks[p] if p >= 0 else (0, 0)
        # An AGV docked at the same vertex in both letters must still undock and redock when the
        # other one moves from one dock to another: else the zone of it alone is touched between.
        moves_dock = [was[v] != 0 and want[v] != 0 and was[v] != want[v] for v in (0, 1)]
        redock = [was[v] != 0 and was[v] == want[v] and moves_dock[1 - v] for v in (0, 1)]
        leaving = [dock_now[v] != 0 and (dock_now[v] != want[v] or redock[v]) for v in (0, 1)]

        def in_edge_zone(v):
            return lay.zone(*pos[v]) != JUNCTION

        targets = [None, None]
        for v in (0, 1):
            if want[v]:
                targets[v] = (want[v], 1.0)
        # Dockers wait at the gate until every leaving AGV is off its dock, and dock together.
        dockers = [v for v in (0, 1) if want[v] and (dock_now[v] != want[v] or redock[v])]
        may_dock = not dwelling and not any(leaving)
        if len(dockers) == 2:
            may_dock &= all(pos[v][0] == want[v] and pos[v][1] >= 1.0 - self.gate - self.tol for v in (0, 1))
        if not may_dock:
            for v in dockers:
                targets[v] = (want[v], 1.0 - self.gate)
        # Swap: each docker sits on the edge the other one needs; x yields onto the siding.
        if len(dockers) == 2 and all(in_edge_zone(v) for v in (0, 1)) \
                and pos[0][0] == want[1] and pos[1][0] == want[0]:
            self.siding[0] = 6 - pos[0][0] - pos[1][0]
        for v in (0, 1):
            if self.siding[v]:
                o = 1 - v
                if want[v] and in_edge_zone(o) and pos[o][0] == want[v]:
                    targets[v] = self._park_on(v, self.siding[v])
                else:
                    self.siding[v] = 0
        # An AGV not docked in the next letter parks at the gate of its next dock, or, if the
        # other AGV needs that edge, just outside J on an edge the other one does not need.
        for v in (0, 1):
            if targets[v] is not None:
                continue
            o = 1 - v
            excluded = {want[o]}
            if pos[v][0] == want[o] and pos[o][0]:
                excluded.add(pos[o][0])  # it must vacate the other's goal edge, not swap into its edge
            desired = self._next_dock(v, nxt)
            if desired is not None and desired not in excluded:
                targets[v] = (desired, 1.0 - self.gate)
            else:
                free = [e for e in ((pos[v][0],) if pos[v][0] else ()) + (1, 2, 3) if e not in excluded]
                targets[v] = self._park_on(v, free[0])

        # Two AGVs on one edge whose routes cross (a fin): the inner one steps aside first.
        e = pos[0][0]
        if e and e == pos[1][0]:
            inner = 0 if pos[0][1] < pos[1][1] else 1
            outer = 1 - inner
            ti, to = targets[inner], targets[outer]
            crosses = (ti[0] == e and ti[1] > pos[outer][1]) or to[0] != e or to[1] < pos[inner][1]
            if crosses:
                targets[inner] = (self._free_edge(inner, (e, to[0])), lay.radius + self.margin)
        # No AGV waits inside J: one there whose way out is held (only after a start inside J)
        # leaves by a free edge zone.
        for v in (0, 1):
            o = 1 - v
            if lay.zone(*pos[v]) == JUNCTION and not self.ahead[v]:
                legs = _legs(pos[v], targets[v])
                out = [z for e2, d0, d1 in legs for _, z in lay.crossings(e2, d0, d1)]
                if out and out[0] in self.held(o):
                    targets[v] = (self._free_edge(v, (pos[o][0], targets[o][0])), lay.radius + self.margin)
        for v in (0, 1):
            if leaving[v] and dwelling:
                targets[v] = pos[v]  # the dwell is not over: stay docked
        # Reservations ahead are renewed every tick; inside J only the exit zone is kept.
        for v in (0, 1):
            if lay.zone(*pos[v]) == JUNCTION:
                self.ahead[v] = {z for z in self.ahead[v] if z != JUNCTION}
            else:
                self.ahead[v] = set()
        for v in (1, 0):  # y reserves first
            self.routes[v] = self._route(v, targets[v])

    def _free_edge(self, v: int, avoid) -> int:
        """An edge whose first zone beyond J the other AGV does not hold, avoiding ``avoid`` if possible."""
        held_o = self.held(1 - v)
        lay = self.layout
        ok = [e for e in (1, 2, 3) if lay.zone(e, lay.radius + 2 * self.margin) not in held_o]
        best = [e for e in ok if e not in avoid]
        return (best or ok or [e for e in (1, 2, 3) if e not in avoid])[0]

    def _park_on(self, v: int, edge: int):
        e, d = self._pos[v]
        r = self.layout.radius
        if e == edge and d > r + self.tol:
            return (edge, min(d, 1.0 - self.gate))
        return (edge, r + self.margin)

    def _route(self, v: int, target) -> _Route:
        """Route of AGV v to its target, and how far it may go: up to a zone it does not hold."""
        pos = self._pos[v]
        legs = _legs(pos, target)
        # An AGV inside J leaves it by the zone it reserved on entry.
        if self.ahead[v] and self.layout.zone(*pos) == JUNCTION:
            exit_zone = next(iter(self.ahead[v]))
            exit_edge = (exit_zone - 1) // self.layout.segments + 1
            if not legs or legs[-1][0] != exit_edge:
                target = (exit_edge, self.layout.radius + self.margin)
                legs = _legs(pos, target)
        route = _Route(legs, 0.0, target)
        held_o = self.held(1 - v)
        crossings = []
        off = 0.0
        for e, d0, d1 in legs:
            crossings += [(off + c, z) for c, z in self.layout.crossings(e, d0, d1)]
            off += abs(d1 - d0)
        stop = off
        mine = self.held(v)
        for i, (c, z) in enumerate(crossings):
            if z in mine:
                continue
            need = {z}
            if z == JUNCTION and i + 1 < len(crossings):
                need.add(crossings[i + 1][1])
            if need & held_o or c - self.margin > self.tol:
                stop = max(0.0, c - self.margin)
                break
            self.ahead[v] |= need
            mine |= need
        route.stop = stop
        return route

    # --------------------------------------------------------------- velocity
    def evaluate(self, ix, a, iy, b, side, mode) -> FieldValue:
        """Velocities towards the stop points planned by the last :meth:`observe`.

        Where a configuration has an AGV at v0 that the plan routes through v0 (as the
        supervisor asks, to continue a motion past the vertex), the AGV leaves on its
        route's next edge if its stop point lies beyond v0.
        """
        return self._evaluate_normalized(*normalize(ix, a, iy, b), side, mode)

    def _evaluate_normalized(self, ix, a, iy, b, side, mode) -> FieldValue:
        da, db = np.zeros(a.shape), np.zeros(a.shape)
        ex, ey = np.zeros(a.shape, dtype=np.int64), np.zeros(a.shape, dtype=np.int64)
        if self.routes[0] is None:
            return FieldValue(da, db, ex, ey)
        for v, (dv, ev, idx) in enumerate(((da, ex, ix), (db, ey, iy))):
            route = self.routes[v]
            if not route.legs or route.stop <= self.tol:
                continue
            speed = self.speed
            if self.slow_distance > 0:
                speed *= min(1.0, max(0.1, route.stop / self.slow_distance))
            e, d0, d1 = route.legs[0]
            dv[...] = math.copysign(speed, d1 - d0)
            if d0 == 0:
                ev[...] = e
            elif len(route.legs) > 1:
                # the AGV placed at v0: it continues on the second leg if allowed past v0
                beyond = route.stop > abs(d1 - d0) + self.tol
                at_v0 = idx == 0
                dv[at_v0] = speed if beyond else 0.0
                ev[at_v0] = route.legs[1][0] if beyond else 0
        return FieldValue(da, db, ex, ey)

    def lyapunov(self, ix, a, iy, b, mode=None) -> np.ndarray:
        """None known: NaN (a reactive controller without a Lyapunov function)."""
        return np.full(np.broadcast(np.asarray(a), np.asarray(b)).shape, np.nan)

    def velocity(self, ix, a, iy, b, side=None, mode=None, *, normalized: bool = False) -> FieldValue:
        """Velocities of the live system (after :meth:`observe`; ``normalized`` as there)."""
        if normalized:
            return self._evaluate_normalized(np.asarray(ix), np.asarray(a, float), np.asarray(iy),
                                             np.asarray(b, float), None, None)
        return self.evaluate(ix, a, iy, b, None, None)
