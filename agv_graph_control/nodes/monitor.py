"""The ``monitor`` node: a live terminal view of the AGV system (also ``agv monitor``)."""

from __future__ import annotations

import argparse
import collections
import json
import math
import sys
import time

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from agv_graph_control.control.settings import MonitorSettings
from agv_graph_control.control.payloads import CSPACE, EVENT, VEHICLE_STATUS, Payload
from agv_graph_control.control.stops import StopKind, VehicleState, VehicleStop
from agv_graph_control.grammar.symbols import SYMBOLS

#: The longest goal visit of mode single an event may name (an edge name; hostile input is bounded).
MAX_VISIT_CHARS = 200
from agv_graph_control.nodes import topics
from agv_graph_control.nodes.common import QOS, declare_settings, node_seconds, node_simulated, shutdown
from agv_graph_control.nodes.monitor_args import add_arguments  # noqa: F401  (the executable's options)

_RATE_WINDOW = 2.0

_VEHICLE_STOPS = {k.value for k in VehicleStop}


#: Field names read here, each checked against its schema in control.payloads at import.
_STATE, _STOP_KIND, _REFUSED = (VEHICLE_STATUS.key(k) for k in ("state", "stop_kind", "refused"))
_STOP, _CSPACE_KIND, _STOPS, _SEEN = (CSPACE.key(k) for k in ("stop", "stop_kind", "stops", "min_separation_seen"))
_CELL, _SEPARATION = CSPACE.key("cell"), CSPACE.key("separation")
#: Recording key -> the field it takes (``cspace`` and ``event`` records of `agv_graph_control.recording`).
_CSPACE_RECORD = {k: CSPACE.key(f) for k, f in {"cell": "cell", "r": "r", "theta": "theta", "phi": "Phi",
                                                "separation": "separation", "symbol": "symbol"}.items()}
_EVENT_RECORD = {k: EVENT.key(f) for k, f in {"symbol": "symbol", "index": "index", "inferred": "inferred",
                                              "supervisor_t": "t"}.items()}


def json_object(text: str, payload: Payload, required=()) -> tuple[dict | None, str | None]:
    """Parse a JSON message that must be an object; return ``(object, None)`` or ``(None, why)``.

    ``payload`` is the topic's schema (`agv_graph_control.control.payloads`): its declared
    fields must have their types (null is always allowed, bool is not a number); keys in
    ``required`` must be present and not null. A message that is not a JSON object, or has a
    field of another type, is counted and skipped by the monitor.
    """
    return payload.parse(text, required)


class _Rate:
    """Message rate over the last few seconds."""

    def __init__(self):
        self.times = collections.deque()

    def tick(self, now: float) -> None:
        self.times.append(now)
        while self.times and now - self.times[0] > _RATE_WINDOW:
            self.times.popleft()

    def hz(self, now: float) -> float:
        while self.times and now - self.times[0] > _RATE_WINDOW:
            self.times.popleft()
        if len(self.times) < 2:
            return 0.0
        return (len(self.times) - 1) / max(self.times[-1] - self.times[0], 1e-9)


