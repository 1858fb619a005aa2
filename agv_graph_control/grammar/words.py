"""Words of the docking grammar: parsing, canonical form, monotonicity, nearest monotone words.

A word is a cyclic sequence of the 12 docking symbols (MATH.md section 2),
stored as a tuple of symbol indices k (symbol k sits at disc angle k pi/6). It
is *monotone* when its letters are distinct and appear in the cyclic order of
the boundary circle in one orientation: counterclockwise (increasing k,
orientation +1) or clockwise (orientation -1). Words of two or three distinct
letters are always monotone (and a two-letter word is both).

Accepted spellings: ``(x1)(y2)(x3y2)``, ``x1 y2 x3y2``, ``x1,y2,(x3 y2)``,
``(y2x3)`` for ``(x3y2)``; case and blanks do not matter. Outside brackets,
blanks and commas separate letters; inside brackets they do not.
"""

from __future__ import annotations

import re
from typing import NamedTuple, TYPE_CHECKING

from .symbols import SYMBOLS

if TYPE_CHECKING:
    from typing import Sequence

#: Fewest letters a pattern word may have.
MIN_LETTERS = 2
#: Most letters a word may have: a monotone word has at most 12 (distinct letters); a longer one
#: is still analyzed (what is out of order, the nearest monotone words) up to this length.
MAX_LETTERS = 48
#: Most characters of a word's text: every letter spelled out with blanks fits many times over.
#: Both bounds keep the work per word (a message on /agv/word_goal or /agv/scheduler/jobs)
#: small, so that no input can hold up a control loop.
MAX_WORD_CHARS = 1000

_NAME_TO_INDEX = {name: k for k, name in enumerate(SYMBOLS)}
_PART = re.compile(r"([xy])([0-9]+)")


class WordError(ValueError):
    """A word that does not parse or is not monotone; ``str()`` says what is wrong and what would be right.

    Attributes
    ----------
    word : str
        The text as given.
    canonical : str or None
        The canonical spelling, when the word parsed.
    suggestions : list of str
        Monotone words close to the given one (non-monotone words only).
    """

    def __init__(self, message: str, word: str, canonical: str | None = None, suggestions: Sequence[str] = ()):
        super().__init__(message)
        self.word = word
        self.canonical = canonical
        self.suggestions = list(suggestions)


def _symbol_from_text(token: str, source: str) -> int:
    """Index of one symbol written without its brackets, e.g. ``x3y2``, ``y2 x3`` or ``x1``."""
    body = re.sub(r"[\s,;]+", "", token.lower())
    parts = _PART.findall(body)
    if not parts or "".join(f"{p}{n}" for p, n in parts) != body:
        raise WordError(
            f"word {source!r}: cannot read the letter {token!r}; a letter is (xI), (yJ) or (xIyJ) "
            "with station numbers I, J in 1..3, for example (x1), (y2), (x3y2)", source)
    letters = {}
    for agv, num in parts:
        n = int(num)
        if n not in (1, 2, 3):
            raise WordError(f"word {source!r}: letter {token!r} names station v{n}; the Y-graph has "
                            "docking stations v1, v2, v3 only", source)
        if agv in letters:
            raise WordError(f"word {source!r}: letter {token!r} names AGV {agv} twice; a letter docks "
                            "each AGV at most once, as (x1), (y2) or (x1y2)", source)
        letters[agv] = n
    if "x" in letters and "y" in letters:
        if letters["x"] == letters["y"]:
            raise WordError(
                f"word {source!r}: letter {token!r} docks both AGVs at station v{letters['x']}; two AGVs "
                f"cannot share a dock. Use (x{letters['x']}) or (y{letters['y']}), or two different "
                "stations such as "
                f"(x{letters['x']}y{letters['x'] % 3 + 1})", source)
        name = f"(x{letters['x']}y{letters['y']})"
    elif "x" in letters:
        name = f"(x{letters['x']})"
    else:
        name = f"(y{letters['y']})"
    return _NAME_TO_INDEX[name]


