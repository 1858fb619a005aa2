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
collision x = y = v0 and on the fin diagonals, 0 only at the goal. A goal with both AGVs
on one edge (on a fin, which the paper does not cover) uses :class:`FinGoalModel`
instead. Goal AGVs must be strictly inside their edges (not at v0, not at the end).
"""

from __future__ import annotations

import math
from typing import NamedTuple, TYPE_CHECKING

import numpy as np

from agv_graph_control.ygraph.configuration import (SECTOR_OF, SIGMA_OF, VERTEX_TOL, normalize, parse_position,
                                                    split_pair)
from agv_graph_control.ygraph.field import ConfigurationField, FieldValue
from agv_graph_control.ygraph.homeomorphism import F_inverse
from agv_graph_control.ygraph.pushforward import push_forward

if TYPE_CHECKING:
    from typing import Callable

    from numpy.typing import ArrayLike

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


def disc_potential(qx: ArrayLike, qy: ArrayLike, goal_q: tuple[float, float], k: float = 3) -> np.ndarray:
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


def disc_gradient(qx: ArrayLike, qy: ArrayLike, goal_q: tuple[float, float],
                  k: float = 3) -> tuple[np.ndarray, np.ndarray]:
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


def disc_field(r: ArrayLike, theta: ArrayLike, goal_q: tuple[float, float],
               k: float = 3) -> tuple[np.ndarray, np.ndarray]:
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


def ray_potential(s: ArrayLike, angle: ArrayLike, goal_q: tuple[float, float],
                  k: float = 3) -> tuple[np.ndarray, np.ndarray]:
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


def fin_potential(near: ArrayLike, far: ArrayLike, angle: ArrayLike, goal_q: tuple[float, float],
                  k: float = 3) -> np.ndarray:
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


def fin_field(near: ArrayLike, far: ArrayLike, angle: ArrayLike, goal_q: tuple[float, float],
              k: float = 3) -> tuple[np.ndarray, np.ndarray]:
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


def _fin_extension_field(near, far, p, dp):
    """Negative gradient of ``1 - (1 - P(far)) (1 - near/far)`` given P and P' at far."""
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = near / far
        return -(1.0 - p) / far, -dp * (1.0 - ratio) + (1.0 - p) * ratio / far


def saddle_point(goal_q: tuple[float, float], k: float = 3) -> tuple[float, float, float]:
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
    def on_fin(self) -> bool:
        """True for a goal with both AGVs on one edge."""
        return self.ix == self.iy

    @property
    def q(self) -> tuple[float, float]:
        """Cartesian disc coordinates of the goal."""
        return (self.r * math.cos(self.theta), self.r * math.sin(self.theta))

    def __str__(self) -> str:
        return f"x=e{self.ix}:{self.a:.10g},y=e{self.iy}:{self.b:.10g}"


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


def _apart(ix, a, iy, b, min_separation):
    """A goal like (ix, a, iy, b) with the AGVs ``min_separation`` apart, as text."""
    # a little more than min_separation, so that the 6-digit text is still far enough apart
    target = min_separation * (1.0 + 1e-3) + 1e-5
    if ix == iy:
        near, far = min(a, b), max(a, b)
        if near + target <= 0.95:
            far = near + target
        else:
            near = max(far - target, 0.0)
        a, b = (near, far) if a < b else (far, near)
    else:
        a, b = (v * target / (a + b) for v in (a, b))
    return f"x=e{ix}:{a:.6g},y=e{iy}:{b:.6g}"


