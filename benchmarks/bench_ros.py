"""Benchmark of the ROS system: control rate, state-to-command latency, CPU per node.

Runs the circulating system (vehicles x, y and the supervisor, each its own
process, on an isolated ROS_DOMAIN_ID with localhost discovery) at each rate
and measures, over a window after a warm-up:

* the achieved state and command rates per vehicle (commands counted by a
  probe subscriber and by the vehicle itself);
* the state-to-command latency, median and p99, as the vehicle sees it: from
  the stamp of the state a command answers (copied into the command's header by
  the supervisor) to the command's receipt;
* the CPU time of each node process (``/proc/<pid>/stat``), in % of one core;
* where the latency goes: the supervisor's own step (a state's receipt to its
  command's publication, from the supervisor's diagnostics) and one transport
  hop (a state's stamp to its receipt by the probe).

Usage: ``python benchmarks/bench_ros.py [--rates 50 200] [--window 10] [--transports ...] [--json]``.
Targets (issue 3): 200 Hz held within 1 %, p99 latency <= 2 ms on loopback.

``--transports`` (issue 17) runs the same measurement, side by side, over several ways of
carrying the messages: ``default`` (Fast DDS's builtin transports: shared memory between the
processes of one host, UDP beside it), ``udp`` (``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``: UDP
loopback only), ``shm`` (``FASTDDS_BUILTIN_TRANSPORTS=SHM``: shared memory only) and
``composed`` (the two vehicles and the supervisor as nodes of one process, one executor, as
``agv run --compose`` runs them: rclpy has no intra-process shortcut, so the messages still go
through the middleware, within one participant).

``--executors`` (issue 17) runs each of those with each executor of the nodes
(``AGV_EXECUTOR``, `agv_graph_control.nodes.common.make_executor`): ``events`` (rclpy's
``EventsExecutor``, the default) and ``single`` (rclpy's ``SingleThreadedExecutor``). The probe of
this benchmark always spins the events executor. The load average is printed before each variant.

``--scheduling`` (issues 13 and 17) runs each variant under each scheduling of the node processes
(their ``realtime_priority``, `agv_graph_control.control.realtime.Scheduling.parse`): e.g.
``--scheduling "fifo 40" other`` measures real-time against normal scheduling side by side; what each
process actually ran under is reported (`agv_graph_control.nodes.realtime.observed`).
``--busy-loops N`` runs N busy processes (``while True: pass``, nice 0) beside the whole benchmark,
ended by their PIDs, for a loaded machine on purpose. The probe always runs at normal priority.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import tempfile
import threading
import time

from agv_graph_control.control.realtime import DEFAULT as DEFAULT_SCHEDULING, Scheduling
from agv_graph_control.nodes.common import DEFAULT_EXECUTOR, EXECUTOR_ENV, EXECUTORS
from agv_graph_control.process_client import ProcessGroup

NODES = (("vehicle", "vehicle_x", {"agv_id": "x", "initial_edge": "e1", "initial_position": 0.2}),
         ("vehicle", "vehicle_y", {"agv_id": "y", "initial_edge": "e1", "initial_position": 0.6}),
         ("supervisor", "supervisor", {"mode": "circulating", "min_separation": 0.1}))


def _cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


#: --transports: the Fast DDS builtin transports each one sets (None: as it is).
TRANSPORTS = {"default": None, "udp": "UDPv4", "shm": "SHM", "composed": None}


def composed_command(rate: float, log_dir: str, extra: dict | None = None) -> list[str]:
    """The three nodes of `NODES` as one process (``agv run --compose``'s `agv_graph_control.nodes.composed`)."""
    params = {name: {"ros__parameters": {"rate_hz": float(rate), **p, **(extra or {})}} for _, name, p in NODES}
    path = os.path.join(log_dir, "composed.yaml")
    with open(path, "w") as f:
        json.dump(params, f)  # JSON is YAML
    return [sys.executable, "-m", "agv_graph_control.nodes.composed", "--nodes",
            ",".join(f"{k}:{n}" for k, n, _ in NODES), "--ros-args", "--params-file", path]


def measure(rate: float, warmup: float, window: float, transport: str = "default",
            executor: str = "single", scheduling: str = DEFAULT_SCHEDULING.text) -> dict:
    """Run the system at ``rate`` Hz over ``transport`` (`TRANSPORTS`), its nodes spun by ``executor``
    (`agv_graph_control.nodes.common.EXECUTORS`) under ``scheduling`` (``fifo 40``, ``other``: their
    ``realtime_priority``), and return the measured figures."""
    from agv_graph_control.nodes.realtime import observed
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from agv_graph_control.nodes.common import QOS, make_executor

    load_before = os.getloadavg()[0]
    log_dir = tempfile.mkdtemp(prefix=f"bench-ros-{int(rate)}-{transport}-{executor}-")
    saved = os.environ.get("FASTDDS_BUILTIN_TRANSPORTS")
    saved_executor = os.environ.get(EXECUTOR_ENV)
    os.environ[EXECUTOR_ENV] = executor
    if TRANSPORTS[transport] is None:
        os.environ.pop("FASTDDS_BUILTIN_TRANSPORTS", None)
    else:
        os.environ["FASTDDS_BUILTIN_TRANSPORTS"] = TRANSPORTS[transport]
    group = ProcessGroup(log_dir)
    sched = Scheduling.parse(scheduling)
    extra = {"realtime_priority": sched.priority}
    if transport == "composed":
        procs = [(group.start(composed_command(rate, log_dir, extra), "composed"), "composed")]
    else:
        procs = [(group.node(k, n, {"rate_hz": float(rate), **p, **extra}), n) for k, n, p in NODES]
    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx)
    node = rclpy.create_node("bench_probe", context=ctx)
    counts = {}
    status = {}
    lock = threading.Lock()
    counting = threading.Event()

    def counter(topic):
        counts[topic] = 0

        def cb(_msg):
            if counting.is_set():
                with lock:
                    counts[topic] += 1
        return cb

    supervisor_diag = {}
    hop = []  # one-hop transport latency: a vehicle's state stamp to its receipt here (ms)

    def on_diag(msg):
        for st in msg.status:
            if st.name == "agv_graph_control/supervisor":
                supervisor_diag.update({kv.key: kv.value for kv in st.values})

    def on_state(msg, count=None):
        if counting.is_set():
            sent = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            with lock:
                hop.append((node.get_clock().now().nanoseconds - sent) * 1e-6)
        count(msg)

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, QOS["diagnostics"])
    for i in "xy":
        node.create_subscription(JointState, f"/agv/{i}/state",
                                 lambda m, c=counter(f"{i}/state"): on_state(m, c), QOS["sensor"])
        node.create_subscription(JointState, f"/agv/{i}/cmd", counter(f"{i}/cmd"), QOS["command"])
        node.create_subscription(String, f"/agv/{i}/status",
                                 lambda m, i=i: status.__setitem__(i, json.loads(m.data)), QOS["latched"])
    # The probe is an instrument: the cheaper executor, whatever the nodes run (its hop figure
    # includes its own wake-up).
    ex = make_executor(context=ctx, kind="events")
    ex.add_node(node)
    stop = threading.Event()
    th = threading.Thread(target=lambda: [ex.spin_once(timeout_sec=0.05) for _ in iter(stop.is_set, True)],
                          daemon=True)
    th.start()
    try:
        time.sleep(warmup)
        ran_under = {n: observed(p.pid) for p, n in procs}
        cpu0 = {n: _cpu_seconds(p.pid) for p, n in procs}
        counting.set()
        t0 = time.monotonic()
        time.sleep(window)
        counting.clear()
        elapsed = time.monotonic() - t0
        cpu1 = {n: _cpu_seconds(p.pid) for p, n in procs}
        time.sleep(1.2)  # one more status (they are refreshed every second)
        alive = {n: p.poll() is None for p, n in procs}
    finally:
        stop.set()
        th.join(timeout=5)
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        group.stop_all(timeout=10.0)
        if saved is None:
            os.environ.pop("FASTDDS_BUILTIN_TRANSPORTS", None)
        else:
            os.environ["FASTDDS_BUILTIN_TRANSPORTS"] = saved
        if saved_executor is None:
            os.environ.pop(EXECUTOR_ENV, None)
        else:
            os.environ[EXECUTOR_ENV] = saved_executor

    def num(v):
        try:
            return float(v)
        except (TypeError, ValueError):
            return None

    hop_ms = sorted(hop)
    out = {"rate_hz": rate, "transport": transport, "executor": executor, "scheduling": sched.text,
           "ran_under": ran_under, "load_average_1min": load_before,
           "window_s": round(elapsed, 3), "all_alive": all(alive.values()),
           "supervisor_step_ms_p50": num(supervisor_diag.get("step_latency_ms_p50")),
           "supervisor_step_ms_p99": num(supervisor_diag.get("step_latency_ms_p99")),
           "state_hop_ms_p50": round(hop_ms[len(hop_ms) // 2], 4) if hop_ms else None,
           "state_hop_ms_p99": round(hop_ms[int(0.99 * (len(hop_ms) - 1))], 4) if hop_ms else None,
           "cpu_percent": {n: round(100.0 * (cpu1[n] - cpu0[n]) / elapsed, 1) for n in cpu0}}
    for i in "xy":
        st = status.get(i, {})
        out[i] = {"state_hz": round(counts[f"{i}/state"] / elapsed, 2),
                  "cmd_hz_probe": round(counts[f"{i}/cmd"] / elapsed, 2),
                  "cmd_hz_vehicle": st.get("cmd_rate_hz"),
                  "latency_ms_p50": st.get("cmd_latency_ms_p50"),
                  "latency_ms_p99": st.get("cmd_latency_ms_p99"),
                  "refused": st.get("refused")}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rates", type=float, nargs="+", default=[50.0, 200.0])
    ap.add_argument("--warmup", type=float, default=3.0)
    ap.add_argument("--window", type=float, default=10.0)
    ap.add_argument("--transports", nargs="+", default=["default"], choices=sorted(TRANSPORTS),
                    help="run each rate over each of these, side by side (default: default)")
    ap.add_argument("--executors", nargs="+", default=[DEFAULT_EXECUTOR], choices=EXECUTORS,
                    help="spin the nodes with each of these (AGV_EXECUTOR), side by side (default: "
                         f"{DEFAULT_EXECUTOR})")
    ap.add_argument("--scheduling", nargs="+", default=[DEFAULT_SCHEDULING.text], metavar="SCHED",
                    help="run each variant with the node processes under each of these ('fifo 40', 'other'), "
                         f"side by side (default: {DEFAULT_SCHEDULING.text}, the nodes' default)")
    ap.add_argument("--busy-loops", type=int, default=0, metavar="N",
                    help="N busy processes beside the benchmark (a loaded machine), ended by PID")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    try:
        schedulings = [Scheduling.parse(x).text for x in args.scheduling]
    except ValueError as exc:
        print(f"--scheduling: {exc}", file=sys.stderr)
        return 2
    if args.busy_loops < 0:
        print("--busy-loops: give a number of busy processes >= 0", file=sys.stderr)
        return 2
    if args.window < 5.0 or args.warmup <= 0 or any(r <= 0 or r > 2000 for r in args.rates):
        print("--window >= 5 s (the vehicles' latency window), --warmup > 0, rates in (0, 2000]",
              file=sys.stderr)
        return 2
    from domain_coordinator import domain_id

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    load = os.getloadavg()[0]
    results = []
    with contextlib.ExitStack() as stack:
        if "ROS_DOMAIN_ID" not in os.environ:
            os.environ["ROS_DOMAIN_ID"] = str(stack.enter_context(domain_id()))
        if args.busy_loops:
            from agv_graph_control.testing.pytest_plugin import busy_loop

            busy = ProcessGroup(tempfile.mkdtemp(prefix="bench-ros-busy-"))
            stack.callback(busy.stop_all, 5.0)
            for k in range(args.busy_loops):
                busy.start([sys.executable, "-c", busy_loop(os.getpid())], f"busy{k}")
        for r in args.rates:
            for tr in args.transports:
                for ex in args.executors:
                    for sc in schedulings:
                        results.append(measure(r, args.warmup, args.window, tr, ex, sc))
    if args.json:
        print(json.dumps({"load_average_1min": load, "results": results}))
        return 0
    print(f"ROS system benchmark (loopback, {os.cpu_count()} cores, window {args.window:g} s)")
    print(f"load average before the run: {load:.2f} (1 min); {args.busy_loops} busy loops beside it")
    print(f"{'rate':>6} {'transport':>9} {'executor':>8} {'sched':>7} {'AGV':>3} {'state Hz':>9} {'cmd Hz':>8} "
          f"{'held':>7} {'veh. cmd Hz':>11} {'lat p50 ms':>10} {'lat p99 ms':>10}")
    for res in results:
        for i in "xy":
            d = res[i]
            held = 100.0 * d["cmd_hz_probe"] / res["rate_hz"]
            p50 = "-" if d["latency_ms_p50"] is None else f"{d['latency_ms_p50']:.3f}"
            p99 = "-" if d["latency_ms_p99"] is None else f"{d['latency_ms_p99']:.3f}"
            vc = "-" if d["cmd_hz_vehicle"] is None else f"{d['cmd_hz_vehicle']:.2f}"
            print(f"{res['rate_hz']:6.0f} {res['transport']:>9} {res['executor']:>8} {res['scheduling']:>7} {i:>3} "
                  f"{d['state_hz']:9.2f} {d['cmd_hz_probe']:8.2f} "
                  f"{held:6.2f}% {vc:>11} {p50:>10} {p99:>10}")
        cpu = ", ".join(f"{n} {v:.1f}%" for n, v in res["cpu_percent"].items())
        print(f"{'':6} CPU (% of one core): {cpu}; load average before this variant "
              f"{res['load_average_1min']:.2f}; ran under: "
              f"{', '.join(f'{n} {v}' for n, v in res['ran_under'].items())}")

        def ms(v):
            return "-" if v is None else f"{v:.3f}"
        print(f"{'':6} supervisor step (state received -> command published) p50 "
              f"{ms(res['supervisor_step_ms_p50'])} ms, p99 {ms(res['supervisor_step_ms_p99'])} ms; "
              f"one transport hop (state stamp -> probe) p50 {ms(res['state_hop_ms_p50'])} ms, "
              f"p99 {ms(res['state_hop_ms_p99'])} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
