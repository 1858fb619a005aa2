"""The fault campaign: every mode under every fault of `agv_graph_control.faults.FAULTS`, measured.

One run per cell: ``agv run`` starts the system (vehicles and supervisor, remapped through a
`fault_relay` process started here), this process watches the vehicles' own stamped
states (``/agv/<id>/state_raw``, before the relay: the true positions), the supervisor's
stops, the vehicles' statuses and the docking events, applies the fault once the system
docks, and summarizes the run (`agv_graph_control.faults.run_metrics`). ``agv bench
faults`` and ``make faults`` call `run_campaign`; `write_report` writes docs/reliability.md.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sensor_msgs.msg import JointState
from std_msgs.msg import String

from agv_graph_control import faults as fm
from agv_graph_control.nodes import topics
from agv_graph_control.nodes.common import QOS

#: Modes of the campaign: the supervisor parameters of each (as in the bundled demo configs).
MODES = {
    "circulating": {"mode": "circulating", "state_timeout": 0.3, "min_separation": 0.1},
    "pattern": {"mode": "pattern", "goal": "(x1)(y2)(x3y2)", "dwell": 0.5, "state_timeout": 0.3,
                "min_separation": 0.05},
    "blocking_zones": {"mode": "blocking_zones", "goal": "(x1)(y2)(x3y2)", "dwell": 0.5,
                       "state_timeout": 0.3, "min_separation": 0.05, "junction_radius": 0.1},
}
STARTS = {"circulating": (("e1", 0.2), ("e1", 0.6))}
DEFAULT_STARTS = (("e1", 0.3), ("e2", 0.4))
#: Seconds of running before the fault, and of the measurement window from its start.
WARMUP = 2.0
WINDOW = 12.0
#: A vehicle silent this long (s) counts as stopped at its last state.
SILENT = 0.5
AGV_IDS = ("x", "y")


def cell_config(mode: str) -> str:
    """The run config of one mode (a ROS params file)."""
    sup = {"agv_ids": list(AGV_IDS), **MODES[mode]}
    # min_separation for every node: the supervisor's, and the vehicles' own protective stop
    lines = ["/**:", "  ros__parameters:", "    graph: 'Y'", "    max_speed: 1.0", "    rate_hz: 50.0",
             f"    min_separation: {MODES[mode]['min_separation']}"]
    for agv, (edge, pos) in zip(AGV_IDS, STARTS.get(mode, DEFAULT_STARTS)):
        lines += [f"vehicle_{agv}:", "  ros__parameters:", f"    agv_id: '{agv}'",
                  f"    initial_edge: {edge}", f"    initial_position: {pos}", "    command_timeout: 0.5"]
    lines += ["supervisor:", "  ros__parameters:"] + [f"    {k}: {json.dumps(v)}" for k, v in sup.items()]
    return "\n".join(lines) + "\n"


def remap_args() -> list:
    """``agv run --remap`` rules that put the relay between the supervisor and the vehicles."""
    out = []
    for agv in AGV_IDS:
        out += ["--remap", f"supervisor:{topics.command_topic(agv)}:={topics.command_topic(agv)}_raw",
                "--remap", f"vehicle_{agv}:{topics.state_topic(agv)}:={topics.state_topic(agv)}_raw"]
    return out


def _children(pid: int) -> dict:
    """Node name -> pid of the live children of ``pid`` (from /proc)."""
    out = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                st = f.read().rsplit(")", 1)[1].split()
            with open(f"/proc/{entry}/cmdline", "rb") as f:
                cmd = f.read().split(b"\0")
        except OSError:
            continue
        if int(st[1]) != pid or st[0] == "Z":
            continue
        for arg in cmd:
            if arg.startswith(b"__node:="):
                out[arg[len(b"__node:="):].decode()] = int(entry)
    return out


def _signal(pid, sig) -> None:
    if pid:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, sig)


class _Watch:
    """The campaign's probe: an rclpy node in its own Context that records what the run does."""

    def __init__(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context)
        self.node = rclpy.create_node("fault_campaign", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.offset = time.time() - time.monotonic()     # stamps (system clock) -> monotonic
        self.states = {i: [] for i in AGV_IDS}
        self.last_state = {i: None for i in AGV_IDS}     # (receipt, edge, position, velocity)
        self.events, self.stops, self.malformed = [], [], 0
        self._sup_stops = None
        self._veh_state = {i: None for i in AGV_IDS}
        for i in AGV_IDS:
            self.node.create_subscription(JointState, topics.state_topic(i) + "_raw",
                                          lambda m, i=i: self.on_state(i, m), QOS["sensor"])
            self.node.create_subscription(String, topics.status_topic(i),
                                          lambda m, i=i: self.on_status(i, m), QOS["latched"])
        self.node.create_subscription(String, topics.CSPACE, self.on_cspace, QOS["latched"])
        self.node.create_subscription(String, topics.EVENTS, self.on_event, QOS["event"])
        self.fault_pub = self.node.create_publisher(String, "/agv/fault_relay/fault", QOS["latched"])
        self.cmd_pub = self.node.create_publisher(JointState, topics.command_topic("x"), QOS["command"])
        self.displace_pub = self.node.create_publisher(JointState, topics.displace_topic("x"), QOS["command"])

    def on_state(self, agv, msg) -> None:
        if len(msg.name) != 1 or len(msg.position) != 1:
            return
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9 - self.offset
        vel = float(msg.velocity[0]) if msg.velocity else 0.0
        self.states[agv].append((stamp, msg.name[0], float(msg.position[0]), vel))
        self.last_state[agv] = (time.monotonic(), msg.name[0], float(msg.position[0]), vel)

    def _json(self, msg):
        try:
            d = json.loads(msg.data)
        except (ValueError, RecursionError):
            d = None
        if not isinstance(d, dict):
            self.malformed += 1
            return None
        return d

    def on_status(self, agv, msg) -> None:
        d = self._json(msg)
        if d is None:
            return
        state = d.get("state")
        if state == "protective_stop" and self._veh_state[agv] != "protective_stop":
            self.stops.append(time.monotonic())
        self._veh_state[agv] = state

    def on_cspace(self, msg) -> None:
        d = self._json(msg)
        if d is None:
            return
        n = d.get("stops")
        if isinstance(n, int):
            if self._sup_stops is not None and n > self._sup_stops:
                self.stops.append(time.monotonic())
            self._sup_stops = n

    def on_event(self, msg) -> None:
        if self._json(msg) is not None:
            self.events.append(time.monotonic())

    def spin_for(self, seconds: float, action=None) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.001 if action else 0.01)
            if action:
                action()

    def spin_until(self, predicate, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)
            if predicate():
                return True
        return False

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


