"""A word's period measured over ROS (the real processes, under movement authorities) agrees with the
event-exact simulation."""

from __future__ import annotations

import pytest

pytest.importorskip("rclpy")

from agv_graph_control.baselines.ros_period import measure_ros_period, out_of_order, params_file  # noqa: E402
from agv_graph_control.patterns.chords import ChordParameters  # noqa: E402
from agv_graph_control.patterns.pattern_field import PatternField, debounce_events  # noqa: E402
from agv_graph_control.patterns.time_tuned import TimeTunedField  # noqa: E402
from agv_graph_control.grammar.words import parse_monotone  # noqa: E402
from agv_graph_control.sim.semiflow import last_lap, simulate  # noqa: E402

pytestmark = pytest.mark.timeout(180)

#: The chord lap's mean over ROS against the simulated one: never shorter by more than this (the
#: ROS system cannot outrun its field; a shorter lap means a part of the word skipped) ...
CHORD_LAP_SHORTER = 0.15
#: ... and longer by at most this factor. A busy machine adds its delays at every dock (measured
#: x0.988 to x1.107 at load 4-15, docs/testing.md); the bound catches lost time or stops, not
#: the last percent, which `benchmarks/ros_periods.py` measures on a quiet machine.
CHORD_LAP_LONGER = 1.5
#: Deadline of the time-tuned run (s): 3 laps of 5.2 s take about 16 s once the nodes run (it ends
#: then); a lap lost to the chords under load has taken 42 s.
TUNED_DURATION = 90.0
#: How much shorter than the dwell the odd recorded stay may be (s): the supervisor starts a letter's
#: dwell when the docked state reaches it, which a busy machine delays by tens of milliseconds.
LATE_STATE = 0.25


def test_params_file_is_a_runner_config():
    import yaml

    doc = yaml.safe_load(params_file("(x1)(y1)", 0.5, 2.0, 50.0, 0.02))
    assert set(doc) == {"/**", "vehicle_x", "vehicle_y", "supervisor"}
    sup = doc["supervisor"]["ros__parameters"]
    assert sup["mode"] == "pattern" and sup["goal"] == "(x1)(y1)" and sup["time_scale"] == 2.0
    # One deceleration for the vehicles and the supervisor; routes of 8 control periods.
    assert doc["/**"]["ros__parameters"]["deceleration"] == pytest.approx(4.0 / (2 * 0.0025))
    assert sup["authority_horizon"] == pytest.approx(8 / 50.0)
    # A single dock is a letter once held half the dwell (transients of a busy machine are shorter).
    assert sup["dock_min_hold"] == pytest.approx(0.25)
    plain = yaml.safe_load(params_file("(x1)(y1)", 0.5, 2.0, 50.0, 0.02, stopping_distance=None,
                                       authority_horizon=None))
    assert "deceleration" not in plain["/**"]["ros__parameters"]
    assert "authority_horizon" not in plain["supervisor"]["ros__parameters"]


# `extended`: a measure more than a check (benchmarks/ros_periods.py prints it); the degenerate words
# below check a word spelled over ROS in order in CI.
@pytest.mark.extended
def test_ros_period_matches_simulation(ros_env):
    """The chord controller's lap over ROS is its event-exact simulated lap (busy machine included).

    Measured, not timed: the lap is the mean over the run of back-to-back spellings, in the
    supervisor's field time. time_scale 1 keeps the delays of a busy machine (tens of ms) small in
    field time; the routes are the supervisor's default (the whole validity), so that a late
    command does not stop a vehicle (the 8-period routes of the time-tuned harness stopped them
    15 % of the time under load, laps +16 %); a single dock is a letter only when held half the
    dwell (a pair's departure commands taken 80 ms apart left one AGV docked alone).
    """
    word, dwell = "(x1)(x1y2)", 0.5
    # Ends at 3 back-to-back spellings (the 2 laps whose mean is compared), the count asserted below.
    ros = measure_ros_period(word, dwell=dwell, duration=75.0, time_scale=1.0, rate_hz=200.0, until_laps=3,
                             authority_horizon=None)
    assert ros.safety_ok, ros
    assert ros.matches and ros.settled >= 3, ros
    # the same controller (the supervisor's live-control parameters), simulated event-exactly
    f = PatternField(word, dwell=dwell, parameters=ChordParameters.for_live_control())
    res = simulate(f, 1, 0.3, 2, 0.4, 30.0)
    cycle, sim_period = last_lap(debounce_events(res.events[0]))
    assert sorted(cycle) == [0, 1]
    print(f"chord lap over ROS {ros.period:.3f} (laps {ros.summary['lap_times']}) against simulated "
          f"{sim_period:.3f}: x{ros.period / sim_period:.3f}; {ros.summary['duration']} s")
    assert (1.0 - CHORD_LAP_SHORTER) * sim_period <= ros.period <= CHORD_LAP_LONGER * sim_period, \
        (ros.period, sim_period, ros)


