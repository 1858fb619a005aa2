"""The scheduler node over ROS: queue from parameters and topic, counting, refusals (isolated domain)."""

import json

import pytest

pytest.importorskip("rclpy")

from std_msgs.msg import String  # noqa: E402

from agv_graph_control.nodes import topics  # noqa: E402


def _status(probe):
    msgs = probe.json(topics.SCHEDULER_STATUS)
    return msgs[-1] if msgs else None


def test_scheduler_counts_advances_and_refuses(ros_probe, processes):
    probe = ros_probe
    probe.subscribe(String, topics.WORD_GOAL, "latched")
    probe.subscribe(String, topics.SCHEDULER_STATUS, "latched")
    events = probe.publisher(String, topics.EVENTS, "event")
    jobs = probe.publisher(String, topics.SCHEDULER_JOBS, "event")
    proc = processes.node("scheduler", "scheduler", {"jobs": ["(x1)(y1)*2", "x1y2 x2y1"],
                                                      "status_period": 0.2})
    probe.wait_for(lambda: probe.get(topics.WORD_GOAL), 60, "the first word goal")  # includes the start
    assert probe.get(topics.WORD_GOAL)[-1][1].data == "(x1)(y1)"
    probe.wait_for(lambda: events.get_subscription_count() > 0 and jobs.get_subscription_count() > 0,
                   30, "the scheduler's subscriptions")

    def send(symbol):
        events.publish(String(data=json.dumps({"symbol": symbol, "k": 0, "t": 0.0, "inferred": False})))

    # a transient symbol, then two spellings of (x1)(y1): the job completes and the queue advances
    for s in ["(x3)", "(y1)", "(x1)", "(y1)", "(x1)", "(x2)", "(x1)", "(y1)"]:
        send(s)
    probe.wait_for(lambda: probe.get(topics.WORD_GOAL)[-1][1].data == "(x1y2)(x2y1)", 30,
                   "the second word goal")
    st = probe.wait_for(lambda: (s := _status(probe)) and s["finished"] and s, 30, "status with a finished job")
    assert st["finished"][0]["word"] == "(x1)(y1)" and st["finished"][0]["done"] == 2
    assert st["current"]["word"] == "(x1y2)(x2y1)"

    # a word that is not realizable at run time is refused with the grammar's message; nothing is lost
    jobs.publish(String(data="(x1y2)(y2)(x3)(x1y2)(x2)"))
    jobs.publish(String(data="(x1)(x3)(x2)*3"))
    st = probe.wait_for(lambda: (s := _status(probe)) and s["last_refusal"] and s["pending"] and s, 30,
                        "the refusal and the queued job")
    assert "not realizable" in st["last_refusal"]["error"]
    assert st["last_refusal"]["suggestions"]
    assert st["current"]["word"] == "(x1y2)(x2y1)" and st["pending"][0]["word"] == "(x1)(x3)(x2)"
    assert st["pending"][0]["repetitions"] == 3 and st["refused"] == 1
    assert proc.poll() is None


def test_scheduler_refuses_a_bad_job_parameter(processes, ros_env):
    proc = processes.node("scheduler", "scheduler", {"jobs": ["(x1y2)(y1)(x1y2)(x3)"]})
    assert proc.wait(timeout=30) == 2
    assert "not realizable" in processes.log(proc)