class MonitorNode(Node):
    """Collects states, configuration-space state, events and statuses.

    Parameters
    ----------
    recorder : agv_graph_control.recording.RunRecorder, optional
        Where to write every received record (JSON lines).
    **kwargs
        Passed to ``Node`` (``context=``, ``parameter_overrides=``).
    """

    def __init__(self, recorder=None, **kwargs):
        super().__init__("monitor", **kwargs)
        from agv_graph_control.graph import load_graph

        # Its parameters: control.settings.MonitorSettings.
        st = self.settings = declare_settings(self, MonitorSettings)
        self.agv_ids = [topics.check_agv_id(i) for i in st.agv_ids]
        self.graph = load_graph(st.graph)
        self.recorder = recorder
        # The origin of `now`: the first reading of the node clock (on simulated time, the first
        # /clock: until then the ROS clock reads 0).
        self._origin = None if node_simulated(self) else node_seconds(self)
        self.states = {i: None for i in self.agv_ids}
        self.status = {i: None for i in self.agv_ids}
        self.rates = {i: _Rate() for i in self.agv_ids}
        self.cspace_rate = _Rate()
        self.cspace = None
        self.events = []
        from agv_graph_control.control.stamped_state import SeparationWatch

        self.separation_watch = SeparationWatch(self.graph)
        self.min_separation = math.inf
        self.stop_active = None
        self.vehicle_stops = {i: 0 for i in self.agv_ids}
        #: Vehicle protective stops by `VehicleStop` value ("unknown" for a status without a known kind).
        self.vehicle_stop_kinds = collections.Counter()
        #: Skipped messages per topic (not a JSON object, or a field of the wrong type).
        self.malformed = collections.Counter()
        rel = topics.relative  # relative names: a node namespace applies
        self.create_subscription(String, rel(topics.CSPACE), self.on_cspace, QOS["latched"])
        self.create_subscription(String, rel(topics.EVENTS), self.on_event, QOS["event"])
        for i in self.agv_ids:
            self.create_subscription(JointState, rel(topics.state_topic(i)),
                                     lambda m, i=i: self.on_state(i, m), QOS["sensor_record"])
            self.create_subscription(String, rel(topics.status_topic(i)),
                                     lambda m, i=i: self.on_status(i, m), QOS["latched"])

    def seconds(self) -> float:
        """The monitor's clock (`common.node_seconds`): simulated seconds with ``use_sim_time``."""
        return node_seconds(self)

    def simulated(self) -> bool:
        """True when the monitor runs on simulated time (``use_sim_time``)."""
        return node_simulated(self)

    def now(self) -> float:
        """Seconds since the monitor's first reading of its clock (the records' and views' ``t``)."""
        s = self.seconds()
        if self._origin is None:
            if s <= 0.0:  # simulated time, no /clock yet
                return 0.0
            self._origin = s
        return s - self._origin

    def _record(self, kind, data) -> None:
        if self.recorder is not None:
            self.recorder.write(kind, self.now(), data)

    def on_state(self, agv_id: str, msg: JointState) -> None:
        from agv_graph_control.control.stamped_state import OBSERVER_AHEAD, StateError, check_not_ahead
        from agv_graph_control.nodes.common import state_from_message

        try:
            # A state from the future is none of the AGV's (as the supervisor and the vehicles
            # judge it): judged, it would read as a separation of the far future.
            st = check_not_ahead(state_from_message(agv_id, msg, self.graph),
                                 self.get_clock().now().nanoseconds * 1e-9, OBSERVER_AHEAD)  # the stamps' clock
        except StateError:
            return
        self.states[agv_id] = (st.edge, st.position, st.velocity)
        # On the stamps: the states are read with a deep queue, and a monitor starved of CPU
        # receives a second of them at once; their receipt would read as a rate of hundreds of Hz.
        self.rates[agv_id].tick(st.stamp)
        # Each state against the others' nearest in time: the true least separation.
        self.separation_watch.add(st)
        self.min_separation = self.separation_watch.least
        self._record("vehicle_state", {"agv_id": agv_id, "edge": st.edge, "position": st.position,
                                       "velocity": st.velocity, "stamp": st.stamp})

    def _parse(self, topic: str, msg: String, payload: Payload, required=()) -> dict | None:
        d, why = json_object(msg.data, payload, required)
        if d is None:
            self.malformed[topic] += 1
            text = msg.data if len(msg.data) <= 60 else msg.data[:57] + "..."
            self.get_logger().warning(f"skipped a malformed message on {topic} ({why}): {text!r}; "
                                      f"{self.malformed[topic]} so far", throttle_duration_sec=5.0)
        return d

    def on_status(self, agv_id: str, msg: String) -> None:
        d = self._parse(topics.status_topic(agv_id), msg, VEHICLE_STATUS)
        if d is None:
            return
        old = self.status[agv_id]
        stopped = VehicleState.PROTECTIVE_STOP.value
        if d.get(_STATE) == stopped and (old is None or old.get(_STATE) != stopped):
            self.vehicle_stops[agv_id] += 1
            kind = d.get(_STOP_KIND)
            self.vehicle_stop_kinds[kind if kind in _VEHICLE_STOPS else "unknown"] += 1
        self.status[agv_id] = d

    def on_cspace(self, msg: String) -> None:
        d = self._parse(topics.CSPACE, msg, CSPACE)
        if d is None:
            return
        self.cspace = d
        self.cspace_rate.tick(self.seconds())
        stop = d.get(_STOP)
        active = StopKind.is_protective(d.get(_CSPACE_KIND), stop)
        if active != bool(self.stop_active):
            self._record("protective_stop", {"reason": stop or "", "active": active})
            self.stop_active = stop if active else None
        if _CELL in d:
            self._record("cspace", {k: d.get(f) for k, f in _CSPACE_RECORD.items()})

    def on_event(self, msg: String) -> None:
        d = self._parse(topics.EVENTS, msg, EVENT, required=("symbol",))
        if d is None:
            return
        sym = d.get("symbol")
        # Until the supervisor's mode is heard, a visit-like name may be mode single's.
        single = self.cspace is None or self.cspace.get("mode") == "single"
        if sym not in SYMBOLS and (not single or sym.startswith("(") or len(sym) > MAX_VISIT_CHARS):
            # Not one of the twelve docking symbols; mode single's goal visits are edge names.
            self.malformed[topics.EVENTS] += 1
            self.get_logger().warning(f"skipped an event of no docking symbol on {topics.EVENTS}: {sym[:40]!r}; "
                                      f"{self.malformed[topics.EVENTS]} so far", throttle_duration_sec=5.0)
            return
        self.events.append(d)
        self._record("event", {k: d.get(f) for k, f in _EVENT_RECORD.items()})

    # ------------------------------------------------------------------ views
    def snapshot(self) -> dict:
        """Everything the monitor knows, JSON-serializable (times and rates on the monitor's clock)."""
        now = self.seconds()
        stamp_now = self.get_clock().now().nanoseconds * 1e-9   # the states' rates are on their stamps
        cs = self.cspace or {}
        return {
            "t": round(self.now(), 3),
            # What t, the rates and the stamp are in: "simulated" (use_sim_time, /clock) or "wall".
            "clock": "simulated" if self.simulated() else "wall",
            # The monitor's ROS clock now (s): the simulated time on simulated time, else the system clock.
            "stamp": round(self.get_clock().now().nanoseconds * 1e-9, 3),
            "agvs": {i: {"edge": s[0], "position": s[1], "velocity": s[2],
                         "rate_hz": round(self.rates[i].hz(stamp_now), 2),
                         "status": (self.status[i] or {}).get(_STATE),
                         "refused": (self.status[i] or {}).get(_REFUSED, 0)}
                     if s is not None else None for i, s in self.states.items()},
            "cspace": self.cspace,
            "cspace_rate_hz": round(self.cspace_rate.hz(now), 2),
            "separation": cs.get(_SEPARATION),
            "min_separation_seen": self.min_separation_seen(),
            "stop": cs.get(_STOP),
            "supervisor_stops": cs.get(_STOPS, 0),
            "vehicle_stops": dict(self.vehicle_stops),
            "vehicle_stop_kinds": dict(self.vehicle_stop_kinds),
            "events": len(self.events),
            "malformed_messages": dict(self.malformed),
            "word": "".join(e.get("symbol", "") for e in self.events[-12:]),
        }

    def min_separation_seen(self):
        """Smallest separation seen: on the state topics here, or by the supervisor (every step)."""
        seen = [self.min_separation]
        sup = (self.cspace or {}).get(_SEEN)
        if sup is not None:
            seen.append(float(sup))
        m = min(seen)
        return None if math.isinf(m) else m

    def ready(self) -> bool:
        """True once a configuration-space state and every vehicle's state and status have arrived
        (the status comes on its own topic, maybe after the states: a snapshot has both)."""
        return (self.cspace is not None and all(s is not None for s in self.states.values())
                and all(d is not None for d in self.status.values()))

    def render(self, width: int = 30) -> str:
        """The terminal view (plain text)."""
        snap = self.snapshot()
        cs = snap["cspace"] or {}
        sim = " simulated" if snap["clock"] == "simulated" else ""
        lines = [f"agv_graph_control monitor   t={snap['t']:.1f}{sim} s   mode={cs.get('mode', '?')}"]
        marks = {}
        for i, s in self.states.items():
            if s is not None:
                marks.setdefault(s[0], []).append((s[1], i))
        for name, e in self.graph.edges.items():
            if len(self.graph.edges) > 8 and name not in marks:
                continue
            bar = ["-"] * width
            for pos, i in marks.get(name, []):
                bar[min(width - 1, max(0, int(pos / e.length * (width - 1) + 0.5)))] = i[0]
            lines.append(f"  {name:>5} {e.tail:>4} |{''.join(bar)}| {e.head}")
        for i, a in snap["agvs"].items():
            if a is None:
                lines.append(f"  {i}: no state yet")
            else:
                lines.append(f"  {i}: {a['edge']}:{a['position']:.3f}  v={a['velocity']:+.3f}  "
                             f"{a['rate_hz']:.0f} Hz  {a['status'] or '?'}  refused={a['refused']}")
        fmt = lambda v, p=3: "-" if v is None else f"{v:.{p}f}"  # noqa: E731
        lines.append(f"  cell {cs.get('cell', '-')}  r={fmt(cs.get('r'))}  theta={fmt(cs.get('theta'))}  "
                     f"Phi={fmt(cs.get('Phi'))}  separation={fmt(cs.get('separation'))} "
                     f"(min {fmt(snap['min_separation_seen'])})  symbol {cs.get('symbol') or '-'}")
        lines.append(f"  stop: {snap['stop'] or 'none'}   protective stops: {snap['supervisor_stops']}"
                     f"   cspace {snap['cspace_rate_hz']:.0f} Hz")
        lines.append(f"  events: {snap['events']}   last: {snap['word'] or '-'}")
        return "\n".join(lines)


