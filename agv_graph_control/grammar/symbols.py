"""The twelve docking symbols of the grammar and their docking zones (MATH.md section 2).

Symbol number k sits at disc angle k pi/6 on the boundary circle r = 1.
Double-dock symbols (odd k) are points (the corner |x| = |y| = 1 of a cell);
single-dock symbols (even k) are open arcs ((k-1) pi/6, (k+1) pi/6) whose
centre lies on a branch line (the other AGV at v0).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from agv_graph_control.ygraph.configuration import normalize

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

#: The twelve symbols in the cyclic (figure) order: index k is at angle k pi/6.
SYMBOLS = ("(x1)", "(x1y2)", "(y2)", "(x3y2)", "(x3)", "(x3y1)",
           "(y1)", "(x2y1)", "(x2)", "(x2y3)", "(y3)", "(x1y3)")

#: Default docking tolerance, in edge lengths: docked at v_i when |p| >= 1 - tol.
DOCK_TOL = 1e-3

# _TABLE[dx, dy]: symbol for x docked at v_dx (0 = not docked), y at v_dy.
_TABLE = np.full((4, 4), -1, dtype=np.int64)
for _k, _s in enumerate(SYMBOLS):
    _body = _s[1:-1]
    _dx = int(_body[_body.index("x") + 1]) if "x" in _body else 0
    _dy = int(_body[_body.index("y") + 1]) if "y" in _body else 0
    _TABLE[_dx, _dy] = _k


def symbol_index(name: str) -> int:
    """Index k of a symbol written like ``"(x1y2)"``, ``"x1y2"`` or ``"(y3)"``.

    Raises
    ------
    ValueError
        If the name is not one of the twelve symbols.
    """
    s = str(name).strip().replace(" ", "")
    if not s.startswith("("):
        s = f"({s})"
    if s in SYMBOLS:
        return SYMBOLS.index(s)
    raise ValueError(f"unknown docking symbol {name!r}; the twelve symbols are {' '.join(SYMBOLS)} "
                     "(x i: AGV x docked at v_i; x i y j with i != j: both docked)")


def symbol_angle(k: ArrayLike) -> np.ndarray:
    """Disc angle k pi/6 of symbol k (the centre of its docking zone)."""
    return np.asarray(k) * np.pi / 6.0


def symbol_docks(k: int) -> tuple[int, int]:
    """(vertex of x, vertex of y) docked by symbol k, 0 for "not docked"."""
    dx, dy = np.argwhere(_TABLE == int(k))[0]
    return int(dx), int(dy)


def docked_symbol(ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike,
                  tol: float = DOCK_TOL, *, normalized: bool = False) -> np.ndarray:
    """The symbol docked at each configuration.

    Parameters
    ----------
    ix, a, iy, b : array_like
        Configurations.
    tol : float
        An AGV is docked at v_i when it is on e_i at distance >= 1 - tol from v0; of two AGVs
        that are both that close to one v_i (in its fin), the outer one.
    normalized : bool
        The configurations are already normalized arrays of one shape (a live controller's,
        normalized once per step): `normalize` is not applied again.

    Returns
    -------
    ndarray of int
        Symbol index k (at disc angle k pi/6), -1 where no AGV is docked.
    """
    if not normalized:
        ix, a, iy, b = normalize(ix, a, iy, b)
    dx = np.where(a >= 1.0 - tol, ix, 0)
    dy = np.where(b >= 1.0 - tol, iy, 0)
    both = (dx == dy) & (dx != 0)  # no symbol docks both at one vertex
    dx, dy = np.where(both & (a < b), 0, dx), np.where(both & (a >= b), 0, dy)
    return _TABLE[dx, dy]

