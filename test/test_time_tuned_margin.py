"""The time-tuned field without a speed margin: the lap at full speed, and still a Lyapunov function.

docs/grammar.md ("The margin") proves that the tracking error V never rises along the tracking
flow nor at a segment switch, so that tracking keeps the AGVs at least delta - 2 V(0) apart; these
tests check it on runs (default step 0.02), with the pauses released at their exact end and the
lap retimed off the grid where T* is a limit.
"""

from __future__ import annotations

import numpy as np
import pytest

from agv_graph_control.control.live_field import LiveField
from agv_graph_control.baselines.pattern_period import RECOVERED, recovery_time, time_tuned_period
from agv_graph_control.patterns.lap_refinement import SWAP, retime_lap
from agv_graph_control.patterns.pattern_field import PatternField, observed_cycle, same_cycle
from agv_graph_control.patterns.time_tuned import DEFAULT_MARGIN, ReferenceLap, TimeTunedField, _schedule
from agv_graph_control.sim.semiflow import simulate
from agv_graph_control.ygraph.configuration import separation

TAU, DELTA = 0.5, 0.1


def _near_lap(fld, n, seed, size):
    """n configurations within ``size`` (along each AGV's frame) of random points of the reference lap."""
    rng = np.random.default_rng(seed)
    r = fld.reference
    j = rng.integers(0, r.size, n)
    u = rng.uniform(0, 1, n) * r.length[j]
    out = []
    for who, (frame, p0, v) in enumerate(((r.frame_x, r.p0x, r.vx), (r.frame_y, r.p0y, r.vy))):
        p = np.clip(p0[j] + v[j] * u + rng.uniform(-size, size, n), 0.0, 1.0)
        e = np.where(frame[j] == 0, 1 + who, frame[j])  # an AGV at v0 is displaced onto some edge
        out.append((e, np.where(frame[j] == 0, np.abs(p - p0[j]), p)))
    (ix, a), (iy, b) = out
    keep = separation(ix, a, iy, b) > 0.05
    return ix[keep], a[keep], iy[keep], b[keep]


@pytest.mark.parametrize("word", ["(x1)(y1)", pytest.param("(x1y2)(x2y1)", marks=pytest.mark.extended),
                                  "(x1)(y2)(y1)(x2)", pytest.param("(x1)(x3)(x2)", marks=pytest.mark.extended)])
def test_tracking_error_never_rises_and_keeps_the_separation(word):
    fld = TimeTunedField(word, TAU, DELTA)
    assert fld.margin == DEFAULT_MARGIN == 0.0
    ix, a, iy, b = _near_lap(fld, 12, seed=3, size=0.45 * fld.entry)
    mode0 = fld.initial_mode(ix, a, iy, b)
    assert np.all(mode0 < 0)  # all start in the tracking mode
    v0 = fld.tracking_error(ix, a, iy, b, mode0)
    res = simulate(fld, ix, a, iy, b, 8.0, record=True)
    assert not res.collided.any() and np.all(res.lyapunov_increases == 0)
    for k, tr in enumerate(res.trajectory):
        t, x_e, x_d, y_e, y_d, m = tr.T
        m = m.astype(np.int64)
        assert np.all(m < 0), "left the tracking mode"
        v = fld.tracking_error(x_e.astype(int), x_d, y_e.astype(int), y_d, m)
        assert np.all(np.diff(np.r_[v0[k], v]) <= 1e-9)
        # separation >= delta - W(0) (the lap's separation is >= delta, the separation is 1-Lipschitz in each AGV)
        assert res.min_separation[k] >= DELTA - v0[k] - 1e-9
        assert v[-1] < 1e-3 * v0[k] + 1e-9  # and the error dies out


@pytest.mark.slow
@pytest.mark.parametrize("word", ["(x1)(y1)", pytest.param("(x1)(y2)(y1)(x2)", marks=pytest.mark.extended), "(x1)(y2)"])
def test_lyapunov_never_rises_from_anywhere_at_the_default_step(word):
    fld = TimeTunedField(word, TAU, DELTA)
    from agv_graph_control.sim.batch import random_starts

    starts = random_starts(4, seed=11)
    # 20 time units: every start is on the lap (twice, at its period, tracking) by 13.1 (measured,
    # all three words): the chords, the capture and the tracking all come before.
    res = simulate(fld, *starts, 20.0)
    assert not res.collided.any()
    # chords (Psi >= 0) -> capture (V - 2) -> tracking (V - 4): one function, never rising
    assert np.all(res.lyapunov_increases == 0), res.lyapunov_increases
    for run in range(4):
        cycle, period = observed_cycle(res.events[run])
        assert same_cycle(cycle, fld.word) and res.mode[run] < 0
        assert period == pytest.approx(fld.period, abs=1e-6)


