"""The common fleet simulator every method runs in (docs/fleet_design.md sections 3 and 7).

State arrays, one entry per AGV: ``edge`` (index), ``dist`` (from the edge's tail), ``speed``
(signed: positive towards the head). Each fixed step of length ``dt`` the method returns a
`Command` (a signed speed along the current edge and the edge to take on reaching the vertex
ahead); the simulator clips it to ``max_speed`` and the acceleration limit, integrates, makes
the vertex transitions exactly (the rest of the step continues on the next edge), runs the
orders (arrival, dwell, next goal, assignment) and the common checks: collisions (along-graph
separation below delta), least separation, deadlock and livelock. Neighbours are found through
a `PositionIndex` (AGVs sorted by edge and distance), so a step costs O(N log N + E).
"""

from __future__ import annotations

import importlib
import math
import operator
import time
from abc import ABC, abstractmethod
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from .lanes import rest_to_rest_time
from .layout import FleetLayout, LayoutError
from .orders import OrderBook, OrderSpec, parse_orders

#: Positions within this distance of a vertex count as at the vertex.
AT_VERTEX_TOL = 1e-9
#: A gap counts as a collision when it is below the separation by more than this. The simulator
#: itself moves an AGV by up to `AT_VERTEX_TOL` when it snaps it to a vertex, so two AGVs that a
#: method keeps exactly at the separation can be brought up to 2 `AT_VERTEX_TOL` closer by the
#: simulator's rounding alone (prioritized planning, which plans gaps of exactly the separation,
#: showed a gap 1.0000000011e-9 short of it in campaign instance 300).
COLLISION_TOL = 2 * AT_VERTEX_TOL + 1e-12
#: Most steps of one run (10^7 s of simulated time at the default 0.1 s step: months).
MAX_STEPS = 10**8


class FleetMethodError(RuntimeError):
    """A method broke the rules of the simulator (an edge not at the vertex, a one-way lane
    travelled backwards); the message names the AGV."""


