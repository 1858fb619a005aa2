"""Event-exact integration of a field on the configuration space as a semiflow.

Between events the field is smooth: the integrator holds the edges of both
AGVs, the smooth piece (which side of |x| = |y|) and the hybrid mode fixed, and
takes classical Runge-Kutta 4 steps of at most ``max_step``. Every step's error
is controlled: the stages of RK4 and the field at the step's end give an
embedded third-order solution, and a step is accepted only if the two differ by
at most ``error_tol`` times the scale ``max(|x|, |y|)`` plus ``relative_tol``
times the step's own displacement; otherwise it is retried shorter. The second
term keeps the numerical increment within ``relative_tol`` of the exact one, so
a Lyapunov function that falls along the exact orbit falls along the computed
one, and a stiff field (a large Lipschitz constant, such as the navigation field
on a fin near a dock) gets steps short enough to follow it. Every surface
where the field switches or the state jumps is an *event*, located by
regula-falsi (Illinois) on the step length, each trial a Runge-Kutta step from
the step's start, to ``event_tol`` times the scale in the guard value; the error
of a step cut short by an event is that of the shortened step:

* an AGV reaching v0 (it then leaves on the edge the field names; if the field
  does not move it off the vertex it waits there);
* the line |x| = |y| (the piece changes; on a fin this is a collision, which
  ends the run);
* an AGV reaching the end of its edge (its outward speed is saturated at 0, the
  AGV waits at the dock), and the moment the field lets it go again;
* the docking threshold 1 - dock_tol (a grammar symbol is entered or left);
* the zeros of the field's own :meth:`~ConfigurationField.guard` (switching
  surfaces of hybrid controllers), after which the mode is updated;
* the instants a field's optional ``next_switch_time(t, mode)`` names (switches
  timed by the clock, such as the end of a dwell): no step passes one.

Runs are independent and vectorized: each keeps its own time and its own step,
so a batch of 10,000 starts costs little more than one run per step. The work
of every run is bounded: a run whose error control asks for a step below
``min_step``, or that has taken ``max_steps`` steps, ends as *stalled*
(:attr:`SimulationResult.stalled`), and the others go on.
"""

from __future__ import annotations

from dataclasses import dataclass, field as dc_field
from typing import TYPE_CHECKING

import numpy as np

from agv_graph_control.grammar.cycles import MIN_HOLD, add_event, canonical_rotation, last_lap  # noqa: F401  (re-exported)
from agv_graph_control.grammar.symbols import DOCK_TOL, docked_symbol
from agv_graph_control.ygraph.configuration import is_fin, normalize, separation
from agv_graph_control.ygraph.field import ConfigurationField

if TYPE_CHECKING:
    from typing import Callable

    from numpy.typing import ArrayLike

#: Default local error per step, relative to the scale max(|x|, |y|) (see :func:`simulate`).
ERROR_TOL = 1e-9
#: Default local error per step, relative to the step's displacement.
RELATIVE_TOL = 1e-3
#: Default shortest step the error control may ask for before a run stalls.
MIN_STEP = 1e-12

_G_XV, _G_YV, _G_DIAG, _G_XEND, _G_YEND, _G_XDOCK, _G_YDOCK, _G_XHOLD, _G_YHOLD = range(9)
_N_FIXED = 9


@dataclass
class SimulationResult:
    """Outcome of :func:`simulate` for n runs.

    Attributes
    ----------
    t : ndarray (n,)
        Time each run ended (``duration`` unless it collided).
    ix, a, iy, b : ndarray (n,)
        Final configurations.
    mode : ndarray (n,)
        Final hybrid modes.
    events : list of list of (float, int)
        Per run, the docking events: (time, symbol index entered), in order.
    passages : list of list of (float, str, int, int)
        Per run, the passages through v0: (time, "x" or "y", edge arrived on, edge left on).
    min_separation : ndarray (n,)
        Minimum along-graph separation seen (at every step end and event).
    collided : ndarray of bool (n,)
        Runs whose separation reached 0.
    lyapunov_increases : ndarray of int (n,)
        Number of steps where the field's Lyapunov function rose by more than 1e-9.
    steps : int
        Integration iterations taken (all runs together).
    trajectory : list of ndarray or None
        With ``record=True``, per run an array of rows (t, ix, a, iy, b, mode).
    stalled : ndarray of bool (n,)
        Runs ended early because the error control asked for a step below ``min_step``
        or the run took ``max_steps`` steps (their ``t`` is where they stopped).
    run_steps : ndarray of int (n,)
        Accepted steps of each run.
    rejected_steps : int
        Steps retried shorter by the error control (all runs together).
    terminated : ndarray of bool (n,) or None
        Runs ended by the ``terminal`` hook (see `Semiflow`).
    terminal_time : ndarray (n,) or None
        When they ended (the time of the step whose end the hook named; NaN for the others).
    """

    t: np.ndarray
    ix: np.ndarray
    a: np.ndarray
    iy: np.ndarray
    b: np.ndarray
    mode: np.ndarray
    events: list
    passages: list
    min_separation: np.ndarray
    collided: np.ndarray
    lyapunov_increases: np.ndarray
    steps: int = 0
    trajectory: list | None = dc_field(default=None)
    stalled: np.ndarray | None = dc_field(default=None)
    run_steps: np.ndarray | None = dc_field(default=None)
    rejected_steps: int = 0
    terminated: np.ndarray | None = dc_field(default=None)
    terminal_time: np.ndarray | None = dc_field(default=None)


