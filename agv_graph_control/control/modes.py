"""Supervisor modes: from the ``mode`` parameter to a controller over the math core.

Pure Python (no rclpy). The supervisor's loop knows only the `Controller`
interface: positions in, one `Motion` per AGV out. Adding a mode is one
`register_mode` call with a factory ``factory(params) -> Controller``, where
``params`` is a dict of the supervisor's parameters (``graph``, ``agv_ids``,
``goal``, ``dock_tol`` ...). A `ConfigurationField` of the Y-graph (two AGVs)
plugs in through `YFieldController`.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Callable

import numpy as np

# The interface lives below this module (control.single_mode implements it too); re-exported.
from agv_graph_control.control.controller import ControlOutput, Controller, GoalKind, ModeError  # noqa: F401
from agv_graph_control.control.docking import DockingDetector, DockingEvent  # noqa: F401
from agv_graph_control.control.kinematics import Motion
from agv_graph_control.control.live_field import LiveField
from agv_graph_control.grammar.words import Word, orientation, parse_word
from agv_graph_control.patterns.lap_refinement import SWAP


def _y_indices(graph) -> dict:
    """Map the Y-graph's edge names to the indices 1, 2, 3; refuse any other graph."""
    names = sorted(graph.edges)
    ok = names == ["e1", "e2", "e3"] and all(graph.edges[n].tail == "v0" for n in names)
    if not ok:
        raise ModeError("this mode needs the Y-graph (graph: Y): edges e1, e2, e3 from the "
                        f"central vertex v0; got edges {', '.join(names)}")
    return {n: int(n[1]) for n in names}


def _nonzero(value: float) -> float:
    return float(value) if math.isfinite(value) else 0.0


def _live(field):
    """The live layer of ``field``: a `LiveField` holding the mode of a pure field; a live
    controller (the blocking-zone controller) is its own; None stays None."""
    from agv_graph_control.ygraph.field import ConfigurationField

    return LiveField(field) if isinstance(field, ConfigurationField) else field


