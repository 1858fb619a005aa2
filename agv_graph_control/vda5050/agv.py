"""A simulated VDA 5050 AGV: the package's vehicle kinematics behind VDA 5050 messages (pure Python).

`SimulatedAgv` takes ``order`` and ``instantActions`` messages and gives ``state``,
``connection``, ``factsheet`` and ``visualization`` messages; its motion is
`agv_graph_control.control.kinematics.VehicleKinematics` following the released base as its
route (the same braking law as a vehicle node: it stops at or before the last base node).
The MQTT side is `agv_graph_control.vda5050.mqtt.run_agv`.

An order is refused (with an ``errors`` entry in the state, and no motion) when it breaks the
schema, its headerId does not follow the last one, it is for another AGV, it names nodes or
edges that are not on the graph, its nodes and edges do not alternate by sequenceId, its first
node is not where the AGV is (a new order), it is older than the order held (an old
``orderUpdateId``), or an update does not start at the last base node (the stitching node).
"""

from __future__ import annotations

import collections
import math

from agv_graph_control.control.kinematics import VehicleKinematics
from agv_graph_control.control.movement_authority import MovementAuthority, Segment
from agv_graph_control.vda5050.mapping import (Point, check_vertex_names, heading, node_id, project_xy,
                                              resolve_node, xy)
from agv_graph_control.vda5050.protocol import Header, MessageError, Sequencer, decode

#: How far (graph length units) the first node of a new order may be from the AGV.
START_TOLERANCE = 0.01
#: Errors kept in the state (the newest).
MAX_ERRORS = 5
#: Action states kept in the state (the newest).
MAX_ACTION_STATES = 20
SUPPORTED_ACTIONS = ("stopPause", "startPause", "cancelOrder")
#: The most bytes of one message it reads (a larger one is refused before it is parsed).
MAX_MESSAGE_BYTES = 1_000_000
#: The most nodes (and edges) of one order, and actions of one instantActions message: its
#: factsheet's ``maxArrayLens``. A 50,000-node order took the loop seconds to take, and its
#: states stopped meanwhile; real orders are a few nodes of base and horizon.
MAX_ARRAY_LENS = {"order.nodes": 1000, "order.edges": 999, "instantActions.actions": 100}