def parse_word(text: str | Word | Sequence[int]) -> tuple[int, ...]:
    """Parse a word into symbol indices, without checking monotonicity.

    Parameters
    ----------
    text : str, Word or sequence of int
        The word, e.g. ``"(x1)(y2)(x3y2)"``, or already a sequence of symbol indices; a
        :class:`Word` (parsed already) gives its letters without a second parse.

    Returns
    -------
    tuple of int
        Symbol indices k in 0..11.

    Raises
    ------
    WordError
        If the text is not a word of at least ``MIN_LETTERS`` letters.
    """
    if isinstance(text, Word):
        return text.letters
    if not isinstance(text, str):
        try:
            letters = tuple(int(k) for k in text)
        except (TypeError, ValueError):
            raise WordError(f"word {text!r}: expected a string such as '(x1)(y2)(x3y2)'", str(text)) from None
        bad = [k for k in letters if not 0 <= k < len(SYMBOLS)]
        if bad:
            raise WordError(f"word {text!r}: symbol indices must be in 0..11, got {bad}", str(text))
        if len(letters) > MAX_LETTERS:
            raise WordError(f"word of {len(letters)} letters: at most {MAX_LETTERS} letters are read "
                            "(a monotone word has at most 12, one per docking symbol)",
                            f"{len(letters)} symbol indices")
        source = format_word(letters) if letters else str(text)
    else:
        if len(text) > MAX_WORD_CHARS:
            raise WordError(f"word of {len(text)} characters ({text[:24]!r}...): at most "
                            f"{MAX_WORD_CHARS} characters and {MAX_LETTERS} letters are read (a "
                            "monotone word has at most 12 letters, one per docking symbol, e.g. "
                            "(x1)(y2)(x3y2))", text[:MAX_WORD_CHARS])
        source = text
        s = text.strip()
        letters = []
        pos = 0
        while pos < len(s):
            c = s[pos]
            if c.isspace() or c in ",;":
                pos += 1
                continue
            if c == "(":
                end = s.find(")", pos)
                if end < 0:
                    raise WordError(f"word {text!r}: '(' at position {pos} is never closed by ')'", text)
                letters.append(_symbol_from_text(s[pos + 1:end], text))
                pos = end + 1
                continue
            if c == ")":
                raise WordError(f"word {text!r}: ')' at position {pos} has no matching '('", text)
            m = re.compile(r"[^\s,;()]+").match(s, pos)
            letters.append(_symbol_from_text(m.group(0), text))
            pos = m.end()
        if len(letters) > MAX_LETTERS:
            raise WordError(f"word {text[:40]!r}...: {len(letters)} letters; at most {MAX_LETTERS} are "
                            "read (a monotone word has at most 12, one per docking symbol)", text)
        letters = tuple(letters)
    if len(letters) < MIN_LETTERS:
        raise WordError(
            f"word {source!r}: a pattern needs at least {MIN_LETTERS} letters (docking events), "
            f"got {len(letters)}; for example (x1)(y2)", source)
    return letters


def format_word(letters: Sequence[int]) -> str:
    """Canonical spelling of a word given by symbol indices: ``"(x1)(y2)(x3y2)"``."""
    return "".join(SYMBOLS[int(k)] for k in letters)


def canonical(text: str | Word | Sequence[int]) -> str:
    """Canonical spelling of a word (parsed, not checked for monotonicity)."""
    return format_word(parse_word(text))


def _is_cyclically_increasing(letters) -> bool:
    """True if the distinct symbol indices increase once around the circle (ccw order)."""
    n = len(letters)
    descents = sum(1 for i in range(n) if letters[(i + 1) % n] < letters[i])
    return descents <= 1


def orientation(letters: Sequence[int]) -> int:
    """+1 (counterclockwise), -1 (clockwise) or 0 (not monotone) for distinct or repeated letters.

    A word of two distinct letters is reported +1 (it is monotone both ways).
    """
    letters = tuple(letters)
    if len(set(letters)) != len(letters):
        return 0
    if _is_cyclically_increasing(letters):
        return 1
    if _is_cyclically_increasing(letters[::-1]):
        return -1
    return 0


def is_monotone(letters: Sequence[int]) -> bool:
    """True if the letters are distinct and appear in the cyclic order in one orientation."""
    return orientation(letters) != 0