class YFieldController(Controller):
    """Two AGVs (x, y) on the Y-graph driven by a `ConfigurationField`.

    The controller holds the live state: `live` is a `~agv_graph_control.control.live_field.LiveField`
    over the pure field (its latched mode), or the field itself when that is a live controller
    (`~agv_graph_control.control.blocking_zones.BlockingZoneController`). Setting `field` (a new
    goal, a new word) starts a new live state: the next step chooses the mode afresh.

    Parameters
    ----------
    field : agv_graph_control.ygraph.field.ConfigurationField or BlockingZoneController
        The field (the live layer's `observe` is called on every step).
    graph : GuidePathGraph
        Must be the Y-graph.
    dock_tol : float
        Docking tolerance of the event detector.
    monotone_radius : bool
        The field never decreases max(|x|, |y|) on D (lets the detector infer
        double docks passed between samples; see `agv_graph_control.control.docking`).
    """

    n_agvs = 2
    #: Prediction horizon h (field time units, >= 0): the field is evaluated where the AGVs will be
    #: h later under the motions last commanded (`predict_position`; an AGV that has reported
    #: standing for h while commanded to move: where it stands), at time t + h; 0: at the measured
    #: positions (docs/grammar.md, "Predictive commands").
    lookahead = 0.0

    def __init__(self, field, graph, dock_tol: float, monotone_radius: bool = False, min_hold: float = 0.0,
                 lookahead: float = 0.0, dwell: float = 0.0):
        self.live = _live(field)
        self.graph = graph
        self.index = _y_indices(graph)
        self.detector = DockingDetector(dock_tol, monotone_radius, min_hold)
        self.set_lookahead(lookahead, dwell)

    def set_lookahead(self, lookahead: float, dwell: float = 0.0) -> None:
        """Set the prediction horizon h (field time units; 0 turns prediction off) and the dwell its
        departures keep (a docked AGV leaves a letter of the field's word only once the measured
        letter has lasted ``dwell``: a departure is never anticipated)."""
        h = float(lookahead)
        if not (math.isfinite(h) and h >= 0.0):
            raise ModeError(f"lookahead {lookahead!r} must be a finite number >= 0 (field time units)")
        if not (math.isfinite(float(dwell)) and float(dwell) >= 0.0):
            raise ModeError(f"dwell {dwell!r} must be a finite number >= 0 (field time units)")
        self.lookahead = h
        self.guard_dwell = float(dwell)
        self._commanded = None
        self._standing = [None, None]  # per AGV: since when (field time) it reports standing while commanded to move
        self._docked = (-1, 0.0)  # the measured docked symbol and since when (field time)
        self._corner_of = ((), False)  # the word's letters and whether they lie at one corner (`_horizon`)

    def _hold_departures(self, t: float, true, motions, positions) -> list:
        """``motions`` with every AGV that would leave a letter of the word held for less than the dwell
        (measured) kept standing: with prediction a departure would otherwise act up to the lookahead
        early when the real delay is shorter, and cut the dwell."""
        from agv_graph_control.grammar.symbols import docked_symbol

        k = int(docked_symbol(*true, self.detector.tol, normalized=True))
        if k != self._docked[0]:
            self._docked = (k, t)
        # Only the letter the word expects is held: the one reported last (its dwell) or the one after
        # it. A letter of the word entered out of turn is a corner the pair passes, one AGV reaching its
        # dock a sample before the other leaves its own (a double dock such as (x1y2) between (y2) and
        # (x1) of (x1)(x1y2)(y2)); holding the one leaving for a dwell made that corner a visit, and the
        # pair spelled (x1)(x1y2)(y2)(x1y2) for ever.
        if not self._holding_letter(t):
            return list(motions)
        tol = self.detector.tol
        held = [Motion(e, 0.0) if (m.edge == e and p >= 1.0 - tol and m.speed < 0.0) else m
                for m, (e, p) in zip(motions, positions)]
        # A swap is held as a whole: where one AGV's departure is held, the other's arrival at its own
        # dock (within SWAP_REACH of it) waits too. Alone it docked before the held one left: an
        # unplanned double dock that ended the held letter early, and at every (y1) -> (x3) of
        # (x3)(x3y1)(y1) over ROS the pair stood 0.076 in (x3y1), then (x3) lasted 0.44 of tau 0.5.
        for k in (0, 1):
            if held[1 - k] is not motions[1 - k]:
                e, p = positions[k]
                m = held[k]
                if m.edge == e and m.speed > 0.0 and 1.0 - SWAP_REACH <= p < 1.0 - tol:
                    held[k] = Motion(e, 0.0)
        return held

    def _holding_letter(self, t: float) -> bool:
        """Whether the measured docked symbol (`_docked`, set by `_hold_departures`) is the letter of the
        word that is due (the one reported last or the next) and has lasted less than the dwell."""
        k, since = self._docked
        word = getattr(self.field, "word", None)
        letters = [int(x) for x in getattr(word, "letters", ())]
        if k < 0 or self.guard_dwell <= 0.0 or k not in letters or t - since >= self.guard_dwell:
            return False
        last = int(self.detector.reported)
        return not (last in letters and k != last and k != letters[(letters.index(last) + 1) % len(letters)])

    @property
    def field(self):
        """The field driven (None until a word mode has its word)."""
        live = self.live
        return live.field if isinstance(live, LiveField) else live

    @field.setter
    def field(self, field) -> None:
        self.live = _live(field)

    def normalized(self, positions) -> tuple:
        """(ix, a, iy, b) of two positions as `normalize`-d 0-d arrays (index 0 at v0).

        The one normalization of a control step: `step` passes these (and configurations built
        from them) down with ``normalized=True``, so no function below normalizes again.
        """
        from agv_graph_control.ygraph.configuration import VERTEX_TOL, normalize

        (ex, dx), (ey, dy) = positions
        a, b = float(dx), float(dy)
        return normalize(0 if a < VERTEX_TOL else self.index[ex], a, 0 if b < VERTEX_TOL else self.index[ey], b)

    def configuration(self, positions):
        """(ix, a, iy, b) of two positions, with index 0 at v0, as Python scalars."""
        ix, a, iy, b = self.normalized(positions)
        return int(ix), float(a), int(iy), float(b)

    def predicted(self, positions, velocities=None, t: float | None = None) -> list:
        """Where the AGVs will be ``lookahead`` from now under the motions last commanded
        (`predict_position`; the measured positions before any command, or with no lookahead).

        With ``velocities`` (reported with ``positions``): an AGV that has reported standing (speed at
        most `STANDING_SPEED`) for ``lookahead`` or longer (field time, counted from the first such
        state at ``t``; at once when ``t`` is None) while commanded to move is predicted where it was
        measured, not moved on by its command (a protective stop of its own, a route cut short, a
        stuck vehicle). Within the first ``lookahead`` the command is trusted: that is the delay after
        which a new command acts (a start from rest, a reversal through speed 0), the delay predicted
        (docs/grammar.md, "Predictive commands", (vii)).
        """
        if self.lookahead <= 0.0 or self._commanded is None:
            return list(positions)
        motions = list(self._commanded)
        if velocities is not None:
            for k, ((e, _), m, v) in enumerate(zip(positions, motions, velocities)):
                moving = max(abs(m.speed), abs(m.next_speed)) > STANDING_SPEED
                if not (moving and abs(float(v)) <= STANDING_SPEED):
                    self._standing[k] = None
                    continue
                if t is not None and self._standing[k] is None:
                    self._standing[k] = float(t)
                if t is None or float(t) - self._standing[k] >= self.lookahead:
                    motions[k] = Motion(e, 0.0)
        # Never predicted into a dock: an AGV heading for its leaf is predicted to stop LEAF_GAP short of
        # it and both AGVs to that instant, so that a dock is entered (and a dwell begins) when measured.
        h = self.lookahead
        for (e, p), m in zip(positions, motions):
            v = m.speed if m.edge == e else (m.next_speed if m.next_edge == e else 0.0)
            if v > 0.0 and p < 1.0:
                h = min(h, max(0.0, (1.0 - LEAF_GAP - float(p)) / v))
        out = [predict_position(e, p, m, h) for (e, p), m in zip(positions, motions)]
        # a prediction of both AGVs at v0 (never a real configuration) falls back to the measurement
        from agv_graph_control.ygraph.configuration import VERTEX_TOL

        return list(positions) if all(p < VERTEX_TOL for _, p in out) else out

    def _horizon(self) -> float:
        """The prediction horizon of this step: `lookahead`, but 0 on a corner lap (a degenerate word's).

        A corner lap has no reversal next to the other AGV to take back (the two stand at their docks),
        and its moves between letters, 2.5 docking tolerances at full speed, are shorter than the
        prediction's reach: evaluated ahead, the field saw a move done before it began and pulled the
        AGV out of its dock at k times the distance, and the letter it left lasted 0.07 longer; a dwell
        ended ahead of the measured one and the pair passed unplanned double docks. Over ROS
        (x1)(x1y2)(y2) ran laps of 1.55-1.60 with prediction and 1.525 without.
        """
        if self.lookahead <= 0.0:
            return 0.0
        word = getattr(self.field, "word", None)
        letters = tuple(int(k) for k in getattr(word, "letters", ()))
        if letters != self._corner_of[0]:
            from agv_graph_control.patterns.pattern_field import _at_one_corner

            self._corner_of = (letters, bool(letters) and _at_one_corner(word))
        return 0.0 if self._corner_of[1] else self.lookahead

    def step(self, t, positions, velocities=None) -> ControlOutput:
        true = self.normalized(positions)
        measured = positions
        h = self._horizon()
        if h > 0.0 and self._commanded is not None:
            positions = self.predicted(positions, velocities, t)
            cfg = self.normalized(positions)
        else:
            cfg = true
        ix, a, iy, b = int(cfg[0]), float(cfg[1]), int(cfg[2]), float(cfg[3])
        self.live.observe(t + h, *cfg, normalized=True)
        # One vectorized call: the configuration, then x moved to v0, then y moved to v0,
        # which give the edge (and speed) to continue on after reaching v0.
        cix = np.array([ix, 0, ix])
        ca = np.array([a, 0.0, a])
        ciy = np.array([iy, iy, 0])
        cb = np.array([b, b, 0.0])
        if ix == 0 and iy == 0:
            raise ModeError("collision: both AGVs are at v0")
        v = self.live.velocity(cix, ca, ciy, cb, normalized=True)  # in the held mode
        mx = self._motion(positions[0][0], ix, v.da[0], v.exit_x[0], v.da[1], v.exit_x[1],
                          lookahead=iy != 0)
        my = self._motion(positions[1][0], iy, v.db[0], v.exit_y[0], v.db[2], v.exit_y[2],
                          lookahead=ix != 0)
        if h > 0.0:
            # the predicted motions, as motions a vehicle can start from where it is measured, and, on the
            # tuned lap, into a dock at full speed (not under the chords: there it pushed the pair off the
            # chord to a double dock, their switching law sent it back, and the pair never docked)
            mx, my = (motion_from(e, p, m) for (e, p), m in zip(measured, (mx, my)))
            if self._tracking():
                mx, my = (into_dock(e, p, m) if sent else m
                          for (e, p), m, sent in zip(measured, (mx, my), self._sent_into_dock()))
            mx, my = self._hold_departures(t, true, (mx, my), measured)
            self._commanded = (mx, my)
            ix, a, iy, b = int(true[0]), float(true[1]), int(true[2]), float(true[3])
        else:
            self._commanded = None  # a prediction after a corner lap starts afresh
        # events and the separation are the measured configuration's
        events = self.detector.update(t, ix, a, iy, b, normalized=True)
        return ControlOutput([mx, my], events, self._separation(ix, a, iy, b, normalized=True),
                             self._separation_rate(ix, a, iy, b, v.da[0], v.db[0]))

    def _sent_into_dock(self) -> tuple[bool, bool]:
        """Per AGV, whether the tracked segment ends with it at its dock (`TimeTunedField.sends_into_dock`):
        only such an AGV goes in at full speed. A lap that keeps an AGV short of its dock (the corner lap
        of a degenerate word holds the undocked one 0.0025 short) is not snapped in: that docked both of
        (x1)(y2) at once and made the pair spell a different word."""
        sends = getattr(self.field, "sends_into_dock", None)
        if sends is None:
            return True, True
        sx, sy = sends(np.asarray(self.live.mode).ravel()[:1])
        return bool(sx[0]), bool(sy[0])

    def _tracking(self) -> bool:
        """Whether the held mode tracks the time-tuned lap (a negative mode; the chords' are >= 0)."""
        mode = getattr(self.live, "mode", None)
        return mode is not None and int(np.asarray(mode).ravel()[0]) < 0

    @staticmethod
    def _motion(edge, i, d, exit_i, d_at_v0, exit_at_v0, lookahead) -> Motion:
        d = _nonzero(d)
        if i == 0:
            if d > 0.0 and exit_i:
                return Motion(f"e{int(exit_i)}", d)
            return Motion(edge, 0.0)
        if d < 0.0 and lookahead and exit_at_v0 and d_at_v0 > 0.0:
            return Motion(f"e{i}", d, f"e{int(exit_at_v0)}", _nonzero(d_at_v0))
        return Motion(f"e{i}", d)

    @staticmethod
    def _separation_rate(ix, a, iy, b, da, db) -> float:
        if ix == iy and ix != 0:
            return float(np.sign(a - b) * (da - db))
        return float(da + db)

    @staticmethod
    def _separation(ix, a, iy, b, normalized: bool = False) -> float:
        from agv_graph_control.ygraph.configuration import separation

        return float(separation(ix, a, iy, b, normalized=normalized))

    def separation(self, positions) -> float:
        return self._separation(*self.configuration(positions))

    def status(self, positions) -> dict:
        from agv_graph_control.grammar.symbols import SYMBOLS, docked_symbol
        from agv_graph_control.ygraph.configuration import cell_name, classify, is_fin
        from agv_graph_control.ygraph.homeomorphism import F_inverse

        ix, a, iy, b = self.configuration(positions)
        fin = bool(is_fin(ix, iy))
        if fin:
            r = theta = None
        else:
            r, theta = (float(v) for v in F_inverse(ix, a, iy, b))
        mode = self.live.mode  # the live layer holds the mode; the field's Lyapunov function is pure
        phi = float(self.live.lyapunov(ix, a, iy, b))
        k = int(docked_symbol(ix, a, iy, b, self.detector.tol))
        return {
            "cell": cell_name(classify(ix, a, iy, b)),
            "fin": fin,
            "r": r,
            "theta": theta,
            "Phi": phi if math.isfinite(phi) else None,
            "separation": float(self.separation(positions)),
            "symbol": SYMBOLS[k] if k >= 0 else None,
            "field_mode": None if mode is None else int(np.asarray(mode).ravel()[0]),
        }


