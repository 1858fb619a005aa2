"""Safety of the ROS system whatever the timing (issue 10).

Movement authorities and the vehicles' own protective stop over ROS: a spoofed command
flood with no supervisor, a displacement onto the other AGV, a flood of NaN commands,
the time-tuned pattern at 200 Hz on a machine made busy by the test itself; and the
supervisor's and vehicle's checks of states, state files and log throttling. Waits are
for events, with deadlines; every process is ended by its PID.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from agv_graph_control.control.stamped_state import SeparationWatch, StampedState
from agv_graph_control.graph import load_graph

pytestmark = pytest.mark.timeout(300)

Y = load_graph("Y")


# ---------------------------------------------------------------------- in-process checks
@pytest.fixture
def ctx(ros_env):
    rclpy = pytest.importorskip("rclpy")
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    nodes = []
    try:
        yield context, nodes
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=context)


def _node(ctx, cls_name, **params):
    import importlib

    from rclpy.parameter import Parameter

    module = "vehicle" if cls_name == "VehicleNode" else "supervisor"
    cls = getattr(importlib.import_module(f"agv_graph_control.nodes.{module}"), cls_name)
    context, nodes = ctx
    node = cls(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    nodes.append(node)
    return node


def _state_msg(node, edge, position, velocity=0.0, stamp=None):
    from sensor_msgs.msg import JointState

    msg = JointState(name=[edge], position=[position], velocity=[velocity], effort=[0.0])
    s = (node.get_clock().now().nanoseconds * 1e-9) if stamp is None else stamp
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(s * 1e9), 1_000_000_000)
    return msg


@pytest.mark.parametrize("position", [5.0, -3.0, 1e300])
def test_supervisor_refuses_a_state_off_its_edge(ctx, position):
    sup = _node(ctx, "SupervisorNode")
    sup.on_state("x", _state_msg(sup, "e1", position))
    sup.on_recorded_state("x", _state_msg(sup, "e1", position))   # its judge's subscription
    assert sup.latest["x"] is None and sup.refused_states == 1 and not sup.watch.history["x"]
    now = sup.clock()
    for i, e in (("x", "e1"), ("y", "e2")):
        sup.on_state(i, _state_msg(sup, e, 0.5, stamp=now))
        sup.on_recorded_state(i, _state_msg(sup, e, 0.5, stamp=now))
    assert sup.latest["x"][0].position == 0.5 and sup.min_sep_seen == pytest.approx(1.0)


def test_supervisor_ignores_a_reordered_state(ctx):
    sup = _node(ctx, "SupervisorNode")
    now = sup.clock()
    sup.on_state("x", _state_msg(sup, "e1", 0.5, stamp=now))
    sup.on_state("x", _state_msg(sup, "e1", 0.4, stamp=now - 0.1))
    assert sup.latest["x"][0].position == 0.5 and sup.outdated_states == 1


class _Logger:
    def __init__(self):
        self.calls = []

    def _log(self, level, msg, **kw):
        self.calls.append((level, msg, kw.get("throttle_duration_sec")))

    def info(self, msg, **kw):
        self._log("info", msg, **kw)

    def warning(self, msg, **kw):
        self._log("warning", msg, **kw)

    def error(self, msg, **kw):
        self._log("error", msg, **kw)


def test_separation_stop_logs_its_reason_once_then_throttles(ctx):
    sup = _node(ctx, "SupervisorNode")
    log = _Logger()
    sup.get_logger = lambda: log
    sup.on_state("x", _state_msg(sup, "e1", 0.5))
    for k in range(50):  # y creeps: the separation, and so the reason's text, changes every step
        sup.on_state("y", _state_msg(sup, "e1", 0.52 + 1e-4 * k))
    stops = [c for c in log.calls if c[0] == "warning" and "protective stop" in c[1]]
    assert stops and "below min_separation" in stops[0][1]
    assert sum(1 for c in stops if c[2] is None) == 1, stops[:3]
    assert sup.stops == 1


def test_vehicle_refuses_a_foreign_state_file(ros_env, tmp_path):
    path = tmp_path / "x.json"
    path.write_text(json.dumps({"agv_id": "y", "edge": "e1", "position": 0.3}))
    res = subprocess.run([sys.executable, "-m", "agv_graph_control.nodes.vehicle", "--ros-args",
                          "-p", "agv_id:=x", "-p", f"state_file:={path}"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stderr
    assert f"state file {path} belongs to AGV 'y', not to 'x'" in res.stderr


def test_two_vehicles_refuse_one_state_file(ctx, tmp_path):
    path = str(tmp_path / "s.json")
    first = _node(ctx, "VehicleNode", agv_id="x", state_file=path)
    with pytest.raises(ValueError, match=r"state_file .*s.json is in use by vehicle x \(pid \d+\): give each "
                                         r"vehicle its own state_file"):
        _node(ctx, "VehicleNode", agv_id="y", state_file=path)
    first.close()
    _node(ctx, "VehicleNode", agv_id="x", state_file=path)  # free again once the first has closed


def test_vehicle_stops_for_a_peer_ahead_but_not_for_one_moving_away(ctx):
    from agv_graph_control.control.movement_authority import MovementAuthority, Segment

    veh = _node(ctx, "VehicleNode", agv_id="x", initial_edge="e1", initial_position=0.3)
    now = veh.clock()
    veh.kin.offer(MovementAuthority((Segment("e1", 0.3, 1.0),), now, 5.0), [1.0], now, veh.deceleration)
    veh.kin.velocity = veh.kin.route_speed = 1.0
    # Following at 0.1, the peer as fast: never closer than 0.1 while braking.
    veh.peer_states = {"y": StampedState("y", "e1", 0.4, 1.0, now)}
    assert veh.peer_hazard(now, 0.02, True) is None
    # The same peer standing: braking from 1 takes 1/16, the separation would fall under 0.05.
    veh.peer_states = {"y": StampedState("y", "e1", 0.4, 0.0, now)}
    assert "peer y too close" in veh.peer_hazard(now, 0.02, True)


def test_the_vehicle_status_names_its_stop_kind(ctx):
    from agv_graph_control.control.movement_authority import MovementAuthority, Segment
    from agv_graph_control.control.stops import VehicleStop

    veh = _node(ctx, "VehicleNode", agv_id="x", initial_edge="e1", initial_position=0.3)
    assert veh.status()["state"] == "waiting" and veh.status()["stop_kind"] is None
    now = veh.clock()
    veh.kin.offer(MovementAuthority((Segment("e1", 0.3, 1.0),), now, 5.0), [1.0], now, veh.deceleration)
    veh._last_cmd = time.monotonic()
    veh.peer_states = {"y": StampedState("y", "e1", 0.32, 0.0, now)}
    veh.tick()
    st = veh.status()
    assert (st["state"], st["stop_kind"]) == ("protective_stop", "peer") and "peer y too close" in st["reason"]
    assert veh.stop_kind is VehicleStop.PEER
    veh.peer_states = {}
    veh.tick()
    assert (veh.status()["state"], veh.status()["stop_kind"]) == ("moving", None)
    veh.halt("runner lost")
    veh.tick()
    st = veh.status()
    assert (st["state"], st["stop_kind"]) == ("protective_stop", "halt") and st["reason"].startswith("runner lost")
    # Far enough ahead: no stop.
    veh.peer_states = {"y": StampedState("y", "e1", 0.45, 0.0, now)}
    assert veh.peer_hazard(now, 0.02, True) is None
    # Too close already, but moving away from it: allowed.
    veh.peer_states = {"y": StampedState("y", "e1", 0.28, 0.0, now)}
    assert veh.peer_hazard(now, 0.02, True) is None


def test_a_vehicle_held_at_rest_by_its_authority_says_waiting_not_moving(ctx):
    """A fleet AGV docked for minutes under an authority of speed 0 (or with its limit where it
    stands) said ``moving`` (helper D, session 20). After `HELD_AFTER` at rest it says
    ``waiting``, with the reason; a new authority that moves it says ``moving`` at once."""
    from agv_graph_control.control.movement_authority import MovementAuthority, Segment
    from agv_graph_control.control.stops import HELD_AFTER

    veh = _node(ctx, "VehicleNode", agv_id="x", initial_edge="e1", initial_position=0.3)

    def offer(segment, speed):
        now = veh.clock()
        assert veh.kin.offer(MovementAuthority((segment,), now, 30.0), [speed], now, veh.deceleration) is None
        veh._last_cmd = time.monotonic()

    def tick_for(seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            veh._last_cmd = time.monotonic()
            veh.tick()
            time.sleep(0.01)
        return veh.status()

    # Speed 0 on a route ahead; a standstill route; the limit reached.
    for segment, speed in ((Segment("e1", 0.3, 1.0), 0.0), (Segment("e1", 0.3, 0.3), 0.0),
                           (Segment("e1", 0.1, 0.3), 1.0)):
        offer(segment, speed)
        veh.tick()
        assert veh.status()["state"] == "moving"   # not yet HELD_AFTER at rest
        st = tick_for(HELD_AFTER + 0.2)
        assert (st["state"], st["stop_kind"]) == ("waiting", None), st
        assert st["reason"] == "held at rest by its movement authority at e1:0.3", st
        assert veh.kin.position == 0.3
        offer(Segment("e1", 0.3, 1.0), 0.5)
        veh.tick()
        assert (veh.status()["state"], veh.status()["reason"]) == ("moving", None)
        tick_for(0.1)
        assert veh.kin.position > 0.3 and veh.status()["state"] == "moving"
        veh.kin.position, veh.kin.velocity, veh.kin.route_speed = 0.3, 0.0, 0.0   # back, at rest


def test_monitor_judges_separation_at_the_states_stamps(ctx):
    from agv_graph_control.nodes.monitor import MonitorNode

    context, nodes = ctx
    mon = MonitorNode(context=context)
    nodes.append(mon)
    t = 1000.0
    for k in range(5):  # x towards v0: e1:0.5 at t ... e1:0.1 at t + 0.4
        mon.on_state("x", _state_msg(mon, "e1", 0.5 - 0.1 * k, -1.0, stamp=t + 0.1 * k))
    # y's state stamped t + 0.05 arrives late: x was at 0.45 then, not at 0.1 (latest states: 0.4).
    mon.on_state("y", _state_msg(mon, "e2", 0.3, 0.0, stamp=t + 0.05))
    assert mon.min_separation == pytest.approx(0.75)
    mon.on_state("x", _state_msg(mon, "e9", 0.3, stamp=t + 0.5))  # off the graph: refused
    assert mon.states["x"][:2] == ("e1", pytest.approx(0.1))


# ---------------------------------------------------------------------- over ROS
def _listen(probe, ids=("x", "y")):
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    for i in ids:
        probe.subscribe(JointState, f"/agv/{i}/state", "sensor")
        probe.subscribe(String, f"/agv/{i}/status", "latched")
    probe.subscribe(String, "/agv/events", "event")
    probe.subscribe(String, "/agv/cspace", "latched")


def _stamped(probe, ids=("x", "y")):
    """Every state the probe heard, as StampedState, in stamp order."""
    from agv_graph_control.nodes.common import stamp_seconds

    out = [StampedState(i, m.name[0], m.position[0], m.velocity[0], stamp_seconds(m.header.stamp))
           for i in ids for _, m in probe.get(f"/agv/{i}/state")]
    return sorted(out, key=lambda s: s.stamp)


def _least_separation(probe, ids=("x", "y")) -> float:
    watch = SeparationWatch(Y)
    for s in _stamped(probe, ids):
        watch.add(s)
    return watch.least


def _status(probe, who):
    got = probe.json(f"/agv/{who}/status")
    return got[-1] if got else {}


def _latest(probe, who):
    msgs = probe.get(f"/agv/{who}/state")
    return msgs[-1][1] if msgs else None


def _vehicles(processes, starts, **extra):
    for i, (edge, pos) in starts.items():
        processes.node("vehicle", f"vehicle_{i}", {"agv_id": i, "initial_edge": edge, "initial_position": pos,
                                                    "rate_hz": 50.0, **extra})


def test_spoofed_command_flood_cannot_drive_one_agv_into_another(ros_probe, processes):
    """No supervisor; valid commands with a forged authority drive x at y at 250 Hz."""
    from sensor_msgs.msg import JointState

    probe = ros_probe
    _listen(probe)
    _vehicles(processes, {"x": ("e1", 0.3), "y": ("e1", 0.6)}, command_timeout=1.0)
    probe.wait_for(lambda: "y" in _status(probe, "x").get("peers", []) and _latest(probe, "y")
                   and _latest(probe, "x"), 60.0, "x to discover y (and both states at the probe)")
    pub = probe.publisher(JointState, "/agv/x/cmd", "command")
    probe.wait_for(lambda: pub.get_subscription_count() >= 1, 30.0, "x's command subscription")

    def stopped_for_y():
        return [s for s in probe.json("/agv/x/status")
                if s["state"] == "protective_stop" and "peer y too close" in s["reason"]]

    # At least 4 s and 1000 commands, and on until x has stopped for y (a deadline, not a fixed
    # window: on a busy machine fewer commands go out per second).
    start = time.monotonic()
    sent = 0
    while time.monotonic() - start < 4.0 or sent < 1000 or not stopped_for_y():
        assert time.monotonic() - start < 90.0, f"{sent} spoofed commands in 90 s; x's status {_status(probe, 'x')}"
        st = _latest(probe, "x")
        msg = JointState(name=["e1"], velocity=[1.0], position=[st.position[0], 1.0], effort=[5.0])
        msg.header.stamp = st.header.stamp
        pub.publish(msg)
        sent += 1
        time.sleep(0.004)
    # The stop came on x's status; its states are another topic, maybe later: wait for them.
    probe.wait_for(lambda: max(m.position[0] for _, m in probe.get("/agv/x/state")) > 0.45, 30.0,
                   "x's states showing that the spoofed commands moved it past 0.45")
    least = _least_separation(probe)
    assert least >= 0.05 - 1e-9, least
    stops = [s for s in probe.json("/agv/x/status") if s["state"] == "protective_stop"]
    assert stops and "peer y too close" in stops[0]["reason"], stops[:1]


def _system(processes, starts=None, **sup):
    starts = starts or {"x": ("e1", 0.2), "y": ("e1", 0.6)}
    _vehicles(processes, starts, command_timeout=0.5)
    processes.node("supervisor", "supervisor", {"mode": "circulating", "agv_ids": ["x", "y"],
                                                "state_timeout": 0.5, "min_separation": 0.05, **sup})


def test_displacement_onto_the_other_agv_recovers_by_itself(ros_probe, processes):
    from sensor_msgs.msg import JointState

    probe = ros_probe
    _listen(probe)
    _system(processes)
    probe.wait_for(lambda: len(probe.get("/agv/events")) >= 2, 90.0, "two docking events")
    pub = probe.publisher(JointState, "/agv/x/displace", "command")
    probe.wait_for(lambda: pub.get_subscription_count() >= 1, 30.0, "x's displacement subscription")
    # Onto y while it is docked (standing): x lands exactly on it, at the end of a dead end.
    # On a busy machine y may have left before the displacement arrives (then nothing is in
    # conflict): try again at y's next dock, until the supervisor has had to stop.
    # The recovery may be over before the probe reads its reason (a latched topic keeps the
    # last message): the stop count says that it happened.
    # /agv/cspace and y's states are topics of their own, maybe later than the events: wait.
    stops = probe.wait_for(lambda: probe.json("/agv/cspace"), 30.0, "a cspace state")[-1]["stops"]

    def y_docked():
        y = _latest(probe, "y")
        return y is not None and y.velocity[0] == 0.0 and y.position[0] > 0.99 and y

    for attempt in range(6):
        y = probe.wait_for(y_docked, 30.0, "y docked")
        pub.publish(JointState(name=[y.name[0]], position=[y.position[0]]))
        push_stamp = probe.get_clock().now().nanoseconds * 1e-9
        try:
            probe.wait_for(lambda: probe.json("/agv/cspace")[-1]["stops"] > stops, 5.0,
                           "the supervisor's recovery")
            break
        except TimeoutError:
            if attempt == 5:
                raise
    n = len(probe.get("/agv/events"))
    probe.wait_for(lambda: probe.json("/agv/cspace")[-1].get("stop") is None, 30.0,
                   "the end of the recovery (no one moved a vehicle)")
    probe.wait_for(lambda: len(probe.get("/agv/events")) >= n + 2, 90.0, "docking again")
    # Once apart, they were never brought back under min_separation. "Apart" counts from the
    # displacement's landing (the first separation under min_separation after the push), not from
    # the push: on a busy machine the displacement may reach x later than push + 0.5 s.
    watch = SeparationWatch(Y)
    judged = [(s, watch.add(s)) for s in _stamped(probe)]
    after = [(s, d) for s, d in judged if s.stamp > push_stamp]
    landed = next((s.stamp for s, d in after if d < 0.05), push_stamp)
    apart = False
    for s, d in after:
        if s.stamp > landed + 0.5 and d >= 0.05:
            apart = True
        if apart:
            assert d >= 0.05 - 1e-9 or math.isinf(d), (s, d)
    assert apart


def test_nan_command_flood_does_not_push_out_the_supervisors_commands(ros_probe, processes):
    from sensor_msgs.msg import JointState

    probe = ros_probe
    _listen(probe)
    _system(processes)
    probe.wait_for(lambda: len(probe.get("/agv/events")) >= 1, 90.0, "a docking event")
    pub = probe.publisher(JointState, "/agv/x/cmd", "command")
    probe.wait_for(lambda: pub.get_subscription_count() >= 1, 30.0, "x's command subscription")
    # The rates below start from a status of each vehicle received before the flood.
    probe.wait_for(lambda: all(probe.get(f"/agv/{i}/status") for i in "xy"), 30.0, "both vehicles' statuses")
    n_events = len(probe.get("/agv/events"))
    stop = threading.Event()
    sent = [0]

    def flood():
        msg = JointState(name=["e1"], velocity=[math.nan], position=[0.0, 1.0], effort=[0.5])
        while not stop.is_set():
            for _ in range(10):
                pub.publish(msg)
                sent[0] += 1
            time.sleep(0.01)

    t = threading.Thread(target=flood, daemon=True)
    t0 = time.monotonic()
    t.start()
    try:
        probe.wait_for(lambda: len(probe.get("/agv/events")) >= n_events + 2, 90.0, "docking during the flood")
        # Flood on for at least 2000 commands in all and one more status period (a count, not a
        # rate: on a busy machine fewer go out per second; the rate is printed).
        t_dock = time.monotonic()
        probe.wait_for(lambda: sent[0] >= 2000 and time.monotonic() - t_dock >= 1.0, 60.0,
                       "2000 flood commands")
    finally:
        stop.set()
        t.join(timeout=5.0)
    t1 = time.monotonic()
    print(f"\nflood of {sent[0]} NaN commands in {t1 - t0:.1f} s ({sent[0] / (t1 - t0):.0f}/s)")
    # Statuses come at 1 Hz: wait for one after the flood, then compare the rates of taken commands.
    for i in "xy":
        probe.wait_for(lambda i=i: any(t > t1 for t, _ in probe.get(f"/agv/{i}/status")), 30.0, f"{i}'s status")

    def rate(i):
        got = [(t, json.loads(m.data)) for t, m in probe.get(f"/agv/{i}/status")]
        a = max((r for r in got if r[0] <= t0), key=lambda r: r[0])
        b = min((r for r in got if r[0] > t1), key=lambda r: r[0])
        return (b[1]["commands"] - a[1]["commands"]) / (b[0] - a[0]), b[1]["refused"] - a[1]["refused"]

    (rx, refused_x), (ry, _) = rate("x"), rate("y")
    print(f"commands taken per second: x (flooded) {rx:.1f}, y {ry:.1f}; refused by x {refused_x}")
    assert refused_x > 100, refused_x
    # x, flooded, takes about as many of the supervisor's commands as y, which is not (pushed
    # out of a queue they would be a small fraction; a busy machine starves x, which handles
    # the flood, somewhat more than y).
    assert rx >= 0.5 * ry > 0, (rx, ry)
    assert _least_separation(probe) >= 0.05 - 1e-9


def _travelled(recording) -> dict:
    """Each AGV's distance along its edges in a recording."""
    out = {}
    for i, series in recording.vehicle_series().items():
        out[i] = sum(abs(b - a) for a, b, ea, eb in zip(series["position"][:-1], series["position"][1:],
                                                        series["edge"][:-1], series["edge"][1:]) if ea == eb)
    return out


