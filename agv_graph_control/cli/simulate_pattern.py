"""``agv simulate pattern --word WORD``: the chord-switching controller realizing a word, from random starts."""

from __future__ import annotations

import dataclasses

from agv_graph_control.cli._common import (add_batch_arguments, check_batch_arguments, fail, print_json,
                                           print_summary, run_batch)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "pattern", help="a docking pattern (word) realized as an attracting cycle",
        description="Simulate the pattern field of a realizable word event-exactly from N random starts, a "
                    "third of them on the fins, and report collisions, the minimum separation, Lyapunov "
                    "increases, the docking cycle of the last lap and its period. A monotone word runs on the "
                    "chord-switching controller (MATH.md sections 4 and 7), any other realizable word on the fin "
                    "controller (docs/grammar.md, 'Patterns through the fins'). Exit 0 when safe and no Lyapunov "
                    "function rose, 1 on a collision or a rise, 2 for a word that does not parse or is not "
                    "realizable or a bad option.")
    p.add_argument("--word", required=True, help="the word, e.g. '(x1)(y2)(x3y2)'")
    add_batch_arguments(p, starts=50, duration=100.0)
    p.add_argument("--dwell", type=float, default=0.5, help="time each docking is held (default 0.5)")
    p.add_argument("--omega", type=float, default=None,
                   help="angular speed along the chords (default 0.5; with --tuning time_optimal "
                   "only the chord controller's, the fallback away from the lap)")
    p.add_argument("--winding", type=int, choices=(0, 1), default=None,
                   help="force winding 0 or 1 (default: the W_d-optimal one, 1 for a tie; with "
                   "--tuning time_optimal the lap is the time-optimal one whatever this says, and "
                   "the winding is the fallback chord controller's)")
    p.add_argument("--tuning", choices=("chords", "time_optimal"), default="chords",
                   help="chords: the chord-switching controller (default); time_optimal: track the word's "
                        "time-optimal lap (the chords take over away from it)")
    p.add_argument("--separation", type=float, default=None,
                   help="with --tuning time_optimal: the separation delta the lap keeps (default 0.1, the "
                   "supervisor's pattern_separation, which takes at most 0.5)")
    p.add_argument("--max-step", type=float, default=0.02, help="largest integration step (default 0.02)")
    p.set_defaults(func=run)


def run(args) -> int:
    from agv_graph_control.patterns.chords import ChordParameters
    from agv_graph_control.patterns.pattern_field import PatternField, debounce_events, same_cycle
    from agv_graph_control.grammar.symbols import SYMBOLS
    from agv_graph_control.grammar.words import WordError

    msg = check_batch_arguments(args)
    if msg:
        return fail(msg, args.json)
    from agv_graph_control.control.settings import SupervisorSettings

    if args.separation is not None and args.tuning != "time_optimal":
        return fail(f"--separation {args.separation:g} shapes the time-tuned lap: give it with --tuning "
                    "time_optimal (the chords keep their own separation)", args.json)
    if args.separation is None:
        args.separation = SupervisorSettings.pattern_separation
    try:
        from agv_graph_control.grammar.words import is_monotone, parse_word

        letters = parse_word(args.word)
        if not is_monotone(letters) and (args.winding is not None or args.omega is not None):
            return fail("--winding and --omega shape the chord controller of monotone words; "
                        f"{args.word!r} is not monotone and runs on the fin controller: leave them out",
                        args.json, word=args.word)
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
    # a word that repeats a shorter one, such as (x1)(y1)(x1)(y1), shows as its root in the events
    repeats = len(letters) // len(cycle) if cycle and len(letters) % len(cycle) == 0 else 1
    if repeats > 1 and same_cycle(cycle * repeats, ctrl.word):
        cycle = cycle * repeats
        summary["period"] = summary["period"] * repeats if summary["period"] is not None else None
    matches = same_cycle(cycle, ctrl.word) if cycle else False
    if matches:  # print the lap starting where the word starts
        i = cycle.index(letters[0])
        summary["cycle"] = [SYMBOLS[k] for k in cycle[i:] + cycle[:i]]
    fins = ctrl.word.orientation == 0
    if fins:  # not monotone: the fin controller; its winding is the reference cycle's, signed
        summary.update(word=ctrl.text, winding=abs(ctrl.winding), signed_winding=ctrl.winding, dwell=fld.dwell,
                       omega=None, tuning=args.tuning, controller="fins", matches_word=bool(matches),
                       reference=ctrl.summary())
    else:
        summary.update(word=ctrl.text, winding=ctrl.winding, signed_winding=ctrl.winding * ctrl.word.orientation,
                       dwell=fld.dwell, omega=params.omega, tuning=args.tuning, controller="chords"
                       if args.tuning == "chords" else "time_optimal", matches_word=bool(matches))
    if args.json:
        print_json(summary)
    else:
        how = f"through the fins, winding {ctrl.winding}" if fins else f"winding {ctrl.winding}"
        print_summary(f"pattern {ctrl.text} ({how}, dwell {fld.dwell:g}): {args.starts} starts, "
                      f"{args.duration:g} time units each", summary, elapsed)
        if fins:
            ref = summary["reference"]
            # The JSON's own fields: the reference may be a grid cycle or a lap off the grid.
            grid = "on the grid" if ref["embedded"] else "not on the grid"
            print(f"  reference cycle     {ref['reference']}: {ref['waypoints']} waypoints (mesh "
                  f"{ref['mesh']:g}, {grid}), fins {', '.join(ref['fins']) or 'none'}, "
                  f"period on it {ref['cycle_period']:.4g}")
        print(f"  realizes the word   {'yes' if matches else 'no'}")
    # As agv simulate navigate: a rise of the Lyapunov function is a broken guarantee
    # (docs/grammar.md: it never rises, along the flow or at a switch), not a detail of the JSON.
    return 1 if summary["collisions"] or summary.get("lyapunov_increases") else 0
