"""Regenerate docs/benchmarks.md: T*, our pattern periods and blocking-zone control for benchmarks/words.txt.

Run by ``make bench`` (``.venv/bin/python benchmarks/bench_patterns.py``); options:
``--tau T --separation D --out FILE --json FILE --ros-words FILE --ros-duration S --ros-from JSON...
--chords-from PAGE``. Prints the table and writes the markdown page with the machine it ran on.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)

from agv_graph_control.baselines.bench import (RADII, TARGET, bench_words, explain,  # noqa: E402
                                               format_table, read_words, split, zone_comparison)
from agv_graph_control.grammar.symbols import SYMBOLS  # noqa: E402

ROS_KEYS = ("ours_ros", "ours_ros_over_t_star", "ours_ros_min_separation", "ours_ros_safety_ok")


def merge_ros(rows, paths) -> None:
    """Take the ROS columns of each word from JSON rows written by ``agv bench patterns --ros --json``."""
    for path in paths:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
        for old in data.get("rows", data) if isinstance(data, dict) else data:
            for row in rows:
                if row["word"] == old["word"] and "ours_ros" in old:
                    row.update({k: old.get(k) for k in ROS_KEYS})
                    row["ours_ros_over_sim"] = (None if old.get("ours_ros") is None or row.get("ours_sim") is None
                                                else old["ours_ros"] / row["ours_sim"])


def chords_from_page(rows, path) -> str:
    """Fill the chord column from an earlier page's table (the chord controller unchanged); its date."""
    with open(path, encoding="utf-8") as fh:
        text = fh.read()
    date = next((ln.split(" on ", 1)[1].split(" in ")[0] for ln in text.splitlines() if ln.startswith("Generated")),
                "an earlier run")
    head = None
    for line in text.splitlines():
        if not line.startswith("|"):
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells[0] == "word":
            head = cells
            continue
        if head is None or not cells[0].startswith("`") or "chords (retimed)" not in head:
            continue
        word = cells[0].strip("`")
        val = cells[head.index("chords (retimed)")]
        for row in rows:
            if row["word"] == word and val not in ("-", ""):
                row["chords_retimed"] = float(val)
                row["chords_over_t_star"] = None if row["t_star"] is None else float(val) / row["t_star"]
                row["chords_reason"] = f"from the benchmark page of {date}"
    return date


def machine() -> str:
    cpu = platform.processor() or "unknown CPU"
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import numpy
    import scipy

    return (f"{platform.system()} {platform.release()} on {platform.machine()}, {cpu}, "
            f"{os.cpu_count()} logical CPUs; Python {platform.python_version()}, numpy {numpy.__version__}, "
            f"scipy {scipy.__version__}")


def ros_findings(rows) -> list:
    """The findings line of the ROS column, if any word was run over ROS."""
    ros = [r for r in rows if "ours_ros" in r]
    if not ros:
        return []
    ok = [r for r in ros if r.get("ours_ros") is not None]
    out = [f"* Over ROS, {len(ok)} of {len(ros)} words settled into the word"]
    if ok:
        lo = min(r["ours_ros_over_sim"] for r in ok)
        hi = max(r["ours_ros_over_sim"] for r in ok)
        lt = min(r["ours_ros_over_t_star"] for r in ok)
        ht = max(r["ours_ros_over_t_star"] for r in ok)
        seps = [r["ours_ros_min_separation"] for r in ok if r.get("ours_ros_min_separation") is not None]
        out[0] += (f"; their laps are {lo:.3f} to {hi:.3f} times the simulated ones ({lt:.3f} to {ht:.3f} T\\*)"
                   + (f", least separation seen {min(seps):.3f}" if seps else ""))
    out[0] += "; per word (least separation, supervisor safety check): " + ", ".join(
        f"`{r['word']}` ({r['ours_ros_min_separation']:.3f}, {'ok' if r.get('ours_ros_safety_ok') else 'violated'})"
        for r in ros if r.get("ours_ros_min_separation") is not None) + "."
    return out



