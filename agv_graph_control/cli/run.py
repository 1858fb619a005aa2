"""``agv run [CONFIG] [--duration T]``: start the ROS 2 system, show the monitor, summarize.

Each node of the config runs as its own OS process (``python -m
agv_graph_control.nodes.<kind> --ros-args -r __node:=NAME --params-file CONFIG``).
The config is a ROS 2 params file: every top-level key names one node, and the
part of the name before the first ``_`` is its executable (``vehicle_x`` ->
``vehicle``); ``/**`` holds parameters for every node.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: Executables the runner can start.
NODE_KINDS = ("vehicle", "supervisor", "scheduler")
DEFAULT_CONFIG = "circulating"


class ConfigError(ValueError):
    """A run config that cannot be used; the message says what would be right."""


def config_dirs() -> list[Path]:
    """Where named configs are looked up: the source tree, then the installed share folder."""
    dirs = [Path(__file__).resolve().parents[2] / "config",
            Path(sys.prefix) / "share" / "agv_graph_control" / "config"]
    return [d for d in dirs if d.is_dir()]


def find_config(spec: str | None) -> Path:
    """Resolve CONFIG: a path, or the name of a bundled config (``circulating``)."""
    spec = spec or DEFAULT_CONFIG
    p = Path(spec)
    if p.is_file():
        return p
    for d in config_dirs():
        for cand in (d / spec, d / f"{spec}.yaml"):
            if cand.is_file():
                return cand
    names = sorted({c.stem for d in config_dirs() for c in d.glob("*.yaml")})
    raise ConfigError(f"config {spec!r} not found: give a params-file path or one of the bundled "
                      f"configs: {', '.join(names) or '(none installed)'}")


def read_config(path: Path) -> tuple[list[tuple[str, str, dict]], dict]:
    """Nodes ``[(name, kind, params)]`` of a run config, and the ``/**`` parameters."""
    import yaml

    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"cannot read config {path}: {exc}") from None
    if not isinstance(data, dict) or not data:
        raise ConfigError(f"config {path}: expected a ROS params file, a mapping of node names "
                          "to {ros__parameters: {...}}")
    nodes, common = [], {}
    for name, body in data.items():
        if not isinstance(body, dict) or set(body) != {"ros__parameters"} \
                or not isinstance(body["ros__parameters"], dict):
            raise ConfigError(f"config {path}: node {name!r} must hold exactly one key "
                              "'ros__parameters' with a mapping of parameters")
        params = body["ros__parameters"]
        if name == "/**":
            common = params
            continue
        kind = str(name).lstrip("/").split("_")[0]
        if kind not in NODE_KINDS:
            raise ConfigError(f"config {path}: cannot tell the executable of node {name!r}: a node "
                              f"name must start with one of {', '.join(NODE_KINDS)} "
                              "(e.g. vehicle_x, supervisor)")
        nodes.append((str(name).lstrip("/"), kind, params))
    if not any(k == "supervisor" for _, k, _ in nodes):
        raise ConfigError(f"config {path}: no supervisor node; add a 'supervisor' section")
    return nodes, common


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
            yield int(saved["ROS_DOMAIN_ID"])
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class Child:
    """One node process with its log file."""

    def __init__(self, name: str, kind: str, config: Path, log_dir: Path):
        self.name, self.kind = name, kind
        self.log_path = log_dir / f"{name}.log"
        self._log = open(self.log_path, "w", encoding="utf-8")
        cmd = [sys.executable, "-m", f"agv_graph_control.nodes.{kind}", "--ros-args",
               "-r", f"__node:={name}", "--params-file", str(config)]
        # Own session: a terminal Ctrl-C reaches only the runner, which ends the children in order.
        self.proc = subprocess.Popen(cmd, stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)

    def log_tail(self, n: int = 5) -> str:
        try:
            lines = self.log_path.read_text(encoding="utf-8", errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(lines[-n:])

    def close(self) -> None:
        self._log.close()


def stop_children(children, timeout: float = 5.0) -> None:
    """SIGINT every child, wait up to ``timeout``, then SIGKILL what is left (by PID)."""
    for c in children:
        if c.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                c.proc.send_signal(signal.SIGINT)
    deadline = time.monotonic() + timeout
    for c in children:
        with contextlib.suppress(subprocess.TimeoutExpired):
            c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        if c.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                c.proc.kill()
            c.proc.wait(timeout=5.0)
        c.close()


def run_system(config: Path, duration: float | None, *, show: bool = True, record: str | None = None,
               log_dir: str | None = None, out=sys.stdout) -> dict:
    """Start the system of ``config``, watch it, end it; return the summary dict."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions

    from agv_graph_control.nodes.monitor import MonitorNode

    nodes, common = read_config(config)
    sup = next(p for _, k, p in nodes if k == "supervisor")
    ids = list(sup.get("agv_ids", ["x", "y"]))
    graph = str(sup.get("graph", common.get("graph", "Y")))
    min_sep = float(sup.get("min_separation", common.get("min_separation", 0.05)))
    logs = Path(log_dir) if log_dir else Path(tempfile.mkdtemp(prefix="agv-run-"))
    logs.mkdir(parents=True, exist_ok=True)

    stop = {"signal": None}

    def on_signal(signum, _frame):
        stop["signal"] = signum

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    recorder = None
    if record:
        from agv_graph_control.recording import RunRecorder

        recorder = RunRecorder(record, {"source": "agv run", "config": str(config), "agv_ids": ids,
                                        "graph": graph, "min_separation": min_sep})
    children = []
    context = rclpy.Context()
    rclpy.init(args=[], context=context, signal_handler_options=SignalHandlerOptions.NO)
    executor = SingleThreadedExecutor(context=context)
    node = None
    failure = None
    start = time.monotonic()
    try:
        node = MonitorNode(recorder=recorder, context=context,
                           parameter_overrides=[Parameter("agv_ids", value=ids),
                                                Parameter("graph", value=graph)])
        executor.add_node(node)
        children = [Child(name, kind, config, logs) for name, kind, _ in nodes]
        start = time.monotonic()
        tty = show and out.isatty()
        next_draw = start
        while stop["signal"] is None:
            executor.spin_once(timeout_sec=0.02)
            now = time.monotonic()
            dead = [c for c in children if c.proc.poll() is not None]
            if dead:
                c = dead[0]
                failure = (f"node {c.name} exited with code {c.proc.returncode} after "
                           f"{now - start:.1f} s; its log ({c.log_path}) ends:\n{c.log_tail()}")
                break
            if duration is not None and now - start >= duration:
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
        snap = node.snapshot()
        events = [e.get("symbol") for e in node.events]
    finally:
        stop_children(children)
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        if recorder is not None:
            recorder.close()
        for s, h in old.items():
            signal.signal(s, h)
    elapsed = time.monotonic() - start
    min_seen = snap["min_separation_seen"]
    violated = min_seen is not None and min_seen < min_sep
    return {
        "config": str(config),
        "duration": round(elapsed, 3),
        "ended_by": ("signal " + signal.Signals(stop["signal"]).name) if stop["signal"] else
                    ("failure" if failure else "duration"),
        "docking_events": len(events),
        # grammar symbols concatenate into a word; other events (single mode) are listed
        "word": ("" if all(str(s).startswith("(") for s in events) else " ").join(str(s or "") for s in events),
        "min_separation": min_seen,
        "min_separation_allowed": min_sep,
        "protective_stops": snap["supervisor_stops"],
        "vehicle_protective_stops": snap["vehicle_stops"],
        "refused_commands": {i: (a or {}).get("refused", 0) for i, a in snap["agvs"].items()},
        "safety_violated": bool(violated),
        "failure": failure,
        "logs": str(logs),
        "pids": {c.name: c.proc.pid for c in children},
        "domain_id": int(os.environ.get("ROS_DOMAIN_ID", "0")),
    }


def _print_summary(s: dict, out) -> None:
    out.write("\n== agv run summary\n")
    out.write(f"  config            {s['config']}\n")
    out.write(f"  duration          {s['duration']:.1f} s (ended by {s['ended_by']})\n")
    out.write(f"  docking events    {s['docking_events']}  {s['word'][-96:]}\n")
    ms = s["min_separation"]
    out.write(f"  min separation    {'-' if ms is None else f'{ms:.4f}'} "
              f"(allowed {s['min_separation_allowed']:g})\n")
    out.write(f"  protective stops  supervisor {s['protective_stops']}, vehicles "
              f"{s['vehicle_protective_stops']}\n")
    out.write(f"  refused commands  {s['refused_commands']}\n")
    out.write(f"  logs              {s['logs']} (ROS_DOMAIN_ID {s['domain_id']})\n")
    if s["failure"]:
        out.write(f"  FAILURE: {s['failure']}\n")
    out.write(f"  safety            {'VIOLATED' if s['safety_violated'] else 'ok'}\n")


def _handler(args) -> int:
    if args.duration is not None and not args.duration > 0:
        print(f"--duration {args.duration}: give a positive number of seconds", file=sys.stderr)
        return 2
    try:
        config = find_config(args.config)
        read_config(config)
    except ConfigError as exc:
        print(f"agv run: {exc}", file=sys.stderr)
        return 2
    with ros_environment():
        summary = run_system(config, args.duration, show=not args.no_monitor and not args.json,
                             record=args.record, log_dir=args.log_dir)
    if args.json:
        print(json.dumps(summary))
    else:
        _print_summary(summary, sys.stdout)
    return 1 if summary["safety_violated"] or summary["failure"] else 0


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "run", help="start the ROS 2 system (default: the circulating demo) with the monitor",
        description="Start every node of CONFIG as its own process on an isolated ROS_DOMAIN_ID "
        "(unless one is set) with localhost-only discovery, show the monitor, and print a summary "
        "at the end. Exit 1 if safety was violated (separation under min_separation) or a node "
        "died, 2 for a bad config.")
    parser.add_argument("config", nargs="?", default=None,
                        help=f"ROS params file, or a bundled config name (default {DEFAULT_CONFIG})")
    parser.add_argument("--duration", type=float, default=None,
                        help="seconds to run (default: until Ctrl-C)")
    parser.add_argument("--record", metavar="FILE", default=None,
                        help="write states, cspace, events and stops to FILE (JSON lines)")
    parser.add_argument("--no-monitor", action="store_true", help="do not show the live view")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--log-dir", default=None, help="folder for the nodes' logs (default: a new temp folder)")
    parser.set_defaults(func=_handler)