class _Evaluator:
    """Field evaluation with the edges, the piece, the mode and the holds fixed during a step.

    An AGV is *held* when at the step's start it is at the end of its edge and
    the field pushes it outward (it waits at the dock), or it waits at v0
    because the field does not move it off the vertex: its speed is 0 for the
    whole step. The saturation is decided once per step, not at the
    Runge-Kutta stages, so that every step integrates one smooth field.
    """

    def __init__(self, fld: ConfigurationField):
        self.field = fld

    def raw(self, ix, a, iy, b, side, mode):
        v = self.field.evaluate(ix, a, iy, b, side, mode)
        return np.asarray(v.da, float), np.asarray(v.db, float), v

    def holds(self, ix, a, iy, b, side, mode):
        da, db, _ = self.raw(ix, a, iy, b, side, mode)
        hold_x = ((a >= 1.0) & (da > 0)) | ((ix == 0) & (da <= 0))
        hold_y = ((b >= 1.0) & (db > 0)) | ((iy == 0) & (db <= 0))
        return hold_x, hold_y, da, db

    def piece(self, ix, iy, side, mode, hold_x, hold_y):
        """The smooth field of one step, (a, b) -> (da, db), with the holds applied."""
        f = self.field.piece(ix, iy, side, mode)
        free_x = np.where(hold_x, 0.0, 1.0)
        free_y = np.where(hold_y, 0.0, 1.0)

        def rate(a, b):
            da, db = f(a, b)
            return da * free_x, db * free_y
        return rate

    @staticmethod
    def rk4(rate, a, b, h):
        k1a, k1b = rate(a, b)
        k2a, k2b = rate(a + 0.5 * h * k1a, b + 0.5 * h * k1b)
        k3a, k3b = rate(a + 0.5 * h * k2a, b + 0.5 * h * k2b)
        k4a, k4b = rate(a + h * k3a, b + h * k3b)
        return (a + h / 6.0 * (k1a + 2 * k2a + 2 * k3a + k4a),
                b + h / 6.0 * (k1b + 2 * k2b + 2 * k3b + k4b))

    @classmethod
    def rk4_error(cls, rate, a, b, h):
        """An RK4 step and its error estimate.

        The embedded solution with weights (1/6, 1/3, 1/3, 0, 1/6) on the stages
        k1..k4 and k5 = the field at the step's end is of order 3, so
        ``h/6 |k4 - k5|`` (the larger of the two components) estimates the local
        error of the third-order solution, an upper bound for RK4's.
        """
        k1a, k1b = rate(a, b)
        k2a, k2b = rate(a + 0.5 * h * k1a, b + 0.5 * h * k1b)
        k3a, k3b = rate(a + 0.5 * h * k2a, b + 0.5 * h * k2b)
        k4a, k4b = rate(a + h * k3a, b + h * k3b)
        a1 = a + h / 6.0 * (k1a + 2 * k2a + 2 * k3a + k4a)
        b1 = b + h / 6.0 * (k1b + 2 * k2b + 2 * k3b + k4b)
        k5a, k5b = rate(a1, b1)
        err = np.maximum(np.abs(h / 6.0 * (k4a - k5a)), np.abs(h / 6.0 * (k4b - k5b)))
        return a1, b1, np.where(np.isfinite(err), err, np.inf)


def _guards(ev: _Evaluator, ix, a, iy, b, side, mode, hold_x, hold_y, ref, dock_tol):
    """Guard values; an event is a guard going from > 0 to <= 0.

    ``ref`` holds the signs of the sign-change guards at the start of the step
    (the docking thresholds and the field's own guards), so that a crossing in
    either direction shows as a fall through 0. A held AGV's guard is its raw
    outward speed at the dock (the hold ends when it turns inward) or its
    negated raw speed at v0 (the wait ends when the field moves it off).
    """
    n = a.shape[0]
    big = np.inf
    g = np.full((n, ref.shape[1]), big)
    g[:, _G_XV] = np.where((ix != 0) & ~hold_x, a, big)
    g[:, _G_YV] = np.where((iy != 0) & ~hold_y, b, big)
    g[:, _G_DIAG] = np.where((ix != 0) | (iy != 0), side * (a - b), big)
    g[:, _G_XEND] = np.where(~hold_x & (ix != 0), 1.0 - a, big)
    g[:, _G_YEND] = np.where(~hold_y & (iy != 0), 1.0 - b, big)
    g[:, _G_XDOCK] = ref[:, _G_XDOCK] * (a - (1.0 - dock_tol))
    g[:, _G_YDOCK] = ref[:, _G_YDOCK] * (b - (1.0 - dock_tol))
    if hold_x.any() or hold_y.any():
        da, db, _ = ev.raw(ix, a, iy, b, side, mode)
        g[:, _G_XHOLD] = np.where(hold_x, np.where(ix == 0, -da, da), big)
        g[:, _G_YHOLD] = np.where(hold_y, np.where(iy == 0, -db, db), big)
    if ref.shape[1] > _N_FIXED:
        fg = ev.field.guard(ix, a, iy, b, mode)
        g[:, _N_FIXED:] = ref[:, _N_FIXED:] * np.asarray(fg, float).reshape(n, -1)
    return g


