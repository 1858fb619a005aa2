"""The ROS side of ``agv run FLEET_CONFIG``: the fleet's processes, the monitor, the summary.

`plan` turns a checked fleet spec (`agv_graph_control.nodes.fleet_config.read_fleet_config`)
into the params file the nodes read and the command line of every process: the traffic
supervisor, the dispatcher, and the vehicles (one process each, or K vehicle nodes per
process on one executor, `agv_graph_control.nodes.vehicles`). `run_fleet`
starts them, watches them with a `FleetMonitor`, ends them by PID and returns the summary.
"""

from __future__ import annotations

import os
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path

from agv_graph_control.nodes.common import catch_stop_signals, restore_signals, runner_child_env
from agv_graph_control.nodes.realtime import report as scheduling_report
from agv_graph_control.nodes.run_config import peer_params
from agv_graph_control.process_client import NodeProcess, node_command, stop_all

#: Wall seconds a fleet has to start (every AGV heard and docked, the traffic supervisor's first
#: grants) before the run ends as a failure saying what it waited for (as `runner.STARTUP_TIMEOUT`).
STARTUP_TIMEOUT = 60.0


def vehicle_params(spec: dict, agv_id: str, start: str, state_dir: Path) -> dict:
    """The parameters of one vehicle node (docked at station ``start``)."""
    from agv_graph_control.graph import load_graph

    f = spec["fleet"]
    graph = load_graph(str(f["graph"]))
    edge = next(n for n, e in graph.edges.items() if start in (e.tail, e.head))
    e = graph.edges[edge]
    return {"agv_id": agv_id, "initial_edge": edge,
            "initial_position": 0.0 if e.tail == start else float(e.length),
            "state_file": str(state_dir / f"state_{agv_id}.json"),
            "max_speed": float(f["max_speed"]), "deceleration": float(f["deceleration"]),
            "rate_hz": float(f["vehicle_rate"]), "command_timeout": float(f["command_timeout"]),
            "min_separation": float(f["vehicle_min_separation"])}


def node_parameters(spec: dict, workdir: Path, autostart: bool = True) -> dict:
    """The params-file data of the fleet's nodes (``{node name: {"ros__parameters": {...}}}``, the
    common ones under ``/**``); `plan` writes it, `check_parameters` checks it. Writes nothing:
    ``workdir`` only names the nodes' state and queue files."""
    f, o, ids = spec["fleet"], spec["orders"], spec["ids"]
    workdir = Path(workdir)
    common = {"graph": str(f["graph"])}
    data = {"/**": {"ros__parameters": common}}
    rtf = f.get("real_time_factor")
    if rtf is not None:
        common["use_sim_time"] = True
        data["clock"] = {"ros__parameters": {"real_time_factor": float(rtf)}}
    traffic = {
        "agv_ids": ids, "method": str(f["method"]), "separation": float(f["separation"]),
        "min_separation": float(f["min_separation"]), "max_speed": float(f["max_speed"]),
        "max_acceleration": float(f["max_acceleration"]), "deceleration": float(f["deceleration"]),
        "dwell": float(f["dwell"]), "control_rate": float(f["control_rate"]),
        "validity": float(f["validity"]), "state_timeout": float(f["state_timeout"]),
        "out_of_service_after": float(f["out_of_service_after"])}
    groups = f.get("partition")
    traffic_names = traffic_node_names(spec)
    if not groups:
        data["traffic"] = {"ros__parameters": traffic}
    else:
        entries = [f"{v}={r}" for r, g in enumerate(groups) for v in g]
        for r, name in enumerate(traffic_names):
            data[name] = {"ros__parameters": {**traffic, "regions": len(groups), "region": r,
                                              "partition": entries,
                                              "state_file": str(workdir / f"{name}.json")}}
    data["dispatcher"] = {"ros__parameters": {
        "agv_ids": ids, "queue_file": str(workdir / "queue.json"), "stream": str(o["stream"] or ""),
        "in_flight": int(o["in_flight"]), "agv_timeout": float(o["agv_timeout"])}}
    for a, s in zip(ids, spec["starts"]):
        # The fleet's other AGVs, by name: a vehicle that discovered its peers would also take a
        # state published under any other id as a vehicle, and a silent one stays an obstacle.
        data[f"vehicle_{a}"] = {"ros__parameters": {**vehicle_params(spec, a, s, workdir), **peer_params(a, ids)}}
    if not autostart:
        for name, section in data.items():
            if name not in ("/**", "clock"):  # the clock is not a managed node
                section["ros__parameters"]["autostart"] = False
    return data