def _monotone_transitions(direction: int):
    """Transition table of the automaton that accepts the monotone subsequences of one orientation.

    A word is cyclically increasing when, read from its first letter, it is one
    increasing run ``A`` or two, ``A`` then ``B``, with every letter of ``B`` below the
    first letter of ``A`` (``direction`` -1: the same on the mirrored indices 11 - k,
    i.e. clockwise). A state is ``(run, first, last)``; ``None`` is the empty
    subsequence. Returns ``{state: {letter: next state}}`` over every reachable state.
    """
    size = len(SYMBOLS)
    table = {None: {}}
    for v in range(size):
        table[None][v] = (0, v, v)
    for first in range(size):
        for last in range(size):
            for run in (0, 1):
                moves = {}
                for v in range(size):
                    if run == 0 and v > last:
                        moves[v] = (0, first, v)
                    elif v < first and (run == 0 or v > last):
                        moves[v] = (1, first, v)
                table[(run, first, last)] = moves
    if direction < 0:
        def mirror(state):
            return None if state is None else (state[0], size - 1 - state[1], size - 1 - state[2])
        table = {mirror(state): {size - 1 - v: mirror(nxt) for v, nxt in moves.items()}
                 for state, moves in table.items()}
    return table


_TRANSITIONS = tuple(_monotone_transitions(d) for d in (1, -1))


def _longest_monotone_subsequence(letters):
    """A largest set of positions whose letters, kept in word order, form a monotone word.

    Dynamic programming over the positions and the state of the two automata of
    `_monotone_transitions` (counterclockwise and clockwise): O(n) work per state,
    i.e. O(n * 12^2) in all. Of all largest sets it returns the first in
    lexicographic order of the positions.

    Parameters
    ----------
    letters : sequence of int
        Symbol indices.

    Returns
    -------
    tuple of int
        Increasing positions into ``letters`` (every single letter is a monotone
        subsequence of one, so for a non-empty word it holds at least one position).
    """
    letters = tuple(int(k) for k in letters)
    n = len(letters)
    if n == 0:
        return ()
    # best[d][i][state]: most letters a subsequence of letters[i:] can add from ``state``.
    best = []
    for table in _TRANSITIONS:
        rows = [None] * (n + 1)
        rows[n] = dict.fromkeys(table, 0)
        for i in range(n - 1, -1, -1):
            after = rows[i + 1]
            v = letters[i]
            row = {}
            for state, moves in table.items():
                skip = after[state]
                nxt = moves.get(v)
                row[state] = max(skip, 1 + after[nxt]) if nxt is not None else skip
            rows[i] = row
        best.append(rows)
    size = max(rows[0][None] for rows in best)
    # Greedy reconstruction, the smallest position first, over both orientations at once.
    current = [(d, None) for d in range(2) if best[d][0][None] == size]
    keep, start = [], 0
    for remaining in range(size, 0, -1):
        for j in range(start, n):
            taken = []
            for d, state in current:
                nxt = _TRANSITIONS[d][state].get(letters[j])
                if nxt is not None and 1 + best[d][j + 1][nxt] == remaining:
                    taken.append((d, nxt))
            if taken:
                keep.append(j)
                current, start = taken, j + 1
                break
    return tuple(keep)