def _signs(values):
    s = np.sign(values)
    return np.where(s == 0, 1.0, s)


def _locate(step_to, guards_at, sel, which, g_lo, s_hi, g_hi, s0, event_tol):
    """Regula falsi (Illinois) on the step fraction for guard ``which`` of the rows ``sel``.

    The guard is > 0 at fraction 0 (value ``g_lo``) and <= 0 at ``s_hi`` (value
    ``g_hi``); every trial is a Runge-Kutta step of that fraction from the step's start.
    Returns the fractions, and the states there: on the surface or just past it (the
    guard in [-event_tol, 0]), never before it, so that the next step does not meet the
    same crossing again (a state left a rounding unit before a docking threshold was
    located there again and again, in steps of 1e-16).
    """
    n = int(np.count_nonzero(sel))
    rows = np.arange(n)
    lo = np.zeros(n)
    hi = np.array(s_hi, dtype=float)
    glo = np.array(g_lo, dtype=float)
    ghi = np.array(g_hi, dtype=float)
    s = np.clip(np.array(s0, dtype=float), 0.0, hi)
    kept = np.zeros(n)
    ta = tb = None
    for _ in range(60):
        ta, tb = step_to(sel, s)
        gs = guards_at(sel, ta, tb)[rows, which]
        done = ((gs <= 0) & (gs >= -event_tol)) | (hi - lo <= 1e-15)
        if done.all():
            break
        pos = gs > 0
        # Illinois: halve the value of an end that is kept twice in a row
        lo = np.where(pos, s, lo)
        glo_new = np.where(pos, gs, glo)
        hi = np.where(pos, hi, s)
        ghi_new = np.where(pos, ghi, gs)
        ghi_new = np.where(pos & (kept > 0), ghi_new * 0.5, ghi_new)
        glo_new = np.where(~pos & (kept < 0), glo_new * 0.5, glo_new)
        kept = np.where(pos, 1, -1)
        glo, ghi = glo_new, ghi_new
        with np.errstate(divide="ignore", invalid="ignore"):
            s_new = lo + (hi - lo) * glo / (glo - ghi)
        s = np.where(done, s, np.where(np.isfinite(s_new), np.clip(s_new, lo, hi), 0.5 * (lo + hi)))
    before = gs > 0
    if before.any():
        # still before the surface: take the end of the bracket past it
        sub = sel.copy()
        sub[sel] = before
        s = np.where(before, hi, s)
        pa, pb = step_to(sub, s[before])
        ta, tb = np.array(ta), np.array(tb)
        ta[before], tb[before] = pa, pb
    return s, ta, tb


class _Rows:
    """The rows of one iteration (the runs still going) and what is held fixed during their step."""

    __slots__ = ("k", "ix", "a", "iy", "b", "side", "mode", "hold_x", "hold_y", "scale", "h_cap", "ref", "g0")

    def take(self, keep: np.ndarray) -> _Rows:
        out = _Rows()
        for name in self.__slots__:
            setattr(out, name, getattr(self, name)[keep])
        return out


