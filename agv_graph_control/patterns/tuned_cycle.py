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

from typing import TYPE_CHECKING

import numpy as np

from agv_graph_control.ygraph.circulating_flow import CirculatingFlow
from agv_graph_control.ygraph.configuration import SECTOR_OF, SIGMA_OF, is_fin, normalize
from agv_graph_control.ygraph.field import ConfigurationField, FieldValue
from agv_graph_control.ygraph.homeomorphism import F_inverse
from agv_graph_control.ygraph.pushforward import push_forward

if TYPE_CHECKING:
    from typing import Callable

    from numpy.typing import ArrayLike

    from agv_graph_control.grammar.words import Word

TWO_PI = 2.0 * np.pi

#: Sector n and orientation sigma of each cell D_ij, indexed [i, j] (0 elsewhere).
#: (From the one table, `agv_graph_control.ygraph.configuration.SECTOR_OF` / ``SIGMA_OF``; read-only.)
SECTOR = np.maximum(SECTOR_OF, 0)
SECTOR.setflags(write=False)
SIGMA = SIGMA_OF

#: Configurations with ||x| - |y|| below this are on the line |x| = |y| (see :func:`state_side`).
LINE_TOL = 1e-12


def state_side(a: ArrayLike, b: ArrayLike, sig: ArrayLike, thetadot: ArrayLike, ix: ArrayLike,
               iy: ArrayLike) -> np.ndarray:
    """Which push-forward formula applies: +1 where |y| < |x|, -1 where |x| < |y|.

    Decided by the state: the corrected push-forward has a continuous normal
    component across |x| = |y|, so the crossing is transversal and each side's
    formula is valid up to the line. On the line (within ``LINE_TOL``) the side is
    the one the motion enters (sigma thetadot > 0 means |x| < |y|). An AGV at v0 is
    on its branch line: -1 for x, +1 for y, as the push-forward's vertex rule expects.
    """
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    side = np.where(a > b, 1, -1)
    on_line = np.abs(a - b) <= LINE_TOL
    side = np.where(on_line, np.where(np.asarray(sig) * np.asarray(thetadot) > 0, -1, 1), side)
    return np.where(np.asarray(ix) == 0, -1, np.where(np.asarray(iy) == 0, 1, side))


def cell_angle(a: ArrayLike, b: ArrayLike, n: ArrayLike, sig: ArrayLike) -> np.ndarray:
    """Disc angle of the cell formula of F^-1, valid (analytically continued) slightly past the cell."""
    phi = np.arctan2(b, a)
    return np.mod(n * (np.pi / 3.0) + np.where(sig > 0, (2.0 / 3.0) * phi, np.pi / 3.0 - (2.0 / 3.0) * phi),
                  TWO_PI)


