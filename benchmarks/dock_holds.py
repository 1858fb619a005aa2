"""How long single docks last over ROS: the measurement behind the supervisor's ``dock_min_hold``.

Usage: ``flock /tmp/agv-heavy.lock .venv/bin/python benchmarks/dock_holds.py [--duration S]
[--budget S] [--out JSON]`` (resumable like ``ros_periods.py``: rerun until it exits 0). Runs
words over ROS (`baselines.ros_period.measure_ros_period`, recording kept) with the supervisor's
default ``dock_min_hold`` and reads from the recorded states every visit of a single dock
(`baselines.ros_period.single_dock_visits`): the transients next to a double dock (one AGV of a
pair arriving or leaving before the other), which ``dock_min_hold`` must drop, and the letters,
which it must keep. Also counts the reported events out of the word's order.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from agv_graph_control.baselines.ros_period import (measure_ros_period, out_of_order,  # noqa: E402
                                                    single_dock_visits)
from agv_graph_control.control.settings import SupervisorSettings  # noqa: E402
from agv_graph_control.grammar.words import parse_monotone  # noqa: E402
from agv_graph_control.recording import read_recording  # noqa: E402

#: (word, tuning, time_scale, rate_hz): words with double docks next to single ones or to each
#: other (where the transients are), chords and time-tuned, at the tests' and the demos' rates.
RUNS = [("(x1)(x1y2)", "chords", 1.0, 200.0), ("(x1)(x1y2)", "chords", 2.0, 50.0),
        ("(x1y2)(x2y1)", "time_optimal", 1.0, 200.0), ("(x1)(x1y2)(y2)(x3y2)", "chords", 1.0, 50.0),
        ("(x1y2)(x2y1)", "chords", 2.0, 50.0), ("(x1)(x1y2)(y2)(x3y2)", "chords", 2.0, 50.0)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=45.0)
    ap.add_argument("--budget", type=float, default=220.0)
    ap.add_argument("--dwell", type=float, default=0.5)
    ap.add_argument("--out", default=os.path.join(HERE, "dock_holds.json"))
    args = ap.parse_args(argv)
    try:
        with open(args.out, encoding="utf-8") as fh:
            doc = json.load(fh)
    except (OSError, ValueError):
        doc = {"rows": []}
    default_hold = SupervisorSettings().dock_min_hold
    done = {(r["word"], r["tuning"], r["time_scale"], r["rate_hz"]) for r in doc["rows"]}
    t0 = time.monotonic()
    for word, tuning, ts, rate in RUNS:
        if (word, tuning, ts, rate) in done:
            continue
        if time.monotonic() - t0 + args.duration + 25.0 > args.budget:
            break
        load0 = os.getloadavg()[0]
        extra = {"tuning": tuning}
        if tuning == "time_optimal":
            extra["pattern_separation"] = 0.1
        with tempfile.TemporaryDirectory() as tmp:
            rec = os.path.join(tmp, "run.jsonl")
            res = measure_ros_period(word, dwell=args.dwell, duration=args.duration, time_scale=ts, rate_hz=rate,
                                     min_separation=0.05 if tuning == "time_optimal" else 0.02, extra=extra,
                                     authority_horizon=-1.0 if tuning == "time_optimal" else None,
                                     dock_min_hold=default_hold, keep_recording=rec)
            visits = single_dock_visits(read_recording(rec), time_scale=ts)
        transients = sorted(d for _, d, pair, *_ in visits if pair and d < 0.5 * args.dwell)
        letters = sorted(d for _, d, _, *_ in visits if d >= 0.5 * args.dwell)
        row = {"word": word, "tuning": tuning, "time_scale": ts, "rate_hz": rate, "dwell": args.dwell,
               "dock_min_hold": default_hold, "load_before": round(load0, 2), "load_after": round(os.getloadavg()[0], 2),
               "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
               "pair_transients": [round(d, 4) for d in transients],
               "longest_pair_transient": max(transients, default=None),
               "other_short_visits": sorted(round(d, 4) for _, d, pair, *_ in visits if not pair and d < 0.5 * args.dwell),
               "short_visits_over_0.02": [(s, round(d, 4), b, a) for s, d, _, b, a in visits
                                          if 0.02 < d < 0.5 * args.dwell],
               "shortest_letter_visit": min(letters, default=None),
               "events": len(res.events), "spellings": res.laps,
               "out_of_order": out_of_order(res.events, parse_monotone(word).letters)}
        doc["rows"].append(row)
        print(json.dumps(row), flush=True)
        tmp_out = args.out + ".tmp"
        with open(tmp_out, "w", encoding="utf-8") as fh:
            json.dump(doc, fh, indent=1)
        os.replace(tmp_out, args.out)
    left = [r for r in RUNS if (r[0], r[1], r[2], r[3]) not in {(x["word"], x["tuning"], x["time_scale"], x["rate_hz"])
                                                                 for x in doc["rows"]}]
    if left:
        print(f"{len(left)} runs left: run again", file=sys.stderr)
        return 3
    return 0


if __name__ == "__main__":
    sys.exit(main())