@dataclass(frozen=True)
class FleetSettings:
    """Physical and run settings shared by every method.

    Attributes
    ----------
    separation : float
        delta: least along-graph distance between any two AGVs (m).
    max_speed : float
        v_max (m/s).
    max_acceleration : float or None
        Acceleration limit (m/s^2); None: speeds change instantly.
    dwell : float
        tau: dwell at each pick and drop station (s).
    time_step : float
        Fixed integration step (s).
    duration : float
        Simulated time (s).
    seed : int
        Seed of the start stations (and of the order stream unless the orders give one).
    window : float or None
        W, the deadlock and livelock window (s); None: 5 (2 T(D) + 2 tau), D the largest
        distance between stations and T(D) its rest-to-rest time at v_max and the acceleration
        limit (five times the longest order, empty leg plus loaded leg).
    """

    separation: float = 1.0
    max_speed: float = 1.0
    max_acceleration: float | None = 0.5
    dwell: float = 2.0
    time_step: float = 0.1
    duration: float = 600.0
    seed: int = 0
    window: float | None = None

    def validated(self) -> "FleetSettings":
        """Check every field; `ValueError` naming the bad one."""
        for name in ("separation", "max_speed", "time_step", "duration"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        if not (math.isfinite(self.dwell) and self.dwell >= 0):
            raise ValueError(f"dwell must be a finite number >= 0, got {self.dwell!r}")
        if self.max_acceleration is not None and not (
                math.isfinite(self.max_acceleration) and self.max_acceleration > 0):
            raise ValueError(f"max_acceleration must be a positive number or None, got "
                             f"{self.max_acceleration!r}")
        if self.window is not None and not (math.isfinite(self.window) and self.window > 0):
            raise ValueError(f"window must be a positive number or None, got {self.window!r}")
        step = self.max_speed * self.time_step
        if step > self.separation * (1.0 + 1e-12):
            # The junction regions have radius delta: a longer step could pass one unseen.
            # The suggestion rounded down, so that it is taken (0.166667 for 1/6 was refused again).
            limit = self.separation / self.max_speed
            digits = 6 - int(math.floor(math.log10(limit)))
            shown = math.floor(limit * 10.0 ** digits) / 10.0 ** digits
            raise ValueError(f"time_step {self.time_step:.10g} s at max_speed {self.max_speed:.10g} m/s "
                             f"moves an AGV {step:.10g} m in one step, more than the separation "
                             f"{self.separation:.10g} m: give a time_step of at most "
                             f"{shown:.7g} s (or a lower max_speed)")
        if self.duration < self.time_step:
            raise ValueError(f"duration {self.duration:g} s is shorter than one time step "
                             f"({self.time_step:g} s): nothing would be simulated")
        steps = self.duration / self.time_step
        if steps > MAX_STEPS:
            raise ValueError(f"duration {self.duration:g} s at a time_step of "
                             f"{self.time_step:g} s is more than the {MAX_STEPS:.0e} steps a "
                             "run may have: "
                             f"give a duration of at most {MAX_STEPS * self.time_step:g} s "
                             "(or a longer time_step)")
        try:
            seed = operator.index(self.seed)
        except TypeError:
            seed = -1
        if isinstance(self.seed, bool) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        return self


@dataclass(frozen=True)
class Perturbation:
    """AGV ``agv`` is slowed to ``speed_factor`` of its commanded speed (0: stopped, at once)
    during ``[start, start + duration)``.

    With ``out_of_service`` the method is told so (`FleetState.out_of_service`), as the live
    controller tells it of a vehicle gone silent: an AGV that stands for an unknown time.
    """

    agv: int
    start: float
    duration: float
    speed_factor: float = 0.0
    out_of_service: bool = False


def random_perturbations(rng, agvs: int, duration: float, count: int,
                         longest: float = 20.0) -> tuple[Perturbation, ...]:
    """``count`` random stops and slow-downs (uniform start, length up to ``longest`` s)."""
    out = []
    for _ in range(count):
        out.append(Perturbation(int(rng.integers(agvs)), float(rng.uniform(0, duration)),
                                float(rng.uniform(0.5, longest)),
                                float(rng.choice([0.0, 0.25, 0.5]))))
    return tuple(out)


@dataclass
class Command:
    """What a method asks of every AGV for one step.

    Attributes
    ----------
    speed : ndarray, shape (N,)
        Signed speed along the current edge (positive: towards its head).
    next_edge : ndarray of int, shape (N,)
        Edge to continue on when the AGV reaches the vertex it is moving towards (it must be
        incident to that vertex); -1: stop at the vertex.
    """

    speed: np.ndarray
    next_edge: np.ndarray


class PositionIndex:
    """AGVs sorted by (edge, distance from tail): neighbours along the graph in O(log N).

    Attributes
    ----------
    order : ndarray of int
        AGV indices sorted by edge, then distance.
    rank : ndarray of int
        Inverse of ``order``.
    first, last : ndarray of int, shape (E,)
        The AGV nearest the tail / the head of each edge, -1 if the edge is empty.
    """

    def __init__(self, layout: FleetLayout, edge: np.ndarray, dist: np.ndarray):
        self.layout = layout
        n = len(edge)
        self.order = np.lexsort((dist, edge))
        self.rank = np.empty(n, dtype=int)
        self.rank[self.order] = np.arange(n)
        self.sorted_edge = edge[self.order]
        self.sorted_dist = dist[self.order]
        e = np.arange(layout.n_edges)
        self.start = np.searchsorted(self.sorted_edge, e, "left")
        self.stop = np.searchsorted(self.sorted_edge, e, "right")
        occupied = self.stop > self.start
        self.first = np.where(occupied, self.order[np.minimum(self.start, n - 1)], -1) \
            if n else np.full(layout.n_edges, -1)
        self.last = np.where(occupied, self.order[np.maximum(self.stop - 1, 0)], -1) \
            if n else np.full(layout.n_edges, -1)
        self.count = self.stop - self.start

    def neighbour_on_edge(self, agents: np.ndarray, towards_head: np.ndarray) -> np.ndarray:
        """The next AGV on the same edge in the given direction (-1 if none)."""
        r = self.rank[agents] + np.where(towards_head, 1, -1)
        n = len(self.order)
        ok = (r >= 0) & (r < n)
        rr = np.clip(r, 0, max(n - 1, 0))
        ok &= self.sorted_edge[rr] == self.sorted_edge[self.rank[agents]]
        return np.where(ok, self.order[rr], -1)

    def closest_pairs(self, threshold: float):
        """Least pairwise along-graph distance, and neighbouring pairs closer than ``threshold``.

        Exact when every edge is at least ``threshold`` long (a shorter path then passes at
        most one vertex): gaps between consecutive AGVs on an edge, and at each vertex the two
        AGVs nearest to it on different incident edges.

        Returns
        -------
        least : float
            inf with fewer than two AGVs.
        pairs : list of (int, int)
            Neighbours (consecutive on an edge, or the two nearest at a vertex) closer than
            ``threshold``, each as (smaller index, larger index); there is one whenever any
            pair is closer than ``threshold``.
        """
        lay = self.layout
        least = math.inf
        pairs: list[tuple[int, int]] = []
        se, sd, order = self.sorted_edge, self.sorted_dist, self.order
        if len(order) < 2:
            return least, pairs
        same = se[1:] == se[:-1]
        gaps = np.where(same, sd[1:] - sd[:-1], np.inf)
        if gaps.size:
            least = float(gaps.min())
            for k in np.flatnonzero(gaps < threshold):
                pairs.append(tuple(sorted((int(order[k]), int(order[k + 1])))))
        occ = np.flatnonzero(self.count > 0)
        vert = np.concatenate([lay.tail[occ], lay.head[occ]])
        d = np.concatenate([sd[self.start[occ]], lay.length[occ] - sd[self.stop[occ] - 1]])
        who = np.concatenate([self.first[occ], self.last[occ]])
        srt = np.lexsort((d, vert))
        vert, d, who = vert[srt], d[srt], who[srt]
        two = np.flatnonzero(vert[1:] == vert[:-1])
        # The two smallest records of a vertex are consecutive and the first of its group.
        head_of_group = np.ones(len(vert), dtype=bool)
        head_of_group[1:] = vert[1:] != vert[:-1]
        two = two[head_of_group[two]]
        if two.size:
            sums = d[two] + d[two + 1]
            least = min(least, float(sums.min()))
            for k in two[sums < threshold]:
                if who[k] != who[k + 1]:
                    pairs.append(tuple(sorted((int(who[k]), int(who[k + 1])))))
        return least, pairs


class FleetState:
    """What every method sees each step (read-only for methods).

    Attributes
    ----------
    layout : FleetLayout
    settings : FleetSettings
    t : float
    edge, dist, speed : ndarray, shape (N,)
    goal : ndarray of int
        Vertex of each AGV's current goal station (-1: no order).
    dwelling : ndarray of bool
        Docked at its goal for the dwell (its command is ignored).
    stopped : ndarray of bool
        Held by a perturbation this step.
    out_of_service : ndarray of bool
        Known to stand for an unknown time (a vehicle gone silent; a perturbation marked so):
        the method must not wait for it to move (docs/fleet_design.md 4.9).
    index : PositionIndex
        Of the current positions.
    """

    def __init__(self, layout: FleetLayout, settings: FleetSettings, edge, dist):
        self.layout = layout
        self.settings = settings
        self.t = 0.0
        self.edge = np.asarray(edge, dtype=int).copy()
        self.dist = np.asarray(dist, dtype=float).copy()
        self.speed = np.zeros(len(self.edge))
        self.goal = np.full(len(self.edge), -1, dtype=int)
        self.dwelling = np.zeros(len(self.edge), dtype=bool)
        self.stopped = np.zeros(len(self.edge), dtype=bool)
        self.out_of_service = np.zeros(len(self.edge), dtype=bool)
        self.index = PositionIndex(layout, self.edge, self.dist)

    @property
    def n(self) -> int:
        return len(self.edge)

    def vertex_ahead(self) -> np.ndarray:
        """The vertex each AGV moves towards (head if speed >= 0, else tail)."""
        lay = self.layout
        return np.where(self.speed >= 0, lay.head[self.edge], lay.tail[self.edge])

    def at_vertex(self) -> np.ndarray:
        """The vertex each AGV stands on, -1 in an edge's interior."""
        lay = self.layout
        ln = lay.length[self.edge]
        return np.where(self.dist <= AT_VERTEX_TOL, lay.tail[self.edge],
                        np.where(self.dist >= ln - AT_VERTEX_TOL, lay.head[self.edge], -1))


class FleetMethod(ABC):
    """A fleet controller: the interface every method (field, zones, prioritized, pibt) implements.

    The simulator calls `reset` once, then `command` every step. A method reads the state
    (positions, speeds, goals, the position index, the layout's routing tables) and must not
    change it.
    """

    #: The method's name in `METHODS` and in results.
    name: str = ""

    def refusal(self, layout: FleetLayout, agvs: int, settings: FleetSettings) -> str | None:
        """Why this method refuses the instance (beyond the layout's own limits), or None."""
        return None

    @abstractmethod
    def reset(self, layout: FleetLayout, state: FleetState, settings: FleetSettings) -> None:
        """Prepare for a run from ``state`` (every AGV docked at a distinct station)."""

    @abstractmethod
    def command(self, t: float, state: FleetState) -> Command:
        """The command for the step from ``t`` to ``t + settings.time_step``."""

    def statistics(self) -> dict:
        """Method-specific counters reported in `FleetResult.extra`."""
        return {}


#: name -> "module:Class" of every method, imported on first use (peers add theirs here).
METHODS: dict[str, str] = {
    "field": "agv_graph_control.fleet.field_method:FieldMethod",
    "zones": "agv_graph_control.fleet.zones:ZonesMethod",
    "zones_oneway": "agv_graph_control.fleet.zones:OneWayZonesMethod",
    "prioritized": "agv_graph_control.fleet.prioritized:PrioritizedMethod",
    "pibt": "agv_graph_control.fleet.pibt:PibtMethod",
}


def register_method(name: str, target: str) -> None:
    """Add (or replace) a method: ``target`` is ``"package.module:ClassName"``."""
    if ":" not in target:
        raise ValueError(f"method target {target!r} must be 'module:ClassName'")
    METHODS[str(name)] = target


def make_method(name: str, **kwargs) -> FleetMethod:
    """A new instance of the method called ``name``; `ValueError` listing the known names."""
    if isinstance(name, FleetMethod):
        return name
    try:
        target = METHODS[name]
    except KeyError:
        raise ValueError(f"unknown fleet method {name!r}; choose one of "
                         f"{', '.join(METHODS)}") from None
    module, _, cls = target.partition(":")
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        raise ValueError(f"fleet method {name!r} is not available ({exc})") from None
    return getattr(mod, cls)(**kwargs)


@dataclass
class FleetResult:
    """Metrics of one run (docs/fleet_design.md section 7; the JSON of ``agv simulate fleet``)."""

    method: str
    layout: str
    agvs: int
    duration: float
    time_step: float
    separation: float
    max_speed: float
    max_acceleration: float | None
    dwell: float
    seed: int
    orders_completed: int
    throughput: float
    warmup: float
    warmup_reached: bool
    mean_order_time: float | None
    max_order_time: float | None
    max_wait: float
    collisions: int
    min_separation: float | None
    deadlock: bool
    livelock: bool
    protective_stops: int
    window: float
    steps: int
    wall_time: float
    upper_bound_throughput: float | None = None
    #: Whether the run was longer than the window W: a deadlock or livelock is "no progress for
    #: W", so a shorter run cannot show one and its deadlock and livelock read False unjudged.
    liveness_judged: bool = False
    orders_listed: int | None = None
    all_orders_completed_at: float | None = None
    extra: dict = field(default_factory=dict)
    trajectory: dict | None = field(default=None, repr=False)

    def as_dict(self) -> dict:
        """Plain JSON-ready dict (the trajectory left out)."""
        out = asdict(self)
        out.pop("trajectory")
        return out

    @property
    def stuck(self) -> tuple[str, ...]:
        """``"deadlock"``, ``"livelock"``: those the run had (empty when it had neither)."""
        return tuple(w for w, flag in (("deadlock", self.deadlock), ("livelock", self.livelock)) if flag)


def start_stations(layout: FleetLayout, agvs: int, seed: int) -> np.ndarray:
    """Distinct random start stations (indices into ``layout.stations``)."""
    rng = np.random.default_rng(seed)
    return rng.permutation(len(layout.stations))[:agvs]


def docked_positions(layout: FleetLayout, stations: np.ndarray):
    """(edge, dist) of AGVs docked at the given stations (the station end of its edge)."""
    verts = layout.stations[stations]
    edge = np.empty(len(verts), dtype=int)
    dist = np.empty(len(verts))
    for k, v in enumerate(verts):
        e = int(np.flatnonzero((layout.tail == v) | (layout.head == v))[0])
        edge[k] = e
        dist[k] = 0.0 if layout.tail[e] == v else layout.length[e]
    return edge, dist


def default_window(layout: FleetLayout, settings: FleetSettings) -> float:
    """W = 5 (2 T(D) + 2 tau): five longest orders, D the largest along-graph distance between
    stations and T(D) its rest-to-rest time at v_max and the acceleration limit."""
    d = layout.station_distances()
    big = float(np.max(d[np.isfinite(d)])) if d.size else 0.0
    leg = float(rest_to_rest_time(big, settings.max_speed, settings.max_acceleration))
    return 5.0 * (2.0 * leg + 2.0 * settings.dwell)


class Simulator:
    """One run: the state, the orders, the method, the checks. `run` or `step` it.

    Raises
    ------
    LayoutError
        The layout, fleet size or method refuses the instance (the message says why).
    """

    def __init__(self, layout: FleetLayout, method: FleetMethod, agvs: int,
                 orders: OrderSpec | str = "random:0", settings: FleetSettings | None = None,
                 perturbations=(), record_every: float | None = None):
        self.settings = settings = (settings or FleetSettings()).validated()
        self.layout = layout
        why = layout.refusal(agvs, settings.separation)
        if why is None:
            why = method.refusal(layout, agvs, settings)
        if why is not None:
            raise LayoutError(why)
        if not isinstance(orders, OrderSpec):
            orders = parse_orders(orders, layout, agvs)
        self.method = method
        self.starts = start_stations(layout, agvs, settings.seed)
        edge, dist = docked_positions(layout, self.starts)
        self.state = FleetState(layout, settings, edge, dist)
        self.orders = OrderBook(layout, orders, self.starts)
        self.state.goal[:] = self.orders.goal
        self.dwell_left = np.zeros(agvs)
        self.perturbations = tuple(perturbations)
        self.window = settings.window or default_window(layout, settings)
        n = agvs
        self.odometer = np.zeros(n)
        self.mark_odometer = np.zeros(n)  # odometer when it last advanced by delta
        self.mark_time = np.zeros(n)
        self.progress_time = np.zeros(n)
        self.wait_start = np.full(n, np.nan)
        self.max_wait = 0.0
        self.deadlock = False
        self.livelock = False
        self.collisions = 0
        self.active_pairs: set = set()
        self.min_sep = math.inf
        self.protective_stops = 0
        self.steps = 0
        self.warm_time: float | None = None
        self.record_every = record_every
        self.trajectory = {"t": [], "edge": [], "dist": [], "goal": []} if record_every else None
        self._next_record = 0.0
        method.reset(layout, self.state, settings)
        self._arrivals()
        self._check()

    # ------------------------------------------------------------------ one step
    def step(self) -> None:
        st, s = self.state, self.settings
        dt = s.time_step
        cmd = self.method.command(st.t, st)
        v_cmd = np.clip(np.asarray(cmd.speed, dtype=float), -s.max_speed, s.max_speed)
        nxt = np.asarray(cmd.next_edge, dtype=int)
        st.stopped[:] = False
        factor = np.ones(st.n)
        st.out_of_service[:] = False
        for p in self.perturbations:
            if p.start <= st.t < p.start + p.duration:
                factor[p.agv] = min(factor[p.agv], p.speed_factor)
                st.out_of_service[p.agv] |= p.out_of_service
        st.stopped = factor < 1.0
        v = v_cmd
        if s.max_acceleration is not None:
            dv = s.max_acceleration * dt
            v = np.clip(v, st.speed - dv, st.speed + dv)
        # v - dv + dv is not always v in floating point: a commanded stop could leave 1e-15 m/s
        # after the acceleration clip and creep past a vertex by 1e-16 m. A stop is a stop.
        v = np.where((v_cmd == 0.0) & (np.abs(v) < 1e-12), 0.0, v)
        v = np.where(st.stopped, v * factor, v)
        v = np.where(st.stopped & (factor == 0.0), 0.0, v)
        v[st.dwelling] = 0.0
        moving_before = np.abs(st.speed) > 1e-9
        lay = self.layout
        bad = lay.one_way[st.edge] & (v < -1e-12)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise FleetMethodError(f"{self.method.name}: AGV {i} drives backwards on one-way "
                                   f"edge '{lay.edge_names[st.edge[i]]}'")
        self.odometer += np.abs(v) * dt
        st.dist = st.dist + v * dt
        st.speed = v
        self._transitions(nxt)
        st.t = round(st.t + dt, 12)
        self.steps += 1
        st.index = PositionIndex(lay, st.edge, st.dist)
        stopped_now = (np.abs(st.speed) <= 1e-9) & moving_before & ~st.dwelling
        stopped_now &= st.at_vertex() != st.goal
        self.protective_stops += int(np.count_nonzero(stopped_now & (st.goal >= 0)))
        self._dwell(dt)
        self._arrivals()
        self._check()
        if self.trajectory is not None and st.t >= self._next_record - 1e-9:
            self._next_record += self.record_every
            self.trajectory["t"].append(st.t)
            self.trajectory["edge"].append(st.edge.copy())
            self.trajectory["dist"].append(st.dist.copy())
            self.trajectory["goal"].append(st.goal.copy())

    def _transitions(self, nxt: np.ndarray) -> None:
        st, lay = self.state, self.layout
        for _ in range(8):
            ln = lay.length[st.edge]
            # Overshoots within the tolerance of a vertex are rounding: the AGV is at the vertex.
            st.dist = np.where((st.dist < 0.0) & (st.dist >= -AT_VERTEX_TOL), 0.0, st.dist)
            st.dist = np.where((st.dist > ln) & (st.dist <= ln + AT_VERTEX_TOL), ln, st.dist)
            over = (st.dist > ln) | (st.dist < 0.0)
            if not over.any():
                return
            for i in np.flatnonzero(over):
                e = st.edge[i]
                at_head = st.dist[i] > ln[i]
                vertex = lay.head[e] if at_head else lay.tail[e]
                rest = st.dist[i] - ln[i] if at_head else -st.dist[i]
                f = int(nxt[i])
                if f < 0 or f == e:
                    st.dist[i] = ln[i] if at_head else 0.0
                    st.speed[i] = 0.0
                    continue
                if lay.tail[f] != vertex and lay.head[f] != vertex:
                    raise FleetMethodError(
                        f"{self.method.name}: AGV {i} reaches vertex '{lay.vertex_names[vertex]}'"
                        f" and is sent onto edge '{lay.edge_names[f]}', which does not touch it")
                forward = lay.tail[f] == vertex
                if not forward and lay.one_way[f]:
                    raise FleetMethodError(f"{self.method.name}: AGV {i} is sent backwards onto "
                                           f"one-way edge '{lay.edge_names[f]}'")
                speed = abs(st.speed[i])
                st.edge[i] = f
                st.dist[i] = min(rest, lay.length[f]) if forward else max(lay.length[f] - rest, 0.0)
                st.speed[i] = speed if forward else -speed
                nxt[i] = -1

    def _dwell(self, dt: float) -> None:
        st = self.state
        if not st.dwelling.any():
            return
        self.dwell_left[st.dwelling] -= dt
        done = np.flatnonzero(st.dwelling & (self.dwell_left <= 1e-9))
        for i in done:
            st.dwelling[i] = False
            if self.orders.visited(int(i), st.t) and self.warm_time is None \
                    and self.orders.completed_per_agv.min() >= 2:
                self.warm_time = st.t
            st.goal[i] = self.orders.goal[i]
            self.progress_time[i] = st.t

    def _arrivals(self) -> None:
        st = self.state
        here = st.at_vertex()
        arrive = np.flatnonzero(~st.dwelling & (st.goal >= 0) & (here == st.goal))
        for i in arrive:
            st.speed[i] = 0.0
            st.dwelling[i] = True
            self.dwell_left[i] = self.settings.dwell
            self.progress_time[i] = st.t
        if arrive.size and self.settings.dwell <= 0:
            self._dwell(0.0)

    def _check(self) -> None:
        st, s = self.state, self.settings
        least, pairs = st.index.closest_pairs(s.separation - COLLISION_TOL)
        self.min_sep = min(self.min_sep, least)
        now = set(pairs)
        self.collisions += len(now - self.active_pairs)
        self.active_pairs = now
        advanced = self.odometer - self.mark_odometer >= s.separation
        self.mark_odometer[advanced] = self.odometer[advanced]
        self.mark_time[advanced] = st.t
        pending = (st.goal >= 0) & ~st.dwelling
        self.mark_time[~pending] = st.t
        self.mark_odometer[~pending] = self.odometer[~pending]
        self.progress_time[st.goal < 0] = st.t
        if np.any(st.t - self.mark_time > self.window):
            self.deadlock = True
        if np.any((st.t - self.progress_time > self.window) & (st.t - self.mark_time <= self.window)):
            self.livelock = True
        still = pending & (np.abs(st.speed) <= 1e-9)
        newly = still & np.isnan(self.wait_start)
        self.wait_start[newly] = st.t
        self.wait_start[~still] = np.nan
        if still.any():
            self.max_wait = max(self.max_wait, float(np.nanmax(st.t - self.wait_start[still])))

    # ------------------------------------------------------------------ whole run
    def run(self) -> FleetResult:
        """Step until the duration is reached; the metrics."""
        t0 = time.perf_counter()
        n_steps = int(round(self.settings.duration / self.settings.time_step))
        for _ in range(n_steps):
            self.step()
        return self.result(time.perf_counter() - t0)

    def result(self, wall_time: float = 0.0) -> FleetResult:
        """The metrics so far (docs/fleet_design.md section 7)."""
        st, s, ob = self.state, self.settings, self.orders
        t_end = st.t
        # Warm-up: until every AGV has completed two orders, but at most half the run.
        warm, reached = 0.5 * t_end, False
        if self.warm_time is not None and self.warm_time <= 0.5 * t_end:
            warm, reached = self.warm_time, True
        times = np.asarray(ob.completed_times)
        after = int(np.count_nonzero(times > warm))
        span = t_end - warm
        throughput = after / span if span > 0 else 0.0
        ot = np.asarray(ob.order_times)
        # A finite list of orders (an orders file): how many, and when the last one completed.
        listed = len(ob.spec.pairs) if ob.spec.kind == "pairs" else None
        done_at = float(times.max()) if listed is not None and times.size >= listed else None
        return FleetResult(
            method=self.method.name, layout=self.layout.name, agvs=st.n, duration=t_end,
            time_step=s.time_step, separation=s.separation, max_speed=s.max_speed,
            max_acceleration=s.max_acceleration, dwell=s.dwell, seed=s.seed,
            orders_completed=len(times), throughput=throughput, warmup=warm,
            warmup_reached=reached,
            mean_order_time=float(ot.mean()) if ot.size else None,
            max_order_time=float(ot.max()) if ot.size else None,
            max_wait=self.max_wait, collisions=self.collisions,
            min_separation=None if math.isinf(self.min_sep) else self.min_sep,
            deadlock=self.deadlock, livelock=self.livelock,
            protective_stops=self.protective_stops, window=self.window, steps=self.steps,
            wall_time=wall_time, liveness_judged=t_end > self.window, orders_listed=listed,
            all_orders_completed_at=done_at,
            extra=dict(self.method.statistics()),
            trajectory=self.trajectory)


def simulate(layout, method, agvs: int, orders="random:0", duration: float | None = None,
             separation: float | None = None, dwell: float | None = None,
             seed: int | None = None, settings: FleetSettings | None = None,
             perturbations=(), record_every: float | None = None) -> FleetResult:
    """Run ``method`` with ``agvs`` AGVs on ``layout`` and return the metrics.

    Parameters
    ----------
    layout : FleetLayout, GuidePathGraph or str
    method : str or FleetMethod
        A name of `METHODS` or an instance.
    agvs : int
    orders : str or OrderSpec
        ``random:SEED`` or the path of an orders file (`fleet.orders`).
    duration, separation, dwell, seed : optional
        Override the fields of ``settings`` (default `FleetSettings()`).
    perturbations : sequence of Perturbation
    record_every : float, optional
        Record positions and goals every this many seconds into ``result.trajectory``.

    Raises
    ------
    LayoutError, OrderError
        The instance is refused (the message says why).
    """
    if not isinstance(layout, FleetLayout):
        layout = FleetLayout(layout)
    s = settings or FleetSettings()
    over = {k: v for k, v in (("duration", duration), ("separation", separation),
                              ("dwell", dwell), ("seed", seed)) if v is not None}
    s = replace(s, **over)
    sim = Simulator(layout, make_method(method), agvs, orders, s, perturbations, record_every)
    return sim.run()
