"""Measure the ROS column of docs/benchmarks.md for the words of benchmarks/ros_words.txt.

Usage: ``flock /tmp/agv-heavy.lock .venv/bin/python benchmarks/ros_periods.py [--words FILE]
[--duration S] [--out JSON]``. Runs each word over ROS (`baselines.bench.add_ros_periods`: mode
pattern, tuning time_optimal, 200 Hz, under movement authorities), compares the lap with T* and
the simulated lap from the rows of an earlier ``bench_patterns.py --json`` run or of the page's
table (``--sim-from docs/benchmarks.md``), and writes JSON rows that ``bench_patterns.py --ros-from``
merges.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)

from agv_graph_control.baselines.bench import add_ros_periods, read_words  # noqa: E402
from agv_graph_control.grammar.words import parse_monotone  # noqa: E402


def sim_rows(path: str) -> dict:
    """word -> {t_star, ours_sim} from the table of a benchmark page."""
    out, head = {}, None
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            if not line.startswith("|"):
                continue
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if cells[0] == "word":
                if head is not None:  # the first table only (the page has two)
                    break
                head = cells
                continue
            if head is None or not cells[0].startswith("`"):
                continue
            t_star = cells[head.index("T*")].split(" ")[0]
            sim = cells[head.index("ours (sim)")]
            out[cells[0].strip("`")] = {"t_star": None if t_star == "-" else float(t_star),
                                        "ours_sim": None if sim == "-" else float(sim)}
    return out


def _cell(v):
    return "-" if v is None else f"{round(float(v), 4):g}"


def merge_into_page(path: str, doc: dict) -> None:
    """Write the ROS cells, the ROS note and the ROS findings line of ``doc`` into the page at ``path``."""
    from bench_patterns import ros_findings  # benchmarks/ is on sys.path when run as a script

    rows = {r["word"]: r for r in doc["rows"]}
    with open(path, encoding="utf-8") as fh:
        lines = fh.read().split("\n")
    head, out = None, []
    for line in lines:
        if line.startswith("| word") and head is None:
            head = [c.strip() for c in line.strip().strip("|").split("|")]
        elif head is not None and line.startswith("| `") and len(line.split("|")) - 2 == len(head):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            r = rows.get(cells[0].strip("`"))
            if r is not None:
                for key, col in (("ours_ros", "ours (ROS)"), ("ours_ros_over_t_star", "ROS/T*"),
                                 ("ours_ros_over_sim", "ROS/sim")):
                    cells[head.index(col)] = _cell(r.get(key))
                line = "| " + " | ".join(cells) + " |"
        elif line.startswith("## ") and head is not None:
            head = []  # past the first table
        out.append(line)
    text = "\n".join(out)
    note = (f"Measured on {doc['date']} under movement authorities (vehicles stopping from full speed within "
            f"0.0025, routes of 8 control periods: `baselines.ros_period.params_file`), each word until 4 laps "
            f"or {doc.get('duration', 60):g} s, 1-minute load average {doc['load_average_1min']:.1f} after the "
            f"runs, by `{doc['command']}` (merged into this page).")
    start = text.index("*ROS/sim* compares it with the simulated lap.")
    end = text.index("\n", start)
    text = text[:start] + "*ROS/sim* compares it with the simulated lap. " + note + text[end:]
    findings = ros_findings(list(rows.values()))
    fstart = text.index("* Over ROS,")
    fend = text.index("\n", fstart)
    text = text[:fstart] + findings[0] + text[fend:]
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--words", default=os.path.join(HERE, "ros_words.txt"))
    ap.add_argument("--sim-from", default=os.path.join(os.path.dirname(HERE), "docs", "benchmarks.md"))
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--tau", type=float, default=0.5)
    ap.add_argument("--separation", type=float, default=0.1)
    ap.add_argument("--out", default=os.path.join(HERE, "ros_periods.json"))
    ap.add_argument("--merge-only", action="store_true",
                    help="no runs: merge the JSON of --out into the page of --sim-from")
    args = ap.parse_args(argv)
    if args.merge_only:
        with open(args.out, encoding="utf-8") as fh:
            doc = json.load(fh)
        sims = sim_rows(args.sim_from)
        for r in doc["rows"]:  # ratios against the page's own columns
            sim = sims.get(r["word"], {})
            for key, ref in (("ours_ros_over_t_star", "t_star"), ("ours_ros_over_sim", "ours_sim")):
                r[key] = None if r.get("ours_ros") is None or not sim.get(ref) else r["ours_ros"] / sim[ref]
        merge_into_page(args.sim_from, doc)
        return 0
    sims = sim_rows(args.sim_from)
    rows = []
    for w in read_words(args.words):
        word = parse_monotone(w).text
        if word not in sims:
            print(f"{word}: not in the table of {args.sim_from}; skipped", file=sys.stderr)
            continue
        rows.append({"word": word, **sims[word]})
    t0 = time.time()
    add_ros_periods(rows, args.tau, args.separation, args.duration,
                    lambda i, n, what: print(f"[{i + 1}/{n}] {what}", file=sys.stderr, flush=True))
    for r in rows:
        print(f"{r['word']}: ROS {r.get('ours_ros')}, ROS/T* {r.get('ours_ros_over_t_star')}, "
              f"ROS/sim {r.get('ours_ros_over_sim')}, least separation {r.get('ours_ros_min_separation')}, "
              f"safety {'ok' if r.get('ours_ros_safety_ok') else 'violated'}")
    doc = {"command": "flock /tmp/agv-heavy.lock .venv/bin/python benchmarks/ros_periods.py " + " ".join(argv or sys.argv[1:]),
           "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
           "seconds": round(time.time() - t0, 1), "duration": args.duration, "load_average_1min": os.getloadavg()[0], "rows": rows}
    with open(args.out, "w", encoding="utf-8") as fh:
        json.dump(doc, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
