"""The fault campaign: every mode under every fault of `agv_graph_control.faults.FAULTS`, measured.

Each run of a cell: the runner (`agv_graph_control.nodes.runner`, as a process: what ``agv run``
runs) starts the system (vehicles and supervisor, remapped through a `fault_relay` process
started here), this process watches the vehicles' own stamped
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
from agv_graph_control.control.stamped_state import StateError
from agv_graph_control.nodes.common import QOS, state_from_message

#: Modes of the campaign: the supervisor parameters of each (as in the bundled demo configs).
MODES = {
    "circulating": {"mode": "circulating", "state_timeout": 0.3, "min_separation": 0.1},
    "pattern": {"mode": "pattern", "goal": "(x1)(y2)(x3y2)", "dwell": 0.5, "state_timeout": 0.3,
                "min_separation": 0.05},
    "blocking_zones": {"mode": "blocking_zones", "goal": "(x1)(y2)(x3y2)", "dwell": 0.5,
                       "state_timeout": 0.3, "min_separation": 0.05, "junction_radius": 0.1},
    "navigate": {"mode": "navigate", "goal": "x=e1:0.6,y=e3:0.3", "state_timeout": 0.3,
                 "min_separation": 0.05},
    "single": {"mode": "single", "goal": "spur_n,top,right,spur_e,b,a", "state_timeout": 0.3,
               "dock_tol": 0.001},
}
#: What each mode is, and what counts as its events (for docs/reliability.md).
MODE_TEXT = {
    "circulating": ("two AGVs on the Y-graph, the circulating flow", "docking events"),
    "pattern": ("two AGVs on the Y-graph, the word (x1)(y2)(x3y2) by chord switching, dwell 0.5",
                "docking events"),
    "blocking_zones": ("two AGVs on the Y-graph, the same word under blocking-zone control (radius 0.1)",
                       "docking events"),
    "navigate": ("two AGVs on the Y-graph, the navigation field; the campaign sets the next goal pair "
                 "(x=e1:0.6,y=e3:0.3 and x=e2:0.5,y=e1:0.25 in turn) at each arrival", "goal arrivals"),
    "single": ("one AGV on config/graphs/demo.yaml, the block spur_n,top,right,spur_e,b,a (the hybrid "
               "controller)", "goal visits"),
}
#: The goal pairs of mode navigate, in turn (the first is the supervisor's parameter).
NAV_GOALS = ("x=e1:0.6,y=e3:0.3", "x=e2:0.5,y=e1:0.25")
GRAPHS = {"single": "demo"}
STARTS = {"circulating": (("e1", 0.2), ("e1", 0.6)), "single": (("spur_w", 0.3),)}
DEFAULT_STARTS = (("e1", 0.3), ("e2", 0.4))
#: Where the perturbation puts the one AGV of mode single (the others: onto y).
SINGLE_PERTURB = ("d", 1.5)
#: Seconds of running before the fault, and of the measurement window from its start.
WARMUP = 2.0
WINDOW = 12.0
#: A vehicle silent this long (s) counts as stopped at its last state.
SILENT = 0.5
AGV_IDS = ("x", "y")
#: Validity the spoofed authorities of the flood claim (s): that of the supervisor's.
SPOOF_VALIDITY = 0.5


def agv_ids(mode: str) -> tuple:
    """The AGVs of a mode's system."""
    return AGV_IDS[:len(STARTS.get(mode, DEFAULT_STARTS))]


def cell_config(mode: str) -> str:
    """The run config of one mode (a ROS params file)."""
    ids = agv_ids(mode)
    sup = {"agv_ids": list(ids), **MODES[mode]}
    lines = ["/**:", "  ros__parameters:", f"    graph: '{GRAPHS.get(mode, 'Y')}'", "    max_speed: 1.0",
             "    rate_hz: 50.0"]
    if "min_separation" in MODES[mode]:
        # min_separation for every node: the supervisor's, and the vehicles' own protective stop
        lines.append(f"    min_separation: {MODES[mode]['min_separation']}")
    for agv, (edge, pos) in zip(ids, STARTS.get(mode, DEFAULT_STARTS)):
        lines += [f"vehicle_{agv}:", "  ros__parameters:", f"    agv_id: '{agv}'",
                  f"    initial_edge: {edge}", f"    initial_position: {pos}", "    command_timeout: 0.5"]
    lines += ["supervisor:", "  ros__parameters:"] + [f"    {k}: {json.dumps(v)}" for k, v in sup.items()]
    return "\n".join(lines) + "\n"


