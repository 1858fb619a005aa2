"""``agv word analyze WORD``: explain a word of the docking grammar (MATH.md sections 2 and 7)."""

from __future__ import annotations

import json
import math
import sys

from agv_graph_control.cli._common import error


def analyze(text) -> tuple[dict, int]:
    """Analysis of a word as a JSON-ready dict, and the exit code (0, or 2 for a bad word).

    Keys: ``word`` (canonical, or the text as given if it does not parse), ``input``,
    ``parsed``, ``monotone``, ``reason``, ``orientation`` (+1 ccw, -1 cw, 0), ``suggestions``,
    ``gaps`` (supremal gaps, radians), ``gaps_pi_over_6``, ``largest_gap``,
    ``centre_gaps_pi_over_6`` (the paper's rule, for comparison), ``wd_winding0``, ``wd_winding1``,
    ``winding`` (0 or 1), ``signed_winding``, ``tie``, ``j_star`` (the arc a winding 0 cycle
    routes the other way), and on the full configuration space (disc and fins, docs/grammar.md
    "Which words can be realized"): ``realizable``, ``crossings`` (fewest self-crossings on the
    disc, each jumped over in a fin), ``route`` (the fins the construction's cycle uses, its
    jumps and docking angles; null if not realizable), ``obstruction`` (why not, null if
    realizable), ``obstruction_suggestions``. A realizable word exits 0 (monotone or not); the
    gap fields are those of monotone words only (null otherwise).
    """
    from agv_graph_control.grammar import realizability
    from agv_graph_control.grammar.gap_angles import analyze_gaps, centre_gaps
    from agv_graph_control.grammar.words import WordError, check_monotone, format_word, parse_word

    out = {"input": text, "word": text, "parsed": False, "monotone": False, "reason": "",
           "orientation": 0, "suggestions": [], "gaps": None, "gaps_pi_over_6": None,
           "largest_gap": None, "centre_gaps_pi_over_6": None, "wd_winding0": None,
           "wd_winding1": None, "winding": None, "signed_winding": None, "tie": None, "j_star": None,
           "realizable": False, "crossings": None, "route": None, "obstruction": None,
           "obstruction_suggestions": []}
    try:
        letters = parse_word(text)
    except WordError as exc:
        out["reason"] = str(exc)
        return out, 2
    rep = check_monotone(letters)
    out.update(word=format_word(letters), parsed=True, monotone=rep.monotone, reason=rep.reason,
               orientation=rep.orientation, suggestions=list(rep.suggestions))
    real = realizability.analyze(letters)
    out.update(realizable=real.realizable, crossings=real.crossings, route=real.route(),
               obstruction=real.obstruction.message if real.obstruction else None,
               obstruction_suggestions=list(real.obstruction.suggestions) if real.obstruction else [])
    if not rep.monotone:
        return out, 0 if real.realizable else 2
    g = analyze_gaps(letters, rep.orientation)
    unit = math.pi / 6.0
    out.update(gaps=[gj * unit for gj in g.gaps], gaps_pi_over_6=list(g.gaps), largest_gap=g.largest * unit,
               centre_gaps_pi_over_6=list(centre_gaps(letters, rep.orientation)),
               wd_winding0=g.wd_winding0, wd_winding1=g.wd_winding1, winding=g.winding,
               signed_winding=g.signed_winding, tie=g.tie, j_star=g.j_star)
    return out, 0


def _angle(units: int) -> str:
    """An angle in units of pi/6 written as a multiple of pi."""
    from fractions import Fraction

    f = Fraction(units, 6)
    if f == 0:
        return "0"
    num = "" if f.numerator == 1 else str(f.numerator)
    return f"{num}pi" if f.denominator == 1 else f"{num}pi/{f.denominator}"


