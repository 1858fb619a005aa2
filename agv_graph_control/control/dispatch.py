"""Transport orders of the ROS fleet: validation, assignment, states, persistence (pure Python).

The dispatcher node (`agv_graph_control.nodes.dispatcher`) is a thin adapter over
`OrderQueue`. An order is ``(pick station, drop station)``; its state is one of
`ORDER_STATES`:

``queued`` (accepted, no AGV yet) -> ``assigned`` (an AGV drives to the pick station) ->
``picking`` (dwelling at the pick station) -> ``carrying`` (picked, driving to the drop
station and dwelling there) -> ``done``; or ``failed`` with the reason (cancelled, its AGV
silent for longer than ``agv_timeout``). An impossible order (unknown station, pick equal to
drop, drop unreachable from pick) is refused at submission with the reason and never
queued.

Order ids: a submitted order may bring its own (``"id"``: a non-empty string, or an integer
kept as its decimal text); without one it gets the next free ``o<N>``, and the stream's orders
get the next free ``g<N>``. An automatic id skips every id already known, whoever gave it, so
no id is ever given twice and a user's ``"o3"`` blocks nothing. An id already known, any other
id (a fraction, NaN, an object, ``""``) and unknown keys are refused with the reason.

Assignment is the simulator's (`agv_graph_control.fleet.orders.OrderBook`): the queued
orders go to the idle AGVs by `scipy.optimize.linear_sum_assignment` on the along-graph
distance from each AGV's station to each pick station.

Persistence: the whole queue (orders, states, history, the stream's position) is one JSON
file written atomically (write, then rename) on every change, so that a restarted dispatcher
loses nothing: it reloads the file and publishes the same assignments again.
"""

from __future__ import annotations

import collections
import json
import math
import os
import re
from dataclasses import asdict, dataclass, field

import numpy as np

from agv_graph_control.fleet.layout import FleetLayout, LayoutError

#: The states of an order, in their order.
ORDER_STATES = ("queued", "assigned", "picking", "carrying", "done", "failed")
#: States of an order that holds an AGV.
ACTIVE = ("assigned", "picking", "carrying")
#: Version of the queue file.
FILE_VERSION = 1
#: The keys of an order (``request_id``: the order service's, echoed in its reply).
ORDER_KEYS = ("pick", "drop", "id", "request_id")
#: The keys of a cancel request.
CANCEL_KEYS = ("cancel", "request_id")
#: What an order is, for the refusals.
#: Most characters of an order id (a longer one is refused: it is echoed in every reply and status).
MAX_ID_CHARS = 200
#: Most characters of one message on /fleet/orders or /fleet/order_request, and most orders in it.
MAX_MESSAGE_CHARS = 65_536
MAX_ORDERS_PER_MESSAGE = 1000
#: Finished orders (done or failed) the queue keeps, the latest; older ones are forgotten but
#: counted. A lifelong fleet's queue (its file, its status, its work per tick) stays bounded.
KEEP_FINISHED = 1000
#: While AGVs are out of service, the stream draws a station pair up to this many times for one
#: order that an idle AGV can serve.
STREAM_REDRAWS = 50
#: States of a finished order.
FINISHED = ("done", "failed")
_ORDER_FORM = '{"pick": STATION, "drop": STATION} (optionally "id", "request_id")'


class OrderRefused(ValueError):
    """An order that cannot be carried out; the message says why and what would be right."""


@dataclass
class TransportOrder:
    """One order and its history (``[state, time]`` pairs)."""

    order_id: str
    pick: str
    drop: str
    state: str = "queued"
    agv: str | None = None
    reason: str | None = None
    submitted: float = 0.0
    history: list = field(default_factory=list)
    #: True for an order of the stream (``random:SEED``), which keeps ``in_flight`` of them.
    generated: bool = False

    def set(self, state: str, t: float, reason: str | None = None) -> None:
        self.state = state
        if reason is not None:
            self.reason = reason
        self.history.append([state, round(float(t), 3)])


