"""Gap angles of a word, the discrete cost W_d and the W_d-optimal winding number (MATH.md section 7).

Angles are integers in units of pi/6 (symbol k sits at k pi/6). The docking zone
of a double-dock symbol (odd k) is the point k; that of a single-dock symbol
(even k) is the open arc (k - 1, k + 1), whose centre lies on a branch line.

For consecutive letters w_j, w_{j+1} (in the word's own orientation) the
*supremal gap* G_j is the angle, in that orientation, from the trailing end of
zone(w_j) to the leading end of zone(w_{j+1}), in (0, 12]. With G = max_j G_j:

* min W_d over winding 0 cycles = 12 - G (an even number),
* min W_d over winding +-1 cycles = 6,
* the W_d-optimal winding is 0 if G > 6, either if G = 6, +-1 if G < 6.

The paper's proposition applied to zone-centre angles (``centre_gaps``) mispredicts
183 words (MATH.md E13); it is kept only to explain the difference.
"""

from __future__ import annotations

import math
from typing import NamedTuple, TYPE_CHECKING

from .words import orientation as word_orientation

if TYPE_CHECKING:
    from typing import Sequence

#: Units of the integer angles below, in radians.
UNIT = math.pi / 6.0

#: W_d of every winding +-1 cycle that is star-shaped about the origin (meets each branch ray once).
WD_WINDING_ONE = 6

#: Winding the controller uses when both windings have the same W_d.
TIE_WINDING = 1


def zone_ends(k: int) -> tuple[int, int]:
    """Clockwise and counterclockwise ends of the docking zone of symbol k, in units of pi/6."""
    k = int(k)
    return (k, k) if k % 2 else (k - 1, k + 1)


def _ccw_gap(start: int, end: int) -> int:
    """Counterclockwise angle from ``start`` to ``end`` in (0, 12]."""
    g = (end - start) % 12
    return 12 if g == 0 else g


def supremal_gaps(letters: Sequence[int], orientation: int | None = None) -> tuple[int, ...]:
    """Supremal gaps G_j from letter j to letter j+1 (cyclically), in units of pi/6.

    Parameters
    ----------
    letters : sequence of int
        Symbol indices in time order.
    orientation : int, optional
        +1 if the word runs counterclockwise, -1 clockwise; by default that of the word
        (+1 for two letters).

    Returns
    -------
    tuple of int
        One gap per letter, each in (0, 12].
    """
    letters = tuple(int(k) for k in letters)
    if orientation is None:
        orientation = word_orientation(letters) or 1
    n = len(letters)
    gaps = []
    for j in range(n):
        cur, nxt = letters[j], letters[(j + 1) % n]
        if orientation > 0:
            gaps.append(_ccw_gap(zone_ends(cur)[0], zone_ends(nxt)[1]))
        else:  # the clockwise angle from the ccw end of cur to the cw end of nxt
            gaps.append(_ccw_gap(zone_ends(nxt)[0], zone_ends(cur)[1]))
    return tuple(gaps)


def centre_gaps(letters: Sequence[int], orientation: int | None = None) -> tuple[int, ...]:
    """The paper's gap angles with zone-centre representatives, in units of pi/6 (for comparison)."""
    letters = tuple(int(k) for k in letters)
    if orientation is None:
        orientation = word_orientation(letters) or 1
    n = len(letters)
    return tuple(_ccw_gap(letters[j], letters[(j + 1) % n]) if orientation > 0
                 else _ccw_gap(letters[(j + 1) % n], letters[j]) for j in range(n))


class GapAnalysis(NamedTuple):
    """Gap angles and W_d of a word.

    Attributes
    ----------
    gaps : tuple of int
        Supremal gaps G_j in units of pi/6 (gap j runs from letter j to letter j+1).
    largest : int
        G = max_j G_j (units of pi/6).
    j_star : int
        Index of the first largest gap: the arc a winding 0 cycle routes the other way.
    wd_winding0 : int
        Least W_d of a winding 0 cycle, 12 - G.
    wd_winding1 : int
        Least W_d of a winding +-1 cycle (6).
    winding : int
        The W_d-optimal winding, 0 or 1 (``TIE_WINDING`` for a tie).
    tie : bool
        True if both windings have the same W_d.
    orientation : int
        +1 counterclockwise, -1 clockwise; a winding 1 cycle turns this way.
    """

    gaps: tuple
    largest: int
    j_star: int
    wd_winding0: int
    wd_winding1: int
    winding: int
    tie: bool
    orientation: int

    @property
    def signed_winding(self) -> int:
        """The winding number with its sign: 0, +1 (counterclockwise) or -1 (clockwise)."""
        return self.winding * self.orientation


def analyze_gaps(letters: Sequence[int], orientation: int | None = None) -> GapAnalysis:
    """Supremal gaps, W_d for both windings and the W_d-optimal winding of a monotone word."""
    letters = tuple(int(k) for k in letters)
    if orientation is None:
        orientation = word_orientation(letters) or 1
    gaps = supremal_gaps(letters, orientation)
    largest = max(gaps)
    j_star = gaps.index(largest)
    wd0 = 12 - largest
    if wd0 < WD_WINDING_ONE:
        winding, tie = 0, False
    elif wd0 == WD_WINDING_ONE:
        winding, tie = TIE_WINDING, True
    else:
        winding, tie = 1, False
    return GapAnalysis(gaps, largest, j_star, wd0, WD_WINDING_ONE, winding, tie, int(orientation))