class SimulatedAgv:
    """One simulated AGV speaking VDA 5050.

    Parameters
    ----------
    graph : GuidePathGraph
    manufacturer, serial : str
    edge, position : start point
    max_speed, deceleration : float
        Speed limit and braking deceleration (graph lengths per s, per s^2).
    map_id : str
        The ``mapId`` of its positions.
    """

    def __init__(self, graph, manufacturer: str, serial: str, edge: str, position: float,
                 max_speed: float, deceleration: float, map_id: str = "graph"):
        check_vertex_names(graph)
        self.graph, self.manufacturer, self.serial, self.map_id = graph, manufacturer, serial, map_id
        self.kin = VehicleKinematics(graph, edge, position, max_speed)
        self.deceleration = float(deceleration)
        self.header = Header(manufacturer, serial)
        self.sequencer = Sequencer()
        self.order_id, self.update_id = "", 0
        self.nodes: list = []         # remaining order nodes (dicts with "_p": Point)
        self.edges: list = []         # remaining order edges (dicts with "_seg": Segment)
        self.base_end: tuple | None = None   # (nodeId, sequenceId) of the last base node
        self.last_node_id, self.last_node_seq = "", 0
        self.since_node = 0.0
        self.paused = False
        self.cancelling: str | None = None   # actionId of a cancelOrder being carried out
        self.cancelled = False
        self.action_states: collections.deque = collections.deque(maxlen=MAX_ACTION_STATES)
        self.errors: collections.deque = collections.deque(maxlen=MAX_ERRORS)
        self.refused = 0

    # ------------------------------------------------------------------ messages in
    def _error(self, kind: str, why: str, refs=()) -> str:
        self.refused += 1
        self.errors.append({"errorType": kind, "errorLevel": "WARNING", "errorDescription": why,
                            "errorReferences": [{"referenceKey": k, "referenceValue": str(v)} for k, v in refs]})
        return why

    def on_message(self, topic: str, payload, now: float) -> str | None:
        """Take an ``order`` or ``instantActions`` message; None if taken, else why it is refused."""
        if isinstance(payload, (bytes, bytearray, str)) and len(payload) > MAX_MESSAGE_BYTES:
            return self._error("validationError", f"{topic}: {len(payload)} bytes, more than this AGV reads "
                               f"({MAX_MESSAGE_BYTES}); send shorter orders (a base and a short horizon)")
        try:
            msg = decode(topic, payload, self.manufacturer, self.serial)
        except MessageError as exc:
            return self._error("validationError", str(exc))
        for key, most in MAX_ARRAY_LENS.items():
            kind, _, field = key.partition(".")
            if kind == topic and len(msg.get(field) or ()) > most:
                return self._error("validationError", f"{topic}: {len(msg[field])} {field}, more than this AGV "
                                   f"takes ({most}, its factsheet's maxArrayLens {key})")
        why = self.sequencer.check(topic, msg)
        if why is not None:
            return self._error("validationError", why, [("topic", topic), ("headerId", msg["headerId"])])
        if topic == "order":
            return self._on_order(msg)
        if topic == "instantActions":
            for a in msg["actions"]:
                self._on_action(a)
            return None
        return self._error("validationError", f"{topic}: an AGV takes only order and instantActions")

    @property
    def has_order(self) -> bool:
        return bool(self.nodes or self.edges)

    def _parse(self, msg: dict):
        """The order's nodes and edges with their points on the graph; MessageError if they do not fit."""
        nodes = sorted(msg["nodes"], key=lambda n: n["sequenceId"])
        edges = sorted(msg["edges"], key=lambda e: e["sequenceId"])
        if len(edges) != len(nodes) - 1:
            raise MessageError(f"order {msg['orderId']}: {len(nodes)} nodes need {len(nodes) - 1} edges "
                               f"between them, got {len(edges)}")
        if not nodes[0]["released"]:
            raise MessageError(f"order {msg['orderId']}: its first node {nodes[0]['nodeId']} (sequenceId "
                               f"{nodes[0]['sequenceId']}) is a horizon node: an order's base starts with its "
                               "first node, released")
        released = True
        out_n, out_e = [], []
        for k, n in enumerate(nodes):
            if k and not (nodes[k - 1]["sequenceId"] < edges[k - 1]["sequenceId"] < n["sequenceId"]):
                raise MessageError(f"order {msg['orderId']}: nodes and edges must alternate by sequenceId "
                                   f"(node {nodes[k - 1]['sequenceId']}, edge {edges[k - 1]['sequenceId']}, "
                                   f"node {n['sequenceId']})")
            if n["released"] and not released:
                raise MessageError(f"order {msg['orderId']}: released node {n['nodeId']} (sequenceId "
                                   f"{n['sequenceId']}) after a horizon node: the base comes first")
            released = released and n["released"]
        for k, e in enumerate(edges):
            a, b = nodes[k], nodes[k + 1]
            if e["startNodeId"] != a["nodeId"] or e["endNodeId"] != b["nodeId"]:
                raise MessageError(f"order {msg['orderId']}: edge {e['edgeId']} (sequenceId {e['sequenceId']}) "
                                   f"must run from node {a['nodeId']} to {b['nodeId']}")
            if e["released"] and not b["released"]:
                raise MessageError(f"order {msg['orderId']}: released edge {e['sequenceId']} ends at a "
                                   "horizon node")
            pa, pb = resolve_node(self.graph, a["nodeId"], e["edgeId"]), resolve_node(self.graph, b["nodeId"], e["edgeId"])
            if pa is None or pb is None:
                bad = a["nodeId"] if pa is None else b["nodeId"]
                raise MessageError(f"order {msg['orderId']}: node {bad} is not on edge {e['edgeId']} of this "
                                   "AGV's map (a vertex of the edge or <edge>@<distance>)")
            out_e.append({**e, "_seg": Segment(e["edgeId"], pa.dist, pb.dist)})
            out_n.append({**a, "_p": pa})
            if k == len(edges) - 1:
                out_n.append({**b, "_p": pb})
        if not edges:
            p = resolve_node(self.graph, nodes[0]["nodeId"], self.kin.edge)
            if p is None:
                pos = nodes[0].get("nodePosition")
                if pos is None:
                    raise MessageError(f"order {msg['orderId']}: node {nodes[0]['nodeId']} is not on this AGV's map")
                p, _ = project_xy(self.graph, pos["x"], pos["y"])
            out_n.append({**nodes[0], "_p": p})
        for k in range(len(out_e) - 1):
            s1, s2 = out_e[k]["_seg"], out_e[k + 1]["_seg"]
            if self.graph.vertex_at(s1.edge, s1.end, 1e-6) is None and (s1.edge != s2.edge or s1.direction * s2.direction < 0):
                raise MessageError(f"order {msg['orderId']}: edges {k} and {k + 1} do not join (a turn inside an edge)")
        return out_n, out_e

    def _on_order(self, msg: dict) -> str | None:
        oid, uid = msg["orderId"], msg["orderUpdateId"]
        refs = [("orderId", oid), ("orderUpdateId", uid), ("headerId", msg["headerId"])]
        if oid == self.order_id:
            if uid < self.update_id:
                return self._error("orderUpdateError", f"order {oid}: orderUpdateId {uid} is older than the one "
                                   f"held ({self.update_id}); refused", refs)
            if uid == self.update_id:
                return None  # a repeated message: discarded, as the specification asks
            if self.cancelled:
                return self._error("orderUpdateError", f"order {oid} was cancelled; send a new orderId", refs)
        elif self.has_order:
            return self._error("orderError", f"order {oid}: order {self.order_id} is still active; update it "
                               "(same orderId) or cancel it (instant action cancelOrder) first", refs)
        try:
            nodes, edges = self._parse(msg)
        except MessageError as exc:
            return self._error("orderError" if oid != self.order_id else "orderUpdateError", str(exc), refs)
        first = nodes[0]
        if oid == self.order_id:
            if self.base_end is None or (first["nodeId"], first["sequenceId"]) != self.base_end:
                return self._error("orderUpdateError", f"order {oid} update {uid}: it must start at the last base "
                                   f"node {self.base_end}, got ({first['nodeId']}, {first['sequenceId']})", refs)
            keep_n = [n for n in self.nodes if n["released"] and n["sequenceId"] < first["sequenceId"]]
            keep_e = [e for e in self.edges if e["released"] and e["sequenceId"] < first["sequenceId"]]
            if keep_e and edges:
                # The join at the stitching node, as inside one order: no turn inside an edge.
                s1, s2 = keep_e[-1]["_seg"], edges[0]["_seg"]
                if self.graph.vertex_at(s1.edge, s1.end, 1e-6) is None and (
                        s1.edge != s2.edge or s1.direction * s2.direction < 0):
                    return self._error("orderUpdateError", f"order {oid} update {uid}: its first edge turns back "
                                       f"at the stitching node {first['nodeId']}, inside edge {s1.edge} (a turn "
                                       "inside an edge)", refs)
            new_n = [n for n in nodes if n["sequenceId"] > first["sequenceId"]]
            # The stitching node stays in nodeStates while it is ahead of the AGV.
            if any(n["sequenceId"] == first["sequenceId"] for n in self.nodes):
                new_n.insert(0, next(n for n in self.nodes if n["sequenceId"] == first["sequenceId"]))
            self.nodes, self.edges = keep_n + new_n, keep_e + edges
        else:
            here = Point(self.kin.edge, self.kin.position)
            d = self.graph.distance((here.edge, here.dist), (first["_p"].edge, first["_p"].dist))
            if float(d) > START_TOLERANCE:
                return self._error("orderError", f"order {oid}: its first node {first['nodeId']} is {float(d):.4g} "
                                   f"from the AGV at {node_id(self.graph, here)} (at most {START_TOLERANCE:g})", refs)
            self.order_id, self.cancelled = oid, False
            self.last_node_id, self.last_node_seq, self.since_node = first["nodeId"], first["sequenceId"], 0.0
            self.nodes, self.edges = nodes[1:], edges
            # Standing on the first node: it counts as traversed.
        self.update_id = uid
        base = [n for n in nodes if n["released"]]
        self.base_end = (base[-1]["nodeId"], base[-1]["sequenceId"]) if base else self.base_end
        return None

    def _on_action(self, a: dict) -> None:
        kind, aid = a["actionType"], a["actionId"]
        status, result = "FINISHED", ""
        if kind == "stopPause":
            self.paused = True
        elif kind == "startPause":
            self.paused = False
        elif kind == "cancelOrder":
            if not self.has_order:
                status, result = "FAILED", "no order to cancel"
                self._error("noOrderToCancel", "cancelOrder: there is no order to cancel", [("actionId", aid)])
            else:
                self.cancelling, status = aid, "RUNNING"
        else:
            status, result = "FAILED", f"action {kind} is not supported (supported: {', '.join(SUPPORTED_ACTIONS)})"
            self._error("actionNotSupported", result, [("actionId", aid)])
        self.action_states.append({"actionId": aid, "actionType": kind, "actionStatus": status,
                                   "resultDescription": result})

    # ------------------------------------------------------------------ motion
    def _base(self) -> list:
        out = []
        for e in self.edges:
            if not e["released"]:
                break
            out.append(e)
        return out

    def step(self, dt: float) -> None:
        """Advance ``dt`` seconds along the released base (braking when paused or cancelling)."""
        kin = self.kin
        base = self._base()
        go = not self.paused and self.cancelling is None
        if not base:
            kin.authority, kin.velocity, kin.route_speed = None, 0.0, 0.0
        else:
            segs = tuple(e["_seg"] for e in base)
            kin.authority = MovementAuthority(segs, 1.0, math.inf)
            kin.route_speeds = [min(float(e.get("maxSpeed", kin.max_speed)), kin.max_speed) for e in base]
            s0 = self.since_node
            kin.edge, kin.position = segs[0].edge, segs[0].start + segs[0].direction * min(s0, segs[0].length)
            route = kin.authority
            kin.follow(dt, self.deceleration, go)
            # Where the step really went along the base (the kinematics' step is exact in
            # continuous time: its travel is not the end speed times dt).
            s1 = route.locate(self.graph, kin.edge, kin.position)
            if s1 is None:
                s1 = s0 + kin.route_speed * dt
            s1 = min(max(s1, 0.0), route.length)
            # Nodes passed: every edge whose end lies at or behind s1.
            acc = 0.0
            passed = 0
            for e in base:
                if acc + e["_seg"].length <= s1 + 1e-9:
                    acc += e["_seg"].length
                    passed += 1
                else:
                    break
            for _ in range(passed):
                e = self.edges.pop(0)
                n = self.nodes.pop(0)
                self.last_node_id, self.last_node_seq = n["nodeId"], n["sequenceId"]
            self.since_node = max(0.0, s1 - acc)
            if passed == len(base):
                kin.velocity = kin.route_speed = 0.0 if not self._base() else kin.route_speed
        if self.cancelling is not None and kin.velocity == 0.0:
            self.nodes, self.edges = [], []
            self.cancelled = True
            for st in self.action_states:
                if st["actionId"] == self.cancelling:
                    st["actionStatus"] = "FINISHED"
            self.cancelling = None

    # ------------------------------------------------------------------ messages out
    def _direction(self) -> int:
        base = self._base()
        return base[0]["_seg"].direction if base else (1 if self.kin.velocity >= 0 else -1)

    def position(self) -> dict:
        x, y = xy(self.graph, Point(self.kin.edge, self.kin.position))
        th = heading(self.graph, self.kin.edge, self.kin.position, self._direction() or 1)
        return {"x": x, "y": y, "theta": th, "mapId": self.map_id, "positionInitialized": True}

    def state(self, now: float) -> dict:
        v = abs(self.kin.velocity)
        strip = lambda d: {k: val for k, val in d.items() if not k.startswith("_")}  # noqa: E731
        return {**self.header.make("state", now),
                "orderId": self.order_id, "orderUpdateId": self.update_id,
                "lastNodeId": self.last_node_id, "lastNodeSequenceId": self.last_node_seq,
                "driving": v > 0.0, "paused": self.paused,
                "newBaseRequest": self.has_order and not self._base(),
                "distanceSinceLastNode": self.since_node, "operatingMode": "AUTOMATIC",
                "nodeStates": [{k: val for k, val in strip(n).items() if k != "actions"} for n in self.nodes],
                "edgeStates": [{"edgeId": e["edgeId"], "sequenceId": e["sequenceId"], "released": e["released"]}
                               for e in self.edges],
                "agvPosition": self.position(), "velocity": {"vx": v, "vy": 0.0, "omega": 0.0},
                "loads": [], "actionStates": list(self.action_states),
                "batteryState": {"batteryCharge": 100.0, "charging": False},
                "errors": list(self.errors), "information": [],
                "safetyState": {"eStop": "NONE", "fieldViolation": False}}

    def connection(self, state: str, now: float) -> dict:
        return {**self.header.make("connection", now), "connectionState": state}

    def visualization(self, now: float) -> dict:
        return {**self.header.make("visualization", now), "agvPosition": self.position(),
                "velocity": {"vx": abs(self.kin.velocity), "vy": 0.0, "omega": 0.0}}

    def factsheet(self, now: float, state_interval: float) -> dict:
        return {**self.header.make("factsheet", now),
                "typeSpecification": {"seriesName": "agv_graph_control simulated AGV", "agvKinematic": "DIFF",
                                      "agvClass": "CARRIER", "maxLoadMass": 0.0,
                                      "localizationTypes": ["NATURAL"], "navigationTypes": ["PHYSICAL_LINE_GUIDED"]},
                "physicalParameters": {"speedMin": 0.0, "speedMax": self.kin.max_speed,
                                       "accelerationMax": 1e6, "decelerationMax": self.deceleration,
                                       "heightMax": 0.5, "heightMin": 0.2, "width": 0.05, "length": 0.05},
                "protocolLimits": {"maxStringLens": {}, "maxArrayLens": dict(MAX_ARRAY_LENS),
                                   "timing": {"minOrderInterval": 0.0, "minStateInterval": state_interval,
                                              "defaultStateInterval": state_interval}},
                "protocolFeatures": {"optionalParameters": [],
                                     "agvActions": [{"actionType": a, "actionScopes": ["INSTANT"]}
                                                    for a in SUPPORTED_ACTIONS]},
                "agvGeometry": {}, "loadSpecification": {}}
