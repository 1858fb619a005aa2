"""The circulating flow (paper eq_Dance1..3, MATH.md section 5) and its Lyapunov function.

The two AGVs "dance" about v0: every orbit leaves the fins in time < 1, the
Lyapunov function Phi is non-increasing, and the boundary cycle r = 1 of the
disc is an attracting limit cycle of period 12 that docks the twelve grammar
symbols in the figure order.

Rows of MATH.md 5.1 (a = |x|, b = |y|):

* A: d|x|/dt = -b, d|y|/dt = b(1-b)   (fins with a < b; cells iota(y) = iota(x)+1 with a <= b)
* B: d|x|/dt = +b, d|y|/dt = b(1-b)   (cells iota(x) = iota(y)+1 with a < b, and x at v0;
  x leaves v0 on edge iota(y)+1)
* C: d|x|/dt = a(1-a), d|y|/dt = -a   (fins with b < a; cells iota(x) = iota(y)+1 with b <= a)
* D: d|x|/dt = a(1-a), d|y|/dt = +a   (cells iota(y) = iota(x)+1 with b < a, and y at v0;
  y leaves v0 on edge iota(x)+1)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.optimize import brentq

from .configuration import is_fin, next_edge, normalize
from .field import ConfigurationField, FieldValue

if TYPE_CHECKING:
    from typing import Callable

    from numpy.typing import ArrayLike


def circulating_lyapunov(ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike) -> np.ndarray:
    """Phi = 1 - | |x| - |y| | on fins and 1 - max(|x|, |y|) on D."""
    ix, a, iy, b = normalize(ix, a, iy, b)
    return np.where(is_fin(ix, iy), 1.0 - np.abs(a - b), 1.0 - np.maximum(a, b))


def _default_side(ix, a, iy, b):
    """Which row applies at a tie |x| = |y|: the table's inequalities decide (MATH.md 5.1)."""
    ccw_cell = (ix != 0) & (iy != 0) & (iy == next_edge(ix))
    return np.where(a > b, 1, np.where(a < b, -1, np.where(ccw_cell, -1, 1)))


class CirculatingFlow(ConfigurationField):
    """The circulating flow X of the paper's circulating-flow theorem."""

    name = "circulating"

    def default_side(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, mode: ArrayLike) -> np.ndarray:
        return _default_side(*normalize(ix, a, iy, b))

    def _default_side_normalized(self, ix, a, iy, b, mode):
        return _default_side(ix, a, iy, b)

    def evaluate(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, side: ArrayLike,
                 mode: ArrayLike) -> FieldValue:
        fin = is_fin(ix, iy)
        cw_cell = (ix != 0) & (iy != 0) & (ix == next_edge(iy))  # D32, D21, D13
        lower = side < 0  # |x| < |y|: rows A or B
        row_b = lower & ((ix == 0) | (cw_cell & ~fin))
        row_d = (~lower) & ((iy == 0) | ((ix != 0) & (iy != 0) & (iy == next_edge(ix)) & ~fin))
        da = np.where(lower, np.where(row_b, b, -b), a * (1.0 - a))
        db = np.where(lower, b * (1.0 - b), np.where(row_d, a, -a))
        exit_x = np.where((ix == 0) & row_b, next_edge(iy), 0)
        exit_y = np.where((iy == 0) & row_d, next_edge(ix), 0)
        return FieldValue(da, db, exit_x, exit_y)

    def piece(self, ix: ArrayLike, iy: ArrayLike, side: ArrayLike,
              mode: ArrayLike) -> Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        # Every row is da = ca a(1-a) + cb b, db = dc b(1-b) + dd a with constant coefficients.
        z = np.zeros(np.shape(ix))
        v = self.evaluate(ix, z + 0.5, iy, z + 0.25, side, mode)  # rows are told apart by side and cell
        lower = np.asarray(side) < 0
        ca = np.where(lower, 0.0, 1.0)
        cb = np.where(lower, np.sign(v.da), 0.0)
        dc = np.where(lower, 1.0, 0.0)
        dd = np.where(lower, 0.0, np.sign(v.db))

        def rate(a, b):
            return ca * a * (1.0 - a) + cb * b, dc * b * (1.0 - b) + dd * a
        return rate

    def lyapunov(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike,
                 mode: ArrayLike | None = None) -> np.ndarray:
        return circulating_lyapunov(ix, a, iy, b)


