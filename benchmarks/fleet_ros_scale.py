#!/usr/bin/env python3
"""Measure the ROS fleet at a given size and layout of processes: one `agv run` per variant.

Each variant is a fleet config written from the warehouse demo's settings with the fleet size,
the vehicles per process, the vehicle rate and the regions overridden; it runs for --duration s
(real processes, this shell's ROS_DOMAIN_ID) and the script prints, per variant, the orders done,
the protective stops, the least separation, the supervisor's loop (rate, step p99,
state-to-command p99), the hand-overs and the CPU-seconds of the whole run (`getrusage` of the
`agv run` child and everything it waited for), with the machine's load average before it.
Prints measured figures only; asserts nothing. Run it under the shared lock on a shared machine:

    flock /tmp/agv-heavy.lock .venv/bin/python benchmarks/fleet_ros_scale.py \
        --agvs 16 --variants 4:20:1,8:10:1,8:10:2 --duration 60

A variant is K:RATE:REGIONS (vehicles per process, vehicle Hz, regions).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def run_variant(agvs: int, per_process: int, rate: float, regions: int, duration: float, workdir: Path) -> dict:
    import yaml

    demo = yaml.safe_load((REPO / "config" / "fleet_demo.yaml").read_text())
    demo["fleet"].update(agvs=agvs, vehicles_per_process=per_process, vehicle_rate=rate, regions=regions)
    demo["orders"]["in_flight"] = agvs
    cfg = workdir / f"fleet_{agvs}_{per_process}_{rate:g}_{regions}.yaml"
    cfg.write_text(yaml.safe_dump(demo))
    load = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "agv_graph_control.cli.main", "run", str(cfg), "--duration",
                           str(duration), "--json", "--no-monitor"], capture_output=True, text=True,
                          timeout=duration + 120)
    wall = time.monotonic() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    try:
        s = json.loads(proc.stdout)
    except ValueError:
        return {"error": (proc.stderr or proc.stdout)[-400:], "load": load}
    loop = s.get("control_loop") or {}
    return {"agvs": agvs, "per_process": per_process, "vehicle_hz": rate, "regions": regions, "load": round(load, 1),
            "orders": s.get("orders_completed"), "stops": s.get("protective_stops"),
            "min_sep": None if s.get("min_separation") is None else round(s["min_separation"], 3),
            "safety_violated": s.get("safety_violated"), "handovers": s.get("handovers"),
            "rate_hz": loop.get("control_rate_hz"), "step_p99_ms": loop.get("step_ms_p99"),
            "state_cmd_p99_ms": loop.get("state_to_command_ms_p99"),
            "cpu_s": round(cpu, 1), "wall_s": round(wall, 1),
            "cpu_per_agv_s": round(cpu / (agvs * max(wall, 1e-9)), 3)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--agvs", type=int, default=16)
    ap.add_argument("--variants", default="4:20:1", help="comma-separated K:RATE:REGIONS (default %(default)s)")
    ap.add_argument("--duration", type=float, default=60.0)
    args = ap.parse_args(argv)
    variants = []
    for v in args.variants.split(","):
        k, rate, regions = v.split(":")
        variants.append((int(k), float(rate), int(regions)))
    with tempfile.TemporaryDirectory(prefix="agv-scale-") as tmp:
        for k, rate, regions in variants:
            r = run_variant(args.agvs, k, rate, regions, args.duration, Path(tmp))
            print(json.dumps(r), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
