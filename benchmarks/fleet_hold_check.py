"""Holding under stress: the safety campaign's instances with the field method's holds (docs/fleet_design.md
4.7) and give-ways (4.8) taken at every chance.

Instance k is the campaign's (`benchmarks/fleet_campaign.py`: random layout, fleet size, orders,
perturbations, all from seed k). Each gets a short run of the field method with
``HOLD_GAIN`` set to ``--gain`` (0: hold whenever H1-H5 allow, far more often than the default
4 s) and ``GIVE_WAY_GAIN`` to ``--give-way-gain`` (default -1e9: give way whenever G1-G7 allow,
even where it costs time) and the invariants checked after every step
(`FieldMethod.invariant_violations`, which include the holds'); every ``--long-every``-th instance
also a long run of 1.2 deadlock windows. Prints the counts: runs, runs in which holding was on
(N <= c), in which an AGV held and in which one gave way, holds, give-ways, collisions, runs with
an invariant violation, long runs, deadlocks, livelocks.

    .venv/bin/python benchmarks/fleet_hold_check.py --minutes 8 [--start 0] [--gain 0] [--give-way-gain -1e9]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

from fleet_campaign import admitted_instance, long_settings  # noqa: E402

from agv_graph_control.fleet import field_method  # noqa: E402
from agv_graph_control.fleet.simulator import FleetSettings, Simulator  # noqa: E402


def one_run(layout, n, k, settings, perturb, check):
    m = field_method.FieldMethod()
    sim = Simulator(layout, m, n, f"random:{k}", settings, perturb)
    bad = []
    for _ in range(int(round(settings.duration / settings.time_step))):
        sim.step()
        if check:
            v = m.invariant_violations()
            if v and not bad:
                bad.append(f"instance {k}, t={sim.state.t:.1f}: " + "; ".join(v))
    return sim.result(), m, bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=5.0)
    ap.add_argument("--start", type=int, default=0)
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds of a short run")
    ap.add_argument("--long-every", type=int, default=10)
    ap.add_argument("--gain", type=float, default=0.0, help="HOLD_GAIN for the runs (s; default 0)")
    ap.add_argument("--give-way-gain", type=float, default=-1e9,
                    help="GIVE_WAY_GAIN for the runs (s; default -1e9: at every chance)")
    ap.add_argument("--json", default="", help="write the counts here too")
    args = ap.parse_args(argv)
    field_method.HOLD_GAIN = args.gain
    field_method.GIVE_WAY_GAIN = args.give_way_gain
    settings = FleetSettings(duration=args.duration)
    c = {"first_seed": args.start, "gain": args.gain, "give_way_gain": args.give_way_gain, "runs": 0,
         "holding_on": 0, "runs_with_holds": 0, "holds": 0, "runs_with_give_ways": 0, "give_ways": 0,
         "collisions": 0, "invariant_runs": 0, "long_runs": 0, "long_runs_with_holds": 0,
         "long_runs_with_give_ways": 0,
         "deadlocks": 0, "livelocks": 0, "refused": 0, "examples": []}
    t_end = time.monotonic() + 60.0 * args.minutes
    k = args.start
    while time.monotonic() < t_end:
        inst = admitted_instance(k, args.duration, settings.separation)
        if inst is None:
            c["refused"] += 1
            k += 1
            continue
        layout, n, perturb = inst
        r, m, bad = one_run(layout, n, k, replace(settings, seed=k), perturb, True)
        c["runs"] += 1
        c["holding_on"] += int(m.holding)
        c["runs_with_holds"] += int(m.stats["holds"] > 0)
        c["holds"] += m.stats["holds"]
        c["runs_with_give_ways"] += int(m.stats["give_ways"] > 0)
        c["give_ways"] += m.stats["give_ways"]
        c["collisions"] += r.collisions
        c["invariant_runs"] += int(bool(bad))
        c["examples"].extend(bad[:1] if len(c["examples"]) < 5 else [])
        if k % args.long_every == 0 and m.holding:
            long, pl = long_settings(layout, n, k, settings, len(perturb))
            r2, m2, _ = one_run(layout, n, k, long, pl, False)
            c["long_runs"] += 1
            c["long_runs_with_holds"] += int(m2.stats["holds"] > 0)
            c["long_runs_with_give_ways"] += int(m2.stats["give_ways"] > 0)
            c["deadlocks"] += int(r2.deadlock)
            c["livelocks"] += int(r2.livelock)
            c["collisions"] += r2.collisions
            if r2.deadlock or r2.livelock or r2.collisions:
                c["examples"].append(f"instance {k} long: deadlock {r2.deadlock}, livelock {r2.livelock}, "
                                     f"collisions {r2.collisions}")
        k += 1
        c["next_seed"] = k
    print(json.dumps(c))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(c, fh)
    return 0


if __name__ == "__main__":
    sys.exit(main())
