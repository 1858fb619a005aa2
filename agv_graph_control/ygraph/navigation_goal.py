"""Goals of the Y-graph navigation function: a validated goal pair and the distance to it.

`validate_goal` / `parse_goal` check a goal pair (refusing collisions, goals at v0 or at the
end of an edge, and goals closer than the separation the system keeps) and return a
`NavigationGoal` with its disc point; `goal_distance` and `arrived` measure the product
distance to it. The navigation function itself is `ygraph.navigation_function`, the field
`ygraph.navigation.NavigationField` (which re-exports all of these names).
"""

from __future__ import annotations

import math
from typing import NamedTuple, TYPE_CHECKING

import numpy as np

from agv_graph_control.ygraph.configuration import VERTEX_TOL, normalize, parse_position, separation, split_pair
from agv_graph_control.ygraph.homeomorphism import F_inverse

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

#: Default arrival tolerance: product distance (max of the two along-graph distances).
ARRIVAL_TOL = 1e-3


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
        raise ValueError(f"{text} is a collision (both AGVs at the same point); give two "
                         f"different points, e.g. x=e{ix}:{min(a + 0.2, 0.9):.10g},y=e{iy}:"
                         f"{max(a - 0.2, 0.1):.10g} on this edge or x=e1:0.6,y=e3:0.3")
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
    sep = float(separation(ix, a, iy, b))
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


def goal_distance(ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, goal: NavigationGoal, *,
                  normalized: bool = False) -> np.ndarray:
    """Product distance to the goal: the larger of the two along-graph distances.

    An AGV on the goal's edge is ``| |p| - |p_g| |`` away, otherwise ``|p| + |p_g|``.
    ``normalized``: the configurations are already normalized arrays (not normalized again).
    """
    if not normalized:
        ix, a, iy, b = normalize(ix, a, iy, b)
    dx = np.where(ix == goal.ix, np.abs(a - goal.a), a + goal.a)
    dy = np.where(iy == goal.iy, np.abs(b - goal.b), b + goal.b)
    return np.maximum(dx, dy)


def arrived(ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, goal: NavigationGoal,
            tol: float = ARRIVAL_TOL) -> np.ndarray:
    """True where the configuration is within product distance ``tol`` of the goal."""
    return goal_distance(ix, a, iy, b, goal) <= tol