def nearest_monotone(letters: Sequence[int], limit: int = 5) -> list[tuple[int, ...]]:
    """Monotone words close to a word: drop one letter, or move one letter to another place.

    Parameters
    ----------
    letters : sequence of int
        Symbol indices.
    limit : int
        How many to return at most.

    Returns
    -------
    list of tuple of int
        Monotone words, the closest first (fewest letters lost, then fewest moves), without
        duplicates. Empty if none is within those edits (then see
        :func:`_longest_monotone_subsequence`).
    """
    letters = tuple(letters)
    n = len(letters)
    found = []
    seen = set()

    def add(cand):
        # A word and its rotations are one cyclic pattern: keep one, starting where the word starts.
        if len(cand) < MIN_LETTERS or not is_monotone(cand):
            return
        key = min(cand[i:] + cand[:i] for i in range(len(cand)))
        if key in seen:
            return
        seen.add(key)
        start = cand.index(letters[0]) if letters[0] in cand else 0
        found.append(cand[start:] + cand[:start])

    # One move or one drop leaves n - 1 or n letters: never monotone beyond 12 distinct ones.
    near = n <= len(SYMBOLS) + 1
    # Reordering one letter keeps every requested docking, so it comes first.
    for i in range(n if near else 0):
        rest = letters[:i] + letters[i + 1:]
        for j in range(n):
            if j != i:
                add(rest[:j] + (letters[i],) + rest[j:])
    for i in range(n if near else 0):
        add(letters[:i] + letters[i + 1:])
    if not found:
        keep = _longest_monotone_subsequence(letters)
        add(tuple(letters[i] for i in keep))
    return found[:limit]


class MonotonicityReport(NamedTuple):
    """Why a word is or is not monotone.

    Attributes
    ----------
    monotone : bool
    orientation : int
        +1 counterclockwise, -1 clockwise, 0 not monotone.
    reason : str
        One sentence for the user.
    out_of_order : tuple of int
        Symbol indices that break the order (or repeat), empty if monotone.
    suggestions : tuple of str
        Canonical spellings of nearby monotone words (non-monotone words only).
    """

    monotone: bool
    orientation: int
    reason: str
    out_of_order: tuple
    suggestions: tuple


def check_monotone(letters: Sequence[int]) -> MonotonicityReport:
    """Explain whether a word is monotone, naming the letters out of order if not."""
    letters = tuple(letters)
    word = format_word(letters)
    order = " ".join(SYMBOLS)
    repeated = sorted({k for k in letters if letters.count(k) > 1})
    o = orientation(letters)
    if o != 0:
        if len(letters) == 2:
            reason = f"{word} is monotone: two distinct letters are in cyclic order both ways"
        else:
            way = "counterclockwise" if o > 0 else "clockwise"
            reason = (f"{word} is monotone: its letters are distinct and follow the {way} order of the "
                      f"docking zones ({order})")
        return MonotonicityReport(True, o, reason, (), ())
    suggestions = tuple(format_word(w) for w in nearest_monotone(letters))
    hint = f"; monotone words close to it: {', '.join(suggestions)}" if suggestions else ""
    if repeated:
        names = ", ".join(SYMBOLS[k] for k in repeated)
        reason = (f"{word} is not monotone: the letter(s) {names} appear more than once, and a monotone "
                  f"word visits each docking zone at most once per cycle{hint}")
        return MonotonicityReport(False, 0, reason, tuple(repeated), suggestions)
    keep = set(_longest_monotone_subsequence(letters))
    bad = tuple(letters[i] for i in range(len(letters)) if i not in keep)
    names = ", ".join(SYMBOLS[k] for k in bad)
    reason = (f"{word} is not monotone: {names} {'is' if len(bad) == 1 else 'are'} out of the cyclic order "
              f"of the docking zones ({order}), which a monotone word follows in one direction{hint}")
    return MonotonicityReport(False, 0, reason, bad, suggestions)


class Word(NamedTuple):
    """A parsed monotone word.

    Attributes
    ----------
    letters : tuple of int
        Symbol indices in time order.
    orientation : int
        +1 counterclockwise, -1 clockwise (time order versus the cyclic order of the zones).
    """

    letters: tuple
    orientation: int

    @property
    def text(self) -> str:
        """Canonical spelling."""
        return format_word(self.letters)

    def __str__(self) -> str:
        return self.text

    def __len__(self) -> int:
        return len(self.letters)


def parse_monotone(text: str | Word | Sequence[int]) -> Word:
    """Parse a word and require it to be monotone.

    Raises
    ------
    WordError
        If it does not parse, or is not monotone (the message names the letters out of
        order and offers close monotone words).
    """
    letters = parse_word(text)
    rep = check_monotone(letters)
    if not rep.monotone:
        raise WordError(rep.reason, text if isinstance(text, str) else format_word(letters),
                        format_word(letters), rep.suggestions)
    return Word(letters, rep.orientation)
