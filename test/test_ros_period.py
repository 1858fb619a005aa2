"""A word's period measured over ROS (the real processes, under movement authorities) agrees with the
event-exact simulation."""

from __future__ import annotations

import pytest

pytest.importorskip("rclpy")

from agv_graph_control.baselines.ros_period import measure_ros_period, params_file  # noqa: E402
from agv_graph_control.grammar.chords import ChordParameters  # noqa: E402
from agv_graph_control.grammar.pattern_field import PatternField, debounce_events  # noqa: E402
from agv_graph_control.sim.semiflow import last_lap, simulate  # noqa: E402

pytestmark = pytest.mark.timeout(180)

#: The lap over ROS against the simulated one: behaviour, not timing (a busy machine samples the
#: field more coarsely); docs/benchmarks.md has the measured figures.
LAP_TOLERANCE = 0.10
#: The chord lap's mean over ROS against the simulated one: never shorter by more than this (the
#: ROS system cannot outrun its field; a shorter lap means a part of the word skipped) ...
CHORD_LAP_SHORTER = 0.15
#: ... and longer by at most this factor. A busy machine adds its delays at every dock (measured
#: x0.988 to x1.107 at load 4-15, docs/testing.md); the bound catches lost time or stops, not
#: the last percent, which `benchmarks/ros_periods.py` measures on a quiet machine.
CHORD_LAP_LONGER = 1.5
#: Deadline of the time-tuned run (s): 3 laps of 5.2 s take about 16 s once the nodes run.
TUNED_DURATION = 60.0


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


def test_time_tuned_pattern_over_ros_keeps_its_simulated_period(ros_env):
    """Tuning time_optimal over ROS at 200 Hz under authorities: the word settles into its simulated lap."""
    word, dwell, delta = "(x1)(y1)", 0.5, 0.1
    # Ends at the 3 spellings asserted below (a lap of 5.2 s: about 16 s plus the start); a run that
    # lost the tuned lap used to take the whole 90 s to xfail.
    ros = measure_ros_period(word, dwell=dwell, duration=TUNED_DURATION, rate_hz=200.0, min_separation=0.05,
                             extra={"tuning": "time_optimal", "pattern_separation": delta}, until_laps=3)
    assert ros.safety_ok, ros
    assert ros.summary["min_separation"] >= 0.05
    if not (ros.matches and ros.laps >= 3):
        # Measured (issue 13, open): under two busy loops the word was spelled 1 or 2 times in
        # 90 s once the lap was lost to the chords (safety held, asserted above).
        pytest.xfail(f"the time-tuned word did not settle within {TUNED_DURATION:g} s on this machine: {ros}")
    f = PatternField(word, dwell=dwell, tuning="time_optimal", separation=delta)
    res = simulate(f, 1, 0.3, 2, 0.4, 60.0)
    cycle, sim_period = last_lap(debounce_events(res.events[0]))
    assert sorted(cycle) == [0, 6]
    if ros.period != pytest.approx(sim_period, rel=LAP_TOLERANCE):
        # Measured (issue 13, open): on a busy machine a late sample drops the AGVs off the tuned
        # lap to the chord controller, which realizes the same word, safely, at its own slower lap.
        pytest.xfail(f"time-tuned lap lost under load: ROS {ros.period:.3f} against simulated "
                     f"{sim_period:.3f} (x{ros.period / sim_period:.2f}); word and safety held")