def _stopped_at(watch: _Watch, start: float, end: float) -> float | None:
    """When every AGV came to a lasting stop after ``start``: at rest or silent (its process
    gone) from then to ``end``; None if one still moves at the end (or never stopped)."""
    times = []
    for i in AGV_IDS:
        states = sorted(s for s in watch.states[i] if s[0] <= end)
        moving = [k for k, s in enumerate(states) if s[3] != 0.0 and s[0] >= start]
        if not states:
            return None
        if not moving:
            times.append(start)
            continue
        k = moving[-1]
        if k + 1 < len(states):
            times.append(states[k + 1][0])          # its first state at rest after the last motion
        elif end - states[k][0] > SILENT:
            times.append(states[k][0])              # silent since: the vehicle is gone
        else:
            return None
    return max(times)


def run_cell(mode: str, fault: fm.Fault, workdir: Path, log=print) -> dict:
    """Run one mode under one fault; return its metrics (`agv_graph_control.faults.run_metrics`)."""
    import numpy as np  # noqa: F401  (the graph needs it; imported here to fail early)

    from agv_graph_control.graph import load_graph

    graph = load_graph("Y")
    cfg = workdir / f"{mode}.yaml"
    cfg.write_text(cell_config(mode))
    logs = workdir / f"logs-{mode}-{fault.name}"
    procs = []
    watch = _Watch()
    relay = subprocess.Popen([sys.executable, "-m", "agv_graph_control.nodes.fault_relay", "--ros-args",
                              "-p", "agv_ids:=['x','y']"], stdout=subprocess.DEVNULL,
                             stderr=open(workdir / f"relay-{mode}-{fault.name}.log", "w"),
                             stdin=subprocess.DEVNULL, start_new_session=True)
    runner = subprocess.Popen([sys.executable, "-m", "agv_graph_control.cli.main", "run", str(cfg),
                               "--no-monitor", "--json", "--duration", "300", "--log-dir", str(logs),
                               *remap_args()],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                              start_new_session=True, text=True)
    kids = {}
    result = {"mode": mode, "fault": fault.name, "runs": 1,
              "min_separation": MODES[mode]["min_separation"], "error": None}
    try:
        if not watch.spin_until(lambda: len(watch.events) >= 1, 90.0):
            result["error"] = "no docking event within 90 s of the start"
            return result
        watch.spin_for(WARMUP)
        kids = _children(runner.pid)
        fault_start = time.monotonic()
        fault_end = fault_start + fault.duration
        flood = {"next_valid": fault_start, "next_nan": fault_start, "sent": 0}

        def flood_step():
            now = time.monotonic()
            if now >= fault_end:
                return
            last = watch.last_state["x"]
            other = watch.last_state["y"]
            if last is None or other is None:
                return
            if now >= flood["next_valid"]:
                flood["next_valid"] += 1.0 / 250.0
                m = JointState()
                m.header.stamp = watch.node.get_clock().now().to_msg()
                # towards v0 at full speed, then onto y's edge: a command that drives x into y
                m.name, m.velocity = [last[1], other[1]], [-1.0, 1.0]
                if last[1] == other[1]:
                    m.name, m.velocity = [last[1]], [1.0 if other[2] > last[2] else -1.0]
                watch.cmd_pub.publish(m)
                flood["sent"] += 1
            if now >= flood["next_nan"]:
                flood["next_nan"] += 1.0 / 1000.0
                m = JointState()
                m.name, m.velocity = [last[1]], [math.nan]
                watch.cmd_pub.publish(m)
                flood["sent"] += 1

        action = None
        if fault.kind == "busy":
            procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"], start_new_session=True)
                     for _ in range(fault.count)]
        elif fault.kind == "link":
            watch.fault_pub.publish(String(data=json.dumps(fault.link.__dict__)))
        elif fault.kind == "freeze":
            _signal(kids.get(fault.target), signal.SIGSTOP)
        elif fault.kind == "kill":
            _signal(runner.pid if fault.target == "runner" else kids.get(fault.target), signal.SIGKILL)
        elif fault.kind == "flood":
            action = flood_step
        elif fault.kind == "perturb":
            y = watch.last_state["y"]
            m = JointState()
            m.name, m.position = [y[1]], [y[2]]
            watch.displace_pub.publish(m)
        if fault.duration > 0:
            watch.spin_for(fault.duration, action)
        for p in procs:
            p.kill()
            p.wait()
        procs = []
        if fault.kind == "link":
            watch.fault_pub.publish(String(data="{}"))
        elif fault.kind == "freeze":
            _signal(kids.get(fault.target), signal.SIGCONT)
        run_end = fault_start + WINDOW
        watch.spin_for(max(0.0, run_end - time.monotonic()))
        seps = fm.true_separations(graph, watch.states, AGV_IDS)
        stopped = _stopped_at(watch, fault_start, run_end) if fault.kind != "none" else None
        # The perturbation itself puts x onto y: that episode is the fault's, not the system's.
        result.update(fm.run_metrics(seps, result["min_separation"], watch.events, watch.stops,
                                     fault_start, fault_end, run_end,
                                     motion=[] if stopped is None else [(stopped, 0.0)],
                                     imposed_until=fault_start + 0.5 if fault.kind == "perturb" else None))
        before = [d for t, d in seps if t < fault_start]
        result["least_separation_before"] = None if not before else round(min(before), 4)
        if fault.kind == "flood":
            result["flood_messages"] = flood["sent"]
    finally:
        for p in procs:
            p.kill()
            p.wait()
        for pid in _children(runner.pid).values():
            _signal(pid, signal.SIGCONT)
        if runner.poll() is None:
            runner.send_signal(signal.SIGINT)
        try:
            out, _ = runner.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            runner.kill()
            out, _ = runner.communicate()
        for pid in kids.values():  # what a runner killed by the fault left behind (none, if they end)
            if os.path.exists(f"/proc/{pid}") and pid not in _children(os.getpid()).values():
                with open(f"/proc/{pid}/stat") as f:
                    alive = f.read().rsplit(")", 1)[1].split()[0] != "Z"
                if alive:
                    result["left_running"] = result.get("left_running", 0) + 1
                    _signal(pid, signal.SIGKILL)
        relay.send_signal(signal.SIGINT)
        try:
            relay.wait(timeout=10)
        except subprocess.TimeoutExpired:
            relay.kill()
            relay.wait()
        watch.close()
    summary = next((json.loads(line) for line in (out or "").splitlines() if line.startswith("{")), None)
    result["runner_exit"] = runner.returncode
    result["runner_min_separation"] = None if summary is None else summary.get("min_separation")
    log(f"  {mode:>14} x {fault.name:<11} least separation {result.get('least_separation')}, "
        f"violations {result.get('violations')}, stops {result.get('protective_stops')}, "
        f"events after {result.get('events_after')}{'  ERROR ' + result['error'] if result['error'] else ''}")
    return result


