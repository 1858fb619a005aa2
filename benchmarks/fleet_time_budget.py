"""Where the AGV time goes: a breakdown of every AGV's time, per method, on one instance family.

For every step and every AGV the state after the step is classified:

* ``dwelling``: the dwell at a pick or drop station;
* ``idle``: no order (between an order's end and the next one's assignment: never in the
  closed system, kept for completeness);
* ``moving``: speed > 0 with a pending goal;
* ``wait_docked``: standing at the station it last left (its leg not started; for the field
  method also on that station's spur, at the stop line where it creeps to, 4.6), with the
  field method's reason where it is known: ``goal_held`` (its target station is held by another
  AGV), ``refused`` (its last reservation attempt was refused and the reserved set did not
  change since; ``refused_direction``/``refused_capacity``/``refused_guard`` when the reason
  was recorded), ``frozen``, ``other`` (a step in which it could still be granted);
* ``wait_away``: standing anywhere else with a pending goal (stop lines, following gaps, holds).

Per leg (from the end of one dwell to the arrival at the next goal): the distance driven and
the shortest distance between the two stations (``stretch`` = driven / shortest, over all legs),
and the moving time against the ideal rest-to-rest time of the driven distance (``d / v +
v / a`` at v = v_max, a = a_max: the time lost to slowing down, margins, stop lines and
following, ``slow``).

Run: ``python benchmarks/fleet_time_budget.py --graph loop_spurs --agvs 2 --methods field,pibt
--duration 1200 --seeds 0,1,2,3,4`` (prints one table; ``--json FILE`` writes the numbers).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import replace

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from agv_graph_control.fleet import FleetLayout, Simulator, make_method  # noqa: E402
from agv_graph_control.fleet.lanes import rest_to_rest_time  # noqa: E402
from agv_graph_control.fleet.simulator import FleetSettings  # noqa: E402

CATEGORIES = ("moving", "wait_docked", "wait_away", "dwelling", "idle")


def _field_reason(method, state, i: int) -> str:
    """The field method's reason for docked AGV ``i`` standing (see the module docstring)."""
    target = int(method.override[i]) if method.override[i] >= 0 else int(state.goal[i])
    if target < 0:
        return "other"
    h = int(method.holder[target])
    if h >= 0 and h != i:
        return "goal_held"
    if getattr(method, "_frozen", False):
        return "frozen"
    if method.tried_version[i] == method.version:
        why = getattr(method, "_last_refusal", {}).get(i)
        return "refused_" + why if why else "refused"
    return "other"


def _record_refusals(method) -> None:
    """Wrap the field method's ``_try`` to keep the reason of each AGV's last refusal."""
    method._last_refusal = {}
    inner = method._try

    def tried(i, *args, **kwargs):
        ok = inner(i, *args, **kwargs)
        if not ok:
            method._last_refusal[i] = getattr(method, "_why", None)
        return ok

    method._try = tried


