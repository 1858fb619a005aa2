"""The ``traffic`` node: the fleet traffic supervisor (the whole layout, or one region of it)."""

from __future__ import annotations

import collections
import json
import os
import sys
import time
import zlib
from pathlib import Path

import numpy as np

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, String
from visualization_msgs.msg import Marker, MarkerArray

from agv_graph_control.control.fleet_live import FleetStartError, LiveFleet, YieldRule, live_settings
from agv_graph_control.control.movement_authority import AuthorityError, authority_from_lists
from agv_graph_control.control.payloads import TRAFFIC_DIAGNOSTICS
from agv_graph_control.control.region_control import (HandoverMessageError, RegionControl, decode, encode,
                                                      region_name)
from agv_graph_control.control.settings import TrafficSettings, help_text
from agv_graph_control.control.stamped_state import StateError, WriterWatch, check_not_ahead
from agv_graph_control.fleet import replica
from agv_graph_control.fleet.layout import LayoutError
from agv_graph_control.nodes import topics
from agv_graph_control.nodes.common import (LogThrottle, QOS, held_authority, main_for, stamp_seconds,
                                            state_from_message)
from agv_graph_control.nodes.managed import ManagedNode
from agv_graph_control.nodes.realtime import process_status

DESCRIPTION = """traffic: the fleet traffic supervisor (agv_graph_control).

Runs the fleet controller of `agv simulate fleet` (the same method object, default
'field': lanes, junction regions with the Y-graph navigation function, route
reservations) on the AGVs' stamped states, every 1/control_rate s, and sends each AGV
a movement authority granted against the other AGVs' claims, so that any two stay
min_separation apart whatever the delays. Takes orders from the dispatcher
(/fleet/assignments), runs the dwell at the pick and drop stations, reports progress
(/fleet/progress). Starts when every AGV is docked at its own station.

usage: traffic [--help] --ros-args [-p NAME:=VALUE ...] [--params-file FILE]

%s

With regions > 1 every region runs the controller on every AGV's state and grants
authorities only to the AGVs it owns, against the envelopes of the others; an AGV leaving
the region is handed over (offer, accept, release) on /fleet/handover. A region starts
afresh once it hears every other region's status and none started; one that finds the
fleet running joins it (a running region's replica, the AGVs in its region no one owns).

topics: subscribes /agv/<id>/state, /fleet/assignments (regions: /fleet/handover,
/fleet/replica_request, /fleet/replica, /fleet/decisions; /agv/<id>/cmd with hear_authorities); publishes /agv/<id>/cmd,
/fleet/progress, /fleet/status, /diagnostics. See docs/ros.md.
"""


#: AGV colours in the fleet markers, by the stage of its order (None: no order).
STAGE_COLORS = {None: (0.55, 0.55, 0.55), "to_pick": (0.15, 0.35, 0.85), "picking": (0.1, 0.7, 0.8),
                "to_drop": (0.9, 0.5, 0.1), "dropping": (0.85, 0.75, 0.1)}
#: Points per route segment in the authority markers.
SEGMENT_POINTS = 6
#: Regions: how often each publishes its replica's decisions (s), the least time between two
#: resynchronisations of a region's replica, and how long it waits for the replica it asked for.
DECISIONS_PERIOD = 0.5
RESYNC_INTERVAL = 2.0
RESYNC_TIMEOUT = 2.0
#: Regions: a region answers each other region's replica requests at most this often (s, node
#: clock). Requesters ask again every 0.5 s at most; a flood of requests costs one snapshot each.
REPLICA_ANSWER_INTERVAL = 0.25
#: Regions: a region's status (published every 0.5 s) counts as current this long (s, node clock);
#: a fresh start or a join needs a current status of every other region.
STATUS_CURRENT = 2.0
#: The longest region status read (characters): hostile input is bounded.
STATUS_MAX_CHARS = 1_000_000


