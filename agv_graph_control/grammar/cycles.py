"""Docking cycles of one run: debounced events, the settled lap, its canonical rotation.

Pure functions of event lists ``[(t, symbol)]`` (symbol indices of `grammar.symbols`), used by
the simulation (`sim.semiflow`, `sim.batch`), the pattern fields, the ROS measurements and the
tests alike.

Debouncing has one rule, `add_event`: the integrator applies it as it records events
(`sim.semiflow.simulate`) and `debounce_events` applies it to a recorded list. The live
supervisor's `control.docking.DockingDetector` cannot take back an event it has published, so
it waits instead: a single dock is reported once it has been held ``min_hold`` (of sampled
time), a double dock at once (it may be seen for one sample only).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from typing import Sequence

#: Docking events held for less than this (time units) are dropped by :func:`debounce_events`.
MIN_HOLD = 1e-9


def debounce_events(events: Sequence[tuple[float, int]], min_hold: float = MIN_HOLD) -> list[tuple[float, int]]:
    """Drop docking events that another event follows within ``min_hold``.

    When both AGVs reach a double dock together, their docking thresholds are
    crossed a few floating-point units apart, and an event-exact integrator
    records the single-dock symbol of the first for a time of order 1e-15. Such
    an event is an artefact, not a docking; this keeps the last event of every
    such burst.

    Parameters
    ----------
    events : list of (float, int)
        (time, symbol) of one run, in time order.
    min_hold : float
        Shortest time a symbol must be held to count.

    Returns
    -------
    list of (float, int)
    """
    out: list[tuple[float, int]] = []
    for t, k in events:
        add_event(out, t, k, min_hold)
    return out


def add_event(events: list[tuple[float, int]], t: float, symbol: int, min_hold: float = MIN_HOLD,
              keep_first: bool = False) -> None:
    """Record docking event ``(t, symbol)`` in ``events`` (in place), debounced.

    The one debouncing rule: the event recorded last is taken back when this one follows it
    within ``min_hold`` (with ``keep_first``, never the list's first event); then ``symbol`` is
    recorded unless it equals the last symbol kept (a word never repeats a letter). Recording a
    list's events one by one gives `debounce_events` of it.

    Parameters
    ----------
    events : list of (float, int)
        The events recorded so far, in time order; changed in place.
    t : float
        Time of the new event (not before the last one).
    symbol : int
        Its symbol index.
    min_hold : float
        Shortest time a symbol must be held to count.
    keep_first : bool
        Never take back the first event (the integrator's: the dock a run starts in).
    """
    if events and t - events[-1][0] < min_hold and (not keep_first or len(events) > 1):
        events.pop()
    if not events or events[-1][1] != symbol:
        events.append((t, symbol))


def last_lap(events: Sequence[tuple[float, int]],
             min_repeats: int = 2) -> tuple[list[int] | None, float | None]:
    """The docking cycle an event sequence has settled into.

    Parameters
    ----------
    events : list of (float, int)
        Docking events (time, symbol) of one run.
    min_repeats : int
        How many consecutive repetitions of the cycle the tail must show.

    Returns
    -------
    cycle : list of int or None
        The shortest block of symbols the tail of the sequence repeats, ending
        with the last event; None if the tail shows no repetition.
    period : float or None
        Time between the last two entries of the cycle's last symbol at the same
        position (one lap).
    """
    syms = [s for _, s in events]
    times = [t for t, _ in events]
    n = len(syms)
    for p in range(1, n // min_repeats + 1):
        tail = syms[n - p:]
        if all(syms[n - (r + 1) * p: n - r * p] == tail for r in range(min_repeats)):
            period = times[n - 1] - times[n - 1 - p]
            return tail, period
    return None, None


def canonical_rotation(cycle: Sequence[int]) -> list[int]:
    """Rotate a cycle of symbol indices to its lexicographically least rotation.

    For distinct symbols that is the rotation starting at the smallest one; with a repeated
    symbol (words through the fins) it is still one rotation per cyclic word.
    """
    if not cycle:
        return cycle
    c = list(cycle)
    return min(c[i:] + c[:i] for i in range(len(c)))


def spelling_laps(events: Sequence[tuple[float, int]],
                  letters: Sequence[int]) -> tuple[int, list[float], float | None]:
    """Lap times of the last run of back-to-back spellings of a word.

    A spelling is ``letters`` entered in order by consecutive events; a run is spellings that
    follow each other with no other event between them. For the last run of ``k`` spellings,
    each letter's ``k - 1`` laps are the differences of its entry times; the lap of the run is
    their mean, ``(t_last - t_first) / (k - 1)`` averaged over the letters. Averaging over the
    run, not the last lap only, is what a sampled (live) system needs: its dock approaches end
    in a threshold, and how late one of them crosses it moves one lap against the next.

    Parameters
    ----------
    events : list of (float, int)
        Docking events (time, symbol) of one run, in time order.
    letters : sequence of int
        The word's symbol indices, in order.

    Returns
    -------
    spellings : int
        ``k``, the spellings in the last run (0 if the word is never spelled).
    laps : list of float
        The ``k - 1`` laps of the run, each the mean over the letters of that lap.
    period : float or None
        The mean lap of the run; None for fewer than two spellings.
    """
    letters = list(letters)
    n = len(letters)
    syms = [s for _, s in events]
    times = [t for t, _ in events]
    starts = [i for i in range(len(syms) - n + 1) if n and syms[i:i + n] == letters]
    if not starts:
        return 0, [], None
    run = [starts[-1]]
    for i in reversed(starts[:-1]):
        if i + n != run[0]:
            break
        run.insert(0, i)
    k = len(run)
    if k < 2:
        return k, [], None
    laps = [sum(times[b + j] - times[a + j] for j in range(n)) / n for a, b in zip(run, run[1:])]
    period = sum((times[run[-1] + j] - times[run[0] + j]) for j in range(n)) / (n * (k - 1))
    return k, laps, period
