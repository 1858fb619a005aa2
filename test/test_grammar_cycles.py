"""grammar.cycles: the mean lap of the last run of back-to-back spellings; the one debouncing rule."""

import random

import pytest

from agv_graph_control.grammar.cycles import add_event, debounce_events, last_lap, spelling_laps

X1, X1Y2, Y2 = 0, 1, 2


def test_mean_over_the_run_and_every_letter():
    # x1 at 0, 7, 13; x1y2 at 4, 10, 18: laps (7 + 6) / 2 and (6 + 8) / 2, period (13 + 14) / 4
    ev = [(0.0, X1), (4.0, X1Y2), (7.0, X1), (10.0, X1Y2), (13.0, X1), (18.0, X1Y2)]
    k, laps, period = spelling_laps(ev, [X1, X1Y2])
    assert k == 3
    assert laps == pytest.approx([6.5, 7.0])
    assert period == pytest.approx(6.75)
    assert last_lap(ev)[1] == pytest.approx(8.0)  # the last lap alone, of the last letter


def test_a_stray_event_ends_a_run():
    # (y2) between (x1y2) and (x1): the run starts again after it
    ev = [(0.0, X1), (4.0, X1Y2), (7.0, X1), (10.0, X1Y2), (10.2, Y2), (14.0, X1), (17.0, X1Y2),
          (20.0, X1), (24.0, X1Y2)]
    k, laps, period = spelling_laps(ev, [X1, X1Y2])
    assert k == 2 and laps == pytest.approx([6.5]) and period == pytest.approx(6.5)
    # a partial spelling after the run does not end it
    k2, _, _ = spelling_laps(ev + [(27.0, X1)], [X1, X1Y2])
    assert k2 == 2


def test_fewer_than_two_spellings_have_no_period():
    assert spelling_laps([], [X1, X1Y2]) == (0, [], None)
    assert spelling_laps([(1.0, X1), (2.0, X1Y2)], [X1, X1Y2]) == (1, [], None)
    assert spelling_laps([(1.0, X1Y2), (2.0, X1)], [X1, X1Y2]) == (0, [], None)


def _debounce_by_lookahead(events, min_hold):
    """The rule as first written: drop an event the next one follows within min_hold, and a repeat."""
    out = []
    for i, (t, k) in enumerate(events):
        if i + 1 < len(events) and events[i + 1][0] - t < min_hold:
            continue
        if out and out[-1][1] == k:
            continue
        out.append((t, k))
    return out


def test_recording_events_one_by_one_debounces_them():
    """add_event (the integrator's rule) and debounce_events (a recorded list's) are one rule."""
    rng = random.Random(12)
    for _ in range(3000):
        t, events = 0.0, []
        for _ in range(rng.randint(0, 9)):
            t += rng.choice([0.0, 0.3, 0.6, 1.0, 2.0])
            events.append((t, rng.randint(0, 3)))
        hold = rng.choice([0.5, 1.0, 1.5])
        assert debounce_events(events, hold) == _debounce_by_lookahead(events, hold), events
    # a double dock reached a rounding unit after the single dock: the single dock is dropped
    ev = [(0.0, Y2), (5.0, X1), (5.0 + 1e-15, X1Y2)]
    assert debounce_events(ev) == [(0.0, Y2), (5.0 + 1e-15, X1Y2)]
    # the integrator keeps the dock a run starts in
    kept: list = []
    for t, k in [(0.0, X1), (1e-15, X1Y2)]:
        add_event(kept, t, k, keep_first=True)
    assert kept == [(0.0, X1), (1e-15, X1Y2)] and debounce_events([(0.0, X1), (1e-15, X1Y2)]) == [(1e-15, X1Y2)]