def _logistic(z, t):
    return z * np.exp(t) / (1.0 - z + z * np.exp(t))


def _lam(z, t):
    return np.log1p(z * np.expm1(t))


def _crossing_time(near, far):
    """Time at which a type B (or D) segment reaches |x| = |y|.

    The AGV nearer v0 runs out at ``near + Lam(far, s)`` while the other one follows
    the logistic ``L(far, s)``. With ``z = far (e^s - 1)`` both are closed forms,
    ``Lam = ln(1 + z)`` and ``L = (z + far)/(1 + z)``, and the crossing is the root of
    ``h(z) = (1 + z) ln(1 + z) - z + near (1 + z) - far``: h is increasing, h(0) =
    near - far <= 0 and h(e - 1) = 1 + near e - far >= 0, so the root lies in
    [0, e - 1] whatever the start (for small starting distances the crossing time
    ``ln(1 + z/far)`` is long, e.g. 7.3 for far = 1e-6).
    """
    if near >= far:
        return 0.0

    def h(z):
        return (1.0 + z) * np.log1p(z) - z + near * (1.0 + z) - far

    z = brentq(h, 0.0, np.e - 1.0, xtol=1e-16, rtol=4 * np.finfo(float).eps)
    return float(np.log1p(z / far))


def exact_solution(ix: int, a: float, iy: int, b: float, t: float) -> tuple[int, float, int, float]:
    """The closed-form solution of the circulating flow from one start (MATH.md 5.1).

    Parameters
    ----------
    ix, a, iy, b : scalars
        The initial configuration.
    t : float
        Time >= 0.

    Returns
    -------
    (ix, a, iy, b) : tuple
        The configuration at time t.
    """
    ix, a, iy, b = (int(v) if k % 2 == 0 else float(v) for k, v in enumerate(normalize(ix, a, iy, b)))
    flow = CirculatingFlow()
    remaining = float(t)
    for _ in range(100000):
        if remaining <= 0.0:
            break
        side = int(_default_side(np.array(ix), np.array(a), np.array(iy), np.array(b)))
        v = flow.velocity(ix, a, iy, b, side)
        if ix == 0 and v.da > 0:
            ix = int(v.exit_x)
        if iy == 0 and v.db > 0:
            iy = int(v.exit_y)
        da, db = float(v.da), float(v.db)
        if side < 0 and da < 0:      # type A: x inward, y logistic
            tstar = np.log1p(np.expm1(a) / b)
            h = min(remaining, tstar)
            a, b = a - _lam(b, h), _logistic(b, h)
            if h == tstar:
                a, ix = 0.0, 0
        elif side < 0:               # type B: x outward, y logistic, until |x| = |y|
            tstar = _crossing_time(a, b)
            h = min(remaining, tstar)
            a, b = a + _lam(b, h), _logistic(b, h)
            if h == tstar:
                a = b = max(a, b)
                if is_fin(ix, iy):
                    raise RuntimeError("collision")
                b = np.nextafter(a, 0.0)  # cross to |y| < |x|: now type C
        elif db < 0:                 # type C: y inward, x logistic
            tstar = np.log1p(np.expm1(b) / a)
            h = min(remaining, tstar)
            a, b = _logistic(a, h), b - _lam(a, h)
            if h == tstar:
                b, iy = 0.0, 0
        else:                        # type D: y outward, x logistic, until |x| = |y|
            tstar = _crossing_time(b, a)
            h = min(remaining, tstar)
            a, b = _logistic(a, h), b + _lam(a, h)
            if h == tstar:
                a = np.nextafter(max(a, b), 0.0)
        remaining -= h
    return ix, a, iy, b
