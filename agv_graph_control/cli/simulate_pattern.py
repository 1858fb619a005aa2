"""``agv simulate pattern --word WORD``: the chord-switching controller realizing a word, from random starts."""

from __future__ import annotations

import dataclasses

from agv_graph_control.cli._common import (add_batch_arguments, check_batch_arguments, fail, print_json,
                                           print_summary, run_batch)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "pattern", help="a docking pattern (word) realized by the chord-switching controller",
        description="Simulate the pattern field of a monotone word (MATH.md sections 4 and 7) event-exactly "
                    "from N random starts, a third of them on the fins, and report collisions, the minimum "
                    "separation, Lyapunov increases (of the chord Lyapunov functions), the docking cycle of "
                    "the last lap and its period. Exit 2 for a word that does not parse or is not monotone.")
    p.add_argument("--word", required=True, help="the word, e.g. '(x1)(y2)(x3y2)'")
    add_batch_arguments(p, starts=50, duration=100.0)
    p.add_argument("--dwell", type=float, default=0.5, help="time each docking is held (default 0.5)")
    p.add_argument("--omega", type=float, default=None, help="angular speed along the chords (default 0.5)")
    p.add_argument("--winding", type=int, choices=(0, 1), default=None,
                   help="force winding 0 or 1 (default: the W_d-optimal one, 1 for a tie)")
    p.add_argument("--tuning", choices=("chords", "time_optimal"), default="chords",
                   help="chords: the chord-switching controller (default); time_optimal: track the word's "
                        "time-optimal lap (the chords take over away from it)")
    p.add_argument("--separation", type=float, default=0.1,
                   help="with --tuning time_optimal: the separation delta the lap keeps (default 0.1)")
    p.add_argument("--max-step", type=float, default=0.02, help="largest integration step (default 0.02)")
    p.set_defaults(func=run)


def run(args) -> int:
    from agv_graph_control.grammar.chords import ChordParameters
    from agv_graph_control.grammar.pattern_field import PatternField, debounce_events, same_cycle
    from agv_graph_control.grammar.symbols import SYMBOLS
    from agv_graph_control.grammar.words import WordError

    msg = check_batch_arguments(args)
    if msg:
        return fail(msg, args.json)
    try:
        params = ChordParameters() if args.omega is None else ChordParameters(omega=args.omega)
        fld = PatternField(args.word, dwell=args.dwell, winding=args.winding, parameters=params,
                           tuning=args.tuning, separation=args.separation)
    except WordError as exc:
        return fail(str(exc), args.json, word=exc.canonical or args.word, monotone=False,
                    suggestions=exc.suggestions)
    except ValueError as exc:
        return fail(str(exc), args.json, word=args.word)
    ctrl = fld.controller
    _, summary, elapsed = run_batch(
        fld, args, post=lambda r: dataclasses.replace(r, events=[debounce_events(ev) for ev in r.events]))
    letters = list(ctrl.word.letters)
    cycle = [SYMBOLS.index(s) for s in summary["cycle"]]
    matches = same_cycle(cycle, ctrl.word) if cycle else False
    if matches:  # print the lap starting where the word starts
        i = cycle.index(letters[0])
        summary["cycle"] = [SYMBOLS[k] for k in cycle[i:] + cycle[:i]]
    summary.update(word=ctrl.text, winding=ctrl.winding, signed_winding=ctrl.winding * ctrl.word.orientation,
                   dwell=fld.dwell, omega=params.omega, tuning=args.tuning, matches_word=bool(matches))
    if args.json:
        print_json(summary)
    else:
        print_summary(f"pattern {ctrl.text} (winding {ctrl.winding}, dwell {fld.dwell:g}): {args.starts} starts, "
                      f"{args.duration:g} time units each", summary, elapsed)
        print(f"  realizes the word   {'yes' if matches else 'no'}")
    return 1 if summary["collisions"] else 0
