"""The ``vehicle`` node: one AGV moving along the edges of a guide-path graph."""

from __future__ import annotations

import collections
import json
import math
import re
import sys
import time

import numpy as np

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from agv_graph_control.nodes import topics
from agv_graph_control.nodes.common import (LogThrottle, QOS, diagnostic_values, main_for, stamp_seconds,
                                             state_from_message)
from agv_graph_control.nodes.managed import ManagedNode
from agv_graph_control.nodes.realtime import process_status
from agv_graph_control.control.kinematics import (CommandError, VehicleKinematics, check_state_file,
                                                   load_state, lock_state_file, motion_from_lists, release_state,
                                                   save_state)
from agv_graph_control.control.movement_authority import (AuthorityError, authority_from_lists, default_deceleration,
                                                          stopping_distance)
from agv_graph_control.control.settings import VehicleSettings, help_text
from agv_graph_control.control.stamped_state import (StateError, WriterWatch, bring_to_time, check_not_ahead,
                                                     tables)
from agv_graph_control.control.stops import HELD_AFTER, VehicleState, VehicleStop

#: Shortest time between two writes of the state file while the vehicle moves (s).
SAVE_PERIOD = 0.05
#: Most commands taken in one wake-up of the command subscription (see `VehicleNode.on_command`).
DRAIN_LIMIT = 200
#: Instants at which the vehicle's own protective stop compares its braking motion with a peer's.
PEER_SAMPLES = 8
#: Least seconds between two statuses that differ only in the reason's text (same state and kind).
REASON_PERIOD = 0.1
#: How often the vehicle looks for other vehicles' state topics when ``peers`` is empty (s).
DISCOVERY_PERIOD = 1.0
#: Longest time one tick advances the vehicle (s), at least 5 control periods. A tick that a busy
#: machine delays by less than this moves the vehicle by the time that passed (measured at load
#: 10-15: gaps of 50-80 ms in which a cap of 5 periods, 25 ms at 200 Hz, moved it 25 ms, 1-7 % of
#: its time lost against the supervisor's clock); a longer silence (a frozen process) is not travelled.
MAX_TICK = 0.1
#: Margin (m) by which the prefilter's lower bound must clear min_separation (rounding of the samples).
PREFILTER_MARGIN = 1e-6
_STATE_TOPIC = re.compile(r"^/agv/([A-Za-z][A-Za-z0-9_]*)/state$")

DESCRIPTION = """vehicle: one AGV on a guide-path graph (agv_graph_control).

Moves only on a movement authority: every command names a route (at most 2 edges)
with its limit and an expiry (the stamp of the state it answers plus a validity).
The vehicle takes an authority only if it is newer than the one it holds, unexpired,
and covers where it is; it runs at the commanded speed (saturated at max_speed),
braking at `deceleration` so that it stops at or before the limit (stopping
distance v^2 / (2 deceleration)), and brakes when the authority expires or no valid
command arrived for command_timeout. It also listens to the other vehicles' states
and makes its own protective stop when the separation predicted from their stamped
states would fall below min_separation within its stopping distance, whatever its
commands say. Malformed commands are counted and dropped (the held command and
authority stay). It saves its position to state_file when it changes (at most every
0.05 s, and at shutdown; a failed write is warned about, the vehicle keeps running).

usage: vehicle [--help] --ros-args [-r __node:=NAME] [-p NAME:=VALUE ...] [--params-file FILE]

%s

topics: publishes /agv/<id>/state (JointState; effort=[stamp of the authority held]),
/agv/<id>/status (String JSON), /diagnostics; subscribes /agv/<id>/cmd (JointState with
the authority), /agv/<peer>/state, and /agv/<id>/displace (JointState: a perturbation,
the vehicle jumps to name=[edge], position=[distance]). See docs/ros.md.
"""


