"""The chord-switching hybrid controller: paper eq_Controller with the corrections of MATH.md section 4.

A monotone word w_0 .. w_{n-1} is realized in the disc model as a sequence of
*chords*: chord j runs from the dock of letter j-1 to the dock q_j of letter j.
Each chord is a tuned field (eq_PushCycle with a general angular law, see
:mod:`.tuned_cycle`) whose radius profile f_j equals the travel radius away from
q_j and rises to the dock at q_j, so u = R/f_j is logistic and the chord's
Lyapunov function V_j = |R/f_j - 1| is monotone (E9: the paper's distance to the
cycle is not shown to be). The discrete state is latched and complete: every
configuration has exactly one mode, and a mode changes only on the events below,
each of which can happen once per chord (departure ends once, travel ends at the
dock or at the corner alignment, a dwell ends once), so there is no chattering.

Modes (``phase`` of letter j):

* ``depart``: the angle is held and R falls to the chord's radius f_j (the pair
  backs straight out of its previous dock; a corner is left along its diagonal,
  so no single-dock symbol flickers), until R <= (1 + ``depart_tol``) f_j.
* ``travel``: move along chord j. Angular speed omega in the chord's direction,
  slowed to 0 as omega tanh(d / ``approach_width``) near q_j (so q_j's angle is an
  attracting equilibrium); Rdot makes u = R/f_j logistic, so R <= f_j up to
  ``depart_tol`` and nothing but q_j can be docked. Arc targets: f_j rises to 1
  at q_j. Corner targets: f_j rises only to ``align_radius`` < 1 - dock tolerance.
* ``plunge`` (corner targets): entered when the angle error is below
  ``align_tol``; the pair moves radially into the corner, both AGVs reaching the
  docking threshold together (the approach is the diagonal |x| = |y| of the cell).
* ``dwell``: entered when ``docked_symbol`` equals w_j; the docked AGV(s) are held
  at the dock (R pushed to 1, saturated) for ``dwell`` time units, then the mode is
  ``depart`` toward letter j+1. If the pair is pushed off the dock meanwhile, the
  mode falls back to ``depart``/``travel`` toward the same letter.
* ``entry``: on a fin (both AGVs on one edge, outside the disc model) the
  circulating flow takes the pair into D without collision; there the controller
  chooses the letter whose dock is nearest along its chord.

The chord's Lyapunov function is Psi_j = V_j + |d_j|, the paper's funnel
Psi^j = Phi^j + distance to the chord's end with the exact V_j in place of Phi^j
(d_j is the remaining angle to q_j, which the angular law drives to 0
monotonically); it is reported while departing and travelling, NaN otherwise.

Chord directions and docking points follow the W_d-optimal winding (MATH.md
section 7): all chords turn in the word's orientation, except, for winding 0, the
chord from w_{j*} to w_{j*+1} (the largest supremal gap), which turns the other way
at ``return_radius``. A single-dock (arc) letter docks at its zone centre shifted
by ``arc_offset`` away from the branch line (to the leading side, or the trailing
side for letter j*), which realizes W_d = 12 - G for winding 0 and 6 for winding 1.

Modes are int64: ``phase + 8 letter + 128 round(t_dwell_start / 1e-6)``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np

from agv_graph_control.grammar.gap_angles import analyze_gaps
from agv_graph_control.grammar.symbols import DOCK_TOL, SYMBOLS, docked_symbol
from agv_graph_control.patterns.tuned_cycle import (SECTOR, SIGMA, cell_angle, saturate_at_boundary, smooth_bump,
                                                   smooth_bump_derivative, state_side, tuned_radial_rate)
from agv_graph_control.grammar.words import Word, parse_monotone
from agv_graph_control.ygraph.circulating_flow import CirculatingFlow
from agv_graph_control.ygraph.configuration import is_fin, normalize
from agv_graph_control.ygraph.field import ConfigurationField, FieldValue
from agv_graph_control.ygraph.homeomorphism import F_inverse
from agv_graph_control.ygraph.pushforward import push_forward

if TYPE_CHECKING:
    from typing import Callable

    from numpy.typing import ArrayLike

TWO_PI = 2.0 * np.pi

PHASE_TRAVEL, PHASE_PLUNGE, PHASE_DWELL, PHASE_ENTRY, PHASE_DEPART = 0, 1, 2, 3, 4
PHASE_NAMES = ("travel", "plunge", "dwell", "entry", "depart")
_LETTER_STRIDE = 8
_TIME_STRIDE = 128
#: Resolution of the dwell start time stored in a mode.
TIME_QUANTUM = 1e-6


def encode_mode(phase: ArrayLike, letter: ArrayLike, t_start: ArrayLike = 0.0) -> np.ndarray:
    """Pack (phase, letter index, dwell start time) into an int64 mode."""
    ticks = np.round(np.asarray(t_start, float) / TIME_QUANTUM).astype(np.int64)
    return (np.asarray(phase, np.int64) + _LETTER_STRIDE * np.asarray(letter, np.int64)
            + _TIME_STRIDE * ticks)


def decode_mode(mode: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unpack an int64 mode into (phase, letter index, dwell start time)."""
    mode = np.asarray(mode, np.int64)
    base = np.mod(mode, _TIME_STRIDE)
    ticks = np.floor_divide(mode, _TIME_STRIDE)
    return base % _LETTER_STRIDE, base // _LETTER_STRIDE, ticks * TIME_QUANTUM


