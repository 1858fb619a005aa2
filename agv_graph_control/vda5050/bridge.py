"""The bridge's decisions for one VDA 5050 AGV (pure Python: no rclpy, no MQTT).

`VdaVehicle` stands for one AGV towards the supervisor exactly as a vehicle node does: it
takes movement authorities (`offer`) and gives stamped states with the stamp of the authority
it holds (`state_for_supervisor`). Towards the AGV it sends orders and instant actions
(returned as ``(topic, message)`` pairs for the transport to publish).

It holds an authority (reports its stamp) only while the AGV's whole released base lies on
that authority's route: so the AGV, which never drives past its base, stays where the
supervisor's ledger expects. Therefore

* an authority that reaches at least as far as the base is held, and the base is extended
  towards its limit (an order update);
* one that would need the base to shrink or turn (VDA 5050 cannot take back a released base)
  is answered with ``cancelOrder``: the AGV brakes inside the base, and once it reports the
  order cancelled and stands still it holds nothing and gets a new order;
* when the held authority expires, or the supervisor commands speed 0, the AGV gets
  ``stopPause`` (a vehicle node brakes then), and ``startPause`` with the next authority taken
  that commands a speed;
* a ``connection`` that is not ``ONLINE``, or a lost broker, stops the forwarding of states (the
  supervisor sees the state go stale and stops); on reconnection a clean resume: a left-over
  order is cancelled, and states are forwarded again once the AGV holds no order;
* inactive (`hold`: the bridge node's lifecycle deactivation, and its state until the first
  activation) it takes no authority and sends no order: ``stopPause`` and ``cancelOrder`` bring the
  AGV to rest inside its released base, after which it holds no order (and nothing: stamp 0); its
  states still go to the supervisor, as a vehicle node's do while inactive. `resume` (activation)
  takes authorities again: the next one starts a new order where the AGV stands.
"""

from __future__ import annotations

import collections
import itertools

from agv_graph_control.control.movement_authority import TOL, stopping_distance
from agv_graph_control.control.kinematics import STAMP_TOL
from agv_graph_control.control.stamped_state import check_not_ahead
from agv_graph_control.vda5050.mapping import OrderPlanner, check_vertex_names, locate_directed, stamped_from_state
from agv_graph_control.vda5050.protocol import Header, MessageError, Sequencer, decode

#: Seconds of travel at the commanded speed released beyond the AGV (plus the stopping distance).
DEFAULT_LEAD_TIME = 0.2
#: An order or update the AGV's state has not acknowledged after this long (s) was lost or refused.
ACK_TIMEOUT = 0.5
#: The last this many states and commands give the ages in the status.
AGE_WINDOW = 200
#: How far ahead of the bridge's clock an AGV's state may be stamped (s): a clock further ahead is
#: not synchronized (taken, one such state would make every true one after it read as old).
STATE_AHEAD = 1.0