class VehicleNode(ManagedNode):
    """Thin ROS adapter over `agv_graph_control.control.kinematics.VehicleKinematics`.

    A managed node (`agv_graph_control.nodes.managed`): its parameters are read at configure;
    inactive, it brakes to rest, ignores commands and keeps publishing its state and status.
    """

    #: Skip, in `peer_hazard`, the peers that cannot come within min_separation (same result, less work).
    peer_prefilter = True

    def __init__(self, **kwargs):
        # Several vehicle nodes in one process share one subscription per peer (`nodes.peer_hub`).
        self._hub = kwargs.pop("peer_hub", None)
        self._lock = None
        self.state_file = ""
        self._halt = None           # why the node stops before it exits (`halt`)
        self._halted = False        # at rest, and that state published, since the halt
        self.commands_ignored = 0   # commands that came while inactive
        # Every parameter: control.settings.VehicleSettings (default, range, unit, meaning).
        super().__init__("vehicle", VehicleSettings, **kwargs)

    def configure(self) -> None:
        """Read the parameters and build the vehicle (lifecycle configure)."""
        from agv_graph_control.graph import load_graph

        st = self.settings
        self.agv_id = topics.check_agv_id(st.agv_id)
        spec, edge, position, peers = st.graph, st.initial_edge, st.initial_position, list(st.peers)
        self.max_speed, self.rate_hz, self.command_timeout = st.max_speed, st.rate_hz, st.command_timeout
        self.deceleration = st.deceleration or default_deceleration(self.max_speed)
        self.min_separation, self.clock_bound, self.peer_timeout = st.min_separation, st.clock_bound, st.peer_timeout
        self.state_file = st.state_file
        self.graph = load_graph(spec)
        check_state_file(self.state_file)
        self._lock = lock_state_file(self.state_file, self.agv_id) if self.state_file else None
        self.resumed = False
        saved = load_state(self.state_file, self.graph, self.agv_id)
        if saved is not None:
            edge, position = saved
            self.resumed = True
            self.get_logger().info(f"resuming from {self.state_file}: {edge}:{position:.6g}")
        else:
            try:
                edge, position = self.graph.check_position(edge, position)
            except ValueError as exc:
                raise ValueError(f"initial_edge/initial_position: {exc}") from None
        self.kin = VehicleKinematics(self.graph, edge, position, self.max_speed)
        tables(self.graph)  # built now, not in the first control step

        self.refused = 0           # malformed commands (dropped)
        self.outdated = 0          # duplicates and reordered commands (dropped)
        self.expired = 0           # authorities expired on arrival (dropped)
        self.unfit = 0             # authorities that do not cover the vehicle (it brakes)
        self.accepted = 0
        self.last_refusal = None
        self.mode = VehicleState.INACTIVE.value
        self._held_since = None  # since when the held authority has kept the vehicle at rest
        self.reason = "inactive (lifecycle): configured, not activated"
        self.stop_kind: VehicleStop | None = None  # why, while in a protective stop
        self.protective_stops = 0
        self._last_cmd = None
        self._last_tick = self.seconds()
        self._status_text = None
        self._status_counts = None
        self._status_time = 0.0
        self._counts_changed = False
        self._due = LogThrottle()  # per-key log throttle
        # (receipt time, state-to-command latency) of the last accepted commands.
        self._latency = collections.deque(maxlen=2000)

        rel = topics.relative  # relative names: a node namespace applies (docs/ros.md)
        self.state_pub = self.create_publisher(JointState, rel(topics.state_topic(self.agv_id)), QOS["sensor"])
        self.status_pub = self.create_publisher(String, rel(topics.status_topic(self.agv_id)), QOS["latched"])
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, QOS["diagnostics"])
        self._cmd_sub = self.create_subscription(JointState, rel(topics.command_topic(self.agv_id)),
                                                 self.on_command, QOS["command_queue"])
        self.create_subscription(JointState, rel(topics.displace_topic(self.agv_id)), self.on_displace,
                                 QOS["command"])
        self.peer_states = {}
        self.writers = WriterWatch(self.graph)  # two writers on a peer's state topic (the hub has its own)
        self._peer_subs = {}
        self.discover_peers = not peers and st.discover_peers
        # With the hub: read only these (None: every one the hub watches, for a vehicle that discovers).
        self._peer_only = None if self.discover_peers else {topics.check_agv_id(i) for i in peers}
        if self._hub is not None and not self._hub.attach(spec, self.graph, self.discover_peers, self.agv_id,
                                                          self.clock_bound + self.peer_timeout):
            self.get_logger().warning(f"graph {spec} is not that of this process's other vehicles "
                                      f"({self._hub.graph_spec}): watching the peers itself")
            self._hub = None
        for i in peers or []:
            self._watch(topics.check_agv_id(i))
        self.displacements = 0
        self._saved = None          # (edge, position) last written to state_file
        self._next_save = 0.0
        self.save_errors = 0
        self.last_save_error = None
        self.create_timer(1.0 / self.rate_hz, self.tick)
        self.create_timer(1.0, self.publish_diagnostics)
        if self.discover_peers and self._hub is None:
            self.create_timer(DISCOVERY_PERIOD, self.discover)
        self._save(force=True)
        self.publish_status(force=True)
        self.get_logger().info(f"AGV {self.agv_id} at {self.kin.edge}:{self.kin.position:.6g} on graph "
                               f"{self.graph.name or spec}, max_speed {self.max_speed:g}, "
                               f"deceleration {self.deceleration:g} (stops from max_speed within "
                               f"{stopping_distance(self.max_speed, self.deceleration):.4g}), "
                               f"{self.rate_hz:g} Hz, peers "
                               f"{', '.join(peers) if peers else 'discovered' if self.discover_peers else 'none'}")

    def activate(self) -> str | None:
        """Take commands again (lifecycle activate); refused while still braking from a deactivation."""
        if self.kin.velocity != 0.0:
            return f"still braking (speed {abs(self.kin.velocity):.3g}); activate once at rest"
        self.kin.authority = None   # only an authority received from now on moves it
        self.kin.route_speed = 0.0
        self._last_cmd = None
        self.mode, self.reason = VehicleState.WAITING.value, "no command received yet"
        self.publish_status(force=True)
        return None

    def deactivate(self) -> None:
        """A controlled stop (lifecycle deactivate): brake to rest on the held route, ignore commands."""
        self.tick_inactive_reason()
        self.publish_status(force=True)

    def tick_inactive_reason(self) -> None:
        moving = self.kin.velocity != 0.0
        self.mode = VehicleState.INACTIVE.value
        self.reason = ("inactive (lifecycle): braking to rest, commands ignored" if moving else
                       "inactive (lifecycle): at rest, commands ignored until activated")
        self.stop_kind = None

    def release(self) -> None:
        """Free the state file (lifecycle cleanup): saved, then unlocked."""
        self.close()

    def clock(self) -> float:
        """Now on the clock that stamps the states (s)."""
        return self.get_clock().now().nanoseconds * 1e-9

    # ------------------------------------------------------------------ peers
    def _watch(self, agv_id: str) -> None:
        if self._hub is not None:
            if agv_id != self.agv_id:
                self._hub.watch(agv_id)
            return
        if agv_id == self.agv_id or agv_id in self._peer_subs:
            return
        self.peer_states[agv_id] = None
        self._peer_subs[agv_id] = self.create_subscription(
            JointState, topics.relative(topics.state_topic(agv_id)),
            lambda m, i=agv_id: self.on_peer_state(i, m), QOS["sensor"])
        self.get_logger().info(f"watching peer {agv_id}")

    def discover(self) -> None:
        """Watch every other vehicle's state topic in the domain (``peers`` empty)."""
        for name, _types in self.get_topic_names_and_types():
            # Only this namespace's vehicles: /NS/agv/<id>/state under namespace /NS.
            ns = self.get_namespace().rstrip("/")
            m = _STATE_TOPIC.match(name[len(ns):]) if name.startswith(ns + "/agv/") else None
            if m:
                self._watch(m.group(1))

    def on_peer_state(self, agv_id: str, msg: JointState) -> None:
        try:
            # A peer's clock is at most clock_bound off; a state from further ahead is refused
            # (taken, it would hide the peer's true states until its stamp).
            st = check_not_ahead(state_from_message(agv_id, msg, self.graph), self.clock(),
                                 self.clock_bound + self.peer_timeout)
        except StateError:
            return
        self.writers.observe(st, self.seconds())
        old = self.peer_states.get(agv_id)
        if old is None or st.stamp > old.stamp:
            self.peer_states[agv_id] = st

    def peers(self) -> list:
        """``[(agv_id, newest StampedState or None)]`` of the peers it watches (its own or the hub's)."""
        if self._hub is None:
            return list(self.peer_states.items())
        only = self._peer_only
        return [(i, st) for i, st in self._hub.states.items() if i != self.agv_id and (only is None or i in only)]

    def peer_conflict(self) -> str | None:
        """Why not to trust a peer's states: two writers on its state topic (`WriterWatch`), or None."""
        watch = self.writers if self._hub is None or self._hub.writers is None else self._hub.writers
        only = self._peer_only if self._hub is not None else None
        who = [a for a in watch.conflicts(self.seconds()) if a != self.agv_id and (only is None or a in only)]
        if not who:
            return None
        return (f"two writers publish {', '.join(topics.state_topic(a) for a in who)} (a forged or a "
                f"duplicated vehicle): that peer's true states cannot be told from the others")

    def peer_hazard(self, now: float, dt: float, go: bool) -> str | None:
        """Why the vehicle must stop for a peer now, or None.

        The vehicle's motion until it could stop (one more step at its next speed, at most
        the commanded one, then braking at `deceleration`, within its route) is compared,
        instant by instant, with each peer's stamped state moved on with its velocity (a
        silent peer for at most peer_timeout), widened by the clock bound and, past a vertex,
        by the overshoot. Stop if the separation would fall under min_separation and below
        what it is now: moving away from a peer is always allowed.
        """
        peers = self.peers()
        if not peers:
            return None
        forged = self.peer_conflict()
        if forged is not None:
            return forged
        kin = self.kin
        a = kin.authority
        s = None if a is None else a.locate(self.graph, kin.edge, kin.position)
        target = 0.0
        if go and s is not None:
            k, _, _ = a.point_at(s)
            target = min(kin.route_speeds[k], self.max_speed)
        w = max(kin.route_speed, target) if kin.route_speed >= 0.0 else kin.route_speed
        t_stop = dt + abs(w) / self.deceleration
        samples = PEER_SAMPLES
        taus = [t_stop * j / samples for j in range(samples + 1)]
        tab = tables(self.graph)
        mine = None   # its own samples, made for the first peer that needs them

        def own_samples():
            if s is None or w == 0.0:
                return [(kin.edge, kin.position)] * len(taus)
            sign = 1.0 if w > 0.0 else -1.0
            v = abs(w)
            out = []
            for tau in taus:
                braking = max(0.0, tau - dt)
                travel = v * min(tau, dt) + v * braking - 0.5 * self.deceleration * braking * braking
                _, e, d = a.point_at(s + sign * max(0.0, min(travel, v * dt + v * v / (2 * self.deceleration))))
                out.append((e, d))
            return out

        reach = 0.0 if s is None or w == 0.0 else abs(w) * dt + w * w / (2 * self.deceleration)
        for i, st in peers:
            if st is None:
                continue
            # Sampling: between two instants the pair may come closer by half their relative travel.
            step = (abs(w) + abs(st.velocity)) * t_stop / samples / 2.0
            if self.peer_prefilter:
                # A peer farther than both can close within t_stop cannot be a hazard: skipped with
                # the result the samples below would give (the argument: docs/ros.md, "Peer watching").
                t_lo = min(now, st.stamp + self.peer_timeout)
                t_hi = min(now + t_stop, st.stamp + self.peer_timeout)
                drift = abs(st.velocity) * (max(abs(t_lo - st.stamp), abs(t_hi - st.stamp)) + self.clock_bound)
                if (tab.distance(kin.edge, kin.position, st.edge, st.position) - reach - drift - step
                        >= self.min_separation + PREFILTER_MARGIN):
                    continue
            if mine is None:
                mine = own_samples()
            dist = []
            for tau, (e, d) in zip(taus, mine):
                pe, pp, slack = bring_to_time(st, self.graph, min(now + tau, st.stamp + self.peer_timeout),
                                              self.clock_bound)
                dist.append(tab.distance(e, d, pe, pp) - slack)
            ahead = min(dist[1:]) - step
            if ahead < self.min_separation and ahead < dist[0] - 1e-9:
                # Constant while the peer stays silent: the status is republished on a new reason.
                quiet = (f" (silent for more than peer_timeout {self.peer_timeout:g} s: a vehicle that stops "
                         f"publishing is still there, at its last state {st.edge}:{st.position:.4g})"
                         if now - st.stamp > self.peer_timeout else "")
                return (f"peer {i} too close: predicted separation {max(ahead, 0.0):.4g} below "
                        f"min_separation {self.min_separation:g} within the stopping distance{quiet}")
        return None

    # ------------------------------------------------------------------ commands
    def on_command(self, msg: JointState) -> None:
        """Take ``msg`` and every command queued behind it.

        The executor hands over one message per wake-up, which is too slow for a flood: junk
        queued in front of the supervisor's commands would delay them past their validity.
        So each wake-up drains the queue (at most `DRAIN_LIMIT` messages).
        """
        self.take_command(msg)
        for _ in range(DRAIN_LIMIT):
            try:
                with self._cmd_sub.handle:
                    got = self._cmd_sub.handle.take_message(JointState, False)
            except Exception:  # rclpy's InvalidHandle at shutdown, or an RCLError
                return
            if got is None:
                return
            self.take_command(got[0])

    def take_command(self, msg: JointState) -> None:
        """Check one command and offer its authority to the kinematics (counted either way)."""
        if not self.active:
            self.commands_ignored += 1
            return
        try:
            motion_from_lists(msg.name, msg.velocity)
            authority = authority_from_lists(msg.name, msg.position, msg.effort,
                                             stamp_seconds(msg.header.stamp), self.graph)
        except (CommandError, AuthorityError) as exc:
            self.refused += 1
            self.last_refusal = str(exc)
            if self._due("refused", 1.0):
                self.get_logger().warning(f"refused command #{self.refused}: {exc}; keeping the last "
                                          "valid command and authority")
            self._counts_changed = True  # published by the next tick: a refusal must stay cheap
            return
        now = self.clock()
        why = self.kin.offer(authority, list(msg.velocity), now, self.deceleration, self.clock_bound)
        if why == "future":
            self.refused += 1
            self.last_refusal = (f"command stamped {authority.stamp - now:.6g} s ahead of the vehicle's clock: "
                                 "a command answers a state of this vehicle and carries that state's stamp")
            if self._due("refused", 1.0):
                self.get_logger().warning(f"refused command #{self.refused}: {self.last_refusal}; keeping "
                                          "the last valid command and authority")
            self._counts_changed = True
            return
        if why == "outdated":
            self.outdated += 1
            return
        if why == "expired":
            self.expired += 1
            if self._due("expired", 5.0):
                self.get_logger().warning(f"authority expired on arrival ({self.expired} so far): commands "
                                          "come later than their validity")
            return
        if why is not None:
            self.unfit += 1
            self.last_refusal = why
            if self._due("unfit", 1.0):
                self.get_logger().info(f"authority not taken, braking: {why}")
            self._counts_changed = True
            return
        self.accepted += 1
        self._last_cmd = self.seconds()
        self._latency.append((self._last_cmd, self.clock() - authority.stamp))

    def on_displace(self, msg: JointState) -> None:
        try:
            if len(msg.name) != 1 or len(msg.position) != 1:
                raise ValueError(f"a displacement names one edge and one position, got names {list(msg.name)} "
                                 f"and positions {list(msg.position)}")
            self.kin.displace(msg.name[0], msg.position[0])
        except ValueError as exc:
            self.get_logger().warning(f"refused displacement: {exc}", throttle_duration_sec=1.0)
            return
        self.displacements += 1
        self._save(force=True)
        self.get_logger().warning(f"displaced to {self.kin.edge}:{self.kin.position:.6g} "
                                  f"(perturbation #{self.displacements})")

    # ------------------------------------------------------------------ integration
    def _set_mode(self, state: VehicleState, reason: str | None, kind: VehicleStop | None = None) -> None:
        mode = state.value
        if (mode, reason) == (self.mode, self.reason):
            return
        stopped = VehicleState.PROTECTIVE_STOP.value
        kind_changed = mode != self.mode or kind != self.stop_kind
        if mode == stopped and self.mode != stopped:
            # Braking to rest before the node exits is no safety event: the run's summary, read
            # before the shutdown, never counted it, and a monitor watching on counted it.
            if kind is not VehicleStop.HALT:
                self.protective_stops += 1
            self.get_logger().warning(f"protective stop: {reason}")
        elif mode == VehicleState.MOVING.value and self.mode == stopped:
            self.get_logger().info(f"resuming (was: {self.reason})")
        elif kind_changed and mode == stopped:
            self.get_logger().warning(f"protective stop: {reason}", throttle_duration_sec=1.0)
        self.mode, self.reason = mode, reason
        self.stop_kind = kind if state is VehicleState.PROTECTIVE_STOP else None
        # A new state or kind at once; a reason whose numbers change (a predicted separation)
        # at most every REASON_PERIOD, not every tick: `publish_held_reason` sends it.
        if kind_changed:
            self.publish_status()

    def tick(self) -> None:
        mono = self.seconds()
        dt = min(mono - self._last_tick, max(5.0 / self.rate_hz, MAX_TICK))
        self._last_tick = mono
        now = self.clock()
        kin = self.kin
        fresh = self._last_cmd is not None and mono - self._last_cmd <= self.command_timeout
        go = kin.authority_valid(now) and fresh
        hazard = None if self._halt is not None or not self.active else self.peer_hazard(now, dt, go)
        held = go and hazard is None and kin.held_at_rest()
        self._held_since = (mono if self._held_since is None else self._held_since) if held else None
        if self._halt is not None:
            self._set_mode(VehicleState.PROTECTIVE_STOP, f"{self._halt}: {self._halt_then}",
                           VehicleStop.HALT)
            go = False
        elif not self.active:
            go = False
            before = self.reason
            self.tick_inactive_reason()
            if self.reason != before:
                self.publish_status()
        elif hazard is not None:
            self._set_mode(VehicleState.PROTECTIVE_STOP, hazard, VehicleStop.PEER)
            go = False
        elif kin.authority is None:
            if self.mode != VehicleState.WAITING.value or self._last_cmd is not None:
                self._set_mode(VehicleState.WAITING, "no movement authority (waiting for a command that covers "
                               f"{kin.edge}:{kin.position:.4g})")
        elif go and held and mono - self._held_since >= HELD_AFTER:
            self._set_mode(VehicleState.WAITING, "held at rest by its movement authority at "
                           f"{kin.edge}:{kin.position:.4g}")
        elif go:
            self._set_mode(VehicleState.MOVING, None)
        elif not fresh:
            self._set_mode(VehicleState.PROTECTIVE_STOP, f"no valid command for {self.command_timeout:g} s",
                           VehicleStop.COMMAND_TIMEOUT)
        elif kin.brake_request:
            self._set_mode(VehicleState.MOVING, "braking: the latest authority does not cover the vehicle")
        else:
            self._set_mode(VehicleState.PROTECTIVE_STOP, "movement authority expired", VehicleStop.AUTHORITY_EXPIRED)
        kin.follow(dt, self.deceleration, go)
        self.publish_held_reason(mono)
        if self._counts_changed and mono - self._status_time >= 0.1:
            self._counts_changed = False
            self.publish_status()
        self._save()
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(now * 1e9), 1_000_000_000)
        msg.header.frame_id = self.agv_id
        msg.name = [kin.edge]
        msg.position = [kin.position]
        msg.velocity = [kin.velocity]
        msg.effort = [kin.held_stamp]
        self.state_pub.publish(msg)
        if self._hub is not None:   # the other vehicles of this process read it from the hub, as sent
            self._hub.offer(self.agv_id, state_from_message(self.agv_id, msg))
        if self._halt is not None and kin.velocity == 0.0:
            self._halted = True

    def _save(self, force: bool = False) -> None:
        """Write the position to state_file if it changed, at most every SAVE_PERIOD (unless ``force``).

        A failed write (disk full, folder removed) is counted and warned about (throttled);
        the vehicle keeps running and the next change tries again.
        """
        if not self.state_file:
            return
        here = (self.kin.edge, self.kin.position)
        now = time.monotonic()
        if here == self._saved or (not force and now < self._next_save):
            return
        self._next_save = now + SAVE_PERIOD
        try:
            save_state(self.state_file, self.agv_id, *here)
        except OSError as exc:
            self.save_errors += 1
            self.last_save_error = str(exc)
            self.get_logger().warning(f"cannot save the position to {self.state_file} ({exc}); "
                                      f"{self.save_errors} failed write(s), still running",
                                      throttle_duration_sec=5.0)
            return
        self._saved = here

    # ------------------------------------------------------------------ reporting
    def status(self) -> dict:
        a = self.kin.authority
        return {"agv_id": self.agv_id, "state": self.mode, "reason": self.reason,
                "stop_kind": None if self.stop_kind is None else self.stop_kind.value,
                "edge": self.kin.edge, "position": self.kin.position,
                "commands": self.accepted, "refused": self.refused, "outdated": self.outdated,
                "expired": self.expired, "not_covering": self.unfit,
                "last_refusal": self.last_refusal, "resumed": self.resumed,
                "protective_stops": self.protective_stops,
                "authority": None if a is None else {"limit": list(a.limit), "expiry": a.expiry,
                                                     "edges": a.edges},
                "peers": sorted(i for i, _ in self.peers()),
                "state_file_errors": self.save_errors,
                "lifecycle": self.lifecycle_state, "commands_ignored": self.commands_ignored,
                **self.command_stats(), "realtime": process_status()}

    def command_stats(self, window: float = 5.0) -> dict:
        """Rate of accepted commands and their state-to-command latency over the last ``window`` s.

        The latency is measured from the stamp of the state a command answers
        (the supervisor copies it into the command's header) to its receipt here.
        """
        now = self.seconds()
        recent = [(t, lat) for t, lat in self._latency if now - t <= window]
        if len(recent) < 2:
            return {"cmd_rate_hz": 0.0, "cmd_latency_ms_p50": None, "cmd_latency_ms_p99": None}
        lat = np.array([v for _, v in recent]) * 1e3
        span = recent[-1][0] - recent[0][0]
        return {"cmd_rate_hz": round((len(recent) - 1) / span, 3) if span > 0 else 0.0,
                "cmd_latency_ms_p50": round(float(np.percentile(lat, 50)), 4),
                "cmd_latency_ms_p99": round(float(np.percentile(lat, 99)), 4)}

    def publish_held_reason(self, mono: float) -> None:
        """Publish a reason that changed alone (same state and kind), `REASON_PERIOD` after the
        last status at the latest (called every tick; ``mono``: `seconds`)."""
        if (self.mode, self.reason) != self._status_text and mono - self._status_time >= REASON_PERIOD:
            self.publish_status()

    def publish_status(self, force: bool = False, status: dict | None = None) -> None:
        """Publish the status on a change of state or reason, and of the counts at most every 0.1 s.

        A flood of bad commands must not become a flood of statuses. The status (``status``, or
        `status`) is built only when it is published.
        """
        key = (self.mode, self.reason)
        counts = (self.refused, self.unfit, self.last_refusal)
        now = self.seconds()
        if force or key != self._status_text or (counts != self._status_counts
                                                  and now - self._status_time >= 0.1):
            self._status_text, self._status_counts, self._status_time = key, counts, now
            self.status_pub.publish(String(data=json.dumps(self.status() if status is None else status)))

    def publish_diagnostics(self) -> None:
        st = DiagnosticStatus()
        ns = self.get_namespace().rstrip("/")
        st.name = f"agv_graph_control{ns}/vehicle/{self.agv_id}"
        st.hardware_id = f"{ns.lstrip('/')}/{self.agv_id}" if ns else self.agv_id
        if self.mode == VehicleState.PROTECTIVE_STOP.value:
            st.level, st.message = DiagnosticStatus.WARN, f"protective stop: {self.reason}"
        elif self.refused:
            st.level, st.message = DiagnosticStatus.WARN, f"{self.refused} command(s) refused"
        else:
            st.level, st.message = DiagnosticStatus.OK, self.mode
        status = self.status()
        st.values = diagnostic_values(status)
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self.diag_pub.publish(arr)
        self.publish_status(force=True, status=status)

    def halt(self, reason: str, exiting: bool = True) -> None:
        """Stop before exiting (`agv_graph_control.nodes.common.main_for`): a protective stop
        with ``reason`` (e.g. "runner lost"), braking at `deceleration` whatever the commands.
        ``exiting`` false: the process runs on (a finalized vehicle among others, `nodes.vehicles`)."""
        self._halt = reason
        self._halt_then = ("braking to rest before exit" if exiting else
                           "braking to rest, then standing (finalized; the process runs on for its other vehicles)")

    def halted(self) -> bool:
        """True once the vehicle is at rest after `halt` and has published that state."""
        return self._halted or not self.configured

    def close(self) -> None:
        """Save the final position and release the state file (called on shutdown)."""
        if not self.configured:
            return
        self._save(force=True)
        if self.state_file:
            release_state(self.state_file)
        if self._lock is not None:
            self._lock.close()
            self._lock = None


def main(args=None) -> int:
    """Entry point of the ``vehicle`` executable."""
    return main_for(VehicleNode, DESCRIPTION % help_text(VehicleSettings), args)


if __name__ == "__main__":
    sys.exit(main())