#: Node parameter -> the fleet-config key it comes from (`node_parameters`), for the messages of
#: `check_parameters`; a traffic node's parameter is the ``fleet`` key of its name.
_CONFIG_KEYS = {
    "vehicle": {"max_speed": "fleet.max_speed", "deceleration": "fleet.deceleration",
                "rate_hz": "fleet.vehicle_rate", "command_timeout": "fleet.command_timeout",
                "min_separation": "fleet.vehicle_min_separation"},
    "dispatcher": {"in_flight": "orders.in_flight", "agv_timeout": "orders.agv_timeout",
                   "stream": "orders.stream"},
    "clock": {"real_time_factor": "fleet.real_time_factor"},
    "vda5050_bridge": {"max_speed": "fleet.max_speed", "deceleration": "fleet.deceleration"},
}


def check_parameters(spec: dict) -> None:
    """Check, before anything starts, the parameters the fleet's nodes would read (`node_parameters`)
    as the nodes do at start-up: each against its node's declared range (`control.settings`, what
    rclpy refuses), and the traffic node's fleet settings as its configure builds them (the method's
    name, ``deceleration`` at least ``max_acceleration``, the step ``max_speed / control_rate`` at most
    ``separation``). A value refused here would make that node refuse to start (exit 2, `run_fleet`).

    Raises
    ------
    FleetConfigError
        Naming the fleet-config key, its value, the node and what the node accepts.
    """
    from agv_graph_control.control.fleet_live import live_settings
    from agv_graph_control.fleet.simulator import METHODS
    from agv_graph_control.nodes.fleet_config import FleetConfigError
    from agv_graph_control.nodes.parameters import NODE_SETTINGS

    where = f"fleet config {spec.get('config', '?')}"
    data = node_parameters(spec, Path("fleet"))
    common = data["/**"]["ros__parameters"]
    vda = spec["fleet"].get("vehicle_kind") == "vda5050"
    sections = [(name, "traffic" if name.startswith("traffic") else
                 ("vda5050agv" if vda else "vehicle") if name.startswith("vehicle_") else name,
                 body["ros__parameters"]) for name, body in data.items() if name != "/**"]
    if vda:  # the bridge's own parameters from the fleet (`start_vda_fleet`)
        sections.append(("vda5050_bridge", "vda5050_bridge", {"max_speed": float(spec["fleet"]["max_speed"]),
                                                              "deceleration": float(spec["fleet"]["deceleration"])}))
    for name, kind, params in sections:
        values = {**common, **params}
        keys = _CONFIG_KEYS.get("vehicle" if kind == "vda5050agv" else kind, {})
        for p in NODE_SETTINGS[kind].specs():
            if p.name not in values:
                continue
            try:
                p.check(values[p.name])
            except ValueError as exc:
                key = keys.get(p.name, f"fleet.{p.name}" if kind == "traffic" else f"{name}.{p.name}")
                raise FleetConfigError(f"{where}: {key} = {values[p.name]:g}: node {name} would refuse to "
                                       f"start: {exc}") from None
    tr = data[traffic_node_names(spec)[0]]["ros__parameters"]
    if tr["method"] not in METHODS:
        raise FleetConfigError(f"{where}: fleet.method {tr['method']!r}: unknown fleet method; choose one of "
                               f"{', '.join(METHODS)}")
    step = 1.0 / tr["control_rate"]
    try:  # as the traffic node's configure builds them (`nodes.traffic.TrafficNode.configure`)
        live_settings(separation=tr["separation"], max_speed=tr["max_speed"],
                      max_acceleration=tr["max_acceleration"], dwell=tr["dwell"], time_step=step,
                      min_separation=tr["min_separation"], validity=tr["validity"],
                      deceleration=tr["deceleration"], state_timeout=tr["state_timeout"],
                      out_of_service_after=tr["out_of_service_after"], method=tr["method"])
    except ValueError as exc:
        raise FleetConfigError(f"{where}: the traffic node would refuse the fleet settings: {exc} (the time "
                               f"step is 1 / control_rate = {step:g} s)") from None