def analytic_piece(ix: ArrayLike, iy: ArrayLike, side: ArrayLike, mode: ArrayLike, angular: Callable,
                   radial: Callable, fin_piece: Callable,
                   evaluate: Callable) -> Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """One integration step's field of a disc field pushed into D, as (a, b) -> (da, db).

    For two AGVs on two edges the cell formulas of F^-1 and of the push-forward are
    used without snapping to v0, so a Runge-Kutta stage at a slightly negative
    distance sees the field of the cell across the branch line, not the vertex rule.
    The side of |x| = |y| is fixed at the first evaluation, which the integrator makes
    at the step's start (:func:`state_side` there; the ``side`` an integrator holds is
    not trusted, since a step that starts on the line may hold either).

    Parameters
    ----------
    ix, iy, side, mode : ndarray
        The step's edges, held side and modes.
    angular : callable
        theta -> thetadot (for the cell elements).
    radial : callable
        (R, theta, thetadot) -> Rdot, saturated at R = 1.
    fin_piece : callable
        (ix, iy, side, mode) -> rate for the fin elements.
    evaluate : callable
        (ix, a, iy, b, side, mode) -> FieldValue for elements with an AGV at v0.
    """
    ix = np.asarray(ix, np.int64)
    iy = np.asarray(iy, np.int64)
    side = np.broadcast_to(np.asarray(side), ix.shape)
    mode = np.broadcast_to(np.asarray(mode, np.int64), ix.shape)
    fin = (ix == iy) & (ix != 0)
    other = ~fin & ((ix == 0) | (iy == 0))
    n = SECTOR[ix, iy]
    sig = SIGMA[ix, iy]
    fin_rate = fin_piece(ix[fin], iy[fin], side[fin], mode[fin]) if fin.any() else None
    held = {}

    def rate(a, b):
        a = np.broadcast_to(np.asarray(a, float), ix.shape)
        b = np.broadcast_to(np.asarray(b, float), ix.shape)
        theta = cell_angle(a, b, n, sig)
        thetadot = angular(theta)
        if "lower" not in held:
            held["lower"] = state_side(a, b, sig, thetadot, ix, iy) < 0
        lower = held["lower"]
        R = np.where(lower, b, a)
        rdot = radial(R, theta, thetadot)
        q = a * a + b * b
        with np.errstate(divide="ignore", invalid="ignore"):
            da = np.where(lower, rdot * a / b - 1.5 * sig * thetadot * q / b, rdot)
            db = np.where(lower, rdot, rdot * b / a + 1.5 * sig * thetadot * q / a)
        if fin_rate is not None or other.any():
            da, db = np.array(da), np.array(db)
        if fin_rate is not None:
            da[fin], db[fin] = fin_rate(a[fin], b[fin])
        if other.any():
            v = evaluate(ix[other], a[other], iy[other], b[other], side[other], mode[other])
            da[other], db[other] = v.da, v.db
        return da, db
    return rate


def tuned_radial_rate(R: ArrayLike, f: ArrayLike, fdot: ArrayLike, gain: float = 1.0) -> np.ndarray:
    """Radial speed that makes u = R/f logistic: gain R (1 - R/f) + R fdot/f.

    With fdot = f'(theta) omega and gain 1 this is eq_PushCycle.
    """
    R = np.asarray(R, float)
    f = np.asarray(f, float)
    return gain * R * (1.0 - R / f) + R * np.asarray(fdot, float) / f


def saturate_at_boundary(R: ArrayLike, rdot: ArrayLike) -> np.ndarray:
    """Rdot <- min(Rdot, 0) where R >= 1 (the AGV at its dock waits instead of leaving its edge)."""
    R = np.asarray(R, float)
    rdot = np.asarray(rdot, float)
    return np.where(R >= 1.0, np.minimum(rdot, 0.0), rdot)


def cycle_lyapunov(R: ArrayLike, f: ArrayLike) -> np.ndarray:
    """V = |R/f - 1|, non-increasing along every tuned field with this f."""
    return np.abs(np.asarray(R, float) / np.asarray(f, float) - 1.0)


def smooth_bump(z: ArrayLike) -> np.ndarray:
    """(1 - z^2)^3 for |z| < 1, else 0: a C^2 bump of height 1 and half-width 1.

    C^2 so that a Runge-Kutta step across its edge keeps its accuracy.
    """
    z = np.asarray(z, float)
    return np.where(np.abs(z) < 1.0, (1.0 - z * z) ** 3, 0.0)