def remap_args(ids=AGV_IDS) -> list:
    """The runner's ``--remap`` rules (as ``agv run``'s) that put the relay between the supervisor and the vehicles."""
    out = []
    for agv in ids:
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

    def __init__(self, ids=AGV_IDS, mode: str = ""):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context)
        self.node = rclpy.create_node("fault_campaign", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.offset = time.time() - time.monotonic()     # stamps (system clock) -> monotonic
        self.ids = tuple(ids)
        self.states = {i: [] for i in self.ids}
        self.last_state = {i: None for i in self.ids}     # (receipt, edge, position, velocity)
        self.events, self.stops, self.malformed = [], [], 0
        self._sup_stops = None
        self._veh_state = {i: None for i in self.ids}
        # Mode navigate: its events are arrivals; at each the next goal of NAV_GOALS is set.
        self.navigate = mode == "navigate"
        self._nav_k = 0
        self._nav_taken = True  # the first goal is the supervisor's parameter
        for i in self.ids:
            self.node.create_subscription(JointState, topics.state_topic(i) + "_raw",
                                          lambda m, i=i: self.on_state(i, m), QOS["sensor"])
            self.node.create_subscription(String, topics.status_topic(i),
                                          lambda m, i=i: self.on_status(i, m), QOS["latched"])
        self.node.create_subscription(String, topics.CSPACE, self.on_cspace, QOS["latched"])
        self.node.create_subscription(String, topics.EVENTS, self.on_event, QOS["event"])
        self.fault_pub = self.node.create_publisher(String, "/agv/fault_relay/fault", QOS["latched"])
        self.cmd_pub = self.node.create_publisher(JointState, topics.command_topic("x"), QOS["command"])
        self.displace_pub = self.node.create_publisher(JointState, topics.displace_topic("x"), QOS["command"])
        self.goal_pub = self.node.create_publisher(String, "/agv/nav_goal", QOS["latched"])

    def on_state(self, agv, msg) -> None:
        try:
            st = state_from_message(agv, msg)  # unchecked: the true positions, as sent
        except StateError:
            return
        self.states[agv].append((st.stamp - self.offset, st.edge, st.position, st.velocity))
        self.last_state[agv] = (time.monotonic(), st.edge, st.position, st.velocity)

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
        if self.navigate:
            self._on_navigation(d)
        n = d.get("stops")
        if isinstance(n, int):
            if self._sup_stops is not None and n > self._sup_stops:
                self.stops.append(time.monotonic())
            self._sup_stops = n

    def _on_navigation(self, d: dict) -> None:
        goal = NAV_GOALS[self._nav_k % len(NAV_GOALS)]
        if d.get("goal") != goal:
            return
        if not d.get("arrived"):
            self._nav_taken = True
        elif self._nav_taken:  # arrived at the current goal: an event; set the next one
            self.events.append(time.monotonic())
            self._nav_k += 1
            self._nav_taken = False
            self.goal_pub.publish(String(data=NAV_GOALS[self._nav_k % len(NAV_GOALS)]))

    def on_event(self, msg) -> None:
        if not self.navigate and self._json(msg) is not None:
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
    for i in watch.ids:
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


def spoofed_command(graph, stamp, here, target=None) -> JointState:
    """A forged but well-formed command for x: an authority of `SPOOF_VALIDITY` stamped now,
    at full speed along a route from x's position ``here`` (edge, distance) to ``target``'s
    (y's: the forgery drives x into y) or, without a target, to the far end of x's edge.

    What anyone in the domain can send (no authentication, README): the vehicle's own
    protective stop, on the other vehicles' stamped states, is what keeps x off y.
    """
    edge, pos = here
    length = graph.edges[edge].length
    if target is None:
        segs = [(edge, pos, length if pos < length / 2 else 0.0)]
    elif target[0] == edge:
        segs = [(edge, pos, target[1])]
    else:
        # Y-graph: every edge leaves v0 at distance 0, so x goes in to v0, then out along y's edge.
        segs = [(edge, pos, 0.0), (target[0], 0.0, target[1])]
    m = JointState()
    m.header.stamp = stamp
    m.name = [e for e, _, _ in segs]
    m.position = [float(v) for _, a, b in segs for v in (a, b)]
    m.velocity = [1.0 if b >= a else -1.0 for _, a, b in segs]  # signed along each edge
    m.effort = [SPOOF_VALIDITY]
    return m


def run_cell(mode: str, fault: fm.Fault, workdir: Path, log=print) -> dict:
    """Run one mode under one fault; return its metrics (`agv_graph_control.faults.run_metrics`)."""
    import numpy as np  # noqa: F401  (the graph needs it; imported here to fail early)

    from agv_graph_control.graph import load_graph

    graph = load_graph(GRAPHS.get(mode, "Y"))
    ids = agv_ids(mode)
    cfg = workdir / f"{mode}.yaml"
    cfg.write_text(cell_config(mode))
    logs = workdir / f"logs-{mode}-{fault.name}"
    procs = []
    watch = _Watch(ids, mode)
    relay = subprocess.Popen([sys.executable, "-m", "agv_graph_control.nodes.fault_relay", "--ros-args",
                              "-p", f"agv_ids:={json.dumps(list(ids))}"], stdout=subprocess.DEVNULL,
                             stderr=open(workdir / f"relay-{mode}-{fault.name}.log", "w"),
                             stdin=subprocess.DEVNULL, start_new_session=True)
    runner = subprocess.Popen([sys.executable, "-m", "agv_graph_control.nodes.runner", str(cfg),
                               "--duration", "300", "--log-dir", str(logs), *remap_args(ids)],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                              start_new_session=True, text=True)
    kids = {}
    began = time.monotonic()
    result = {"mode": mode, "fault": fault.name, "min_separation": MODES[mode].get("min_separation"),
              "error": None}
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
            other = watch.last_state.get("y")
            if last is None:
                return
            if now >= flood["next_valid"]:
                flood["next_valid"] += 1.0 / 250.0
                watch.cmd_pub.publish(spoofed_command(graph, watch.node.get_clock().now().to_msg(), last[1:3],
                                                      None if other is None else other[1:3]))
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
            y = watch.last_state.get("y")
            m = JointState()
            m.name, m.position = ([y[1]], [y[2]]) if y is not None else ([SINGLE_PERTURB[0]], [SINGLE_PERTURB[1]])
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
        seps = fm.true_separations(graph, watch.states, ids) if len(ids) == 2 else []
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
    if runner.returncode not in (0, 1) and fault.name != "kill_runner":
        # A teardown that failed: keep what the runner and the nodes said last (the logs go away).
        result["runner_output_tail"] = (out or "")[-1500:]
        result["log_tails"] = {f.stem: f.read_text(errors="replace")[-1500:] for f in sorted(logs.glob("*.log"))}
    result["runner_min_separation"] = None if summary is None else summary.get("min_separation")
    log(f"  {mode:>14} x {fault.name:<11} {time.monotonic() - began:5.1f} s, least separation {result.get('least_separation')}, "
        f"violations {result.get('violations')}, stops {result.get('protective_stops')}, "
        f"events after {result.get('events_after')}{'  ERROR ' + result['error'] if result['error'] else ''}")
    return result


def _commit() -> str | None:
    """The checkout's short commit (with ``+`` when it has changes), None outside git."""
    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=here, capture_output=True,
                             text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", "."],
                               cwd=here.parent, capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return (rev + ("+" if dirty else "")) or None


def load_results(path: Path) -> dict:
    """(mode, fault) -> cell with its ``samples`` (the runs), from a results file (older files
    with one run per row are read as one sample each)."""
    rows = {}
    if path is None or not path.exists():
        return rows
    for r in json.loads(path.read_text(encoding="utf-8")):
        samples = r.get("samples") or [{k: v for k, v in r.items() if k not in ("runs", "throughput_loss")}]
        rows[(r["mode"], r["fault"])] = {"mode": r["mode"], "fault": r["fault"],
                                         "min_separation": r.get("min_separation"), "samples": samples}
    return rows


def summarize(rows: dict) -> None:
    """Fill each cell's figures from its samples (`agv_graph_control.faults.aggregate`) and the
    throughput loss against the fault-free cell of its mode."""
    for r in rows.values():
        r.update(fm.aggregate(r["samples"]))
    for (mode, _), r in rows.items():
        ref = rows.get((mode, "none"))
        r["throughput_loss"] = (fm.throughput_loss(r["event_rate"], ref["event_rate"])
                                if ref and ref["runs"] and r["runs"] else None)


def run_campaign(modes, faults, results_path: Path | None = None, log=print, runs: int = 1,
                 fresh: bool = False) -> list:
    """Run every mode x fault ``runs`` times; add the runs to ``results_path`` (JSON) if given
    (``fresh``: first drop the runs stored for the cells measured now); return every cell."""
    rows = load_results(results_path)
    commit = _commit()
    if fresh:
        for mode in modes:
            for fault in faults:
                rows.pop((mode, fault.name), None)
    with tempfile.TemporaryDirectory(prefix="agv-faults-") as tmp:
        for _ in range(runs):
            for mode in modes:
                for fault in faults:
                    sample = run_cell(mode, fault, Path(tmp), log)
                    sample["measured_at"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
                    sample["commit"] = commit
                    cell = rows.setdefault((mode, fault.name), {"mode": mode, "fault": fault.name,
                                                                "min_separation": sample["min_separation"],
                                                                "samples": []})
                    cell["samples"].append(sample)
                    if results_path is not None:
                        _save(rows, results_path)
    if results_path is not None:
        _save(rows, results_path)
    else:
        summarize(rows)
    return list(rows.values())


def _save(rows: dict, path: Path) -> None:
    summarize(rows)
    path.parent.mkdir(parents=True, exist_ok=True)
    order = {m: k for k, m in enumerate(MODES)}
    forder = {f: k for k, f in enumerate(fm.FAULTS_BY_NAME)}
    data = sorted(rows.values(), key=lambda r: (order.get(r["mode"], 99), forder.get(r["fault"], 99)))
    path.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
