"""What the ROS period harness reads from a run (no ROS here): the word's order, single-dock visits."""

from __future__ import annotations

import pytest

from agv_graph_control.baselines.ros_period import out_of_order, single_dock_visits
from agv_graph_control.recording import Recording


def test_out_of_order_finds_a_letter_that_is_not_the_next_one():
    word = [0, 6]  # (x1)(y1)
    assert out_of_order([(0.0, "(y1)"), (1.0, "(x1)"), (2.0, "(y1)"), (3.0, "(x1)")], word) == []
    # what came before the first letter is the approach; an unfinished last spelling is fine
    assert out_of_order([(0.0, "(x2)"), (1.0, "(x1)"), (2.0, "(y1)"), (3.0, "(x1)")], word) == []
    # a foreign symbol, and a letter out of turn
    assert out_of_order([(1.0, "(x1)"), (2.0, "(x1y2)"), (3.0, "(y1)")], word) == [(2.0, 1)]
    assert out_of_order([(1.0, 0), (2.0, 6), (3.0, 6)], [0, 6]) == [(3.0, 6)]
    assert out_of_order([(1.0, 6)], [0, 6]) == []


def _recording(states):
    return Recording(header={}, records=[{"kind": "vehicle_state", "t": t, "agv_id": a, "edge": e, "position": p,
                                          "velocity": 0.0} for t, a, e, p in states])


def test_single_dock_visits_tell_a_pairs_transient_from_a_letter():
    rec = _recording([(0.0, "x", "e1", 1.0), (0.001, "y", "e2", 1.0),   # (x1y2)
                      (0.02, "x", "e1", 0.99),                           # x leaves first: y2 alone
                      (0.05, "y", "e2", 0.9),                            # y leaves
                      (0.5, "x", "e1", 1.0),                             # (x1), a letter
                      (1.2, "x", "e1", 0.5)])
    (s1, d1, pair1, b1, a1), (s2, d2, pair2, b2, a2) = single_dock_visits(rec, time_scale=2.0)
    assert (s1, pair1, b1, a1) == ("(y2)", True, "(x1y2)", None) and d1 == pytest.approx(0.06)
    assert (s2, pair2, b2, a2) == ("(x1)", False, None, None) and d2 == pytest.approx(1.4)
