"""Tuned limit cycles R = f(theta) (paper eq_PushCycle, MATH.md section 4).

In the disc model, the field rdot = r(1 - r), thetadot = omega pushed through
phi(r, theta) = (f(theta) r, theta) is

    Rdot = R (1 - (R - f'(theta) omega) / f(theta)),   thetadot = omega,

and u = R / f satisfies the logistic equation udot = u (1 - u) exactly, so the
curve R = f(theta) is an attracting limit cycle with the exact Lyapunov function
V = |R/f - 1| (dV/dt = -u |u - 1|). The same holds for any angular law: with
fdot = df/dt along the motion, Rdot = gain R (1 - R/f) + R fdot / f gives
udot = gain u (1 - u) whatever thetadot is; the chord controller uses this form.

Docking (E8): the unit disc is not forward-invariant where f touches 1, so the
radial speed is saturated, Rdot <- min(Rdot, 0) on R = 1: the AGV waits at its
dock while f >= 1 and leaves when the cycle turns inward.
"""

from __future__ import annotations

import numpy as np

from agv_graph_control.ygraph.circulating_flow import CirculatingFlow
from agv_graph_control.ygraph.configuration import is_fin, normalize
from agv_graph_control.ygraph.field import ConfigurationField, FieldValue
from agv_graph_control.ygraph.homeomorphism import F_inverse
from agv_graph_control.ygraph.pushforward import push_forward

TWO_PI = 2.0 * np.pi


def tuned_radial_rate(R, f, fdot, gain: float = 1.0):
    """Radial speed that makes u = R/f logistic: gain R (1 - R/f) + R fdot/f.

    With fdot = f'(theta) omega and gain 1 this is eq_PushCycle.
    """
    R = np.asarray(R, float)
    f = np.asarray(f, float)
    return gain * R * (1.0 - R / f) + R * np.asarray(fdot, float) / f


def saturate_at_boundary(R, rdot):
    """Rdot <- min(Rdot, 0) where R >= 1 (the AGV at its dock waits instead of leaving its edge)."""
    R = np.asarray(R, float)
    rdot = np.asarray(rdot, float)
    return np.where(R >= 1.0, np.minimum(rdot, 0.0), rdot)


def cycle_lyapunov(R, f):
    """V = |R/f - 1|, non-increasing along every tuned field with this f."""
    return np.abs(np.asarray(R, float) / np.asarray(f, float) - 1.0)


def smooth_bump(z):
    """(1 - z^2)^2 for |z| < 1, else 0: a C^1 bump of height 1 and half-width 1."""
    z = np.asarray(z, float)
    return np.where(np.abs(z) < 1.0, (1.0 - z * z) ** 2, 0.0)


def smooth_bump_derivative(z):
    """Derivative of :func:`smooth_bump`."""
    z = np.asarray(z, float)
    return np.where(np.abs(z) < 1.0, -4.0 * z * (1.0 - z * z), 0.0)


def _wrap(angle):
    """Angle difference wrapped into [-pi, pi)."""
    return np.mod(np.asarray(angle, float) + np.pi, TWO_PI) - np.pi


class BumpProfile:
    """A star-shaped radius profile f(theta) = base + sum_k (peak_k - base) bump((theta - c_k)/w).

    Parameters
    ----------
    centres : sequence of float
        Angles of the bumps (the docking points), at least 2 w apart.
    peaks : sequence of float
        Value of f at each centre; a peak above 1 makes the orbit slide along R = 1 (dock
        and wait) over the angles where f >= 1.
    base : float
        Value of f away from the bumps, in (0, 1).
    width : float
        Half-width of each bump, radians.
    """

    def __init__(self, centres, peaks, base: float = 0.85, width: float = 0.2):
        self.centres = np.asarray(centres, float).ravel()
        self.peaks = np.broadcast_to(np.asarray(peaks, float), self.centres.shape).copy()
        self.base = float(base)
        self.width = float(width)
        if not 0.0 < self.base < 1.0:
            raise ValueError(f"base radius must be in (0, 1), got {base}")
        gaps = np.abs(_wrap(self.centres[:, None] - self.centres[None, :]))
        np.fill_diagonal(gaps, np.inf)
        if self.centres.size > 1 and gaps.min() < 2.0 * self.width:
            raise ValueError(f"bumps overlap: centres {gaps.min():.4f} rad apart, need >= 2 width = "
                             f"{2 * self.width:.4f}")

    def __call__(self, theta):
        z = _wrap(np.asarray(theta, float)[..., None] - self.centres) / self.width
        return self.base + np.sum((self.peaks - self.base) * smooth_bump(z), axis=-1)

    def derivative(self, theta):
        """f'(theta)."""
        z = _wrap(np.asarray(theta, float)[..., None] - self.centres) / self.width
        return np.sum((self.peaks - self.base) * smooth_bump_derivative(z), axis=-1) / self.width


class TunedCycleField(ConfigurationField):
    """eq_PushCycle for a radius profile, saturated at R = 1, pushed into D with the corrected formula.

    On the fins (both AGVs on one edge, outside the disc model) the circulating flow
    is used: it leaves every fin in time < 1 without collision and hands over to D.

    Parameters
    ----------
    profile : callable
        f(theta) with a ``derivative`` method (for example :class:`BumpProfile`), 0 < f.
    omega : float
        Angular speed; its sign is the direction the cycle turns (+ = counterclockwise).
    gain : float
        Radial gain (1 is the paper's field).
    """

    name = "tuned-cycle"

    def __init__(self, profile, omega: float = 0.5, gain: float = 1.0):
        super().__init__()
        if omega == 0:
            raise ValueError("omega must be nonzero (its sign is the direction of the cycle)")
        self.profile = profile
        self.omega = float(omega)
        self.gain = float(gain)
        self._fins = CirculatingFlow()

    def disc_field(self, R, theta):
        """(Rdot, thetadot) in the disc model, saturated at R = 1."""
        f = self.profile(theta)
        rdot = tuned_radial_rate(R, f, self.profile.derivative(theta) * self.omega, self.gain)
        return saturate_at_boundary(R, rdot), np.full(np.shape(R), self.omega)

    def evaluate(self, ix, a, iy, b, side, mode) -> FieldValue:
        ix, a, iy, b = normalize(ix, a, iy, b)
        fin = is_fin(ix, iy)
        R, theta = F_inverse(ix, a, iy, b)
        ok = np.isfinite(R)
        rdot, thetadot = self.disc_field(np.where(ok, R, 0.5), np.where(ok, theta, 0.0))
        da, db, ex, ey = push_forward(ix, a, iy, b, np.where(ok, rdot, 0.0), np.where(ok, thetadot, 0.0),
                                      side=side)
        if np.any(fin):
            v = self._fins.evaluate(ix, a, iy, b, side, mode)
            da, db = np.where(fin, v.da, da), np.where(fin, v.db, db)
            ex, ey = np.where(fin, v.exit_x, ex), np.where(fin, v.exit_y, ey)
        return FieldValue(da, db, ex, ey)

    def lyapunov(self, ix, a, iy, b, mode=None):
        """V = |R/f(theta) - 1| on D; NaN on the fins and on R = 1, where the saturation holds R."""
        ix, a, iy, b = normalize(ix, a, iy, b)
        R, theta = F_inverse(ix, a, iy, b)
        ok = np.isfinite(R) & (np.nan_to_num(R, nan=1.0) < 1.0)
        return np.where(ok, cycle_lyapunov(np.where(ok, R, 1.0), self.profile(np.where(ok, theta, 0.0))), np.nan)
