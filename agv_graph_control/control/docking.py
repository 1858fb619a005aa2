"""Docking events from sampled configurations (pure numpy, no rclpy).

The supervisor sees the configuration only at its samples. A single-dock
symbol (x i) or (y j) lasts a time of order 1, but a double dock (x i y j) is a
point of the boundary: on the limit cycle the corner |x| = |y| >= 1 - tol is
passed in a time of about 2 tol, shorter than a control period. So between two
samples in the same cell D_ij the detector also checks whether the straight
segment joining them meets the docking corner [1 - tol, 1]^2, and reports
(x i y j) at the time the segment enters it (flagged ``inferred``).

With ``monotone_radius`` (true for the circulating flow, along which
r = max(|x|, |y|) never decreases on D), a pass between two samples of one cell
from "x docked at v_i" straight to "y docked at v_j" is also a double dock: the
path crosses |x| = |y| at a value >= the smaller sampled r >= 1 - tol. It is
reported at the interpolated crossing of |x| = |y|.
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

from agv_graph_control.grammar.symbols import DOCK_TOL, SYMBOLS, docked_symbol


class DockingEvent(NamedTuple):
    """A grammar symbol entered at time ``t``."""

    t: float
    index: int
    inferred: bool

    @property
    def symbol(self) -> str:
        return SYMBOLS[self.index]


def segment_enters_box(p0, p1, lo: float, hi: float = 1.0) -> float | None:
    """Parameter s in [0, 1] where the segment p0 -> p1 first meets the square [lo, hi]^2.

    None when it does not meet it (Liang-Barsky clipping).
    """
    s_in, s_out = 0.0, 1.0
    for k in range(2):
        d = p1[k] - p0[k]
        for edge, sign in ((lo, -1.0), (hi, 1.0)):
            # Inside the half-plane sign * (p - edge) <= 0.
            q = sign * (edge - p0[k])
            pd = sign * d
            if pd == 0.0:
                if q < 0.0:
                    return None
                continue
            s = q / pd
            if pd < 0.0:
                s_in = max(s_in, s)
            else:
                s_out = min(s_out, s)
    return s_in if s_in <= s_out else None


@lru_cache(maxsize=None)
def _cell_symbols(ix: int, iy: int) -> tuple[int, int, int]:
    """(x i y j, x i alone, y j alone) for the cell D_ij."""
    # (normalized by construction: both AGVs on edges, away from v0)
    return (int(docked_symbol(ix, 1.0, iy, 1.0, normalized=True)), int(docked_symbol(ix, 1.0, iy, 0.5, normalized=True)),
            int(docked_symbol(ix, 0.5, iy, 1.0, normalized=True)))


class DockingDetector:
    """Turns a stream of configurations (t, ix, a, iy, b) into docking events.

    Parameters
    ----------
    tol : float
        Docking tolerance: an AGV is docked at v_i when on e_i at distance >= 1 - tol.
    monotone_radius : bool
        The field never decreases r = max(|x|, |y|) on D (see the module docstring).
    min_hold : float
        A single-dock symbol is reported (with its entry time) only once it has been
        held this long; shorter visits are transients of sampled control, such as one
        AGV of a pair reaching a double dock a sample before the other. Double docks
        always count (unless ``hold_doubles``). Whatever min_hold, a symbol equal to the last
        one reported is not reported again (a word never repeats a letter).
    hold_doubles : bool
        Double docks too must be held ``min_hold`` (observed, not inferred between samples). For
        controllers that hold every letter for a dwell (modes ``pattern`` and ``blocking_zones``):
        there a double dock seen for less is a corner the pair passes, one AGV leaving its dock
        while the other reaches its own, seen both docked because the two vehicles' reactions
        differ (docs/ros.md, "Corner swaps of the time-tuned lap").
    """

    def __init__(self, tol: float = DOCK_TOL, monotone_radius: bool = False, min_hold: float = 0.0,
                 hold_doubles: bool = False):
        self.tol = float(tol)
        self.monotone_radius = bool(monotone_radius)
        self.min_hold = float(min_hold)
        self.hold_doubles = bool(hold_doubles) and self.min_hold > 0.0
        self.reset()

    def reset(self) -> None:
        """Forget the previous sample and the last symbol reported."""
        self._prev = None
        self.last = -1
        self.reported = -1
        self._pending = None

    def _report(self, events, ev: DockingEvent) -> None:
        # A word never repeats a letter: re-entering the symbol reported last (an AGV that
        # backs out of its dock and comes back) is the same docking state, not a new letter.
        if ev.index != self.reported:
            events.append(ev)
            self.reported = ev.index

    def update(self, t: float, ix: int, a: float, iy: int, b: float, *,
               normalized: bool = False) -> list[DockingEvent]:
        """Feed one sample; return the symbols entered since the previous one, in order.

        ``normalized``: the sample is already normalized (a live controller's, once per step).
        """
        events = []
        k = int(docked_symbol(ix, a, iy, b, self.tol, normalized=normalized))
        prev = self._prev
        if prev is not None:
            t0, ix0, a0, iy0, b0, k0 = prev
            same_cell = ix == ix0 and iy == iy0 and ix != 0 and iy != 0 and ix != iy
            double, x_only, y_only = _cell_symbols(ix, iy) if same_cell else (-1, -1, -1)
            if same_cell and k != double and k0 != double and not self.hold_doubles:
                s = segment_enters_box((a0, b0), (a, b), 1.0 - self.tol)
                if s is None and self.monotone_radius and {k0, k} == {x_only, y_only}:
                    d0, d1 = a0 - b0, a - b
                    s = d0 / (d0 - d1) if d0 != d1 else 0.5
                if s is not None:
                    self._pending = None
                    self._report(events, DockingEvent(t0 + s * (t - t0), double, True))
                    self.last = double
        pending = self._pending
        if pending is not None:
            if k != pending.index:  # left before min_hold: a transient, not a docking
                self._pending = None
            elif t - pending.t >= self.min_hold:
                self._pending = None
                self._report(events, pending)
        if k == -1:
            self.last = -1
        elif k != self.last:
            self.last = k
            ev = DockingEvent(t, k, False)
            # Single docks must last min_hold; double docks are points of the boundary and
            # may be seen for one sample only.
            if (k % 2 == 1 and not self.hold_doubles) or self.min_hold <= 0.0:
                self._report(events, ev)
            else:
                self._pending = ev
        self._prev = (t, ix, a, iy, b, k)
        return events