def _travelled_so_far(path) -> dict:
    """`_travelled` of the complete lines of a recording still being written."""
    from agv_graph_control.recording import read_recording_so_far

    rec = read_recording_so_far(path)
    return {} if rec is None else _travelled(rec)


def test_time_tuned_pattern_at_200_hz_keeps_separation_on_a_busy_machine(ros_env, processes, tmp_path):
    """The issue's first case: (x1)(y1), time_optimal, pattern_separation 0.1, min_separation 0.05, 200 Hz."""
    from agv_graph_control.baselines.ros_period import params_file
    from agv_graph_control.recording import read_recording

    cfg = tmp_path / "pattern.yaml"
    cfg.write_text(params_file("(x1)(y1)", 0.5, 1.0, 200.0, 0.05,
                               extra={"tuning": "time_optimal", "pattern_separation": 0.1}))
    rec = tmp_path / "run.jsonl"
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        # At least 25 s of the pattern, and on until both AGVs have travelled (--duration is only a
        # deadline: a busy machine may spend much of a fixed duration starting the nodes).
        runner = processes.start([sys.executable, "-m", "agv_graph_control.cli.main", "run", str(cfg),
                                  "--duration", "170", "--record", str(rec), "--no-monitor", "--json",
                                  "--log-dir", str(tmp_path / "logs")], "agv_run")
        start = time.monotonic()
        seen = {}
        while runner.poll() is None:
            if time.monotonic() - start >= 25.0:
                seen = _travelled_so_far(rec)
                if len(seen) == 2 and min(seen.values()) > 0.5:
                    break
            assert time.monotonic() - start < 150.0, f"the AGVs travelled only {seen} in 150 s"
            time.sleep(1.0)  # polling (the recording grows by 400 states a second)
        code = processes.end(runner, signal.SIGINT, timeout=30.0)
    finally:
        for p in busy:
            p.kill()
            p.wait(timeout=10)
    out = processes.log(runner)
    assert code == 0, out[-4000:]
    summary = json.loads([line for line in out.splitlines() if line.startswith("{")][-1])
    least = read_recording(rec).least_separation(Y)
    assert least is not None and least >= 0.05 - 1e-9, least
    assert not summary["safety_violated"] and summary["min_separation"] >= 0.05 - 1e-9, summary
    # Not a standstill: both AGVs travelled (on a busy machine the pattern is slow, not stopped).
    for i, travelled in _travelled(read_recording(rec)).items():
        assert travelled > 0.5, (i, travelled)


def test_recovery_moves_one_agv_at_a_time_off_a_dead_end(ctx):
    sup = _node(ctx, "SupervisorNode")
    now = sup.clock()
    sup.on_state("x", _state_msg(sup, "e2", 1.0, stamp=now))
    sup.on_state("y", _state_msg(sup, "e2", 1.0, stamp=now))
    assert "moving the AGVs apart" in sup.stop_reason
    assert sup._separating_speed("x") < 0.0 and sup._separating_speed("y") == 0.0