class VdaVehicle:
    """One VDA 5050 AGV behind the bridge.

    Parameters
    ----------
    agv_id : str
        The supervisor's id of the AGV.
    graph : GuidePathGraph
    manufacturer, serial : str
        The AGV's VDA 5050 manufacturer and serialNumber.
    deceleration : float
        Braking deceleration assumed until the AGV's factsheet gives ``decelerationMax``.
    lead_time : float
        See `DEFAULT_LEAD_TIME`.
    map_id : str
        ``mapId`` of the order nodes.
    """

    def __init__(self, agv_id: str, graph, manufacturer: str, serial: str, deceleration: float,
                 lead_time: float = DEFAULT_LEAD_TIME, map_id: str = "graph"):
        check_vertex_names(graph)
        self.agv_id, self.graph = agv_id, graph
        self.manufacturer, self.serial = manufacturer, serial
        self.deceleration = float(deceleration)
        self.lead_time = float(lead_time)
        self.header = Header(manufacturer, serial)
        self.sequencer = Sequencer()
        self.planner = OrderPlanner(graph, map_id, f"{agv_id}")
        self.map_id = map_id
        self.not_in_control: str | None = None   # why the AGV's last state says it takes no orders now
        self.held = None               # MovementAuthority held (reported in every state)
        self.connection = "UNKNOWN"    # the AGV's last connectionState
        self.broker_up = False
        self.resync = True             # a clean start is needed before states are forwarded
        self.cancel_id: str | None = None
        self.cancel_sent = 0.0         # when that cancelOrder was sent
        self.paused = False            # this bridge paused the AGV
        self.last_msg: dict | None = None
        self.last_state = None         # StampedState of the last state message
        self.factsheet: dict | None = None
        self._ids = itertools.count(1)
        self.counts = collections.Counter()
        self.last_refusal: str | None = None
        self.agv_errors: list = []
        self.mode, self.reason = "waiting", "no state from the AGV yet"
        self.active = True             # takes authorities (False: `hold`, the node inactive)
        self.protective_stops = 0
        self.pending: collections.deque = collections.deque()   # (orderId, orderUpdateId, time sent)
        # Ages (s) at receipt: of the AGV's states (its timestamp to now) and of the authorities
        # (the stamp of the state they answer to now: the whole loop). Reported in the status.
        self.state_ages: collections.deque = collections.deque(maxlen=AGE_WINDOW)
        self.command_ages: collections.deque = collections.deque(maxlen=AGE_WINDOW)

    def _set_mode(self, mode: str, reason: str | None) -> None:
        if mode == "protective_stop" and self.mode != "protective_stop":
            self.protective_stops += 1
        self.mode, self.reason = mode, reason

    # ------------------------------------------------------------------ helpers
    def _action(self, kind: str, now: float) -> tuple[str, dict]:
        aid = f"{self.agv_id}-{kind}-{next(self._ids)}"
        if kind == "cancelOrder":
            self.cancel_id, self.cancel_sent = aid, now
        return "instantActions", {**self.header.make("instantActions", now),
                                  "actions": [{"actionId": aid, "actionType": kind, "blockingType": "HARD"}]}

    def refuse(self, why: str) -> str:
        self.counts["refused_messages"] += 1
        self.last_refusal = why
        return why

    @property
    def online(self) -> bool:
        return self.broker_up and self.connection == "ONLINE"

    def held_stamp(self) -> float:
        return 0.0 if self.held is None else self.held.stamp

    def has_order(self) -> bool:
        """Whether the AGV (its last state) or this bridge (the order it released) has an order."""
        m = self.last_msg or {}
        return self.planner.active or bool(m.get("nodeStates") or m.get("edgeStates"))

    def at_rest(self) -> bool:
        """Nothing to wait for: the AGV stands with no cancel under way, or it cannot be reached
        (offline: on reconnection its left-over order is cancelled before anything else)."""
        if not self.online:
            return True
        return self.cancel_id is None and not (self.last_msg or {}).get("driving", False)

    # ------------------------------------------------------------------ lifecycle
    def hold(self, now: float) -> list:
        """Stop taking authorities and bring the AGV to rest (a controlled stop): the messages to send.

        ``stopPause`` (brake now, as a vehicle node brakes when deactivated) and, if it has an
        order, ``cancelOrder`` (once the AGV reports it done and stands, this bridge holds
        nothing, so that only a new order started after `resume` moves it). Offline, nothing
        can be sent: the reconnection cancels a left-over order anyway (`resync`).
        """
        self.active = False
        out = []
        if self.online:
            if not self.paused:
                self.paused = True
                out.append(self._action("stopPause", now))
            if self.has_order() and self.cancel_id is None:
                out.append(self._action("cancelOrder", now))
            elif not self.has_order():
                self.held = None  # no order: it cannot move, and holds nothing
        self.pending.clear()
        self._inactive_mode()
        return out

    def resume(self) -> None:
        """Take authorities again (the node activated); the next one that moves the AGV sends
        ``startPause`` with its new order."""
        self.active = True
        if self.mode == "inactive":
            self._set_mode("waiting", "no command received yet")

    def _inactive_mode(self) -> None:
        if not self.online:
            return  # the protective stop says more
        moving = not self.at_rest()
        self._set_mode("inactive", "inactive (lifecycle): braking to rest, commands ignored" if moving else
                       "inactive (lifecycle): at rest, commands ignored until activated")

    # ------------------------------------------------------------------ from the AGV
    def on_message(self, topic: str, payload, now: float) -> tuple[list, str | None]:
        """Take one MQTT message of this AGV: (messages to send, refusal reason or None)."""
        try:
            msg = decode(topic, payload, self.manufacturer, self.serial)
        except MessageError as exc:
            return [], self.refuse(str(exc))
        broken = topic == "connection" and msg.get("connectionState") == "CONNECTIONBROKEN"
        why = self.sequencer.check(topic, msg)
        if why is not None and not broken:  # a last will carries the headerId of its connect
            return [], self.refuse(why)
        if topic == "connection":
            return self._on_connection(msg, now), None
        if topic == "factsheet":
            self.factsheet = msg
            dec = msg["physicalParameters"].get("decelerationMax")
            if isinstance(dec, (int, float)) and dec > 0:
                self.deceleration = float(dec)
            return [], None
        if topic == "state":
            return self._on_state(msg, now)
        return [], None  # visualization: validated, nothing to do

    def _on_connection(self, msg: dict, now: float) -> list:
        state = msg["connectionState"]
        was = self.connection
        self.connection = state
        if state != "ONLINE":
            self.resync = True
            self._set_mode("protective_stop", f"AGV connection {state}")
            return [self._action("stopPause", now)] if self.broker_up else []
        if was != "ONLINE":
            self.resync = True
        return []

    def broker_lost(self) -> None:
        self.broker_up = False
        self.resync = True
        self._set_mode("protective_stop", "MQTT broker unreachable")

    def broker_back(self) -> None:
        self.broker_up = True
        self.sequencer.reset()  # the AGV may have restarted meanwhile

    def _on_state(self, msg: dict, now: float) -> tuple[list, str | None]:
        pos = msg.get("agvPosition") or {}
        if pos.get("positionInitialized") and pos.get("mapId") not in (None, self.map_id):
            return [], self.refuse(f"state: agvPosition is on map {pos.get('mapId')!r}, this bridge's map is "
                                   f"{self.map_id!r}: a position on another map is no place on this graph (if it is this "
                                   "graph under another name, give the bridge that map_id: parameter map_id, "
                                   "`agv vda5050 bridge --map-id NAME`)")
        manual = not_in_control(msg)
        try:
            # Driven by hand (or stopped by its own safety) the AGV's order says nothing of where
            # it is: its agvPosition does, so that the other AGVs keep off it wherever it goes.
            st = check_not_ahead(stamped_from_state(self.agv_id, msg, self.graph, self.planner.geometry,
                                                    by_position=manual is not None), now, STATE_AHEAD)
        except ValueError as exc:   # StateError is one
            return [], self.refuse(f"state: {exc}")
        if self.last_state is not None and st.stamp <= self.last_state.stamp:
            return [], self.refuse(f"state: timestamp {msg['timestamp']} is not newer than the last one")
        self.last_msg, self.last_state = msg, st
        self.state_ages.append(now - st.stamp)
        self.agv_errors = msg.get("errors", [])
        self.counts["states"] += 1
        out = []
        has_order = bool(msg["nodeStates"] or msg["edgeStates"])
        if self.cancel_id is not None:
            done = any(a["actionId"] == self.cancel_id and a["actionStatus"] in ("FINISHED", "FAILED")
                       for a in msg["actionStates"])
            if done and not has_order and not msg["driving"]:
                self.cancel_id = None
                self.planner.clear()
                self.held = None
                self.resync = False
            elif done and has_order:
                # FAILED ("no order to cancel") and yet an order: one sent just before the cancel
                # reached the AGV after it. Cancel that one.
                self.counts["cancels_resent"] += 1
                out.append(self._action("cancelOrder", now))
            elif now - self.cancel_sent > ACK_TIMEOUT and not any(a["actionId"] == self.cancel_id
                                                                   for a in msg["actionStates"]):
                # Lost (QoS 0, or sent as the broker went away): the AGV would keep its order
                # and this bridge would wait for its end for good. Send it again.
                self.counts["cancels_resent"] += 1
                out.append(self._action("cancelOrder", now))
        elif self.resync and self.online:
            if has_order:
                out.append(self._action("cancelOrder", now))
            else:
                self.planner.clear()
                self.held = None
                self.resync = False
        pending = self.pending
        while pending and (pending[0][0] != self.planner.order_id or (
                msg.get("orderId") == pending[0][0] and msg.get("orderUpdateId", -1) >= pending[0][1])):
            pending.popleft()
        if pending and now - pending[0][2] > ACK_TIMEOUT and self.cancel_id is None and not self.resync:
            # An order (update) sent was lost or refused: what the AGV holds is a prefix of what
            # this bridge released, so it is still inside the held authority; start afresh.
            self.counts["orders_not_taken"] += 1
            errs = "; ".join(e.get("errorDescription", e["errorType"]) for e in msg.get("errors", [])[-1:])
            self.last_refusal = (f"order {pending[0][0]} update {pending[0][1]} not taken by the AGV within "
                                 f"{ACK_TIMEOUT:g} s{f' ({errs})' if errs else ''}: restarting the order")
            pending.clear()
            if has_order:
                out.append(self._action("cancelOrder", now))
            else:
                self.planner.clear()
                self.held = None
        if self.not_in_control is not None and manual is None:
            # Back under control after it may have been moved: start afresh from where it is (its
            # left-over order is cancelled, states flow once it holds none), as after a reconnection.
            self.resync = True
        self.not_in_control = manual
        if not self.online:
            self._set_mode("protective_stop", f"AGV connection {self.connection}" if self.broker_up
                           else "MQTT broker unreachable")
        elif self.not_in_control is not None:
            # Its states are still forwarded (the others keep off it), its status says it is stopped
            # for the supervisor's purposes, and no order goes to it (offer) until it says otherwise.
            self._set_mode("protective_stop", self.not_in_control)
        elif not self.active:
            self._inactive_mode()
        elif self.resync:
            self._set_mode("protective_stop", "resuming: cancelling the order left from before")
        elif self.cancel_id is not None:
            self._set_mode("moving", "braking: cancelling an order the supervisor shortened")
        else:
            self._set_mode("moving" if msg["driving"] else "waiting",
                           None if msg["driving"] else ("paused" if msg.get("paused") else "no base ahead"))
        return out, None

    def state_for_supervisor(self):
        """(StampedState, held stamp) to publish now, or None while the AGV must look stale."""
        if self.last_state is None or not self.online or self.resync:
            return None
        return self.last_state, self.held_stamp()

    # ------------------------------------------------------------------ from the supervisor
    def offer(self, authority, speeds, now: float) -> tuple[list, str | None]:
        """Consider a movement authority: (messages to send, None if held or why not)."""
        self.command_ages.append(now - authority.stamp)
        if not self.active:
            self.counts["commands_ignored"] += 1
            return [], "inactive (lifecycle): commands ignored until activated"
        if self.last_state is not None and authority.stamp > self.last_state.stamp + STAMP_TOL:
            # An authority answers a state this bridge forwarded and carries its stamp: one from
            # later would make every true authority after it read as outdated.
            self.counts["refused_future"] += 1
            return [], self.refuse(f"authority stamped {authority.stamp - self.last_state.stamp:.6g} s after "
                                   "the AGV's last state: it answers no state this bridge forwarded")
        if self.held is not None and authority.stamp <= self.held.stamp:
            self.counts["outdated"] += 1
            return [], "outdated"
        if now >= authority.expiry:
            self.counts["expired"] += 1
            return [], "expired"
        if not self.online or self.resync or self.last_state is None:
            self.counts["not_connected"] += 1
            return [], "the AGV is not connected (or resuming)"
        if self.not_in_control is not None:
            self.counts["not_in_control"] += 1
            return [], self.not_in_control
        if self.cancel_id is not None:
            self.counts["not_covering"] += 1
            return [], "cancelling the order: waiting for the AGV to stop"
        st = self.last_state
        segs = authority.segments
        s_agv = authority.locate(self.graph, st.edge, st.position)
        if s_agv is None:
            self.counts["not_covering"] += 1
            return self._shrink(now, f"the route does not cover the AGV at {st.edge}:{st.position:.4g}")
        s_lim = authority.length
        if self.planner.active:
            s_end = locate_directed(self.graph, segs, self.planner.base_end, self.planner.base_direction)
            if s_end is None or s_end > s_lim + TOL or s_end < s_agv - 1e-6:
                self.counts["not_covering"] += 1
                return self._shrink(now, "the authority ends short of (or away from) the released base")
        k = authority.point_at(s_agv)[0]
        v = max([abs(x) for x in speeds[k:]] or [0.0])
        lead = v * self.lead_time + stopping_distance(v, self.deceleration)
        s_to = min(s_lim, s_agv + lead)
        out = []
        if v > 0.0:
            order = self.planner.plan(segs, speeds, s_agv, s_to, lambda: self.header.make("order", now))
            if order is not None:
                out.append(("order", order))
                self.pending.append((order["orderId"], order["orderUpdateId"], now))
                self.counts["orders"] += 1
        self.held = authority
        self.counts["accepted"] += 1
        if v == 0.0:
            # The supervisor stops the AGV: brake now (as a vehicle node does), not at the base end.
            if not self.paused:
                self.paused = True
                out.append(self._action("stopPause", now))
        elif self.paused or (self.last_msg or {}).get("paused"):
            self.paused = False
            out.append(self._action("startPause", now))
        return out, None

    def _shrink(self, now: float, why: str) -> tuple[list, str]:
        self.last_refusal = why
        if self.planner.active:
            return [self._action("cancelOrder", now)], why
        return [], why

    def tick(self, now: float) -> list:
        """Pause the AGV when the authority it holds has expired (a vehicle node brakes then)."""
        if self.held is not None and now >= self.held.expiry and not self.paused and self.online:
            self.paused = True
            self.counts["expiry_pauses"] += 1
            return [self._action("stopPause", now)]
        return []

    def status(self) -> dict:
        a = self.held
        return {"agv_id": self.agv_id, "state": self.mode, "reason": self.reason, "vda5050": True,
                "serialNumber": self.serial, "connection": self.connection, "broker": self.broker_up,
                "edge": None if self.last_state is None else self.last_state.edge,
                "position": None if self.last_state is None else self.last_state.position,
                "commands": self.counts["accepted"], "refused": self.counts["refused_messages"],
                "outdated": self.counts["outdated"], "expired": self.counts["expired"],
                "not_covering": self.counts["not_covering"], "orders": self.counts["orders"],
                "order": self.planner.order_id, "order_update": self.planner.update_id,
                "commands_ignored": self.counts["commands_ignored"],
                "expiry_pauses": self.counts["expiry_pauses"], "cancels_resent": self.counts["cancels_resent"],
                "last_refusal": self.last_refusal,
                "agv_errors": self.agv_errors[-3:], "protective_stops": self.protective_stops,
                "age_ms": {"state": _median_max_ms(self.state_ages), "command": _median_max_ms(self.command_ages)},
                "authority": None if a is None else {"limit": list(a.limit), "expiry": a.expiry,
                                                     "edges": a.edges}}


