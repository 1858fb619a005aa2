"""Which words of the docking grammar a cycle on the full configuration space can spell.

A *word* is a cyclic sequence of the 12 docking symbols with consecutive letters
distinct (cyclically); letters may repeat. It is *realizable* when the full
configuration space C (the punctured disc D plus the six fins) holds an embedded
closed curve that docks the word's letters in that cyclic order and nothing else
in between: the curves a periodic orbit of a semiflow on C can trace (a semiflow
that reaches one configuration twice repeats itself from there).

Theorem (proved in docs/grammar.md, section "Which words can be realized"): a word
is realizable if and only if no double-dock letter (x i y j) occurs in it more than
once. A double dock is one configuration (both AGVs at their stations), so an
embedded curve passes it at most once; every other word is traced by straight
chords between distinct docking points on the boundary circle, each crossing of
two chords moved onto a branch line and jumped over in the fin hanging there
(one AGV steps onto the other's edge behind it while the other passes, and steps
back).

The decision is linear in the word's length. :func:`crossing_number` gives the
fewest self-crossings in D of a cycle docking the word on the boundary circle
(the number of fin jumps of the construction): 0 exactly for the monotone words.
"""

from __future__ import annotations

import itertools
import math
from typing import NamedTuple, TYPE_CHECKING

import numpy as np

from .symbols import SYMBOLS, symbol_docks
from .words import Word, WordError, format_word, is_monotone, orientation, parse_word

if TYPE_CHECKING:
    from typing import Sequence

#: Most orderings of repeated single-dock letters searched exhaustively by :func:`crossing_number`.
EXACT_ORDERINGS = 40320


def fin_name(ray: int) -> str:
    """Name of the fin hanging on branch line ``ray`` (angle ray pi/3), e.g. ``"fin1 (|y|<|x|)"``.

    The branch line at angle ray pi/3 is the centre of the zone of symbol 2 ray: for
    (x i) it is "y at v0, x on e_i" and its fin is "both on e_i, |y| < |x|"; for (y j)
    it is "x at v0, y on e_j" and its fin is "both on e_j, |x| < |y|".
    """
    dx, dy = symbol_docks(2 * (int(ray) % 6))
    return f"fin{dx} (|y|<|x|)" if dx else f"fin{dy} (|x|<|y|)"


def fin_step(ray: int) -> str:
    """What the AGVs do on a jump through the fin of branch line ``ray``, in words."""
    dx, dy = symbol_docks(2 * (int(ray) % 6))
    if dx:
        return f"y steps onto e{dx} behind x and back"
    return f"x steps onto e{dy} behind y and back"


class Obstruction(NamedTuple):
    """Why a word is not realizable.

    Attributes
    ----------
    kind : str
        ``"repeated_double_dock"`` or ``"consecutive_repeat"``.
    letters : tuple of int
        The symbols concerned.
    message : str
        One paragraph for the user.
    suggestions : tuple of str
        Realizable words close to the given one (canonical spellings).
    """

    kind: str
    letters: tuple
    message: str
    suggestions: tuple


class Hop(NamedTuple):
    """One crossing of two arcs of the chord cycle, jumped over in a fin.

    Attributes
    ----------
    arcs : tuple of int
        Indices j, m of the crossing arcs (arc j runs from letter j to letter j+1).
    ray : int
        Branch line (angle ray pi/3) the crossing is moved onto.
    fin : str
        Name of the fin used (:func:`fin_name`).
    step : str
        The physical motion (:func:`fin_step`).
    """

    arcs: tuple
    ray: int
    fin: str
    step: str