#: An AGV heading for its leaf is predicted to stop this short of it (edge lengths; twice the default
#: docking tolerance): docks are entered as measured (`YFieldController.predicted`).
LEAF_GAP = 2e-3
#: How near its dock (edge lengths) an arriving AGV is held with a held departure of the other
#: (`YFieldController._hold_departures`): two corner swaps, the corner lap's waiting place (one swap
#: short of the dock) and the stopping distance from full speed of the vehicles the laps are
#: measured with (0.0025).
SWAP_REACH = 2.0 * SWAP


def predict_position(edge: str, position: float, motion: Motion, h: float) -> tuple[str, float]:
    """Where an AGV at ``(edge, position)`` of the Y-graph is ``h`` field time units on under ``motion``.

    It moves along ``motion.edge`` (from v0 when that is not its edge) at ``motion.speed``; it stops
    at the leaf (position 1), and at v0 unless the motion continues on ``next_edge`` (at
    ``next_speed``). This is the motion a vehicle follows within its route, without the braking.
    """
    from agv_graph_control.ygraph.configuration import VERTEX_TOL

    if edge != motion.edge and edge == motion.next_edge:  # already past v0, onto the next edge
        motion = Motion(edge, motion.next_speed)
    e = motion.edge
    p = float(position) if e == edge else 0.0
    if e != edge and float(position) >= VERTEX_TOL:
        return edge, float(position)  # a motion that does not start here: no prediction
    v = float(motion.speed)
    q = p + v * h
    if q >= 1.0:
        return e, 1.0
    if q > 0.0:
        return e, q
    left = h - (p / -v if v < 0.0 else 0.0)
    if motion.next_edge is not None and motion.next_speed > 0.0 and left > 0.0:
        return motion.next_edge, min(1.0, motion.next_speed * left)
    return e, 0.0


