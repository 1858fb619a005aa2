"""Configurations of two AGVs on the Y-graph in intrinsic coordinates.

A configuration (x, y) is given by four arrays ``ix, a, iy, b``: the edge
index of x (1, 2, 3; 0 when x is at the central vertex v0), its distance
``a = |x|`` from v0, and the same for y (MATH.md section 0). Every function
broadcasts over arrays.

The unfinned part D = {iota(x) != iota(y)} is made of six cells D_ij, coded
0..5 in the counterclockwise order of the disc sectors of the homeomorphism F
(MATH.md section 1.1). The six fins {iota(x) = iota(y) = i} are coded
``6 + 2 (i - 1) + s`` with ``s = 0`` where |x| < |y| and ``s = 1`` where
|y| < |x|.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

#: Distances below this are snapped to the vertex v0 (index undefined).
VERTEX_TOL = 1e-12

#: The cells of D in disc-sector order n = 0..5: (iota(x), iota(y), sigma).
SECTOR_CELLS = ((1, 2, +1), (3, 2, -1), (3, 1, +1), (2, 1, -1), (2, 3, +1), (1, 3, -1))

#: Names of the twelve cell codes.
CELL_NAMES = ("D12", "D32", "D31", "D21", "D23", "D13",
              "fin1", "fin1", "fin2", "fin2", "fin3", "fin3")

#: Sector n of the cell D_ij, indexed [i, j] (-1 off the cells: i == j or an index 0); read-only.
SECTOR_OF = np.full((4, 4), -1, dtype=np.int64)
#: Orientation sigma of the cell D_ij, indexed [i, j] (0 off the cells); read-only.
SIGMA_OF = np.zeros((4, 4), dtype=np.int64)
for _n, (_i, _j, _s) in enumerate(SECTOR_CELLS):
    SECTOR_OF[_i, _j] = _n
    SIGMA_OF[_i, _j] = _s
SECTOR_OF.setflags(write=False)
SIGMA_OF.setflags(write=False)


def red(k: ArrayLike) -> np.ndarray:
    """Reduce an integer (array) to the edge indices {1, 2, 3}: ((k - 1) mod 3) + 1."""
    return (np.asarray(k) - 1) % 3 + 1


_NEXT = np.array([0, 2, 3, 1], dtype=np.int64)
_PREV = np.array([0, 3, 1, 2], dtype=np.int64)


def next_edge(i: ArrayLike) -> np.ndarray:
    """red(i + 1) for edge indices i in {1, 2, 3} (0 stays 0)."""
    return _NEXT[np.asarray(i, dtype=np.int64)]


def prev_edge(i: ArrayLike) -> np.ndarray:
    """red(i - 1) for edge indices i in {1, 2, 3} (0 stays 0)."""
    return _PREV[np.asarray(i, dtype=np.int64)]


def third(i: ArrayLike, j: ArrayLike) -> np.ndarray:
    """The third edge index, 6 - i - j."""
    return 6 - np.asarray(i) - np.asarray(j)


def normalize(ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike,
              tol: float = VERTEX_TOL) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Snap AGVs within ``tol`` of v0 to the vertex (index 0) and return int/float arrays.

    Parameters
    ----------
    ix, iy : array_like of int
        Edge indices in {0, 1, 2, 3}.
    a, b : array_like of float
        Distances from v0, in [0, 1].
    tol : float
        Snapping tolerance.

    Returns
    -------
    ix, a, iy, b : ndarray
        Broadcast arrays with ``ix = 0`` exactly where ``a = 0``.
    """
    ix, a, iy, b = (np.asarray(ix, dtype=np.int64), np.asarray(a, dtype=float),
                    np.asarray(iy, dtype=np.int64), np.asarray(b, dtype=float))
    if not ix.shape == a.shape == iy.shape == b.shape:  # (the simulator's calls: one shape, no copy)
        ix, a, iy, b = np.broadcast_arrays(ix, a, iy, b)
    a = np.where(a < tol, 0.0, a)
    b = np.where(b < tol, 0.0, b)
    ix = np.where(a == 0.0, 0, ix)
    iy = np.where(b == 0.0, 0, iy)
    return ix, a, iy, b


def is_fin(ix: ArrayLike, iy: ArrayLike) -> np.ndarray:
    """True where both AGVs are on the interior of one edge (a fin).

    Parameters
    ----------
    ix, iy : array_like of int
        Edge indices (0 at v0).

    Returns
    -------
    ndarray of bool
    """
    ix = np.asarray(ix)
    return (ix == np.asarray(iy)) & (ix != 0)


def is_collision(ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike,
                 tol: float = VERTEX_TOL) -> np.ndarray:
    """True where the two AGVs occupy the same point (the diagonal Delta).

    Parameters
    ----------
    ix, a, iy, b : array_like
        Configurations.
    tol : float
        Distances below ``tol`` count as v0; equal distances within ``tol`` on one edge collide.

    Returns
    -------
    ndarray of bool
    """
    ix, a, iy, b = normalize(ix, a, iy, b, tol)
    return ((ix == 0) & (iy == 0)) | (is_fin(ix, iy) & (np.abs(a - b) <= tol))


def separation(ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, *,
               normalized: bool = False) -> np.ndarray:
    """Along-graph distance between the AGVs.

    Parameters
    ----------
    ix, a, iy, b : array_like
        Configurations.
    normalized : bool
        The configurations are already :func:`normalize`-d arrays of one shape (a live
        controller's, normalized once per step): not normalized again.

    Returns
    -------
    ndarray
        | |x| - |y| | where both are on one edge (a fin), |x| + |y| otherwise.
    """
    if not normalized:
        ix, a, iy, b = normalize(ix, a, iy, b)
    return np.where(is_fin(ix, iy), np.abs(a - b), a + b)