class Realizability(NamedTuple):
    """The answer for one word.

    Attributes
    ----------
    letters : tuple of int
    monotone : bool
        Realizable on the disc alone (paper's monotonicity theorem).
    realizable : bool
        Realizable on the full configuration space.
    crossings : int or None
        Fewest self-crossings in D of a cycle docking the word on the boundary circle
        (None if not realizable).
    crossings_exact : bool
        False when the orderings of repeated letters were too many to search exhaustively;
        ``crossings`` is then the best found (an upper bound).
    dock_angles : tuple of float or None
        Docking angles (radians) of the construction, one per letter.
    hops : tuple of Hop
        The fin jumps of the construction.
    obstruction : Obstruction or None
    """

    letters: tuple
    monotone: bool
    realizable: bool
    crossings: int | None
    crossings_exact: bool
    dock_angles: tuple | None
    hops: tuple
    obstruction: Obstruction | None

    @property
    def fins(self) -> tuple:
        """Names of the fins the construction's cycle uses, sorted."""
        return tuple(sorted({h.fin for h in self.hops}))

    def route(self) -> dict | None:
        """JSON-ready description of the construction's cycle (None if not realizable)."""
        if not self.realizable:
            return None
        n = len(self.letters)
        return {
            "fins": list(self.fins),
            "hops": len(self.hops),
            "crossings_exact": self.crossings_exact,
            "dock_angles_pi_over_6": [round(t / (math.pi / 6.0), 6) for t in self.dock_angles],
            "jumps": [{"arcs": [f"{SYMBOLS[self.letters[j]]}->{SYMBOLS[self.letters[(j + 1) % n]]}"
                                for j in h.arcs],
                       "branch_line_pi_over_3": h.ray, "fin": h.fin, "step": h.step} for h in self.hops],
        }