#: An AGV that reports a speed at most this (edge lengths per field time unit) stands
#: (`YFieldController.predicted`; the vehicles report exactly 0 at rest).
STANDING_SPEED = 1e-6


#: Within this of the leaf it heads for (edge lengths), an AGV goes in at full speed (`into_dock`).
DOCK_SNAP = 0.02


def into_dock(edge: str, position: float, motion: Motion, snap: float = DOCK_SNAP) -> Motion:
    """``motion``, but at full speed (1) where it heads an AGV within ``snap`` into the leaf of its edge.

    The field pulls an AGV that is short of its dock at a segment switch (late, or the one its partner
    waited for) toward it at k times the distance, so the last thousandths take a quarter of a time unit
    and a dwell counted from the dock's entry may fall below the supervisor's ``dock_min_hold``; the
    vehicle's route ends at the leaf and it brakes onto it, so full speed loses nothing there.
    """
    if motion.edge == edge and 1.0 - snap <= float(position) < 1.0 and 0.0 < motion.speed < 1.0:
        return Motion(edge, 1.0)
    return motion


def motion_from(edge: str, position: float, motion: Motion) -> Motion:
    """``motion`` (computed for a predicted position) as a motion an AGV at ``(edge, position)`` can start.

    A motion on another edge than the AGV's (the prediction passed v0) goes through v0: toward it
    on the AGV's edge, then on along ``motion.edge`` when that leads away from v0 (else it ends at v0).
    """
    from agv_graph_control.ygraph.configuration import VERTEX_TOL

    if motion.edge == edge or float(position) < VERTEX_TOL:
        return motion
    s = abs(float(motion.speed))
    if motion.speed > 0.0:
        return Motion(edge, -s, motion.edge, float(motion.speed))
    return Motion(edge, -s)


