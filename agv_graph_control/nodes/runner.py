"""The ROS side of ``agv run``: node processes, the monitor node, the teardown.

`run_system` starts every node of a run config as its own OS process, watches the
system with a `MonitorNode` in this process (its own Context), ends everything in
order and returns the summary; `agv_graph_control.nodes.run_config` reads and checks the
config, `agv_graph_control.cli.run` prints the summary.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import sys
import tempfile
import time
from collections.abc import Iterable
from pathlib import Path

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String

from agv_graph_control.nodes.common import (QOS, catch_stop_signals, dead_child, restore_signals,
                                            runner_child_env, shutdown)
from agv_graph_control.nodes.monitor import MonitorNode
from agv_graph_control.nodes.realtime import report as scheduling_report
from agv_graph_control.process_client import NodeProcess, node_command, stop_all

#: A child that exits with this code refused to start (a bad parameter: `main_for`).
REFUSED_TO_START = 2
#: Longest time from the start of the children until the system is up (every vehicle's state
#: and the supervisor's /agv/cspace seen): ``--duration`` counts from then; a run with a
#: duration whose system is not up by this time ends as a failure.
STARTUP_TIMEOUT = 60.0
#: The supervisor's start gate under ``agv run --record`` (relative: a namespace applies).
START_GATE = "run/start_gate"


def ended_child(children: list, elapsed: float) -> tuple[str, bool] | None:
    """``(failure, refused)`` for the first of a runner's ``children`` that has exited, or None
    while all run (``elapsed``: seconds since the start). ``refused``: it exited with
    `REFUSED_TO_START` (a bad parameter), which `exit_code` turns into exit 2. Shared by the
    run-config runner (`run_system`) and the fleet runner (`nodes.fleet_runner.run_fleet`)."""
    dead = dead_child(children, elapsed)
    if dead is None:
        return None
    child, failure = dead
    return failure, child.proc.returncode == REFUSED_TO_START


class StopCount:
    """One vehicle's protective stops, from the statuses it publishes (``/agv/<id>/status``), in order.

    The vehicle counts every stop itself (the status's ``protective_stops``), while the status
    topic is latched with depth 1: a stop that begins and ends between two statuses a listener
    receives (a short one, 0.1 s) never shows as ``state`` ``protective_stop``. So the count is
    the largest ``protective_stops`` seen; the stops seen to begin (``state`` turning
    ``protective_stop``) count too, for a status without that field, and the larger of the two
    is `value`.
    """

    def __init__(self) -> None:
        self.largest = None   # the largest protective_stops counter seen, None before one
        self.seen = 0         # stops seen to begin (state turning protective_stop)
        self._stopped = False

    def add(self, status: dict) -> None:
        """Take the next status of the vehicle (its JSON object)."""
        n = status.get("protective_stops")
        if isinstance(n, int) and not isinstance(n, bool) and n >= 0:
            self.largest = n if self.largest is None else max(self.largest, n)
        stopped = status.get("state") == "protective_stop"
        if stopped and not self._stopped:
            self.seen += 1
        self._stopped = stopped

    @property
    def value(self) -> int:
        """The stops: the largest counter seen, or the stops seen to begin if more."""
        return max(self.largest or 0, self.seen)


def vehicle_protective_stops(statuses: Iterable[dict]) -> int:
    """A vehicle's protective stops from the statuses received of it, in order (`StopCount`)."""
    count = StopCount()
    for status in statuses:
        count.add(status)
    return count.value


class RunMonitor(MonitorNode):
    """The runner's `MonitorNode`: also every vehicle's protective stops by its own counter
    (`StopCount`), for the summary's ``vehicle_protective_stops``."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.stop_counts = {i: StopCount() for i in self.agv_ids}

    def on_status(self, agv_id: str, msg) -> None:
        old = self.status.get(agv_id)
        super().on_status(agv_id, msg)
        new = self.status.get(agv_id)
        if new is not None and new is not old:  # taken (a malformed status is skipped)
            self.stop_counts[agv_id].add(new)

    def vehicle_protective_stops(self) -> dict:
        """AGV id -> its protective stops so far (`StopCount.value`)."""
        return {i: c.value for i, c in self.stop_counts.items()}


def system_up(monitor) -> bool:
    """True once the monitor has seen every vehicle's state and the supervisor's /agv/cspace."""
    return monitor.cspace is not None and all(s is not None for s in monitor.states.values())


@contextlib.contextmanager
def _reserved(did: int):
    """Hold domain ``did`` for the run as domain_coordinator holds the ids it hands out (a port
    of its own per id), so that a test session started beside the run is given another. Best
    effort and silent: a process that started this one (a test session, the fault campaign)
    may hold it already, which is no conflict."""
    import socket

    from domain_coordinator.impl import PORT_BASE

    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        try:
            s.bind(("", PORT_BASE + did))
        except (OSError, OverflowError):
            pass
        yield did
    finally:
        s.close()


@contextlib.contextmanager
def ros_environment():
    """Set an isolated ROS_DOMAIN_ID (unless one is set) and localhost-only discovery."""
    saved = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    try:
        if saved["ROS_DOMAIN_ID"] is None:
            from domain_coordinator import domain_id

            with domain_id() as did:
                os.environ["ROS_DOMAIN_ID"] = str(did)
                yield did
        else:
            with _reserved(int(saved["ROS_DOMAIN_ID"])) as did:
                yield did
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class Child(NodeProcess):
    """One node process of a run config, its log in ``log_dir/<name>.log`` (the shared process client)."""

    def __init__(self, name: str, kind: str, config: Path, log_dir: Path, parent_pipe: int | None = None,
                 remaps=(), params=()):
        self.kind = kind
        args = node_command(kind, name, params_file=config)
        for rule in remaps:
            args += ["-r", rule]
        for rule in params:
            args += ["-p", rule]
        # The child ends itself when this process dies, even by SIGKILL (runner_child_env).
        env, popen = runner_child_env(parent_pipe)
        # Own session (NodeProcess): a terminal Ctrl-C reaches only the runner, which ends the
        # children in order.
        super().__init__(name, args, log_dir / f"{name}.log", env=env, **popen)


class ComposedChild(NodeProcess):
    """The vehicles and the supervisor of a run as nodes of one process (`nodes.composed`, ``agv run --compose``)."""

    kind = "composed"

    def __init__(self, nodes, config: Path, log_dir: Path, parent_pipe: int | None = None, ns_rule=()):
        spec = ",".join(f"{kind}:{name}" for name, kind in nodes)
        args = [sys.executable, "-m", "agv_graph_control.nodes.composed", "--nodes", spec, "--ros-args",
                "--params-file", str(config)]
        for rule in ns_rule:
            args += ["-r", rule]
        env, popen = runner_child_env(parent_pipe)
        super().__init__("composed", args, log_dir / "composed.log", env=env, **popen)


#: The node kinds ``agv run --compose`` puts into one process (`ComposedChild`).
COMPOSED_KINDS = ("vehicle", "supervisor")


def vda5050_commands(vda_nodes, graph: str, port: int, bridge_params=None) -> list[tuple[str, str, list]]:
    """``(name, kind, command)`` of one simulated VDA 5050 AGV per ``vda5050agv_<id>`` section and of
    the bridge node, for a broker on ``port``: what `start_vda5050` starts (and `testing.AgvSystem`).

    ``bridge_params``, optional: more parameters of the bridge (e.g. the fleet's ``max_speed``).
    """
    from agv_graph_control.process_client import node_command
    from agv_graph_control.vda5050.settings import Vda5050AgvSettings as A

    out, ids = [], []
    flags = {"max_speed": "--max-speed", "deceleration": "--deceleration", "rate_hz": "--rate-hz"}
    for name, _, p in vda_nodes:
        agv_id = str(p.get("agv_id", A.agv_id))
        ids.append(agv_id)
        args = [sys.executable, "-m", "agv_graph_control.nodes.vda5050_agv", "--serial", agv_id,
                "--edge", str(p.get("initial_edge", A.initial_edge)),
                "--position", str(p.get("initial_position", A.initial_position)),
                "--graph", str(p.get("graph", graph)), "--port", str(port)]
        for key, flag in flags.items():
            if key in p:
                args += [flag, str(p[key])]
        out.append((name, "vda5050agv", args))
    out.append(("vda5050_bridge", "vda5050_bridge", node_command("vda5050_bridge", "vda5050_bridge", params={
        "agv_ids": ids, "broker_port": port, "graph": graph, **(bridge_params or {})})))
    return out


def start_vda5050(vda_nodes, graph: str, log_dir: Path, parent_pipe: int | None = None, bridge_params=None):
    """A loopback broker, one simulated VDA 5050 AGV per ``vda5050agv_<id>`` section, one bridge node
    (`vda5050_commands`). Returns ``(broker, processes)``; the processes end with the runner like its
    other children."""
    from agv_graph_control.vda5050.broker import Broker

    broker = Broker(log_dir / "mosquitto").start()
    env, extra = runner_child_env(parent_pipe)
    procs = []
    for name, kind, args in vda5050_commands(vda_nodes, graph, broker.port, bridge_params):
        proc = NodeProcess(name, args, log_dir / f"{name}.log", env=env, **extra)
        proc.kind = kind
        procs.append(proc)
    return broker, procs


def stop_children(children, timeout: float = 5.0) -> None:
    """SIGINT every child, wait up to ``timeout``, then SIGKILL what is left (by PID)."""
    stop_all(children, timeout)


def run_system(config: Path, nodes, ids: list[str], graph: str, min_sep: float, duration: float | None,
               *, show: bool = True, record: str | None = None, log_dir: str | None = None,
               out=sys.stdout, node_params: str | None = None, remaps=None, namespace: str = "",
               compose: bool = False, sim_time: bool = False) -> dict:
    """Start the system of ``config``, watch it, end it; return the summary dict.

    ``nodes`` is ``[(name, kind, params)]`` (`agv_graph_control.nodes.run_config.read_config`);
    ``ids``, ``graph`` and ``min_sep`` are the supervisor's, for the monitor node.
    ``node_params``, optional, is the params-file text the nodes read instead of ``config``
    (written into the log folder). ``remaps``, optional, maps a node name to ROS remapping
    rules ``FROM:=TO`` for it (e.g. a fault relay between two nodes). The log folder is ``log_dir`` if given (kept), else a new
    temporary folder, removed after a run that ended well and kept after a failure or a
    violation (the summary's ``logs`` says where, or None when removed). ``namespace``
    (``/NS``, optional) puts every node, the monitor's too, under that ROS namespace
    (``-r __ns:=/NS``); ``node_params`` must then key the nodes by ``/NS/name``.
    A ValueError (e.g. the monitor refusing the graph) propagates after the teardown.
    ``compose``: the vehicles and the supervisor as nodes of one process (`ComposedChild`; the
    other nodes, e.g. a scheduler, each in its own); ``remaps`` must then not name them.
    ``sim_time``: the system runs on simulated time (``use_sim_time``, a ``/clock``): the monitor
    takes its time from ``/clock`` too, and ``duration`` and the summary's ``duration`` are
    simulated seconds (``wall_duration`` the wall seconds the same span took; the start-up
    timeout stays on the wall clock, a clock that never ticks must not hang the run).
    """
    logs = Path(log_dir) if log_dir else Path(tempfile.mkdtemp(prefix="agv-run-"))
    logs.mkdir(parents=True, exist_ok=True)
    params_path = config
    if node_params is not None:
        params_path = logs / "params.yaml"
        params_path.write_text(node_params, encoding="utf-8")

    stop, old = catch_stop_signals()
    recorder = None
    if record:
        from agv_graph_control.recording import RunRecorder

        recorder = RunRecorder(record, {"source": "agv run", "config": str(config), "agv_ids": ids,
                                        "graph": graph, "min_separation": min_sep})
    children = []
    broker = None
    watch_read, watch_write = os.pipe()
    context = rclpy.Context()
    rclpy.init(args=[], context=context, signal_handler_options=SignalHandlerOptions.NO)
    executor = SingleThreadedExecutor(context=context)
    node = None
    failure = None
    refused = False
    start = time.monotonic()
    up = None
    run_up = None  # the monitor's clock (simulated with sim_time) when the system was up
    try:
        node = RunMonitor(recorder=recorder, context=context, namespace=namespace or None,
                          parameter_overrides=[Parameter("agv_ids", value=ids),
                                               Parameter("graph", value=graph),
                                               Parameter("use_sim_time", value=bool(sim_time))])
        executor.add_node(node)
        ns_rule = [f"__ns:={namespace}"] if namespace else []
        together = [(name, kind) for name, kind, _ in nodes if compose and kind in COMPOSED_KINDS]
        # With --record the supervisor waits for the recorder (its start gate): before, the monitor
        # matched a vehicle's state topic up to 2.3 s after the motion began (6 of 8 runs).
        gated = bool(record) and not together and not any(
            kind == "supervisor" and p.get("start_gate") for _, kind, p in nodes)
        children = [Child(name, kind, params_path, logs, watch_read,
                          ns_rule + list((remaps or {}).get(name, ())),
                          [f"start_gate:={START_GATE}"] if gated and kind == "supervisor" else ())
                    for name, kind, _ in nodes if kind != "vda5050agv" and (name, kind) not in together]
        gate_pub = node.create_publisher(String, START_GATE, QOS["latched"]) if gated else None
        if together:
            children.insert(0, ComposedChild(together, params_path, logs, watch_read, ns_rule))
        vda = [n for n in nodes if n[1] == "vda5050agv"]
        if vda:
            broker, extra = start_vda5050(vda, graph, logs, watch_read)
            children += extra
        os.close(watch_read)
        watch_read = None
        start = time.monotonic()
        up = None  # when the system was up: --duration counts from then, not from the starts
        tty = show and out.isatty()
        next_draw = start
        while stop["signal"] is None:
            executor.spin_once(timeout_sec=0.02)
            now = time.monotonic()
            dead = ended_child(children, now - start)
            if dead:
                failure, refused = dead
                break
            if gate_pub is not None and system_up(node):
                gate_pub.publish(String(data="start"))  # latched: the supervisor gets it when it matches
                gate_pub = None
            if up is None and system_up(node) and (not sim_time or node.seconds() > 0.0):
                up = now
                run_up = node.seconds()
            if duration is not None and up is not None and node.seconds() - run_up >= duration:
                break
            if duration is not None and up is None and now - start >= STARTUP_TIMEOUT:
                seen = node.snapshot()
                missing = [i for i, a in seen["agvs"].items() if a is None]
                failure = (f"the system was not up within {STARTUP_TIMEOUT:g} s of its start: no state from "
                           f"{', '.join(missing) or '-'}{'' if seen['cspace'] else ', no /agv/cspace'} "
                           "(a node not configured? autostart false needs ros2 lifecycle set"
                           f"{'; on simulated time: no /clock? a clock section starts one' if sim_time else ''})")
                break
            if show and now >= next_draw:
                next_draw = now + (0.2 if tty else 1.0)
                if tty:
                    out.write("\x1b[H\x1b[2J" + node.render() + "\n")
                else:
                    snap = node.snapshot()
                    cs = snap["cspace"] or {}
                    pos = "  ".join(f"{i}={a['edge']}:{a['position']:.3f}" if a else f"{i}=?"
                                    for i, a in snap["agvs"].items())
                    out.write(f"t={snap['t']:5.1f}  {pos}  cell={cs.get('cell', '-')}  "
                              f"sep={cs.get('separation', float('nan')) or 0:.3f}  "
                              f"symbol={cs.get('symbol') or '-'}  events={snap['events']}  "
                              f"stop={cs.get('stop') or 'none'}\n")
                out.flush()
        ended = time.monotonic()
        run_ended = node.seconds()
        snap = node.snapshot()
        vehicle_stops = node.vehicle_protective_stops()
        realtime = scheduling_report(children)  # while the children still run
        events = [e.get("symbol") for e in node.events]
    finally:
        # The clock last: on simulated time the others need it to brake to rest before they exit.
        stop_children([c for c in children if getattr(c, "kind", "") != "clock"])
        stop_children([c for c in children if getattr(c, "kind", "") == "clock"])
        if broker is not None:
            broker.stop()
        for fd in (watch_read, watch_write):
            if fd is not None:
                os.close(fd)
        shutdown(node, executor, context)
        if recorder is not None:
            recorder.close()
        restore_signals(old)
    wall = ended - (up if up is not None else start)
    elapsed = wall if not sim_time else (run_ended - run_up if run_up is not None else node.now())
    min_seen = snap["min_separation_seen"]
    violated = min_seen is not None and min_seen < min_sep
    kept = bool(log_dir) or violated or failure is not None
    if not kept:
        shutil.rmtree(logs, ignore_errors=True)
    return {
        "config": str(config),
        "duration": round(elapsed, 3),
        "clock": "simulated" if sim_time else "wall",
        "wall_duration": round(wall, 3),
        "startup": None if up is None else round(up - start, 3),
        "ended_by": ("signal " + signal.Signals(stop["signal"]).name) if stop["signal"] else
                    ("failure" if failure else "duration"),
        "docking_events": len(events),
        # grammar symbols concatenate into a word; other events (single mode) are listed
        "word": ("" if all(str(s).startswith("(") for s in events) else " ").join(str(s or "") for s in events),
        "min_separation": min_seen,
        "min_separation_allowed": min_sep,
        "protective_stops": snap["supervisor_stops"],
        # each vehicle's own counter (`StopCount`): a short stop can fall between two statuses
        "vehicle_protective_stops": vehicle_stops,
        "refused_commands": {i: (a or {}).get("refused", 0) for i, a in snap["agvs"].items()},
        "safety_violated": bool(violated),
        "failure": failure,
        "refused_to_start": refused,
        "logs": str(logs) if kept else None,
        "pids": {c.name: c.proc.pid for c in children},
        "domain_id": int(os.environ.get("ROS_DOMAIN_ID", "0")),
        "namespace": namespace or None,
        # control process -> its scheduling: "fifo 40", "other", "other (refused: WHY)" (docs/ros.md)
        "realtime": realtime,
    }


def run_checked(run, duration: float | None, *, show: bool = False, record: str | None = None,
                log_dir: str | None = None, out=sys.stdout, compose: bool = False) -> dict:
    """`run_system` for a checked run config (`agv_graph_control.nodes.run_config.check_run`)."""
    st = run.settings
    return run_system(run.path, run.nodes, st["agv_ids"], st["graph"], st["min_separation"], duration,
                      show=show, record=record, log_dir=log_dir, out=out, node_params=run.node_params(),
                      remaps=run.remaps, namespace=run.namespace, compose=compose, sim_time=run.sim_time())


def exit_code(summary: dict) -> int:
    """``agv run``'s exit code for a run's summary: 2 a node refused to start, 1 a safety
    violation or a failure, else 0."""
    if summary.get("refused_to_start") and not summary["safety_violated"]:
        return 2
    return 1 if summary["safety_violated"] or summary["failure"] else 0


def refusal_message(summary: dict) -> str:
    """``agv run``'s error for a run that `exit_code` ends with 2 (a node refused to start), for a
    run config and a fleet config alike: ``agv run: error: a node refused to start: node NAME
    exited with code 2 ...`` and the node's log tail."""
    return f"a node refused to start: {summary['failure']}"


def main(argv=None) -> int:
    """``python -m agv_graph_control.nodes.runner CONFIG [--duration T] [--log-dir DIR] [--remap R]...``.

    The runner as a process of its own, for measuring code below the CLI (the fault campaign
    kills it as one of its faults): the checks and the run of ``agv run CONFIG --no-monitor
    --json``, the summary as one JSON line on stdout, the same exit codes (2 for a bad config,
    with the reason on stderr).
    """
    import argparse
    import json

    from agv_graph_control.nodes.run_config import ConfigError, check_run, find_config

    p = argparse.ArgumentParser(prog="python -m agv_graph_control.nodes.runner",
                                description="run a system's run config (as agv run --no-monitor --json)")
    p.add_argument("config")
    p.add_argument("--duration", type=float, default=None)
    p.add_argument("--log-dir", default=None)
    p.add_argument("--remap", action="append", default=[], metavar="NODE:FROM:=TO")
    args = p.parse_args(argv)
    try:
        checked = check_run(find_config(args.config), None, args.log_dir, None, args.remap)
        with ros_environment():
            summary = run_checked(checked, args.duration, log_dir=args.log_dir)
    except (ConfigError, ValueError, OSError) as exc:
        print(f"{p.prog}: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(summary), flush=True)
    code = exit_code(summary)
    if code == 2:
        print(f"{p.prog}: error: {refusal_message(summary)}", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