def zone_findings(rows) -> list:
    """The findings lines on ours against the zone optimum (and against the zone laps computed)."""
    cells = [(r["word"], c) for r in rows for c in zone_comparison(r)]
    if not cells:
        return []
    worst = max(c["ours"] / c["optimum"] for _, c in cells)
    above = [(w, c) for w, c in cells if c["above"]]
    line = f"* Ours against the zone optimum: at most {worst:.4f}; "
    if not above:
        return [line + "ours <= the zone optimum at every radius on every word."]
    proven = [(w, c) for w, c in above if c["unattainable"]]
    line += (f"ours <= the zone optimum on {len(cells) - len(above)} of {len(cells)} (word, radius) pairs. "
             f"Above it on {len(above)}: " + ", ".join(
                 f"`{w}` (r = {c['radius']}: ours {c['ours']:.4g} = {c['ours'] / c['optimum']:.4f} x the optimum "
                 f"{c['optimum']:g}; the best zone lap computed {c['best_zone_lap']:g})" for w, c in above) + ".")
    out = [line]
    if proven:
        out.append(f"* On {len(proven)} of these {len(above)} pairs the zone optimum is a period that **no lap "
                   "attains**, the zone controllers' included (section \"Below the zone optimum\"): it equals "
                   "the lower bound n tau + forced travel, and the word has a transition that takes positive "
                   "time beyond that bound, so \"ours <= the zone optimum\" cannot be met there by any "
                   "controller. Ours is at or below every zone lap computed (grid optima 1/10-1/40, reactive "
                   f"runs 1/20-1/80) on {sum(c['ours_below_best'] for _, c in proven)} of them.")
    other = [(w, c) for w, c in above if not c["unattainable"]]
    if other:
        out.append("* Not shown unattainable (open): " + ", ".join(f"`{w}` (r = {c['radius']})" for w, c in other)
                   + ".")
    out.append(f"* Ours against the best zone lap computed at each radius: ours <= it on "
               f"{sum(c['ours_below_best'] for _, c in cells)} of {len(cells)} pairs.")
    return out


def zone_section(rows) -> list:
    """The page's section on the pairs where ours is above the zone optimum, and why (a proof per word)."""
    from agv_graph_control.baselines.bench import lap_lower_bound
    from agv_graph_control.grammar.words import parse_word

    words = []
    for r in rows:
        cs = [c for c in zone_comparison(r) if c["above"] and c["unattainable"]]
        if cs:
            bound, strict = lap_lower_bound(parse_word(r["word"]), r["tau"])
            words.append((r, cs, bound, strict))
    if not words:
        return []
    out = ["", "## Below the zone optimum: where no lap can be", "",
           "Claim: on the words below, every lap (of any controller: ours, the zone controllers, any safe "
           "motion) is longer than the zone optimum at the radii listed, so no tuning can bring ours to or "
           "below it. Proof (`baselines.bench.lap_lower_bound`): a lap of an n-letter word is n visits, in "
           "order, each at least tau long, and the n transitions between them; these are consecutive pieces "
           "of the period. A transition in which an AGV goes from dock v_i to dock v_k != v_i passes v0: at "
           "least 2 edge lengths at speed <= 1. So T >= B = n tau + the sum of these travels. A transition "
           "from a single dock of one AGV to a single dock of the other, such as (x1) to (y2), takes positive "
           "time: if the first visit ended at the instant the second began, both AGVs would be docked at "
           "that instant (x at v1 by continuity, y at v2), which is the symbol (x1y2), not a letter of the "
           "word (or, at one vertex, a collision). Hence T > B for every lap. On these words T\\* and the "
           "zone optimum at the radii listed equal B: each is an infimum that no lap attains, and ours, a "
           "lap, is above it. What ours spends above B is the moves between letters at a shared corner: "
           "2.5 docking tolerances each (0.0025 at dock_tol 1e-3; `patterns.lap_refinement`), two on "
           "(x1)(y2), three on (x1)(x1y2)(y2); smaller docking tolerances bring it down, never to 0. The "
           "zone laps actually computed (grid motions under the zone rule, reactive runs) are further "
           "above B, by grid steps. A fair reading of the table on these pairs is therefore ours against "
           "the best zone lap computed (last column), and the 1 % target against B.",
           "",
           "| word | B = n tau + travel | transitions taking positive time | radii | ours | ours - B | "
           "best zone lap computed |",
           "|---|---|---|---|---|---|---|"]
    for r, cs, bound, strict in words:
        out.append(f"| `{r['word']}` | {bound:g} | " + ", ".join(f"{SYMBOLS[a]} to {SYMBOLS[b]}" for a, b in strict)
                   + f" | {', '.join(c['radius'] for c in cs)} | {r['ours_sim']:.4g} | {r['ours_sim'] - bound:.4f} | "
                   + ", ".join(f"{c['best_zone_lap']:g}" for c in cs) + " |")
    return out

