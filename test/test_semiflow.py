"""The event-exact semiflow integrator on hand-made fields with known solutions."""

import numpy as np
import pytest

from agv_graph_control.sim.semiflow import last_lap, simulate
from agv_graph_control.ygraph.field import ConfigurationField, FieldValue


class Constant(ConfigurationField):
    """d|x|/dt = u on e1, d|y|/dt = w on e2, outward elsewhere; from v0 an AGV leaves on edge ``exit``."""

    name = "constant"

    def __init__(self, u, w, exit_x=2, exit_y=3):
        super().__init__()
        self.u, self.w, self.ex, self.ey = u, w, exit_x, exit_y

    def evaluate(self, ix, a, iy, b, side, mode):
        z = np.zeros(np.broadcast(np.asarray(a), np.asarray(b)).shape)
        # on edge 1 (x) / edge 2 (y) the given speeds, elsewhere outward at |u| (|w|)
        da = np.where(np.asarray(ix) == 1, z + self.u, abs(self.u))
        db = np.where(np.asarray(iy) == 2, z + self.w, abs(self.w))
        return FieldValue(da, db, np.where((np.asarray(ix) == 0) & (da > 0), self.ex, 0),
                          np.where((np.asarray(iy) == 0) & (db > 0), self.ey, 0))


class Shuttle(ConfigurationField):
    """x shuttles between v0 and v1 at speed 1; mode 0 = outward, 1 = inward; y parked on e2.

    The switch is a guard (|x| = 0.75 in mode 0, so the AGV turns before the dock) located exactly.
    """

    name = "shuttle"

    def evaluate(self, ix, a, iy, b, side, mode):
        mode = np.asarray(mode)
        da = np.where(mode == 0, 1.0, -1.0) + 0 * np.asarray(a)
        ex = np.where((np.asarray(ix) == 0) & (da > 0), 1, 0)
        return FieldValue(da, 0 * da, ex, 0 * ex)

    def guard(self, ix, a, iy, b, mode):
        return (np.asarray(a) - 0.75)[..., None]

    def update_mode(self, t, mode, ix, a, iy, b):
        a = np.asarray(a)
        return np.where((mode == 0) & (a >= 0.75 - 1e-12), 1, np.where((mode == 1) & (a <= 0), 0, mode))


def test_vertex_arrival_time_is_exact_and_exit_edge_taken():
    res = simulate(Constant(-1.0, 0.0, exit_x=3), 1, 0.37, 2, 0.5, 1.0)
    (t_in, who, old, new), = res.passages[0]
    assert who == "x" and old == 1 and new == 3
    assert t_in == pytest.approx(0.37, abs=1e-12)
    assert int(res.ix[0]) == 3 and res.a[0] == pytest.approx(0.63, abs=1e-12)


def test_dock_saturation_waits_at_the_end_of_the_edge():
    res = simulate(Constant(1.0, 0.0), 1, 0.2, 2, 0.5, 2.0)
    assert res.a[0] == 1.0 and int(res.ix[0]) == 1
    (t_dock, sym), = res.events[0]
    assert sym == 0 and t_dock == pytest.approx(0.8 - 1e-3, abs=1e-12)  # (x1) entered at 1 - tol


def test_fin_collision_is_located():
    res = simulate(Constant(0.5, 0.0), 1, 0.2, 1, 0.6, 2.0)
    assert res.collided[0]
    assert res.t[0] == pytest.approx(0.8, abs=1e-9)
    assert res.min_separation[0] == 0.0


def test_hybrid_guard_switches_exactly():
    res = simulate(Shuttle(), 1, 0.5, 2, 0.5, 3.0, record=True)
    tr = res.trajectory[0]
    assert tr[:, 2].max() == pytest.approx(0.75, abs=1e-12)  # turned exactly at the guard
    # out 0.25, in 0.75 (v0 at t = 1.0), out 0.75, in 0.75 (v0 at t = 2.5), out 0.5
    arrivals = [p[0] for p in res.passages[0]]
    assert arrivals[0] == pytest.approx(1.0, abs=1e-12)
    assert res.a[0] == pytest.approx(0.5, abs=1e-9) and int(res.mode[0]) == 0
    assert [round(p[0], 9) for p in res.passages[0]] == [1.0, 2.5]


def test_step_size_does_not_change_event_times():
    times = []
    for h in (0.2, 0.02, 0.005):
        res = simulate(Constant(-1.0, 0.0), 1, 0.37, 2, 0.5, 1.0, max_step=h)
        times.append(res.passages[0][0][0])
    assert max(times) - min(times) < 1e-12


