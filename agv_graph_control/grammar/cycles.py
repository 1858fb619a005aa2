"""Docking cycles of one run: debounced events, the settled lap, its canonical rotation.

Pure functions of event lists ``[(t, symbol)]`` (symbol indices of `grammar.symbols`), used by
the simulation (`sim.semiflow`, `sim.batch`), the pattern fields, the ROS measurements and the
tests alike.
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
    out = []
    for i, (t, k) in enumerate(events):
        if i + 1 < len(events) and events[i + 1][0] - t < min_hold:
            continue
        if out and out[-1][1] == k:
            continue
        out.append((t, k))
    return out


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