class TrafficNode(ManagedNode):
    """Thin ROS adapter over `agv_graph_control.control.fleet_live.LiveFleet`.

    A managed node (`agv_graph_control.nodes.managed`): its parameters are read at configure;
    inactive, it runs no control step and answers every new state of the AGVs it commands with
    a standstill authority (its order events wait; a region takes no AGV over meanwhile).
    """

    def __init__(self, **kwargs):
        # Every parameter: control.settings.TrafficSettings (default, range, unit, meaning).
        super().__init__("traffic", TrafficSettings, **kwargs)

    def configure(self) -> None:
        """Read the parameters and build the fleet controller (lifecycle configure)."""
        from agv_graph_control.graph import load_graph

        st = self.settings
        self.rate = st.control_rate
        self.agv_ids = [topics.check_agv_id(i) for i in st.agv_ids]
        if len(set(self.agv_ids)) != len(self.agv_ids):
            raise ValueError(f"agv_ids {self.agv_ids}: give distinct ids")
        self.graph = load_graph(st.graph)
        try:
            settings = live_settings(separation=st.separation, max_speed=st.max_speed,
                                     max_acceleration=st.max_acceleration, dwell=st.dwell,
                                     time_step=1.0 / self.rate, min_separation=st.min_separation,
                                     validity=st.validity, deceleration=st.deceleration,
                                     state_timeout=st.state_timeout,
                                     out_of_service_after=st.out_of_service_after, method=st.method,
                                     staging=not (st.regions > 1 or st.partition),
                                     out_of_service=not (st.regions > 1 or st.partition))
            self.fleet = LiveFleet(self.graph, self.agv_ids, settings)
        except LayoutError as exc:
            raise ValueError(f"the fleet is refused: {exc}") from None
        except ValueError as exc:
            raise ValueError(f"the fleet settings are refused: {exc} (the time step is "
                             f"1 / control_rate = {1.0 / self.rate:g} s)") from None
        self.region = None   # RegionControl when regions > 1
        k, region, groups, validity = st.regions, st.region, st.partition, st.validity
        self.resume_wait, self.handover_drop, self.hear_authorities = (st.resume_wait, st.handover_drop,
                                                                       st.hear_authorities)
        self.state_file = Path(st.state_file) if st.state_file else None
        self.resume = None   # while resuming: {"since": mono, "asked": mono, "replica": bytes | None}
        #            (and "join": True while joining a fleet other regions started)
        self.region_statuses = {}   # regions: other region -> (node clock at receipt, started, owned AGVs, epochs)
        self.replicas_sent = 0
        self.replica_requests_ignored = 0   # from no other region of the partition, or too soon
        self._replica_answered = {}         # region -> node clock of the last replica sent to it
        self._rng = np.random.default_rng(zlib.crc32(self.get_name().encode()))
        self.handover_dropped = 0
        self.handover_refused = 0
        self.takeover_grants = 0    # AGVs answered at once on a take-over (between steps)
        self.resync = None          # while resynchronising: {"of", "asked", "why"}
        self.last_resync = -float("inf")
        self._resync_turn = -1          # the last other region asked after a failed step (in turn)
        self.disagreements = 0
        self.resyncs = 0
        self.resync_refused = 0
        self.decisions_refused = 0
        self.last_disagreement = None
        if (k > 1 or groups or self.state_file is not None) and not replica.replicable(self.fleet.method):
            raise ValueError(f"method {st.method!r} cannot run in regions or resume from a state file (its "
                             f"state has no replica format): use method {', '.join(replica.SPECS)}")
        if k > 1 or groups:
            self.region = self._region_control(int(k), int(region), groups, validity)
            # The partition's other regions, lowest first (the order a failed step asks them in).
            self._region_names = tuple(region_name(r) for r in range(self.region.partition.k)
                                       if r != self.region.region)
            self.fleet.yield_rule = YieldRule.PAIRWISE   # the yield rule (docs/ros.md, "Regions")
        elif region != 0:
            raise ValueError(f"region {region}: with regions = 1 the only region is 0")
        self.latest = {i: None for i in self.agv_ids}   # id -> (StampedState, held, header stamp, mono)
        self.last_seen = {i: None for i in self.agv_ids}
        self.refused_states = 0
        self.start_reason = "waiting for the states of every AGV"
        self._due = LogThrottle()  # per-key log throttle
        self._step_times = collections.deque(maxlen=1000)
        self._latency = collections.deque(maxlen=4000)   # state receipt -> command publication (s)
        self._periods = collections.deque(maxlen=1000)
        self._last_step = None
        self.events = 0
        self.step_errors = 0
        self.assignment_seq = None
        self.assignments = {}
        self.cmd_pubs = {i: self.create_publisher(JointState, topics.command_topic(i), QOS["command"])
                         for i in self.agv_ids}
        self.writers = WriterWatch(self.graph, max_speed=st.max_speed)
        self.conflict_reason = None
        for i in self.agv_ids:
            self.create_subscription(JointState, topics.state_topic(i),
                                     lambda m, i=i: self.on_state(i, m), QOS["sensor"])
        self.create_subscription(String, topics.FLEET_ASSIGNMENTS, self.on_assignments, QOS["latched"])
        if self.region is not None:
            # Every region hears every AGV's state (above), the hand-over messages, and replica
            # requests and answers. Not the others' authorities: an AGV it does not command
            # claims its envelope (LiveFleet.claims), which covers any authority granted to it.
            if self.hear_authorities:
                for i in self.agv_ids:
                    self.create_subscription(JointState, topics.command_topic(i),
                                             lambda m, i=i: self.on_authority(i, m), QOS["command_queue"])
            self.handover_pub = self.create_publisher(String, topics.FLEET_HANDOVER, QOS["handover"])
            self.create_subscription(String, topics.FLEET_HANDOVER, self.on_handover, QOS["handover"])
            self.replica_pub = self.create_publisher(String, topics.FLEET_REPLICA, QOS["handover"])
            self.replica_request_pub = self.create_publisher(String, topics.FLEET_REPLICA_REQUEST, QOS["handover"])
            self.create_subscription(String, topics.FLEET_REPLICA, self.on_replica, QOS["handover"])
            self.create_subscription(String, topics.FLEET_REPLICA_REQUEST, self.on_replica_request,
                                     QOS["handover"])
            # Replicas that disagree (fleet.replica.ReplicaWatch): found by comparing decisions,
            # ended by a resync (on_decisions, on_replica).
            self.watch = replica.ReplicaWatch()
            self.decisions_pub = self.create_publisher(String, topics.FLEET_DECISIONS, QOS["handover"])
            self.create_subscription(String, topics.FLEET_DECISIONS, self.on_decisions, QOS["handover"])
            self.create_timer(DECISIONS_PERIOD, self.publish_decisions)
            # The other regions' statuses: whether they started and what they own, for a safe
            # fresh start or join (`_region_start`).
            self.create_subscription(String, topics.FLEET_STATUS, self.on_region_status, QOS["latched"])
            if self.region.load(self.clock()):
                self.resume = {"since": None, "asked": None, "replica": None}  # since: the first try
                self.get_logger().info(f"region {self.region.name}: resuming from {self.state_file} (owns "
                                       f"{', '.join(sorted(self.region.side.owned)) or 'no AGV'})")
        elif self.state_file is not None and self._snapshot_path().exists():
            self.resume = {"since": None, "asked": None, "replica": None}
        if self.state_file is not None:
            self.create_timer(1.0, self.save_snapshot)
        self.progress_pub = self.create_publisher(String, topics.FLEET_PROGRESS, QOS["event"])
        self.status_pub = self.create_publisher(String, topics.FLEET_STATUS, QOS["latched"])
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, QOS["diagnostics"])
        self.marker_pub = self.create_publisher(MarkerArray, topics.FLEET_MARKERS, QOS["latched"])
        self.last_authority = {}
        self.create_timer(1.0 / self.rate, self.step)
        self.create_timer(0.5, self.publish_markers)
        self.create_timer(0.5, self.publish_status)
        self.create_timer(1.0, self.publish_diagnostics)
        where = "" if self.region is None else (f", region {self.region.region} of {self.region.partition.k} "
                                                  f"({int(np.sum(self.region.partition.vertex_region == self.region.region))} vertices)")
        self.get_logger().info(f"traffic: {len(self.agv_ids)} AGVs on {self.graph.name or st.graph}, method "
                               f"{st.method}, separation {st.separation:g} m (authorities {st.min_separation:g} m), "
                               f"{self.rate:g} Hz{where}")

    def _region_control(self, k: int, region: int, groups, validity: float) -> RegionControl:
        from agv_graph_control.control.regions import explicit_partition, partition

        lay = self.fleet.layout
        if groups:
            table: dict = {}
            for entry in groups:
                name, sep_, r = str(entry).rpartition("=")
                if not sep_ or not r.strip().isdigit():
                    raise ValueError(f"partition entry {entry!r}: write VERTEX=REGION (REGION a number)")
                table.setdefault(int(r), []).append(name)
            if sorted(table) != list(range(len(table))):
                raise ValueError(f"partition: regions {sorted(table)}; number them 0 to {len(table) - 1}")
            if len(table) != k:
                raise ValueError(f"partition has {len(table)} regions but regions = {k}: give the same number")
            part = explicit_partition(lay, [table[r] for r in range(k)])
        else:
            part = partition(lay, k)
        return RegionControl(lay, part, region, self.agv_ids, validity, self.state_file)

    def _snapshot_path(self) -> Path:
        return self.state_file.with_name(self.state_file.name + ".fleet")

    def clock(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # ------------------------------------------------------------------ inputs
    def on_state(self, agv_id: str, msg: JointState) -> None:
        try:
            # A state from further ahead than a fresh one may be old is not one of the AGV's.
            st = check_not_ahead(state_from_message(agv_id, msg, self.graph), self.clock(),
                                 self.settings.state_timeout)
        except StateError as exc:
            self.refused_states += 1
            if self._due("state", 1.0):
                self.get_logger().warning(f"refused state of {agv_id}: {exc}")
            return
        self.writers.observe(st, self.seconds())
        old = self.latest[agv_id]
        if old is not None and st.stamp <= old[0].stamp:
            return
        held = held_authority(msg)
        self.latest[agv_id] = (st, held, msg.header.stamp, time.perf_counter())
        self.last_seen[agv_id] = self.clock()  # the ROS clock (simulated or system): the dispatcher compares

    def on_authority(self, agv_id: str, msg: JointState) -> None:
        """An authority granted to ``agv_id`` (by any region): into the ledger."""
        try:
            a = authority_from_lists(msg.name, msg.position, msg.effort, stamp_seconds(msg.header.stamp),
                                     self.graph)
        except AuthorityError:
            return  # the vehicle refuses it as well
        if a.stamp > self.clock() + self.settings.state_timeout:
            return  # from the future: the vehicle refuses it, and kept it would never expire here
        self.fleet.record(agv_id, a)
        self.last_authority[agv_id] = a

    def _plain_states(self) -> dict:
        return {i: v[0] for i, v in self.latest.items() if v is not None}

    def _send(self, messages) -> None:
        for to, m in messages:
            self.handover_pub.publish(String(data=encode(to, m)))

    def on_handover(self, msg: String) -> None:
        try:
            to, m = decode(msg.data)
        except HandoverMessageError as exc:
            self.handover_refused += 1
            if self._due("handover", 1.0):
                self.get_logger().warning(f"refused hand-over message {msg.data[:80]!r}: {exc}")
            return
        if to != self.region.name or self.resume is not None or not self.active:
            return  # inactive: offers stay unanswered (as to a dead region), the AGVs stay with their owner
        if self.handover_drop > 0.0 and self._rng.random() < self.handover_drop:
            self.handover_dropped += 1
            return
        side = self.region.side
        before, was = dict(side.owned), (dict(side.offering), dict(side.releasing))
        answers = self.region.receive(to, m, self.clock(), self._plain_states())  # state file written
        # The status first, the answers after: a release's ack reaches the old owner (which then
        # reports the AGV gone) only after this region has reported it taken.
        if (dict(side.offering), dict(side.releasing), dict(side.owned)) != (*was, before):
            self.publish_status()
        self._send(answers)
        if self.region.side.owned != before:
            got = set(self.region.side.owned) - set(before)
            gone = set(before) - set(self.region.side.owned)
            if got and self.fleet.started:
                # Taken over: answer it now, not at the next step (the old owner stopped
                # commanding it at the accept; waiting eats into its authority's validity).
                states = {i: (v[0], v[1]) for i, v in self.latest.items() if v is not None}
                now = self.clock()
                try:
                    grants = self.fleet.grant_now(sorted(got), states, now, commanded=self.region.commanding(now))
                except Exception as exc:  # as in step: no command now, the next step tries again
                    grants = []
                    if self._due("grant_now", 1.0):
                        self.get_logger().error(f"immediate grant failed ({type(exc).__name__}: {exc})")
                self._publish_grants(grants, now)
                self.takeover_grants += len(grants)
            self.get_logger().info(f"region {self.region.name}: "
                                   + ", ".join([f"took {a} (epoch {self.region.side.owned[a]})" for a in sorted(got)]
                                               + [f"handed {a} over" for a in sorted(gone)]))

    def on_region_status(self, msg: String) -> None:
        """Another region's status: whether it started and the AGVs it owns (hostile input:
        bounded, every field checked; anything else is ignored)."""
        if len(msg.data) > STATUS_MAX_CHARS:
            return
        try:
            d = json.loads(msg.data)
            r, k = d["region"], d["regions"]
            if type(r) is not int or k != self.region.partition.k or not 0 <= r < k or r == self.region.region:
                return
            started, owned, epochs = d["started"], d["owned"], d.get("epochs", {})
            if type(started) is not bool or not isinstance(owned, dict) or not isinstance(epochs, dict):
                return
            known = set(self.agv_ids)
            epochs = {a: e for a, e in epochs.items() if a in known and type(e) is int and 0 <= e < 2 ** 53}
        except (ValueError, KeyError, TypeError, RecursionError):
            return
        self.region_statuses[r] = (self.seconds(), started, frozenset(str(a) for a in owned), epochs)

    def _silent_regions(self) -> list[str]:
        """The other regions without a current status (`STATUS_CURRENT`)."""
        now = self.seconds()
        return [f"r{r}" for r in range(self.region.partition.k) if r != self.region.region
                and (r not in self.region_statuses or now - self.region_statuses[r][0] > STATUS_CURRENT)]

    def _region_start(self, states, now: float) -> str | None:
        """With regions, before a fresh start: None if this region may start afresh, else why not.

        A fresh start needs every AGV docked, a current status of every other region, none of
        them started, and no AGV holding a young authority. Where another region has started, or
        some AGV is being commanded, this region joins instead (`_try_resume`, "join"): a fresh
        start then would take AGVs by where they are, and some may be another region's.
        """
        silent = self._silent_regions()
        started = sorted(f"r{r}" for r, (_, s, _, _) in self.region_statuses.items() if s and f"r{r}" not in silent)
        young = sorted(a for a, (_, held) in states.items() if held > 0.0 and now - held < self._commanded_within())
        if started or young:
            self.resume = {"since": None, "asked": None, "replica": None, "join": True}
            self.get_logger().info(f"region {self.region.name}: the fleet is already running ("
                                   + (f"region(s) {', '.join(started)} started" if started else
                                      f"{', '.join(young)} commanded") + "): joining it")
            return "joining the running fleet"
        if silent:
            return (f"waiting for the status of region(s) {', '.join(silent)}: the fleet starts when every "
                    "region's supervisor is up (and every AGV docked)")
        return None

    def _commanded_within(self) -> float:
        """An AGV whose authority is younger than this (s) is being commanded by some region."""
        return self.settings.validity + 1.0

    def on_replica_request(self, msg: String) -> None:
        try:
            d = json.loads(msg.data)
            who, of = str(d["from"]), d.get("of")
        except (ValueError, KeyError, TypeError, AttributeError, RecursionError):
            return
        if who == self.region.name or self.resume is not None or not self.fleet.started:
            return
        if of is not None and of != self.region.name:
            return  # a resynchronising region asks one region for its replica
        # Bounded work whatever arrives: only the partition's other regions are answered, each at
        # most every REPLICA_ANSWER_INTERVAL s (a snapshot is the whole controller's state).
        mono = self.seconds()
        if who not in self._region_names or mono - self._replica_answered.get(who, -1e18) < REPLICA_ANSWER_INTERVAL:
            self.replica_requests_ignored += 1
            return
        self._replica_answered[who] = mono
        data = self.fleet.snapshot().decode("utf-8")   # fleet.replica JSON, never a pickle
        self.replica_pub.publish(String(data=json.dumps({"to": who, "from": self.region.name, "data": data})))
        self.replicas_sent += 1

    def on_replica(self, msg: String) -> None:
        if self.resume is None and self.resync is None:
            return
        # Hostile input: bounded, parsed as JSON, the replica itself checked field by field when
        # it is restored (LiveFleet.restore, fleet.replica); never unpickled.
        try:
            if len(msg.data) > replica.MAX_BYTES + 1000:
                raise ValueError(f"{len(msg.data)} characters, at most {replica.MAX_BYTES}")
            d = json.loads(msg.data)
            if not isinstance(d, dict) or d.get("to") != self.region.name:
                return
            if not isinstance(d.get("data"), str):
                raise ValueError("data: the replica's JSON text")
            if self.resume is not None:
                self.resume["replica"] = d["data"]
                self.resume["replica_from"] = str(d.get("from"))[:40]
                return
            if d.get("from") != self.resync["of"]:
                return
            why, self.resync = self.resync["why"], None
            self.last_resync = self.seconds()
            # Checked field by field (unchanged if refused). With two regions the AGVs this region
            # owns keep their routes, orders and admissions (fleet.replica.keep_own: they are
            # carrying them out; every other AGV is the other region's), and a junction pair of an
            # AGV of each region takes the lower region's order (junction_pairs). With more, the
            # other AGVs are not all the replica's region's: the replica is taken whole.
            if self.region.partition.k == 2:
                self.fleet.restore(d["data"], keep=set(self.region.side.owned),
                                   own_decides=self.region.region < int(str(d["from"])[1:]))
            else:
                self.fleet.restore(d["data"])
            self.resyncs += 1
            self.get_logger().warning(f"region {self.region.name}: took the replica of region {d['from']} "
                                      f"({why}); {self.resyncs} resynchronisations so far")
        except (ValueError, KeyError, TypeError, RecursionError) as exc:
            self.resync_refused += 1
            self.get_logger().warning(f"refused a replica: {str(exc)[:200]}")

    # ------------------------------------------------------------------ replicas that disagree
    def publish_decisions(self) -> None:
        if not self.fleet.started or self.resume is not None or not self.active:
            return
        d = {"from": self.region.name, "t": self.clock(),
             "decisions": replica.decisions(self.fleet.method, self.agv_ids)}
        self.decisions_pub.publish(String(data=json.dumps(d)))

    def on_decisions(self, msg: String) -> None:
        """Another region's decisions: compared with this replica's (`fleet.replica.ReplicaWatch`).

        With two regions a disagreement makes this region take the other's replica, keeping its
        own AGVs (`fleet.replica.keep_own`: each region's view of its own AGVs wins, and of a
        junction pair of AGVs of the two regions the lower region's), so both end with the same
        decisions. With more regions a disagreement with a lower region makes this one take that
        region's replica whole (so region 0's decisions win). Safety never waits for either
        (authorities and envelopes do not depend on the method)."""
        if not self.fleet.started or self.resume is not None or not self.active:
            return
        try:
            if len(msg.data) > 1_000_000:
                raise ValueError(f"{len(msg.data)} characters")
            d = json.loads(msg.data)
            other = d["from"]
            if other == self.region.name:
                return
            if not isinstance(other, str) or not other.startswith("r") or not other[1:].isdigit():
                raise ValueError(f"from {str(other)[:20]!r}: a region name rK")
            theirs = replica.parse_decisions(d["decisions"], self.agv_ids, self.fleet.layout.n_vertices)
        except (ValueError, KeyError, TypeError, AttributeError, RecursionError) as exc:
            self.decisions_refused += 1
            if self._due("decisions", 5.0):
                self.get_logger().warning(f"refused a decisions message: {str(exc)[:200]}")
            return
        mine = replica.parse_decisions(replica.decisions(self.fleet.method, self.agv_ids), self.agv_ids,
                                       self.fleet.layout.n_vertices)
        reasons = self.watch.compare(self.clock(), other, mine, theirs)
        if not reasons:
            return
        self.disagreements += 1
        self.last_disagreement = reasons[0][:300]
        if self._due("disagree", 2.0):
            self.get_logger().warning(f"region {self.region.name}: the replica disagrees with region {other}'s: "
                                      + "; ".join(reasons[:3]))
        if self.region.partition.k == 2 or int(other[1:]) < self.region.region:
            self._resync(other, reasons[0])

    def _resync(self, of: str | None, why: str) -> None:
        """Ask region ``of`` for its replica (at most every RESYNC_INTERVAL s, on the node clock);
        None: each other region in turn, the lowest first (after a failed step)."""
        mono = self.seconds()
        if self.resync is not None and mono - self.resync["asked"] < RESYNC_TIMEOUT:
            return
        if mono - self.last_resync < RESYNC_INTERVAL:
            return
        if of is None:
            self._resync_turn += 1
            of = self._region_names[self._resync_turn % len(self._region_names)]
        self.resync = {"of": of, "asked": mono, "why": why[:200]}
        self.replica_request_pub.publish(String(data=json.dumps({"from": self.region.name, "of": of})))

    def save_snapshot(self) -> None:
        """Keep a snapshot of the controller next to the state file (1 Hz, atomically)."""
        if not self.fleet.started or self.resume is not None:
            return
        path = self._snapshot_path()
        tmp = path.with_name(path.name + ".tmp")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with open(tmp, "wb") as f:
                f.write(self.fleet.snapshot())
            os.replace(tmp, path)
        except OSError as exc:
            if self._due("snapshot", 10.0):
                self.get_logger().error(f"cannot write the snapshot {path}: {exc}")

    def _try_resume(self, now: float, states) -> str | None:
        """Resume a restarted supervisor: a replica from a running region, else its own snapshot.
        None once resumed, else why not yet."""
        r = self.resume
        mono = self.seconds()  # the node clock: on simulated time the wait for a replica is simulated too
        if r["since"] is None:  # the first step (on simulated time the clock reads 0 until /clock)
            r["since"] = mono
        missing = [a for a in self.agv_ids if a not in states]
        if missing:
            return f"resuming: waiting for the states of {', '.join(missing)}"
        if r.get("join"):
            return self._try_join(now, states)
        data, source = r["replica"], f"the replica of region {r.get('replica_from')}"
        if data is None and self.region is not None and mono - r["since"] < self.resume_wait:
            if r["asked"] is None or mono - r["asked"] >= 0.5:
                self.replica_request_pub.publish(String(data=json.dumps({"from": self.region.name})))
                r["asked"] = mono
            return "resuming: waiting for another region's replica of the controller"
        if data is None:
            path = self._snapshot_path()
            try:
                data, source = path.read_bytes(), f"its own snapshot {path}"
            except OSError:
                data = None
        if data is None:
            raise FleetStartError("no replica and no snapshot to resume from: delete the state file and start "
                                  "with every AGV docked")
        try:
            self.fleet.restore(data)   # checked field by field (fleet.replica); unchanged if refused
        except ValueError as exc:
            if r["replica"] is None:
                raise ValueError(f"cannot resume from {source}: {exc}; delete it (and the state file) to start "
                                 "afresh with every AGV docked") from None
            # A replica refused (malformed, or another fleet's): ask again, or fall back to the snapshot.
            r["replica"] = None
            self.resync_refused += 1
            raise FleetStartError(f"refused {source}: {str(exc)[:200]}; asking again") from None
        self.resume = None
        self.get_logger().info(f"resumed from {source} without waiting for docked AGVs")
        return None

    def _try_join(self, now: float, states) -> str | None:
        """Join a fleet other regions started: their replica of the controller, then the AGVs in
        this region that none of them owns (`RegionControl.join`). None once joined, else why not yet."""
        r, mono = self.resume, self.seconds()
        silent = self._silent_regions()
        if silent:
            return (f"joining: waiting for the status of region(s) {', '.join(silent)} (to know the AGVs they own; "
                    "a region joins only with every region's supervisor up)")
        if not any(started for _, started, _, _ in self.region_statuses.values()) and not any(
                held > 0.0 and now - held < self._commanded_within() for _, held in states.values()):
            # Nobody runs the fleet (the region that had, or the authorities that said so, are
            # gone): back to the fresh start, which says what it waits for.
            self.resume = None
            return "no region runs the fleet any more: a fresh start, once every AGV is docked"
        elsewhere = set().union(*(owned for _, _, owned, _ in self.region_statuses.values()))
        epochs = {}
        for _, _, _, theirs in self.region_statuses.values():
            for a, e in theirs.items():
                epochs[a] = max(e, epochs.get(a, -1))
        why = self.region.join_refusal(states, elsewhere, now, self._commanded_within())
        if why is not None:
            return why
        if r["replica"] is None:
            if r["asked"] is None or mono - r["asked"] >= 0.5:
                self.replica_request_pub.publish(String(data=json.dumps({"from": self.region.name})))
                r["asked"] = mono
            return "joining: waiting for a running region's replica of the controller"
        try:
            self.fleet.restore(r["replica"])   # checked field by field (fleet.replica); unchanged if refused
        except ValueError as exc:
            r["replica"] = None
            self.resync_refused += 1
            raise FleetStartError(f"refused the replica of region {r.get('replica_from')}: {str(exc)[:200]}; "
                                  "asking again") from None
        taken = self.region.join(self._plain_states(), elsewhere, now, epochs)
        self.resume = None
        self.publish_status()
        self.get_logger().info(f"region {self.region.name} joined the running fleet from the replica of region "
                               f"{r.get('replica_from')}: takes {', '.join(taken) or 'no AGV'}")
        return None

    def on_assignments(self, msg: String) -> None:
        try:
            data = json.loads(msg.data)
            self._apply(data["agvs"])
            self.assignments = data["agvs"]
            self.assignment_seq = data.get("seq")
        except (ValueError, KeyError, TypeError, AttributeError, LayoutError, RecursionError) as exc:
            if self._due("assignments", 1.0):
                self.get_logger().warning(f"refused assignments: {str(exc)[:200]}")

    def _apply(self, table) -> None:
        """Give the fleet the dispatcher's orders (idempotent: applied again every step, so
        that an order that arrived during a dwell is taken when the dwell ends)."""
        for agv, a in table.items():
                if agv not in self.fleet.slot:
                    continue
                if a is None:
                    self.fleet.assign(agv, None)
                else:
                    self.fleet.assign(agv, str(a["order"]), str(a["pick"]), str(a["drop"]),
                                      str(a.get("stage", "to_pick")))

    # ------------------------------------------------------------------ control
    def _not_started(self, why: str | None) -> bool:
        """Record why the fleet has not started (None: it may); log it now and then."""
        self.start_reason = why
        if why is not None and self._due("start", 5.0):
            self.get_logger().info(f"not started: {why}")
        return why is not None

    def step(self) -> None:
        mono = time.perf_counter()
        if self._last_step is not None:
            self._periods.append(mono - self._last_step)
        self._last_step = mono
        states = {i: (v[0], v[1]) for i, v in self.latest.items() if v is not None}
        now = self.clock()
        if not self.active:  # lifecycle inactive: no control step, standstill authorities
            self.hold(states, now)
            return
        forged = self.writers.reason(self.seconds(), topics.state_topic)
        self.conflict_reason = forged
        if forged is not None:
            # Whose states are true cannot be told: standstill authorities to every AGV it commands.
            if self._due("conflict", 5.0):
                self.get_logger().error(f"every AGV held: {forged}")
            self.hold(states, now)
            return
        if self.resume is not None:
            try:
                why = self._try_resume(now, states)
            except (FleetStartError, ValueError) as exc:
                why = str(exc)
            if self._not_started(why):
                return
        if not self.fleet.started:
            why = self.fleet.start_refusal(states)
            if self.region is not None and not self.region.started:
                # Before the docking check's verdict: a region that finds the fleet running joins it.
                gate = self._region_start(states, now) if len(states) == len(self.agv_ids) else None
                if self.resume is not None:
                    self._not_started(gate)
                    return
                why = why or gate
            if why is None:
                try:
                    self.fleet.start(now, states)
                except FleetStartError as exc:
                    why = str(exc)
            if self._not_started(why):
                return
            if self.region is not None and not self.region.started:
                self.region.start(self._plain_states(), now)
                self.get_logger().info(f"region {self.region.name} takes "
                                       f"{', '.join(sorted(self.region.side.owned)) or 'no AGV'}")
            self.get_logger().info("every AGV docked at its own station: the fleet starts")
        commanded = None
        if self.region is not None:
            if len(states) < len(self.agv_ids):
                return  # a state missing since the resume: no step without every AGV's
            before = dict(self.region.side.owned)
            self._send(self.region.plan(now, self._plain_states()) + self.region.outbox(now))
            commanded = self.region.commanding(now)
            if self.region.side.owned != before or self.region.side.offering != getattr(self, "_offering", None):
                self._offering = dict(self.region.side.offering)
                self.publish_status()
        try:
            self._apply(self.assignments)
        except (ValueError, KeyError, TypeError, AttributeError, LayoutError):
            pass  # reported when it arrived
        try:
            result = self.fleet.step(now, states, commanded=commanded)
        except Exception as exc:  # a bug of the method: no command this step, the vehicles stop on
            # their authorities; keep running and say so (a dead supervisor would say less)
            self.step_errors += 1
            if self._due("step_error", 1.0):
                self.get_logger().error(f"control step failed ({type(exc).__name__}: {exc}); no commands "
                                        f"this step ({self.step_errors} so far)")
            if self.region is not None:
                # Most likely this replica disagrees with the owner's (an AGV off the route it
                # planned): take another region's replica, each other region in turn, so that a
                # region whose own replica is no better (it fails too) is not the only one asked.
                self._resync(None, f"control step failed ({type(exc).__name__})")
            return
        self._publish_grants(result.grants, now)
        for ev in result.events:
            if self.region is not None and ev["agv"] not in self.region.side.owned:
                continue  # the owner's replica reports it
            self.events += 1
            self.progress_pub.publish(String(data=json.dumps(ev)))
        self._step_times.append(time.perf_counter() - mono)

    def _held(self, now: float) -> dict | set | None:
        """The AGVs this node commands (None: all; with regions the ones it owns and has not released)."""
        if self.region is None:
            return None
        return self.region.commanding(now) if self.region.started else set()

    def hold(self, states, now: float) -> None:
        """Answer every new state of the AGVs commanded here with a standstill authority."""
        if len(states) < len(self.agv_ids):
            return  # an AGV without a state has no authority from here to stand on either
        commanded = self._held(now)
        try:
            grants = self.fleet.standstill(states, now, commanded=commanded)
        except Exception as exc:  # noqa: BLE001 - as in step: no command now, the vehicles stop anyway
            if self._due("hold_error", 1.0):
                self.get_logger().error(f"standstill grant failed ({type(exc).__name__}: {exc})")
            return
        self._publish_grants(grants, now)

    def deactivate(self) -> None:
        """A controlled stop (lifecycle deactivate): standstill authorities to the AGVs commanded here,
        now and in answer to every state until activated."""
        self.hold({i: (v[0], v[1]) for i, v in self.latest.items() if v is not None}, self.clock())
        self.publish_status()

    def _publish_grants(self, grants, now: float) -> None:
        for g in grants:
            msg = JointState()
            msg.header.stamp = self.latest[g.agv_id][2]
            msg.name, msg.position, msg.effort = g.authority.to_lists()
            msg.velocity = g.speeds
            self.cmd_pubs[g.agv_id].publish(msg)
            self.last_authority[g.agv_id] = g.authority
        t_pub = time.perf_counter()
        for g in grants:
            self._latency.append(t_pub - self.latest[g.agv_id][3])
        if self.region is not None:
            self.region.note_commands([g.agv_id for g in grants], now)

    # ------------------------------------------------------------------ reporting
    def loop_stats(self) -> dict:
        def pct(q, xs):
            return None if not xs else round(float(np.percentile(np.fromiter(xs, float), q)) * 1e3, 3)

        per = list(self._periods)
        return {"control_rate_hz": round(len(per) / sum(per), 3) if per and sum(per) > 0 else 0.0,
                "step_ms_p50": pct(50, self._step_times), "step_ms_p99": pct(99, self._step_times),
                "state_to_command_ms_p50": pct(50, self._latency),
                "state_to_command_ms_p99": pct(99, self._latency)}

    def status(self) -> dict:
        now = self.clock()
        agvs = {}
        for k, i in enumerate(self.agv_ids):
            v = self.latest[i]
            d = self.fleet.agv_status(k)
            if v is not None:
                d.update(edge=v[0].edge, position=round(v[0].position, 4),
                         velocity=round(v[0].velocity, 4), state_age=round(now - v[0].stamp, 3))
            d["last_seen"] = self.last_seen[i]
            agvs[i] = d
        extra = {}
        if self.region is not None:
            extra = self.region.status(now)
            extra.update(handover_dropped=self.handover_dropped, handover_refused=self.handover_refused,
                         replicas_sent=self.replicas_sent, node=self.get_name(),
                         replica_requests_ignored=self.replica_requests_ignored,
                         disagreements=self.disagreements, resyncs=self.resyncs,
                         takeover_grants=self.takeover_grants,
                         resync_refused=self.resync_refused, decisions_refused=self.decisions_refused,
                         last_disagreement=self.last_disagreement)
        return {**extra, "lifecycle": self.lifecycle_state, "realtime": process_status(),
                "started": self.fleet.started and self.resume is None,
                "reason": self.start_reason,
                "steps": self.fleet.steps,
                "step_errors": self.step_errors,
                "conflict": self.conflict_reason,
                "events": self.events, "agvs": agvs, **self.loop_stats(),
                "service": self.fleet.service() if self.fleet.started else None,
                "method": self.fleet.statistics() if self.fleet.started else {}}

    def publish_status(self) -> None:
        self.status_pub.publish(String(data=json.dumps(self.status())))

    def diagnostics(self) -> dict:
        """The values of the diagnostic status (`control.payloads.TRAFFIC_DIAGNOSTICS`): the status's
        flat fields."""
        return {k: v for k, v in self.status().items() if k in TRAFFIC_DIAGNOSTICS.types}

    def publish_diagnostics(self) -> None:
        st = DiagnosticStatus()
        st.name = f"agv_graph_control/{self.get_name()}"
        st.hardware_id = self.get_name()
        if not self.fleet.started or self.resume is not None:
            st.level, st.message = DiagnosticStatus.WARN, f"not started: {self.start_reason}"
        else:
            st.level, st.message = DiagnosticStatus.OK, f"{self.fleet.steps} steps"
        st.values = [KeyValue(key=k, value=str(v)) for k, v in self.diagnostics().items()]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self.diag_pub.publish(arr)


    def markers(self, authorities_only: bool = False) -> MarkerArray:
        """The fleet for RViz (frame 'map'): layout, stations, junction regions, AGVs coloured by
        their order's stage, their labels, their movement authorities and lines to their goals.

        With regions every region draws the authorities it granted (namespace ``authorities_rK``),
        and region 0 the rest (``authorities_only`` for the others)."""
        arr = MarkerArray()
        stamp = self.get_clock().now().to_msg()
        g, lay = self.graph, self.fleet.layout

        def marker(ns, mid, mtype, scale, rgb, alpha=1.0):
            m = Marker()
            m.header.frame_id = "map"
            m.header.stamp = stamp
            m.ns, m.id, m.type, m.action = ns, mid, mtype, Marker.ADD
            m.pose.orientation.w = 1.0
            m.scale.x = m.scale.y = m.scale.z = float(scale)
            m.color = ColorRGBA(r=rgb[0], g=rgb[1], b=rgb[2], a=alpha)
            return m

        def pt(x, y, z=0.0):
            return Point(x=float(x), y=float(y), z=float(z))

        if not authorities_only:
            static = getattr(self, "_static_markers", None)
            if static is None:   # the layout does not change: built once, restamped on each publish
                edges = marker("layout", 0, Marker.LINE_LIST, 0.08, (0.5, 0.5, 0.5))
                for e in g.edges.values():
                    pts = e.points
                    for p, q in zip(pts[:-1], pts[1:]):
                        edges.points += [pt(*p[:2]), pt(*q[:2])]
                stations = marker("stations", 0, Marker.CUBE_LIST, 0.5, (0.3, 0.3, 0.3))
                stations.points = [pt(*g.vertices[n][:2]) for n in lay.station_names]
                regions = marker("junction_regions", 0, Marker.SPHERE_LIST,
                                 2 * self.fleet.settings.fleet.separation, (0.6, 0.2, 0.6), 0.25)
                regions.scale.z = 0.05
                regions.points = [pt(*g.vertices[lay.vertex_names[v]][:2]) for v in lay.junctions]
                static = self._static_markers = [edges, stations, regions]
            for m in static:
                m.header.stamp = stamp
            arr.markers = list(static)
        ns = "authorities" if self.region is None else f"authorities_{self.region.name}"
        auth = marker(ns, 0, Marker.LINE_LIST, 0.2, (0.1, 0.6, 0.2), 0.8)
        goals = marker("goals", 0, Marker.LINE_LIST, 0.05, (0.2, 0.2, 0.2), 0.6)
        for k, i in enumerate(self.agv_ids):
            v = self.latest[i]
            if v is None:
                continue
            if authorities_only:
                self._authority_points(auth, i, g, pt)
                continue
            st = self.fleet.agv_status(k)
            x, y = g.position_xy(v[0].edge, v[0].position)[:2]
            body = marker("agvs", k, Marker.SPHERE, 0.8, STAGE_COLORS.get(st["stage"], STAGE_COLORS[None]))
            body.pose.position = pt(x, y, 0.4)
            label = marker("agv_labels", k, Marker.TEXT_VIEW_FACING, 0.6, (0.0, 0.0, 0.0))
            label.pose.position = pt(x, y, 1.2)
            label.text = f"{i} {st['order'] or ''}".strip()
            arr.markers += [body, label]
            if st["goal"] is not None:
                goals.points += [pt(x, y), pt(*g.vertices[st["goal"]][:2])]
            self._authority_points(auth, i, g, pt)
        arr.markers += [auth] if authorities_only else [auth, goals]
        return arr

    def _authority_points(self, auth, i: str, g, pt) -> None:
        a = self.last_authority.get(i)
        if a is None or (self.region is not None and not self.hear_authorities and i not in self.region.side.owned):
            return  # with regions: only the authorities this region granted (the others draw theirs)
        cache = self.__dict__.setdefault("_route_points", {})   # route -> its points (standing AGVs keep one)
        points = cache.get(a.segments)
        if points is None:
            points = []
            for seg in a.segments:
                ps = [g.position_xy(seg.edge, seg.start + (seg.end - seg.start) * j / SEGMENT_POINTS)[:2]
                      for j in range(SEGMENT_POINTS + 1)]
                for p, q in zip(ps[:-1], ps[1:]):
                    points += [pt(*p, 0.1), pt(*q, 0.1)]
            if len(cache) >= 4 * len(self.agv_ids) + 16:
                cache.clear()
            cache[a.segments] = points
        auth.points += points

    def publish_markers(self) -> None:
        # Region 0 draws the whole fleet from its replica; every other region only the
        # authorities it granted, in its own namespace.
        self.marker_pub.publish(self.markers(authorities_only=self.region is not None and self.region.region != 0))


def main(args=None) -> int:
    """Entry point of the ``traffic`` executable."""
    return main_for(TrafficNode, DESCRIPTION % help_text(TrafficSettings), args)


if __name__ == "__main__":
    sys.exit(main())
