"""The counts of monotone, realizable and not realizable words, checked, and the cost of deciding.

Prints (and with ``--write-docs`` puts into docs/grammar.md between ``<!-- counts:begin -->`` and
``<!-- counts:end -->``):

* the exact counts of ``grammar.realizability.count_sequences`` (words as sequences) and
  ``count_cyclic_classes`` (up to rotation) for n = 2 .. 12, all words and words with distinct letters;
* the check: a full listing (``count_*_by_enumeration``) for n <= ``--enumerate`` (default 5), and for
  every n a seeded Monte-Carlo sample of ``--samples`` random valid sequences decided one by one
  (``decide``), whose realizable fraction must lie within 4 standard errors of the exact one;
* the measured cost of ``decide`` (linear in n) and of ``crossing_number`` per word.

    .venv/bin/python benchmarks/bench_realizability_counts.py --write-docs
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)

import numpy as np  # noqa: E402

from agv_graph_control.grammar.realizability import (count_cyclic_classes,  # noqa: E402
                                                      count_cyclic_classes_by_enumeration, count_sequences,
                                                      count_sequences_by_enumeration, crossing_number, decide)

BEGIN, END = "<!-- counts:begin -->", "<!-- counts:end -->"


def random_valid(rng, n):
    while True:
        w = tuple(int(s) for s in rng.integers(0, 12, n))
        if all(w[i] != w[(i + 1) % n] for i in range(n)):
            return w


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--max-length", type=int, default=12)
    p.add_argument("--enumerate", type=int, default=5)
    p.add_argument("--samples", type=int, default=20000)
    p.add_argument("--seed", type=int, default=14)
    p.add_argument("--write-docs", action="store_true")
    args = p.parse_args(argv)
    ns = range(2, args.max_length + 1)
    seq = {n: count_sequences(n) for n in ns}
    cyc = {n: count_cyclic_classes(n) for n in ns}
    out = []
    # checks
    checks = []
    for n in range(2, args.enumerate + 1):
        t0 = time.monotonic()
        es, ec = count_sequences_by_enumeration(n), count_cyclic_classes_by_enumeration(n)
        dt = time.monotonic() - t0
        same = all(es[k] == seq[n][k] for k in es) and all(ec[k] == cyc[n][k] for k in ec)
        checks.append(f"n = {n}: listing {es['total']} sequences and {ec['total']} cyclic words "
                      f"({dt:.1f} s): {'equal' if same else 'DIFFERENT'}")
        if not same:
            raise SystemExit(f"enumeration differs at n = {n}: {es} {ec}")
    rng = np.random.default_rng(args.seed)
    mc = []
    worst = 0.0
    for n in ns:
        hits = 0
        for _ in range(args.samples):
            w = random_valid(rng, n)
            hits += decide(w)[0]
        p_exact = seq[n]["realizable"] / seq[n]["total"]
        se = math.sqrt(p_exact * (1 - p_exact) / args.samples) or 1e-12
        z = (hits / args.samples - p_exact) / se
        worst = max(worst, abs(z))
        mc.append((n, hits / args.samples, p_exact, z))
        if abs(z) > 4:
            raise SystemExit(f"Monte-Carlo fraction at n = {n} is {z:.1f} standard errors off the exact count")
    # cost
    cost = []
    for n in (4, 8, 12, 24, 48):
        ws = [random_valid(rng, n) for _ in range(2000)]
        t0 = time.perf_counter()
        for w in ws:
            decide(w)
        cost.append(f"decide, n = {n}: {1e6 * (time.perf_counter() - t0) / len(ws):.1f} us per word")
    for n in (6, 12):
        ws = [tuple(int(v) for v in rng.permutation(12)[:n]) for _ in range(200)]
        t0 = time.perf_counter()
        for w in ws:
            crossing_number(w)
        cost.append(f"crossing_number, distinct letters, n = {n}: "
                    f"{1e3 * (time.perf_counter() - t0) / len(ws):.2f} ms per word")
    ws = []
    for _ in range(50):  # one single-dock letter 4 times, others distinct: 4! = 24 orders
        w = [0, 1, 0, 3, 0, 5, 0, 7]
        ws.append(tuple(w))
    t0 = time.perf_counter()
    for w in ws:
        crossing_number(w)
    cost.append(f"crossing_number, (x1) four times in 8 letters (24 orders): "
                f"{1e3 * (time.perf_counter() - t0) / len(ws):.2f} ms per word")

    out.append("Words as **sequences** (a rotation counted as a different word), all words (letters may repeat):")
    out.append("")
    out.append("| n | words | with a repeated letter | monotone | realizable, not monotone | not realizable |")
    out.append("|---|---|---|---|---|---|")
    for n in ns:
        s = seq[n]
        out.append(f"| {n} | {s['total']} | {s['with_repeats']} | {s['monotone']} | {s['realizable_non_monotone']} | "
                   f"{s['not_realizable']} |")
    out += ["", "Words with **distinct letters** (every one is realizable; sequences, and up to rotation):", "",
            "| n | sequences | monotone | realizable, not monotone | cyclic words | monotone | realizable, not "
            "monotone |", "|---|---|---|---|---|---|---|"]
    for n in ns:
        s, c = seq[n], cyc[n]
        out.append(f"| {n} | {s['distinct']} | {s['monotone']} | {s['distinct'] - s['monotone']} | {c['distinct']} | "
                   f"{c['monotone']} | {c['distinct'] - c['monotone']} |")
    out += ["", "**Up to rotation** (cyclic words), letters may repeat:", "",
            "| n | cyclic words | with a repeated letter | monotone | realizable, not monotone | not realizable |",
            "|---|---|---|---|---|---|"]
    for n in ns:
        c = cyc[n]
        out.append(f"| {n} | {c['total']} | {c['with_repeats']} | {c['monotone']} | {c['realizable_non_monotone']} | "
                   f"{c['not_realizable']} |")
    out += ["", "Checked (`benchmarks/bench_realizability_counts.py`): " + "; ".join(checks) +
            f". Every length: {args.samples} random valid sequences (numpy seed {args.seed}) decided one by one; "
            "the realizable fraction lies within "
            f"{worst:.1f} standard errors of the exact count's at every n (" +
            ", ".join(f"n = {n}: {f:.4f} vs {pe:.4f}" for n, f, pe, _ in mc) + ").",
            "", "Measured cost on this machine (shared, loaded): " + "; ".join(cost) + "."]
    text = "\n".join(out)
    print(text)
    if args.write_docs:
        path = os.path.join(REPO, "docs", "grammar.md")
        with open(path, encoding="utf-8") as fh:
            page = fh.read()
        if BEGIN not in page:
            raise SystemExit(f"docs/grammar.md has no {BEGIN} marker")
        page = page[:page.index(BEGIN)] + f"{BEGIN}\n{text}\n{END}" + page[page.index(END) + len(END):]
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(page)
    return 0


if __name__ == "__main__":
    sys.exit(main())
