"""Navigation-field batches: simulate to a goal pair, summarize (pure numpy, no CLI).

`run_navigation` drives the semiflow simulator in chunks until every run arrives,
collides, stalls or runs out of time; `summarize_navigation` gives what
``agv simulate navigate --json`` prints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field as dc_field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from typing import Callable

    from numpy.typing import ArrayLike

    from agv_graph_control.ygraph.navigation import NavigationField

#: Integration steps allowed per run before it stalls (see :func:`run_navigation`).
MAX_STEPS_PER_RUN = 200_000


@dataclass
class NavigationRuns:
    """Outcome of :func:`run_navigation` for n starts.

    Attributes
    ----------
    arrived : ndarray of bool (n,)
        Runs that came within the field's ``arrival_tol`` of the goal.
    arrival_time : ndarray (n,)
        Time of arrival (located as an event), NaN for runs that did not arrive.
    collided : ndarray of bool (n,)
        Runs whose separation reached 0.
    min_separation : ndarray (n,)
        Smallest along-graph separation along each run.
    lyapunov_increases : ndarray of int (n,)
        Steps where Phi rose by more than 1e-9.
    ix, a, iy, b : ndarray (n,)
        Final configurations (the arrival configuration for arrived runs).
    t : ndarray (n,)
        Time each run ended (its arrival time for arrived runs).
    stalled : ndarray of bool (n,)
        Runs stopped before arriving because they used their step budget or the
        error control asked for a step below the simulator's ``min_step``.
    steps : ndarray of int (n,)
        Integration steps each run took.
    """

    arrived: np.ndarray
    arrival_time: np.ndarray
    collided: np.ndarray
    min_separation: np.ndarray
    lyapunov_increases: np.ndarray
    ix: np.ndarray
    a: np.ndarray
    iy: np.ndarray
    b: np.ndarray
    t: np.ndarray
    stalled: np.ndarray = dc_field(default=None)
    steps: np.ndarray = dc_field(default=None)


def run_navigation(field: NavigationField, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, duration: float,
                   *, max_step: float | None = None, chunk: float = 5.0,
                   progress: Callable[[float], object] | None = None,
                   max_steps: int = MAX_STEPS_PER_RUN) -> NavigationRuns:
    """Simulate a navigation field until every run arrives, collides, stalls or reaches ``duration``.

    The semiflow simulator runs in chunks of ``chunk`` time units; runs that arrived or
    collided leave the batch. Arrival is the zero of the field's guard
    ``goal distance - arrival_tol``, which the simulator locates exactly: the step ending
    on it latches the arrival mode, a terminal event of the integrator
    (`agv_graph_control.sim.semiflow.Semiflow`, ``terminal``), so the run ends there and its
    arrival time is the integrator's (no trajectory is recorded or scanned). A run's
    observations (separation, Lyapunov increases, steps) cover it up to its arrival.

    Parameters
    ----------
    field : agv_graph_control.ygraph.navigation.NavigationField
    ix, a, iy, b : array_like
        Initial configurations.
    duration : float
        Longest simulated time per run.
    max_step : float, optional
        Largest integration step (default: ``field.step_limit()``).
    chunk : float
        Simulated time between checks for arrival.
    progress : callable, optional
        Called with the fraction of ``duration`` done.
    max_steps : int
        Integration steps allowed per run (over all chunks): a run that has not
        arrived by then stalls, so the work of any goal is bounded (a goal whose well
        is very stiff needs tiny steps everywhere near it).

    Returns
    -------
    NavigationRuns
    """
    from agv_graph_control.sim.semiflow import simulate
    from agv_graph_control.ygraph.configuration import normalize, separation

    if max_step is None:
        max_step = field.step_limit()
    ix, a, iy, b = (np.array(v).ravel() for v in normalize(ix, a, iy, b))
    a, b = a.astype(float), b.astype(float)
    n = a.size
    tol = field.arrival_tol
    arrived = field.goal_distance(ix, a, iy, b) <= tol
    arrival_time = np.where(arrived, 0.0, np.nan)
    collided = np.zeros(n, dtype=bool)
    sep_min = np.asarray(separation(ix, a, iy, b), float).copy()
    lyap_up = np.zeros(n, dtype=np.int64)
    stalled = np.zeros(n, dtype=bool)
    steps = np.zeros(n, dtype=np.int64)
    t = np.zeros(n)
    now = 0.0
    while now < duration - 1e-12:
        act = np.nonzero(~arrived & ~collided & ~stalled)[0]
        if act.size == 0:
            break
        h = min(chunk, duration - now)
        res = simulate(field, ix[act], a[act], iy[act], b[act], h, max_step=max_step, t0=now,
                       max_steps=max_steps - steps[act], terminal=_arrival)
        arrived[act[res.terminated]] = True
        arrival_time[act[res.terminated]] = res.terminal_time[res.terminated]
        ix[act], a[act], iy[act], b[act] = res.ix, res.a, res.iy, res.b
        t[act] = res.t
        collided[act] = res.collided
        stalled[act] = res.stalled & ~arrived[act]
        steps[act] += res.run_steps
        sep_min[act] = np.minimum(sep_min[act], res.min_separation)
        lyap_up[act] += res.lyapunov_increases
        now += h
        if progress is not None:
            progress(now / duration)
    return NavigationRuns(arrived, arrival_time, collided, sep_min, lyap_up, ix, a, iy, b, t, stalled, steps)


def _arrival(t, mode_before, mode_after, ix, a, iy, b):
    """The integrator's terminal event of a navigation run: the arrival mode (1) latched."""
    return mode_after == 1


