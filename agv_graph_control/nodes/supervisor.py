"""The ``supervisor`` node: the configuration-space controller of all AGVs."""

from __future__ import annotations

import collections
import json
import math
import re
import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Point
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, String
from visualization_msgs.msg import Marker, MarkerArray

from agv_graph_control.nodes import topics
from agv_graph_control.nodes.common import (LogThrottle, QOS, diagnostic_values, held_authority, main_for,
                                             state_from_message)
from agv_graph_control.nodes.managed import ManagedNode
from agv_graph_control.nodes.realtime import process_status
from agv_graph_control.control.kinematics import Motion
from agv_graph_control.control.modes import MODES, ModeError, make_controller
from agv_graph_control.control.movement_authority import (AuthorityLedger, default_deceleration, grant,
                                                          route_speeds, separating_speed)
from agv_graph_control.control.settings import SupervisorSettings, help_text
from agv_graph_control.control.stops import StopKind
from agv_graph_control.grammar.jobs import MAX_MESSAGE_CHARS
from agv_graph_control.control.stamped_state import (SeparationWatch, StateError, WriterWatch, check_not_ahead,
                                                     separation_at_common_time, tables)

#: Speed of the recovery from a separation under min_separation, as a fraction of max_speed.
RECOVERY_SPEED = 0.5
#: Most characters of one goal message (the scheduler's limit for a message of jobs): a longer
#: one is refused unread. Most characters of a refusal's reason kept in the echo and the log.
MAX_GOAL_CHARS = MAX_MESSAGE_CHARS
MAX_REASON_CHARS = 2000

DESCRIPTION = """supervisor: configuration-space traffic controller (agv_graph_control).

On every vehicle state it forms the configuration, evaluates the mode's field,
scales it by one common factor so that no AGV exceeds max_speed, and commands
that vehicle with a movement authority: a route cut where it would come closer
than min_separation to any region another AGV may still reach, valid for
authority_validity after the state's stamp. So the AGVs stay apart whatever the
timing. A state older than state_timeout (by its stamp, or by its arrival) makes
a protective stop of every vehicle; a separation under min_separation (a vehicle
pushed onto another) is recovered by moving the AGVs apart; both are reported on
/agv/cspace and /diagnostics, and the mode resumes when the cause is gone.

usage: supervisor [--help] --ros-args [-p NAME:=VALUE ...] [--params-file FILE]

modes: %s

%s

topics: subscribes /agv/<id>/state and the mode's goal topic (volatile: a plain
ros2 topic pub matches); publishes /agv/<id>/cmd, /agv/cspace, /agv/events,
/agv/markers, /agv/supervisor/goal (the goal accepted last, the last refusal),
/diagnostics. Names are relative: a node namespace applies. See docs/ros.md.
"""

def _short(reason: str) -> str:
    """A refusal's reason for the echo, the diagnostics and the log: it may quote the input."""
    return reason if len(reason) <= MAX_REASON_CHARS else reason[:MAX_REASON_CHARS - 3] + "..."


_COLORS = ((0.85, 0.2, 0.15), (0.15, 0.35, 0.85), (0.1, 0.6, 0.2), (0.7, 0.5, 0.1))


