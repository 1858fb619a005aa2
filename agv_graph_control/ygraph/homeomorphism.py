"""The homeomorphism F from the punctured unit disc onto D, its inverse and the parity.

MATH.md section 1. F is implemented from the sector model of section 1.1
(which equals the paper's eq_Homeo to 2.4e-15 and avoids the poles of tan and
cot); :func:`F_paper` is the paper's eq_Homeo with the conventions MATH.md
requires, kept for cross-checking.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .configuration import SECTOR_CELLS, VERTEX_TOL, normalize, red, sigma

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

TWO_PI = 2.0 * np.pi
_CELL_X = np.array([c[0] for c in SECTOR_CELLS])
_CELL_Y = np.array([c[1] for c in SECTOR_CELLS])
_CELL_SIGMA = np.array([c[2] for c in SECTOR_CELLS])


def parity(theta: ArrayLike) -> np.ndarray:
    """The parity function P(theta) = (-1)^(floor(3 theta/pi) + floor(6 theta/pi)).

    P = +1 exactly where |y| <= |x|.
    """
    t = np.mod(np.asarray(theta, dtype=float), TWO_PI)
    k = np.floor(3.0 * t / np.pi) + np.floor(6.0 * t / np.pi)
    return np.where(np.mod(k, 2) == 0, 1, -1)


def F(r: ArrayLike, theta: ArrayLike,
      tol: float = VERTEX_TOL) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Map disc coordinates (r, theta) to configurations (ix, a, iy, b) in D.

    Parameters
    ----------
    r : array_like
        Radius in (0, 1].
    theta : array_like
        Angle (any real; taken mod 2 pi).
    tol : float
        Distances below ``tol`` are snapped to v0 (index 0).

    Returns
    -------
    ix, a, iy, b : ndarray
    """
    r, theta = np.broadcast_arrays(np.asarray(r, dtype=float), np.asarray(theta, dtype=float))
    t = np.mod(theta, TWO_PI)
    n = np.minimum(np.floor(3.0 * t / np.pi).astype(np.int64), 5)
    s = _CELL_SIGMA[n]
    u = 1.5 * (t - n * np.pi / 3.0)  # in [0, pi/2]
    phi = np.where(s > 0, u, np.pi / 2.0 - u)  # local square angle atan2(|y|, |x|)
    below = phi <= np.pi / 4.0
    a = np.where(below, r, r / np.tan(np.where(below, np.pi / 4, phi)))
    b = np.where(below, r * np.tan(np.where(below, phi, np.pi / 4)), r)
    a = np.where(below, a, np.where(phi >= np.pi / 2, 0.0, a))
    return normalize(_CELL_X[n], a, _CELL_Y[n], b, tol)


def F_paper(r: ArrayLike, theta: ArrayLike,
            tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The paper's eq_Homeo, with the index reduction and v0 snapping MATH.md 1.2 requires."""
    r, theta = np.broadcast_arrays(np.asarray(r, dtype=float), np.asarray(theta, dtype=float))
    t = np.mod(theta, TWO_PI)
    P = parity(t)
    h = 1.5 * t
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(P > 0, r, r * np.abs(1.0 / np.tan(h)))
        b = np.where(P > 0, r * np.abs(np.tan(h)), r)
    ix = red(np.floor(-3.0 * (t - np.pi) / TWO_PI).astype(np.int64))
    iy = red(np.floor(-3.0 * t / TWO_PI).astype(np.int64))
    return normalize(ix, a, iy, b, tol)


def F_inverse(ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, *,
              normalized: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Map configurations in D to disc coordinates (r, theta), theta in [0, 2 pi).

    Uses atan2 (so |x| = 0 is allowed) and ignores the stored index of an AGV
    at v0. Fins and the collision give NaN. With ``normalized`` the configurations are
    already normalized arrays of one shape (`normalize` is not applied again).

    Returns
    -------
    r, theta : ndarray
    """
    if not normalized:
        ix, a, iy, b = normalize(ix, a, iy, b)
    phi = np.arctan2(b, a)
    ccw = (ix == 0) | ((iy != 0) & (iy == red(ix + 1)))  # iota(y) = iota(x) + 1 or x = v0
    cw = (iy == 0) | ((ix != 0) & (ix == red(iy + 1)))   # iota(x) = iota(y) + 1 or y = v0
    theta = np.where(ccw, (2.0 / 3.0) * phi - (TWO_PI / 3.0) * (iy + 1),
                     -(2.0 / 3.0) * phi - (TWO_PI / 3.0) * (ix - 1))
    theta = np.mod(theta, TWO_PI)
    theta = np.where(theta >= TWO_PI, 0.0, theta)
    r = np.maximum(a, b)
    valid = (ccw | cw) & ~((ix == 0) & (iy == 0))
    return np.where(valid, r, np.nan), np.where(valid, theta, np.nan)


def cell_sigma(ix: ArrayLike, iy: ArrayLike) -> np.ndarray:
    """Orientation sigma of the cell (re-exported for the push-forward)."""
    return sigma(ix, iy)