def run_one(layout: FleetLayout, method_name: str, agvs: int, seed: int, duration: float,
            method_kwargs=None) -> dict:
    settings = FleetSettings(duration=duration, seed=seed)
    method = make_method(method_name, **(method_kwargs or {}))
    if method_name == "field":
        _record_refusals(method)
    sim = Simulator(layout, method, agvs, f"random:{seed}", settings)
    st = sim.state
    s = sim.settings
    n = agvs
    time_in = {c: 0.0 for c in CATEGORIES}
    docked_reason: dict[str, float] = {}
    leg_start_vertex = st.at_vertex().copy()
    leg_odo = sim.odometer.copy()
    leg_moving = np.zeros(n)
    legs = {"count": 0, "driven": 0.0, "shortest": 0.0, "moving_time": 0.0, "ideal_time": 0.0}
    was_dwelling = st.dwelling.copy()
    dt = s.time_step
    steps = int(round(duration / dt))
    is_field = method_name == "field"
    for _ in range(steps):
        sim.step()
        here = st.at_vertex()
        pending = (st.goal >= 0) & ~st.dwelling
        moving = pending & (np.abs(st.speed) > 1e-9)
        still = pending & ~moving
        docked = still & (here == leg_start_vertex)
        if is_field and getattr(method, "creep", False):
            # Waiting on its own spur at the stop line (creep, docs/fleet_design.md 4.6): docked.
            docked |= still & ~method.in_flight & (method.docked_at == leg_start_vertex)
        time_in["moving"] += dt * np.count_nonzero(moving)
        time_in["dwelling"] += dt * np.count_nonzero(st.dwelling)
        time_in["idle"] += dt * np.count_nonzero((st.goal < 0) & ~st.dwelling)
        time_in["wait_docked"] += dt * np.count_nonzero(docked)
        time_in["wait_away"] += dt * np.count_nonzero(still & ~docked)
        leg_moving[moving] += dt
        if is_field:
            for i in np.flatnonzero(docked):
                r = _field_reason(method, st, int(i))
                docked_reason[r] = docked_reason.get(r, 0.0) + dt
        arrived = st.dwelling & ~was_dwelling
        for i in np.flatnonzero(arrived):
            i = int(i)
            v0, v1 = int(leg_start_vertex[i]), int(here[i])
            driven = float(sim.odometer[i] - leg_odo[i])
            if v0 >= 0 and v1 >= 0 and v0 != v1:
                legs["count"] += 1
                legs["driven"] += driven
                legs["shortest"] += float(layout.distance[v0, v1])
                legs["moving_time"] += float(leg_moving[i])
                legs["ideal_time"] += float(rest_to_rest_time(driven, s.max_speed,
                                                              s.max_acceleration))
        ended = was_dwelling & ~st.dwelling
        leg_start_vertex[ended] = here[ended]
        leg_odo[ended] = sim.odometer[ended]
        leg_moving[ended] = 0.0
        was_dwelling = st.dwelling.copy()
    res = sim.result()
    total = n * duration
    return {"method": method_name, "seed": seed, "orders": res.orders_completed,
            "throughput": res.throughput, "collisions": res.collisions, "deadlock": res.deadlock,
            "share": {c: time_in[c] / total for c in CATEGORIES},
            "docked_reason": {k: v / total for k, v in docked_reason.items()},
            "legs": legs, "extra": res.extra}


def summarize(runs: list[dict]) -> dict:
    out = {"orders": sum(r["orders"] for r in runs),
           "throughput": float(np.mean([r["throughput"] for r in runs])),
           "collisions": sum(r["collisions"] for r in runs),
           "deadlocks": sum(bool(r["deadlock"]) for r in runs)}
    for c in CATEGORIES:
        out[c] = float(np.mean([r["share"][c] for r in runs]))
    keys = sorted({k for r in runs for k in r["docked_reason"]})
    out["docked_reason"] = {k: float(np.mean([r["docked_reason"].get(k, 0.0) for r in runs]))
                            for k in keys}
    legs = {k: sum(r["legs"][k] for r in runs) for k in runs[0]["legs"]}
    out["legs"] = legs["count"]
    out["stretch"] = legs["driven"] / legs["shortest"] if legs["shortest"] else float("nan")
    out["slow"] = legs["moving_time"] / legs["ideal_time"] if legs["ideal_time"] else float("nan")
    out["mean_leg_driven"] = legs["driven"] / max(legs["count"], 1)
    out["mean_leg_shortest"] = legs["shortest"] / max(legs["count"], 1)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--graph", default="loop_spurs")
    ap.add_argument("--agvs", type=int, default=2)
    ap.add_argument("--methods", default="field,pibt")
    ap.add_argument("--duration", type=float, default=1200.0)
    ap.add_argument("--seeds", default="0,1,2,3,4")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    layout = FleetLayout(args.graph)
    seeds = [int(x) for x in args.seeds.split(",") if x]
    table = {}
    for m in [x for x in args.methods.split(",") if x]:
        runs = [run_one(layout, m, args.agvs, sd, args.duration) for sd in seeds]
        table[m] = {"summary": summarize(runs), "runs": runs}
        sm = table[m]["summary"]
        print(f"{args.graph} N={args.agvs} {m}: orders {sm['orders']} thr {sm['throughput']:.4f} "
              f"moving {sm['moving']:.3f} wait_docked {sm['wait_docked']:.3f} "
              f"wait_away {sm['wait_away']:.3f} dwelling {sm['dwelling']:.3f} "
              f"stretch {sm['stretch']:.3f} slow {sm['slow']:.3f} legs {sm['legs']} "
              f"leg {sm['mean_leg_driven']:.1f}/{sm['mean_leg_shortest']:.1f} m "
              f"coll {sm['collisions']} dl {sm['deadlocks']}", flush=True)
        if sm["docked_reason"]:
            print("   docked: " + ", ".join(f"{k} {v:.3f}" for k, v in sm["docked_reason"].items()),
                  flush=True)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"graph": args.graph, "agvs": args.agvs, "duration": args.duration,
                       "seeds": seeds, "methods": table}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