def saddle_distance(field: NavigationField, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike) -> np.ndarray:
    """Distance in the disc from each configuration on D to the saddle (NaN on fins)."""
    from agv_graph_control.ygraph.homeomorphism import F_inverse

    r_s, t_s, _ = field.saddle()
    r, t = F_inverse(ix, a, iy, b)
    return np.hypot(r * np.cos(t) - r_s * math.cos(t_s), r * np.sin(t) - r_s * math.sin(t_s))


def summarize_navigation(field: NavigationField, runs: NavigationRuns, extra: dict | None = None,
                         start_separation: ArrayLike | None = None) -> dict:
    """The JSON summary: ``runs``, ``arrived``, ``stalled`` (runs that used their step budget),
    ``collisions``, ``min_separation``, ``max_arrival_time`` (None if no run arrived) and the
    rest documented in docs/navigation.md."""
    r_s, t_s, phi_s = field.saddle()
    stalled = np.zeros(runs.arrived.shape, bool) if runs.stalled is None else runs.stalled
    stuck = ~runs.arrived & ~runs.collided
    ds = saddle_distance(field, runs.ix[stuck], runs.a[stuck], runs.iy[stuck], runs.b[stuck])
    times = runs.arrival_time[runs.arrived]
    out = {
        "goal": str(field.goal),
        "k": field.k,
        "arrival_tol": field.arrival_tol,
        "runs": int(runs.arrived.size),
        "arrived": int(np.count_nonzero(runs.arrived)),
        "not_arrived": int(np.count_nonzero(stuck)),
        "not_arrived_near_saddle": int(np.count_nonzero(np.nan_to_num(ds, nan=np.inf) < 1e-3)),
        "stalled": int(np.count_nonzero(stalled)),
        "max_steps_per_run": None if runs.steps is None else int(np.max(runs.steps, initial=0)),
        "collisions": int(np.count_nonzero(runs.collided)),
        "min_separation": float(np.min(runs.min_separation)),
        "min_start_separation": None if start_separation is None else float(np.min(start_separation)),
        "lyapunov_increases": int(np.sum(runs.lyapunov_increases)),
        "max_arrival_time": float(np.max(times)) if times.size else None,
        "median_arrival_time": float(np.median(times)) if times.size else None,
        "saddle": {"r": r_s, "theta": t_s, "phi": phi_s},
    }
    if extra:
        out.update(extra)
    return out