# `extended`: the degenerate words below run tuning time_optimal over ROS at 200 Hz too (safety, order,
# progress), and test_ros_safety.py its (x1)(y1) safety on a busy machine.
@pytest.mark.extended
def test_time_tuned_pattern_over_ros_is_safe_and_spells_its_word(ros_env):
    """Tuning time_optimal over ROS at 200 Hz under authorities: what a busy machine still guarantees.

    Safety (no recorded state closer than min_separation), the word's order (every docking after
    the first letter is the word's next letter) and progress (the word spelled in full at least once: under
    two busy loops a lap lost to the chords has taken 42 s).
    The lap's length is not asserted: the tuned lap keeps the AGVs exactly delta apart at its swaps
    and the tracking tube is 0.2 delta, which a vehicle 40 ms late at full speed leaves; the pair
    then runs part of a lap on the chord controller (the same word, slower) until it is captured
    back at a dock. On a busy machine states and commands are that late often (docs/ros.md), so
    the period is a benchmark figure (`benchmarks/ros_periods.py`, docs/benchmarks.md), printed here.
    """
    word, dwell, delta = "(x1)(y1)", 0.5, 0.1
    ros = measure_ros_period(word, dwell=dwell, duration=TUNED_DURATION, rate_hz=200.0, min_separation=0.05,
                             extra={"tuning": "time_optimal", "pattern_separation": delta}, until_laps=3)
    assert ros.safety_ok, ros
    assert ros.summary["min_separation"] >= 0.05, ros
    letters = parse_monotone(word).letters
    assert not out_of_order(ros.events, letters), (out_of_order(ros.events, letters), ros)
    assert ros.laps >= 1, ros
    tuned = TimeTunedField(word, dwell=dwell, separation=delta).period
    lap = "no settled lap" if ros.period is None else f"lap {ros.period:.3f} = x{ros.period / tuned:.3f} the tuned {tuned:g}"
    print(f"time-tuned {word} over ROS: {ros.laps} spellings in {ros.summary['duration']} s, {lap} "
          f"(laps {ros.summary['lap_times']}), least separation {ros.summary['min_separation']:.3f}")


def _stays(path: str, tol: float = 1e-3, gap: float = 0.012) -> list[tuple[str, float]]:
    """(symbol, duration) of every docked stay in a recording, read from the vehicles' stamped states;
    a stay next to a gap of the record (no state for ``gap`` s) is left out (its ends are unknown),
    and so is the first (it began before the record: `agv run --record` holds the motion until the
    recorder hears every vehicle, so the record starts with the AGVs standing at their starts)."""
    import json

    states = []
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            r = json.loads(line)
            if r.get("kind") == "vehicle_state":
                states.append(r)
    states.sort(key=lambda r: r["stamp"])
    cur, sym, since, prev, gap_before, out = {}, None, None, None, True, []
    for r in states:
        t = r["stamp"]
        hole = prev is not None and t - prev > gap
        prev = t
        cur[r["agv_id"]] = r
        if len(cur) < 2:
            continue
        docked = "".join(a + cur[a]["edge"][1] for a in sorted(cur) if cur[a]["position"] >= 1.0 - tol)
        if docked != sym:
            if sym and since is not None and not (hole or gap_before):
                out.append((sym, t - since))
            sym, since, gap_before = docked, t, hole
    return out


@pytest.mark.parametrize("word", ["(x1)(x1y2)(y2)", "(x3)(x3y1)(y1)"])
def test_a_degenerate_word_over_ros_is_spelled_in_order(ros_env, word, tmp_path):
    """A degenerate word (its letters at one corner) over ROS, as the ROS column runs it (with
    `pattern_lookahead` set): the pair spells it in order, back to back, safely, every letter held for
    the dwell. Before, the corner lap's undocked AGV (0.0025 short of its dock) was run in at full speed
    and the out-of-turn double dock held for a dwell: the supervisor reported (x1y2)(x1)(x1y2)(y2)... and
    never the word; then, with prediction on the corner lap, (x3) of (x3)(x3y1)(y1) lasted 0.44 of tau
    0.5 behind an unplanned (x3y1) (docs/grammar.md, "Predictive commands" (iv), (v))."""
    dwell, delta = 0.5, 0.1
    rec = str(tmp_path / "run.jsonl")
    ros = measure_ros_period(word, dwell=dwell, duration=60.0, rate_hz=200.0, min_separation=0.02,
                             extra={"tuning": "time_optimal", "pattern_separation": delta,
                                    "pattern_lookahead": 0.0075}, until_laps=4, keep_recording=rec)
    assert ros.safety_ok, ros
    letters = parse_monotone(word).letters
    assert not out_of_order(ros.events, letters), (out_of_order(ros.events, letters), ros.events)
    assert ros.matches and ros.settled >= 4, ros
    # Every visit (a stay of more than two control periods: a swap passes in one) lasts the dwell to a
    # period of the vehicles' 200 Hz ticks, but for the odd one a busy machine shortens: the supervisor
    # times the dwell from a docked state that reached it late (0.484, 0.414 and 0.384 once each in
    # loaded runs). The defect this guards against cut a third of the stays to 0.44.
    visits = sorted(d for _, d in _stays(rec) if d > 0.0101)
    short = [d for d in visits if d < dwell - 0.005]
    assert len(visits) >= 4, visits
    assert len(short) <= max(1, len(visits) // 8) and min(visits) >= dwell - LATE_STATE, (short, visits)
    print(f"{word} over ROS: laps {ros.summary['lap_times']}, {ros.summary['duration']} s, "
          f"stays {min(visits):.4f}-{max(visits):.4f}")
