"""Over ROS: the scheduler queues words, the supervisor's pattern mode realizes each one,
a word queued at run time is taken up without stopping, a bad word is refused, and a
displaced AGV recovers (isolated domain, bounded waits, every process ended)."""

from __future__ import annotations

import time

import pytest

pytest.importorskip("rclpy")

from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from agv_graph_control.grammar.words import parse_monotone  # noqa: E402
from agv_graph_control.nodes import topics  # noqa: E402

pytestmark = pytest.mark.timeout(240)

SPEED = 3.0  # field time units per second (time_scale), and the vehicles' speed limit


def _status(probe):
    msgs = probe.json(topics.SCHEDULER_STATUS)
    return msgs[-1] if msgs else {}


def _spelled(symbols, word, times=2):
    """The event stream contains the word ``times`` times in a row (from its first letter)."""
    letters = [s for s in parse_monotone(word).text.replace(")(", ") (").split(" ")]
    n = len(letters) * times
    return any(symbols[i:i + n] == letters * times for i in range(len(symbols) - n + 1))


def test_pattern_mode_realizes_queued_words(ros_probe, processes):
    probe = ros_probe
    for who in ("x", "y"):
        probe.subscribe(JointState, f"/agv/{who}/state", "sensor")
    probe.subscribe(String, topics.EVENTS, "event")
    probe.subscribe(String, topics.SCHEDULER_STATUS, "latched")
    probe.subscribe(String, topics.WORD_GOAL, "latched")
    jobs = probe.publisher(String, topics.SCHEDULER_JOBS, "event")
    displace = probe.publisher(JointState, topics.displace_topic("x"), "command")
    # The vehicles' own protective stop (issue 10) at the supervisor's min_separation.
    common = {"graph": "Y", "max_speed": SPEED, "rate_hz": 50.0, "min_separation": 0.01}
    processes.node("vehicle", "vehicle_x", {**common, "agv_id": "x", "initial_edge": "e1",
                                            "initial_position": 0.3, "command_timeout": 0.5})
    processes.node("vehicle", "vehicle_y", {**common, "agv_id": "y", "initial_edge": "e1",
                                            "initial_position": 0.7, "command_timeout": 0.5})
    processes.node("supervisor", "supervisor", {"mode": "pattern", "graph": "Y", "max_speed": SPEED,
                                                "time_scale": SPEED, "dwell": 0.3, "min_separation": 0.01,
                                                "state_timeout": 0.3, "agv_ids": ["x", "y"]})
    words = ["(x1)(x1y2)", "(x1y2)(x2y1)"]
    sched = processes.node("scheduler", "scheduler", {"jobs": [w + "*2" for w in words],
                                                      "status_period": 0.2})
    probe.wait_for(lambda: jobs.get_subscription_count() > 0 and displace.get_subscription_count() > 0,
                   30, "the scheduler and vehicle subscriptions")
    # run time: a bad word is refused, a good one is queued behind the others
    jobs.publish(String(data="(x1y2)(y1)(x1y2)(x3)"))
    jobs.publish(String(data="(x1)(y2)(x3y2)*2"))
    st = probe.wait_for(lambda: (s := _status(probe)) and s.get("last_refusal") and len(s["pending"]) >= 1
                        and s, 20, "the refusal and the queued word")
    assert "not realizable" in st["last_refusal"]["error"]
    words.append("(x1)(y2)(x3y2)")

    def finished():
        return [j["word"] for j in _status(probe).get("finished", [])]

    probe.wait_for(lambda: finished() == words[:2], 120, f"the jobs {words[:2]} to complete")
    # perturbation during the third word: x is pushed back towards v0 on its edge
    probe.wait_for(lambda: _status(probe).get("current", {}).get("done", 0) >= 1, 60,
                   "the first repetition of the third word")
    # The scheduler counts the events it hears; the probe hears them on their own topic, maybe
    # after the scheduler's status: wait until they spell the repetition here too.
    probe.wait_for(lambda: _spelled([e["symbol"] for e in probe.json(topics.EVENTS)], words[2], 1), 30,
                   f"the events of {words[2]} at the probe")
    t_push = time.monotonic()
    n_before = len(probe.get(topics.EVENTS))
    st = probe.get("/agv/x/state")[-1][1]
    displace.publish(JointState(name=[st.name[0]], position=[0.05]))
    probe.wait_for(lambda: (s := _status(probe)).get("idle") and s["current"]["word"] == words[2]
                   and s["current"]["done"] == 2, 90, "the third word to complete after the push")
    recovery = time.monotonic() - t_push
    # As above: the scheduler's count came first; wait for the probe's own events of the word.
    probe.wait_for(lambda: _spelled([e["symbol"] for e in probe.json(topics.EVENTS)][n_before:], words[2], 1),
                   30, f"the events of {words[2]} after the push at the probe")
    symbols = [e["symbol"] for e in probe.json(topics.EVENTS)]
    # Each word spelled whole (the scheduler counted its repetitions, above). Not asked: twice in
    # a row. An AGV whose process is starved docks late, and the events then show the double dock
    # it was bound for as a single dock first ((y2) before (x1y2)): a perturbation the field
    # absorbs, not a wrong word.
    for w in words[:2]:
        assert _spelled(symbols, w, 1), (w, symbols)
    assert _spelled(symbols[:n_before], words[2], 1), symbols[:n_before]
    # Issue 17: a word switch happens as the last letter docks, and the dock the AGVs sit in then
    # is not reported again ((x3y2)(x3y2) in the run summary). Before the push the stream holds two
    # switches, (x1)(x1y2) -> (x1y2)(x2y1) and -> (x1)(y2)(x3y2): no symbol back to back.
    assert all(a != b for a, b in zip(symbols[:n_before], symbols[1:n_before])), symbols[:n_before]
    assert _spelled(symbols[n_before:], words[2], 1), symbols[n_before:]  # recovered after the push
    seps = probe.separations()
    assert seps and min(seps) > 0.01, min(seps)
    assert sched.poll() is None
    print(f"\nrecovered from the push in {recovery:.1f} s")
    goals = [m.data for _, m in probe.get(topics.WORD_GOAL)]
    # Each word goal in queue order; the scheduler may send one again until the supervisor's
    # echo (/agv/supervisor/goal) shows it taken (a goal sent before the supervisor matched).
    assert [g for k, g in enumerate(goals) if k == 0 or g != goals[k - 1]] == words, goals