class Semiflow:
    """The batch state of an event-exact integration (what :func:`simulate` runs).

    Holds n independent runs: their time, configuration, smooth piece and mode, step size,
    docking events, passages through v0, observations (separation, Lyapunov function) and,
    with ``record``, their trajectories. One iteration (:meth:`step`) takes one
    error-controlled step of every run still going, in four parts:

    * *step*: a Runge-Kutta step with its error estimate, retried shorter until the error is
      allowed (:meth:`_advance`);
    * *locate*: the first event a step crosses, located on the step fraction (:meth:`_locate`);
    * *transition*: the event applied (an AGV at v0, a side of |x| = |y| changed, an AGV
      held at its dock, a collision), then the field's switching law and the vertices left
      (:meth:`_transition`, :meth:`leave_vertex`);
    * *observe*: separation, Lyapunov increases, docking events and the trajectory row
      (:meth:`_observe`).

    Parameters are those of :func:`simulate`, and ``terminal``: optional
    ``terminal(t, mode_before, mode_after, ix, a, iy, b) -> bool array``, called on the rows
    of every accepted step after the switching law; a run where it is true ends there (a
    terminal event, such as a navigation goal's arrival, whose time the integrator located):
    its time is ``terminal_time`` and ``terminated`` is true.
    """

    def __init__(self, fld: ConfigurationField, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, *,
                 dock_tol: float = DOCK_TOL, max_step: float = 0.02, event_tol: float = 1e-12,
                 record: bool = False, mode: ArrayLike | None = None, t0: float = 0.0,
                 min_hold: float = MIN_HOLD, error_tol: float = ERROR_TOL, relative_tol: float = RELATIVE_TOL,
                 min_step: float = MIN_STEP,
                 terminal: Callable[..., np.ndarray] | None = None) -> None:
        ix, a, iy, b = (np.array(v).ravel() for v in normalize(ix, a, iy, b))
        a = a.astype(float)
        b = b.astype(float)
        n = a.shape[0]
        if np.any((ix == 0) & (iy == 0)):
            raise ValueError("an initial configuration is the collision x = y = v0")
        if np.any(is_fin(ix, iy) & (a == b)):
            raise ValueError("an initial configuration has both AGVs at the same point of one edge (a collision)")
        if not (max_step > 0 and min_step >= 0 and error_tol > 0 and relative_tol >= 0):
            raise ValueError(f"max_step {max_step} and error_tol {error_tol} must be positive, min_step {min_step} "
                             f"and relative_tol {relative_tol} non-negative")
        self.field = fld
        self.ev = _Evaluator(fld)
        self.dock_tol, self.max_step, self.event_tol = dock_tol, max_step, event_tol
        self.min_hold, self.error_tol, self.relative_tol, self.min_step = min_hold, error_tol, relative_tol, min_step
        self.record = record
        self.terminal = terminal
        self.n = n
        self.ix, self.a, self.iy, self.b = ix, a, iy, b
        mode = np.array(fld.initial_mode(ix, a, iy, b) if mode is None else mode, dtype=np.int64).ravel()
        self.mode = np.broadcast_to(mode, (n,)).copy()
        self.side = np.asarray(fld.default_side(ix, a, iy, b, self.mode), dtype=np.int64).ravel().copy()
        self.t0 = float(t0)
        self.t = np.full(n, float(t0))
        self.alive = np.ones(n, dtype=bool)
        self.collided = np.zeros(n, dtype=bool)
        self.stalled = np.zeros(n, dtype=bool)
        self.terminated = np.zeros(n, dtype=bool)
        self.terminal_time = np.full(n, np.nan)
        self.run_steps = np.zeros(n, dtype=np.int64)
        self.h_next = np.full(n, float(max_step))
        self.rejected = 0
        self.iterations = 0
        self.events: list = [[] for _ in range(n)]
        self.passages: list = [[] for _ in range(n)]
        self.traj = [[] for _ in range(n)] if record else None
        self.sep_min = separation(ix, a, iy, b).astype(float)
        lyap = np.asarray(fld.lyapunov(ix, a, iy, b, self.mode), float).ravel()
        self.lyap = np.broadcast_to(lyap, (n,)).copy()
        self.lyap_up = np.zeros(n, dtype=np.int64)
        self.sym = docked_symbol(ix, a, iy, b, dock_tol).ravel()
        for k in np.nonzero(self.sym >= 0)[0]:
            self.events[k].append((float(self.t[k]), int(self.sym[k])))
        fg0 = fld.guard(ix, a, iy, b, self.mode)
        self.n_guards = _N_FIXED + (0 if fg0 is None else np.asarray(fg0).reshape(n, -1).shape[1])
        self.clock = getattr(fld, "next_switch_time", None)
        self.leave_vertex(self.alive.copy())

    # -- the loop -----------------------------------------------------------------------------------
    def active(self, t_end: float) -> np.ndarray:
        """Runs still going before ``t_end``."""
        return self.alive & (self.t < t_end - 1e-13)

    def step(self, t_end: float, max_steps: ArrayLike) -> bool:
        """One iteration: a step of every run still going before ``t_end`` (runs that have taken
        ``max_steps`` steps stall); False if none was going."""
        act = self.active(t_end)
        if not act.any():
            return False
        self.iterations += 1
        self._iterate(act, t_end, np.broadcast_to(np.asarray(max_steps, dtype=np.int64), (self.n,)))
        return True

    def run(self, duration: float, *, max_iterations: int | None = None,
            progress: Callable[[float], object] | None = None, max_steps: ArrayLike | None = None) -> SimulationResult:
        """Integrate every run to ``t0 + duration`` (see :func:`simulate`) and return the result."""
        t_end = self.t0 + float(duration)
        if max_steps is None:
            max_steps = int(20 * duration / self.max_step) + 100000
        max_steps = np.broadcast_to(np.asarray(max_steps, dtype=np.int64), (self.n,))
        while True:
            act = self.active(t_end)
            if not act.any():
                break
            self.iterations += 1
            if progress is not None and self.iterations % 50 == 0:
                progress(float((np.min(np.where(self.alive, self.t, t_end)) - self.t0) / max(duration, 1e-300)))
            if max_iterations is not None and self.iterations > max_iterations:
                raise RuntimeError(f"simulation of {self.field.name!r} did not finish in {max_iterations} iterations")
            self._iterate(act, t_end, max_steps)
        return self.result()

    def result(self) -> SimulationResult:
        """The state as a `SimulationResult`."""
        trajectory = None
        if self.record:
            trajectory = [np.array(rows, dtype=float).reshape(-1, 6) for rows in self.traj]
        return SimulationResult(t=self.t, ix=self.ix, a=self.a, iy=self.iy, b=self.b, mode=self.mode,
                                events=self.events, passages=self.passages, min_separation=self.sep_min,
                                collided=self.collided, lyapunov_increases=self.lyap_up, steps=self.iterations,
                                trajectory=trajectory, stalled=self.stalled, run_steps=self.run_steps,
                                rejected_steps=self.rejected, terminated=self.terminated,
                                terminal_time=self.terminal_time)

    def _iterate(self, act, t_end, max_steps) -> None:
        over = act & (self.run_steps >= max_steps)
        if over.any():
            self.stalled[over] = True
            self.alive[over] = False
            act = act & ~over
            if not act.any():
                return
        r = self._prepare(np.nonzero(act)[0], t_end)
        taken = self._advance(r)
        if taken is None:
            return
        r, a1, b1, frac, crossed, h = taken
        coll = self._transition(r, a1, b1, frac, crossed, h)
        self._observe(r.k, coll)

    # -- step ---------------------------------------------------------------------------------------
    def _prepare(self, k, t_end) -> _Rows:
        """The rows of this iteration and what their step holds fixed."""
        ix, a, iy, b, side, mode, t = self.ix, self.a, self.iy, self.b, self.side, self.mode, self.t
        # A step that starts on |x| = |y| (or past it, after a mode switch changed the field)
        # takes the side the field moves it to.
        on_line = (side[k] * (a[k] - b[k]) <= 0) & ~is_fin(ix[k], iy[k]) & (ix[k] != 0) & (iy[k] != 0)
        if on_line.any():
            kk = k[on_line]
            side[kk] = np.asarray(self.field.default_side(ix[kk], a[kk], iy[kk], b[kk], mode[kk])).ravel()
        r = _Rows()
        r.k = k
        r.ix, r.a, r.iy, r.b, r.side, r.mode = ix[k], a[k], iy[k], b[k], side[k], mode[k]
        # tolerances scale with the configuration's distance from the collision x = y = v0
        r.scale = np.minimum(np.maximum(r.a, r.b), 1.0)
        h_cap = np.minimum(self.max_step, t_end - t[k])
        if self.clock is not None:  # a step ends at the field's next clock-timed switch, not past it
            ts = np.asarray(self.clock(t[k], mode[k]), float).ravel()
            h_cap = np.where((ts > t[k] + 1e-12) & (ts < t[k] + h_cap), ts - t[k], h_cap)
        r.h_cap = h_cap
        ref = np.ones((k.size, self.n_guards))
        ref[:, _G_XDOCK] = _signs(r.a - (1.0 - self.dock_tol))
        ref[:, _G_YDOCK] = _signs(r.b - (1.0 - self.dock_tol))
        if self.n_guards > _N_FIXED:
            ref[:, _N_FIXED:] = _signs(np.asarray(self.field.guard(r.ix, r.a, r.iy, r.b, r.mode),
                                                  float).reshape(k.size, -1))
        r.ref = ref
        r.hold_x, r.hold_y, _, _ = self.ev.holds(r.ix, r.a, r.iy, r.b, r.side, r.mode)
        r.g0 = _guards(self.ev, r.ix, r.a, r.iy, r.b, r.side, r.mode, r.hold_x, r.hold_y, ref, self.dock_tol)
        return r

    def _attempt(self, r: _Rows, j, hj):
        """One error-controlled try of the rows ``j`` (indices into ``r``) with steps ``hj``."""
        ev = self.ev
        rate_j = ev.piece(r.ix[j], r.iy[j], r.side[j], r.mode[j], r.hold_x[j], r.hold_y[j])
        a1, b1, err = ev.rk4_error(rate_j, r.a[j], r.b[j], hj)
        g1 = _guards(ev, r.ix[j], a1, r.iy[j], b1, r.side[j], r.mode[j], r.hold_x[j], r.hold_y[j], r.ref[j],
                     self.dock_tol)
        crossed = (r.g0[j] > 0) & (g1 <= 0)
        hit = crossed.any(axis=1)
        frac = np.ones(j.size)
        if hit.any():
            s_loc, ja, jb, e_err = self._locate(r, j[hit], g1[hit], hj[hit], crossed[hit])
            a1, b1, err = np.array(a1), np.array(b1), np.array(err)
            a1[hit], b1[hit], err[hit] = ja, jb, e_err
            frac[hit] = s_loc
        disp = np.maximum(np.abs(a1 - r.a[j]), np.abs(b1 - r.b[j]))
        allowed = self.error_tol * r.scale[j] + self.relative_tol * disp
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(err > 0, err / allowed, 0.0)
        return a1, b1, frac, crossed, ratio

    def _advance(self, r: _Rows):
        """Error-controlled steps of the rows: a rejected step is retried shorter; rows whose step
        falls below ``min_step`` stall. Returns the rows that stepped with their end states,
        step fractions (events), guards crossed and step lengths, or None."""
        n_rows = r.k.size
        a1 = np.empty(n_rows)
        b1 = np.empty(n_rows)
        frac = np.ones(n_rows)
        crossed = np.zeros((n_rows, self.n_guards), dtype=bool)
        h_try = np.minimum(self.h_next[r.k], r.h_cap)
        h = h_try.copy()
        done = np.zeros(n_rows, dtype=bool)
        stall = np.zeros(n_rows, dtype=bool)
        todo = np.arange(n_rows)
        for _ in range(60):
            ra, rb, rf, rc, ratio = self._attempt(r, todo, h_try[todo])
            ok = ratio <= 1.0
            acc = todo[ok]
            a1[acc], b1[acc], frac[acc], crossed[acc] = ra[ok], rb[ok], rf[ok], rc[ok]
            h[acc] = h_try[acc]
            with np.errstate(divide="ignore"):
                grow = np.minimum(4.0, 0.9 * np.where(ratio[ok] > 0, ratio[ok], 1e-300) ** -0.25)
            proposed = np.minimum(self.max_step, h_try[acc] * grow)
            # a step cut to the end of the duration says nothing against the step held so far
            capped = h_try[acc] >= r.h_cap[acc]
            self.h_next[r.k[acc]] = np.where(capped, np.maximum(proposed, self.h_next[r.k[acc]]), proposed)
            done[acc] = True
            bad = todo[~ok]
            if bad.size == 0:
                break
            self.rejected += bad.size
            shrink = np.clip(0.9 * ratio[~ok] ** -0.25, 0.1, 0.5)
            h_try[bad] = h_try[bad] * rf[~ok] * shrink
            low = h_try[bad] < self.min_step
            stall[bad[low]] = True
            todo = bad[~low]
            if todo.size == 0:
                break
        stall |= ~done
        if stall.any():
            self.stalled[r.k[stall]] = True
            self.alive[r.k[stall]] = False
        keep = ~stall
        r = r.take(keep)
        if r.k.size == 0:
            return None
        return r, a1[keep], b1[keep], frac[keep], crossed[keep], h[keep]

    # -- locate -------------------------------------------------------------------------------------
    def _locate(self, r: _Rows, jh, g1h, hh, crossed_h):
        """The first event of each step that crossed one (rows ``jh`` of ``r``, steps ``hh``):
        the fraction of the step where it happens, the state there and the error of the step
        cut short there."""
        ev, dock_tol = self.ev, self.dock_tol
        g0h = r.g0[jh]
        scale = r.scale[jh]
        etol = self.event_tol * scale
        with np.errstate(divide="ignore", invalid="ignore"):
            est = np.where(crossed_h, g0h / (g0h - g1h), np.inf)
        which = np.argmin(est, axis=1)
        rows = np.arange(jh.size)
        rate_h = ev.piece(r.ix[jh], r.iy[jh], r.side[jh], r.mode[jh], r.hold_x[jh], r.hold_y[jh])

        def guards_at(sel, ta, tb):
            jj = jh[sel]
            return _guards(ev, r.ix[jj], ta, r.iy[jj], tb, r.side[jj], r.mode[jj], r.hold_x[jj], r.hold_y[jj],
                           r.ref[jj], dock_tol)

        def step_to(sel, frac_):
            jj = jh[sel]
            piece = rate_h if sel.all() else ev.piece(r.ix[jj], r.iy[jj], r.side[jj], r.mode[jj], r.hold_x[jj],
                                                      r.hold_y[jj])
            return ev.rk4(piece, r.a[jj], r.b[jj], hh[sel] * frac_)

        everyone = np.ones(jh.size, dtype=bool)
        s_loc, ja, jb = _locate(step_to, guards_at, everyone, which, g0h[rows, which], np.ones(jh.size),
                                g1h[rows, which], np.clip(est[rows, which], 0.0, 1.0), etol)
        # The linear estimate may have picked a later guard: one that crossed before the
        # located instant is located on [0, s] instead.
        for _ in range(4):
            gall = guards_at(everyone, ja, jb)
            earlier = (g0h > 0) & (gall < -1e-9 * scale[:, None])
            earlier[rows, which] = False
            again = earlier.any(axis=1)
            if not again.any():
                break
            with np.errstate(divide="ignore", invalid="ignore"):
                est2 = np.where(earlier, g0h / (g0h - gall), np.inf)
            which = np.where(again, np.argmin(est2, axis=1), which)
            sel = again
            s2, ja2, jb2 = _locate(step_to, guards_at, sel, which[sel], g0h[sel, which[sel]], s_loc[sel],
                                   gall[sel, which[sel]],
                                   np.clip(est2[sel, which[sel]], 0, 1) * s_loc[sel], etol[sel])
            s_loc[sel], ja[sel], jb[sel] = s2, ja2, jb2
        # the error of the step actually taken: the one cut short at the event
        _, _, e_err = ev.rk4_error(rate_h, r.a[jh], r.b[jh], hh * s_loc)
        return s_loc, ja, jb, e_err

    # -- transition ---------------------------------------------------------------------------------
    def leave_vertex(self, sel: np.ndarray) -> None:
        """AGVs at v0 (of the runs ``sel``) that the field moves off the vertex take the edge it names."""
        ix, iy, a, b, mode, t, passages = self.ix, self.iy, self.a, self.b, self.mode, self.t, self.passages
        for who in ("x", "y"):
            at = sel & ((ix == 0) if who == "x" else (iy == 0))
            if not at.any():
                continue
            k = np.nonzero(at)[0]
            s = np.full(k.shape, -1 if who == "x" else 1)
            _, _, v = self.ev.raw(ix[k], a[k], iy[k], b[k], s, mode[k])
            speed = np.asarray(v.da if who == "x" else v.db, float)
            ex = np.asarray(v.exit_x if who == "x" else v.exit_y)
            go = speed > 0
            if np.any(go & (ex == 0)):
                raise RuntimeError(f"field {self.field.name!r} moves {who} off v0 without naming an exit edge")
            for kk, e in zip(k[go], ex[go]):
                if who == "x":
                    ix[kk] = e
                else:
                    iy[kk] = e
                if passages[kk] and passages[kk][-1][0] == t[kk] and passages[kk][-1][1] == who \
                        and passages[kk][-1][3] == 0:
                    passages[kk][-1] = passages[kk][-1][:3] + (int(e),)
                else:
                    passages[kk].append((float(t[kk]), who, 0, int(e)))
            self.side[k[go]] = s[go]

    def _transition(self, r: _Rows, a1, b1, frac, crossed, h) -> np.ndarray:
        """Accept the steps, snap located events onto their surfaces and apply them; then the
        switching law, the terminal events and the vertices left. Returns the collided rows."""
        ix, iy, a, b, side, t, k = self.ix, self.iy, self.a, self.b, self.side, self.t, r.k
        h = h * frac
        self.run_steps[k] += 1
        t[k] = t[k] + h
        a[k] = np.clip(a1, 0.0, 1.0)
        b[k] = np.clip(b1, 0.0, 1.0)
        kix, kiy = ix[k], iy[k]
        ka, kb = a[k], b[k]
        gnow = _guards(self.ev, kix, ka, kiy, kb, r.side, r.mode, r.hold_x, r.hold_y, r.ref, self.dock_tol)
        tol = (1e-9 * r.scale)[:, None]
        # a guard counts only if the state came to it during this step (not one just left)
        came = crossed | (r.g0 > tol)
        xv = (kix != 0) & (gnow[:, _G_XV] <= tol[:, 0]) & came[:, _G_XV]
        yv = (kiy != 0) & (gnow[:, _G_YV] <= tol[:, 0]) & came[:, _G_YV]
        for sel, who in ((xv, "x"), (yv, "y")):
            for kk in k[sel]:
                old = int(ix[kk] if who == "x" else iy[kk])
                self.passages[kk].append((float(t[kk]), who, old, 0))
        a[k[xv]] = 0.0
        ix[k[xv]] = 0
        b[k[yv]] = 0.0
        iy[k[yv]] = 0
        both = (ix[k] == 0) & (iy[k] == 0)
        diag = (gnow[:, _G_DIAG] <= tol[:, 0]) & came[:, _G_DIAG] & ~xv & ~yv
        fin_hit = diag & is_fin(kix, kiy)
        coll = both | fin_hit
        if coll.any():
            self.collided[k[coll]] = True
            self.alive[k[coll]] = False
        flip = diag & ~fin_hit
        side[k[flip]] = -side[k[flip]]
        mid = 0.5 * (a[k[flip]] + b[k[flip]])  # onto the line exactly: the next step starts there
        a[k[flip]] = mid
        b[k[flip]] = mid
        a[k[(gnow[:, _G_XEND] <= tol[:, 0]) & came[:, _G_XEND]]] = 1.0
        b[k[(gnow[:, _G_YEND] <= tol[:, 0]) & came[:, _G_YEND]]] = 1.0
        side[k[xv]] = -1
        side[k[yv]] = 1
        # hybrid switching law, terminal events, then vertices left
        before = self.mode[k]
        newmode = np.asarray(self.field.update_mode(t[k], before, ix[k], a[k], iy[k], b[k]), dtype=np.int64)
        self.mode[k] = np.broadcast_to(newmode, k.shape)
        if self.terminal is not None:
            end = np.broadcast_to(np.asarray(self.terminal(t[k], before, self.mode[k], ix[k], a[k], iy[k], b[k]),
                                             bool), k.shape) & self.alive[k]
            self.terminated[k[end]] = True
            self.terminal_time[k[end]] = t[k[end]]
        stepped = np.zeros(self.n, dtype=bool)
        stepped[k] = True
        self.leave_vertex(stepped & self.alive)
        if self.terminal is not None:
            self.alive[self.terminated] = False
        return coll

    # -- observe ------------------------------------------------------------------------------------
    def _observe(self, k, coll) -> None:
        """Observations of the accepted states of the runs ``k``."""
        ix, iy, a, b, t = self.ix, self.iy, self.a, self.b, self.t
        sep = separation(ix[k], a[k], iy[k], b[k])
        self.sep_min[k] = np.minimum(self.sep_min[k], np.where(coll, 0.0, sep))
        ly = np.asarray(self.field.lyapunov(ix[k], a[k], iy[k], b[k], self.mode[k]), float)
        ly = np.broadcast_to(ly, k.shape)
        up = np.isfinite(ly) & np.isfinite(self.lyap[k]) & (ly > self.lyap[k] + 1e-9)
        self.lyap_up[k[up]] += 1
        self.lyap[k] = ly
        sym_new = docked_symbol(ix[k], a[k], iy[k], b[k], self.dock_tol)
        changed = (sym_new != self.sym[k]) & (sym_new >= 0)
        for kk, sn in zip(k[changed], sym_new[changed]):
            # Both AGVs reaching a double dock cross their thresholds a few rounding units
            # apart; the single dock seen in between is not a docking.
            add_event(self.events[kk], float(t[kk]), int(sn), self.min_hold, keep_first=True)
        self.sym[k] = sym_new
        if self.record:
            for kk in k:
                self.traj[kk].append((t[kk], ix[kk], a[kk], iy[kk], b[kk], self.mode[kk]))