@dataclass(frozen=True)
class ChordParameters:
    """Shape, speed and dwell of the chord controller (all explicit, for tuning).

    Attributes
    ----------
    omega : float
        Angular speed along a chord, rad per time unit.
    radius : float
        Travel radius of the chords (disc model), < 1 - dock tolerance.
    return_radius : float
        Travel radius of the chord a winding 0 word routes the other way.
    align_radius : float
        Radius where a corner approach waits for the angle to align.
    radial_gain : float
        Gain of the logistic radial law on a chord.
    plunge_gain : float
        Rate of the radial motion into a dock and of the hold at the dock.
    approach_width : float
        Angle scale (rad) of the slow-down at the dock: thetadot = omega tanh(d / approach_width).
    bump_width : float
        Angle (rad) over which a chord's radius rises from the travel radius to the dock.
    depart_gain : float
        Rate of the radial motion out of a dock (the angle held) down to the chord's radius.
    depart_tol : float
        A departure ends when R <= (1 + depart_tol) f_j; a travelling pair pushed above
        (1 + 2 depart_tol) f_j departs again.
    align_tol : float
        Angle error (rad) below which a corner approach plunges.
    release_tol : float
        Angle error (rad) above which a plunge is abandoned (the pair was pushed).
    arc_offset : float
        Offset (rad) of a single-dock letter's docking point from its zone centre.
    dwell : float
        Time each docking is held (time units); 0 leaves at the next update.
    """

    omega: float = 0.5
    radius: float = 0.85
    return_radius: float = 0.6
    align_radius: float = 0.99
    radial_gain: float = 2.0
    plunge_gain: float = 3.0
    approach_width: float = 0.025
    bump_width: float = 0.2
    depart_gain: float = 5.0
    depart_tol: float = 0.002
    align_tol: float = 1e-13
    release_tol: float = 1e-9
    arc_offset: float = np.pi / 12.0
    dwell: float = 1.0

    def validate(self) -> None:
        """Raise ValueError, naming the parameter and its valid range, if a value is out of range."""
        checks = [
            ("omega", 0.0 < self.omega <= 10.0, "in (0, 10]"),
            ("radius", 0.05 <= self.radius < 1.0 - 2 * DOCK_TOL, f"in [0.05, {1 - 2 * DOCK_TOL})"),
            ("return_radius", 0.05 <= self.return_radius < 1.0 - 2 * DOCK_TOL,
             f"in [0.05, {1 - 2 * DOCK_TOL})"),
            ("align_radius", max(self.radius, self.return_radius) <= self.align_radius < 1.0 - DOCK_TOL,
             f"in [max(radius, return_radius), {1 - DOCK_TOL})"),
            ("radial_gain", 0.0 < self.radial_gain <= 50.0, "in (0, 50]"),
            ("plunge_gain", 0.0 < self.plunge_gain <= 50.0, "in (0, 50]"),
            ("approach_width", 0.0 < self.approach_width <= self.bump_width, "in (0, bump_width]"),
            ("bump_width", 0.0 < self.bump_width < np.pi / 12.0, f"in (0, pi/12 = {np.pi / 12:.4f})"),
            ("depart_gain", 0.0 < self.depart_gain <= 50.0, "in (0, 50]"),
            ("depart_tol", 0.0 < self.depart_tol and (1 + 2 * self.depart_tol) * self.align_radius < 1 - DOCK_TOL,
             "in (0, ((1 - dock tolerance)/align_radius - 1)/2)"),
            ("align_tol", 0.0 < self.align_tol <= 1e-3, "in (0, 1e-3]"),
            ("release_tol", self.align_tol < self.release_tol <= 0.1, "in (align_tol, 0.1]"),
            ("arc_offset", self.bump_width <= self.arc_offset <= np.pi / 6.0 - self.bump_width,
             "in [bump_width, pi/6 - bump_width]"),
            ("dwell", 0.0 <= self.dwell < 1e6, "in [0, 1e6)"),
        ]
        for name, ok, rng in checks:
            if not (ok and np.isfinite(getattr(self, name))):
                raise ValueError(f"chord parameter {name} = {getattr(self, name)!r} is out of range; "
                                 f"it must be {rng}")

    def as_dict(self) -> dict:
        """The parameters as a plain dict."""
        return asdict(self)

    @classmethod
    def for_live_control(cls, **overrides: float) -> "ChordParameters":
        """Parameters for a controller sampled at a finite rate (e.g. a 20 Hz ROS supervisor).

        The default ``approach_width`` gives the corner alignment a rate omega /
        approach_width = 20 per time unit and ``align_tol`` = 1e-13 suits an event-exact
        integrator; at a control period dt the alignment rate must stay well below 1/dt
        and the angle error of measured poses is far above 1e-13. This preset uses
        ``approach_width`` = 0.1 (rate 5) and ``align_tol`` = 1e-4, ``release_tol`` = 1e-2;
        the single-dock state the plunge then passes through lasts ~1e-3 time units,
        below a 20 Hz sample.
        """
        base = dict(approach_width=0.1, align_tol=1e-4, release_tol=1e-2)
        base.update(overrides)
        return cls(**base)