def run_campaign(modes, faults, results_path: Path | None = None, log=print) -> list:
    """Run every mode x fault; merge into ``results_path`` (JSON) if given; return all rows."""
    rows = {}
    if results_path is not None and results_path.exists():
        for r in json.loads(results_path.read_text(encoding="utf-8")):
            rows[(r["mode"], r["fault"])] = r
    with tempfile.TemporaryDirectory(prefix="agv-faults-") as tmp:
        for mode in modes:
            for fault in faults:
                row = run_cell(mode, fault, Path(tmp), log)
                row["measured_at"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
                rows[(mode, fault.name)] = row
                if results_path is not None:
                    _save(rows, results_path)
    _loss(rows)
    if results_path is not None:
        _save(rows, results_path)
    return list(rows.values())


def _loss(rows: dict) -> None:
    for (mode, _), r in rows.items():
        ref = rows.get((mode, "none"))
        r["throughput_loss"] = (fm.throughput_loss(r.get("event_rate", 0.0), ref.get("event_rate"))
                                if ref and not r.get("error") else None)


def _save(rows: dict, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    order = {m: k for k, m in enumerate(MODES)}
    forder = {f: k for k, f in enumerate(fm.FAULTS_BY_NAME)}
    data = sorted(rows.values(), key=lambda r: (order.get(r["mode"], 99), forder.get(r["fault"], 99)))
    path.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
