"""A live control step normalizes the measured configuration once (issue 12).

`YFieldController.step` normalizes the two positions once and passes the normalized arrays
down (``normalized=True``, the fields' ``_*_normalized`` entry points), so no function below it
normalizes again. Every call of `ygraph.configuration.normalize` during one step is counted
with `sys.setprofile`, for every Y-graph mode, at configurations that reach every branch: on D,
an AGV at v0, on a fin, on the tie |x| = |y|, docked (single and double), and from the first
step on. Before: 5 calls per circulating step, 8 navigate, 11 pattern (chords), 4 blocking zones.

The entry points give what the public, normalizing methods give (``normalize`` is idempotent):
checked to the bit on normalized configurations, for every field a mode runs.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest

from agv_graph_control.control.modes import make_controller
from agv_graph_control.graph import ygraph
from agv_graph_control.ygraph import configuration
from agv_graph_control.ygraph.configuration import normalize

#: Positions visited, three steps each: D, x at v0, y at v0, a fin, the tie, a double dock,
#: a single dock, a fin the other way round.
POSITIONS = [[("e1", 0.5), ("e2", 0.25)], [("e1", 0.0), ("e2", 0.4)], [("e3", 0.3), ("e1", 0.0)],
             [("e2", 0.3), ("e2", 0.6)], [("e1", 0.4), ("e3", 0.4)], [("e1", 1.0), ("e2", 1.0)],
             [("e1", 1.0), ("e3", 0.2)], [("e3", 0.7), ("e3", 0.2)]]

MODES = [("circulating", {}),
         ("navigate", {"goal": "x=e1:0.6,y=e3:0.3"}),
         ("navigate", {"goal": "x=e1:0.6,y=e1:0.3"}),  # a goal on a fin
         ("pattern", {"goal": "(x1)(y2)(x3y2)"}),  # chords
         ("pattern", {"goal": "(x1)(y2)(y1)(x3)"}),  # fins
         ("pattern", {"goal": "(x1)(y2)(x3y2)", "tuning": "time_optimal"}),
         ("blocking_zones", {"goal": "(x1)(y1)"})]


def _calls_per_step(controller) -> list[int]:
    code = configuration.normalize.__code__
    calls = [0]

    def profile(frame, event, arg):
        if event == "call" and frame.f_code is code:
            calls[0] += 1

    per_step = []
    for k in range(3 * len(POSITIONS)):
        calls[0] = 0
        sys.setprofile(profile)
        try:
            controller.step(0.25 * k, POSITIONS[k // 3])
        finally:
            sys.setprofile(None)
        per_step.append(calls[0])
    return per_step


@pytest.mark.parametrize("mode,params", MODES, ids=[f"{m}-{p.get('goal', '')}{p.get('tuning', '')}" for m, p in MODES])
def test_one_normalize_per_control_step(mode, params):
    controller = make_controller(mode, {"graph": ygraph(), "agv_ids": ["x", "y"], **params})
    assert _calls_per_step(controller) == [1] * (3 * len(POSITIONS))


def _fields():
    from agv_graph_control.patterns.pattern_field import PatternField
    from agv_graph_control.ygraph.circulating_flow import CirculatingFlow
    from agv_graph_control.ygraph.navigation import NavigationField

    yield "circulating", CirculatingFlow()
    yield "navigate", NavigationField.from_string("x=e1:0.6,y=e3:0.3")
    yield "navigate-fin", NavigationField.from_string("x=e1:0.6,y=e1:0.3")
    yield "chords", PatternField("(x1)(y2)(x3y2)", dwell=0.5)
    yield "fins", PatternField("(x1)(y2)(y1)(x3)", dwell=0.5)
    yield "time_optimal", PatternField("(x1)(y2)(x3y2)", dwell=0.5, tuning="time_optimal")


def _configurations(n=400, seed=3):
    rng = np.random.default_rng(seed)
    ix, iy = rng.integers(1, 4, n), rng.integers(1, 4, n)
    a, b = rng.uniform(0.0, 1.0, n), rng.uniform(0.0, 1.0, n)
    a[:40], b[40:80] = 0.0, 0.0  # at v0
    b[80:120] = a[80:120]  # the tie
    a[120:160], b[140:180] = 1.0, 1.0  # docked
    a[160:170] = 5e-13  # snapped to v0 by normalize
    ix[:40], iy[40:80] = 0, 0
    keep = ~((ix == 0) & (iy == 0)) & ~((a == 0) & (b == 0))
    return normalize(ix[keep], a[keep], iy[keep], b[keep])


@pytest.mark.parametrize("name,field", list(_fields()), ids=lambda v: v if isinstance(v, str) else "")
def test_normalized_entry_points_are_the_public_methods(name, field):
    ix, a, iy, b = _configurations()
    m0 = field.initial_mode(ix, a, iy, b)
    assert np.array_equal(field._initial_mode_normalized(ix, a, iy, b), m0)
    for t in (0.0, 0.3, 2.0):
        assert np.array_equal(field._update_mode_normalized(t, m0, ix, a, iy, b),
                              field.update_mode(t, m0, ix, a, iy, b))
    m1 = field.update_mode(2.0, m0, ix, a, iy, b)
    for mode in (m0, m1):
        side = field.default_side(ix, a, iy, b, mode)
        assert np.array_equal(field._default_side_normalized(ix, a, iy, b, mode), side)
        got = field._evaluate_normalized(ix, a, iy, b, side, mode)
        want = field.evaluate(ix, a, iy, b, side, mode)
        for g, w in zip(got, want):
            assert np.array_equal(g, w, equal_nan=True)