def simulate(fld: ConfigurationField, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, duration: float, *,
             dock_tol: float = DOCK_TOL, max_step: float = 0.02, event_tol: float = 1e-12, record: bool = False,
             mode: ArrayLike | None = None, t0: float = 0.0, max_iterations: int | None = None,
             progress: Callable[[float], object] | None = None, min_hold: float = MIN_HOLD, error_tol: float = ERROR_TOL,
             relative_tol: float = RELATIVE_TOL, min_step: float = MIN_STEP,
             max_steps: int | None = None,
             terminal: Callable[..., np.ndarray] | None = None) -> SimulationResult:
    """Integrate a field from one or many initial configurations.

    Parameters
    ----------
    fld : ConfigurationField
        The field (or hybrid controller).
    ix, a, iy, b : array_like
        Initial configurations (n of them, or scalars for one run).
    duration : float
        Integration time.
    dock_tol : float
        An AGV is docked when its distance to the leaf vertex is below this.
    max_step : float
        Largest Runge-Kutta step.
    event_tol : float
        Guard-value tolerance of the event location, relative to the scale
        ``max(|x|, |y|)`` of the configuration.
    record : bool
        Keep every step's state in ``trajectory``.
    mode : array_like, optional
        Initial hybrid modes (default: ``fld.initial_mode``).
    t0 : float
        Start time (passed to the field's switching law).
    max_iterations : int, optional
        If given, raise RuntimeError after this many iterations (each iteration takes
        one step of every run still going).
    progress : callable, optional
        Called now and then with the fraction of the duration all runs have passed.
    min_hold : float
        A docked symbol held for less than this before the next one is entered is
        not reported (it is the rounding artefact of two simultaneous docks;
        `grammar.cycles.add_event`, the one debouncing rule).
    error_tol : float
        Local error allowed per step, relative to the scale ``max(|x|, |y|)``.
    relative_tol : float
        Local error allowed per step, relative to the step's displacement (added to
        the ``error_tol`` term).
    min_step : float
        A run whose error control asks for a shorter step than this stalls.
    max_steps : int or array_like of int, optional
        Steps allowed per run (or for each run) before it stalls (default: 20 duration /
        max_step + 100000).
    terminal : callable, optional
        ``terminal(t, mode_before, mode_after, ix, a, iy, b) -> bool array`` on the rows of
        every accepted step, after the switching law: a run where it is true ends there
        (`SimulationResult.terminated`, at `SimulationResult.terminal_time`), see `Semiflow`.

    Returns
    -------
    SimulationResult
    """
    flow = Semiflow(fld, ix, a, iy, b, dock_tol=dock_tol, max_step=max_step, event_tol=event_tol, record=record,
                    mode=mode, t0=t0, min_hold=min_hold, error_tol=error_tol, relative_tol=relative_tol,
                    min_step=min_step, terminal=terminal)
    return flow.run(duration, max_iterations=max_iterations, progress=progress, max_steps=max_steps)
