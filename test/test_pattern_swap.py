"""The time-tuned lap's corner swaps: event-exact by default, several control periods long in live control."""

from __future__ import annotations

import pytest

from agv_graph_control.control.modes import ModeError, make_controller
from agv_graph_control.control.settings import SupervisorSettings
from agv_graph_control.graph import load_graph
from agv_graph_control.patterns.lap_refinement import SWAP
from agv_graph_control.patterns.time_tuned import TimeTunedField


@pytest.mark.slow
def test_a_corner_swap_lasts_swap_and_costs_it_per_corner():
    # (x1)(y2)(y1)(x2): two moves at a corner per lap, so the lap is 6 + 2 swap (T* = 6, a limit)
    for swap in (SWAP, 0.02):
        ref = TimeTunedField("(x1)(y2)(y1)(x2)", dwell=0.5, separation=0.1, swap=swap).reference
        assert ref.period == pytest.approx(6.0 + 2 * swap)
        assert sum(1 for L in ref.length if abs(L - swap) < 1e-12) == 2
    # a degenerate word's corner lap: n (tau + swap)
    assert TimeTunedField("(x1)(y2)", dwell=0.5, swap=0.02).reference.period == pytest.approx(2 * 0.52)
    with pytest.raises(ValueError, match="swap 0.06 must be in"):
        TimeTunedField("(x1)(y2)", dwell=0.5, separation=0.1, swap=0.06)


def _params(**kw):
    return {"graph": load_graph("Y"), "dock_tol": 1e-3, "goal": "(x1)(y2)(y1)(x2)", "dwell": 0.5,
            "tuning": "time_optimal", "pattern_separation": 0.1, "min_separation": 0.05, **kw}


def test_the_supervisor_runs_the_tuned_lap_with_its_pattern_swap():
    assert SupervisorSettings().pattern_swap == SWAP  # the simulated lap, by default
    c = make_controller("pattern", _params(pattern_swap=0.02))
    assert c.field.controller.reference.period == pytest.approx(6.0 + 2 * 0.02)
    with pytest.raises(ModeError, match="pattern_swap 0.05 is not below half the pattern separation 0.1"):
        make_controller("pattern", _params(pattern_swap=0.05))


def test_word_modes_hold_double_docks_too_so_a_corner_passed_is_no_letter():
    from agv_graph_control.control.docking import DockingDetector

    def run(det):
        # (y1) held, then x reaches v2 13 ms before y leaves v1 (a corner swap), then (x2) held;
        # then a double-dock letter held for the dwell
        out = []
        for t, (ix, a, iy, b) in [(0.0, (2, 0.5, 1, 1.0)), (0.3, (2, 0.5, 1, 1.0)), (0.6, (2, 1.0, 1, 1.0)),
                                  (0.613, (2, 1.0, 1, 0.99)), (0.9, (2, 1.0, 1, 0.99)),
                                  (1.2, (2, 1.0, 1, 0.5)), (1.3, (2, 0.5, 1, 0.5)), (1.6, (2, 1.0, 1, 1.0)),
                                  (1.9, (2, 1.0, 1, 1.0)),
                                  (2.2, (2, 1.0, 1, 1.0)), (2.3, (2, 0.5, 1, 0.5))]:
            out += [e.symbol for e in det.update(t, ix, a, iy, b)]
        return out

    assert run(DockingDetector(1e-3, min_hold=0.25)) == ["(y1)", "(x2y1)", "(x2)", "(x2y1)"]
    assert run(DockingDetector(1e-3, min_hold=0.25, hold_doubles=True)) == ["(y1)", "(x2)", "(x2y1)"]
    c = make_controller("pattern", _params())
    assert c.detector.hold_doubles and c.detector.min_hold == 0.25
    assert not make_controller("circulating", {"graph": load_graph("Y"), "dock_tol": 1e-3}).detector.hold_doubles