def plan(spec: dict, workdir: Path, autostart: bool = True) -> tuple[Path, list[tuple[str, list[str]]]]:
    """Write ``workdir/fleet_params.yaml``; return it and ``[(process name, command line)]``.

    ``autostart`` false (the fleet launch file's ``autostart:=false``) starts the managed nodes
    (traffic, dispatcher, vehicles) unconfigured, for ``ros2 lifecycle set`` (docs/ros.md).
    ``fleet.real_time_factor`` set: every node on simulated time (``/**: use_sim_time: true``)
    and a ``clock`` process first, publishing ``/clock`` that many times as fast as real time.
    The parameters are `node_parameters` (`check_parameters` checks them before a run starts).
    """
    import yaml

    f = spec["fleet"]
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    data = node_parameters(spec, workdir, autostart)
    rtf = f.get("real_time_factor")
    traffic_names = traffic_node_names(spec)
    names = [f"vehicle_{a}" for a in spec["ids"]]
    params = workdir / "fleet_params.yaml"

    class Dumper(yaml.SafeDumper):
        def ignore_aliases(self, data):  # the ROS params-file parser refuses YAML aliases
            return True

    params.write_text(yaml.dump(data, Dumper=Dumper, sort_keys=False), encoding="utf-8")
    procs = [("clock", node_command("clock", "clock", params_file=params))] if rtf is not None else []
    procs += [(n, node_command("traffic", n, params_file=params)) for n in traffic_names]
    procs.append(("dispatcher", node_command("dispatcher", "dispatcher", params_file=params)))
    k = int(f["vehicles_per_process"])
    if f.get("vehicle_kind") == "vda5050":
        pass  # no vehicle nodes: simulated VDA 5050 AGVs and their bridge (`start_vda_fleet`)
    elif k <= 1:
        procs += [(n, node_command("vehicle", n, params_file=params)) for n in names]
    else:
        for j in range(0, len(names), k):
            group = names[j:j + k]
            procs.append((f"vehicles_{j // k}", vehicle_host_command(group, params)))
    return params, procs


def start_vda_fleet(spec: dict, workdir: Path, parent_pipe: int | None):
    """``fleet.vehicle_kind: vda5050``: a loopback broker, one simulated VDA 5050 AGV per AGV (docked at
    its start station, the vehicle nodes' kinematics) and one bridge; ``(broker, processes)``."""
    from agv_graph_control.nodes.runner import start_vda5050

    f = spec["fleet"]
    agvs = [(f"vda5050agv_{a}", "vda5050agv", vehicle_params(spec, a, s, Path(workdir)))
            for a, s in zip(spec["ids"], spec["starts"])]
    return start_vda5050(agvs, str(f["graph"]), Path(workdir), parent_pipe,
                         bridge_params={"max_speed": float(f["max_speed"]), "deceleration": float(f["deceleration"])})


def traffic_node_names(spec: dict) -> list[str]:
    """The traffic supervisors' node names: ``traffic``, or ``traffic_r0`` ... one per region."""
    groups = spec["fleet"].get("partition")
    return ["traffic"] if not groups else [f"traffic_r{r}" for r in range(len(groups))]


def vehicle_host_command(names, params: Path) -> list[str]:
    """The command line of a process hosting the vehicle nodes ``names``."""
    return [sys.executable, "-m", "agv_graph_control.nodes.vehicles", "--nodes", ",".join(names),
            "--ros-args", "--params-file", str(params)]


def liveness_window(spec: dict, graph) -> tuple[float, float]:
    """``(delta, W)`` of the fleet of ``spec``: W the simulator's default window
    (`fleet.simulator.default_window`) for its layout, speed, acceleration and dwell."""
    from agv_graph_control.fleet.layout import FleetLayout
    from agv_graph_control.fleet.simulator import FleetSettings, default_window

    f = spec["fleet"]
    settings = FleetSettings(separation=float(f["separation"]), max_speed=float(f["max_speed"]),
                             max_acceleration=float(f["max_acceleration"]), dwell=float(f["dwell"]))
    return float(f["separation"]), default_window(FleetLayout(graph), settings)


def stalled_text(stalled) -> str:
    """``a3 still 312 s, a5 no progress 290 s``: the stalls of a liveness report."""
    return ", ".join(f"{a} {'still' if kind == 'standstill' else 'no progress'} {sec:.0f} s"
                     for a, kind, sec in stalled)


