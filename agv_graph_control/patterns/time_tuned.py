"""Time-tuned pattern fields: a word's time-optimal lap as an attracting, phase-locked cycle.

The reference lap gamma is one optimal lap of the bound T*(word)
(:func:`agv_graph_control.plan.time_optimal.optimal_schedule` on a grid of
``n`` steps per edge): a closed, piecewise linear motion of the pair, each AGV
at speed 0 or 1, at least delta apart, touching exactly the word's docking zones
in order and staying in each for at least tau. It is cut into *segments* on which
each AGV moves on one edge (its *frame*) at a constant signed speed v in
{-1, 0, 1}; a segment where both stand still is a *pause* (a dwell hold).

Near gamma the field is the phase-locked flow

    q' = (1 - eps) v_j + k (gamma_j(u(q)) - q),   each AGV's speed capped at 1,

on segment j, where u(q) is the segment parameter read off the moving AGVs'
positions (so the flow is autonomous on a moving segment) and a pause is timed
by the latched mode. Where both AGVs move, u is the parameter of the one behind
(the *lagger*): the phase slides with a late AGV, which keeps full speed, and the
AGV ahead waits for it (speed (1 - eps - k Delta / 2 - k_w (Delta - Delta_w)^+)^+ along
its segment, Delta the lead of its parameter; no reversal; a segment ends when the mean of the
two parameters reaches its length), so a delay costs its own length and is
absorbed on the lap, not handed to the chords. On gamma the correction vanishes, so the cycle is traced
at (1 - eps) of full speed: its period is T_n / (1 - eps) plus at most one
integration step (or control tick) per pause, where T_n is the grid lap
(T* for words whose bound is attained on the grid). The segment ends are
switching surfaces (:meth:`TimeTunedField.guard`), located exactly by the
integrator.

Away from gamma the field is the chord controller of the word
(:class:`~agv_graph_control.patterns.chords.ChordController`), which realizes the word
safely from anywhere, slowed where needed so that neither AGV exceeds speed 1 (both
speeds scaled by one factor: the same orbits, so the same dockings and separations). The switch is latched with hysteresis: the tracking mode is
left when the tracking error W (the sum of the two AGVs' along-graph distances to
their reference points) exceeds ``tube`` and entered when the configuration comes
within ``entry`` of some point of gamma. The separation is 1-Lipschitz in each AGV,
so tracking keeps the AGVs at least delta - tube apart (docs/grammar.md, "Delays").

Modes: chord modes are the chord controller's (>= 0); a tracking mode is
``-1 - j - S (ticks + 2)`` for segment j of S, ``ticks`` the start time of a pause
in units of :data:`TIME_QUANTUM` (-1 while unknown, 0 for moving segments,
:data:`CAPTURE` while the pair is moved onto the segment's start).
"""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING

import numpy as np

from agv_graph_control.patterns.chords import ChordController, ChordParameters
from agv_graph_control.patterns.lap_refinement import SWAP, corner_lap, retime_lap
from agv_graph_control.grammar.words import Word, parse_monotone
from agv_graph_control.ygraph.configuration import normalize
from agv_graph_control.ygraph.field import ConfigurationField, FieldValue

if TYPE_CHECKING:
    from typing import Callable

    from numpy.typing import ArrayLike

#: Resolution of the pause start time stored in a tracking mode.
TIME_QUANTUM = 1e-6

#: A moving segment ends when its parameter is within this of its length.
_END_TOL = 1e-9

#: ``ticks`` value of a tracking mode that is capturing: moving onto the start of its segment.
CAPTURE = -2

#: Default fraction of full speed left as control margin: none (the correction is transverse, so the
#: lap itself is traced at full speed; docs/grammar.md, "The margin").
DEFAULT_MARGIN = 0.0


@functools.lru_cache(maxsize=64)
def _schedule(letters: tuple, dwell: float, separation: float, n: int):
    from agv_graph_control.plan.time_optimal import optimal_schedule

    return optimal_schedule(letters, dwell, separation, n)


def grid_steps(dwell: float, separation: float, min_steps: int = 40) -> int:
    """Steps per edge of the reference grid: the coarsest multiple of the separation's grid >= ``min_steps``.

    The dwell is rounded up to the grid (the lap then holds each dock a little
    longer than tau); the separation must lie on it.

    Raises
    ------
    ValueError
        If the separation is not a multiple of 1/n for some n <= 80.
    """
    from agv_graph_control.plan.time_optimal import base_grid

    if not 0 < separation < 1:
        raise ValueError(f"separation delta must be in (0, 1) edge lengths, got {separation}")
    if dwell < 0:
        raise ValueError(f"dwell tau must be >= 0, got {dwell}")
    try:
        base = base_grid([separation])
    except ValueError:
        raise ValueError(f"separation delta = {separation:g} is not a multiple of 1/n for any n <= 80, so the "
                         "time-optimal lap cannot be computed; use a multiple of 0.0125 (such as 0.1 or "
                         "0.05)") from None
    return base * max(1, math.ceil(min_steps / base))