def run(args, ros_args=None) -> int:
    """Run the monitor with parsed ``args``; returns the exit code."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.parameter import Parameter

    if args.refresh <= 0 or (args.timeout is not None and args.timeout <= 0):
        print("--refresh and --timeout must be positive numbers of seconds", file=sys.stderr)
        return 2
    ids = [s.strip() for s in args.agv_ids.split(",") if s.strip()]
    try:
        for i in ids:
            topics.check_agv_id(i)
    except ValueError as exc:
        print(f"--agv-ids: {exc}", file=sys.stderr)
        return 2
    from agv_graph_control.nodes.run_config import ConfigError, check_namespace

    try:
        namespace = check_namespace(getattr(args, "namespace", None))
    except ConfigError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    recorder = None
    if args.record:
        from agv_graph_control.recording import RunRecorder

        recorder = RunRecorder(args.record, {"source": "agv monitor", "agv_ids": ids, "graph": args.graph})
    context = rclpy.Context()
    try:
        rclpy.init(args=ros_args, context=context)
    except Exception as exc:  # malformed --ros-args
        print(f"monitor: cannot start: {exc}", file=sys.stderr)
        return 2
    node = None
    executor = SingleThreadedExecutor(context=context)
    code = 0
    overrides = [Parameter("agv_ids", value=ids), Parameter("graph", value=args.graph)]
    if getattr(args, "use_sim_time", None) is not None:  # else the ROS arguments' (-p use_sim_time:=true)
        overrides.append(Parameter("use_sim_time", value=bool(args.use_sim_time)))
    tty = sys.stdout.isatty() and not args.json

    def draw():
        if args.json:
            print(json.dumps(node.snapshot()), flush=True)
        elif tty:
            print("\x1b[H\x1b[2J" + node.render(), flush=True)
        else:
            print(node.render() + "\n", flush=True)

    try:
        node = MonitorNode(recorder=recorder, context=context, parameter_overrides=overrides,
                           **({"namespace": namespace} if namespace else {}))
        executor.add_node(node)
        # On simulated time --duration counts simulated seconds from the first /clock (node.now()'s
        # origin); the refresh and the --once and --timeout waits stay on the wall clock.
        sim = node.simulated()
        clock_warned = False
        start = time.monotonic()
        next_draw = start
        ready_at = None
        while context.ok():
            executor.spin_once(timeout_sec=0.02)
            now = time.monotonic()
            if sim and not clock_warned and node.seconds() <= 0.0 and now - start > (args.timeout or 10.0):
                clock_warned = True
                why = (f"monitor: use_sim_time is on and no /clock was heard within {args.timeout or 10.0:g} s: is "
                       "the system's clock running on the ROS_DOMAIN_ID this shell uses (a run config's "
                       "clock section, a fleet's fleet.real_time_factor)? Without a /clock, drop --use-sim-time")
                print(why, file=sys.stderr, flush=True)
                if args.duration is not None and not args.once:
                    code = 1
                    break
            if args.once:
                # One second after everything was heard, so that the rates mean something.
                if node.ready() and ready_at is None:
                    ready_at = now
                if ready_at is not None and (now - ready_at >= 1.0 or now - start > args.timeout):
                    print(json.dumps(node.snapshot()) if args.json else node.render(), flush=True)
                    break
                if now - start > args.timeout:
                    missing = ([topics.CSPACE] if node.cspace is None else []) + [
                        topics.state_topic(i) for i, s in node.states.items() if s is None]
                    heard_any = node.cspace is not None or any(s is not None for s in node.states.values())
                    hint = ("is the system running on the ROS_DOMAIN_ID this shell uses?" if not heard_any else
                            "the rest was heard: are these the system's AGV ids (--agv-ids) and is that node running?")
                    print(f"monitor: nothing heard on {', '.join(missing)} within {args.timeout:g} s ({hint})",
                          file=sys.stderr)
                    code = 1
                    break
                continue
            if args.duration is not None and (node.now() if sim else now - start) >= args.duration:
                draw()  # the view at the end of the duration
                break
            if now >= next_draw:
                next_draw = now + 1.0 / args.refresh
                draw()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:
        print(f"monitor: {exc}", file=sys.stderr)
        code = 2
    finally:
        shutdown(node, executor, context)
        if recorder is not None:
            recorder.close()
    return code


DESCRIPTION = "monitor: live terminal view of the AGV system (agv_graph_control); see docs/ros.md."


def main(args=None) -> int:
    """Entry point of the ``monitor`` executable (ROS arguments after --ros-args)."""
    from agv_graph_control.nodes.common import plain_args

    argv = list(sys.argv if args is None else args)
    parser = argparse.ArgumentParser(prog="monitor", description=DESCRIPTION)
    add_arguments(parser)
    plain = plain_args(argv)
    if plain is None:
        return 2
    ns = parser.parse_args(plain)
    return run(ns, ros_args=argv)


if __name__ == "__main__":
    sys.exit(main())
