"""Navigation function for two AGVs on the Y-graph (MATH.md section 6.2): the field.

`NavigationField` pushes the negative gradient of the navigation function Phi into intrinsic
velocities: on D the disc-metric gradient of ``phi`` through the corrected push-forward of
MATH.md section 3, on the fins the Euclidean gradient of the corrected fin extension. Phi
takes values in [0, 1]: 1 on the boundary (an AGV at the end of its edge), at the collision
x = y = v0 and on the fin diagonals, 0 only at the goal. A goal with both AGVs on one edge
(on a fin, which the paper does not cover) uses `FinGoalModel` instead. Goal AGVs must be
strictly inside their edges (not at v0, not at the end).

The module is in three parts; this one re-exports the other two, so every name keeps its
import path ``agv_graph_control.ygraph.navigation``:

* `ygraph.navigation_function`: Phi's pieces (disc model, fin extension, saddle,
  `FinGoalModel`), the formulas the field runs and the tests check;
* `ygraph.navigation_goal`: `NavigationGoal`, `validate_goal`, `parse_goal`,
  `goal_distance`, `arrived`, `ARRIVAL_TOL`;
* here: `NavigationField`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from agv_graph_control.ygraph.configuration import SECTOR_OF, SIGMA_OF, normalize
from agv_graph_control.ygraph.field import ConfigurationField, FieldValue
from agv_graph_control.ygraph.homeomorphism import F_inverse
from agv_graph_control.ygraph.navigation_function import (BRANCH_ANGLE_X_AT_V0, BRANCH_ANGLE_Y_AT_V0, FinGoalModel,
                                                          disc_field, disc_gradient, disc_potential,
                                                          fin_extension_field, fin_extension_value, fin_field,
                                                          fin_potential, ray_potential, saddle_point)
from agv_graph_control.ygraph.navigation_goal import (ARRIVAL_TOL, NavigationGoal, arrived, goal_distance,
                                                      parse_goal, validate_goal)
from agv_graph_control.ygraph.pushforward import push_forward

if TYPE_CHECKING:
    from typing import Callable

    from numpy.typing import ArrayLike

__all__ = ["ARRIVAL_TOL", "BRANCH_ANGLE_X_AT_V0", "BRANCH_ANGLE_Y_AT_V0", "FinGoalModel", "NavigationField",
           "NavigationGoal", "arrived", "disc_field", "disc_gradient", "disc_potential", "fin_extension_field",
           "fin_extension_value", "fin_field", "fin_potential", "goal_distance", "parse_goal", "ray_potential",
           "saddle_point", "validate_goal"]


# --------------------------------------------------------------------------------------
# The field on the configuration space
# --------------------------------------------------------------------------------------

_ANGLE_X_AT_V0 = np.array([np.nan, BRANCH_ANGLE_X_AT_V0[1], BRANCH_ANGLE_X_AT_V0[2],
                           BRANCH_ANGLE_X_AT_V0[3]])
_ANGLE_Y_AT_V0 = np.array([np.nan, BRANCH_ANGLE_Y_AT_V0[1], BRANCH_ANGLE_Y_AT_V0[2],
                           BRANCH_ANGLE_Y_AT_V0[3]])
# Sector number and orientation of the cell D_ij, indexed [i, j] (-1 / 0 off the cells).
_SECTOR, _SIGMA = SECTOR_OF, SIGMA_OF


class NavigationField(ConfigurationField):
    """Gradient field of the navigation function, pushed into intrinsic velocities.

    For a goal on D (the AGVs on different edges): on D the push-forward (MATH.md
    section 3) of ``-grad phi`` in the disc metric, on the fins the negative gradient of
    the corrected fin extension. For a goal on a fin (both AGVs on one edge) the
    construction of :class:`FinGoalModel`, with the same fin extension on the other five
    fins. Phi never increases along orbits, no orbit reaches the collision set, and every
    orbit off the saddle's stable manifold (a curve in D) tends to the goal.

    Parameters
    ----------
    goal_x, goal_y : str or tuple
        The goal pair, e.g. ``"e1:0.6"`` and ``"e3:0.3"``; see :func:`validate_goal`.
    k : float
        Exponent kappa of the navigation function (> 0; 3 by default).
    max_speed : float, optional
        If given, the gradient is rescaled by the positive factor
        ``max_speed / max(|v|_inf, slow_below)``: both AGVs move at most at ``max_speed``,
        exactly at it while the gradient's speed is above ``slow_below``, and near the goal
        the field is the gradient times ``max_speed / slow_below``. A positive rescaling
        changes only the speed along orbits: the orbits, the monotonicity of Phi and the
        arrival are those of the gradient. None (default) is the pure gradient.
    slow_below : float, optional
        See ``max_speed`` (> 0). By default ``min(max_speed, max(0.1, lam * max_speed / 25))``
        with lam the largest eigenvalue modulus of the gradient's Jacobian at the goal
        (:meth:`goal_rate`): near the goal the rescaled field then contracts at a rate of
        at most ``max(lam, 25)``, and it is never slower than the gradient where the
        gradient is below ``max_speed``.
    arrival_tol : float
        Product distance to the goal counted as arrival; :meth:`guard` makes the
        simulator locate the moment it is reached.
    min_separation : float
        Goals with the AGVs closer than this along the graph are refused (see
        :func:`validate_goal`); 0 accepts every goal that is not a collision.

    Raises
    ------
    ValueError
        For a goal :func:`validate_goal` refuses or a bad parameter.
    """

    name = "navigate"

    def __init__(self, goal_x: str | tuple[int, float], goal_y: str | tuple[int, float], k: float = 3, *,
                 max_speed: float | None = None,
                 slow_below: float | None = None, arrival_tol: float = ARRIVAL_TOL,
                 min_separation: float = 0.0):
        k = float(k)
        if not math.isfinite(k) or k <= 0.0:
            raise ValueError(f"navigation exponent k={k}: must be a positive number (3 is the default)")
        if max_speed is not None:
            max_speed = float(max_speed)
            if not math.isfinite(max_speed) or max_speed <= 0.0:
                raise ValueError(f"max_speed={max_speed}: must be a positive number, or None "
                                 "for the pure gradient")
        if slow_below is not None:
            slow_below = float(slow_below)
            if not math.isfinite(slow_below) or slow_below <= 0.0:
                raise ValueError(f"slow_below={slow_below}: must be a positive number, or None "
                                 "for the default")
        arrival_tol = float(arrival_tol)
        if not math.isfinite(arrival_tol) or not 0.0 < arrival_tol < 1.0:
            raise ValueError(f"arrival_tol={arrival_tol}: must be in (0, 1), e.g. 1e-3")
        super().__init__()
        self.k = k
        self.max_speed = max_speed
        self.slow_below = slow_below
        self.arrival_tol = arrival_tol
        min_separation = float(min_separation)
        if not math.isfinite(min_separation) or not 0.0 <= min_separation < 1.0:
            raise ValueError(f"min_separation={min_separation}: must be in [0, 1), e.g. 0.05")
        self.min_separation = min_separation
        self.goal = validate_goal(goal_x, goal_y, min_separation)
        self.goal_q = self.goal.q
        #: The construction for a goal on a fin (None for a goal on D).
        self.fin_model = FinGoalModel(self.goal) if self.goal.on_fin else None
        if max_speed is not None and slow_below is None:
            self.slow_below = min(max_speed, max(0.1, self.goal_rate() * max_speed / 25.0))

    def step_limit(self) -> float:
        """A fixed integration step that resolves the contraction at the goal:
        ``min(0.02, 1 / rate)``, rate = :meth:`goal_rate` times the rescaling there."""
        rate = self.goal_rate()
        if self.max_speed is not None:
            rate *= self.max_speed / self.slow_below
        return min(0.02, 1.0 / rate)

    def goal_rate(self, h: float = 1e-6) -> float:
        """Largest eigenvalue modulus of the gradient field's Jacobian at the goal, in (|x|, |y|)."""
        g = self.goal
        side = np.array([-1 if g.a < g.b else 1])
        rate = self.piece(np.array([g.ix]), np.array([g.iy]), side, 0)
        saved, self.max_speed = self.max_speed, None
        try:
            jac = np.empty((2, 2))
            for j, (ea, eb) in enumerate(((h, 0.0), (0.0, h))):
                up = rate(np.array([g.a + ea]), np.array([g.b + eb]))
                lo = rate(np.array([g.a - ea]), np.array([g.b - eb]))
                jac[:, j] = [(up[0][0] - lo[0][0]) / (2 * h), (up[1][0] - lo[1][0]) / (2 * h)]
        finally:
            self.max_speed = saved
        return float(np.max(np.abs(np.linalg.eigvals(jac))))

    @classmethod
    def from_string(cls, text: str, k: float = 3, **kwargs: object) -> "NavigationField":
        """Build from ``"x=EDGE:DIST,y=EDGE:DIST"``; keywords as for the constructor."""
        g = parse_goal(text, kwargs.get("min_separation", 0.0))
        return cls((g.ix, g.a), (g.iy, g.b), k, **kwargs)

    def _rescale(self, da, db):
        if self.max_speed is None:
            return da, db
        c = self.max_speed / np.maximum(np.maximum(np.abs(da), np.abs(db)), self.slow_below)
        return da * c, db * c

    # -- the pieces of Phi, for a goal on D or on a fin --------------------------------

    def _disc_polar(self, r, theta, center):
        if self.fin_model is None:
            return disc_field(r, theta, self.goal_q, self.k)
        return self.fin_model.disc_field(r, theta, center)

    def _disc_value(self, r, theta, center):
        if self.fin_model is None:
            return disc_potential(r * np.cos(theta), r * np.sin(theta), self.goal_q, self.k)
        return self.fin_model.disc_value(r, theta, center)

    def _ray(self, s, angle):
        if self.fin_model is None:
            return ray_potential(s, angle, self.goal_q, self.k)
        return self.fin_model.ray(s, angle)

    def _goal_fin(self, ix, iy, x_near):
        """Where a fin configuration lies on the goal's fin (fin goals only)."""
        m = self.fin_model
        if m is None:
            return np.zeros(np.shape(ix), dtype=bool)
        return (ix == m.edge) & (iy == m.edge) & (x_near == m.near_is_x)

    def _seam(self, ix, iy):
        """Where the goal fin's near AGV is at v0 and the far one on its edge."""
        m = self.fin_model
        if m is None:
            return np.zeros(np.shape(ix), dtype=bool)
        if m.near_is_x:
            return (ix == 0) & (iy == m.edge)
        return (iy == 0) & (ix == m.edge)

    @staticmethod
    def _cell_center(ix, iy, theta):
        """Angle at the middle of a cell's sector (theta itself on a branch line)."""
        n = _SECTOR[ix, iy]
        return np.where(n >= 0, n * (np.pi / 3) + np.pi / 6, theta)

    def _fin_velocity(self, ix, iy, near, far, x_near):
        """(d near/dt, d far/dt) on fins: the goal fin's gradient or the fin extension."""
        edge = np.clip(ix, 1, 3)
        angle = np.where(x_near, _ANGLE_X_AT_V0[edge], _ANGLE_Y_AT_V0[edge])
        p, dp = self._ray(far, angle)
        d_near, d_far = fin_extension_field(near, far, p, dp)
        goal_fin = self._goal_fin(ix, iy, x_near)
        if np.any(goal_fin):
            g_near, g_far = self.fin_model.fin_field(near, far)
            d_near = np.where(goal_fin, g_near, d_near)
            d_far = np.where(goal_fin, g_far, d_far)
        return d_near, d_far

    def evaluate(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, side: ArrayLike,
                 mode: ArrayLike) -> FieldValue:
        """Intrinsic velocities at normalized configurations.

        ``side`` selects the push-forward piece on D; on a fin the piece is fixed by which
        AGV is nearer v0 (fins never reach |x| = |y|). The collision, where the disc
        gradient vanishes, gets zero velocity. For a goal on a fin, an AGV at v0 on the
        seam of the goal's fin leaves into that fin.
        """
        return self._evaluate(ix, a, iy, b, side, mode, normalized=False)

    def _evaluate_normalized(self, ix, a, iy, b, side, mode):
        return self._evaluate(ix, a, iy, b, side, mode, normalized=True)

    def _evaluate(self, ix, a, iy, b, side, mode, normalized):
        # normalized: F^-1 and the push-forward do not normalize again (same values there)
        fin = (ix == iy) & (ix != 0) & (a != b)
        seam = self._seam(ix, iy)
        disc = ((ix != iy) | ((ix == 0) & (iy == 0))) & ~seam
        da = np.zeros(a.shape)
        db = np.zeros(a.shape)
        exit_x = np.zeros(a.shape, dtype=np.int64)
        exit_y = np.zeros(a.shape, dtype=np.int64)

        if np.any(disc):
            r, theta = F_inverse(ix[disc], a[disc], iy[disc], b[disc], normalized=normalized)
            ok = np.isfinite(r) & (r > 0)
            r, theta = np.where(ok, r, 0.5), np.where(ok, theta, 0.0)
            center = self._cell_center(ix[disc], iy[disc], theta)
            rdot, thetadot = self._disc_polar(r, theta, center)
            rdot = np.where(ok, rdot, 0.0)
            thetadot = np.where(ok, thetadot, 0.0)
            sd = np.broadcast_to(np.asarray(side), a.shape)[disc]
            pda, pdb, pex, pey = push_forward(ix[disc], a[disc], iy[disc], b[disc],
                                              rdot, thetadot, side=sd, normalized=normalized)
            da[disc], db[disc], exit_x[disc], exit_y[disc] = pda, pdb, pex, pey

        if np.any(fin):
            x_near = a[fin] < b[fin]
            near = np.where(x_near, a[fin], b[fin])
            far = np.where(x_near, b[fin], a[fin])
            d_near, d_far = self._fin_velocity(ix[fin], iy[fin], near, far, x_near)
            da[fin] = np.where(x_near, d_near, d_far)
            db[fin] = np.where(x_near, d_far, d_near)

        if np.any(seam):
            m = self.fin_model
            far = b[seam] if m.near_is_x else a[seam]
            d_near, d_far = m.seam_field(far)
            if m.near_is_x:
                da[seam], db[seam] = d_near, d_far
                exit_x[seam] = np.where(d_near > 0, m.edge, 0)
            else:
                db[seam], da[seam] = d_near, d_far
                exit_y[seam] = np.where(d_near > 0, m.edge, 0)
        da, db = self._rescale(da, db)
        return FieldValue(da, db, exit_x, exit_y)

    def piece(self, ix: ArrayLike, iy: ArrayLike, side: ArrayLike,
              mode: ArrayLike) -> Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """The field on one smooth piece, continued analytically past its ends.

        With the edges and the side held, the cell formula of F^-1 and of the
        push-forward is evaluated without snapping to v0, so a Runge-Kutta stage at a
        slightly negative distance sees the field of the cell across the branch line
        (F is real-analytic there in the unfolded chart), not a vertex rule.
        """
        ix, iy, side = np.broadcast_arrays(np.asarray(ix, dtype=np.int64),
                                           np.asarray(iy, dtype=np.int64), np.asarray(side))
        fin = (ix == iy) & (ix != 0)
        cell = (ix != 0) & (iy != 0) & ~fin
        # where an AGV waits at v0 during the step, the vertex rule of evaluate applies
        vertex = ~(fin | cell)
        n = _SECTOR[ix, iy]
        sig = _SIGMA[ix, iy]
        lower = side < 0
        center = n * (np.pi / 3) + np.pi / 6

        def rate(a, b):
            a = np.asarray(a, dtype=float)
            b = np.asarray(b, dtype=float)
            phi = np.arctan2(b, a)
            theta = n * (np.pi / 3) + np.where(sig > 0, (2.0 / 3.0) * phi,
                                               np.pi / 3 - (2.0 / 3.0) * phi)
            r = np.where(lower, b, a)
            rdot, thetadot = self._disc_polar(r, theta, center)
            q = a * a + b * b
            with np.errstate(divide="ignore", invalid="ignore"):
                da = np.where(lower, rdot * a / b - 1.5 * sig * thetadot * q / b, rdot)
                db = np.where(lower, rdot, rdot * b / a + 1.5 * sig * thetadot * q / a)
            if np.any(fin):
                near = np.where(lower, a, b)
                far = np.where(lower, b, a)
                d_near, d_far = self._fin_velocity(ix, iy, near, far, lower)
                da = np.where(fin, np.where(lower, d_near, d_far), da)
                db = np.where(fin, np.where(lower, d_far, d_near), db)
            da, db = self._rescale(da, db)
            if np.any(vertex):
                v = self.velocity(ix[vertex], np.clip(a[vertex], 0.0, None), iy[vertex],
                                  np.clip(b[vertex], 0.0, None), side=side[vertex])
                da = np.array(da, dtype=float)
                db = np.array(db, dtype=float)
                da[vertex], db[vertex] = v.da, v.db
            return da, db
        return rate

    def lyapunov(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike,
                 mode: ArrayLike | None = None) -> np.ndarray:
        """The navigation function Phi in [0, 1] (1 at collisions and on the boundary)."""
        ix, a, iy, b = normalize(ix, a, iy, b)
        fin = (ix == iy) & (ix != 0) & (a != b)
        disc = (ix != iy)
        out = np.ones(a.shape)
        if np.any(disc):
            r, theta = F_inverse(ix[disc], a[disc], iy[disc], b[disc])
            out[disc] = self._disc_value(r, theta, self._cell_center(ix[disc], iy[disc], theta))
        if np.any(fin):
            fix, fiy = ix[fin], iy[fin]
            x_near = a[fin] < b[fin]
            near = np.where(x_near, a[fin], b[fin])
            far = np.where(x_near, b[fin], a[fin])
            edge = np.clip(fix, 1, 3)
            angle = np.where(x_near, _ANGLE_X_AT_V0[edge], _ANGLE_Y_AT_V0[edge])
            p, _ = self._ray(far, angle)
            val = fin_extension_value(near, far, p)
            goal_fin = self._goal_fin(fix, fiy, x_near)
            if np.any(goal_fin):
                val = np.where(goal_fin, self.fin_model.fin_value(near, far), val)
            out[fin] = val
        return out

    def saddle(self) -> tuple[float, float, float]:
        """``(r, theta, Phi)`` of the saddle, the only critical point besides the goal."""
        if self.fin_model is not None:
            return self.fin_model.saddle()
        return saddle_point(self.goal_q, self.k)

    def update_mode(self, t: float, mode: ArrayLike, ix: ArrayLike, a: ArrayLike, iy: ArrayLike,
                    b: ArrayLike) -> np.ndarray:
        """Latch arrival: mode 0 = on the way, 1 = has come within ``arrival_tol`` of the goal.

        The mode only records arrival (for the simulator's event and the supervisor's
        report); the field itself does not depend on it.
        """
        return self._update_mode_normalized(t, mode, ix, a, iy, b, normalized=False)

    def _update_mode_normalized(self, t, mode, ix, a, iy, b, normalized=True):
        near = goal_distance(ix, a, iy, b, self.goal, normalized=normalized) <= self.arrival_tol * (1.0 + 1e-9)
        return np.where(near, 1, np.asarray(mode)).astype(np.int64)

    def initial_mode(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike) -> np.ndarray:
        """1 where a configuration starts within ``arrival_tol`` of the goal, else 0."""
        return self.update_mode(0.0, np.zeros(np.broadcast(np.asarray(a), np.asarray(b)).shape,
                                              dtype=np.int64), ix, a, iy, b)

    def _initial_mode_normalized(self, ix, a, iy, b):
        return self._update_mode_normalized(0.0, np.zeros(a.shape, dtype=np.int64), ix, a, iy, b)

    def guard(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, mode: ArrayLike) -> np.ndarray | None:
        """``goal distance - arrival_tol`` before arrival (mode 0): its zero is the arrival,
        located by the simulator; constant afterwards, so no event repeats."""
        g = goal_distance(ix, a, iy, b, self.goal) - self.arrival_tol
        return np.where(np.asarray(mode) == 0, g, 1.0)[..., None]

    @staticmethod
    def has_arrived(mode: ArrayLike | None) -> bool | None:
        """Whether a (held) mode says the goal has been reached (None for no mode: before any observe)."""
        return None if mode is None else bool(np.all(np.asarray(mode) == 1))

    def arrived(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike,
                tol: float | None = None) -> np.ndarray:
        """True where the configuration is within product distance ``tol`` (default
        ``arrival_tol``) of the goal."""
        return arrived(ix, a, iy, b, self.goal, self.arrival_tol if tol is None else tol)

    def goal_distance(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike) -> np.ndarray:
        """Product distance to the goal (see :func:`goal_distance`)."""
        return goal_distance(ix, a, iy, b, self.goal)
