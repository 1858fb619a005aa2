"""Sweep ``agv simulate pattern`` over every realizable word of lengths 2 to 6 (or a seeded sample).

For each length n the words are all realizable cyclic words of length n (one spelling per
rotation class) when there are at most ``--sample`` of them, else a seeded sample of
``--sample`` classes drawn uniformly over the classes (numpy seed ``--word-seed``: a random
valid sequence is kept with probability (its distinct rotations) / n, then canonicalized).
Each word runs exactly what ``agv simulate pattern --word W --starts N --seed S --json`` runs
(``PatternField(word, dwell)``: the chord controller for monotone words, the fin controller
otherwise; ``sim.batch.random_starts``, a third on fins; ``sim.semiflow.simulate``; the
debounced docking events), in this process.

Besides the CLI's summary (``collisions``, ``lyapunov_increases``, ``min_separation``,
``runs_with_cycle``, ``matches_word``), each run is checked on its own: it *realizes the word*
when its last 2 n docking events are a rotation of the word, twice (this reads words that
contain a shorter cycle twice, such as (y2)(y1)(x2)(y2)(x2), correctly; the CLI's last-lap
detector takes the shortest repeating tail).

Resumable and bounded: results are appended to ``--out`` (JSON, keyed by starts, seed,
duration, max step and word) after every word; ``--budget`` seconds of wall time, then it stops
(run it again to go on). ``--report`` prints the table of what is in the file; ``--write-docs``
also puts it into docs/grammar.md between the markers ``<!-- fin-sweep:begin -->`` and
``<!-- fin-sweep:end -->``.

    flock /tmp/agv-heavy.lock .venv/bin/python benchmarks/bench_fin_sweep.py --starts 30 --budget 330
    flock /tmp/agv-heavy.lock .venv/bin/python benchmarks/bench_fin_sweep.py --starts 300 --budget 330
    .venv/bin/python benchmarks/bench_fin_sweep.py --starts 300 --report --write-docs
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)

import numpy as np  # noqa: E402

from agv_graph_control.grammar.realizability import count_cyclic_classes, decide  # noqa: E402
from agv_graph_control.grammar.symbols import SYMBOLS  # noqa: E402
from agv_graph_control.grammar.words import format_word, is_monotone  # noqa: E402

BEGIN, END = "<!-- fin-sweep:begin -->", "<!-- fin-sweep:end -->"


def _canonical(w):
    return min(tuple(w[i:]) + tuple(w[:i]) for i in range(len(w)))


def _valid(w):
    n = len(w)
    return all(w[i] != w[(i + 1) % n] for i in range(n))


def all_cyclic(n: int) -> list:
    """Every realizable cyclic word of length n (canonical rotations), by listing (small n only)."""
    import itertools

    out = set()
    for w in itertools.product(range(12), repeat=n):
        if _valid(w) and decide(w)[0]:
            out.add(_canonical(w))
    return sorted(out)


def sample_cyclic(n: int, k: int, seed: int) -> list:
    """``k`` distinct realizable cyclic words of length n, uniform over the rotation classes."""
    rng = np.random.default_rng(seed + 1000 * n)
    out, seen = [], set()
    while len(out) < k:
        w = tuple(int(s) for s in rng.integers(0, 12, n))
        if not _valid(w) or not decide(w)[0]:
            continue
        rotations = len({w[i:] + w[:i] for i in range(n)})
        if rng.uniform() >= rotations / n:
            continue
        c = _canonical(w)
        if c not in seen:
            seen.add(c)
            out.append(c)
    return out


def word_list(lengths, sample: int, seed: int) -> list:
    words = []
    for n in lengths:
        population = count_cyclic_classes(n)["realizable"]
        words += all_cyclic(n) if population <= sample else sample_cyclic(n, sample, seed)
    return words


def run_realizes(syms, letters) -> bool:
    """The last 2 n symbols are a rotation of the word, twice."""
    n = len(letters)
    if len(syms) < 2 * n:
        return False
    tail = list(syms[-2 * n:])
    return any(tail == (list(letters[i:]) + list(letters[:i])) * 2 for i in range(n))


def run_word(letters, starts: int, seed: int, duration: float, max_step: float, dwell: float) -> dict:
    from agv_graph_control.patterns.pattern_field import PatternField, debounce_events, same_cycle
    from agv_graph_control.sim.batch import random_starts, summarize
    from agv_graph_control.sim.semiflow import simulate

    t0 = time.monotonic()
    fld = PatternField(format_word(letters), dwell=dwell)
    ix, a, iy, b = random_starts(starts, seed)
    res = simulate(fld, ix, a, iy, b, duration, max_step=max_step)
    events = [debounce_events(ev) for ev in res.events]
    res = dataclasses.replace(res, events=events)
    summary = summarize(res, {"field": fld.name, "duration": duration, "seed": seed})
    ctrl = fld.controller
    cycle = [SYMBOLS.index(s) for s in summary["cycle"]]
    reps = len(letters) // len(cycle) if cycle and len(letters) % len(cycle) == 0 else 1
    if reps > 1 and same_cycle(cycle * reps, ctrl.word):
        cycle = cycle * reps
    ok, periods, bad = [], [], []
    n = len(letters)
    for r, ev in enumerate(events):
        syms = [s for _, s in ev]
        good = run_realizes(syms, letters)
        ok.append(good)
        if good:
            periods.append(ev[-1][0] - ev[-1 - n][0])
        elif len(bad) < 5:
            bad.append({"run": r, "start": [int(ix[r]), float(a[r]), int(iy[r]), float(b[r])],
                        "tail": [SYMBOLS[s] for s in syms[-2 * n:]]})
    fins = ctrl.word.orientation == 0
    return {
        "word": format_word(letters), "length": n, "controller": "fins" if fins else "chords",
        "monotone": bool(is_monotone(letters)), "runs": starts,
        "runs_realizing": int(sum(ok)), "collisions": int(summary["collisions"]),
        "lyapunov_increases": int(summary["lyapunov_increases"]),
        "min_separation": float(summary["min_separation"]),
        "cli_runs_with_cycle": int(summary["runs_with_cycle"]),
        "cli_matches_word": bool(cycle and same_cycle(cycle, ctrl.word)),
        "period_min": min(periods) if periods else None, "period_max": max(periods) if periods else None,
        "stalled": int(np.count_nonzero(res.stalled)) if getattr(res, "stalled", None) is not None else None,
        "fins": list(ctrl.summary()["fins"]) if fins else [],
        "failed_runs": bad, "wall_s": round(time.monotonic() - t0, 2),
    }


def key_of(args, word) -> str:
    return f"{args.starts}|{args.seed}|{args.duration:g}|{args.max_step:g}|{args.dwell:g}|{word}"


def load(path) -> dict:
    if os.path.exists(path):
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    return {"results": {}}


def save(path, data) -> None:
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(data, fh, indent=1)
    os.replace(tmp, path)


def table(args, data, words) -> str:
    rows = [data["results"].get(key_of(args, format_word(w))) for w in words]
    lines = [f"`agv simulate pattern --word W --starts {args.starts} --seed {args.seed} --duration "
             f"{args.duration:g} --max-step {args.max_step:g} --dwell {args.dwell:g}` semantics "
             f"(`benchmarks/bench_fin_sweep.py`, results in `benchmarks/{os.path.basename(args.out)}`); words: "
             f"all realizable cyclic words of the length, or a sample of {args.sample} (numpy seed "
             f"{args.word_seed}, uniform over rotation classes). A run *realizes the word* when its last 2n "
             "docking events are a rotation of the word twice.", "",
             "| length | realizable cyclic words | swept | chords / fins | runs | runs realizing the word | "
             "collisions | Lyapunov increases | least separation | lap time (min - max) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    failures = []
    for n in sorted({len(w) for w in words}):
        rs = [r for w, r in zip(words, rows) if len(w) == n]
        done = [r for r in rs if r is not None]
        if not done:
            continue
        pop = count_cyclic_classes(n)["realizable"]
        ch = sum(r["controller"] == "chords" for r in done)
        runs = sum(r["runs"] for r in done)
        real = sum(r["runs_realizing"] for r in done)
        col = sum(r["collisions"] for r in done)
        lyap = sum(r["lyapunov_increases"] for r in done)
        sep = min((r["min_separation"] for r in done if r["min_separation"] == r["min_separation"]),
                  default=float("nan"))
        pmin = min((r["period_min"] for r in done if r["period_min"] is not None), default=float("nan"))
        pmax = max((r["period_max"] for r in done if r["period_max"] is not None), default=float("nan"))
        lines.append(f"| {n} | {pop} | {len(done)} of {len(rs)} | {ch} / {len(done) - ch} | {runs} | {real} | "
                     f"{col} | {lyap} | {sep:.4f} | {pmin:.3f} - {pmax:.3f} |")
        failures += [r for r in done if r["runs_realizing"] < r["runs"] or r["collisions"] or r["lyapunov_increases"]]
    lines.append("")
    if failures:
        lines.append("Words with a failure: " + "; ".join(
            f"`{r['word']}` (" + (r["error"] if r.get("error") else
                                  f"{r['runs_realizing']}/{r['runs']} realizing, {r['collisions']} collisions, "
                                  f"{r['lyapunov_increases']} Lyapunov increases") + ")" for r in failures) + ".")
    else:
        lines.append("No failure: every run of every swept word realized its word, with no collision and no "
                     "Lyapunov increase.")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--starts", type=int, default=300)
    p.add_argument("--seed", type=int, default=14, help="seed of the random starts (default 14)")
    p.add_argument("--word-seed", type=int, default=14, help="seed of the word sample (default 14)")
    p.add_argument("--sample", type=int, default=200)
    p.add_argument("--lengths", default="2,3,4,5,6")
    p.add_argument("--duration", type=float, default=60.0)
    p.add_argument("--max-step", type=float, default=0.05)
    p.add_argument("--dwell", type=float, default=0.5)
    p.add_argument("--budget", type=float, default=330.0, help="wall seconds, then stop (resume later)")
    p.add_argument("--rerun-failed", action="store_true", help="run the words that failed again (after a fix)")
    p.add_argument("--out", default=os.path.join(HERE, "fin_sweep.json"))
    p.add_argument("--shard", default=None, metavar="I/K",
                   help="run only every K-th word from the I-th (0-based), writing OUT with .shardI before .json; "
                        "--report merges the shard files into OUT")
    p.add_argument("--fins-only", action="store_true", help="only the words that are not monotone")
    p.add_argument("--report", action="store_true", help="only print the table of the results in --out")
    p.add_argument("--write-docs", action="store_true", help="write the table into docs/grammar.md")
    args = p.parse_args(argv)
    lengths = [int(s) for s in args.lengths.split(",")]
    words = word_list(lengths, args.sample, args.word_seed)
    data = load(args.out)
    base = args.out[:-len(".json")] if args.out.endswith(".json") else args.out
    if args.report:
        import glob

        for path in sorted(glob.glob(base + ".shard*.json")):
            data["results"].update(load(path)["results"])
        save(args.out, data)
    out = args.out
    if args.shard:
        i, k = (int(v) for v in args.shard.split("/"))
        out = f"{base}.shard{i}.json"
        data = load(out)
    if not args.report:
        # round robin over the lengths, each in its sample's order: wherever a run stops, every length
        # has a seeded random sub-sample done (the first k of a seeded sample are one too)
        groups = [[w for w in words if len(w) == n] for n in lengths]
        todo = [g[k] for k in range(max(map(len, groups))) for g in groups if k < len(g)]
        if args.fins_only:
            todo = [w for w in todo if not is_monotone(w)]
        if args.shard:
            todo = todo[i::k]
        if args.rerun_failed:  # after a fix: run the failed words again, replacing their results
            for w in todo:
                r = data["results"].get(key_of(args, format_word(w)))
                if r is not None and (r["runs_realizing"] < r["runs"] or r["collisions"] or r["lyapunov_increases"]):
                    data["results"].pop(key_of(args, format_word(w)))
        t0 = time.monotonic()
        done = 0
        for w in todo:
            key = key_of(args, format_word(w))
            if key in data["results"]:
                continue
            if time.monotonic() - t0 > args.budget:
                print(f"budget of {args.budget:g} s used; run again to go on", flush=True)
                break
            try:
                r = run_word(w, args.starts, args.seed, args.duration, args.max_step, args.dwell)
            except Exception as exc:  # a controller that cannot be built is a failure of the word
                r = {"word": format_word(w), "length": len(w), "controller": "fins" if not is_monotone(w) else "chords",
                     "monotone": bool(is_monotone(w)), "runs": args.starts, "runs_realizing": 0, "collisions": 0,
                     "lyapunov_increases": 0, "min_separation": float("nan"), "error": f"{type(exc).__name__}: {exc}",
                     "period_min": None, "period_max": None, "failed_runs": [], "wall_s": 0.0}
            data["results"][key] = r
            save(out, data)
            done += 1
            flag = "" if (r["runs_realizing"] == r["runs"] and not r["collisions"] and not r["lyapunov_increases"]) \
                else "  FAIL"
            print(f"{r['word']:40s} {r['controller']:6s} {r['runs_realizing']}/{r['runs']} col {r['collisions']} "
                  f"lyap {r['lyapunov_increases']} sep {r['min_separation']:.4f} {r['wall_s']:.1f}s{flag}",
                  flush=True)
        left = sum(key_of(args, format_word(w)) not in data["results"] for w in todo)
        print(f"ran {done} words; {left} left", flush=True)
    text = table(args, data, words)
    print(text)
    if args.write_docs:
        path = os.path.join(REPO, "docs", "grammar.md")
        with open(path, encoding="utf-8") as fh:
            page = fh.read()
        block = f"{BEGIN}\n{text}\n{END}"
        if BEGIN in page:
            page = page[:page.index(BEGIN)] + block + page[page.index(END) + len(END):]
        else:
            raise SystemExit(f"docs/grammar.md has no {BEGIN} marker: add one where the table goes")
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(page)
    return 0


if __name__ == "__main__":
    sys.exit(main())
