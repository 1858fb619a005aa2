"""Issue 17: the user inputs take what `ros2 topic pub` sends, refusals are on topics, no 'None'.

`ros2 topic pub` publishes RELIABLE + VOLATILE; the tests publish with exactly that QoS from an
rclpy node, wait for a subscriber as `ros2 topic pub` does, and check the effect on the nodes'
own status topics. The nodes run under namespaces (one per system), so that the scheduler,
the pattern supervisor and the navigate supervisor share one domain without cross-talk.
"""

from __future__ import annotations

from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from agv_graph_control.nodes.common import QOS

REPO = Path(__file__).resolve().parents[1]

#: What `ros2 topic pub` offers (Jazzy ros2cli): reliable, volatile, keep last.
TOPIC_PUB_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE)


def _latest(probe, topic):
    got = probe.json(topic)
    return got[-1] if got else None


def _topic_pub(probe, topic, text, done, what, timeout=30.0):
    """`ros2 topic pub TOPIC std_msgs/msg/String "{data: TEXT}"`: wait for a subscriber, publish
    (again each few seconds, as `ros2 topic pub` does at its rate) until ``done()``."""
    pubs = probe.__dict__.setdefault("_volatile_publishers", {})
    if topic not in pubs:
        pubs[topic] = probe.create_publisher(String, topic, TOPIC_PUB_QOS)
    pub = pubs[topic]
    probe.wait_for(lambda: pub.get_subscription_count() > 0, 30.0, f"a subscriber on {topic}")
    for _ in range(int(timeout / 5.0)):
        pub.publish(String(data=text))
        try:
            return probe.wait_for(done, 5.0, what)
        except TimeoutError:
            continue
    return probe.wait_for(done, 1.0, what)


def test_goals_and_jobs_from_a_volatile_publisher(ros_env, processes):
    from agv_graph_control.testing import SystemProbe

    # A scheduler first, its supervisor later: the supervisor's volatile goal subscription
    # misses the latched word goal, and the scheduler resends it when the echo lacks it.
    processes.start(_node("scheduler", "w", {"jobs": ["(x1)(y2)(x3y2)*3"]}), "scheduler")
    word = SystemProbe(("x", "y"), node_name="probe_w", namespace="w")
    nav = SystemProbe(("x", "y"), node_name="probe_n", namespace="n")
    try:
        word.subscribe(String, "/agv/supervisor/goal", "latched")
        nav.subscribe(String, "/agv/supervisor/goal", "latched")
        diagnostics = []
        nav.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, QOS["diagnostics"])
        word.wait_for(lambda: _latest(word, "/agv/scheduler/status"), 30.0, "the scheduler's status")
        processes.start(_node("supervisor", "w", {"mode": "pattern", "dwell": 0.5}), "supervisor_w")
        processes.start(_node("supervisor", "n", {"mode": "navigate", "goal": "x=e1:0.6,y=e3:0.3"}),
                        "supervisor_n")
        echo = word.wait_for(lambda: (_latest(word, "/agv/supervisor/goal") or {}).get("goal") == "(x1)(y2)(x3y2)"
                             and _latest(word, "/agv/supervisor/goal"), 30.0,
                             "the pattern supervisor taking the scheduler's word goal")
        assert echo["last_refusal"] is None

        # A job, as `ros2 topic pub --once /agv/scheduler/jobs ...` sends it: queued.
        pub = word.create_publisher(String, "agv/scheduler/jobs", TOPIC_PUB_QOS)
        word.wait_for(lambda: pub.get_subscription_count() > 0, 30.0, "the scheduler's jobs subscription")
        pub.publish(String(data="(x1)(x3)(x2)*2"))
        word.wait_for(lambda: any(j["word"] == "(x1)(x3)(x2)" for j in
                                  (_latest(word, "/agv/scheduler/status") or {}).get("pending", [])),
                      30.0, "the job queued")

        # Word goals straight to the supervisor: a good one is taken, a bad one refused on topics.
        _topic_pub(word, "agv/word_goal", "(x1y2)(x2y1)",
                   lambda: (_latest(word, "/agv/supervisor/goal") or {}).get("goal") == "(x1y2)(x2y1)",
                   "the word goal taken")
        _topic_pub(word, "agv/word_goal", "(x1)(x1)",
                   lambda: ((_latest(word, "/agv/supervisor/goal") or {}).get("last_refusal") or {}).get("goal")
                   == "(x1)(x1)", "the bad word refused")
        refusal = _latest(word, "/agv/supervisor/goal")["last_refusal"]
        assert "refused by mode pattern" in refusal["reason"]
        cs = word.wait_for(lambda: (word.cspace() or {}).get("last_refusal") and word.cspace(), 30.0,
                           "the refusal on /agv/cspace")
        assert cs["last_refusal"]["goal"] == "(x1)(x1)" and cs["accepted_goal"] == "(x1y2)(x2y1)"

        # Navigation goals: taken; a bad one refused with the reason and the input.
        _topic_pub(nav, "agv/nav_goal", "x=e2:0.5,y=e3:0.5",
                   lambda: (_latest(nav, "/agv/supervisor/goal") or {}).get("goal") == "x=e2:0.5,y=e3:0.5",
                   "the navigation goal taken")
        _topic_pub(nav, "agv/nav_goal", "x=e9:0.5,y=e3:0.5",
                   lambda: (_latest(nav, "/agv/supervisor/goal") or {}).get("refusals", 0) >= 1,
                   "the bad navigation goal refused")
        echo = _latest(nav, "/agv/supervisor/goal")
        assert echo["goal"] == "x=e2:0.5,y=e3:0.5" and echo["last_refusal"]["goal"] == "x=e9:0.5,y=e3:0.5"

        def nav_status():
            for arr in list(diagnostics):
                for st in arr.status:
                    values = {kv.key: kv.value for kv in st.values}
                    if st.name == "agv_graph_control/n/supervisor" and values.get("goal_refusals") == "1":
                        return values
            return None

        values = nav.wait_for(nav_status, 30.0, "the refusal on /diagnostics")
        assert "x=e9:0.5,y=e3:0.5" in values["last_refusal"] and "e9" in values["last_refusal"]
        # No vehicle runs: the latencies are missing, and say so without the word None.
        assert values["step_latency_ms_p50"] == "n/a"
        assert not [(st.name, kv.key) for arr in diagnostics for st in arr.status for kv in st.values
                    if kv.value == "None"]
        # Both supervisors report, each under its namespace (the second may come a period later).
        names = {"agv_graph_control/n/supervisor", "agv_graph_control/w/supervisor"}
        nav.wait_for(lambda: {st.name for arr in list(diagnostics) for st in arr.status} >= names, 30.0,
                     "diagnostics from both supervisors")
        assert {st.name for arr in list(diagnostics) for st in arr.status} == names
        assert not processes.dead(), [p.describe() for p in processes.dead()]
    finally:
        word.close()
        nav.close()


