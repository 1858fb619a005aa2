"""Batches of runs: random initial conditions and the summary every `agv simulate` prints."""

from __future__ import annotations

from collections import Counter

import numpy as np

from agv_graph_control.grammar.cycles import canonical_rotation, last_lap
from agv_graph_control.grammar.symbols import SYMBOLS
from agv_graph_control.sim.semiflow import SimulationResult


def random_starts(n: int, seed: int = 0,
                  fin_fraction: float = 1.0 / 3.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Random configurations of two AGVs on the Y-graph, a given fraction of them on the fins.

    Parameters
    ----------
    n : int
        Number of configurations.
    seed : int
        Seed of numpy's default generator.
    fin_fraction : float
        At least this fraction (rounded up) has both AGVs on one edge.

    Returns
    -------
    ix, a, iy, b : ndarray
        Distances are uniform in (0, 1); fin starts have |x| != |y|; the other
        starts have the AGVs on two different edges.
    """
    rng = np.random.default_rng(seed)
    n_fin = int(np.ceil(n * fin_fraction))
    ix = rng.integers(1, 4, n)
    shift = rng.integers(1, 3, n)
    iy = np.where(np.arange(n) < n_fin, ix, (ix - 1 + shift) % 3 + 1)
    a = rng.uniform(1e-3, 1.0, n)
    b = rng.uniform(1e-3, 1.0, n)
    same = (ix == iy) & (np.abs(a - b) < 1e-3)
    b = np.where(same, np.where(a > 0.5, a - 0.25, a + 0.25), b)
    return ix, a, iy, b


def summarize(result: SimulationResult, extra: dict | None = None) -> dict:
    """The summary of a batch: the keys every ``agv simulate ... --json`` prints.

    Keys: ``runs``, ``collisions`` (runs whose separation reached 0),
    ``min_separation``, ``lyapunov_increases`` (steps where the Lyapunov function
    rose by more than 1e-9, over all runs), ``cycle`` (the docking symbols of
    the last full lap, shared by ``runs_with_cycle`` runs; the most common cycle
    if runs differ), ``period`` (mean lap time of those runs), ``period_spread``
    (max - min of their lap times) and ``runs_without_cycle``.
    """
    cycles = []
    periods = []
    for ev in result.events:
        c, p = last_lap(ev)
        if c is None or len(c) < 1:
            cycles.append(None)
            periods.append(None)
        else:
            cycles.append(tuple(canonical_rotation(c)))
            periods.append(p)
    counted = Counter(c for c in cycles if c is not None)
    if counted:
        best, count = counted.most_common(1)[0]
        ps = [p for c, p in zip(cycles, periods) if c == best]
        cycle = [SYMBOLS[k] for k in best]
        period = float(np.mean(ps))
        spread = float(np.max(ps) - np.min(ps))
    else:
        cycle, count, period, spread = [], 0, None, None
    out = {
        "runs": int(result.a.shape[0]),
        "collisions": int(np.count_nonzero(result.collided)),
        "min_separation": float(np.min(result.min_separation)),
        "lyapunov_increases": int(np.sum(result.lyapunov_increases)),
        "cycle": cycle,
        "period": period,
        "period_spread": spread,
        "runs_with_cycle": int(count),
        "runs_without_cycle": int(sum(c is None for c in cycles)),
    }
    if extra:
        out.update(extra)
    return out