def sigma(ix: ArrayLike, iy: ArrayLike) -> np.ndarray:
    """Orientation of the cell: +1 where iota(y) = iota(x) + 1, -1 where iota(x) = iota(y) + 1.

    Zero on fins and where an AGV is at v0 (the cell is then decided by the
    direction of motion).
    """
    ix = np.asarray(ix)
    iy = np.asarray(iy)
    on_edges = (ix != 0) & (iy != 0) & (ix != iy)
    return np.where(on_edges & (iy == next_edge(ix)), 1, np.where(on_edges, -1, 0))


def classify(ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, *,
             normalized: bool = False) -> np.ndarray:
    """Cell code of each configuration (see the module docstring).

    Parameters
    ----------
    ix, a, iy, b : array_like
        Configurations.
    normalized : bool
        Already :func:`normalize`-d arrays of one shape: not normalized again.

    Returns
    -------
    ndarray of int
        0..5 for the cells D12, D32, D31, D21, D23, D13; 6..11 for the fins; -1 for
        the collision. A configuration on a branch line (one AGV at v0) belongs to two
        cells; it is reported in the one counterclockwise of the line (the cell the
        circulating flow enters).
    """
    if not normalized:
        ix, a, iy, b = normalize(ix, a, iy, b)
    code = np.full(ix.shape, -1, dtype=np.int64)
    fin = is_fin(ix, iy)
    code = np.where(fin, 6 + 2 * (ix - 1) + (a > b), code)
    cell = (~fin) & (ix != 0) & (iy != 0)
    code = np.where(cell, SECTOR_OF[ix, iy], code)
    # x at v0, y on e_j: the counterclockwise cell is D_{j+1, j}; y at v0, x on e_i: D_{i, i+1}.
    xv = (ix == 0) & (iy != 0)
    code = np.where(xv, SECTOR_OF[red(iy + 1), np.where(xv, iy, 1)], code)
    yv = (iy == 0) & (ix != 0)
    code = np.where(yv, SECTOR_OF[np.where(yv, ix, 1), red(ix + 1)], code)
    return code


def cell_name(code: int) -> str:
    """Human name of a cell code: ``"D12"`` .. ``"D13"``, ``"fin1"`` .. ``"fin3"``, or ``"collision"``."""
    code = int(code)
    return CELL_NAMES[code] if 0 <= code < 12 else "collision"


def fin_order(code: int) -> str | None:
    """For a fin code, which AGV is nearer v0: ``"|x|<|y|"`` or ``"|y|<|x|"``; None for cells."""
    code = int(code)
    if code < 6:
        return None
    return "|x|<|y|" if (code - 6) % 2 == 0 else "|y|<|x|"


def parse_position(text: str) -> tuple[int, float]:
    """Parse ``"e2:0.4"`` (edge e2, distance 0.4 from v0) or ``"v0"`` into (index, distance).

    The text is split by the one ``EDGE:DIST`` reader, `agv_graph_control.graph.read_edge_dist`
    (as `GuidePathGraph.parse_position` does); here the edge must be e1, e2 or e3 and the
    distance in [0, 1]. Case is ignored.

    Raises
    ------
    ValueError
        With a message saying what is wrong and what is expected.
    """
    from agv_graph_control.graph import read_edge_dist

    s = str(text).strip().lower()
    if s == "v0":
        return 0, 0.0
    if ":" not in s:
        raise ValueError(f"position {text!r}: expected EDGE:DIST such as 'e1:0.5' (EDGE is e1, e2 or e3) "
                         "or 'v0' for the central vertex")
    try:
        edge, d = read_edge_dist(s, example="e1:0.5")
    except ValueError as exc:
        raise ValueError(f"position {text!r}: {exc}") from None
    if edge not in ("e1", "e2", "e3"):
        raise ValueError(f"position {text!r}: unknown edge {edge!r}; the Y-graph has edges e1, e2, e3")
    if not np.isfinite(d) or d < 0.0 or d > 1.0:
        raise ValueError(f"position {text!r}: distance {d} is outside [0, 1] (0 is v0, 1 is the dock v{edge[1]})")
    if d == 0.0:
        return 0, 0.0
    return int(edge[1]), d


#: What `split_pair` accepts.
PAIR_USAGE = "expected 'x=EDGE:DIST,y=EDGE:DIST' (EDGE is e1, e2 or e3, or write v0), e.g. 'x=e1:0.6,y=e3:0.3'"


def split_pair(text: str, what: str = "goal") -> tuple[str, str]:
    """The position texts of x and y in ``"x=EDGE:DIST,y=EDGE:DIST"``, for `parse_position`.

    Commas, semicolons or spaces between the parts, in any order; or two bare positions
    ``"e1:0.6 e3:0.3"`` (x first). The one parser of a pair: navigation goals, plot starts.

    Raises
    ------
    ValueError
        ``"{what} {text!r}: ..."`` with what is expected.
    """
    items = [t for t in str(text).replace(",", " ").replace(";", " ").split() if t]
    if len(items) == 2 and all("=" not in t for t in items):
        return items[0], items[1]
    parts = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip().lower()
        if not sep or key not in ("x", "y") or key in parts:
            raise ValueError(f"{what} {text!r}: {PAIR_USAGE}")
        parts[key] = value.strip()
    if set(parts) != {"x", "y"}:
        raise ValueError(f"{what} {text!r}: both x and y are needed; {PAIR_USAGE}")
    return parts["x"], parts["y"]


def format_position(index: int, dist: float) -> str:
    """Inverse of :func:`parse_position`."""
    return "v0" if int(index) == 0 or dist == 0.0 else f"e{int(index)}:{float(dist):.6g}"
