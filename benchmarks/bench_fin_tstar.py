"""T* of words that are not monotone, and the fin controller's periods against it.

For each word of ``--words`` (default ``benchmarks/fin_words.txt``): T* from
``baselines.time_optimal.time_optimal_bound(word, tau, delta)`` (grids 1/10, 1/20, 1/40; letters may
repeat), the grid cycle's period (``FinPatternField(word, dwell=tau)``) and the time-tuned fin
controller's (``FinPatternField(word, dwell=tau, separation=delta, tuning="time_optimal")``), each
measured event-exactly (``sim.semiflow.simulate``, max step 0.02) from x = e1:0.5, y = e2:0.5 and
``--starts`` random starts (``sim.batch.random_starts``, seed 14, a third on fins): the lap time of a
run is the time of its last n docking events (n letters) once its last 2n events are the word twice;
the largest over the runs is reported. Prints the table, writes ``benchmarks/fin_tstar.json`` and,
with ``--write-docs``, the table into docs/grammar.md and docs/benchmarks.md between the markers
``<!-- fin-tstar:begin -->`` and ``<!-- fin-tstar:end -->``.

    flock /tmp/agv-heavy.lock .venv/bin/python benchmarks/bench_fin_tstar.py --write-docs
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)

import numpy as np  # noqa: E402

from agv_graph_control.baselines.time_optimal import time_optimal_bound  # noqa: E402
from agv_graph_control.patterns.fin_patterns import FinPatternField  # noqa: E402
from agv_graph_control.patterns.pattern_field import debounce_events  # noqa: E402
from agv_graph_control.grammar.words import format_word, parse_word  # noqa: E402
from agv_graph_control.sim.batch import random_starts  # noqa: E402
from agv_graph_control.sim.semiflow import simulate  # noqa: E402

BEGIN, END = "<!-- fin-tstar:begin -->", "<!-- fin-tstar:end -->"
TARGET = 1.05


def read_words(path):
    out = []
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            text = line.split("#", 1)[0].strip()
            if text:
                out.append(format_word(parse_word(text)))
    return out


def measure(field, letters, starts: int, duration: float) -> dict:
    """Largest settled lap time over the runs, and what the runs did."""
    rx, ra, ry, rb = random_starts(starts, 14)
    ix, a = np.r_[1, rx], np.r_[0.5, ra]
    iy, b = np.r_[2, ry], np.r_[0.5, rb]
    r = simulate(field, ix, a, iy, b, duration, max_step=0.02)
    n = len(letters)
    laps, settled = [], 0
    for ev in r.events:
        ev = debounce_events(ev)
        tail = [s for _, s in ev[-2 * n:]]
        if len(tail) == 2 * n and any(tail == (list(letters[i:]) + list(letters[:i])) * 2 for i in range(n)):
            settled += 1
            laps.append(ev[-1][0] - ev[-1 - n][0])
    return {"period": max(laps) if laps else None, "period_min": min(laps) if laps else None,
            "runs": len(ix), "runs_settled": settled, "collisions": int(np.count_nonzero(r.collided)),
            "lyapunov_increases": int(np.sum(r.lyapunov_increases)),
            "min_separation": float(np.min(r.min_separation)), "cycle_period": field.period}


def bench(word, tau, delta, starts, duration) -> dict:
    t0 = time.monotonic()
    letters = parse_word(word)
    bound = time_optimal_bound(letters, tau, delta)
    grid = FinPatternField(letters, dwell=tau)
    tuned = FinPatternField(letters, dwell=tau, separation=delta, tuning="time_optimal")
    row = {"word": format_word(letters), "repeats": len(set(letters)) < len(letters), "t_star": bound.t_star,
           "t_star_grids": [g.period for g in bound.grids], "t_star_convergence": bound.convergence,
           "grid": measure(grid, letters, starts, duration), "grid_fins": list(grid.fins_used),
           "grid_bridged": grid.bridged,
           "tuned": measure(tuned, letters, starts, duration), "tuned_is_lap": tuned.tuned,
           "tuned_embedded": tuned.embedded, "tuned_fins": list(tuned.fins_used), "tuned_bridged": tuned.bridged,
           "tuned_lap_separation": tuned.min_separation}
    for k in ("grid", "tuned"):
        p = row[k]["period"]
        row[k]["over_t_star"] = None if p is None or not bound.t_star else p / bound.t_star
    row["seconds"] = round(time.monotonic() - t0, 1)
    return row


def _f(v, d=4):
    return "-" if v is None else f"{v:.{d}f}"


def table(rows, tau, delta, starts, duration) -> str:
    conv = {"exact": "exact", "linear": "limit", "not converged": "not converged", "infimum": "infimum"}
    lines = [f"tau = dwell = {tau:g}, delta = {delta:g}; T\\* from `time_optimal_bound(word, {tau:g}, {delta:g})` "
             "(grids 1/10, 1/20, 1/40); periods: the largest settled lap over x = e1:0.5, y = e2:0.5 and "
             f"{starts} random starts (seed 14, a third on fins), event-exact, max step 0.02, {duration:g} time "
             "units (`benchmarks/bench_fin_tstar.py`, words `benchmarks/fin_words.txt`, results "
             "`benchmarks/fin_tstar.json`).", "",
             "| word | T\\* (grids 1/10, 1/20, 1/40) | grid cycle (x T\\*) | time-tuned (x T\\*) | runs settled | "
             "collisions | Lyapunov increases | lap separation | lap: embedded, fins, bridge |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        g, t = r["grid"], r["tuned"]
        ts = r["t_star"]
        grids = ", ".join(f"{v:g}" for v in r["t_star_grids"])
        fins = ", ".join(f.replace("|", "\\|") for f in r["tuned_fins"]) or "no fin"
        lines.append(
            f"| `{r['word']}` | {ts:g} ({grids}; {conv.get(r['t_star_convergence'], r['t_star_convergence'])}) | "
            f"{_f(g['period'])} ({_f(g['over_t_star'], 3)}) | {_f(t['period'])} ({_f(t['over_t_star'], 3)}) | "
            f"{g['runs_settled']}/{g['runs']}, {t['runs_settled']}/{t['runs']} | {g['collisions']}, {t['collisions']} | "
            f"{g['lyapunov_increases']}, {t['lyapunov_increases']} | {r['tuned_lap_separation']:.3g} | "
            f"{'yes' if r['tuned_embedded'] else 'no'}, {fins}, {'yes' if r['tuned_bridged'] else 'no'} |")
    ok = [r for r in rows if r["tuned"]["over_t_star"] is not None and r["tuned"]["over_t_star"] <= TARGET]
    worst = max(rows, key=lambda r: r["tuned"]["over_t_star"] or float("inf"))
    lines += ["", f"Time-tuned within 5 % of T\\* on {len(ok)} of {len(rows)} words (worst `{worst['word']}`, "
              f"{_f(worst['tuned']['over_t_star'], 4)} x T\\*). Pairs of numbers: grid cycle, time-tuned. "
              "T\\* is over all safe motions; a lap of the time-tuned field need not be embedded (a semiflow "
              "orbit is, but the latched modes keep the two passages of a configuration apart)."]
    return "\n".join(lines)


def write_block(path, text):
    with open(path, encoding="utf-8") as fh:
        page = fh.read()
    block = f"{BEGIN}\n{text}\n{END}"
    if BEGIN in page:
        page = page[:page.index(BEGIN)] + block + page[page.index(END) + len(END):]
    else:
        page = page.rstrip("\n") + "\n\n## T\\* of words that are not monotone (the fin controller)\n\n" + block + "\n"
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(page)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--words", default=os.path.join(HERE, "fin_words.txt"))
    p.add_argument("--tau", type=float, default=0.5)
    p.add_argument("--separation", type=float, default=0.1)
    p.add_argument("--starts", type=int, default=5)
    p.add_argument("--duration", type=float, default=60.0)
    p.add_argument("--json", default=os.path.join(HERE, "fin_tstar.json"))
    p.add_argument("--write-docs", action="store_true")
    p.add_argument("--from-json", action="store_true", help="only print (and write) the table of --json")
    args = p.parse_args(argv)
    rows = []
    if args.from_json:
        with open(args.json, encoding="utf-8") as fh:
            data = json.load(fh)
        rows = data["rows"]
        args.starts = data["starts"]
    for w in [] if args.from_json else read_words(args.words):
        row = bench(w, args.tau, args.separation, args.starts, args.duration)
        rows.append(row)
        print(f"{row['word']:45s} T* {row['t_star']:g}  grid {_f(row['grid']['period'])}  "
              f"tuned {_f(row['tuned']['period'])} ({_f(row['tuned']['over_t_star'], 3)})  {row['seconds']} s",
              flush=True)
    if not args.from_json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"tau": args.tau, "separation": args.separation, "starts": args.starts, "rows": rows}, fh,
                      indent=1)
    text = table(rows, args.tau, args.separation, args.starts, args.duration)
    print(text)
    if args.write_docs:
        for page in ("grammar.md", "benchmarks.md"):
            write_block(os.path.join(REPO, "docs", page), text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