#: The operating modes in which an AGV takes orders from the master control (VDA 5050 2.0, 6.10.6).
CONTROLLED_MODES = ("AUTOMATIC", "SEMIAUTOMATIC")


def not_in_control(state: dict) -> str | None:
    """Why a (decoded) VDA 5050 state says the AGV is not driving under the master control now, or
    None: an operating mode other than AUTOMATIC or SEMIAUTOMATIC, an e-stop, a protective field
    violation, or an error of level FATAL."""
    mode = state.get("operatingMode")
    if mode not in CONTROLLED_MODES:
        return f"AGV in operatingMode {mode}: not under the master control (orders are not sent)"
    safety = state.get("safetyState") or {}
    if safety.get("eStop", "NONE") != "NONE":
        return f"AGV e-stop {safety['eStop']}"
    if safety.get("fieldViolation"):
        return "AGV protective field violated"
    fatal = [e for e in state.get("errors") or () if e.get("errorLevel") == "FATAL"]
    if fatal:
        return f"AGV error FATAL: {fatal[-1].get('errorDescription') or fatal[-1].get('errorType')}"
    return None


def _median_max_ms(ages) -> list | None:
    """[median, max] of ages (s) in ms, or None without any."""
    xs = sorted(ages)
    return [round(xs[len(xs) // 2] * 1e3, 1), round(xs[-1] * 1e3, 1)] if xs else None