def validate_goal(goal_x: str | tuple[int, float], goal_y: str | tuple[int, float],
                  min_separation: float = 0.0) -> NavigationGoal:
    """Check a goal pair and return it with its disc coordinates.

    Parameters
    ----------
    goal_x, goal_y : str or tuple
        ``"e1:0.6"`` or ``(1, 0.6)`` for each AGV.
    min_separation : float
        Smallest along-graph distance between the goal's AGVs (the separation the
        system keeps, e.g. the supervisor's ``min_separation``). Closer goals are
        refused: the field's well at the goal contracts at a rate of about 2 / sep^2
        (a fin goal 1e-7 apart needs steps of 5e-15), and the supervisor would stop
        the AGVs before they got there.

    Returns
    -------
    NavigationGoal

    Raises
    ------
    ValueError
        If the goal is a collision, puts an AGV at v0 or at the end of its edge, or has
        the AGVs closer than ``min_separation``. The message says what is wrong and what
        is accepted. Goals with both AGVs on one edge (a fin) are accepted; their disc
        coordinates are NaN.
    """
    ix, a = _as_position(goal_x, "x")
    iy, b = _as_position(goal_y, "y")
    # a distance the configuration code snaps to v0 is v0
    ix, a = (0, 0.0) if a < VERTEX_TOL else (ix, a)
    iy, b = (0, 0.0) if b < VERTEX_TOL else (iy, b)
    text = f"goal x={'v0' if ix == 0 else f'e{ix}:{a:.10g}'}, y={'v0' if iy == 0 else f'e{iy}:{b:.10g}'}"
    if ix == 0 and iy == 0:
        raise ValueError(f"{text} is the collision x = y = v0; put the two AGVs on two "
                         "different edges, e.g. x=e1:0.6,y=e3:0.3")
    if ix == iy and a == b:
        raise ValueError(f"{text} is a collision (both AGVs at the same point); put the two "
                         "AGVs on two different edges, e.g. x=e1:0.6,y=e3:0.3")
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
    sep = abs(a - b) if ix == iy else a + b
    if sep < min_separation:
        stiff = (f", and the goal's well would contract at a rate of about 2/sep^2 = {2.0 / sep ** 2:.3g} "
                 "per time unit" if ix == iy else "")
        raise ValueError(f"{text} has the AGVs {sep:.6g} apart along the graph, closer than the separation "
                         f"{min_separation:g} the system keeps (min_separation): the supervisor would stop "
                         f"them before the goal{stiff}; give a goal with them at least {min_separation:g} "
                         f"apart, e.g. {_apart(ix, a, iy, b, min_separation)}")
    if ix == iy:
        return NavigationGoal(ix, a, iy, b, math.nan, math.nan)
    r, theta = F_inverse(ix, a, iy, b)
    return NavigationGoal(ix, a, iy, b, float(r), float(theta))


def parse_goal(text: str, min_separation: float = 0.0) -> NavigationGoal:
    """Parse and validate a goal pair.

    Accepted forms: ``"x=e1:0.6,y=e3:0.3"`` (commas, semicolons or spaces between the
    parts, in any order) or two bare positions ``"e1:0.6 e3:0.3"`` (x first).

    ``min_separation`` is passed to :func:`validate_goal`.

    Raises
    ------
    ValueError
        On a malformed string or a goal :func:`validate_goal` refuses.
    """
    x, y = split_pair(text, "goal")
    return validate_goal(x, y, min_separation)


def goal_distance(ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, goal: NavigationGoal) -> np.ndarray:
    """Product distance to the goal: the larger of the two along-graph distances.

    An AGV on the goal's edge is ``| |p| - |p_g| |`` away, otherwise ``|p| + |p_g|``.
    """
    ix, a, iy, b = normalize(ix, a, iy, b)
    dx = np.where(ix == goal.ix, np.abs(a - goal.a), a + goal.a)
    dy = np.where(iy == goal.iy, np.abs(b - goal.b), b + goal.b)
    return np.maximum(dx, dy)


def arrived(ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, goal: NavigationGoal,
            tol: float = ARRIVAL_TOL) -> np.ndarray:
    """True where the configuration is within product distance ``tol`` of the goal."""
    return goal_distance(ix, a, iy, b, goal) <= tol


# --------------------------------------------------------------------------------------
# Goals on a fin
# --------------------------------------------------------------------------------------

def _cap(t, t0, low):
    """A C^1 cap on [0, 1]: ``low`` at 0, maximum 1 at t0 (and only there), 0 at 1.

    Two parabolas, ``1 - (1 - low) ((t0 - t)/t0)^2`` below t0 and ``1 - ((t - t0)/(1 - t0))^2``
    above. Returns the value and the derivative.
    """
    t = np.asarray(t, dtype=float)
    below = t <= t0
    v_lo = (t0 - t) / t0
    v_hi = (t - t0) / (1.0 - t0)
    val = np.where(below, 1.0 - (1.0 - low) * v_lo ** 2, 1.0 - v_hi ** 2)
    der = np.where(below, 2.0 * (1.0 - low) * v_lo / t0, -2.0 * v_hi / (1.0 - t0))
    return val, der