def _wrap_forward(raw, back):
    """Angle ``raw`` wrapped into (-back, 2 pi - back]."""
    return np.mod(raw + back, TWO_PI) - back


class ChordController(ConfigurationField):
    """The chord-switching hybrid controller realizing one monotone word (see the module docstring).

    Parameters
    ----------
    word : str, sequence of int or Word
        A monotone word; a bad one raises :class:`~agv_graph_control.grammar.words.WordError`.
    winding : int, optional
        0 or 1; by default the W_d-optimal winding (1 for a tie).
    parameters : ChordParameters, optional
    **overrides
        Replace single parameters, e.g. ``dwell=2.0``.
    """

    name = "pattern"

    def __init__(self, word: str | Word, winding: int | None = None, parameters: ChordParameters | None = None,
                 **overrides: float):
        super().__init__()
        p = parameters or ChordParameters()
        if overrides:
            unknown = sorted(set(overrides) - set(ChordParameters.__dataclass_fields__))
            if unknown:
                raise ValueError(f"unknown chord parameter(s) {unknown}; known: "
                                 f"{sorted(ChordParameters.__dataclass_fields__)}")
            p = ChordParameters(**{**p.as_dict(), **overrides})
        p.validate()
        self.params = p
        self.word = word if isinstance(word, Word) else parse_monotone(word)
        self.gaps = analyze_gaps(self.word.letters, self.word.orientation)
        if winding is None:
            winding = self.gaps.winding
        if winding not in (0, 1):
            raise ValueError(f"winding must be 0 or 1 (the sign is the word's orientation), got {winding!r}")
        self.winding = int(winding)
        letters = np.asarray(self.word.letters, np.int64)
        n = letters.size
        o = self.word.orientation
        j_star = self.gaps.j_star
        self.letters = letters
        self.corner = letters % 2 == 1
        offset = np.full(n, o * p.arc_offset)
        direction = np.full(n, o, dtype=np.int64)
        base = np.full(n, p.radius)
        if self.winding == 0:
            offset[j_star] = -o * p.arc_offset
            back = (j_star + 1) % n
            direction[back] = -o
            base[back] = p.return_radius
        #: Docking angle of each letter (disc model), in [0, 2 pi).
        self.dock_angles = np.mod(letters * (np.pi / 6.0) + np.where(self.corner, 0.0, offset), TWO_PI)
        #: Direction (+1 ccw, -1 cw) of the chord that ends at each letter.
        self.directions = direction
        #: Travel radius of the chord that ends at each letter.
        self.base_radius = base
        self.peak_radius = np.where(self.corner, p.align_radius, 1.0)
        self._fins = CirculatingFlow()

    # -- geometry ---------------------------------------------------------------------------------
    @property
    def text(self) -> str:
        """Canonical spelling of the word."""
        return self.word.text

    def angle_error(self, theta: ArrayLike, letter: ArrayLike) -> np.ndarray:
        """Remaining angle d from theta to the dock of ``letter`` along its chord, in (-w, 2 pi - w]."""
        s = self.directions[letter]
        return _wrap_forward(s * (self.dock_angles[letter] - theta), self.params.bump_width)

    def nearest_letter(self, theta: ArrayLike) -> np.ndarray:
        """For each angle, the letter whose dock is reached first along its own chord."""
        theta = np.asarray(theta, float)
        d = self.angle_error(theta[..., None], np.arange(self.letters.size))
        return np.argmin(d, axis=-1).astype(np.int64)

    def chord_radius(self, d: ArrayLike, letter: ArrayLike) -> np.ndarray:
        """f_j as a function of the remaining angle d, and df/dd."""
        p = self.params
        lo, hi = self.base_radius[letter], self.peak_radius[letter]
        z = d / p.bump_width
        return lo + (hi - lo) * smooth_bump(z), (hi - lo) * smooth_bump_derivative(z) / p.bump_width

    def angular_rate(self, theta: ArrayLike, phase: ArrayLike, letter: ArrayLike) -> np.ndarray:
        """thetadot of mode (phase, letter): omega tanh(d / approach_width) along the chord, 0 when departing."""
        p = self.params
        d = self.angle_error(theta, letter)
        return np.where(phase == PHASE_DEPART, 0.0,
                        self.directions[letter] * p.omega * np.tanh(d / p.approach_width))

    def disc_field(self, R: ArrayLike, theta: ArrayLike, phase: ArrayLike, letter: ArrayLike,
                   thetadot: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(Rdot, thetadot) of mode (phase, letter) at disc points (R, theta), saturated at R = 1."""
        p = self.params
        if thetadot is None:
            thetadot = self.angular_rate(theta, phase, letter)
        s = self.directions[letter]
        d = self.angle_error(theta, letter)
        travel = (phase == PHASE_TRAVEL) | (phase == PHASE_ENTRY)
        depart = phase == PHASE_DEPART
        f, df_dd = self.chord_radius(d, letter)
        fdot = df_dd * (-s * thetadot)
        rdot = np.where(travel, tuned_radial_rate(R, f, fdot, p.radial_gain),
                        np.where(depart, -p.depart_gain * (R - f), p.plunge_gain * (1.0 - R)))
        return saturate_at_boundary(R, rdot), thetadot

    def _effective(self, theta, mode):
        phase, letter, _ = decode_mode(mode)
        letter = np.clip(letter, 0, self.letters.size - 1)
        entry = phase == PHASE_ENTRY
        if np.any(entry):
            letter = np.where(entry, self.nearest_letter(np.where(np.isfinite(theta), theta, 0.0)), letter)
        return phase, letter

    # -- ConfigurationField -----------------------------------------------------------------------
    def evaluate(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike, side: ArrayLike,
                 mode: ArrayLike) -> FieldValue:
        return self._evaluate_normalized(*normalize(ix, a, iy, b), side, mode)

    def _evaluate_normalized(self, ix, a, iy, b, side, mode):
        mode = np.broadcast_to(np.asarray(mode, np.int64), a.shape)
        fin = is_fin(ix, iy)
        R, theta = F_inverse(ix, a, iy, b, normalized=True)
        ok = np.isfinite(R)
        R0, th0 = np.where(ok, R, 0.5), np.where(ok, theta, 0.0)
        phase, letter = self._effective(th0, mode)
        thetadot = self.angular_rate(th0, phase, letter)
        side = state_side(a, b, SIGMA[ix, iy], thetadot, ix, iy)
        rdot, thetadot = self.disc_field(R0, th0, phase, letter, thetadot)
        da, db, ex, ey = push_forward(ix, a, iy, b, np.where(ok, rdot, 0.0), np.where(ok, thetadot, 0.0),
                                      side=side, normalized=True)
        if np.any(fin):
            v = self._fins._evaluate_normalized(ix, a, iy, b, side, np.zeros_like(mode))
            da, db = np.where(fin, v.da, da), np.where(fin, v.db, db)
            ex, ey = np.where(fin, v.exit_x, ex), np.where(fin, v.exit_y, ey)
        return FieldValue(da, db, ex, ey)

    def piece(self, ix: ArrayLike, iy: ArrayLike, side: ArrayLike,
              mode: ArrayLike) -> Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """The field of one step, continued analytically past the step's branch line and |x| = |y|.

        For two AGVs on two edges, the cell formulas of F^-1 and of the push-forward are
        used without snapping to v0, so that a Runge-Kutta stage at a slightly negative
        distance sees the field of the cell across the branch line, not the vertex rule.
        The side of |x| = |y| is fixed at the first evaluation, which the integrator makes
        at the step's start: the side the state is on, or on the line the side the motion
        enters (``side`` is not trusted: a step that starts on the line may hold either).
        Fins use the circulating flow's piece; an AGV at v0 uses :meth:`evaluate`.
        """
        ix = np.asarray(ix, np.int64)
        iy = np.asarray(iy, np.int64)
        side = np.broadcast_to(np.asarray(side), ix.shape)
        mode = np.broadcast_to(np.asarray(mode, np.int64), ix.shape)
        fin = (ix == iy) & (ix != 0)
        cell = (ix != 0) & (iy != 0) & ~fin
        other = ~(fin | cell)
        n = SECTOR[ix, iy]
        sig = SIGMA[ix, iy]
        phase, letter, _ = decode_mode(mode)
        letter = np.clip(letter, 0, self.letters.size - 1)
        fin_rate = self._fins.piece(ix[fin], iy[fin], side[fin], mode[fin]) if fin.any() else None
        held = {}
        p = self.params
        entry = phase == PHASE_ENTRY
        any_entry = bool(np.any(entry))
        # per-run constants of the chord (the inline form of disc_field, for speed)
        s_dir = self.directions[letter].astype(float)
        target = self.dock_angles[letter]
        lo = self.base_radius[letter]
        span = self.peak_radius[letter] - lo
        depart = phase == PHASE_DEPART
        travel = (phase == PHASE_TRAVEL) | entry
        omega_s = np.where(depart, 0.0, s_dir * p.omega)
        bw, aw = p.bump_width, p.approach_width

        def rate(a, b):
            a = np.broadcast_to(np.asarray(a, float), ix.shape)
            b = np.broadcast_to(np.asarray(b, float), ix.shape)
            theta = cell_angle(a, b, n, sig)
            if any_entry:
                le = np.where(entry, self.nearest_letter(theta), letter)
                thetadot = self.angular_rate(theta, phase, le)
            else:
                d = np.mod(s_dir * (target - theta) + bw, TWO_PI) - bw
                thetadot = omega_s * np.tanh(d / aw)
            if "lower" not in held:
                # The first evaluation is at the step's start: the piece is the side the state is on
                # there (or enters, on the line), continued analytically for the rest of the step.
                held["lower"] = state_side(a, b, sig, thetadot, ix, iy) < 0
            lower = held["lower"]
            R = np.where(lower, b, a)
            if any_entry:
                rdot, thetadot = self.disc_field(R, theta, phase, le, thetadot)
            else:
                z = d / bw
                inside = np.abs(z) < 1.0
                w = 1.0 - z * z
                f = lo + span * np.where(inside, w * w * w, 0.0)
                fdot = span * np.where(inside, -6.0 * z * w * w, 0.0) / bw * (-s_dir * thetadot)
                rdot = np.where(travel, p.radial_gain * R * (1.0 - R / f) + R * fdot / f,
                                np.where(depart, -p.depart_gain * (R - f), p.plunge_gain * (1.0 - R)))
                rdot = np.where(R >= 1.0, np.minimum(rdot, 0.0), rdot)
            q = a * a + b * b
            with np.errstate(divide="ignore", invalid="ignore"):
                da = np.where(lower, rdot * a / b - 1.5 * sig * thetadot * q / b, rdot)
                db = np.where(lower, rdot, rdot * b / a + 1.5 * sig * thetadot * q / a)
            if fin_rate is not None:
                fa, fb = fin_rate(a[fin], b[fin])
                da = np.array(da)
                db = np.array(db)
                da[fin], db[fin] = fa, fb
            if other.any():
                v = self.evaluate(ix[other], a[other], iy[other], b[other], side[other], mode[other])
                da = np.array(da)
                db = np.array(db)
                da[other], db[other] = v.da, v.db
            return da, db
        return rate

    def initial_mode(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike) -> np.ndarray:
        """``entry`` on the fins; elsewhere ``depart`` or ``travel`` toward the nearest letter.

        A pair that starts docked at that letter starts its dwell at the first
        :meth:`update_mode` (which knows the time).
        """
        return self._initial_mode_normalized(*normalize(ix, a, iy, b))

    def _initial_mode_normalized(self, ix, a, iy, b):
        mode = encode_mode(np.full(a.shape, PHASE_ENTRY), np.zeros(a.shape, np.int64))
        phase, letter, _ = decode_mode(self._update_mode_normalized(0.0, mode, ix, a, iy, b))
        return encode_mode(np.where(phase == PHASE_DWELL, PHASE_TRAVEL, phase), letter)

    def update_mode(self, t: float, mode: ArrayLike, ix: ArrayLike, a: ArrayLike, iy: ArrayLike,
                    b: ArrayLike) -> np.ndarray:
        """The latched switching law (module docstring); ``t`` is the time of the observation."""
        return self._update_mode_normalized(t, mode, *normalize(ix, a, iy, b))

    def _update_mode_normalized(self, t, mode, ix, a, iy, b):
        p = self.params
        mode = np.broadcast_to(np.asarray(mode, np.int64), a.shape)
        t = np.broadcast_to(np.asarray(t, float), a.shape)
        phase, letter, t0 = decode_mode(mode)
        letter = np.clip(letter, 0, self.letters.size - 1)
        fin = is_fin(ix, iy)
        R, theta = F_inverse(ix, a, iy, b, normalized=True)
        R = np.where(np.isfinite(R), R, 1.0)
        th0 = np.where(np.isfinite(theta), theta, 0.0)
        phase = np.where(fin, PHASE_ENTRY, phase)
        enter = (phase == PHASE_ENTRY) & ~fin
        letter = np.where(enter, self.nearest_letter(th0), letter)
        phase = np.where(enter, PHASE_DEPART, phase)
        sym = docked_symbol(ix, a, iy, b, normalized=True)
        on_target = sym == self.letters[letter]
        # a finished dwell moves on to the next letter first, so the tests below see its chord
        dwell = phase == PHASE_DWELL
        pushed_off = dwell & ~on_target
        done = dwell & on_target & (t - t0 >= p.dwell - 0.5 * TIME_QUANTUM)
        letter = np.where(done, (letter + 1) % self.letters.size, letter)
        phase = np.where(done, PHASE_DEPART, np.where(pushed_off, PHASE_DEPART, phase))
        on_target = sym == self.letters[letter]
        d = self.angle_error(th0, letter)
        f, _ = self.chord_radius(d, letter)
        u = R / f
        corner = self.corner[letter]
        new_phase = phase.copy()
        new_t0 = np.where(phase == PHASE_DWELL, t0, 0.0)
        depart = phase == PHASE_DEPART
        new_phase = np.where(depart & (u <= 1.0 + p.depart_tol), PHASE_TRAVEL, new_phase)
        travel = (phase == PHASE_TRAVEL) | (new_phase == PHASE_TRAVEL) & depart
        new_phase = np.where((phase == PHASE_TRAVEL) & (u > 1.0 + 2.0 * p.depart_tol) & ~on_target,
                             PHASE_DEPART, new_phase)
        plunge = phase == PHASE_PLUNGE
        arrive = (travel | plunge) & on_target
        new_phase = np.where(arrive, PHASE_DWELL, new_phase)
        new_t0 = np.where(arrive, t, new_t0)
        new_phase = np.where(travel & ~arrive & (new_phase == PHASE_TRAVEL) & corner
                             & (np.abs(d) <= p.align_tol), PHASE_PLUNGE, new_phase)
        new_phase = np.where(plunge & ~arrive & (np.abs(d) > p.release_tol), PHASE_TRAVEL, new_phase)
        new_t0 = np.where(new_phase == PHASE_DWELL, new_t0, 0.0)
        return encode_mode(new_phase, letter, new_t0)

    def lyapunov(self, ix: ArrayLike, a: ArrayLike, iy: ArrayLike, b: ArrayLike,
                 mode: ArrayLike | None = None) -> np.ndarray:
        """Psi_j = |R/f_j - 1| + |d_j| on chord j (departing or travelling); NaN plunging, docked, on a fin.

        This is the paper's funnel Psi^j = Phi^j + distance to the chord's end, with the
        exact cycle Lyapunov function V_j = |R/f_j - 1| (non-increasing: u = R/f_j is
        logistic) in place of Phi^j, and the remaining angle |d_j| to the dock
        (non-increasing: the angular law drives d_j to 0 monotonically).
        """
        ix, a, iy, b = normalize(ix, a, iy, b)
        if mode is None:
            mode = self.initial_mode(ix, a, iy, b)
        mode = np.broadcast_to(np.asarray(mode, np.int64), a.shape)
        R, theta = F_inverse(ix, a, iy, b)
        ok = np.isfinite(R)
        th0 = np.where(ok, theta, 0.0)
        phase, letter = self._effective(th0, mode)
        d = self.angle_error(th0, letter)
        f, _ = self.chord_radius(d, letter)
        chord = ok & ((phase == PHASE_TRAVEL) | (phase == PHASE_DEPART))
        return np.where(chord, np.abs(np.where(ok, R, 1.0) / f - 1.0) + np.abs(d), np.nan)

    def next_switch_time(self, t: float, mode: ArrayLike) -> np.ndarray:
        """When the switching law next changes the mode by the clock alone: the end of a dwell.

        ``inf`` where no dwell is pending. The integrator does not step past it
        (``sim.semiflow``), so a dwell lasts exactly ``dwell`` whatever the step size.
        """
        phase, _, t0 = decode_mode(mode)
        return np.where(phase == PHASE_DWELL, t0 + self.params.dwell, np.inf)

    # -- reporting --------------------------------------------------------------------------------
    def describe_mode(self, mode: ArrayLike, t: float | None = None) -> dict:
        """A held mode as a dict: ``phase``, ``letter`` (index), ``target`` (symbol), ``dwell_left``."""
        phase, letter, t0 = (int(np.asarray(v).ravel()[0]) if i < 2 else float(np.asarray(v).ravel()[0])
                             for i, v in enumerate(decode_mode(mode)))
        letter = min(max(letter, 0), self.letters.size - 1)
        out = {"phase": PHASE_NAMES[phase], "letter": letter, "target": SYMBOLS[int(self.letters[letter])]}
        if phase == PHASE_DWELL and t is not None:
            out["dwell_left"] = max(0.0, self.params.dwell - (float(t) - t0))
        return out
