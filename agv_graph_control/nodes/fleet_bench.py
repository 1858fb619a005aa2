"""``agv bench fleet --ros``: the ROS fleet against the simulated one on the same instance.

For each fleet size N: one ROS run of the fleet (`agv_graph_control.nodes.fleet_runner.run_fleet`:
traffic supervisor, dispatcher, vehicles K per process) for T seconds and one simulated run
of the same instance (layout, start stations ``seed``, orders ``random:ORDER_SEED`` with N in
flight, method ``field``, the same settings) for T simulated seconds. Reported per N: orders
completed and their rate (orders / T in both, so that the two are compared alike), the ratio,
the least separation, protective stops, the control loop's rate and p99 step and
state-to-command times, and the CPU time of the fleet's processes per AGV and second.
"""

from __future__ import annotations

import resource
import tempfile
from dataclasses import replace
from pathlib import Path


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def bench_fleet_ros(specs, duration: float, *, seed: int = 0, order_seed: int = 1, progress=None) -> list[dict]:
    """One row per fleet spec (`agv_graph_control.nodes.fleet_config.read_fleet_config`, one per size;
    see the module docstring)."""
    from agv_graph_control.fleet.simulator import FleetSettings, simulate
    from agv_graph_control.nodes.fleet_runner import run_fleet
    from agv_graph_control.nodes.runner import ros_environment

    rows = []
    for spec in specs:
        n = len(spec["ids"])
        vehicles_per_process = int(spec["fleet"]["vehicles_per_process"])
        with tempfile.TemporaryDirectory(prefix="agv-fleet-bench-") as tmp:
            f = spec["fleet"]
            if progress:
                progress(f"N = {n}: ROS run of {duration:g} s")
            cpu0 = _children_cpu()
            with ros_environment():
                ros = run_fleet(spec, duration, show=False, log_dir=str(Path(tmp) / "logs"))
            cpu = _children_cpu() - cpu0
        settings = replace(FleetSettings(), separation=float(f["separation"]), max_speed=float(f["max_speed"]),
                           max_acceleration=float(f["max_acceleration"]), dwell=float(f["dwell"]),
                           time_step=1.0 / float(f["control_rate"]), duration=float(duration), seed=seed)
        if progress:
            progress(f"N = {n}: simulated run of {duration:g} s")
        sim = simulate(str(f["graph"]), "field", agvs=int(n), orders=f"random:{order_seed}", settings=settings)
        t = ros["duration"]
        ros_rate = ros["orders_completed"] / t if t > 0 else 0.0
        sim_rate = sim.orders_completed / sim.duration if sim.duration > 0 else 0.0
        loop = ros["control_loop"] or {}
        rows.append({
            "agvs": int(n), "duration": round(t, 1), "vehicles_per_process": vehicles_per_process,
            "ros_orders": ros["orders_completed"], "sim_orders": sim.orders_completed,
            "ros_throughput": round(ros_rate, 5), "sim_throughput": round(sim_rate, 5),
            "ratio": round(ros_rate / sim_rate, 3) if sim_rate > 0 else None,
            "min_separation": ros["min_separation"], "min_separation_allowed": ros["min_separation_allowed"],
            "sim_min_separation": sim.min_separation, "safety_violated": ros["safety_violated"],
            "protective_stops": ros["protective_stops"], "failure": ros["failure"],
            "control_rate_hz": loop.get("control_rate_hz"), "target_rate_hz": float(f["control_rate"]),
            "step_ms_p99": loop.get("step_ms_p99"),
            "state_to_command_ms_p50": loop.get("state_to_command_ms_p50"),
            "state_to_command_ms_p99": loop.get("state_to_command_ms_p99"),
            "cpu_s_per_agv_s": round(cpu / (t * n), 4) if t > 0 else None,
        })
    return rows


def format_rows(rows) -> str:
    head = ("| N | s | orders ROS / sim | throughput ROS / sim (1/s) | ratio | least sep. (m) | stops | "
            "loop (Hz) | step p99 (ms) | state->cmd p50 / p99 (ms) | CPU per AGV |")
    out = [head, "|" + "---|" * 11]
    for r in rows:
        out.append(f"| {r['agvs']} | {r['duration']:g} | {r['ros_orders']} / {r['sim_orders']} | "
                   f"{r['ros_throughput']:.4f} / {r['sim_throughput']:.4f} | {r['ratio']} | "
                   f"{r['min_separation'] if r['min_separation'] is None else round(r['min_separation'], 3)} | "
                   f"{r['protective_stops']} | {r['control_rate_hz']} | {r['step_ms_p99']} | "
                   f"{r['state_to_command_ms_p50']} / {r['state_to_command_ms_p99']} | "
                   f"{r['cpu_s_per_agv_s']} |")
    return "\n".join(out)