class FinGoalModel:
    """Navigation function for a goal with both AGVs on one edge e_i (a goal on a fin).

    Write s < t for the distances of the AGV nearer v0 and of the farther one, and
    u = s/t. The goal fin T is glued to D along the seam R, the branch line where the
    near AGV is at v0 and the far one on e_i (disc angle theta_R). With psi = the angle
    counterclockwise from theta_R:

    * on T: ``Phi = 1 - B(t) C(u)``;
    * on D: ``Phi = 1 - c0 B(r) w(psi)``, with ``c0 = C(0) = 1 - u_g/2``, so it meets
      Phi_T on R (this c0 keeps the well of C at the goal no narrower than u_g).

    ``B`` (a C^1 cap, see :func:`_cap`) is 0 at t = 0 and t = 1 and has its only maximum
    1 at the goal's t_g. ``C`` rises from c0 at u = 0 to its only maximum 1 at the goal's
    u_g and falls to 0 at u = 1 (the fin diagonal). ``w = 1 - kappa g(psi)`` has a kinked
    maximum 1 on R and its only minimum at psi_m = pi + 0.3 (not a branch line).

    The critical points are the goal (a minimum, on T) and one saddle at (t_g, theta_R +
    psi_m) in D. The D flow meets R transversally from both sides, in finite time; on R
    the near AGV leaves v0 into the fin. Phi is 1 on the fin diagonal, at t = 0 (the
    collision x = y = v0) and on the rim.
    """

    KAPPA = 0.5
    PSI_MIN = math.pi + 0.3

    def __init__(self, goal: NavigationGoal):
        self.edge = goal.ix
        self.near_is_x = goal.a < goal.b
        s_g, t_g = min(goal.a, goal.b), max(goal.a, goal.b)
        self.t_g, self.u_g = t_g, s_g / t_g
        self.c0_target = 1.0 - 0.5 * self.u_g
        self.theta_seam = (BRANCH_ANGLE_X_AT_V0 if self.near_is_x else BRANCH_ANGLE_Y_AT_V0)[self.edge]
        self.c0, self.dc0 = (float(v) for v in self.C(0.0))

    def B(self, t: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """B(t) and B'(t)."""
        return _cap(t, self.t_g, 0.0)

    def C(self, u: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """C(u) and C'(u)."""
        return _cap(u, self.u_g, self.c0_target)

    def psi(self, theta: ArrayLike, center: ArrayLike | None = None) -> np.ndarray:
        """Angle ccw from the seam, continued from the sheet of ``center`` (default theta)."""
        theta = np.asarray(theta, dtype=float)
        center = theta if center is None else np.asarray(center, dtype=float)
        pc = np.mod(center - self.theta_seam, 2 * np.pi)
        return pc + (np.mod(theta - center + np.pi, 2 * np.pi) - np.pi)

    def w(self, psi: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """w(psi) and w'(psi)."""
        psi = np.asarray(psi, dtype=float)
        pm, k = self.PSI_MIN, self.KAPPA
        first = psi <= pm
        c1, c2 = np.pi / (2 * pm), np.pi / (2 * (2 * np.pi - pm))
        g = np.where(first, np.sin(c1 * psi), np.sin(c2 * (2 * np.pi - psi)))
        dg = np.where(first, c1 * np.cos(c1 * psi), -c2 * np.cos(c2 * (2 * np.pi - psi)))
        return 1.0 - k * g, -k * dg

    def disc_value(self, r: ArrayLike, theta: ArrayLike, center: ArrayLike | None = None) -> np.ndarray:
        """Phi on D at polar disc coordinates."""
        return 1.0 - self.c0 * self.B(r)[0] * self.w(self.psi(theta, center))[0]

    def disc_field(self, r: ArrayLike, theta: ArrayLike,
                   center: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(rdot, thetadot) = minus the disc-metric gradient of Phi on D."""
        r = np.asarray(r, dtype=float)
        b, db = self.B(r)
        w, dw = self.w(self.psi(theta, center))
        with np.errstate(divide="ignore", invalid="ignore"):
            thetadot = np.where(r > 0, self.c0 * b * dw / (r * r), 0.0)
        return self.c0 * db * w, thetadot

    def ray(self, s: ArrayLike, angle: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Phi on D along a ray, and its radial derivative."""
        b, db = self.B(s)
        w, _ = self.w(self.psi(angle))
        return 1.0 - self.c0 * b * w, -self.c0 * db * w

    def fin_value(self, near: ArrayLike, far: ArrayLike) -> np.ndarray:
        """Phi on the goal fin T."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return 1.0 - self.B(far)[0] * self.C(near / far)[0]

    def fin_field(self, near: ArrayLike, far: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Minus the Euclidean gradient of Phi_T in (near, far)."""
        b, db = self.B(far)
        with np.errstate(divide="ignore", invalid="ignore"):
            u = near / far
            c, dc = self.C(u)
            return b * dc / far, db * c - b * dc * u / far

    def seam_field(self, far: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Speeds on R: the near AGV leaves v0 into the fin, the far one moves along e_i."""
        b, db = self.B(far)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(far > 0, b * self.dc0 / far, 0.0), self.c0 * db

    def saddle(self) -> tuple[float, float, float]:
        """(r, theta, Phi) of the saddle."""
        theta = float(np.mod(self.theta_seam + self.PSI_MIN, 2 * np.pi))
        return self.t_g, theta, float(self.disc_value(self.t_g, theta))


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
        d_near, d_far = _fin_extension_field(near, far, p, dp)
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
        fin = (ix == iy) & (ix != 0) & (a != b)
        seam = self._seam(ix, iy)
        disc = ((ix != iy) | ((ix == 0) & (iy == 0))) & ~seam
        da = np.zeros(a.shape)
        db = np.zeros(a.shape)
        exit_x = np.zeros(a.shape, dtype=np.int64)
        exit_y = np.zeros(a.shape, dtype=np.int64)

        if np.any(disc):
            r, theta = F_inverse(ix[disc], a[disc], iy[disc], b[disc])
            ok = np.isfinite(r) & (r > 0)
            r, theta = np.where(ok, r, 0.5), np.where(ok, theta, 0.0)
            center = self._cell_center(ix[disc], iy[disc], theta)
            rdot, thetadot = self._disc_polar(r, theta, center)
            rdot = np.where(ok, rdot, 0.0)
            thetadot = np.where(ok, thetadot, 0.0)
            sd = np.broadcast_to(np.asarray(side), a.shape)[disc]
            pda, pdb, pex, pey = push_forward(ix[disc], a[disc], iy[disc], b[disc],
                                              rdot, thetadot, side=sd)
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
            with np.errstate(invalid="ignore", divide="ignore"):
                val = 1.0 - (1.0 - p) * (1.0 - near / far)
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
        near = goal_distance(ix, a, iy, b, self.goal) <= self.arrival_tol * (1.0 + 1e-9)
        return np.where(near, 1, np.asarray(mode)).astype(np.int64)

    def initial_mode(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike) -> np.ndarray:
        """1 where a configuration starts within ``arrival_tol`` of the goal, else 0."""
        return self.update_mode(0.0, np.zeros(np.broadcast(np.asarray(a), np.asarray(b)).shape,
                                              dtype=np.int64), ix, a, iy, b)

    def guard(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, mode: ArrayLike) -> np.ndarray | None:
        """``goal distance - arrival_tol`` before arrival (mode 0): its zero is the arrival,
        located by the simulator; constant afterwards, so no event repeats."""
        g = goal_distance(ix, a, iy, b, self.goal) - self.arrival_tol
        return np.where(np.asarray(mode) == 0, g, 1.0)[..., None]

    @property
    def has_arrived(self) -> bool | None:
        """For a live system: whether the goal has been reached (None before any observe)."""
        m = self.mode
        return None if m is None else bool(np.all(np.asarray(m) == 1))

    def arrived(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike,
                tol: float | None = None) -> np.ndarray:
        """True where the configuration is within product distance ``tol`` (default
        ``arrival_tol``) of the goal."""
        return arrived(ix, a, iy, b, self.goal, self.arrival_tol if tol is None else tol)

    def goal_distance(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike) -> np.ndarray:
        """Product distance to the goal (see :func:`goal_distance`)."""
        return goal_distance(ix, a, iy, b, self.goal)
