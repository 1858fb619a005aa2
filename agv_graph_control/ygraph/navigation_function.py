"""The navigation function of the Y-graph (MATH.md section 6.2): its pieces, pure numpy.

The paper's Corollary "sphereworld" compactifies the unfinned part D to an annulus and
extends Phi onto the fins by Phi(0, y) / (1 - |x|); that extension collides (MATH.md E11,
E12). This module implements the corrected construction instead:

* on D, in the disc model q = F^-1(x, y) = (r cos theta, r sin theta),
  ``phi(q) = g / (g^k + beta)^(1/k)``, ``g = |q - q_d|^2``, ``beta = (1 - |q|^2) |q|^2``
  (`disc_potential`, `disc_gradient`, `disc_field`, `saddle_point`);
* on a fin (both AGVs on e_i, the near AGV at distance s, the far one at distance t),
  ``Phi_fin = 1 - (1 - P(t)) (1 - s/t)`` with P the disc potential along the branch
  line the fin is attached to (`ray_potential`), and its Euclidean gradient in (s, t)
  (`fin_potential`, `fin_field`: the same two formulas, `fin_extension_value` and
  `fin_extension_field`, that `ygraph.navigation.NavigationField` runs);
* for a goal on a fin, `FinGoalModel`.

The field that pushes these into intrinsic velocities is `ygraph.navigation.NavigationField`
(which re-exports every name here).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from agv_graph_control.ygraph.navigation_goal import NavigationGoal

#: Disc angle of the branch line "x at v0, y on e_j", keyed by j.
BRANCH_ANGLE_X_AT_V0 = {2: math.pi / 3, 1: math.pi, 3: 5 * math.pi / 3}
#: Disc angle of the branch line "y at v0, x on e_i", keyed by i.
BRANCH_ANGLE_Y_AT_V0 = {1: 0.0, 3: 2 * math.pi / 3, 2: 4 * math.pi / 3}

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
    return fin_extension_value(near, far, p)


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
    return fin_extension_field(near, far, p, dp)


def fin_extension_value(near: ArrayLike, far: ArrayLike, p: ArrayLike) -> np.ndarray:
    """The fin extension ``1 - (1 - P) (1 - near/far)``, given ``P`` = the potential at ``far``
    on the attaching branch line (of the disc goal, or of `FinGoalModel.ray`)."""
    near = np.asarray(near, dtype=float)
    far = np.asarray(far, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return 1.0 - (1.0 - p) * (1.0 - near / far)


def fin_extension_field(near: ArrayLike, far: ArrayLike, p: ArrayLike,
                        dp: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Negative Euclidean gradient of :func:`fin_extension_value` in (near, far), given
    ``P`` and ``P'`` at ``far``: ``(d near/dt, d far/dt)``."""
    near = np.asarray(near, dtype=float)
    far = np.asarray(far, dtype=float)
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
