"""Navigation function for two AGVs on the Y-graph (MATH.md section 6.2).

The paper's Corollary "sphereworld" compactifies the unfinned part D to an annulus and
extends Phi onto the fins by Phi(0, y) / (1 - |x|); that extension collides (MATH.md E11,
E12). This module implements the corrected construction instead:

* on D, in the disc model q = F^-1(x, y) = (r cos theta, r sin theta),
  ``phi(q) = g / (g^k + beta)^(1/k)``, ``g = |q - q_d|^2``, ``beta = (1 - |q|^2) |q|^2``,
  whose negative gradient **in the disc metric** is pushed into intrinsic velocities with
  the corrected formula of MATH.md section 3;
* on a fin (both AGVs on e_i, the near AGV at distance s, the far one at distance t),
  ``Phi_fin = 1 - (1 - P(t)) (1 - s/t)`` with P the disc potential along the branch
  line the fin is attached to, and its Euclidean gradient in (s, t).

Phi takes values in [0, 1]: 1 on the boundary (an AGV at the end of its edge), at the
collision x = y = v0 and on the fin diagonals, 0 only at the goal. Goals must have the
two AGVs on different edges, both strictly inside their edges.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from agv_graph_control.ygraph.configuration import SECTOR_CELLS, normalize, parse_position
from agv_graph_control.ygraph.field import ConfigurationField, FieldValue
from agv_graph_control.ygraph.homeomorphism import F_inverse
from agv_graph_control.ygraph.pushforward import push_forward

#: Disc angle of the branch line "x at v0, y on e_j", keyed by j.
BRANCH_ANGLE_X_AT_V0 = {2: math.pi / 3, 1: math.pi, 3: 5 * math.pi / 3}
#: Disc angle of the branch line "y at v0, x on e_i", keyed by i.
BRANCH_ANGLE_Y_AT_V0 = {1: 0.0, 3: 2 * math.pi / 3, 2: 4 * math.pi / 3}

#: Default arrival tolerance: product distance (max of the two along-graph distances).
ARRIVAL_TOL = 1e-3


# --------------------------------------------------------------------------------------
# Disc model
# --------------------------------------------------------------------------------------

def _disc_terms(qx, qy, goal_q, k):
    qx = np.asarray(qx, dtype=float)
    qy = np.asarray(qy, dtype=float)
    dx = qx - goal_q[0]
    dy = qy - goal_q[1]
    g = dx * dx + dy * dy
    n2 = qx * qx + qy * qy
    beta = (1.0 - n2) * n2
    return qx, qy, dx, dy, g, n2, beta


def disc_potential(qx, qy, goal_q, k=3):
    """Navigation function phi of the punctured disc.

    Parameters
    ----------
    qx, qy : array_like
        Cartesian disc coordinates, ``|q| <= 1``.
    goal_q : tuple of float
        Cartesian disc coordinates of the goal, ``0 < |q_d| < 1``.
    k : float
        Exponent kappa (> 0).

    Returns
    -------
    ndarray
        ``g / (g^k + beta)^(1/k)``; 1 at the origin and on ``|q| = 1``, 0 at the goal.
    """
    _, _, _, _, g, _, beta = _disc_terms(qx, qy, goal_q, k)
    s = g ** k + beta
    with np.errstate(invalid="ignore", divide="ignore"):
        out = g / s ** (1.0 / k)
    # 0/0 only at the goal itself, where phi = 0 by continuity.
    return np.where(s > 0, out, 0.0)


def disc_gradient(qx, qy, goal_q, k=3):
    """Euclidean gradient of :func:`disc_potential` in the disc.

    Returns
    -------
    tuple of ndarray
        ``(d phi/d qx, d phi/d qy)``; zero at the origin and at the goal.
    """
    qx, qy, dx, dy, g, n2, beta = _disc_terms(qx, qy, goal_q, k)
    s = g ** k + beta
    with np.errstate(invalid="ignore", divide="ignore"):
        s1 = s ** (-1.0 / k)
        c = (1.0 / k) * g * s ** (-1.0 / k - 1.0)
        gk1 = k * g ** (k - 1.0)
        w = 2.0 * (1.0 - 2.0 * n2)
        gx = s1 * 2.0 * dx - c * (gk1 * 2.0 * dx + w * qx)
        gy = s1 * 2.0 * dy - c * (gk1 * 2.0 * dy + w * qy)
    ok = s > 0
    return np.where(ok, gx, 0.0), np.where(ok, gy, 0.0)


def disc_field(r, theta, goal_q, k=3):
    """Negative gradient of phi in polar coordinates of the disc metric.

    Parameters
    ----------
    r, theta : array_like
        Polar disc coordinates, ``0 < r <= 1``.

    Returns
    -------
    tuple of ndarray
        ``(rdot, thetadot) = (-d phi/dr, -(1/r^2) d phi/dtheta)``.
    """
    r = np.asarray(r, dtype=float)
    theta = np.asarray(theta, dtype=float)
    c, s = np.cos(theta), np.sin(theta)
    gx, gy = disc_gradient(r * c, r * s, goal_q, k)
    rdot = -(gx * c + gy * s)
    with np.errstate(invalid="ignore", divide="ignore"):
        thetadot = np.where(r > 0, -(-gx * s + gy * c) / r, 0.0)
    return rdot, thetadot


def ray_potential(s, angle, goal_q, k=3):
    """Disc potential along a ray and its radial derivative.

    Parameters
    ----------
    s : array_like
        Distance from the origin along the ray.
    angle : array_like
        Angle of the ray (a branch line, for the fin fields).

    Returns
    -------
    tuple of ndarray
        ``(P(s), P'(s))``.
    """
    s = np.asarray(s, dtype=float)
    c, sn = np.cos(angle), np.sin(angle)
    qx, qy = s * c, s * sn
    p = disc_potential(qx, qy, goal_q, k)
    gx, gy = disc_gradient(qx, qy, goal_q, k)
    return p, gx * c + gy * sn


def fin_potential(near, far, angle, goal_q, k=3):
    """Corrected fin extension ``1 - (1 - P(far)) (1 - near/far)``.

    Parameters
    ----------
    near, far : array_like
        Distances from v0 of the AGV nearer to v0 and of the farther one, ``near < far``.
    angle : array_like
        Disc angle of the branch line the fin is attached to (the near AGV at v0).
    """
    near = np.asarray(near, dtype=float)
    far = np.asarray(far, dtype=float)
    p, _ = ray_potential(far, angle, goal_q, k)
    with np.errstate(invalid="ignore", divide="ignore"):
        return 1.0 - (1.0 - p) * (1.0 - near / far)


def fin_field(near, far, angle, goal_q, k=3):
    """Negative Euclidean gradient of :func:`fin_potential` in (near, far).

    Returns
    -------
    tuple of ndarray
        ``(d near/dt, d far/dt)``; ``d near/dt = -(1 - P)/far < 0``, so the near AGV
        always runs into v0 and the fin is left transversally.
    """
    near = np.asarray(near, dtype=float)
    far = np.asarray(far, dtype=float)
    p, dp = ray_potential(far, angle, goal_q, k)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = near / far
        d_near = -(1.0 - p) / far
        d_far = -dp * (1.0 - ratio) + (1.0 - p) * ratio / far
    return d_near, d_far


def saddle_point(goal_q, k=3):
    """The saddle of phi, on the ray opposite the goal.

    phi is symmetric under reflection in the line through 0 and q_d, so thetadot = 0 on
    the opposite ray, and that ray (the saddle's stable manifold) flows into the saddle.

    Returns
    -------
    tuple of float
        ``(r, theta, phi)`` of the saddle.
    """
    from scipy.optimize import brentq

    theta = math.atan2(goal_q[1], goal_q[0]) + math.pi
    theta %= 2 * math.pi

    def dphi_dr(s):
        return float(ray_potential(s, theta, goal_q, k)[1])

    # Along this ray phi falls from 1 at the origin (a maximum) to the saddle and rises
    # back to 1 at the rim, so dphi/dr changes sign from - to + exactly once.
    r = brentq(dphi_dr, 1e-6, 1.0 - 1e-9, xtol=1e-14)
    return r, theta, float(disc_potential(r * math.cos(theta), r * math.sin(theta),
                                          goal_q, k))


# --------------------------------------------------------------------------------------
# Goals
# --------------------------------------------------------------------------------------

class NavigationGoal(NamedTuple):
    """A validated goal pair: intrinsic coordinates and its disc point."""

    ix: int
    a: float
    iy: int
    b: float
    r: float
    theta: float

    @property
    def q(self) -> tuple[float, float]:
        """Cartesian disc coordinates of the goal."""
        return (self.r * math.cos(self.theta), self.r * math.sin(self.theta))

    def __str__(self) -> str:
        return f"x=e{self.ix}:{self.a:g},y=e{self.iy}:{self.b:g}"


def _as_position(value, name):
    if isinstance(value, str):
        try:
            return parse_position(value)
        except ValueError as exc:
            raise ValueError(f"goal {name}: {exc}") from None
    try:
        index, dist = value
        index, dist = int(index), float(dist)
    except (TypeError, ValueError):
        raise ValueError(f"goal {name}={value!r}: expected EDGE:DIST such as 'e1:0.6' "
                         "or a pair (edge index, distance)") from None
    if not math.isfinite(dist) or not 0.0 <= dist <= 1.0:
        raise ValueError(f"goal {name}={value!r}: distance {dist} is outside [0, 1]")
    if dist == 0.0:
        return 0, 0.0
    if index not in (1, 2, 3):
        raise ValueError(f"goal {name}={value!r}: edge index {index} is not 1, 2 or 3")
    return index, dist


def validate_goal(goal_x, goal_y) -> NavigationGoal:
    """Check a goal pair and return it with its disc coordinates.

    Parameters
    ----------
    goal_x, goal_y : str or tuple
        ``"e1:0.6"`` or ``(1, 0.6)`` for each AGV.

    Returns
    -------
    NavigationGoal

    Raises
    ------
    ValueError
        If the goal is a collision, puts both AGVs on one edge, puts an AGV at v0 or at
        the end of its edge. The message says what is wrong and what is accepted.
    """
    ix, a = _as_position(goal_x, "x")
    iy, b = _as_position(goal_y, "y")
    text = f"goal x={'v0' if ix == 0 else f'e{ix}:{a:g}'}, y={'v0' if iy == 0 else f'e{iy}:{b:g}'}"
    if ix == 0 and iy == 0:
        raise ValueError(f"{text} is the collision x = y = v0; put the two AGVs on two "
                         "different edges, e.g. x=e1:0.6,y=e3:0.3")
    if ix == iy and a == b:
        raise ValueError(f"{text} is a collision (both AGVs at the same point); put the two "
                         "AGVs on two different edges, e.g. x=e1:0.6,y=e3:0.3")
    if ix == iy:
        other = [e for e in (1, 2, 3) if e != ix]
        raise ValueError(f"{text} puts both AGVs on e{ix} (a fin); the navigation function "
                         "covers goals with the AGVs on different edges only: move one AGV "
                         f"to e{other[0]} or e{other[1]}")
    if ix == 0 or iy == 0:
        who = "x" if ix == 0 else "y"
        raise ValueError(f"{text} puts AGV {who} at v0: the goal then lies on a branch line and "
                         "the saddle's stable manifold is the opposite branch line, where a "
                         "whole fin is attached, so a set of starts of positive measure would "
                         f"never arrive; give {who} a distance in (0, 1) on an edge of its own")
    if a >= 1.0 or b >= 1.0:
        who = "x" if a >= 1.0 else "y"
        raise ValueError(f"{text} puts AGV {who} at the end of its edge: the navigation function "
                         "equals 1 on the whole boundary |x| = 1 or |y| = 1, so no goal there "
                         f"is a minimum; give {who} a distance below 1, e.g. 0.95")
    r, theta = F_inverse(ix, a, iy, b)
    return NavigationGoal(ix, a, iy, b, float(r), float(theta))


def parse_goal(text: str) -> NavigationGoal:
    """Parse and validate a goal pair.

    Accepted forms: ``"x=e1:0.6,y=e3:0.3"`` (commas, semicolons or spaces between the
    parts, in any order) or two bare positions ``"e1:0.6 e3:0.3"`` (x first).

    Raises
    ------
    ValueError
        On a malformed string or a goal :func:`validate_goal` refuses.
    """
    usage = "expected 'x=EDGE:DIST,y=EDGE:DIST', e.g. 'x=e1:0.6,y=e3:0.3'"
    items = [t for t in str(text).replace(",", " ").replace(";", " ").split() if t]
    if len(items) == 2 and all("=" not in t for t in items):
        return validate_goal(items[0], items[1])
    parts = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip().lower()
        if not sep or key not in ("x", "y") or key in parts:
            raise ValueError(f"goal {text!r}: {usage}")
        parts[key] = value.strip()
    if set(parts) != {"x", "y"}:
        raise ValueError(f"goal {text!r}: both x and y are needed; {usage}")
    return validate_goal(parts["x"], parts["y"])


def goal_distance(ix, a, iy, b, goal: NavigationGoal):
    """Product distance to the goal: the larger of the two along-graph distances.

    An AGV on the goal's edge is ``| |p| - |p_g| |`` away, otherwise ``|p| + |p_g|``.
    """
    ix, a, iy, b = normalize(ix, a, iy, b)
    dx = np.where(ix == goal.ix, np.abs(a - goal.a), a + goal.a)
    dy = np.where(iy == goal.iy, np.abs(b - goal.b), b + goal.b)
    return np.maximum(dx, dy)


def arrived(ix, a, iy, b, goal: NavigationGoal, tol: float = ARRIVAL_TOL):
    """True where the configuration is within product distance ``tol`` of the goal."""
    return goal_distance(ix, a, iy, b, goal) <= tol


# --------------------------------------------------------------------------------------
# The field on the configuration space
# --------------------------------------------------------------------------------------

_ANGLE_X_AT_V0 = np.array([np.nan, BRANCH_ANGLE_X_AT_V0[1], BRANCH_ANGLE_X_AT_V0[2],
                           BRANCH_ANGLE_X_AT_V0[3]])
_ANGLE_Y_AT_V0 = np.array([np.nan, BRANCH_ANGLE_Y_AT_V0[1], BRANCH_ANGLE_Y_AT_V0[2],
                           BRANCH_ANGLE_Y_AT_V0[3]])
# Sector number and orientation of the cell D_ij, indexed [i, j] (-1 / 0 off the cells).
_SECTOR = np.full((4, 4), -1, dtype=np.int64)
_SIGMA = np.zeros((4, 4), dtype=np.int64)
for _n, (_i, _j, _s) in enumerate(SECTOR_CELLS):
    _SECTOR[_i, _j] = _n
    _SIGMA[_i, _j] = _s


class NavigationField(ConfigurationField):
    """Gradient field of the navigation function, pushed into intrinsic velocities.

    On D it is the push-forward (MATH.md section 3) of ``-grad phi`` in the disc metric;
    on the fins the negative gradient of the corrected fin extension. Phi never increases
    along orbits, no orbit reaches the collision set, and every orbit off the saddle's
    stable manifold (the disc ray opposite the goal, a curve) tends to the goal.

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
    slow_below : float
        See ``max_speed`` (> 0).
    arrival_tol : float
        Product distance to the goal counted as arrival; :meth:`guard` makes the
        simulator locate the moment it is reached.

    Raises
    ------
    ValueError
        For a goal :func:`validate_goal` refuses or a bad parameter.
    """

    name = "navigate"

    def __init__(self, goal_x, goal_y, k: float = 3, *, max_speed: float | None = None,
                 slow_below: float = 0.1, arrival_tol: float = ARRIVAL_TOL):
        k = float(k)
        if not math.isfinite(k) or k <= 0.0:
            raise ValueError(f"navigation exponent k={k}: must be a positive number (3 is the default)")
        if max_speed is not None:
            max_speed = float(max_speed)
            if not math.isfinite(max_speed) or max_speed <= 0.0:
                raise ValueError(f"max_speed={max_speed}: must be a positive number, or None "
                                 "for the pure gradient")
        slow_below = float(slow_below)
        if not math.isfinite(slow_below) or slow_below <= 0.0:
            raise ValueError(f"slow_below={slow_below}: must be a positive number (default 0.1)")
        arrival_tol = float(arrival_tol)
        if not math.isfinite(arrival_tol) or not 0.0 < arrival_tol < 1.0:
            raise ValueError(f"arrival_tol={arrival_tol}: must be in (0, 1), e.g. 1e-3")
        super().__init__()
        self.k = k
        self.max_speed = max_speed
        self.slow_below = slow_below
        self.arrival_tol = arrival_tol
        self.goal = validate_goal(goal_x, goal_y)
        self.goal_q = self.goal.q

    @classmethod
    def from_string(cls, text: str, k: float = 3, **kwargs) -> "NavigationField":
        """Build from ``"x=EDGE:DIST,y=EDGE:DIST"``; keywords as for the constructor."""
        g = parse_goal(text)
        return cls((g.ix, g.a), (g.iy, g.b), k, **kwargs)

    def _rescale(self, da, db):
        if self.max_speed is None:
            return da, db
        c = self.max_speed / np.maximum(np.maximum(np.abs(da), np.abs(db)), self.slow_below)
        return da * c, db * c

    def _fin_parts(self, ix, a, iy, b):
        """Near/far distances and the attaching branch angle on fins."""
        x_near = a < b
        near = np.where(x_near, a, b)
        far = np.where(x_near, b, a)
        edge = np.clip(ix, 1, 3)
        angle = np.where(x_near, _ANGLE_X_AT_V0[edge], _ANGLE_Y_AT_V0[edge])
        return x_near, near, far, angle

    def evaluate(self, ix, a, iy, b, side, mode) -> FieldValue:
        """Intrinsic velocities at normalized configurations.

        ``side`` selects the push-forward piece on D; on a fin the piece is fixed by which
        AGV is nearer v0 (fins never reach |x| = |y|). The collision, where the disc
        gradient vanishes, gets zero velocity.
        """
        fin = (ix == iy) & (ix != 0) & (a != b)
        disc = (ix != iy) | ((ix == 0) & (iy == 0))
        da = np.zeros(a.shape)
        db = np.zeros(a.shape)
        exit_x = np.zeros(a.shape, dtype=np.int64)
        exit_y = np.zeros(a.shape, dtype=np.int64)

        if np.any(disc):
            r, theta = F_inverse(ix[disc], a[disc], iy[disc], b[disc])
            ok = np.isfinite(r) & (r > 0)
            rdot, thetadot = disc_field(np.where(ok, r, 0.5), np.where(ok, theta, 0.0),
                                        self.goal_q, self.k)
            rdot = np.where(ok, rdot, 0.0)
            thetadot = np.where(ok, thetadot, 0.0)
            sd = np.broadcast_to(np.asarray(side), a.shape)[disc]
            pda, pdb, pex, pey = push_forward(ix[disc], a[disc], iy[disc], b[disc],
                                              rdot, thetadot, side=sd)
            da[disc], db[disc], exit_x[disc], exit_y[disc] = pda, pdb, pex, pey

        if np.any(fin):
            x_near, near, far, angle = self._fin_parts(ix[fin], a[fin], iy[fin], b[fin])
            d_near, d_far = fin_field(near, far, angle, self.goal_q, self.k)
            da[fin] = np.where(x_near, d_near, d_far)
            db[fin] = np.where(x_near, d_far, d_near)
        da, db = self._rescale(da, db)
        return FieldValue(da, db, exit_x, exit_y)

    def piece(self, ix, iy, side, mode):
        """The field on one smooth piece, continued analytically past its ends.

        With the edges and the side held, the cell formula of F^-1 and of the
        push-forward is evaluated without snapping to v0, so a Runge-Kutta stage at a
        slightly negative distance sees the field of the cell across the branch line
        (F is real-analytic there in the unfolded chart), not a vertex rule.
        """
        ix = np.asarray(ix, dtype=np.int64)
        iy = np.asarray(iy, dtype=np.int64)
        side = np.asarray(side)
        fin = (ix == iy) & (ix != 0)
        cell = (ix != 0) & (iy != 0) & ~fin
        if not np.all(fin | cell):
            # an AGV waits at v0 during this step: the vertex rule of evaluate applies
            return super().piece(ix, iy, side, mode)
        n = _SECTOR[ix, iy]
        sig = _SIGMA[ix, iy]
        lower = side < 0
        fin_angle = np.where(lower, _ANGLE_X_AT_V0[np.clip(ix, 1, 3)],
                             _ANGLE_Y_AT_V0[np.clip(ix, 1, 3)])
        goal_q, k = self.goal_q, self.k

        def rate(a, b):
            a = np.asarray(a, dtype=float)
            b = np.asarray(b, dtype=float)
            phi = np.arctan2(b, a)
            theta = n * (np.pi / 3) + np.where(sig > 0, (2.0 / 3.0) * phi,
                                               np.pi / 3 - (2.0 / 3.0) * phi)
            r = np.where(lower, b, a)
            rdot, thetadot = disc_field(r, theta, goal_q, k)
            q = a * a + b * b
            with np.errstate(divide="ignore", invalid="ignore"):
                da = np.where(lower, rdot * a / b - 1.5 * sig * thetadot * q / b, rdot)
                db = np.where(lower, rdot, rdot * b / a + 1.5 * sig * thetadot * q / a)
            if np.any(fin):
                near = np.where(lower, a, b)
                far = np.where(lower, b, a)
                d_near, d_far = fin_field(near, far, fin_angle, goal_q, k)
                da = np.where(fin, np.where(lower, d_near, d_far), da)
                db = np.where(fin, np.where(lower, d_far, d_near), db)
            return self._rescale(da, db)
        return rate

    def lyapunov(self, ix, a, iy, b, mode=None):
        """The navigation function Phi in [0, 1] (1 at collisions and on the boundary)."""
        ix, a, iy, b = normalize(ix, a, iy, b)
        fin = (ix == iy) & (ix != 0) & (a != b)
        disc = (ix != iy)
        out = np.ones(a.shape)
        if np.any(disc):
            r, theta = F_inverse(ix[disc], a[disc], iy[disc], b[disc])
            out[disc] = disc_potential(r * np.cos(theta), r * np.sin(theta), self.goal_q, self.k)
        if np.any(fin):
            _, near, far, angle = self._fin_parts(ix[fin], a[fin], iy[fin], b[fin])
            out[fin] = fin_potential(near, far, angle, self.goal_q, self.k)
        return out

    def guard(self, ix, a, iy, b, mode):
        """``goal distance - arrival_tol``: its zero is the arrival, located by the simulator."""
        return (goal_distance(ix, a, iy, b, self.goal) - self.arrival_tol)[..., None]

    def arrived(self, ix, a, iy, b, tol: float | None = None):
        """True where the configuration is within product distance ``tol`` (default
        ``arrival_tol``) of the goal."""
        return arrived(ix, a, iy, b, self.goal, self.arrival_tol if tol is None else tol)

    def goal_distance(self, ix, a, iy, b):
        """Product distance to the goal (see :func:`goal_distance`)."""
        return goal_distance(ix, a, iy, b, self.goal)