class NavigateController(YFieldController):
    """`YFieldController` of the navigation field; goal text ``"x=e1:0.6,y=e3:0.3"``."""

    goal_kind = GoalKind.NAVIGATION

    def __init__(self, graph, dock_tol: float, goal: str, min_separation: float = 0.0):
        self._graph, self._tol = graph, dock_tol
        # goals closer than the protective-stop distance are refused (issue 11)
        self.min_separation = float(min_separation)
        super().__init__(self._make(goal), graph, dock_tol)

    def _make(self, goal: str):
        from agv_graph_control.ygraph.navigation import NavigationField

        if not goal:
            raise ModeError("mode navigate needs a goal to start with: set the supervisor parameter 'goal' "
                            "to the two goal positions, e.g. 'x=e1:0.6,y=e3:0.3' (later goals can be sent "
                            "on /agv/nav_goal)")
        try:
            return NavigationField.from_string(goal, min_separation=self.min_separation)
        except ValueError as exc:
            raise ModeError(f"navigation goal {goal!r}: {exc}") from None

    def set_goal(self, text: str) -> None:
        self.field = self._make(text)

    def status(self, positions) -> dict:
        d = super().status(positions)
        d["goal"] = str(self.field.goal)
        d["goal_distance"] = float(self.field.goal_distance(*self.configuration(positions)))
        d["arrived"] = bool(self.field.has_arrived(self.live.mode))
        return d