def primitive_root(letters: Sequence[int]) -> tuple[tuple, int]:
    """The shortest word u and the largest k with ``letters == u * k``."""
    letters = tuple(letters)
    n = len(letters)
    for d in range(1, n + 1):
        if n % d == 0 and letters[:d] * (n // d) == letters:
            return letters[:d], n // d
    return letters, 1


def _merge_repeats(letters) -> tuple:
    """Drop letters equal to their predecessor (cyclically), as the docking events would read them."""
    out = list(letters)
    changed = True
    while changed and len(out) > 1:
        changed = False
        for i in range(1, len(out)):
            if out[i] == out[i - 1]:
                del out[i]
                changed = True
                break
        if not changed and len(out) > 1 and out[0] == out[-1]:
            del out[-1]
            changed = True
    return tuple(out)


def _suggest(letters, limit: int = 4) -> tuple:
    """Realizable words obtained by keeping one occurrence of each repeated double dock."""
    found = []
    root, k = primitive_root(letters)
    if k > 1 and decide(root)[0]:
        found.append(format_word(root))
    seen = {min(root[j:] + root[:j] for j in range(len(root)))} if found else set()
    repeated = [k for k in sorted(set(letters)) if k % 2 == 1 and letters.count(k) > 1]
    places = [[i for i, w in enumerate(letters) if w == k] for k in repeated]
    for keep in itertools.product(*places):
        drop = {i for p in places for i in p} - set(keep)
        cand = _merge_repeats(tuple(w for i, w in enumerate(letters) if i not in drop))
        if len(cand) < 2 or not decide(cand)[0]:
            continue
        key = min(cand[j:] + cand[:j] for j in range(len(cand)))
        if key not in seen:
            seen.add(key)
            found.append(format_word(cand))
        if len(found) >= limit:
            break
    return tuple(found[:limit])


def decide(letters: Sequence[int]) -> tuple[bool, Obstruction | None]:
    """Decide realizability: linear time, no search.

    Parameters
    ----------
    letters : sequence of int
        Symbol indices in time order, at least 2.

    Returns
    -------
    realizable : bool
    obstruction : Obstruction or None
        None when realizable.
    """
    letters = tuple(int(k) for k in letters)
    word = format_word(letters)
    n = len(letters)
    same = [i for i in range(n) if letters[i] == letters[(i + 1) % n]]
    if same:
        i = same[0]
        where = "at the end and the start" if i == n - 1 else f"at positions {i + 1} and {i + 2}"
        msg = (f"{word} has the letter {SYMBOLS[letters[i]]} twice in a row ({where}, the word being "
               "cyclic): staying docked is one docking event, so write it once")
        if len(_merge_repeats(letters)) < 2:
            k = letters[i]
            other = next(format_word((k, v)) for v in range(len(SYMBOLS))
                         if v != k and orientation((k, v)) != 0)
            msg += f", and add another letter: a word needs at least 2, for example {other}"
        return False, Obstruction("consecutive_repeat", (letters[i],), msg, (format_word(_merge_repeats(letters)),)
                                  if len(_merge_repeats(letters)) >= 2 else ())
    counts = {k: letters.count(k) for k in set(letters)}
    doubles = sorted(k for k, c in counts.items() if k % 2 == 1 and c > 1)
    if doubles:
        parts = []
        for k in doubles:
            dx, dy = symbol_docks(k)
            parts.append(f"{SYMBOLS[k]} (x at v{dx} and y at v{dy} at once) {counts[k]} times")
        root, power = primitive_root(letters)
        msg = (f"{word} is not realizable: it docks {', '.join(parts)}. A double dock is one single "
               "configuration of the pair, and a cycle can pass through a configuration only once per lap: "
               "a controller that brings the AGVs back to the same configuration repeats from there "
               "what it did the first time, so the lap would end at the second visit.")
        if power > 1:
            msg += (f" The word is {format_word(root)} repeated {power} times: run {format_word(root)}, "
                    f"whose cycle docks this word every {power} laps.")
        return False, Obstruction("repeated_double_dock", tuple(doubles), msg, ())
    return True, None


def _dock_angles(letters, orders) -> np.ndarray:
    """Docking angles: corners at k pi/6; the visits of a single-dock letter spread inside its arc."""
    letters = tuple(letters)
    angles = np.zeros(len(letters))
    for k in set(letters):
        pos = [i for i, w in enumerate(letters) if w == k]
        if k % 2 == 1:
            angles[pos[0]] = k * math.pi / 6.0
            continue
        order = orders.get(k, tuple(range(len(pos))))
        m = len(pos)
        for rank, idx in enumerate(order):
            angles[pos[idx]] = (k - 1) * math.pi / 6.0 + (rank + 1) * (math.pi / 3.0) / (m + 1)
    return angles


def _chord_crossings(angles) -> list[tuple[int, int]]:
    """Pairs (j, m) of non-adjacent chords q_j q_{j+1}, q_m q_{m+1} whose endpoints interleave."""
    n = len(angles)
    if n < 4:
        return []
    t = np.mod(np.asarray(angles, dtype=float), 2 * math.pi)
    nxt = np.roll(t, -1)
    a, b = np.minimum(t, nxt), np.maximum(t, nxt)   # chord j spans (a[j], b[j])
    # All pairs at once (a Python double loop took seconds on a 48-letter word): chord m's ends
    # t[m], nxt[m] on either side of chord j's span, for j < m not adjacent (cyclically).
    inside_c = (a[:, None] < t[None, :]) & (t[None, :] < b[:, None])
    inside_d = (a[:, None] < nxt[None, :]) & (nxt[None, :] < b[:, None])
    j, m = np.triu_indices(n, 1)
    gap = m - j
    keep = (gap != 1) & (gap != n - 1) & (inside_c[j, m] != inside_d[j, m])
    return list(zip(j[keep].tolist(), m[keep].tolist()))


def _all_orders(letters):
    """Every assignment of an order to the visits of each repeated single-dock letter."""
    reps = [k for k in sorted(set(letters)) if k % 2 == 0 and letters.count(k) > 1]
    # count before listing: a letter repeated 12 times has 12! orders (no memory holds them)
    total = math.prod(math.factorial(letters.count(k)) for k in reps)
    if total > EXACT_ORDERINGS:
        return reps, None
    return reps, [list(itertools.permutations(range(letters.count(k)))) for k in reps]


def crossing_number(letters: Sequence[int]) -> tuple[int, bool, np.ndarray]:
    """Fewest self-crossings in D of a closed curve docking the word on the boundary circle.

    Arcs j and m of such a curve whose endpoints interleave on the circle (and that share
    no endpoint) cross an odd number of times; straight chords cross exactly those pairs
    once. So the number is the minimum, over the orders in which the visits of each
    repeated single-dock letter sit inside its arc, of the number of interleaved pairs.

    Returns
    -------
    crossings : int
    exact : bool
        False if more than ``EXACT_ORDERINGS`` orders would be needed; a local search
        (swapping two visits while it helps) then gives an upper bound.
    angles : ndarray
        Docking angles of a best order found.
    """
    letters = tuple(int(k) for k in letters)
    reps, choices = _all_orders(letters)
    if choices is not None:
        best = None
        for combo in itertools.product(*choices) if choices else [()]:
            orders = dict(zip(reps, combo))
            ang = _dock_angles(letters, orders)
            c = len(_chord_crossings(ang))
            if best is None or c < best[0]:
                best = (c, ang)
                if c == 0:
                    break
        return best[0], True, best[1]
    orders = {k: list(range(letters.count(k))) for k in reps}
    ang = _dock_angles(letters, {k: tuple(v) for k, v in orders.items()})
    best = len(_chord_crossings(ang))
    improved = True
    while improved:
        improved = False
        for k in reps:
            for i, j in itertools.combinations(range(len(orders[k])), 2):
                orders[k][i], orders[k][j] = orders[k][j], orders[k][i]
                a2 = _dock_angles(letters, {kk: tuple(v) for kk, v in orders.items()})
                c = len(_chord_crossings(a2))
                if c < best:
                    best, ang, improved = c, a2, True
                else:
                    orders[k][i], orders[k][j] = orders[k][j], orders[k][i]
    return best, False, ang


def _crossing_ray(angles, j, m) -> int:
    """Branch line nearest (in angle) to the crossing point of straight chords j and m."""
    n = len(angles)
    p = np.array([[math.cos(angles[i]), math.sin(angles[i])] for i in (j, (j + 1) % n, m, (m + 1) % n)])
    d1, d2 = p[1] - p[0], p[3] - p[2]
    s, _ = np.linalg.solve(np.column_stack([d1, -d2]), p[2] - p[0])
    x = p[0] + s * d1
    phi = math.atan2(x[1], x[0]) % (2 * math.pi)
    return int(round(phi / (math.pi / 3.0))) % 6


def analyze(letters: Sequence[int]) -> Realizability:
    """Monotone, realizable, the construction's fin jumps, or the obstruction.

    Parameters
    ----------
    letters : sequence of int
        Symbol indices in time order (at least 2).
    """
    letters = tuple(int(k) for k in letters)
    ok, obstruction = decide(letters)
    if not ok:
        if obstruction.kind == "repeated_double_dock":
            obstruction = obstruction._replace(suggestions=_suggest(letters))
        return Realizability(letters, False, False, None, True, None, (), obstruction)
    crossings, exact, angles = crossing_number(letters)
    hops = []
    for j, m in _chord_crossings(angles):
        ray = _crossing_ray(angles, j, m)
        hops.append(Hop((j, m), ray, fin_name(ray), fin_step(ray)))
    return Realizability(letters, is_monotone(letters), True, crossings, exact,
                         tuple(float(t) for t in angles), tuple(hops), None)


# ---------------------------------------------------------------------------------------------
# Counting


def _closed_walks(k: int, n: int) -> int:
    """Cyclic sequences of length n over k letters with consecutive letters distinct."""
    return (k - 1) ** n + (-1) ** n * (k - 1)


def count_sequences(n: int) -> dict:
    """Words of length n (as sequences: rotations counted apart), by kind, computed exactly.

    Returns
    -------
    dict
        ``total`` (consecutive letters distinct, cyclically), ``distinct`` (all letters distinct),
        ``monotone``, ``realizable`` (monotone included), ``realizable_non_monotone``,
        ``not_realizable``, ``with_repeats`` (total - distinct).
    """
    total = _closed_walks(12, n)
    distinct = math.perm(12, n) if n <= 12 else 0
    if n == 2:
        monotone = math.comb(12, 2) * 2
    elif n <= 12:
        monotone = math.comb(12, n) * n * 2
    else:
        monotone = 0
    # Realizable: each of the 6 corners at most once. Choose the corner positions P (corners are
    # distinct letters, so neighbouring corner positions are fine) and fill the other positions with
    # the 6 single-dock letters, consecutive ones distinct: a run of L positions between corners has
    # 6 * 5^(L-1) fillings; with no corner the whole cycle has closed_walks(6, n).
    realizable = 0
    for size in range(0, min(6, n) + 1):
        for pos in itertools.combinations(range(n), size):
            if size == 0:
                fill = _closed_walks(6, n)
            else:
                fill = 1
                for idx, p in enumerate(pos):
                    q = pos[(idx + 1) % size]
                    run = (q - p - 1) % n if size > 1 else n - 1
                    if run > 0:
                        fill *= 6 * 5 ** (run - 1)
            realizable += fill * math.perm(6, size)
    return {"length": n, "total": total, "distinct": distinct, "with_repeats": total - distinct,
            "monotone": monotone, "realizable": realizable,
            "realizable_non_monotone": realizable - monotone, "not_realizable": total - realizable}


def count_sequences_by_enumeration(n: int) -> dict:
    """The same counts as :func:`count_sequences` by listing every sequence (small n only)."""
    out = {"length": n, "total": 0, "distinct": 0, "monotone": 0, "realizable": 0}
    for w in itertools.product(range(12), repeat=n):
        if any(w[i] == w[(i + 1) % n] for i in range(n)):
            continue
        out["total"] += 1
        out["distinct"] += len(set(w)) == n
        out["monotone"] += is_monotone(w)
        out["realizable"] += decide(w)[0]
    out["with_repeats"] = out["total"] - out["distinct"]
    out["realizable_non_monotone"] = out["realizable"] - out["monotone"]
    out["not_realizable"] = out["total"] - out["realizable"]
    return out


def _euler_phi(m: int) -> int:
    return sum(1 for i in range(1, m + 1) if math.gcd(i, m) == 1)


def count_cyclic_classes(n: int) -> dict:
    """Words of length n up to rotation (cyclic words), by kind, by Burnside's lemma.

    A rotation by s fixes exactly the sequences of period d = gcd(n, s); such a sequence
    repeats a valid sequence of length d n/d times, so for n/d >= 2 it can contain no
    double dock if it is to be realizable.
    """
    def fixed(d: int, kind: str) -> int:
        reps = n // d
        if kind == "total":
            return _closed_walks(12, d) if d > 1 else 0
        if kind == "distinct":
            return math.perm(12, n) if d == n else 0
        if kind == "monotone":
            return count_sequences(n)["monotone"] if d == n else 0
        # realizable
        if d == n:
            return count_sequences(n)["realizable"]
        return _closed_walks(6, d) if d > 1 and reps >= 2 else 0

    out = {"length": n}
    for kind in ("total", "distinct", "monotone", "realizable"):
        s = sum(_euler_phi(n // d) * fixed(d, kind) for d in range(1, n + 1) if n % d == 0)
        assert s % n == 0
        out[kind] = s // n
    out["with_repeats"] = out["total"] - out["distinct"]
    out["realizable_non_monotone"] = out["realizable"] - out["monotone"]
    out["not_realizable"] = out["total"] - out["realizable"]
    return out


def count_cyclic_classes_by_enumeration(n: int) -> dict:
    """The same counts as :func:`count_cyclic_classes` by listing sequences (small n only)."""
    seen = set()
    out = {"length": n, "total": 0, "distinct": 0, "monotone": 0, "realizable": 0}
    for w in itertools.product(range(12), repeat=n):
        if any(w[i] == w[(i + 1) % n] for i in range(n)):
            continue
        key = min(w[i:] + w[:i] for i in range(n))
        if key in seen:
            continue
        seen.add(key)
        out["total"] += 1
        out["distinct"] += len(set(w)) == n
        out["monotone"] += is_monotone(w)
        out["realizable"] += decide(w)[0]
    out["with_repeats"] = out["total"] - out["distinct"]
    out["realizable_non_monotone"] = out["realizable"] - out["monotone"]
    out["not_realizable"] = out["total"] - out["realizable"]
    return out


def parse_realizable(text: str | Word | Sequence[int]) -> Word:
    """Parse a word and require it to be realizable on the full configuration space.

    Monotone words and every other word in which no double dock occurs twice
    (this module, docs/grammar.md "Which words can be realized"). The
    returned :class:`Word` has orientation +1 or -1 if the word is monotone, 0 otherwise
    (it then runs through the fins).

    Raises
    ------
    WordError
        If it does not parse, or is not realizable (the message gives the obstruction;
        ``suggestions`` realizable words close to it).
    """
    letters = parse_word(text)
    ok, _ = decide(letters)
    if not ok:
        obstruction = analyze(letters).obstruction
        stop = "" if obstruction.message.rstrip().endswith(".") else "."
        close = (f"{stop} Realizable words close to it: {', '.join(obstruction.suggestions)}."
                 if obstruction.suggestions else "")
        raise WordError(obstruction.message + close, text if isinstance(text, str) else format_word(letters),
                        format_word(letters), obstruction.suggestions)
    return Word(letters, orientation(letters))