def _shown(value) -> str:
    """``value`` as the user wrote it (JSON), cut to a readable length."""
    try:
        text = json.dumps(value)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def check_order_id(value: object, what: str = "id") -> str | None:
    """The order id ``value`` as the queue keeps it, or None for none (an automatic id).

    Parameters
    ----------
    value : object
        The ``"id"`` of an order as decoded from JSON: a non-empty string (kept as is), an
        integer (kept as its decimal text: ``7`` is ``"7"``) or None.
    what : str
        The key, for the message.

    Returns
    -------
    str or None
        The id as text (at most `MAX_ID_CHARS` characters), None for none.

    Raises
    ------
    OrderRefused
        Anything else (a boolean, a fraction, NaN, an object, a list, a blank string).
    """
    if value is None:
        return None
    text = None
    if isinstance(value, str) and value.strip():
        text = value
    elif isinstance(value, int) and not isinstance(value, bool):
        text = str(value)
    if text is not None:
        if any(ord(c) < 32 or ord(c) == 127 for c in text):
            raise OrderRefused(f"{what} {_shown(text)} holds control characters (a newline, a tab...): it is "
                               "echoed in every reply, status and log line; give an id without them")
        if len(text) > MAX_ID_CHARS:
            raise OrderRefused(f"{what} of {len(text)} characters ({_shown(text)}): at most {MAX_ID_CHARS}")
        return text
    automatic = ', or leave "id" out for an automatic one' if what == "id" else ""
    kind = "a request id" if what == "request_id" else "an order id"
    raise OrderRefused(f"{what} {_shown(value)} is not {kind}: give a non-empty string (e.g. \"o7\") "
                       f"or an integer{automatic}")


def _check_keys(data: dict, known: tuple, kind: str) -> None:
    unknown = [k for k in data if k not in known]
    if unknown:
        raise OrderRefused(f"unknown key(s) {', '.join(_shown(k) for k in unknown)} in {kind}: the keys are "
                           + ", ".join(f'"{k}"' for k in known))


def parse_order(data, layout: FleetLayout) -> tuple[str, str, str | None]:
    """``(pick, drop, client id)`` of a submitted order, checked against the layout.

    Parameters
    ----------
    data : dict or str
        ``{"pick": STATION, "drop": STATION, "id": optional, "request_id": optional}`` or its
        JSON text; ``id`` as `check_order_id` takes it.
    layout : FleetLayout

    Raises
    ------
    OrderRefused
        Malformed JSON, a missing field, an unknown key (the known ones are listed), an id that
        is not one, an unknown station (the stations are listed), pick equal to drop, or a drop
        station that cannot be reached from the pick station.
    """
    if isinstance(data, (str, bytes)):
        try:
            data = json.loads(data)
        except (ValueError, RecursionError) as exc:
            raise OrderRefused(f"not JSON ({exc}); send {{\"pick\": STATION, \"drop\": STATION}}") from None
    if not isinstance(data, dict) or "pick" not in data or "drop" not in data:
        raise OrderRefused(f"an order is {_ORDER_FORM}, got {_shown(data)}")
    _check_keys(data, ORDER_KEYS, "an order")
    check_order_id(data.get("request_id"), "request_id")   # echoed in the reply: the requester matches it
    cid = check_order_id(data.get("id"))
    for what in ("pick", "drop"):
        # A station is a name; an integer is taken as one (a vertex named 5), nothing else is.
        v = data[what]
        if isinstance(v, bool) or not isinstance(v, (str, int)):
            raise OrderRefused(f"{what}: {_shown(v)} is not a station name; give the name of a station as a "
                               f"string, e.g. {json.dumps(layout.station_names[0])}")
    pick, drop = str(data["pick"]), str(data["drop"])
    for what, name in (("pick", pick), ("drop", drop)):
        try:
            layout.station_index(name)
        except LayoutError as exc:
            raise OrderRefused(f"{what}: {exc}") from None
    if pick == drop:
        raise OrderRefused(f"pick and drop are the same station '{pick}': give two different stations")
    u, w = layout.graph.vertex_index(pick), layout.graph.vertex_index(drop)
    if not math.isfinite(layout.distance[u, w]):
        raise OrderRefused(f"drop station '{drop}' cannot be reached from pick station '{pick}' along the "
                           "allowed lanes (one-way edges)")
    return pick, drop, cid