class WordFieldController(YFieldController):
    """`YFieldController` of a field built from a word goal (modes ``pattern``, ``blocking_zones``).

    The word comes from the ``goal`` parameter or, at run time, as a goal of kind `GoalKind.WORD`;
    until a word is known every step returns a `ControlOutput` that is ``waiting`` (zero
    motions), which the supervisor reports as waiting (zero commands, not a protective stop).

    A word's text is parsed once, by `parse_goal` (the mode's ``parse_word``, which also checks
    what the mode needs: realizable for ``pattern``); `set_goal` takes the parsed
    `~agv_graph_control.grammar.words.Word` (or text, which it parses with `parse_goal`), and
    ``make_field`` is called with the Word, never with text.

    With ``build_in_background`` a new word's field is built in a worker thread (the
    time-tuned field runs a time-optimal search, up to a second): the word is checked at
    once (a bad word is refused by `set_goal`), the previous word keeps running until the
    new field is ready, and it is swapped in at the next step, without stopping.
    """

    goal_kind = GoalKind.WORD

    def __init__(self, make_field: Callable[[Word], object], graph, dock_tol: float, goal: str, mode: str,
                 min_hold: float = 0.0, parse_word: Callable[[str], Word] | None = None,
                 build_in_background: bool = False, lookahead: float = 0.0, dwell: float = 0.0):
        self.set_lookahead(lookahead, dwell)
        self._make_field, self._mode = make_field, mode
        self._parse_word = parse_word or _parse_plain_word
        self.index = _y_indices(graph)
        self.graph = graph
        # Every letter is held for the dwell: a double dock seen for less than min_hold is a corner passed.
        self.detector = DockingDetector(dock_tol, min_hold=min_hold, hold_doubles=True)
        self.field = None
        self.pending_word = None
        self.goal_error = None
        self._future = None
        self._pool = None
        if build_in_background:
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"{mode}-build")
        if goal:
            self.set_goal(goal)
            if self._future is not None:  # the start-up word: wait for it (errors refuse the start)
                self._swap(wait=True)

    def parse_goal(self, text: str) -> Word:
        """The word of a goal's text, parsed once (`ModeError` saying why if the mode refuses it)."""
        try:
            return self._parse_word(text)
        except ValueError as exc:
            raise ModeError(f"word {text!r} refused by mode {self._mode}: {exc}") from None

    def set_goal(self, goal: str | Word) -> None:
        """Realize ``goal``: a `Word` from `parse_goal`, or its text (parsed here, once)."""
        if isinstance(goal, Word):
            word, text = goal, goal.text
        else:
            word, text = self.parse_goal(goal), goal
        try:
            if self._pool is None:
                self._install(self._make_field(word))
                return
        except ValueError as exc:
            raise ModeError(f"word {text!r} refused by mode {self._mode}: {exc}") from None
        self.pending_word = text
        self._future = self._pool.submit(self._make_field, word)

    def _install(self, field) -> None:
        # The detector is not reset: the docking events are those of the AGVs' path, which goes
        # on through a word switch. (A reset reported the dock the AGVs sat in at the switch a
        # second time, e.g. (x3y2)(x3y2), since a switch happens when a word's last letter docks.)
        self.field = field

    def _swap(self, wait: bool = False) -> None:
        fut = self._future
        if fut is None or not (wait or fut.done()):
            return
        self._future = None
        word, self.pending_word = self.pending_word, None
        try:
            field = fut.result()
        except ValueError as exc:
            self.goal_error = f"word {word!r} refused by mode {self._mode}: {exc}"
            if wait:
                raise ModeError(self.goal_error) from None
            return
        self.goal_error = None
        self._install(field)

    def step(self, t, positions, velocities=None) -> ControlOutput:
        self._swap()
        if self.field is None:
            if self.pending_word is not None:
                why = f"waiting for the field of the word {self.pending_word} to be built"
            else:
                why = "waiting for a word goal (parameter 'goal' or a word goal at run time)"
            return ControlOutput([Motion(e, 0.0) for e, _ in positions], [], self.separation(positions),
                                 0.0, waiting=why)
        return super().step(t, positions, velocities)

    def status(self, positions) -> dict:
        if self.field is None:
            d = {"separation": self.separation(positions), "word": None}
        else:
            d = super().status(positions)
            word = getattr(self.field, "text", None)
            d["word"] = word if isinstance(word, str) else None
        d["pending_word"] = self.pending_word
        d["goal_error"] = self.goal_error
        return d


