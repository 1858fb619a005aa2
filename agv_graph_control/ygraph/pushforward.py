"""Push-forward of a disc vector field (rdot, thetadot) through F into intrinsic velocities.

The corrected formula of MATH.md section 3 (the paper's eq_Pushforward and
eq_Pushforward2 are wrong, E5 and E6). With r = max(|x|, |y|) and sigma the
orientation of the cell:

* |y| <= |x|: d|x|/dt = rdot, d|y|/dt = rdot |y|/|x| + (3/2) sigma thetadot (|x|^2 + |y|^2)/|x|
* |x| <= |y|: d|y|/dt = rdot, d|x|/dt = rdot |x|/|y| - (3/2) sigma thetadot (|x|^2 + |y|^2)/|y|

At a branch line the AGV at v0 leaves into the cell on the sgn(thetadot) side,
at speed (3/2)|thetadot| r, so the semiflow lemma holds.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .configuration import next_edge, normalize, prev_edge, sigma

if TYPE_CHECKING:
    from numpy.typing import ArrayLike


def push_forward(ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, rdot: ArrayLike, thetadot: ArrayLike,
                 side: ArrayLike | None = None,
                 normalized: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Intrinsic velocities of a disc field at configurations in D.

    Parameters
    ----------
    ix, a, iy, b : array_like
        Configurations (unfinned).
    rdot, thetadot : array_like
        The disc field at F^-1 of the configurations.
    side : array_like of int, optional
        +1 to use the |y| <= |x| formula, -1 for the |x| <= |y| one (so that an
        integrator can hold one smooth piece across |x| = |y|); by default the
        side the configuration is on.
    normalized : bool
        The indices are authoritative as given (an integrator's Runge-Kutta
        stages may have distances slightly outside [0, 1]); skip snapping.

    Returns
    -------
    da, db : ndarray
        d|x|/dt and d|y|/dt (positive = away from v0).
    exit_x, exit_y : ndarray of int
        For an AGV at v0 that moves off the vertex, the edge it leaves on; 0 otherwise.
    """
    if normalized:
        ix, a, iy, b = np.broadcast_arrays(np.asarray(ix), np.asarray(a, float), np.asarray(iy), np.asarray(b, float))
    else:
        ix, a, iy, b = normalize(ix, a, iy, b)
    rdot, thetadot = np.broadcast_to(np.asarray(rdot, float), a.shape), np.broadcast_to(np.asarray(thetadot, float), a.shape)
    if side is None:
        side = np.where(b <= a, 1, -1)
    side = np.broadcast_to(np.asarray(side), a.shape)
    s = sigma(ix, iy)
    # At a branch line sigma is that of the cell entered: for x = v0 with y on e_j
    # the cell on the ccw side is D_{j+1, j} (sigma = -1), on the cw side D_{j-1, j}
    # (sigma = +1); for y = v0 with x on e_i, ccw is D_{i, i+1} (+1), cw D_{i, i-1} (-1).
    ccw = thetadot > 0
    s = np.where(ix == 0, np.where(ccw, -1, 1), s)
    s = np.where(iy == 0, np.where(ccw, 1, -1), s)
    q = a * a + b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        db_p = rdot * np.where(a != 0, b / a, 0.0) + 1.5 * s * thetadot * np.where(a != 0, q / a, 0.0)
        da_m = rdot * np.where(b != 0, a / b, 0.0) - 1.5 * s * thetadot * np.where(b != 0, q / b, 0.0)
    plus = side > 0
    da = np.where(plus, rdot, da_m)
    db = np.where(plus, db_p, rdot)
    exit_x = np.where((ix == 0) & (da > 0), np.where(ccw, next_edge(iy), prev_edge(iy)), 0)
    exit_y = np.where((iy == 0) & (db > 0), np.where(ccw, next_edge(ix), prev_edge(ix)), 0)
    return da, db, exit_x, exit_y


def pull_back(ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, da: ArrayLike,
              db: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Disc velocities of intrinsic velocities on D (the inverse of :func:`push_forward`).

    Parameters
    ----------
    ix, a, iy, b : array_like
        Configurations with both AGVs off v0 and on different edges.
    da, db : array_like
        d|x|/dt and d|y|/dt.

    Returns
    -------
    rdot, thetadot : ndarray
        On |x| = |y| either side's formula gives the same value for a field that
        crosses the line (its normal component is continuous, MATH.md section 3).
    """
    ix, a, iy, b = normalize(ix, a, iy, b)
    s = sigma(ix, iy)
    q = a * a + b * b
    plus = b <= a
    rdot = np.where(plus, da, db)
    with np.errstate(divide="ignore", invalid="ignore"):
        th_p = (db - rdot * b / a) * a / (1.5 * s * q)
        th_m = -(da - rdot * a / b) * b / (1.5 * s * q)
    return rdot, np.where(plus, th_p, th_m)