def run_fleet(spec: dict, duration: float | None, *, show: bool = True, log_dir: str | None = None,
              out=sys.stdout, record: str | None = None) -> dict:
    """Start the fleet of ``spec``, watch it, end it; the summary dict.

    ``duration`` and the summary's ``duration`` and ``throughput`` count from the fleet's start (the
    traffic supervisor's ``started``; ``started_after`` says how long after the launch), as a run
    config's count from the system up; a fleet not started within `STARTUP_TIMEOUT` wall seconds
    ends the run as a failure saying what it waited for. With ``fleet.real_time_factor``
    (simulated time) the monitor follows ``/clock`` too: those are simulated seconds
    (``wall_duration``: the wall seconds of the same span).
    The nodes' parameters are checked first (`check_parameters`: a FleetConfigError, a ValueError,
    before anything starts). A node that exits ends the run as a failure; one that refused to start
    (exit code `runner.REFUSED_TO_START`) sets ``refused_to_start``: `runner.exit_code` 2, as for a
    run config (`runner.ended_child`). ``protective_stops`` are the vehicles' own counters (their
    statuses' ``protective_stops``, summed over restarts: `FleetMonitor`), not the stops seen.
    """
    from agv_graph_control.graph import load_graph
    from agv_graph_control.nodes.fleet_monitor import FleetMonitor
    from agv_graph_control.nodes.runner import ended_child

    check_parameters(spec)

    logs = Path(log_dir) if log_dir else Path(tempfile.mkdtemp(prefix="agv-fleet-"))
    logs.mkdir(parents=True, exist_ok=True)
    stop, old = catch_stop_signals()
    children: list[NodeProcess] = []
    watch_read, watch_write = os.pipe()
    monitor = None
    broker = None
    failure = None
    refused = False
    start = time.monotonic()
    snap = {}
    try:
        recorder = None
        if record:
            from agv_graph_control.recording import RunRecorder

            recorder = RunRecorder(record, {"source": "agv run", "fleet": True, "config": str(spec["config"]),
                                            "graph": str(spec["fleet"]["graph"]), "agv_ids": list(spec["ids"]),
                                            "min_separation": float(spec["fleet"]["min_separation"]),
                                            "separation": float(spec["fleet"]["separation"]),
                                            "regions": len(spec["fleet"].get("partition") or [None])})
        sim_time = spec["fleet"].get("real_time_factor") is not None
        graph = load_graph(str(spec["fleet"]["graph"]))
        monitor = FleetMonitor(spec["ids"], graph, recorder=recorder, sim_time=sim_time,
                               liveness=liveness_window(spec, graph))
        params, procs = plan(spec, logs)
        env, popen = runner_child_env(watch_read)
        for name, args in procs:
            children.append(NodeProcess(name, args, logs / f"{name}.log", env=env, **popen))
        if spec["fleet"].get("vehicle_kind") == "vda5050":
            broker, extra = start_vda_fleet(spec, logs, watch_read)
            children += extra
        os.close(watch_read)
        watch_read = None
        submitted = False
        started_after = None
        started_wall = 0.0
        start = time.monotonic()
        next_draw = start
        while stop["signal"] is None:
            time.sleep(0.05)
            now = time.monotonic()
            dead = ended_child(children, now - start)
            if dead:
                failure, refused = dead
                break
            snap = monitor.snapshot()
            started = bool((snap["traffic"] or {}).get("started"))
            if started and started_after is None:
                started_after = monitor.elapsed(start, now)
                started_wall = now - start
            if started and not submitted and spec["orders"]["list"] and \
                    monitor.count_subscribers("/fleet/orders") > 0:
                monitor.submit([{"pick": p, "drop": d} for p, d in spec["orders"]["list"]])
                submitted = True
            if duration is not None and started_after is not None and \
                    monitor.elapsed(start, now) - started_after >= duration:
                break   # --duration counts from the fleet's start, as a run config's from the system up
            if started_after is None and now - start >= STARTUP_TIMEOUT:
                failure = (f"the fleet did not start within {STARTUP_TIMEOUT:g} s of its launch: "
                           f"{(snap['traffic'] or {}).get('reason') or 'no status from the traffic supervisor'}")
                break
            if show and now >= next_draw:
                next_draw = now + 2.0
                tr = snap["traffic"] or {}
                ms = snap["min_separation"]
                stalled = (snap.get("liveness") or {}).get("stalled")
                out.write(f"t={monitor.elapsed(start, now):6.1f}  {'running' if started else 'starting: ' + str(tr.get('reason'))}"
                          f"  orders {snap['orders']}  least sep {'-' if ms is None else f'{ms:.3f}'}"
                          f"  stops {snap['protective_stops']}  loop {tr.get('control_rate_hz', 0)} Hz"
                          f"{'  STALLED ' + stalled_text(stalled) if stalled else ''}\n")
                out.flush()
        snap = monitor.snapshot()
        ended = time.monotonic()  # the run ends with its loop, not after the teardown
        realtime = scheduling_report(children)  # while the children still run
        elapsed = monitor.elapsed(start, ended)
    finally:
        # The clock last: on simulated time the vehicles need it to brake to rest before they exit.
        stop_all([c for c in children if c.name != "clock"], 10.0)
        stop_all([c for c in children if c.name == "clock"], 10.0)
        if broker is not None:
            broker.stop()
        for fd in (watch_read, watch_write):
            if fd is not None:
                os.close(fd)
        if monitor is not None:
            monitor.close()
        restore_signals(old)
    if started_after is not None:   # the run's time is the fleet's, from its start
        elapsed = max(0.0, elapsed - started_after)
        wall = ended - start - started_wall
    else:
        wall = ended - start
    f = spec["fleet"]
    least = snap.get("min_separation")
    violated = least is not None and least < float(f["min_separation"]) - 1e-9
    kept = bool(log_dir) or violated or failure is not None
    if not kept:
        shutil.rmtree(logs, ignore_errors=True)
    tr = snap.get("traffic") or {}
    done = snap.get("orders_completed", 0)
    live = snap.get("liveness") or {}
    return {
        "config": spec["config"], "layout": spec["layout"], "agvs": len(spec["ids"]),
        "method": f["method"], "vehicles_per_process": int(f["vehicles_per_process"]),
        "regions": len(f.get("partition") or [None]),
        "handovers": sum(int((x or {}).get("handovers_in", 0)) for x in (tr.get("regions") or {}).values()),
        "replica_disagreements": sum(int((x or {}).get("disagreements", 0))
                                     for x in (tr.get("regions") or {}).values()),
        "replica_resyncs": sum(int((x or {}).get("resyncs", 0)) for x in (tr.get("regions") or {}).values()),
        "duration": round(elapsed, 3),
        "clock": "simulated" if f.get("real_time_factor") is not None else "wall",
        "wall_duration": round(wall, 3),
        "ended_by": ("signal " + signal.Signals(stop["signal"]).name) if stop["signal"] else
                    ("failure" if failure else "duration"),
        "orders_completed": done, "orders_failed": snap.get("orders_failed", 0),
        "orders_refused": snap.get("orders_refused", 0), "orders": snap.get("orders", {}),
        "throughput": done / elapsed if elapsed > 0 else 0.0,
        "min_separation": least, "min_separation_allowed": float(f["min_separation"]),
        "separation": float(f["separation"]),
        "protective_stops": snap.get("protective_stops", 0),
        "protective_stops_per_agv": snap.get("protective_stops_per_agv", {}),
        "safety_violated": bool(violated), "failure": failure, "refused_to_start": refused,
        # The simulator's checks (docs/fleet_design.md section 3) on the live fleet: no advance by
        # delta for the window W with an order is a deadlock, no progress of the order for W a livelock.
        "deadlock": bool(live.get("deadlock")), "livelock": bool(live.get("livelock")),
        "window": live.get("window"), "liveness_judged": bool(live.get("judged")),
        "stalled": [list(x) for x in live.get("stalled") or []],
        "longest_standstill": list(live.get("longest_standstill") or (None, 0.0)),
        "control_loop": {k: tr.get(k) for k in ("control_rate_hz", "step_ms_p50", "step_ms_p99",
                                                 "state_to_command_ms_p50", "state_to_command_ms_p99")},
        "started": bool(tr.get("started")),
        # When the traffic node reported itself started (every AGV heard, the first grants): the
        # run's seconds before it are the processes' start and DDS discovery, not traffic.
        "started_after": None if started_after is None else round(started_after, 3),
        "logs": str(logs) if kept else None,
        "pids": {c.name: c.proc.pid for c in children},
        "domain_id": int(os.environ.get("ROS_DOMAIN_ID", "0")),
        # control process -> its scheduling: "fifo 40", "other", "other (refused: WHY)" (docs/ros.md)
        "realtime": realtime,
    }