def pattern_tube(separation: float, min_separation: float) -> float:
    """Tracking tube of the time-tuned lap in mode ``pattern``: the slack separation - min_separation
    less a tenth of the separation, within [0.4, 0.9] separation (0.4: the field's default, at
    min_separation = separation / 2). Tracking keeps the AGVs at least separation - tube apart."""
    slack = float(separation) - float(min_separation) - 0.1 * float(separation)
    return float(min(0.9 * separation, max(0.4 * separation, slack)))


def _parse_plain_word(text: str) -> Word:
    """Any word (its letters and `~agv_graph_control.grammar.words.orientation`); the field checks the rest."""
    letters = parse_word(text)
    return Word(letters, orientation(letters))


#: ``dock_min_hold`` of mode ``circulating`` when the parameter is negative (its default): the flow
#: has no dwell to take a fraction of.
CIRCULATING_MIN_HOLD = 0.05
#: Fraction of ``dwell`` a single dock must last in modes ``pattern`` and ``blocking_zones`` when
#: ``dock_min_hold`` is negative (its default). Their letters are each held for ``dwell`` (measured
#: over ROS: at least 1.06 dwell); the transients of a pair (one AGV docking or leaving before the
#: other) last as long as the two vehicles' reactions differ in wall time, times ``time_scale``:
#: measured up to 0.03 at time_scale 1 and 0.09 at time_scale 2 (load 6-13,
#: ``benchmarks/dock_holds.py``), where the former default 0.05 reported letters out of order.
MIN_HOLD_OF_DWELL = 0.5


def _check_min_hold(params: dict, mode: str, dwell: float) -> float:
    """The ``dock_min_hold`` of a word mode (negative: `MIN_HOLD_OF_DWELL` of ``dwell``); refuse one that
    no single dock of ``dwell`` field time can last."""
    hold = float(params["dock_min_hold"])
    if hold < 0.0:
        return MIN_HOLD_OF_DWELL * float(dwell)
    if hold > 0.0 and not hold < dwell:
        raise ModeError(f"dock_min_hold {hold:g} is not below dwell {dwell:g}: in mode {mode} an AGV "
                        f"stays docked about dwell for each letter, so no dock would count as an event; "
                        "lower dock_min_hold or raise dwell")
    return hold


def _pattern(params: dict) -> Controller:
    from agv_graph_control.patterns.chords import ChordParameters
    from agv_graph_control.patterns.pattern_field import PatternField
    from agv_graph_control.grammar.realizability import parse_realizable

    dwell = float(params["dwell"])
    min_hold = _check_min_hold(params, "pattern", dwell)
    tuning = str(params["tuning"])
    if tuning not in PatternField.TUNINGS:
        raise ModeError(f"tuning {tuning!r}: use one of {', '.join(PatternField.TUNINGS)}")
    separation = float(params["pattern_separation"])
    swap = float(params["pattern_swap"])
    if tuning == "time_optimal":
        if not swap < 0.5 * separation:
            raise ModeError(f"pattern_swap {swap:g} is not below half the pattern separation {separation:g}; "
                            "lower pattern_swap or raise pattern_separation")
        from agv_graph_control.patterns.time_tuned import grid_steps

        try:
            grid_steps(dwell, separation)
        except ValueError as exc:
            raise ModeError(f"pattern_separation: {exc}") from None
        # The tuned lap keeps separation >= delta; tracking may dip to 0.6 delta before the
        # chords take over: the protective stop must sit below that.
        if float(params["min_separation"]) > 0.5 * separation:
            raise ModeError(f"min_separation {params['min_separation']:g} is above half the pattern "
                            f"separation {separation:g}: the time-tuned lap keeps the AGVs "
                            f"{separation:g} apart and tracking may come to 0.6 of it; lower "
                            "min_separation or raise pattern_separation")

    # The time-tuned lap's tube: the slack above min_separation, so that a late vehicle stays on the
    # lap (docs/grammar.md, "Delays"); tracking keeps separation - tube > min_separation.
    tube = pattern_tube(separation, float(params["min_separation"])) if tuning == "time_optimal" else None

    def make(word):
        # Sampled control: the corner alignment must be slower than the control rate.
        return PatternField(word, dwell=dwell, parameters=ChordParameters.for_live_control(), tuning=tuning,
                            separation=separation, swap=swap, tube=tube)

    # Predictive commands (docs/grammar.md, "Predictive commands"): the delay in seconds, the
    # controller's horizon in field time.
    lookahead = float(params["pattern_lookahead"]) * float(params["time_scale"]) if tuning == "time_optimal" else 0.0
    return WordFieldController(make, params["graph"], params["dock_tol"], params["goal"], "pattern",
                               min_hold=min_hold, parse_word=parse_realizable,
                               build_in_background=tuning == "time_optimal", lookahead=lookahead,
                               dwell=dwell if lookahead > 0.0 else 0.0)


