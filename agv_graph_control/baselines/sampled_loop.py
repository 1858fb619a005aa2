"""The live system as a pure sampled loop, with a delay and jitter model (no ROS, no processes).

`run_loop` runs the supervisor's controller (`control.modes.make_controller`, mode ``pattern``),
its movement authorities (`control.movement_authority.grant`, `AuthorityLedger`) and two
vehicles (`control.kinematics.VehicleKinematics`: ``offer`` and ``follow`` with exact braking) on
one clock at ``rate_hz``, as `baselines.ros_period` runs them over ROS, and adds the timing faults a
busy machine makes:

* **actuation delay** ``delay`` (s): a command reaches its vehicle that long after the step that
  computed it;
* **stalls** ``stalls``: ``(agv, start, duration)``, the vehicle's process does not run for
  ``duration`` s from ``start``: it neither moves nor publishes its state (the supervisor keeps the
  last one), and when it runs again it advances by the time that passed, at most
  ``max(5 ticks, 0.1 s)`` and never past its route (as `nodes.vehicle` does);
* **random late steps**: at every tick, with probability ``late_prob``, a vehicle stalls for a
  time drawn uniformly in ``[0, late_max]`` (seeded);
* **holds** ``holds``: ``(agv, start, duration)``, the vehicle runs and publishes its state but
  stands (it brakes at its deceleration and stays), whatever it is commanded, as in a protective
  stop of its own: its states stop moving while the commanded motion says it moves.

The supervisor's controller gets the positions and the velocities of the latest states
(``report_velocities``), as `nodes.supervisor` passes them.

Each tick the vehicles that run move and publish, then the supervisor steps on the latest states.
The docking events, the true least separation and every hand-over from the time-tuned lap to the
chord controller are recorded (`LoopResult`). `perturbation_cost` compares a run with the same run
undisturbed: how much later its docking events come once the perturbation is over.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field as dc_field
from typing import Sequence

import numpy as np

#: Vehicles stop from full speed within this (field units), as in `baselines.ros_period`.
STOPPING_DISTANCE = 0.0025
#: Routes cover this many control periods of travel, as in `baselines.ros_period`.
HORIZON_PERIODS = 8


@dataclass
class LoopResult:
    """Outcome of `run_loop`.

    Attributes
    ----------
    events : list of (float, int)
        Docking events (field time, symbol), as the supervisor reports them.
    min_separation : float
        Least along-graph separation of the vehicles' true positions, over all ticks.
    fallbacks : list of float
        Field times at which the held mode went from the time-tuned lap (tracking, < 0) to the
        chord controller (>= 0).
    tracking : ndarray of bool
        Per tick, whether the held mode tracked the lap.
    times : ndarray
        Field time of every tick.
    trace : list of (float, str, float, str, float, int)
        Per tick: field time, x's edge and position, y's, and the held mode (true positions).
    """

    events: list = dc_field(default_factory=list)
    min_separation: float = np.inf
    fallbacks: list = dc_field(default_factory=list)
    tracking: np.ndarray = dc_field(default_factory=lambda: np.zeros(0, bool))
    times: np.ndarray = dc_field(default_factory=lambda: np.zeros(0))
    trace: list = dc_field(default_factory=list)


def run_loop(word: str, dwell: float = 0.5, separation: float = 0.1, min_separation: float = 0.05,
             duration: float = 20.0, rate_hz: float = 200.0, time_scale: float = 1.0, delay: float = 0.0,
             stalls: Sequence[tuple[str, float, float]] = (), late_prob: float = 0.0, late_max: float = 0.0,
             seed: int = 0, start: Sequence[tuple[str, float]] = (("e1", 0.3), ("e2", 0.4)),
             validity: float = 0.5, extra: dict | None = None, offer_first: bool = False,
             horizon_periods: int = HORIZON_PERIODS, per_state: bool = False,
             stopping_distance: float = STOPPING_DISTANCE, holds: Sequence[tuple[str, float, float]] = (),
             report_velocities: bool = True) -> LoopResult:
    """Run the time-tuned pattern of ``word`` as the live system does, with timing faults.

    Parameters
    ----------
    word : str
        A monotone word.
    dwell, separation, min_separation : float
        tau, the lap's delta and the supervisor's least separation (its authorities keep it).
    duration : float
        Wall seconds of the loop (field time is ``time_scale`` times that).
    rate_hz, time_scale : float
        Control rate and field time units per second.
    delay : float
        Actuation delay (s), >= 0.
    stalls : sequence of (agv, start, duration)
        Vehicle stalls (``agv`` "x" or "y"; seconds).
    late_prob, late_max : float
        Random late steps: per tick and vehicle, the probability of a stall and its largest length (s).
    seed : int
        Seed of the random late steps.
    start : ((edge, position), (edge, position))
        Where x and y start.
    validity : float
        Expiry of a movement authority (s).
    extra : dict, optional
        Further supervisor parameters (for example ``pattern_swap``, ``pattern_lookahead``).
    offer_first : bool
        Order of a vehicle's tick. False (the default): it moves over the tick on the command it
        holds, then takes the commands that arrived (a command acts one tick after the state it
        answers, plus ``delay``). True: it takes them first, as `nodes.vehicle` does (its callback
        takes a command on arrival, the next tick moves on it over the whole time since the last
        tick), so a command that arrives within the tick acts from the state it answers.
    horizon_periods : int
        Control periods of travel a route covers (`HORIZON_PERIODS`, as `baselines.ros_period`).
    per_state : bool
        Step the supervisor on each vehicle's state as it comes and command that vehicle only (as
        `nodes.supervisor` does) instead of once per tick for both.
    stopping_distance : float
        Distance (edge lengths, > 0) in which the vehicles stop from full speed: their deceleration,
        and the supervisor's (`STOPPING_DISTANCE`, as `baselines.ros_period`).
    holds : sequence of (agv, start, duration)
        Vehicle holds (seconds): the vehicle publishes but stands, whatever its commands.
    report_velocities : bool
        Give the controller the reported velocities with the positions (as the supervisor does);
        False: positions only (the prediction then follows the motions last commanded alone).

    Returns
    -------
    LoopResult

    Raises
    ------
    ValueError
        For a negative delay, a stall of an unknown AGV, a probability outside [0, 1] or a
        stopping distance that is not positive.
    """
    from agv_graph_control.control.kinematics import Motion, VehicleKinematics
    from agv_graph_control.control.modes import make_controller
    from agv_graph_control.control.movement_authority import AuthorityLedger, grant, route_speeds
    from agv_graph_control.control.stamped_state import StampedState
    from agv_graph_control.graph import load_graph

    if delay < 0:
        raise ValueError(f"delay must be >= 0 s, got {delay}")
    if not 0.0 <= late_prob <= 1.0 or late_max < 0:
        raise ValueError(f"late_prob must be in [0, 1] and late_max >= 0, got {late_prob}, {late_max}")
    if not stopping_distance > 0:
        raise ValueError(f"stopping_distance must be > 0 (edge lengths), got {stopping_distance}")
    ids = ("x", "y")
    for kind, faults in (("stall", stalls), ("hold", holds)):
        for agv, _, length in faults:
            if agv not in ids or length < 0:
                raise ValueError(f"a {kind} is (agv 'x' or 'y', start, duration >= 0), got ({agv!r}, ..., {length})")
    graph = load_graph("Y")
    params = {"graph": graph, "agv_ids": list(ids), "dock_tol": 0.001, "goal": word, "dwell": float(dwell),
              "max_speed": float(time_scale), "time_scale": float(time_scale),
              "min_separation": float(min_separation), "dock_min_hold": 0.5 * float(dwell),
              "tuning": "time_optimal", "pattern_separation": float(separation), **(extra or {})}
    ctl = make_controller("pattern", params)
    ts = float(time_scale)
    decel = ts ** 2 / (2.0 * float(stopping_distance))
    dt = 1.0 / float(rate_hz)
    horizon = int(horizon_periods) * dt
    max_tick = max(5 * dt, 0.1)
    veh = {i: VehicleKinematics(graph, e, p, ts) for i, (e, p) in zip(ids, start)}
    ledger = {i: AuthorityLedger() for i in ids}
    rnd = random.Random(seed)
    last_tick = {i: 0.0 for i in ids}
    latest = {i: StampedState(i, veh[i].edge, veh[i].position, 0.0, 0.0) for i in ids}
    held = {i: veh[i].held_stamp for i in ids}
    inbox = {i: [] for i in ids}
    late_until = {i: -1.0 for i in ids}
    out = LoopResult()
    tracking, times = [], []
    was_tracking = None
    n = int(round(duration * rate_hz))

    def supervise(t, agvs):
        # one control step on the latest states, commanding ``agvs`` (as nodes/supervisor, per state)
        for i in ids:
            ledger[i].update(latest[i], held[i])
        res = ctl.step(ts * t, [(latest[i].edge, latest[i].position) for i in ids],
                       [latest[i].velocity / ts for i in ids] if report_velocities else None)
        out.events.extend((ts * t, int(e.index)) for e in res.events)
        top = max(max(abs(m.speed), abs(m.next_speed)) for m in res.motions)
        scale = ts if top <= 1.0 else ts / top
        for m, i in zip(res.motions, ids):
            if i not in agvs:
                continue
            j = "y" if i == "x" else "x"
            motion = Motion(m.edge, m.speed * scale, m.next_edge, m.next_speed * scale)
            claims = {j: ledger[j].claim(graph, latest[j], 0.0)}
            auth, mo = grant(graph, latest[i], motion, claims, float(min_separation), validity, decel, ts, horizon)
            ledger[i].record(auth)
            inbox[i].append((t + delay, auth, route_speeds(auth, mo)))

    for k in range(1, n + 1):
        t = k * dt
        for i in ids:
            if late_prob and t >= late_until[i] and rnd.random() < late_prob:
                late_until[i] = t + rnd.uniform(0.0, late_max)
            stalled = t < late_until[i] or any(a == i and s <= t < s + d for a, s, d in stalls)
            if stalled:
                continue
            v = veh[i]
            due = [c for c in inbox[i] if c[0] <= t]
            inbox[i] = [c for c in inbox[i] if c[0] > t]
            if offer_first:
                for _, auth, speeds in due:
                    v.offer(auth, speeds, t, decel)
            held_here = any(a == i and s <= t < s + d for a, s, d in holds)
            v.follow(min(t - last_tick[i], max_tick), decel, go=v.authority_valid(t) and not held_here)
            last_tick[i] = t
            if not offer_first:
                for _, auth, speeds in due:
                    v.offer(auth, speeds, t, decel)
            latest[i] = StampedState(i, v.edge, v.position, v.velocity, t)
            held[i] = v.held_stamp
            if per_state:
                supervise(t, [i])
        if not per_state:
            supervise(t, ids)
        true = ctl.separation([(veh[i].edge, veh[i].position) for i in ids])
        out.min_separation = min(out.min_separation, true)
        mode = ctl.live.mode
        trk = bool(mode is not None and int(np.asarray(mode).ravel()[0]) < 0)
        if was_tracking and not trk:
            out.fallbacks.append(ts * t)
        was_tracking = trk
        tracking.append(trk)
        times.append(ts * t)
        out.trace.append((ts * t, veh["x"].edge, veh["x"].position, veh["y"].edge, veh["y"].position,
                          -1 if mode is None else int(np.asarray(mode).ravel()[0])))
    out.tracking = np.array(tracking, bool)
    out.times = np.array(times)
    return out


def perturbation_cost(undisturbed: LoopResult, perturbed: LoopResult, after: float) -> float | None:
    """How much later the perturbed run's docking events come than the undisturbed run's (time units).

    The events of both runs (debounced) are paired in order; the cost is the time difference of
    the last pair, among pairs whose undisturbed event is after ``after`` (field time). None if the
    two runs do not dock the same symbols in the same order up to there, or no such pair exists.
    """
    from agv_graph_control.grammar.cycles import debounce_events

    a, b = debounce_events(undisturbed.events), debounce_events(perturbed.events)
    m = min(len(a), len(b))
    if m == 0 or [k for _, k in a[:m]] != [k for _, k in b[:m]]:
        return None
    pairs = [(ta, tb) for (ta, _), (tb, _) in zip(a[:m], b[:m]) if ta > after]
    if not pairs:
        return None
    ta, tb = pairs[-1]
    return float(tb - ta)


__all__ = ["LoopResult", "run_loop", "perturbation_cost", "STOPPING_DISTANCE", "HORIZON_PERIODS"]