def check_service(data) -> dict | None:
    """The ``service`` of a traffic status (`LiveFleet.service`), read once at the boundary:
    ``{"held": set, "groups": {station: int}, "waiting": set}``, or None when it is null or not
    of that form (then every order counts as servable, as before AGVs went out of service)."""
    if not isinstance(data, dict):
        return None
    held, groups, waiting = data.get("held"), data.get("groups"), data.get("waiting")
    if not (isinstance(held, list) and isinstance(groups, dict) and isinstance(waiting, list)):
        return None
    if not all(isinstance(x, str) for x in held + waiting) or not all(
            isinstance(k, str) and type(v) is int for k, v in groups.items()):
        return None
    return {"held": set(held), "groups": dict(groups), "waiting": set(waiting)}


class OrderQueue:
    """The dispatcher's orders: submission, assignment, progress, persistence.

    Parameters
    ----------
    layout : FleetLayout
    agv_ids : sequence of str
    path : str, optional
        The queue file ('' or None: not persisted). Loaded if it exists.
    stream : str, optional
        ``random:SEED``: generate orders (uniform over ordered pairs of distinct stations, as
        ``agv simulate fleet --orders random:SEED``) so that ``in_flight`` generated orders
        are always queued or active (a closed system).
    in_flight : int
        See ``stream``.
    agv_timeout : float
        An active order fails when its AGV has not been seen for this long (s).
    keep_finished : int
        Finished orders kept (the latest to finish); the older ones are forgotten, and counted
        in `counts` (``forgotten``). An id is unique among the orders kept: the automatic ids
        are never given twice, a forgotten order's own id may be given again.
    """

    def __init__(self, layout: FleetLayout, agv_ids, path: str | None = None, stream: str | None = None,
                 in_flight: int = 0, agv_timeout: float = 30.0, keep_finished: int = KEEP_FINISHED):
        self.layout = layout
        self.ids = list(agv_ids)
        self.path = path or None
        self.orders: dict[str, TransportOrder] = {}
        self.keep_finished = int(keep_finished)
        if self.keep_finished < 0:
            raise ValueError(f"keep_finished={keep_finished!r}: the finished orders kept, 0 or more "
                             f"(default {KEEP_FINISHED})")
        self._finished: collections.deque = collections.deque()   # ids of the kept finished orders, oldest first
        self.forgotten = {state: 0 for state in FINISHED}
        self._generated_cursor = 0   # the least k whose id g<k> may still be free
        self.next_id = 1
        self.generated = 0
        self.draws = 0   # station pairs drawn by the stream (more than generated while AGVs are out of service)
        self.stream_seed = None
        if stream:
            kind, _, seed = str(stream).partition(":")
            if kind != "random":
                raise ValueError(f"stream {stream!r}: give random:SEED (or '' for none)")
            try:
                self.stream_seed = int(seed or 0)
            except ValueError:
                raise ValueError(f"stream {stream!r}: the seed must be an integer, e.g. random:1") from None
        self.in_flight = int(in_flight)
        self.agv_timeout = float(agv_timeout)
        self.silent: set = set()   # AGVs not heard for agv_timeout (`check_agvs`): given no order
        self.refused = 0
        self.resumed = False
        if self.path and os.path.exists(self.path):
            self._load()
            self.resumed = True
        self._rng = None

    # ------------------------------------------------------------------ persistence
    def _load(self) -> None:
        try:
            with open(self.path, encoding="utf-8") as f:
                data = json.load(f)
            if data.get("version") != FILE_VERSION:
                raise ValueError(f"version {data.get('version')!r}, expected {FILE_VERSION}")
            for o in data["orders"]:
                if "generated" not in o:  # a file of before the flag: the stream's ids were g<N>
                    o = {**o, "generated": re.fullmatch(r"g\d+", str(o["order_id"])) is not None}
                self.orders[o["order_id"]] = TransportOrder(**o)
            self.next_id = int(data["next_id"])
            self.generated = int(data.get("generated", 0))
            self.draws = int(data.get("draws", self.generated))
            forgotten = data.get("forgotten", {})
            self.forgotten = {state: int(forgotten.get(state, 0)) for state in FINISHED}
            if min(self.forgotten.values()) < 0:
                raise ValueError(f"forgotten {forgotten!r}: counts of 0 or more")
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            raise ValueError(f"queue file {self.path} is unreadable ({exc}); move it away to start with "
                             "an empty queue") from None
        for o in self.orders.values():
            if o.state not in ORDER_STATES:
                raise ValueError(f"queue file {self.path}: order {o.order_id} has unknown state {o.state!r}")
        done = [o for o in self.orders.values() if o.state in FINISHED]
        done.sort(key=lambda o: o.history[-1][1] if o.history else o.submitted)   # stable: file order on ties
        self._finished.extend(o.order_id for o in done)
        self._forget()

    def save(self) -> None:
        """Write the queue atomically (no-op without a path); OSError propagates."""
        if not self.path:
            return
        data = {"version": FILE_VERSION, "next_id": self.next_id, "generated": self.generated, "draws": self.draws,
                "forgotten": self.forgotten, "orders": [asdict(o) for o in self.orders.values()]}
        tmp = f"{self.path}.tmp{os.getpid()}"
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(data, f)
        os.replace(tmp, self.path)

    def _finish(self, o: TransportOrder, state: str, t: float, reason: str | None = None) -> None:
        """Set ``o`` done or failed, and forget the oldest finished orders beyond `keep_finished`."""
        o.set(state, t, reason)
        self._finished.append(o.order_id)
        self._forget()

    def _forget(self) -> None:
        while len(self._finished) > self.keep_finished:
            o = self.orders.pop(self._finished.popleft())
            self.forgotten[o.state] += 1

    # ------------------------------------------------------------------ submission
    def _free_id(self, prefix: str, n: int) -> tuple[str, int]:
        """``(prefix + str(k), k)`` for the least ``k >= n`` whose id no order has."""
        while f"{prefix}{n}" in self.orders:
            n += 1
        return f"{prefix}{n}", n

    def request(self, data: object, t: float) -> TransportOrder:
        """Carry out one request of the order topics: ``{"cancel": ID}`` (`cancel`) or an order (`submit`).

        Parameters
        ----------
        data : object
            One request as decoded from JSON (or its JSON text).
        t : float
            Now (s), on the dispatcher's clock.

        Returns
        -------
        TransportOrder
            The order cancelled or queued.

        Raises
        ------
        OrderRefused
            With the reason, as `cancel` and `submit` do; also a cancel with another key than
            `CANCEL_KEYS` or an id that is not one.
        """
        if isinstance(data, dict) and "cancel" in data:
            _check_keys(data, CANCEL_KEYS, "a cancel")
            check_order_id(data.get("request_id"), "request_id")
            oid = check_order_id(data["cancel"], "cancel")
            if oid is None:
                raise OrderRefused("cancel null: give the id of the order to cancel")
            return self.cancel(oid, t)
        return self.submit(data, t)

    def submit(self, data, t: float) -> TransportOrder:
        """Queue an order; `OrderRefused` with the reason for an impossible one.

        The order's id is its own (refused if already known) or ``o<N>``, N one more than the
        number of orders submitted before it (ids of their own count too), the next free one from there.
        """
        try:
            pick, drop, cid = parse_order(data, self.layout)
        except OrderRefused:
            self.refused += 1
            raise
        if cid is None:
            oid, self.next_id = self._free_id("o", self.next_id)
        elif cid in self.orders:
            self.refused += 1
            raise OrderRefused(f"order id {cid!r} is already taken (state {self.orders[cid].state}); give "
                               "a new id or none")
        else:
            oid = cid
        self.next_id += 1
        o = TransportOrder(oid, pick, drop, submitted=round(float(t), 3))
        o.set("queued", t)
        self.orders[oid] = o
        return o

    def cancel(self, order_id: str, t: float) -> TransportOrder:
        """Fail an order that is not finished ("cancelled"); `OrderRefused` if unknown or finished."""
        o = self.orders.get(str(order_id))
        if o is None:
            raise OrderRefused(f"no order {order_id!r} to cancel")
        if o.state in ("done", "failed"):
            raise OrderRefused(f"order {order_id!r} is already {o.state}")
        self._finish(o, "failed", t, "cancelled by request")
        return o

    def _stream(self, t: float, service: dict | None = None, wanted: set | None = None) -> bool:
        """Keep ``in_flight`` generated orders queued or active.

        While AGVs are out of service (``service``), a queued order that cannot be served now is
        kept but not counted (at most ``in_flight`` more are kept so), and a pair is drawn again,
        up to `STREAM_REDRAWS` times, until it can be served from a station of a group in
        ``wanted`` (the groups where idle AGVs stand): a layout cut into pieces by AGVs out of
        service still gives every piece that has an AGV its orders.
        """
        if self.stream_seed is None:
            return False
        if self._rng is None:
            self._rng = np.random.default_rng(self.stream_seed)
            n = len(self.layout.station_names)
            for _ in range(self.draws):  # replay to where the stream was (a restart)
                self._rng.integers(n)
                self._rng.integers(n - 1)
        live = [o for o in self.orders.values() if o.generated and o.state not in FINISHED]
        kept = sum(1 for o in live if o.state == "queued" and not self._servable(o.pick, o.drop, service))
        st = self.layout.station_names
        added = False
        s = len(st)
        while len(live) - kept < self.in_flight and len(live) < 2 * self.in_flight:
            for _ in range(STREAM_REDRAWS if service and wanted else 1):
                p = int(self._rng.integers(s))
                d = int(self._rng.integers(s - 1))
                d += d >= p
                self.draws += 1
                if not (service and wanted) or (self._servable(st[p], st[d], service)
                                                and service["groups"].get(st[p]) in wanted):
                    break
            self.generated += 1
            # The cursor skips, once, the ids g<k> users gave (each is looked at once, not per order).
            oid, k = self._free_id("g", max(self.generated, self._generated_cursor))
            self._generated_cursor = k + 1
            o = TransportOrder(oid, st[p], st[d], submitted=round(float(t), 3), generated=True)
            o.set("queued", t)
            self.orders[oid] = o
            live.append(o)
            if not self._servable(o.pick, o.drop, service):
                kept += 1
            added = True
        return added

    @staticmethod
    def _servable(pick: str, drop: str, service: dict | None) -> bool:
        """Whether an order from ``pick`` to ``drop`` can be served now, by the traffic
        supervisor's ``service`` (`LiveFleet.service`; None: everything can)."""
        if not service:
            return True
        groups, held = service["groups"], service["held"]
        g = groups.get(pick)
        return pick not in held and drop not in held and g is not None and groups.get(drop) == g

    # ------------------------------------------------------------------ progress
    def active_order(self, agv: str) -> TransportOrder | None:
        for o in self.orders.values():
            if o.agv == agv and o.state in ACTIVE:
                return o
        return None

    def on_progress(self, event: dict, t: float) -> bool:
        """Apply an event of the traffic supervisor; True if a state changed.

        Events (``agv``, ``order``, ``event``, ``stage``): ``arrived`` at the pick station
        (stage ``picking``) -> picking; ``picked`` -> carrying; ``done`` -> done. Stale and
        repeated events change nothing (a state is never set back).
        """
        o = self.orders.get(str(event.get("order")))
        if o is None or o.agv != event.get("agv") or o.state not in ACTIVE:
            return False
        kind = event.get("event")
        target = {"arrived": "picking" if event.get("stage") == "picking" else None,
                  "picked": "carrying", "done": "done"}.get(kind)
        if target is None or ORDER_STATES.index(target) <= ORDER_STATES.index(o.state):
            return False
        if target in FINISHED:
            self._finish(o, target, t)
        else:
            o.set(target, t)
        return True

    def check_agvs(self, last_seen: dict, t: float) -> bool:
        """Fail the active orders of AGVs not seen for ``agv_timeout`` s; True if any failed.

        Those AGVs are also kept out of `assign` until they are heard again: a silent AGV given
        the next order only failed it, one a second with a stream (29 orders lost for one frozen
        vehicle), while live AGVs stood idle.
        """
        self.silent = {a for a, seen in last_seen.items() if seen is not None and t - seen > self.agv_timeout}
        changed = False
        for o in list(self.orders.values()):   # a failed order may make the oldest finished one forgotten
            if o.state in ACTIVE:
                seen = last_seen.get(o.agv)
                if seen is not None and t - seen > self.agv_timeout:
                    self._finish(o, "failed", t, f"AGV {o.agv} silent for {t - seen:.0f} s (agv_timeout "
                                 f"{self.agv_timeout:g} s)")
                    changed = True
        return changed

    def assign(self, stations: dict, t: float, service: dict | None = None) -> bool:
        """Give queued orders to idle AGVs (``stations``: agv -> station it is docked at, or None).

        ``service``: while AGVs are out of service, what the traffic supervisor can still serve
        (`LiveFleet.service`, checked by `check_service`): an order is given only to an AGV that
        can serve it, and the order of an AGV that waits docked for a leg it cannot serve (its
        pick held by an AGV out of service, or cut off by one) goes back to the queue unless it is
        carrying a load; nothing is lost, the order is served when it can be.

        Returns True if anything changed (a generated order, an assignment, an order put back).
        """
        changed = False
        if service:
            for o in self.orders.values():
                if o.state == "assigned" and o.agv in service["waiting"]:
                    o.set("queued", t, f"put back: AGV {o.agv} cannot reach it while AGVs are out of service")
                    o.agv = None
                    changed = True
        busy = {o.agv for o in self.orders.values() if o.state in ACTIVE}
        idle = [a for a in self.ids if a not in busy and a not in self.silent and stations.get(a)
                and not (service and a in service["waiting"])]
        wanted = {service["groups"].get(stations[a]) for a in idle} if service else None
        changed |= self._stream(t, service, wanted)
        queued = [o for o in self.orders.values() if o.state == "queued"]
        if service:
            queued = [o for o in queued if self._servable(o.pick, o.drop, service)]
        if not idle or not queued:
            return changed
        from scipy.optimize import linear_sum_assignment

        g = self.layout.graph
        rows = [g.vertex_index(stations[a]) for a in idle]
        cols = [g.vertex_index(o.pick) for o in queued]
        cost = self.layout.distance[np.ix_(rows, cols)]
        if service:   # the queued ones can be served: from the group of their pick only
            groups = service["groups"]
            can = np.array([[groups.get(stations[a]) == groups[o.pick] for o in queued] for a in idle])
            cost = np.where(can, cost, np.inf)
        cost = np.where(np.isfinite(cost), cost, 1e12)
        # Older orders first: a small penalty per place in the queue keeps the assignment FIFO-fair.
        cost = cost + 1e-3 * np.arange(len(queued))[None, :]
        r, c = linear_sum_assignment(cost)
        for i, j in zip(r, c):
            if cost[i, j] >= 1e12:
                continue  # no AGV here can serve it now (out of service, cut off, unreachable)
            o = queued[j]
            o.agv = idle[i]
            o.set("assigned", t)
            changed = True
        return changed

    # ------------------------------------------------------------------ views
    def assignments(self) -> dict:
        """agv -> ``{order, pick, drop, stage}`` (stage ``to_pick`` or ``to_drop``), or None."""
        out = {a: None for a in self.ids}
        for o in self.orders.values():
            if o.state in ACTIVE and o.agv in out:
                out[o.agv] = {"order": o.order_id, "pick": o.pick, "drop": o.drop,
                              "stage": "to_drop" if o.state == "carrying" else "to_pick"}
        return out

    def counts(self) -> dict:
        """Order state -> orders in it; ``done`` and ``failed`` count the forgotten orders too."""
        c = {s: 0 for s in ORDER_STATES}
        for o in self.orders.values():
            c[o.state] += 1
        for state, n in self.forgotten.items():
            c[state] += n
        return c

    def snapshot(self, limit: int = 200) -> dict:
        """The queue for the status topic: counts, and the latest ``limit`` orders."""
        items = list(self.orders.values())[-limit:]
        return {"counts": self.counts(), "refused": self.refused, "generated": self.generated,
                "forgotten": dict(self.forgotten), "orders": [{"id": o.order_id, "pick": o.pick, "drop": o.drop, "state": o.state,
                            "agv": o.agv, "reason": o.reason, "history": o.history} for o in items]}