def test_on_the_lap_full_speed_and_pauses_released_at_their_exact_end():
    # (x1)(y1) has two pauses per lap: released at the next step they would cost up to 0.02 each
    fld = TimeTunedField("(x1)(y1)", TAU, DELTA)
    r = fld.reference
    assert r.pause.sum() == 2 and fld.period == pytest.approx(5.2)
    moving = np.r_[np.abs(r.vx[r.vx != 0]), np.abs(r.vy[r.vy != 0])]
    assert np.all(moving == 1.0)  # full speed: no margin
    res = simulate(fld, [r.frame_x[0]], [r.p0x[0]], [r.frame_y[0]], [r.p0y[0]], 3 * fld.period, max_step=0.02)
    _, lap = observed_cycle(res.events[0])
    assert lap == pytest.approx(5.2, abs=1e-9)
    t = np.array([0.3, 7.0])
    assert np.all(np.isinf(fld.next_switch_time(t, np.array([0, 5]))))  # chord modes: none


def test_retimed_lap_removes_the_grid_where_t_star_is_a_limit():
    fld = TimeTunedField("(x1)(y2)(y1)(x2)", TAU, DELTA)
    # T* = 6 is a limit (6.2, 6.1, 6.05 on h = 1/10, 1/20, 1/40): two corner swaps cost SWAP each
    assert fld.grid_period == pytest.approx(6.05)
    assert fld.reference.period == pytest.approx(6.0 + 2 * SWAP, abs=1e-9)
    assert fld.reference.separation() >= DELTA - 1e-9
    assert np.all(np.abs(np.r_[fld.reference.vx, fld.reference.vy]) <= 1.0)
    # a grid lap that is already optimal is kept as it is
    grid = ReferenceLap(_schedule((0, 6), TAU, DELTA, 40), 40)
    assert retime_lap(grid, TAU, DELTA) is None


@pytest.mark.slow
def test_displaced_agv_returns_to_the_lap_and_the_bench_times_it():
    lap = time_tuned_period("(x1)(y2)(x2)", TAU, DELTA)
    assert lap.realized and lap.tracking and lap.lyapunov_increases == 0
    assert lap.period == pytest.approx(lap.reference_lap, abs=1e-9) and lap.period <= 1.01 * 5.6
    assert lap.recovery is not None and 0.0 < lap.recovery < 3 * lap.period
    assert lap.recovery_separation > 0.0
    # recovery_time itself: from the settled state, displaced, back within RECOVERED
    fld = PatternField("(x1)(y1)", dwell=TAU, tuning="time_optimal", separation=DELTA)
    r = fld.controller.reference
    j = int(np.argmax(np.where(r.frame_x > 0, r.p0x, 0)))
    live = LiveField(fld)
    live.observe(0.0, r.frame_x[j], r.p0x[j], r.frame_y[j], r.p0y[j])
    state = (0.0, r.frame_x[j], r.p0x[j], r.frame_y[j], r.p0y[j], int(live.mode))
    back, sep, collided = recovery_time(fld, state, 20.0)
    assert not collided and back is not None and back > 0.0
    assert RECOVERED < 0.01 * DELTA


def test_degenerate_word_displaced_from_its_corner_returns():
    # x pushed 0.3 off its dock at (x1)(x1y2)(y2): the chord controller's corner approach used to stall
    # (x 0.94, y 0.99, no docking for 40 time units); on the corner edges the pair is captured directly
    fld = PatternField("(x1)(x1y2)(y2)", dwell=TAU, tuning="time_optimal", separation=DELTA)
    r = fld.controller.reference
    live = LiveField(fld)
    live.observe(0.0, r.frame_x[0], r.p0x[0], r.frame_y[0], r.p0y[0])
    state = (0.0, r.frame_x[0], r.p0x[0], r.frame_y[0], r.p0y[0], int(live.mode))
    back, sep, collided = recovery_time(fld, state, 20.0)
    assert not collided and back is not None and back < 3.0
    assert sep > 1.0  # near two different leaves the whole time


@pytest.mark.parametrize("word, separation, start", [
    ("(x1)(y2)(x3)(y1)(x2)(y3)", 0.1, 7),   # enters tracking from the chords with x at v0, at its segment's end
    ("(x1)(y1)", 0.5, 13),                  # starts past the end of its nearest segment (both on e2)
])
def test_w_does_not_rise_when_tracking_begins_past_the_end_of_the_nearest_segment(word, separation, start):
    """Both rose once (W 0.0061 -> 0.0097, 0.098 -> 0.111): tracking began on the nearest segment
    though the pair was already past its end, and ran that ended segment's field for a step."""
    from agv_graph_control.patterns.pattern_field import PatternField
    from agv_graph_control.sim.batch import random_starts
    from agv_graph_control.sim.semiflow import simulate

    fld = PatternField(word, dwell=0.5, tuning="time_optimal", separation=separation)
    ix, a, iy, b = random_starts(50, 0)
    k = slice(start, start + 1)
    res = simulate(fld, ix[k], a[k], iy[k], b[k], 5.0, max_step=0.02)
    assert res.lyapunov_increases[0] == 0 and not res.collided[0]
