"""``agv bench fleet --ros``: the ROS fleet against the simulated one on the same instance.

For each fleet size N: one ROS run of the fleet (`agv_graph_control.nodes.fleet_runner.run_fleet`:
traffic supervisor, dispatcher, vehicles K per process) for T seconds and simulated runs of the
same instance (layout, start stations ``seed``, orders ``random:ORDER_SEED`` with N in flight,
method ``field``, the same settings). Both are counted over the same *running* time: the ROS run
from the instant its traffic node reported itself started (every AGV heard; the seconds before
are process start and DDS discovery), the simulated run for as many simulated seconds.

A lifelong fleet is sensitive to its timing: the simulated run itself completes a different
number of orders when one AGV is held for a few control periods once (measured on the warehouse,
N = 8, 600 s: 36 to 40 orders from a single 0.3 s hold of one AGV). So besides the unperturbed
run, ``spread`` simulated runs each hold one AGV (evenly chosen over the fleet) for
`SPREAD_HOLD` s at `SPREAD_AT` s — the size of a stall that a vehicle process sees on a busy
machine — and the ROS run is also compared with their mean and range.

Reported per N: orders completed and their rate in both, the ratios, the spread, the least
separation, protective stops, the control loop's rate and p99 step and state-to-command times,
and the CPU time of the fleet's processes per AGV and second.
"""

from __future__ import annotations

import resource
import tempfile
from dataclasses import replace
from pathlib import Path

SPREAD_HOLD = 0.3
"""Seconds one AGV is held (speed 0) in each perturbed simulated run."""
SPREAD_AT = 5.0
"""Simulated second at which the hold begins."""


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def bench_fleet_ros(specs, duration: float, *, seed: int = 0, order_seed: int = 1, spread: int = 8,
                    progress=None) -> list[dict]:
    """One row per fleet spec (`agv_graph_control.nodes.fleet_config.read_fleet_config`, one per size;
    see the module docstring). ``spread``: perturbed simulated runs per size (0: none)."""
    from agv_graph_control.fleet.simulator import FleetSettings, Perturbation, simulate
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
        step = 1.0 / float(f["control_rate"])
        startup = ros.get("started_after")
        # The summary's duration counts from the fleet's start (run_fleet); the row's from the launch.
        running = float(ros["duration"]) if startup is not None else 0.0
        t = running + startup if startup is not None else float(ros["duration"])
        # The simulated runs last as many whole control steps as the ROS run ran.
        sim_duration = max(step, round(running / step) * step)
        settings = replace(FleetSettings(), separation=float(f["separation"]), max_speed=float(f["max_speed"]),
                           max_acceleration=float(f["max_acceleration"]), dwell=float(f["dwell"]),
                           time_step=step, duration=sim_duration, seed=seed)
        if progress:
            progress(f"N = {n}: simulated run of {sim_duration:g} s, and {spread} perturbed ones")
        sim = simulate(str(f["graph"]), "field", agvs=int(n), orders=f"random:{order_seed}", settings=settings)
        held = sorted({(i * int(n)) // spread for i in range(spread)}) if spread > 0 else []
        perturbed = [simulate(str(f["graph"]), "field", agvs=int(n), orders=f"random:{order_seed}",
                              settings=settings,
                              perturbations=(Perturbation(agv=a, start=SPREAD_AT, duration=SPREAD_HOLD,
                                                          speed_factor=0.0),)).orders_completed
                     for a in held]
        ros_rate = ros["orders_completed"] / running if running > 0 else 0.0
        sim_rate = sim.orders_completed / sim.duration if sim.duration > 0 else 0.0
        counts = [sim.orders_completed] + perturbed
        mean = sum(counts) / len(counts)
        loop = ros["control_loop"] or {}
        rows.append({
            "agvs": int(n), "duration": round(t, 1), "vehicles_per_process": vehicles_per_process,
            "startup": startup, "running": round(running, 1),
            "ros_orders": ros["orders_completed"], "sim_orders": sim.orders_completed,
            "ros_throughput": round(ros_rate, 5), "sim_throughput": round(sim_rate, 5),
            "ratio": round(ros_rate / sim_rate, 3) if sim_rate > 0 else None,
            "sim_orders_perturbed": perturbed, "sim_orders_range": [min(counts), max(counts)],
            "sim_orders_mean": round(mean, 2),
            "ratio_to_mean": round(ros["orders_completed"] / mean, 3) if mean > 0 else None,
            "within_spread": min(counts) <= ros["orders_completed"] <= max(counts),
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
    head = ("| N | s (start-up) | orders ROS / sim | sim perturbed: range (mean) | throughput ROS / sim (1/s) | "
            "ratio / to the mean | least sep. (m) | stops | "
            "loop (Hz) | step p99 (ms) | state->cmd p50 / p99 (ms) | CPU per AGV |")
    out = [head, "|" + "---|" * 12]
    for r in rows:
        lo, hi = r["sim_orders_range"]
        out.append(f"| {r['agvs']} | {r['duration']:g} ({r['startup']}) | {r['ros_orders']} / {r['sim_orders']} | "
                   f"{lo}-{hi} ({r['sim_orders_mean']}) | "
                   f"{r['ros_throughput']:.4f} / {r['sim_throughput']:.4f} | {r['ratio']} / {r['ratio_to_mean']} | "
                   f"{r['min_separation'] if r['min_separation'] is None else round(r['min_separation'], 3)} | "
                   f"{r['protective_stops']} | {r['control_rate_hz']} | {r['step_ms_p99']} | "
                   f"{r['state_to_command_ms_p50']} / {r['state_to_command_ms_p99']} | "
                   f"{r['cpu_s_per_agv_s']} |")
    return "\n".join(out)