def page(rows, tau, delta, seconds, command, chords_date=None, ros_note=None) -> str:
    date = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    missed = [(r["word"], explain(r)) for r in rows if explain(r)]
    ratios = [r["ours_over_t_star"] for r in rows if r.get("ours_over_t_star")]
    speeds = [r["ours_max_speed"] for r in rows if r.get("ours_max_speed") is not None and r["ours_tracking"]]
    seps = [r["ours_min_separation"] for r in rows if r.get("ours_min_separation") is not None
            and r["t_star"] is not None]
    recov = [r["ours_recovery"] for r in rows if r.get("ours_recovery") is not None]
    lyap = sum(r.get("ours_lyapunov_increases") or 0 for r in rows)
    degenerate = [r for r in rows if r["degenerate"]]
    valued = [r for r in rows if r["t_star"] is not None and not r["degenerate"]]
    chords_within = sum(1 for r in valued if r.get("chords_over_t_star") and r["chords_over_t_star"] <= TARGET)
    ties = [r["word"] for r in valued if all(
        z["optimum"] is not None and abs(z["optimum"] - r["t_star"]) < 1e-9 for z in r["zones"].values())]
    whole, other, behind = [], [], []
    for r in valued:
        ks = [z["loss_in_handovers"] for z in r["zones"].values()]
        if r["word"] in ties or any(k is None for k in ks):
            pass
        elif len(set(ks)) == 1 and abs(ks[0] - round(ks[0])) < 1e-6:
            whole.append((r["word"], ks[0]))
        else:
            other.append((r["word"], ", ".join(f"{k:g}" for k in ks)))
        for rad, z in r["zones"].items():
            if z["reactive"] is not None and z["optimum"] is not None and z["reactive"] > z["optimum"] + 1e-9:
                behind.append((r["word"], rad, z["reactive"], z["optimum"]))
    out = [
        "# Benchmarks: T*, time-tuned patterns and blocking-zone control",
        "",
        f"Generated by `{command}` on {date} in {seconds:.0f} s.",
        f"Machine: {machine()}.",
        "",
        f"Dwell tau = {tau:g} per letter, separation delta = {delta:g}, speed limit 1 edge length per time "
        "unit per AGV; periods in time units.",
        "",
        "Columns:",
        "",
        "* **T\\***: the shortest period of any motion realizing the word (exact search on nested grids "
        "h = 1/10, 1/20, 1/40 of the configuration space times the word automaton). A plain value was the "
        "same on all three grids; *(limit)* marks values that fell by exactly half as much at each halving "
        "of h, given as their limit (an infimum, approached but not attained). *(infimum)*: a degenerate "
        "word (its letters share a corner, so only the dwell remains): T\\* = n tau for n letters, the "
        "infimum, not attained (a lap must leave one dock before reaching the next); its grid values "
        "fall towards it.",
        "* **ours (sim)**: the time-tuned pattern field (`PatternField(word, dwell, "
        "tuning=\"time_optimal\")`, `patterns.time_tuned`) simulated event-exactly from x = e1:0.5, "
        "y = e2:0.5 (`sim.semiflow.simulate`, steps <= 0.02), its settled lap timed at the field's own "
        "speeds: no retiming, every AGV's measured speed <= 1 (column *max speed*). The field tracks "
        "the T\\* search's optimal lap on the grid h = 1/40, retimed off the grid where that is faster "
        "(`patterns.lap_refinement`), at full speed (no margin, eps = 0); degenerate words track their "
        "corner lap (each dock held tau, moves of 2.5 docking tolerances between letters). "
        f"Lyapunov increases on these runs: {lyap}.",
        "* **recovery**: x displaced 0.3 toward v0 from the settled lap (where x is farthest from v0): the "
        "time until the pair is back on the lap for good (tracking, error <= 1e-4), "
        "`baselines.pattern_period.recovery_time`.",
        "* **ours (ROS)** (words of `benchmarks/ros_words.txt`; `-` for the others): the same field run by "
        "the real system, vehicle and supervisor processes over ROS 2 (mode `pattern`, `tuning: "
        "time_optimal`, 200 Hz, `baselines.ros_period`), its settled lap measured from the supervisor's "
        "docking events; *ROS/sim* compares it with the simulated lap."
        + (f" {ros_note}" if ros_note else ""),
        "* **chords (retimed)**: for comparison, the chord controller (the default `PatternField`) with "
        "its travel radius tuned per word (0.85, 0.3, delta tried), its settled lap retimed to the speed "
        "limit (dwell holds kept, every other piece at full speed: `baselines.pattern_period`)"
        + (f"; taken from the page of {chords_date} (the chord controller has not changed since)."
           if chords_date else "."),
        "* **zones r reactive**: the reactive blocking-zone controller (`baselines.blocking_zones`) run "
        "exactly on grids h = 1/20, 1/40, 1/80 (gate and margin one step), and the limit of those periods.",
        "* **optimum**: the best period of any blocking-zone controller (the T\\* search with the zone rule), "
        "a limit approached from above (for a degenerate word, the same infimum n tau).",
        "* **ours / zone optimum**: our simulated lap against that optimum.",
        "* **loss/(2r-d)**: (zone optimum - T\\*) / (2 r - delta), the number of junction hand-overs the "
        "zone rule costs per period.",
        "* **docks/time**: docking visits per time unit of each AGV at T\\*.",
        "",
        format_table(rows, RADII),
        "",
        "## Findings (computed from the table)",
        "",
        *ros_findings(rows),
        f"* Our time-tuned pattern is within {100 * (TARGET - 1):.0f} % of T\\* on "
        f"{sum(bool(r['within_target']) for r in valued)} of {len(valued)} valued words and on "
        f"{sum(bool(r['within_target']) for r in degenerate)} of {len(degenerate)} degenerate ones"
        + (f" (ours/T\\* from {min(ratios):.4f} to {max(ratios):.4f})" if ratios else "") + "; the chord "
        f"controller, retimed, on {chords_within} valued words.",
        *zone_findings(rows),
        f"* Recovery from the displacement: {min(recov):.2f} to {max(recov):.2f} time units." if recov else "",
        f"* Largest AGV speed measured on our laps: {max(speeds):.4f}." if speeds else "",
        f"* Least separation on our laps (valued words): {min(seps):.4f}." if seps else "",
        f"* Zone control ties T\\* at every radius on {len(ties)} of {len(valued)} valued words: "
        + (", ".join(f"`{w}`" for w in ties) or "none") + ".",
        f"* The zone optimum loses the same whole number k of junction hand-overs, k (2 r - delta), at "
        f"every radius on {len(whole)} more words: " + (", ".join(f"`{w}` (k = {k:g})" for w, k in whole)
                                                        or "none") + ".",
        "* Words where the loss is not k (2 r - delta) with one k for all radii: "
        + (", ".join(f"`{w}` ({ks})" for w, ks in other) or "none") + ".",
        "* The reactive controller reaches the zone optimum (limit of vanishing gate and margin) on "
        f"{len(valued) - len({b[0] for b in behind})} of {len(valued)} valued words; it stays above it on "
        + (", ".join(f"`{w}` (r = {r}: {a:g} vs {b:g})" for w, r, a, b in behind) or "none") + ".",
        "",
        "## Where our time goes",
        "",
        "ours / T\\* = grid x refinement x margin x pause releases: *grid* = T_n / T\\*, the optimal lap on "
        "the reference grid h = 1/40 against the converged bound (above 1 only where T\\* is a limit); "
        "*refinement* = T_ref / T_n, the lap retimed off the grid (a corner swap then costs 2.5 docking "
        "tolerances instead of a grid step); *margin* = 1 / (1 - eps) = 1 (no margin); *pause releases* = "
        "ours / T_ref: a pause ends at its exact time (the integrator steps onto it). For a degenerate word "
        "T_n is its corner lap.",
        "",
        "| word | T_n (h = 1/40) | T_ref | grid | refinement | margin | pause releases | ours - T_ref |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        sp = split(r)
        if sp is not None:
            grid_lap = r["ours_grid_lap"] if r.get("ours_grid_lap") is not None else r["ours_reference_lap"]
            out.append(f"| `{r['word']}` | {grid_lap:g} | {r['ours_reference_lap']:.4f} | {sp['grid']:.4f} | "
                       f"{sp['refinement']:.4f} | {sp['margin']:.4f} | {sp['pause_delay']:.6f} | "
                       f"{sp['pause_delay_time']:.1e} |")
    out.append("")
    if missed:
        out += ["", f"## Words where our pattern misses {100 * (TARGET - 1):.0f} % of T\\*, and why", ""]
        out += [f"* `{w}`: {why}" for w, why in missed]
    else:
        out += ["", f"No word misses the {100 * (TARGET - 1):.0f} % target. What remains above T\\* is the "
                "corner swap (2.5 docking tolerances, 0.0025, per swap) where T\\* is a limit or an infimum; "
                "the price of the chord controller's safety and reactivity alone is the chords column (its "
                "own lap, even retimed to full speed)."]
    out += zone_section(rows)
    if degenerate:
        out += ["", "Degenerate words (T\\* = n tau, an infimum): "
                + ", ".join(f"`{r['word']}` ({r['t_star']:g})" for r in degenerate) + "."]
    out += ["", "## How it is computed", "",
            "* The bound: states are (grid configuration, letter last visited, dwell spent in the current "
            "zone); one joint step (each AGV at most one grid step, 1/n edge lengths) costs 1/n time units, "
            "so a breadth-first search is a time-optimal search. A lap is a closed walk that re-enters the "
            "first letter's zone; all its entry states are searched at once (bit sets). A configuration is "
            "kept if the AGVs are at least delta apart along the graph (and, for the zone optimum, in "
            "different zones); a move is kept if they do not pass each other on an edge. A zone visit "
            "counts from the first instant in the zone to the last, and must last at least tau. Grid "
            "motions are real motions, so every grid value bounds T* from above; grids are nested, so the "
            "values fall (or stay) as h halves. Words whose letters share a corner (such as (x1)(y2)) have "
            "an optimum of a fixed number of grid steps at tau = 0 on every grid: they are degenerate, and "
            "their T\\* is n tau (the visits of a lap are disjoint, each lasts tau).",
            "* Blocking zones: J = the points within r of v0, one zone per edge beyond it; J is reserved "
            "only together with the zone the AGV leaves it by (nobody waits inside J), a waiting AGV stops "
            "one margin before the zone, x steps onto the third edge when the AGVs must swap edges, and the "
            "AGVs leave and reach docks together where the word needs it. Every run checks the zone rule, "
            "the separation and the word at every step.",
            "* Our pattern: the time-tuned field. Its reference is one optimal lap of the T\\* search on "
            "the grid h = 1/40 (`plan.time_optimal.optimal_schedule`), cut into segments of constant "
            "velocity and retimed by a linear program with the same combinatorics "
            "(`patterns.lap_refinement.retime_lap`); near it the field is q' = v_j + k (gamma_j(u(q)) - q) "
            "(k = 8, each speed capped at 1), the segment parameter u read off the moving AGVs (where both "
            "move, the one behind: the one ahead waits for it, so a late AGV is absorbed on the lap), so the "
            "correction is transverse and the lap itself runs at full speed; the segment ends are located "
            "as events and the pauses end at their exact time; away from it (summed tracking error > 0.4 "
            "delta) the chord controller, which hands back within 0.2 delta of the lap or, docked at a letter, "
            "captures the pair onto the lap's stay at that dock. The chords column is "
            "the chord controller alone (winding chosen by W_d), travel radius tried at its default, 0.3 "
            "and delta, the fastest safe one retimed.",
            "",
            "Reproduce: `make bench` (runs `.venv/bin/python benchmarks/bench_patterns.py`; the time of "
            "this run is at the top), or any subset with `agv bench patterns --words FILE [--dwell TAU] "
            "[--separation D] [--radii R ...] [--no-pattern] [--ros] [--json]`. The pattern columns follow "
            "the code as it is when the page is generated.", ""]
    return "\n".join(out)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--words", default=os.path.join(HERE, "words.txt"))
    parser.add_argument("--tau", type=float, default=0.5)
    parser.add_argument("--separation", type=float, default=0.1)
    parser.add_argument("--out", default=os.path.join(REPO, "docs", "benchmarks.md"))
    parser.add_argument("--json", dest="json_out", default=None, help="also write the rows as JSON here")
    parser.add_argument("--ros-words", default=os.path.join(HERE, "ros_words.txt"),
                        help="words also run over ROS (mode pattern, tuning time_optimal, 200 Hz); '' for none")
    parser.add_argument("--ros-duration", type=float, default=100.0, help="deadline of each ROS run (s; it ends earlier after 6 back-to-back spellings)")
    parser.add_argument("--from-json", default=None,
                        help="re-render the page from rows written by --json (no computation)")
    parser.add_argument("--ros-from", nargs="*", default=[],
                        help="take the ROS columns from JSON rows of `agv bench patterns --ros --json` runs")
    parser.add_argument("--ros-note", default=None, help="a sentence on how the ROS column was measured")
    parser.add_argument("--chords-from", default=None,
                        help="take the chord column from an earlier benchmark page instead of running it")
    args = parser.parse_args(argv)
    if args.from_json:
        with open(args.from_json, encoding="utf-8") as fh:
            data = json.load(fh)
        rows, seconds = data["rows"], data["seconds"]
        args.tau, args.separation = rows[0]["tau"], rows[0]["separation"]
    else:
        words = read_words(args.words)
        t0 = time.monotonic()
        rows = bench_words(words, args.tau, args.separation, chords=args.chords_from is None,
                           progress=lambda i, n, w: print(f"[{i + 1}/{n}] {w}", file=sys.stderr, flush=True))
        if args.ros_words:
            from agv_graph_control.baselines.bench import add_ros_periods
            from agv_graph_control.grammar.words import canonical

            wanted = {canonical(w) for w in read_words(args.ros_words)}
            add_ros_periods([r for r in rows if r["word"] in wanted], args.tau, args.separation, args.ros_duration,
                            progress=lambda i, n, w: print(f"[ROS {i + 1}/{n}] {w}", file=sys.stderr, flush=True))
        seconds = time.monotonic() - t0
    chords_date = chords_from_page(rows, args.chords_from) if args.chords_from else None
    if args.ros_from:
        merge_ros(rows, args.ros_from)
    print(format_table(rows, RADII))
    command = "make bench"
    text = page(rows, args.tau, args.separation, seconds, command, chords_date, args.ros_note)
    # keep the section benchmarks/bench_fin_tstar.py writes (T* of words that are not monotone)
    if os.path.exists(args.out):
        with open(args.out, encoding="utf-8") as fh:
            old = fh.read()
        head = "## T\\* of words that are not monotone (the fin controller)"
        if head in old and "<!-- fin-tstar:end -->" in old:
            keep = old[old.index(head):old.index("<!-- fin-tstar:end -->") + len("<!-- fin-tstar:end -->")]
            text = text.rstrip("\n") + "\n\n" + keep + "\n"
    with open(args.out, "w", encoding="utf-8") as fh:
        fh.write(text)
    if args.json_out:
        with open(args.json_out, "w", encoding="utf-8") as fh:
            json.dump({"rows": rows, "seconds": seconds}, fh, indent=1)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