#: Gate of the blocking-zone controller in live control (edge lengths before a zone boundary).
_BZ_GATE = 0.05


def _blocking_zones(params: dict) -> Controller:
    from agv_graph_control.control.blocking_zones import BlockingZoneController, check_zone_layout

    dwell = float(params["dwell"])
    # The design separation of the zone layout, apart from the safety threshold min_separation.
    separation = float(params["zone_separation"])
    radius = float(params["junction_radius"])
    # Checked here, at start-up, rather than when the first word arrives (and blamed on it): the
    # controller's own check, with min_separation, naming the parameters.
    try:
        check_zone_layout(separation, radius, _BZ_GATE, float(params["dock_tol"]),
                          min_separation=float(params["min_separation"]),
                          names={"separation": "zone_separation", "junction_radius": "junction_radius",
                                 "gate": "zone gate", "dock_tol": "dock_tol"})
    except ValueError as exc:
        raise ModeError(str(exc)) from None
    min_hold = _check_min_hold(params, "blocking_zones", dwell)

    def make(word):
        # gate/margin/slow_distance: a sampled loop must not overshoot a gate or a zone boundary.
        return BlockingZoneController(word, dwell=dwell, separation=separation, junction_radius=radius,
                                      speed=float(params["max_speed"]),
                                      dock_tol=float(params["dock_tol"]), gate=_BZ_GATE, margin=0.05,
                                      slow_distance=0.1)

    return WordFieldController(make, params["graph"], params["dock_tol"], params["goal"],
                               "blocking_zones", min_hold=min_hold)


def _single(params: dict) -> Controller:
    # Imported when the mode is used, as the other factories import their fields.
    from agv_graph_control.control.single_mode import make_single_controller

    return make_single_controller(params)


#: name -> factory(params) -> Controller.
MODES: dict[str, Callable[[dict], Controller]] = {}


def register_mode(name: str, factory: Callable[[dict], Controller]) -> None:
    """Make ``mode: NAME`` available to the supervisor."""
    MODES[name] = factory


def make_controller(mode: str, params: dict) -> Controller:
    """The controller of ``mode``; `ModeError` naming the known modes otherwise.

    A parameter missing from ``params`` takes its default from
    `agv_graph_control.control.settings.SupervisorSettings` (the one place defaults are written).
    """
    from agv_graph_control.control.settings import SupervisorSettings

    try:
        factory = MODES[mode]
    except KeyError:
        import difflib

        near = difflib.get_close_matches(str(mode), sorted(MODES), n=1)
        raise ModeError(f"unknown mode {mode!r}{f'; did you mean {near[0]!r}?' if near else ''}; known modes: "
                        f"{', '.join(sorted(MODES))}") from None
    return factory({**SupervisorSettings().mode_params(), **params})


def _circulating(params: dict) -> Controller:
    from agv_graph_control.ygraph.circulating_flow import CirculatingFlow

    # On D, r = L(r0, t) along the circulating flow (MATH.md 5.1): never decreasing.
    return YFieldController(CirculatingFlow(), params["graph"], params["dock_tol"], monotone_radius=True,
                            min_hold=CIRCULATING_MIN_HOLD if float(params["dock_min_hold"]) < 0.0
                            else float(params["dock_min_hold"]))


register_mode("circulating", _circulating)
register_mode("navigate", lambda p: NavigateController(p["graph"], p["dock_tol"], p["goal"], p["min_separation"]))
register_mode("pattern", _pattern)
register_mode("blocking_zones", _blocking_zones)
register_mode("single", _single)