def format_text(out: dict) -> str:
    """Human-readable report of :func:`analyze`."""
    from agv_graph_control.grammar.words import parse_word
    from agv_graph_control.grammar.symbols import SYMBOLS

    lines = [f"word: {out['word']}"]
    if not out["parsed"]:
        lines.append(f"error: {out['reason']}")
        return "\n".join(lines)
    lines.append(f"monotone: {'yes' if out['monotone'] else 'no'} ({out['reason']})")
    lines.extend(_realizability_lines(out))
    if not out["monotone"]:
        return "\n".join(lines)
    way = {1: "counterclockwise", -1: "clockwise"}[out["orientation"]]
    lines.append(f"orientation: {way}" + (" (two letters: either way)" if len(out["gaps_pi_over_6"]) == 2 else ""))
    letters = parse_word(out["word"])
    n = len(letters)
    lines.append("supremal gaps (trailing end of one zone to leading end of the next):")
    for j, g in enumerate(out["gaps_pi_over_6"]):
        lines.append(f"  {SYMBOLS[letters[j]]} -> {SYMBOLS[letters[(j + 1) % n]]}: {_angle(g)}")
    lines.append(f"largest gap G = {_angle(max(out['gaps_pi_over_6']))}")
    lines.append(f"W_d (passages through v0 per cycle): winding 0: {out['wd_winding0']}, winding +-1: "
                 f"{out['wd_winding1']}")
    if out["tie"]:
        choice = f"tie (G = pi); the controller uses winding {out['winding']}"
    elif out["winding"] == 0:
        choice = (f"winding 0 (G > pi: the arc {SYMBOLS[letters[out['j_star']]]} -> "
                  f"{SYMBOLS[letters[(out['j_star'] + 1) % n]]} is routed the other way)")
    else:
        choice = "winding +-1 (G < pi)"
    lines.append(f"W_d-optimal winding: {choice}")
    return "\n".join(lines)


def _realizability_lines(out: dict) -> list[str]:
    """The lines on realizability through the fins (docs/grammar.md "Which words can be realized")."""
    if not out["realizable"]:
        return [f"realizable: no ({out['obstruction']})"]
    route = out["route"]
    if out["monotone"]:
        return ["realizable: yes (monotone: a cycle on the disc, no fin needed)"]
    exact = "" if route["crossings_exact"] else " at most"
    lines = [f"realizable: yes, through the fins (a cycle docking it on the disc boundary crosses itself"
             f"{exact} {out['crossings']} time(s); each crossing is jumped over in a fin)",
             f"route: fins {', '.join(route['fins'])}"]
    for jump in route["jumps"]:
        lines.append(f"  arcs {jump['arcs'][0]} and {jump['arcs'][1]} cross: jumped in {jump['fin']} "
                     f"({jump['step']})")
    return lines


def _handle_analyze(args) -> int:
    text = " ".join(args.word)
    out, code = analyze(text)
    if args.json:
        if code != 0:  # the README's convention for a refusal: {"error": ...} besides the report
            out = {"error": out["obstruction"] or out["reason"], **out}
        print(json.dumps(out, indent=2))
    elif code == 0:
        print(format_text(out))
    else:
        if out["parsed"]:
            print(f"word: {out['word']}", file=sys.stdout)
        reason = out["obstruction"] if out["obstruction"] else out["reason"]
        error(reason)
        if out["obstruction_suggestions"]:
            print(f"realizable words close to it: {', '.join(out['obstruction_suggestions'])}", file=sys.stderr)
    return code


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "word", help="explain a word of the docking grammar",
        description="Words of the docking grammar: twelve symbols (x1) (x1y2) (y2) (x3y2) (x3) (x3y1) "
                    "(y1) (x2y1) (x2) (x2y3) (y3) (x1y3) in their cyclic order.")
    sub = parser.add_subparsers(dest="word_command", metavar="ACTION")
    p = sub.add_parser(
        "analyze", help="canonical form, monotonicity, realizability, gap angles, W_d and the optimal winding",
        description="Print the canonical word, whether it is monotone (and why), whether it is "
                    "realizable on the full configuration space (through the fins: which fins its "
                    "cycle uses, or why it cannot be realized), and for monotone words the supremal "
                    "gap angles, W_d for winding 0 and +-1 and the W_d-optimal winding. Exit 2 for a "
                    "word that does not parse or is not realizable.")
    p.add_argument("word", nargs="+", help="the word, e.g. '(x1)(y2)(x3y2)' or x1 y2 x3y2")
    p.add_argument("--json", action="store_true", help="print a JSON object instead of text")
    p.set_defaults(func=_handle_analyze)
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])