def _node(kind, namespace, params):
    from agv_graph_control.process_client import node_command

    return node_command(kind, kind, params=params) + ["-r", f"__ns:=/{namespace}"]


def test_the_scheduler_logs_progress_in_words():
    from agv_graph_control.grammar.jobs import JobQueue
    from agv_graph_control.nodes.scheduler import SchedulerNode

    class Fake:
        progress_text = SchedulerNode.progress_text

    word = "(x1)(y2)(x3y2)"
    f = Fake()
    f.queue = JobQueue(1)
    f.queue.submit(f"{word}*1")
    f.queue.submit("(x1y2)(x2y1)*2")
    changes = []
    for s in ("(x1)", "(y2)", "(x3y2)"):
        changes = f.queue.on_event(s)
    assert changes == ["repetition", "job_done", "next_job"]
    text = f.progress_text(changes)
    assert text == f"job 1 {word}: repetition 1 of 1 done; job complete, next job 2: (x1y2)(x2y1) x2"
    assert "job_done" not in text and "next_job" not in text


def test_the_navigate_demo_runs(ros_env, processes, ros_probe, tmp_path):
    """config/navigate_demo.yaml, as `agv run config/navigate_demo.yaml` runs it: the AGVs head
    for the goal of the supervisor's section, apart."""
    import json
    import signal
    import sys

    rec = tmp_path / "nav.jsonl"
    # --duration is only a deadline: the run is ended (Ctrl-C) once the probe has seen Phi fall,
    # not after a fixed time that a busy machine may spend starting the nodes.
    p = processes.start([sys.executable, "-m", "agv_graph_control.cli.main", "run", str(REPO / "config" / "navigate_demo.yaml"),
                         "--duration", "200", "--no-monitor", "--json", "--record", str(rec)], "navigate_demo")

    def recorded_phi():
        # The runner's recorder flushes every line; its own subscription may match after the
        # probe's on a busy machine, so the run ends only once the recording holds the fall too.
        from agv_graph_control.recording import read_recording_so_far

        got = read_recording_so_far(rec)
        return [] if got is None else [r["phi"] for r in got.of_kind("cspace") if r.get("phi") is not None]

    def phi_fell():
        phi = [d["Phi"] for d in ros_probe.json("/agv/cspace") if d.get("Phi") is not None]
        seen = recorded_phi()
        return (len(phi) > 10 and phi[-1] < 0.25 * phi[0] and len(seen) > 10 and seen[-1] < 0.5 * seen[0])

    def running():
        if p.poll() is not None:
            raise RuntimeError(f"agv run ended early: {p.describe()}")

    ros_probe.check = running
    ros_probe.wait_for(phi_fell, 120.0, "Phi on /agv/cspace to fall to a quarter, and to half in the recording")
    ros_probe.check = None
    p.send_signal(signal.SIGINT)
    assert p.wait(60.0) == 0, p.log()
    summary = json.loads(next(line for line in p.log().splitlines() if line.startswith("{")))
    assert summary["failure"] is None and not summary["safety_violated"]
    # The navigation function (Phi of the recorded cspace) falls as the AGVs near the goal.
    phi = [r["phi"] for r in map(json.loads, rec.read_text().splitlines())
           if r.get("kind") == "cspace" and r.get("phi") is not None]
    assert len(phi) > 10 and phi[-1] < 0.5 * phi[0], phi[::10]