def test_rejects_collision_start():
    with pytest.raises(ValueError, match="collision"):
        simulate(Constant(0, 0), 0, 0.0, 0, 0.0, 1.0)
    with pytest.raises(ValueError, match="same point"):
        simulate(Constant(0, 0), 1, 0.3, 1, 0.3, 1.0)


def test_last_lap_finds_the_repeating_block():
    ev = [(0.0, 3), (1.0, 5)] + [(2.0 + 3 * i + j, s) for i in range(3) for j, s in enumerate((0, 4, 8))]
    cycle, period = last_lap(ev)
    assert cycle == [0, 4, 8] and period == pytest.approx(3.0)
    assert last_lap([(0.0, 1), (1.0, 2)]) == (None, None)


class EarlierGuard(ConfigurationField):
    """x runs in on e1 at speed 3, y out on e2 at speed 1; when |y| reaches 0.2825 x stops.

    The guard 0.2825^0.1 - |y|^0.1 falls steeply and then flattens, so over a long step
    its secant estimate comes after x's arrival at v0, although the guard is reached first:
    the integrator must notice and locate the guard instead.
    """

    name = "earlier guard"

    def evaluate(self, ix, a, iy, b, side, mode):
        z = 0 * np.asarray(a, float)
        da = np.where(np.asarray(mode) == 0, -3.0, 0.0) + z
        return FieldValue(da, 1.0 + z, 0 * z.astype(int), 0 * z.astype(int))

    def guard(self, ix, a, iy, b, mode):
        return (0.2825 ** 0.1 - np.maximum(np.asarray(b, float), 0.0) ** 0.1)[..., None]

    def update_mode(self, t, mode, ix, a, iy, b):
        return np.where(np.asarray(b) >= 0.2825 - 1e-12, 1, mode)


def test_the_earliest_of_two_guards_is_located_first():
    res = simulate(EarlierGuard(), 1, 0.9, 2, 0.01, 2.0, max_step=0.5, record=True)
    assert not res.passages[0]                    # x stopped before v0
    tr = res.trajectory[0]
    stop = tr[np.argmin(np.abs(tr[:, 4] - 0.2825))]
    assert stop[0] == pytest.approx(0.2725, abs=1e-9)     # y at 0.2825 after 0.2725 time units
    assert res.a[0] == pytest.approx(0.9 - 3 * 0.2725, abs=1e-9)


# -- the integrator as a batch-state object (issue 12) ------------------------------------------------

def test_the_semiflow_object_stepped_by_hand_is_simulate():
    from agv_graph_control.patterns.pattern_field import PatternField
    from agv_graph_control.sim.semiflow import Semiflow

    fld = PatternField("(x1)(y2)(x3y2)", dwell=0.3)
    start = ([1, 3, 2], [0.5, 0.2, 0.9], [2, 3, 0], [0.25, 0.7, 0.0])
    want = simulate(fld, *start, 3.0, record=True)
    flow = Semiflow(fld, *start, record=True)
    while flow.step(3.0, 10 ** 6):
        pass
    got = flow.result()
    for name in ("t", "ix", "a", "iy", "b", "mode", "min_separation", "run_steps"):
        assert np.array_equal(getattr(got, name), getattr(want, name)), name
    assert got.events == want.events and got.passages == want.passages and got.steps == want.steps
    assert all(np.array_equal(p, q) for p, q in zip(got.trajectory, want.trajectory))
    assert not got.terminated.any() and np.isnan(got.terminal_time).all()


def test_a_terminal_event_ends_its_run_at_the_located_instant():
    # x reaches the shuttle's turn |x| = 0.75 at t = 0.15 (|x| = 0.6 + t), where its mode turns inward
    fld = Shuttle()
    res = simulate(fld, [1, 1], [0.6, 0.2], [2, 2], [0.5, 0.5], 2.0, max_step=0.05,
                   terminal=lambda t, before, after, *cfg: (after == 1) & (before == 0))
    free = simulate(fld, [1, 1], [0.6, 0.2], [2, 2], [0.5, 0.5], 2.0, max_step=0.05, record=True)
    assert res.terminated.all()
    for j in range(2):
        turn = free.trajectory[j][np.nonzero(free.trajectory[j][:, 5] == 1)[0][0], 0]  # first row in mode 1
        assert res.terminal_time[j] == turn == res.t[j]
    assert res.terminal_time[0] == pytest.approx(0.15, abs=1e-9) and res.terminal_time[1] == pytest.approx(0.55, abs=1e-9)