def smooth_bump_derivative(z: ArrayLike) -> np.ndarray:
    """Derivative of :func:`smooth_bump`."""
    z = np.asarray(z, float)
    return np.where(np.abs(z) < 1.0, -6.0 * z * (1.0 - z * z) ** 2, 0.0)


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

    def __init__(self, centres: ArrayLike, peaks: ArrayLike, base: float = 0.85, width: float = 0.2):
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

    def derivative(self, theta: ArrayLike) -> np.ndarray:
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

    def __init__(self, profile: BumpProfile, omega: float = 0.5, gain: float = 1.0):
        super().__init__()
        if omega == 0:
            raise ValueError("omega must be nonzero (its sign is the direction of the cycle)")
        self.profile = profile
        self.omega = float(omega)
        self.gain = float(gain)
        self._fins = CirculatingFlow()

    def disc_field(self, R: ArrayLike, theta: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """(Rdot, thetadot) in the disc model, saturated at R = 1."""
        f = self.profile(theta)
        rdot = tuned_radial_rate(R, f, self.profile.derivative(theta) * self.omega, self.gain)
        return saturate_at_boundary(R, rdot), np.full(np.shape(R), self.omega)

    def _radial(self, R, theta, thetadot):
        f = self.profile(theta)
        return saturate_at_boundary(R, tuned_radial_rate(R, f, self.profile.derivative(theta) * thetadot,
                                                         self.gain))

    def evaluate(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, side: ArrayLike,
                 mode: ArrayLike) -> FieldValue:
        ix, a, iy, b = normalize(ix, a, iy, b)
        fin = is_fin(ix, iy)
        R, theta = F_inverse(ix, a, iy, b)
        ok = np.isfinite(R)
        rdot, thetadot = self.disc_field(np.where(ok, R, 0.5), np.where(ok, theta, 0.0))
        side = state_side(a, b, SIGMA[ix, iy], thetadot, ix, iy)
        da, db, ex, ey = push_forward(ix, a, iy, b, np.where(ok, rdot, 0.0), np.where(ok, thetadot, 0.0),
                                      side=side)
        if np.any(fin):
            v = self._fins.evaluate(ix, a, iy, b, side, mode)
            da, db = np.where(fin, v.da, da), np.where(fin, v.db, db)
            ex, ey = np.where(fin, v.exit_x, ex), np.where(fin, v.exit_y, ey)
        return FieldValue(da, db, ex, ey)

    def piece(self, ix: ArrayLike, iy: ArrayLike, side: ArrayLike,
              mode: ArrayLike) -> Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """The field of one step, continued analytically (see :func:`analytic_piece`)."""
        return analytic_piece(ix, iy, side, mode, lambda th: np.full(np.shape(th), self.omega),
                              self._radial, self._fins.piece, self.evaluate)

    def lyapunov(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike,
                 mode: ArrayLike | None = None) -> np.ndarray:
        """V = |R/f(theta) - 1| on D; NaN on the fins and on R = 1, where the saturation holds R."""
        ix, a, iy, b = normalize(ix, a, iy, b)
        R, theta = F_inverse(ix, a, iy, b)
        ok = np.isfinite(R) & (np.nan_to_num(R, nan=1.0) < 1.0)
        return np.where(ok, cycle_lyapunov(np.where(ok, R, 1.0), self.profile(np.where(ok, theta, 0.0))), np.nan)


def word_cycle(word: str | Word, omega: float = 0.5, base: float = 0.85, peak: float = 1.05, width: float = 0.2,
               offset: float = np.pi / 12.0, gain: float = 1.0) -> TunedCycleField:
    """The plain tuned cycle (no switching) of a word of single-dock letters, winding +-1.

    Each letter (x i) or (y j) gets a bump of height ``peak`` > 1 centred ``offset``
    from its zone centre, on the side the cycle turns to: the orbit meets R = 1 inside
    the zone, waits there (saturation) while f >= 1, and leaves; elsewhere it runs at
    R = ``base``. The cycle turns in the word's orientation.

    Raises
    ------
    ValueError
        For a double-dock letter: a cycle crossing a corner point with thetadot != 0
        docks the neighbouring single-dock symbols just before and after it, so such
        words need the chord controller (:class:`~agv_graph_control.patterns.chords.ChordController`),
        which stops the angle at the corner.
    """
    from agv_graph_control.grammar.symbols import SYMBOLS
    from agv_graph_control.grammar.words import Word, parse_monotone

    w = word if isinstance(word, Word) else parse_monotone(word)
    corners = [SYMBOLS[k] for k in w.letters if k % 2 == 1]
    if corners:
        raise ValueError(f"word {w.text}: {', '.join(corners)} {'is a' if len(corners) == 1 else 'are'} double "
                         "dock(s); a plain tuned cycle crosses a corner with the neighbouring single docks "
                         "before and after it. Use the chord controller (agv simulate pattern) for this word")
    if not 1.0 < peak < 1.5:
        raise ValueError(f"peak must be in (1, 1.5) so that the cycle docks and waits, got {peak}")
    o = w.orientation
    centres = np.asarray(w.letters, float) * (np.pi / 6.0) + o * offset
    return TunedCycleField(BumpProfile(centres, peak, base=base, width=width), omega=o * abs(omega), gain=gain)