class SupervisorNode(ManagedNode):
    """Thin ROS adapter over a `agv_graph_control.control.modes.Controller`.

    A managed node (`agv_graph_control.nodes.managed`): its parameters are read at configure;
    inactive, it answers every state with a standstill authority (stop kind ``inactive``).
    """

    def __init__(self, **kwargs):
        self._halt = None  # why the node stops before it exits (`halt`)
        # Every parameter: control.settings.SupervisorSettings (default, range, unit, meaning).
        super().__init__("supervisor", SupervisorSettings, **kwargs)

    def configure(self) -> None:
        """Read the parameters and build the controller (lifecycle configure)."""
        from agv_graph_control.graph import load_graph

        st = self.settings
        self.mode, spec, goal = st.mode, st.graph, st.goal
        self.agv_ids = [topics.check_agv_id(i) for i in st.agv_ids]
        self.max_speed, self.rate_hz, self.state_timeout = st.max_speed, st.rate_hz, st.state_timeout
        cspace_rate, marker_rate = st.cspace_rate_hz, st.marker_rate_hz
        self.min_separation, self.validity, self.time_scale = st.min_separation, st.authority_validity, st.time_scale
        self.deceleration = st.deceleration or default_deceleration(self.max_speed)
        self.horizon = st.authority_horizon or None  # 0: routes as long as the validity
        if len(set(self.agv_ids)) != len(self.agv_ids) or not self.agv_ids:
            raise ValueError(f"agv_ids {self.agv_ids}: give distinct ids, e.g. ['x', 'y']")
        self.graph = load_graph(spec)
        params = {**st.mode_params(), "graph": self.graph, "agv_ids": list(self.agv_ids)}
        try:
            self.controller = make_controller(self.mode, params)
        except ModeError as exc:
            raise ValueError(f"mode {self.mode!r}: {exc}") from None
        n = self.controller.n_agvs
        if n is not None and len(self.agv_ids) != n:
            raise ValueError(f"mode {self.mode!r} drives {n} AGVs; agv_ids has {len(self.agv_ids)}: "
                             f"{self.agv_ids}")
        if goal and self.controller.goal_kind is None:
            raise ValueError(f"mode {self.mode!r} takes no goal; leave 'goal' empty")

        self.t0 = None  # set by the first `now` with a clock running (simulated time may not be yet)
        # id -> (StampedState, stamp of the authority it holds, header stamp, receipt time)
        self.latest = {i: None for i in self.agv_ids}
        self.ledgers = {i: AuthorityLedger() for i in self.agv_ids}
        self.watch = SeparationWatch(self.graph)
        tables(self.graph)  # built now, not in the first control step
        self.refused_states = 0
        self._due = LogThrottle()  # per-key log throttle
        self.outdated_states = 0
        self.stop_reason = "waiting for the state of every vehicle"
        self._stop_kind = StopKind.WAITING
        self.stops = 0
        self.events = []
        self.scale = 1.0
        self.min_sep_seen = math.inf
        self.steps = 0
        self._step_latency = collections.deque(maxlen=2000)
        self.last_goal_error = None
        #: The goal accepted last (text), counts, and the last refusal {goal, reason, t} (or None).
        self.accepted_goal = None
        self._accepted_spelling = None  # str() of the accepted goal as parsed (canonical for a word)
        self.goals_accepted = 0
        self.goal_refusals = 0
        self.last_refusal = None
        self._seen_goal_error = None
        rel = topics.relative

        self.cmd_pubs = {i: self.create_publisher(JointState, rel(topics.command_topic(i)), QOS["command"])
                         for i in self.agv_ids}
        self.writers = WriterWatch(self.graph, max_speed=self.max_speed)
        for i in self.agv_ids:
            self.create_subscription(JointState, rel(topics.state_topic(i)),
                                     lambda msg, i=i: self.on_state(i, msg), QOS["sensor"])
            # The separation of the run is judged from every state, late ones too: the control
            # above wants the freshest state and may lose some when starved of CPU.
            self.create_subscription(JointState, rel(topics.state_topic(i)),
                                     lambda msg, i=i: self.on_recorded_state(i, msg), QOS["sensor_record"])
        self.start_gate = st.start_gate or None
        self._gate_open = self.start_gate is None
        if self.start_gate is not None:
            self.create_subscription(String, self.start_gate, self._open_gate, QOS["latched"])
        self.cspace_pub = self.create_publisher(String, rel(topics.CSPACE), QOS["latched"])
        self.events_pub = self.create_publisher(String, rel(topics.EVENTS), QOS["event"])
        self.marker_pub = self.create_publisher(MarkerArray, rel(topics.MARKERS), QOS["latched"])
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, QOS["diagnostics"])
        self.goal_pub = None
        goal_topic = topics.goal_topic(self.controller.goal_kind)
        if goal_topic:
            # Volatile (QOS["input"]): matches `ros2 topic pub` and the scheduler's latched
            # publisher alike; the latest goal lives on as the latched echo on
            # /agv/supervisor/goal, which the scheduler watches to resend a goal missed at start.
            self.goal_pub = self.create_publisher(String, rel(topics.SUPERVISOR_GOAL), QOS["latched"])
            self.create_subscription(String, rel(goal_topic), self.on_goal, QOS["input"])
            if goal:
                self._set_goal(goal)
            self.publish_goal_status()
        self.create_timer(1.0 / self.rate_hz, self.watchdog)
        self.create_timer(1.0 / cspace_rate, self.publish_cspace)
        self.create_timer(1.0 / marker_rate, self.publish_markers)
        self.create_timer(1.0, self.publish_diagnostics)
        self.get_logger().info(f"mode {self.mode} on graph {self.graph.name or spec}, AGVs "
                               f"{', '.join(self.agv_ids)}, min_separation {self.min_separation:g}")

    def deactivate(self) -> None:
        """A controlled stop (lifecycle deactivate): standstill authorities to every vehicle, now
        and in answer to every state until activated."""
        self._set_stop(self._inactive_reason(), StopKind.INACTIVE)
        for i in self.agv_ids:
            if self.latest[i] is not None:
                self.command(i, None)

    def _open_gate(self, msg: String) -> None:
        if not self._gate_open:
            self._gate_open = True
            self.get_logger().info(f"start gate {self.start_gate} opened")

    def _inactive_reason(self) -> str:
        return "inactive (lifecycle): every vehicle commanded to stand still; activate to resume"

    # ------------------------------------------------------------------ goals
    def _set_goal(self, text: str) -> None:
        if len(text) > MAX_GOAL_CHARS:
            self._refused(text, f"goal of {len(text)} characters refused unread: at most {MAX_GOAL_CHARS} "
                                "(a goal is a word, a block of edges or x=EDGE:DIST,y=EDGE:DIST)")
            return
        try:
            # Parsed once, here at the node's boundary (a word mode: a Word the field is built from).
            goal = self.controller.parse_goal(text)
            self.controller.set_goal(goal)
            self.last_goal_error = None
            self.accepted_goal = text
            self._accepted_spelling = str(goal)
            self.goals_accepted += 1
            self.get_logger().info(f"goal set: {text}")
        except (ValueError, AssertionError) as exc:  # ModeError, or a mode's own check
            self.last_goal_error = _short(str(exc))
            self._refused(text, str(exc))
            return
        self.publish_goal_status()

    def _refused(self, text: str, reason: str) -> None:
        """Record a refused goal: the supervisor's log, its goal echo, /agv/cspace and /diagnostics."""
        self.goal_refusals += 1
        reason = _short(reason)
        # Kept whole up to the longest job text (the scheduler compares it with its goal).
        self.last_refusal = {"goal": text if len(text) <= 1100 else text[:1097] + "...", "reason": reason,
                             "t": round(self.now(), 3)}
        self.get_logger().error(f"goal refused: {reason}")
        self.publish_goal_status()

    def _check_goal_build(self) -> None:
        """A word whose field failed to build in the background is a refusal too (tuning time_optimal)."""
        err = getattr(self.controller, "goal_error", None)
        if err and err != self._seen_goal_error:
            self._seen_goal_error = err
            self.last_goal_error = err
            m = re.match(r"word '([^']*)'", err)
            word = m.group(1) if m else ""
            if word == self._accepted_spelling and self.accepted_goal is not None:
                # the build error spells the word canonically; the refusal names it as it was sent
                word, self.accepted_goal = self.accepted_goal, None
            self._refused(word, err)
        elif not err:
            self._seen_goal_error = None

    def goal_status(self) -> dict:
        """The goal echo: the goal accepted last, the counts and the last refusal."""
        return {"mode": self.mode, "goal": self.accepted_goal, "goals_accepted": self.goals_accepted,
                "refusals": self.goal_refusals, "last_refusal": self.last_refusal}

    def publish_goal_status(self) -> None:
        if self.goal_pub is not None:
            self.goal_pub.publish(String(data=json.dumps(self.goal_status())))

    def on_goal(self, msg: String) -> None:
        if msg.data == self.accepted_goal and topics.goal_topic(self.controller.goal_kind) == topics.WORD_GOAL:
            # The word it realizes already (the scheduler's resend crossing its echo): a new
            # field of the same word would only restart the limit cycle.
            self.publish_goal_status()
            return
        self._set_goal(msg.data)

    # ------------------------------------------------------------------ control
    def now(self) -> float:
        """Seconds since the supervisor's time began (its first reading with a clock running)."""
        t = self.seconds()
        if self.t0 is None:
            if t <= 0.0:  # use_sim_time before the first /clock
                return 0.0
            self.t0 = t
        return t - self.t0

    def positions(self):
        return [(self.latest[i][0].edge, self.latest[i][0].position) for i in self.agv_ids]

    def velocities(self):
        """The velocities reported with `positions`, in field time units (the controller's)."""
        return [self.latest[i][0].velocity / self.time_scale for i in self.agv_ids]

    def clock(self) -> float:
        """Now on the clock that stamps the states (s)."""
        return self.get_clock().now().nanoseconds * 1e-9

    def states(self) -> dict:
        return {i: v[0] for i, v in self.latest.items() if v is not None}

    def _cause(self, now_mono: float, now: float | None = None) -> tuple[StopKind, str] | None:
        """(kind, reason) of a protective stop for missing or stale states, or None."""
        if self._halt is not None:
            return StopKind.HALT, self._halt
        if not self.active:
            return StopKind.INACTIVE, self._inactive_reason()
        forged = self.writers.reason(self.seconds(), topics.state_topic)
        if forged is not None:
            return StopKind.CONFLICTING_STATES, forged
        if not self._gate_open:
            return StopKind.WAITING, f"waiting for the start gate {self.start_gate} (agv run --record's recorder)"
        missing = [i for i in self.agv_ids if self.latest[i] is None]
        if missing:
            return StopKind.WAITING, f"waiting for the state of {', '.join(missing)}"
        now = self.clock() if now is None else now
        old = [i for i in self.agv_ids if self.latest[i][0].age(now) > self.state_timeout]
        if old:
            return StopKind.STALE, f"state of {', '.join(old)} stale (stamp older than {self.state_timeout:g} s)"
        late = [i for i in self.agv_ids if now_mono - self.latest[i][3] > self.state_timeout]
        if late:
            return StopKind.STALE, (f"state of {', '.join(late)} stale (none arrived for {self.state_timeout:g} s: "
                             "arrival watchdog)")
        return None

    def _set_stop(self, reason: str | None, kind: StopKind | None = None) -> None:
        """Enter, change or end a stop (``kind`` None with ``reason`` None: running); a protective
        stop of a new kind is logged once, then throttled."""
        if reason == self.stop_reason:
            return
        if reason is None:
            kind = None
            self.get_logger().info(f"resuming (was: {self.stop_reason})")
        elif not kind.waiting:
            if self.stop_reason is None or self._stop_kind.waiting:
                self.stops += 1
            if kind != self._stop_kind:
                self._due.mark("stop")
                self.get_logger().warning(f"protective stop of all vehicles: {reason}")
            elif self._due("stop", 5.0):
                self.get_logger().warning(f"protective stop of all vehicles (still): {reason}")
        changed = kind != self._stop_kind or (reason is None) != (self.stop_reason is None)
        self.stop_reason, self._stop_kind = reason, kind
        if changed:
            self.publish_cspace()

    def on_state(self, agv_id: str, msg: JointState) -> None:
        try:
            # A state from further ahead than a fresh one may be old is not one of the AGV's.
            st = check_not_ahead(state_from_message(agv_id, msg, self.graph), self.clock(), self.state_timeout)
        except StateError as exc:
            self.refused_states += 1
            if self._due("refused_state", 1.0):
                self.get_logger().warning(f"refused state of {agv_id} (#{self.refused_states}): {exc}")
            return
        self.writers.observe(st, self.seconds())
        old = self.latest[agv_id]
        if old is not None and st.stamp <= old[0].stamp:
            self.outdated_states += 1  # a duplicate or a reordered state
            return
        held = held_authority(msg)
        t_in = time.perf_counter()
        self.latest[agv_id] = (st, held, msg.header.stamp, self.seconds())
        self.ledgers[agv_id].update(st, held)
        self.control(agv_id, msg.header.stamp)
        self._step_latency.append(time.perf_counter() - t_in)

    def on_recorded_state(self, agv_id: str, msg: JointState) -> None:
        """Every state as it was queued, for the separation judged over the run (`SeparationWatch`);
        a state `on_state` refuses (and counts) is left out here too."""
        try:
            st = check_not_ahead(state_from_message(agv_id, msg, self.graph), self.clock(), self.state_timeout)
        except StateError:
            return
        self.watch.add(st)
        self.min_sep_seen = self.watch.least

    def step_latency_ms(self) -> dict:
        """Median and p99 (ms) of the last steps from a state's receipt to its command's publication."""
        if not self._step_latency:
            return {"step_latency_ms_p50": None, "step_latency_ms_p99": None}
        lat = np.fromiter(self._step_latency, float) * 1e3
        return {"step_latency_ms_p50": round(float(np.percentile(lat, 50)), 4),
                "step_latency_ms_p99": round(float(np.percentile(lat, 99)), 4)}

    def separation(self) -> float:
        """Least separation of the latest states, brought to the newest stamp."""
        return separation_at_common_time(self.states(), self.graph)

    def control(self, agv_id: str, stamp=None) -> None:
        """One control step, triggered by the state of ``agv_id``; commands that vehicle.

        The command's header stamp is ``stamp``, that of the state it answers; the
        authority expires ``authority_validity`` after it.
        """
        now_mono = self.seconds()
        cause = self._cause(now_mono)
        k = self.agv_ids.index(agv_id)
        motion = None
        if cause is None:
            sep = self.separation()
            if sep < self.min_separation:
                cause = (StopKind.SEPARATION, f"separation {sep:.4g} below min_separation {self.min_separation:g}: "
                         "moving the AGVs apart")
                motion = Motion(self.latest[agv_id][0].edge, self._separating_speed(agv_id))
            else:
                try:
                    out = self.controller.step(self.time_scale * self.now(), self.positions(), self.velocities())
                except ModeError as exc:
                    cause = (StopKind.MODE, str(exc))
                except (ValueError, AssertionError) as exc:
                    # A controller that cannot command this configuration: stop, keep running,
                    # resume when a later step succeeds.
                    cause = (StopKind.CONTROLLER, f"controller error ({type(exc).__name__}): {exc}")
                    if self._due("controller", 1.0):
                        self.get_logger().error(f"mode {self.mode}: {cause[1]}")
                else:
                    for ev in out.events:
                        self.publish_event(ev)
                    if out.waiting is not None:  # zero commands (a standstill authority), no stop
                        cause = (StopKind.WAITING_FOR_GOAL, out.waiting)
                    else:
                        self.scale = self._scale(out.motions)
                        m = out.motions[k]
                        motion = Motion(m.edge, m.speed * self.scale, m.next_edge, m.next_speed * self.scale)
        if cause is None:
            self._set_stop(None)
        else:
            self._set_stop(cause[1], cause[0])
        self.steps += 1
        if self.latest[agv_id] is not None:
            self.command(agv_id, motion, stamp)

    def _separating_speed(self, agv_id: str) -> float:
        """Recovery: the first AGV (in agv_ids order) that can move away from the others does.

        One at a time: two AGVs pushed onto one point at a dead end would otherwise leave it
        side by side.
        """
        states = self.states()
        speed = RECOVERY_SPEED * self.max_speed
        for k, i in enumerate(self.agv_ids):
            st = states[i]
            others = [(s.edge, s.position) for j, s in states.items() if j != i]
            v = separating_speed(self.graph, st.edge, st.position, others, k, speed)
            if v != 0.0:
                return v if i == agv_id else 0.0
        return 0.0

    def _scale(self, motions) -> float:
        # One common factor for all AGVs keeps the orbit in configuration space.
        top = self.time_scale * max((max(abs(m.speed), abs(m.next_speed)) for m in motions), default=0.0)
        return self.time_scale * (1.0 if top <= self.max_speed else self.max_speed / top)

    def command(self, agv_id: str, motion: Motion | None, stamp=None) -> None:
        """Grant ``agv_id`` the authority for ``motion`` (None: stand still) and send it.

        While another AGV holds an authority this supervisor did not grant (after a
        restart, or a spoofed command), its reach is unknown: the others get standstill
        authorities only (the route they need to brake on).
        """
        st, _, header_stamp, _ = self.latest[agv_id]
        claims = {}
        for j in self.agv_ids:
            if j == agv_id or self.latest[j] is None:
                continue
            c = self.ledgers[j].claim(self.graph, self.latest[j][0], self.latest[j][1])
            if c is None:
                motion = None
                c = [(self.latest[j][0].edge, self.latest[j][0].position, self.latest[j][0].position)]
            claims[j] = c
        if motion is None:
            motion = Motion(st.edge, 0.0)
        try:
            authority, motion = grant(self.graph, st, motion, claims, self.min_separation, self.validity,
                                      self.deceleration, self.max_speed, self.horizon)
        except ValueError as exc:  # a motion the vehicle cannot start from where it is
            self.get_logger().error(f"mode {self.mode}: motion {motion} for {agv_id}: {exc}",
                                    throttle_duration_sec=1.0)
            authority, motion = grant(self.graph, st, Motion(st.edge, 0.0), claims, self.min_separation,
                                      self.validity, self.deceleration, self.max_speed, self.horizon)
        self.ledgers[agv_id].record(authority)
        self.send(agv_id, authority, motion, stamp if stamp is not None else header_stamp)

    def send(self, agv_id: str, authority, motion: Motion, stamp) -> None:
        msg = JointState()
        msg.header.stamp = stamp
        msg.name, msg.position, msg.effort = authority.to_lists()
        msg.velocity = route_speeds(authority, motion)
        self.cmd_pubs[agv_id].publish(msg)

    def halt(self, reason: str) -> None:
        """Stop before exiting (`agv_graph_control.nodes.common.main_for`): a protective stop of
        every vehicle with ``reason``, published, and a standstill authority to each."""
        self._halt = f"{reason}: stopping every vehicle before exit"
        if not self.configured:
            return
        self._set_stop(self._halt, StopKind.HALT)
        for i in self.agv_ids:
            if self.latest[i] is not None:
                self.command(i, None)

    def halted(self) -> bool:
        """True once `halt` has published its stop and commands (it does both at once)."""
        return self._halt is not None

    # ------------------------------------------------------------------ reporting
    def publish_event(self, ev) -> None:
        d = {"symbol": ev.symbol, "index": int(ev.index), "t": round(float(ev.t), 6),
             "inferred": bool(ev.inferred), "n": len(self.events) + 1}
        self.events.append(d)
        self.events_pub.publish(String(data=json.dumps(d)))
        self.get_logger().info(f"docked {ev.symbol} at t={ev.t:.3f}")

    def watchdog(self) -> None:
        cause = self._cause(self.seconds())
        if cause is not None:
            self._set_stop(cause[1], cause[0])
        elif self._stop_kind in (StopKind.STALE, StopKind.WAITING, StopKind.INACTIVE):
            self._set_stop(None)

    def cspace(self) -> dict:
        d = {"t": round(self.now(), 6), "mode": self.mode, "agv_ids": self.agv_ids,
             "positions": {i: (None if v is None else [v[0].edge, v[0].position])
                           for i, v in self.latest.items()},
             "stop": self.stop_reason, "stop_kind": None if self._stop_kind is None else self._stop_kind.value,
             "stops": self.stops, "events": len(self.events),
             "last_symbol": self.events[-1]["symbol"] if self.events else None,
             "scale": self.scale,
             "min_separation_seen": None if math.isinf(self.min_sep_seen) else self.min_sep_seen,
             "min_separation": self.min_separation,
             "refused_states": self.refused_states,
             "accepted_goal": self.accepted_goal, "last_refusal": self.last_refusal}
        if all(v is not None for v in self.latest.values()):
            try:
                d.update(self.controller.status(self.positions()))
            except (ValueError, AssertionError) as exc:  # ModeError is a ValueError
                d["error"] = str(exc)
            # The separation of the states brought to one time (not of the latest positions).
            sep = self.separation()
            d["separation"] = None if math.isinf(sep) else sep
        return d

    def publish_cspace(self) -> None:
        self._check_goal_build()
        self.cspace_pub.publish(String(data=json.dumps(self.cspace())))

    def diagnostics(self) -> dict:
        """The values of the supervisor's diagnostic status (`control.payloads.SUPERVISOR_DIAGNOSTICS`)."""
        now_mono = self.seconds()
        values = {"mode": self.mode, "stops": self.stops, "events": len(self.events),
                  "scale": self.scale, "min_separation": self.min_separation,
                  "min_separation_seen": None if math.isinf(self.min_sep_seen) else self.min_sep_seen,
                  "control_steps": self.steps,
                  **self.step_latency_ms()}
        now = self.clock()
        for i, v in self.latest.items():
            values[f"state_age_{i}"] = "never" if v is None else f"{v[0].age(now):.4f}"
            values[f"state_arrival_age_{i}"] = "never" if v is None else f"{now_mono - v[3]:.4f}"
        values["refused_states"] = self.refused_states
        if self.last_goal_error:
            values["goal_error"] = self.last_goal_error
        if self.goal_pub is not None:
            values["goal"] = self.accepted_goal
            values["goal_refusals"] = self.goal_refusals
            r = self.last_refusal
            values["last_refusal"] = None if r is None else f"{r['goal']!r} at t={r['t']:g}: {r['reason']}"
        values["realtime"] = process_status()
        return values

    def publish_diagnostics(self) -> None:
        st = DiagnosticStatus()
        ns = self.get_namespace().rstrip("/")
        st.name = f"agv_graph_control{ns}/supervisor"
        st.hardware_id = f"{ns.lstrip('/')}/supervisor" if ns else "supervisor"
        if self.stop_reason is None:
            st.level, st.message = DiagnosticStatus.OK, f"{self.mode}: running"
        elif self._stop_kind.waiting:
            st.level, st.message = DiagnosticStatus.WARN, self.stop_reason
        else:
            st.level, st.message = DiagnosticStatus.ERROR, f"protective stop: {self.stop_reason}"
        st.values = diagnostic_values(self.diagnostics())
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self.diag_pub.publish(arr)

    def publish_markers(self) -> None:
        arr = MarkerArray()
        stamp = self.get_clock().now().to_msg()

        def marker(ns, mid, mtype, scale, rgb):
            m = Marker()
            m.header.frame_id = "map"
            m.header.stamp = stamp
            m.ns, m.id, m.type, m.action = ns, mid, mtype, Marker.ADD
            m.pose.orientation.w = 1.0
            m.scale.x = m.scale.y = m.scale.z = scale
            m.color = ColorRGBA(r=rgb[0], g=rgb[1], b=rgb[2], a=1.0)
            return m

        edges = marker("graph", 0, Marker.LINE_LIST, 0.02, (0.5, 0.5, 0.5))
        for e in self.graph.edges.values():
            pts = e.points
            for p, q in zip(pts[:-1], pts[1:]):
                edges.points += [Point(x=float(p[0]), y=float(p[1])), Point(x=float(q[0]), y=float(q[1]))]
        verts = marker("graph", 1, Marker.SPHERE_LIST, 0.06, (0.2, 0.2, 0.2))
        verts.points = [Point(x=float(x), y=float(y)) for x, y in self.graph.vertices.values()]
        arr.markers = [edges, verts]
        for k, i in enumerate(self.agv_ids):
            v = self.latest[i]
            if v is None:
                continue
            xy = self.graph.position_xy(v[0].edge, v[0].position)
            body = marker("agv", k, Marker.SPHERE, 0.12, _COLORS[k % len(_COLORS)])
            body.pose.position = Point(x=float(xy[0]), y=float(xy[1]), z=0.06)
            label = marker("agv_label", k, Marker.TEXT_VIEW_FACING, 0.1, (0.0, 0.0, 0.0))
            label.pose.position = Point(x=float(xy[0]), y=float(xy[1]), z=0.2)
            label.text = i
            arr.markers += [body, label]
        self.marker_pub.publish(arr)


def main(args=None) -> int:
    """Entry point of the ``supervisor`` executable."""
    return main_for(SupervisorNode, DESCRIPTION % (", ".join(sorted(MODES)), help_text(SupervisorSettings)), args)


if __name__ == "__main__":
    sys.exit(main())