class ReferenceLap:
    """The time-optimal lap of a word as segments of constant velocity.

    Parameters
    ----------
    samples : list of ((edge, dist), (edge, dist))
        Positions of x and y at grid times 0, 1/n, ..., the first equal to the last.
    n : int
        Steps per edge (a grid step takes 1/n time units at full speed).

    Attributes
    ----------
    frame_x, frame_y : ndarray of int
        Edge each AGV moves on in a segment (0: it stays at v0).
    p0x, p0y : ndarray
        Distances from v0 at the segment's start.
    vx, vy : ndarray
        Signed speeds (+1 away from v0) at full speed, in {-1, 0, 1}.
    length : ndarray
        Segment durations at full speed.
    pause : ndarray of bool
        Segments where both AGVs stand still.
    period : float
        Lap time at full speed.
    """

    def __init__(self, samples: ArrayLike, n: int):
        steps = []
        for (p, q) in zip(samples[:-1], samples[1:]):
            row = []
            for who in (0, 1):
                (e0, d0), (e1, d1) = p[who], q[who]
                if e0 and e1 and e0 != e1:
                    raise ValueError("a reference step jumps between edges")
                frame = e0 or e1
                v = int(round((d1 - d0) * n))
                if abs(v) > 1:
                    raise ValueError("a reference step is faster than the speed limit")
                row += [frame, d0, v]
            steps.append(row)
        segs = []
        for row in steps:
            key = (row[0], row[2], row[3], row[5])
            if segs and segs[-1][0] == key:
                segs[-1][2] += 1
            else:
                segs.append([key, row, 1])
        # the lap is cyclic: merge the last segment into the first when they continue each other
        if len(segs) > 1 and segs[0][0] == segs[-1][0]:
            last = segs.pop()
            segs[0][1] = last[1]
            segs[0][2] += last[2]
        self._set(n, [s[1][0] for s in segs], [s[1][1] for s in segs], [s[1][2] for s in segs],
                  [s[1][3] for s in segs], [s[1][4] for s in segs], [s[1][5] for s in segs],
                  np.array([s[2] for s in segs], float) / n)

    @classmethod
    def from_segments(cls, frame_x: ArrayLike, p0x: ArrayLike, vx: ArrayLike, frame_y: ArrayLike,
                      p0y: ArrayLike, vy: ArrayLike, length: ArrayLike, n: int = 0) -> "ReferenceLap":
        """A lap given by its segments (frames, start distances, signed speeds <= 1, durations)."""
        lap = cls.__new__(cls)
        lap._set(n, frame_x, p0x, vx, frame_y, p0y, vy, length)
        return lap

    def _set(self, n, frame_x, p0x, vx, frame_y, p0y, vy, length):
        from agv_graph_control.grammar.symbols import docked_symbol

        self.n = int(n)
        self.frame_x = np.asarray(frame_x, np.int64)
        self.p0x = np.asarray(p0x, float)
        self.vx = np.asarray(vx, float)
        self.frame_y = np.asarray(frame_y, np.int64)
        self.p0y = np.asarray(p0y, float)
        self.vy = np.asarray(vy, float)
        self.length = np.asarray(length, float)
        self.pause = (self.vx == 0) & (self.vy == 0)
        self.period = float(self.length.sum())
        self.start_symbol = np.asarray(docked_symbol(self.frame_x, self.p0x, self.frame_y, self.p0y)).ravel()
        #: capture[k]: the segment where the lap's stay at symbol k begins (-1 if the lap has none).
        self.capture = np.full(12, -1, np.int64)
        prev = np.roll(self.start_symbol, 1)
        for j in np.nonzero((self.start_symbol >= 0) & (self.start_symbol != prev))[0]:
            self.capture[self.start_symbol[j]] = j
        dx = (self.p0x >= 1.0) & (self.frame_x > 0)
        dy = (self.p0y >= 1.0) & (self.frame_y > 0)
        #: Segments that start docked with every docked AGV standing still (a dwell, as ``is_docked_mode``).
        self.docked = (dx | dy) & ~(dx & (self.vx != 0)) & ~(dy & (self.vy != 0))
        #: Per segment, whether x (y) is at its dock where the segment ends: only there does the lap send it in.
        self.ends_docked_x = (self.frame_x > 0) & (self.p0x + self.vx * self.length >= 1.0 - 1e-9)
        self.ends_docked_y = (self.frame_y > 0) & (self.p0y + self.vy * self.length >= 1.0 - 1e-9)

    def separation(self) -> float:
        """Least along-graph separation of the lap (at the segment ends; it is linear in between)."""
        out = np.inf
        for p0x, p0y in ((self.p0x, self.p0y), (self.p0x + self.vx * self.length, self.p0y + self.vy * self.length)):
            same = (self.frame_x == self.frame_y) & (self.frame_x > 0)
            out = min(out, float(np.min(np.where(same, np.abs(p0x - p0y), p0x + p0y))))
        return out

    @property
    def size(self) -> int:
        """Number of segments."""
        return int(self.length.size)

    def frame_coordinates(self, j: ArrayLike, ix: ArrayLike, a: ArrayLike, iy: ArrayLike,
                          b: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Signed positions of x and y in the frames of segments j (negative: beyond v0 on another edge)."""
        fx, fy = self.frame_x[j], self.frame_y[j]
        px = np.where((fx == 0) | (ix == fx) | (ix == 0), a, -a)
        py = np.where((fy == 0) | (iy == fy) | (iy == 0), b, -b)
        return px, py

    def own_parameters(self, j: ArrayLike, px: ArrayLike, py: ArrayLike) -> tuple[np.ndarray, ...]:
        """(u_x, u_y, moving x, moving y): each moving AGV's own parameter on segments j (0 if it stands)."""
        vx, vy = self.vx[j], self.vy[j]
        mx, my = vx != 0, vy != 0
        ux = (px - self.p0x[j]) / np.where(mx, vx, 1.0) * mx
        uy = (py - self.p0y[j]) / np.where(my, vy, 1.0) * my
        return ux, uy, mx, my

    def progress(self, j: ArrayLike, px: ArrayLike, py: ArrayLike) -> np.ndarray:
        """Where segments j end (at ``progress == length``): the one mover's parameter, or where both
        move the mean of theirs (the segment ends when the pair, on average, is at its end)."""
        ux, uy, mx, my = self.own_parameters(j, px, py)
        return np.where(mx & my, 0.5 * (ux + uy), ux + uy)

    def parameter(self, j: ArrayLike, px: ArrayLike, py: ArrayLike) -> np.ndarray:
        """Segment parameter u (time at full speed since the segment's start) read off the moving AGVs:
        the one mover's own, or where both move the smaller (the AGV behind sets the phase)."""
        ux, uy, mx, my = self.own_parameters(j, px, py)
        return np.where(mx & my, np.minimum(ux, uy), ux + uy)

    def tracking(self, j: ArrayLike, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike,
                 hold_start: bool = False) -> tuple[np.ndarray, ...]:
        """(u, clipped u, reference x, reference y, px, py, error) on segments j.

        With ``hold_start`` (True where a run is being captured) the reference is the segment's start.
        """
        px, py = self.frame_coordinates(j, ix, a, iy, b)
        u = self.parameter(j, px, py)
        uc = np.where(hold_start, 0.0, np.clip(u, 0.0, self.length[j]))
        rx = self.p0x[j] + self.vx[j] * uc
        ry = self.p0y[j] + self.vy[j] * uc
        err = np.abs(rx - px) + np.abs(ry - py)
        return u, uc, rx, ry, px, py, err

    def nearest(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Segment and error of the point of gamma nearest to each configuration (sum of the two AGVs')."""
        ix, a, iy, b = (np.asarray(v).ravel() for v in (ix, a, iy, b))
        j = np.arange(self.size)[None, :]
        *_, err = self.tracking(j, ix[:, None], a[:, None], iy[:, None], b[:, None])
        best = np.argmin(err, axis=1)
        return best, err[np.arange(err.shape[0]), best]


def _capped(da, db):
    """Scale both speeds by one positive factor so that neither exceeds 1 (same orbits, slower time)."""
    da, db = np.asarray(da, float), np.asarray(db, float)
    f = np.maximum(1.0, np.maximum(np.abs(da), np.abs(db)))
    return da / f, db / f


def _encode(j, ticks, size):
    return -1 - np.asarray(j, np.int64) - size * (np.asarray(ticks, np.int64) + 2)


def _decode(mode, size):
    m = -1 - np.asarray(mode, np.int64)
    return np.mod(m, size), np.floor_divide(m, size) - 2


class TimeTunedField(ConfigurationField):
    """A monotone word realized near the period T*: tracking of its time-optimal lap, chords elsewhere.

    Parameters
    ----------
    word : str or Word
        A monotone word; degenerate words (all letters near one corner, no positive T*) run the
        chord controller only.
    dwell : float
        tau, the least time in each letter's zone.
    separation : float
        delta, the least along-graph distance of the reference lap (a multiple of 1/n).
    winding : int, optional
        Winding of the chord controller (fallback).
    parameters : ChordParameters, optional
        Chord controller parameters (``dwell`` is overridden).
    margin : float
        eps: the lap is traced at (1 - eps) of full speed.
    gain : float
        k, rate (1 / time unit) of the correction toward the reference.
    wait_gain, wait_lead : float, optional
        k_w and Delta_w: where both AGVs move, the one ahead by Delta (segment parameter) moves at
        (1 - eps - k Delta / 2 - k_w (Delta - Delta_w)^+)^+ of full speed (the other keeps 1 - eps),
        so that however long the other is held up, its lead stays below
        Delta_w + (1 - eps - k Delta_w / 2) / (k / 2 + k_w) (defaults 10 / delta and 0.1 delta:
        0.19 delta at delta = 0.1, k = 8).
    tube, entry : float, optional
        Hysteresis radii on the tracking error W (the sum of the two AGVs' distances to their
        reference points; default 0.4 and 0.2 delta; 0.9 and 0.8 delta for a degenerate word's corner
        lap), 0 < entry < tube < delta; tracking keeps the AGVs at least delta - tube apart.
    steps : int, optional
        Reference grid (default :func:`grid_steps`).
    swap : float
        Time (at full speed) of a move between two letters at one corner, such as x leaving v1 while
        y reaches v2 (default `patterns.lap_refinement.SWAP`, 2.5 docking tolerances: the least the
        event-exact simulation resolves). A sampled system sees the two AGVs at instants a few
        control periods apart, and with the default gap (0.5 docking tolerance between one AGV
        leaving and the other arriving) it sees both docked, a symbol not in the word; live control
        needs a swap of several control periods (the supervisor's ``pattern_swap``).
    """

    name = "time_tuned"

    def __init__(self, word: str | Word, dwell: float = 1.0, separation: float = 0.1, winding: int | None = None,
                 parameters: ChordParameters | None = None, margin: float = DEFAULT_MARGIN,
                 gain: float = 8.0, tube: float | None = None, entry: float | None = None,
                 steps: int | None = None, refine: bool = True, swap: float = SWAP,
                 wait_gain: float | None = None, wait_lead: float | None = None):
        super().__init__()
        w = word if isinstance(word, Word) else parse_monotone(word)
        base = parameters or ChordParameters()
        params = ChordParameters(**{**base.as_dict(), "dwell": float(dwell)})
        params.validate()
        if not 0 <= margin < 1:
            raise ValueError(f"margin eps must be in [0, 1), got {margin}")
        if gain <= 0:
            raise ValueError(f"gain k must be > 0, got {gain}")
        if not 0 < separation < 1:  # also for corner words, which never reach grid_steps
            raise ValueError(f"separation delta must be in (0, 1) edge lengths, got {separation:g}; "
                             "for example 0.1")
        from agv_graph_control.plan.time_optimal import common_corner

        corner = common_corner(tuple(w.letters))
        # The corner lap keeps the AGVs near two different leaves (about 2 apart): a wide tube is as
        # safe, and it takes over where the chord controller's corner approach is slow.
        tube = (0.9 if corner else 0.4) * separation if tube is None else float(tube)
        entry = (0.8 if corner else 0.2) * separation if entry is None else float(entry)
        wait_gain = 10.0 / separation if wait_gain is None else float(wait_gain)
        wait_lead = 0.1 * separation if wait_lead is None else float(wait_lead)
        if wait_gain <= 0 or wait_lead < 0:
            raise ValueError(f"wait_gain k_w must be > 0 and wait_lead >= 0, got {wait_gain:g}, {wait_lead:g}")
        if not 0 < swap < 0.5 * separation:
            raise ValueError(f"swap {swap:g} must be in (0, separation / 2 = {0.5 * separation:g})")
        if not 0 < entry < tube < separation:
            raise ValueError(f"need 0 < entry ({entry:g}) < tube ({tube:g}) < separation ({separation:g}) "
                             "so that tracking stays collision-free (it keeps separation - tube)")
        self.chords = ChordController(w, winding=winding, parameters=params)
        self.dwell = float(dwell)
        self.separation = float(separation)
        self.margin = float(margin)
        self.gain = float(gain)
        self.wait_gain, self.wait_lead = wait_gain, wait_lead
        self.tube, self.entry = tube, entry
        self.degenerate = corner is not None
        #: (i, j): the corner x = v_i, y = v_j of a degenerate word (None otherwise).
        self.corner = corner
        self.grid_period = None
        if self.degenerate:
            self.reference = ReferenceLap.from_segments(*corner_lap(w.letters, float(dwell), corner, float(swap)))
        else:
            n = steps or grid_steps(dwell, separation)
            samples = _schedule(tuple(int(k) for k in w.letters), float(dwell), float(separation), int(n))
            if samples is None:
                raise ValueError(f"no safe motion realizes {w.text} with delta = {separation:g}")
            grid = ReferenceLap(samples, n)
            self.grid_period = grid.period
            fine = retime_lap(grid, float(dwell), float(separation), swap=float(swap)) if refine else None
            self.reference = grid if fine is None else ReferenceLap.from_segments(*fine, n=n)

    # -- the word -----------------------------------------------------------------------------------
    @property
    def word(self) -> Word:
        return self.chords.word

    @property
    def text(self) -> str:
        return self.chords.text

    @property
    def winding(self) -> int:
        return self.chords.winding

    @property
    def period(self) -> float | None:
        """The lap time of the tracking mode on gamma, without pause release delays (None if degenerate)."""
        return None if self.reference is None else self.reference.period / (1.0 - self.margin)

    def is_tracking(self, mode: ArrayLike) -> np.ndarray:
        """True where a mode is a tracking mode (on or near the time-optimal lap)."""
        return np.asarray(mode, np.int64) < 0

    def in_pause(self, mode: ArrayLike) -> np.ndarray:
        """True where a mode tracks a pause of the lap (a dwell hold of both AGVs)."""
        mode = np.asarray(mode, np.int64)
        if self.reference is None:
            return np.zeros(mode.shape, bool)
        j, _ = _decode(mode, self.reference.size)
        return (mode < 0) & self.reference.pause[j]

    def sends_into_dock(self, mode: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """Per AGV (x, y), True where a tracking mode's segment ends with that AGV at its dock; False
        under the chords and where the lap keeps it short of its dock (a corner lap's undocked AGV, at
        ``swap`` from it, or a retimed lap's at ``SWAP``)."""
        mode = np.asarray(mode, np.int64)
        if self.reference is None:
            return np.zeros(mode.shape, bool), np.zeros(mode.shape, bool)
        j, _ = _decode(np.where(mode < 0, mode, -1), self.reference.size)
        lap = self.reference
        return (mode < 0) & lap.ends_docked_x[j], (mode < 0) & lap.ends_docked_y[j]

    def is_docked_mode(self, mode: ArrayLike) -> np.ndarray:
        """True where a mode holds the current letter docked: the chord's dwell, or a tracked segment
        that starts docked with every docked AGV standing still."""
        from agv_graph_control.patterns.chords import PHASE_DWELL, decode_mode

        mode = np.asarray(mode, np.int64)
        chord = decode_mode(np.where(mode >= 0, mode, 0))[0] == PHASE_DWELL
        if self.reference is None:
            return chord
        j, ticks = _decode(np.where(mode < 0, mode, -1), self.reference.size)
        return np.where(mode < 0, self.reference.docked[j] & (ticks != CAPTURE), chord)

    # -- ConfigurationField -------------------------------------------------------------------------
    def _track(self, ix, a, iy, b, mode):
        ref = self.reference
        j, ticks = _decode(mode, ref.size)
        cap = ticks == CAPTURE
        _, uc, rx, ry, px, py, _ = ref.tracking(j, ix, a, iy, b, cap)
        s = np.where(cap, 0.0, 1.0 - self.margin)
        wx = np.clip(s * ref.vx[j] + self.gain * (rx - px), -1.0, 1.0)
        wy = np.clip(s * ref.vy[j] + self.gain * (ry - py), -1.0, 1.0)
        # both moving: the AGV ahead (parameter lead lead > 0) waits for the one behind, which sets the
        # phase and keeps (1 - eps) of full speed; no reversal (docs/grammar.md, "Delays")
        ux, uy, mx, my = ref.own_parameters(j, px, py)
        both = mx & my & ~cap
        ahead_x = ux > uy
        lead = ux - uy
        lead = np.abs(lead)
        wait = np.clip(s - 0.5 * self.gain * lead - self.wait_gain * np.maximum(0.0, lead - self.wait_lead), 0.0, 1.0)
        wx = np.where(both & ahead_x & (lead > 0), ref.vx[j] * wait, wx)
        wy = np.where(both & ~ahead_x & (lead > 0), ref.vy[j] * wait, wy)
        fx, fy = ref.frame_x[j], ref.frame_y[j]
        da = np.where((fx == 0) | (ix == fx) | (ix == 0), wx, -wx)
        db = np.where((fy == 0) | (iy == fy) | (iy == 0), wy, -wy)
        exit_x = np.where((ix == 0) & (da > 0), fx, 0)
        exit_y = np.where((iy == 0) & (db > 0), fy, 0)
        return da, db, exit_x, exit_y

    def evaluate(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, side: ArrayLike,
                 mode: ArrayLike) -> FieldValue:
        return self._evaluate(ix, a, iy, b, side, mode, self.chords.evaluate)

    def _evaluate_normalized(self, ix, a, iy, b, side, mode):
        return self._evaluate(ix, a, iy, b, side, mode, self.chords._evaluate_normalized)

    def _evaluate(self, ix, a, iy, b, side, mode, chords_evaluate):
        ix, a, iy, b, side, mode = np.broadcast_arrays(np.asarray(ix), np.asarray(a, float), np.asarray(iy),
                                                       np.asarray(b, float), np.asarray(side),
                                                       np.asarray(mode, np.int64))
        trk = mode < 0
        if not trk.any():
            v = chords_evaluate(ix, a, iy, b, side, mode)
            return FieldValue(*_capped(v.da, v.db), v.exit_x, v.exit_y)
        da, db, ex, ey = self._track(ix, a, iy, b, np.where(trk, mode, -1))
        if trk.all():
            return FieldValue(da, db, ex, ey)
        c = ~trk
        v = chords_evaluate(ix[c], a[c], iy[c], b[c], side[c], mode[c])
        da, db, ex, ey = (np.array(x) for x in (da, db, ex, ey))
        da[c], db[c] = _capped(v.da, v.db)
        ex[c], ey[c] = v.exit_x, v.exit_y
        return FieldValue(da, db, ex, ey)

    def piece(self, ix: ArrayLike, iy: ArrayLike, side: ArrayLike,
              mode: ArrayLike) -> Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """The chord controller's closed form (speeds capped) in chord modes, the tracking law otherwise."""
        mode = np.asarray(mode, np.int64)
        trk = mode < 0
        if not trk.any():
            chord_only = self.chords.piece(ix, iy, side, mode)

            def capped(a, b):
                return _capped(*chord_only(a, b))
            return capped
        if trk.all():
            def rate(a, b):
                return self._track(ix, a, iy, b, mode)[:2]
            return rate
        chord = self.chords.piece(ix[~trk], iy[~trk], side[~trk], mode[~trk])
        ix_t, iy_t, m_t = ix[trk], iy[trk], mode[trk]

        def mixed(a, b):
            a, b = np.asarray(a, float), np.asarray(b, float)
            da, db = np.empty_like(a), np.empty_like(b)
            da[trk], db[trk] = self._track(ix_t, a[trk], iy_t, b[trk], m_t)[:2]
            da[~trk], db[~trk] = _capped(*chord(a[~trk], b[~trk]))
            return da, db
        return mixed

    def default_side(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, mode: ArrayLike) -> np.ndarray:
        """The chord controller's side in chord modes; the side the tracking law moves to otherwise."""
        mode = np.asarray(mode, np.int64)
        if not (mode < 0).any():
            return self.chords.default_side(ix, a, iy, b, mode)
        side = np.asarray(super().default_side(ix, a, iy, b, mode))
        if (mode >= 0).any():
            side = np.where(mode >= 0, self.chords.default_side(ix, a, iy, b, np.where(mode >= 0, mode, 0)), side)
        return side

    def _default_side_normalized(self, ix, a, iy, b, mode):
        mode = np.asarray(mode, np.int64)
        if not (mode < 0).any():
            return self.chords._default_side_normalized(ix, a, iy, b, mode)
        side = np.asarray(self._tie_side(ix, a, iy, b, mode))
        if (mode >= 0).any():
            side = np.where(mode >= 0, self.chords._default_side_normalized(ix, a, iy, b, np.where(mode >= 0, mode, 0)),
                            side)
        return side

    def guard(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, mode: ArrayLike) -> np.ndarray | None:
        """The end of the tracked segment (L_j - u), 1 on pauses and in chord modes; shape (..., 1)."""
        mode = np.asarray(mode, np.int64)
        out = np.ones(np.broadcast(np.asarray(a), np.asarray(b), mode).shape, float)
        if self.reference is None:
            return out[..., None]
        ref = self.reference
        j, ticks = _decode(mode, ref.size)
        px, py = ref.frame_coordinates(j, ix, a, iy, b)
        end = ref.length[j] - ref.progress(j, px, py)
        out = np.where((mode < 0) & ~ref.pause[j] & (ticks != CAPTURE), end, out)
        return out[..., None]

    def initial_mode(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike) -> np.ndarray:
        """Tracking (pause start unknown until the first update) within ``entry`` of gamma, else chords."""
        return self._initial_mode_normalized(*normalize(ix, a, iy, b))

    def _initial_mode_normalized(self, ix, a, iy, b):
        shape = np.broadcast(a, b).shape
        mode = np.asarray(self.chords._initial_mode_normalized(ix, a, iy, b), np.int64).reshape(shape)
        if self.reference is None:
            return mode
        ref = self.reference
        q = [np.broadcast_to(v, shape) for v in (ix, a, iy, b)]
        j, err = ref.nearest(*q)
        j, err = j.reshape(shape), err.reshape(shape)
        # Past the end of its nearest moving segment (both AGVs beyond it, or a mover at a
        # vertex): start on the next one, as the first update would; else the first step runs
        # the ended segment's field, the AGV ahead drifts on past its end and W rises at that
        # update ((x1)(y1), delta 0.5, from two AGVs on e2: W 0.098 -> 0.111).
        for _ in range(4):
            u = ref.progress(j, *ref.frame_coordinates(j, *q))
            ended = ~ref.pause[j] & (u >= ref.length[j] - _END_TOL)
            if not ended.any():
                break
            j = np.where(ended, (j + 1) % ref.size, j)
        err = ref.tracking(j, *q)[-1]
        return np.where(err < self.entry, _encode(j, np.full(shape, -1), ref.size), mode)

    def update_mode(self, t: float, mode: ArrayLike, ix: ArrayLike, a: ArrayLike, iy: ArrayLike,
                    b: ArrayLike) -> np.ndarray:
        """The latched switching law (module docstring).

        Tracking: a moving segment ends when u reaches its length, a pause when its time
        (length / (1 - eps)) has passed; a tracking error above ``tube`` hands over to the
        chords. Chords: within ``entry`` of gamma, tracking starts at the nearest segment;
        docked for the current letter (the chord's dwell), the pair is *captured*: the
        docked AGV holds, the other moves along the graph to where gamma has it when its
        stay at that dock begins, and tracking starts there (the full stay follows).
        """
        return self._update_mode_normalized(t, mode, *normalize(ix, a, iy, b))

    def _update_mode_normalized(self, t, mode, ix, a, iy, b):
        from agv_graph_control.patterns.chords import PHASE_DWELL, decode_mode
        from agv_graph_control.grammar.symbols import docked_symbol

        shape = np.broadcast(a, b, np.asarray(mode)).shape
        ix, a, iy, b = (np.broadcast_to(v, shape).ravel() for v in (ix, a, iy, b))
        mode = np.broadcast_to(np.asarray(mode, np.int64), shape).ravel().copy()
        t = np.broadcast_to(np.asarray(t, float), shape).ravel()
        if self.reference is None:
            return np.asarray(self.chords._update_mode_normalized(t, mode, ix, a, iy, b), np.int64).reshape(shape)
        ref, S = self.reference, self.reference.size
        trk = np.nonzero(mode < 0)[0]
        ch = np.nonzero(mode >= 0)[0]
        if trk.size:
            mode[trk] = self._update_tracking(t[trk], mode[trk], ix[trk], a[trk], iy[trk], b[trk])
        if ch.size:
            tt, cix, ca, ciy, cb = t[ch], ix[ch], a[ch], iy[ch], b[ch]
            cm = np.asarray(self.chords._update_mode_normalized(tt, mode[ch], cix, ca, ciy, cb), np.int64)
            jn, err = ref.nearest(cix, ca, ciy, cb)
            tn = np.round(tt / TIME_QUANTUM)
            new = np.where(err < self.entry, _encode(jn, np.where(ref.pause[jn], tn, 0), S), cm)
            phase, letter, _ = decode_mode(cm)
            sym = np.asarray(docked_symbol(cix, ca, ciy, cb, normalized=True)).ravel()
            target = self.chords.letters[np.clip(letter, 0, self.chords.letters.size - 1)]
            jc = ref.capture[np.where(sym >= 0, sym, 0)]
            cap = (err >= self.entry) & (phase == PHASE_DWELL) & (sym == target) & (sym >= 0) & (jc >= 0)
            if self.corner is not None:
                # corner lap: on their corner edges both AGVs move straight to its first stay
                # (each toward its own leaf, so their separation only grows)
                on = (err >= self.entry) & (cix == self.corner[0]) & (ciy == self.corner[1])
                jc = np.where(on, 0, jc)
                cap = cap | on
            out = np.where(cap, _encode(jc, np.full(jc.shape, CAPTURE), S), new)
            # Tracking entered at the nearest segment: if the pair is already past that segment's
            # end (nearest by a hair at a segment's end, a mover at a vertex), go on to the next one
            # now, as tracking would at its next update. Else W, taken on a segment that has ended,
            # rose at that update: (x1)(y2)(x3)(y1)(x2)(y3) from a fin, W 0.0061 -> 0.0097.
            entered = (out < 0) & ~cap
            if entered.any():
                k = np.nonzero(entered)[0]
                out[k] = self._update_tracking(tt[k], out[k], cix[k], ca[k], ciy[k], cb[k])
            mode[ch] = out
        return mode.reshape(shape)

    def _update_tracking(self, t, mode, ix, a, iy, b):
        from agv_graph_control.grammar.symbols import docked_symbol

        ref, S = self.reference, self.reference.size
        j, ticks = _decode(mode, S)
        tq = np.round(t / TIME_QUANTUM)
        cap = ticks == CAPTURE
        if cap.any():
            err0 = ref.tracking(j, ix, a, iy, b, True)[-1]
            caught = cap & (err0 < self.entry)
            ticks = np.where(caught, np.where(ref.pause[j], tq, 0), ticks)
            lost = cap & ~caught & (np.asarray(docked_symbol(ix, a, iy, b, normalized=True)).ravel()
                                    != ref.start_symbol[j])
            if self.corner is not None:
                lost &= ~((ix == self.corner[0]) & (iy == self.corner[1]))
        else:
            lost = np.zeros(mode.shape, bool)
        cap = ticks == CAPTURE
        # A pause's clock runs only while the pair stands in its letter: every AGV the letter docks is
        # docked, and the one it has away is not. A pause entered from the chords before its AGV had
        # docked (the corner lap's entry is 0.8 delta wide) began the dwell on the way, and the first (x2)
        # of (x2)(x2y3)(y3) lasted 0.295 of tau 0.5 before y's arrival ended it; where the pair passed a
        # double dock at a corner swap (over ROS the arriving vehicle may act a tick before the leaving
        # one), the time both stood docked was counted to the letter after it.
        outside = ref.docked[j] & (np.asarray(docked_symbol(ix, a, iy, b, normalized=True)).ravel()
                                   != ref.start_symbol[j])
        ticks = np.where(~cap & ref.pause[j] & (ticks >= 0) & outside, tq, ticks)
        hold = 1.0 / (1.0 - self.margin)
        for _ in range(4):
            u = ref.progress(j, *ref.frame_coordinates(j, ix, a, iy, b))
            ticks = np.where(ref.pause[j] & (ticks == -1), tq, ticks)
            done = ~cap & np.where(ref.pause[j],
                                   (ticks >= 0) & (t - ticks * TIME_QUANTUM >= ref.length[j] * hold
                                                   - 0.5 * TIME_QUANTUM),
                                   u >= ref.length[j] - _END_TOL)
            if not done.any():
                break
            j = np.where(done, (j + 1) % S, j)
            ticks = np.where(done, np.where(ref.pause[j], tq, 0), ticks)
        err = ref.tracking(j, ix, a, iy, b)[-1]
        new = _encode(j, np.where(cap | ref.pause[j], ticks, 0), S)
        leave = lost | (~cap & (err > self.tube))
        if leave.any():
            cm = self.chords._initial_mode_normalized(ix, a, iy, b)
            cm = self.chords._update_mode_normalized(t, cm, ix, a, iy, b)
            new = np.where(leave, cm, new)
        return new

    def next_switch_time(self, t: float, mode: ArrayLike) -> np.ndarray:
        """When the switching law next changes the mode by the clock alone: the end of a tracked pause.

        The integrator does not step past it (``sim.semiflow``), so a pause is released at its
        exact end; ``inf`` where no timed switch is pending.
        """
        mode = np.asarray(mode, np.int64)
        out = np.full(mode.shape, np.inf)
        if self.reference is None:
            return out
        j, ticks = _decode(mode, self.reference.size)
        timed = (mode < 0) & self.reference.pause[j] & (ticks >= 0)
        end = ticks * TIME_QUANTUM + self.reference.length[j] / (1.0 - self.margin)
        return np.where(timed, end, out)

    def tracking_error(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike,
                       mode: ArrayLike) -> np.ndarray:
        """W: the sum of the two AGVs' distances to their reference points (to the segment start while
        capturing); NaN in chord modes. The separation is at least delta - W while tracking."""
        ix, a, iy, b = normalize(ix, a, iy, b)
        mode = np.broadcast_to(np.asarray(mode, np.int64), np.broadcast(a, b).shape)
        if self.reference is None:
            return np.full(mode.shape, np.nan)
        j, ticks = _decode(np.where(mode < 0, mode, -1), self.reference.size)
        err = self.reference.tracking(j, ix, a, iy, b, ticks == CAPTURE)[-1]
        return np.where(mode < 0, err, np.nan)

    def lyapunov(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike,
                 mode: ArrayLike | None = None) -> np.ndarray:
        """Psi_j of the chords in chord modes (>= 0); W - 4 while capturing, W - 8 while tracking.

        W (:meth:`tracking_error`, at most 4) never rises along the tracking flow nor at a segment
        switch (docs/grammar.md, "The margin" and "Delays"); the offsets make every hand-over
        chords -> capture -> tracking a fall, so the one function never rises on a run that is not
        disturbed.
        """
        if mode is None:
            return self.chords.lyapunov(ix, a, iy, b, None)
        ix, a, iy, b = normalize(ix, a, iy, b)
        mode = np.broadcast_to(np.asarray(mode, np.int64), np.broadcast(a, b).shape)
        trk = mode < 0
        if trk.all():
            out = np.zeros(mode.shape)
        else:
            out = np.asarray(self.chords.lyapunov(ix, a, iy, b, np.where(trk, 0, mode)), float)
        if self.reference is None or not trk.any():
            return out
        _, ticks = _decode(np.where(mode < 0, mode, -1), self.reference.size)
        v = self.tracking_error(ix, a, iy, b, mode) - np.where(ticks == CAPTURE, 4.0, 8.0)
        return np.where(mode < 0, v, out)

    def describe_mode(self, mode: ArrayLike, t: float | None = None) -> dict:
        """A held mode as a dict: ``phase`` ("track" or "pause" on the time-optimal lap, else the chord's)."""
        m = int(np.asarray(mode).ravel()[0])
        if m >= 0 or self.reference is None:
            return self.chords.describe_mode(mode, t)
        j, ticks = (int(v) for v in _decode(m, self.reference.size))
        out = {"phase": "pause" if self.reference.pause[j] else "track", "letter": None, "target": None,
               "segment": j}
        if self.reference.pause[j] and t is not None and ticks >= 0:
            left = self.reference.length[j] / (1.0 - self.margin) - (float(t) - ticks * TIME_QUANTUM)
            out["dwell_left"] = max(0.0, left)
        return out


__all__ = ["TimeTunedField", "ReferenceLap", "grid_steps", "TIME_QUANTUM", "DEFAULT_MARGIN"]
