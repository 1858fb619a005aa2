"""Multi-process integration tests of the ROS system (isolated domain, bounded waits).

Each node runs as its own OS process; a probe node in the test process listens
on the documented topics. Every process is ended by its PID in teardown.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time

import pytest

from agv_graph_control.control.stamped_state import SeparationWatch, StampedState
from agv_graph_control.graph import load_graph

pytestmark = pytest.mark.timeout(180)

Y = load_graph("Y")


def _separations(probe, ids=("x", "y")) -> list[float]:
    """Every separation of the probe's states, each judged at its own stamp against the other AGV
    interpolated around it (`SeparationWatch`, as the supervisor and the monitor judge it); pairing
    the latest states by receipt time would read a state delivered late as a near miss."""
    from agv_graph_control.nodes.common import stamp_seconds

    states = sorted((StampedState(i, m.name[0], m.position[0], m.velocity[0] if m.velocity else 0.0,
                                  stamp_seconds(m.header.stamp))
                     for i in ids for _, m in probe.get(f"/agv/{i}/state")), key=lambda s: s.stamp)
    watch = SeparationWatch(Y)
    return [d for d in map(watch.add, states) if not math.isinf(d)]


def _near_miss(probe, ids=("x", "y"), around: int = 6) -> str:
    """The states around the least separation of `_separations`, for a failure's message:
    each state as (AGV, edge, position, velocity, stamp, receipt time) and the separation judged
    with it, so that a true near miss and a stale or foreign state can be told apart."""
    from agv_graph_control.nodes.common import stamp_seconds

    rows = sorted(((stamp_seconds(m.header.stamp), t, i, m.name[0], m.position[0],
                    m.velocity[0] if m.velocity else 0.0) for i in ids for t, m in probe.get(f"/agv/{i}/state")))
    watch = SeparationWatch(Y)
    judged = [watch.add(StampedState(i, e, p, v, st)) for st, _, i, e, p, v in rows]
    if not judged:
        return "no states"
    k = min(range(len(judged)), key=judged.__getitem__)
    t0 = rows[0][0]
    lines = [f"{i} {e}:{p:.4f} v {v:+.3f} stamp {st - t0:.3f} received {t - rows[0][1]:.3f} -> {d:.4f}"
             for (st, t, i, e, p, v), d in zip(rows[max(0, k - around):k + around], judged[max(0, k - around):k + around])]
    counts = {i: probe.count_publishers(f"/agv/{i}/state") for i in ids}
    return f"least {judged[k]:.4f} at state {k} of {len(rows)}; publishers now {counts}:\n" + "\n".join(lines)


def _consecutive(ks) -> bool:
    return all((k1 - k0) % 12 == 1 for k0, k1 in zip(ks, ks[1:]))


def _listen(probe, ids=("x", "y")):
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    for i in ids:
        probe.subscribe(JointState, f"/agv/{i}/state", "sensor")
        probe.subscribe(String, f"/agv/{i}/status", "latched")
    probe.subscribe(String, "/agv/events", "event")
    probe.subscribe(String, "/agv/cspace", "latched")


def _summary(log: str) -> dict:
    """The ``agv run --json`` summary: the last line of its output that is a JSON object."""
    for line in reversed(log.strip().splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    raise AssertionError(f"no JSON summary in the runner's output:\n{log[-2000:]}")


def test_runner_circulating_demo_docks_the_twelve_symbols_in_order(ros_probe, processes, tmp_path):
    _listen(ros_probe)
    runner = processes.start([sys.executable, "-m", "agv_graph_control.cli.main", "run", "circulating",
                              "--json", "--log-dir", str(tmp_path / "logs"),
                              "--record", str(tmp_path / "run.jsonl")], "agv_run")
    # Until 14 docking events (a whole lap and two more) instead of a fixed duration, at the probe
    # and in the runner's recording: the runner's own monitor is another subscriber, which may
    # match and receive later than the probe (it records each event as it counts it).
    from agv_graph_control.recording import read_recording_so_far

    def recorded_events() -> int:
        rec = read_recording_so_far(tmp_path / "run.jsonl")
        return 0 if rec is None else len(rec.of_kind("event"))

    ros_probe.wait_for(lambda: len(ros_probe.events()) >= 14 and recorded_events() >= 14, 120.0,
                       "14 docking events at the probe and in the runner's recording")
    assert processes.end(runner, signal.SIGINT, timeout=30.0) == 0, processes.log(runner)
    summary = _summary(processes.log(runner))
    assert summary["ended_by"] == "signal SIGINT"
    # The runner counted up to its SIGINT; the probe's last ones may still be on their way.
    ros_probe.wait_for(lambda: len(ros_probe.events()) >= summary["docking_events"], 30.0,
                       f"the runner's {summary['docking_events']} docking events at the probe")
    ks = [e["index"] for e in ros_probe.json("/agv/events")]
    assert len(ks) >= 14, ks
    assert _consecutive(ks), ks
    assert set(ks) == set(range(12))
    assert 14 <= summary["docking_events"] <= len(ks), (summary["docking_events"], len(ks))
    assert not summary["safety_violated"]
    # A protective stop may only come from a stale state (a starved process on a loaded
    # machine), never from the separation: the circulating flow keeps the AGVs apart.
    stops = [json.loads(line) for line in (tmp_path / "run.jsonl").read_text().splitlines()[1:]]
    reasons = {r.get("reason") for r in stops if r.get("kind") == "protective_stop" and r.get("active")}
    assert all("stale" in str(r) for r in reasons), reasons
    seps = _separations(ros_probe)
    assert len(seps) > 100  # 14 docking events take seconds of states at 50 Hz (thousands)
    assert min(seps) >= summary["min_separation_allowed"], _near_miss(ros_probe)
    # The summary also counts the supervisor's view of every control step since the start.
    assert summary["min_separation_allowed"] <= summary["min_separation"] <= min(seps) + 0.05
    from agv_graph_control.recording import read_recording

    rec = read_recording(tmp_path / "run.jsonl")
    recorded, heard = [label for _, label in rec.events()], [e["symbol"] for e in ros_probe.json("/agv/events")]
    assert len(recorded) == summary["docking_events"]
    # The same events in the same order (the probe heard on after the runner's SIGINT).
    assert len(recorded) >= 14 and heard[:len(recorded)] == recorded, (recorded, heard)
    assert set(rec.agv_ids()) == {"x", "y"}
    # The recording has the start: the supervisor waits for the recorder (its start gate), so each
    # AGV's first recorded state is where the config starts it, at rest (before: up to 2.3 s of
    # motion were missing in 6 of 8 runs).
    first = {}
    for r in stops:
        if r.get("kind") == "vehicle_state":
            first.setdefault(r["agv_id"], (r["edge"], round(r["position"], 6), r["velocity"]))
    assert first == {"x": ("e1", 0.2, 0.0), "y": ("e1", 0.6, 0.0)}, first


def _state(probe, who):
    msgs = probe.get(f"/agv/{who}/state")
    return msgs[-1][1] if msgs else None


def _stopped_since(probe, who, t0):
    """True when every state of ``who`` received in the last 0.2 s (and after t0) has speed 0."""
    now = time.monotonic()
    recent = [m for t, m in probe.get(f"/agv/{who}/state") if t > max(t0, now - 0.2)]
    return len(recent) >= 3 and all(m.velocity[0] == 0.0 for m in recent)


def test_vehicle_killed_restarted_and_supervisor_killed(ros_probe, processes, tmp_path):
    _listen(ros_probe)
    state_timeout, command_timeout, min_sep = 0.3, 0.5, 0.1
    files = {i: str(tmp_path / f"{i}.json") for i in "xy"}
    vparams = {i: {"agv_id": i, "graph": "Y", "initial_edge": "e1", "initial_position": p,
                   "rate_hz": 50.0, "command_timeout": command_timeout, "state_file": files[i]}
               for i, p in (("x", 0.2), ("y", 0.6))}
    sparams = {"mode": "circulating", "agv_ids": ["x", "y"], "state_timeout": state_timeout,
               "min_separation": min_sep, "rate_hz": 50.0}
    processes.node("vehicle", "vehicle_x", vparams["x"])
    py = processes.node("vehicle", "vehicle_y", vparams["y"])
    sup = processes.node("supervisor", "supervisor", sparams)
    probe = ros_probe
    probe.wait_for(lambda: len(probe.get("/agv/events")) >= 3, 90.0, "three docking events")

    # The monitor, as a script would use it.
    res = subprocess.run([sys.executable, "-m", "agv_graph_control.cli.main", "monitor", "--once",
                          "--json", "--timeout", "40"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    snap = json.loads(res.stdout)
    assert set(snap["agvs"]) == {"x", "y"}
    # States stream (50 Hz sent; the monitor's receipt rate on a busy machine is lower).
    assert all(a["rate_hz"] > 5.0 for a in snap["agvs"].values()), snap["agvs"]
    assert snap["cspace"]["mode"] == "circulating"
    # A stop may only be the stale-state one (state_timeout 0.3 s: a starved process on a busy
    # machine); without it both vehicles move, or one stands docked at the end of its edge, held
    # there by its authority (`waiting`, HELD_AFTER at rest).
    if snap["stop"] is None:
        assert all(a["status"] == "moving" or (a["status"] == "waiting" and a["position"] in (0.0, 1.0))
                   for a in snap["agvs"].values()), snap["agvs"]
    else:
        assert "stale" in snap["stop"], snap["stop"]
    assert snap["events"] >= 3

    # Diagnostics and markers, as rqt and RViz would see them.
    from diagnostic_msgs.msg import DiagnosticArray
    from visualization_msgs.msg import MarkerArray

    probe.subscribe(DiagnosticArray, "/diagnostics", "diagnostics")
    probe.subscribe(MarkerArray, "/agv/markers", "latched")
    names = lambda: {st.name for _, m in probe.get("/diagnostics") for st in m.status}  # noqa: E731
    probe.wait_for(lambda: {"agv_graph_control/supervisor", "agv_graph_control/vehicle/x",
                            "agv_graph_control/vehicle/y"} <= names(), 30.0, "diagnostics of every node")
    probe.wait_for(lambda: probe.get("/agv/markers"), 30.0, "markers")
    labels = {mk.text for mk in probe.get("/agv/markers")[-1][1].markers if mk.ns == "agv_label"}
    assert labels == {"x", "y"}

    # Kill y: the supervisor stops x for y's stale state (the latency, measured at the probe's
    # receipt, is printed: on a busy machine it is the scheduler's, not the supervisor's).
    processes.end(py, signal.SIGKILL)
    t_kill = time.monotonic()
    probe.wait_for(lambda: "stale" in str((probe.json("/agv/cspace") or [{}])[-1].get("stop")),
                   30.0, "the supervisor's stale-state stop")
    probe.wait_for(lambda: _stopped_since(probe, "x", t_kill), 30.0, "x to stop")
    t_stop = min(t for t, m in probe.get("/agv/x/state") if t > t_kill and m.velocity[0] == 0.0)
    print(f"\nx at rest {t_stop - t_kill:.3f} s after y was killed (state_timeout {state_timeout:g} s)")
    stop = probe.json("/agv/cspace")[-1]
    assert "y" in stop["stop"] and stop["stops"] >= 1
    # ... and keeps it at rest: the next ten states of x are where it stopped.
    n_x = len(probe.get("/agv/x/state"))
    x_hold = probe.get("/agv/x/state")[-1][1].position[0]
    probe.wait_for(lambda: len(probe.get("/agv/x/state")) >= n_x + 10, 30.0, "ten more states of x")
    held = [m.position[0] for _, m in probe.get("/agv/x/state")[n_x - 1:]]  # more may have come since
    assert len(held) >= 11 and held == [x_hold] * len(held), held
    with open(files["y"]) as f:
        saved = json.load(f)

    # Restart y: it resumes from its state file and the pattern resumes.
    n_events = len(probe.get("/agv/events"))
    py = processes.node("vehicle", "vehicle_y", vparams["y"])
    # Its log says where it resumed (the probe may discover its state publisher only after
    # the supervisor has moved it on, so the first state the probe sees is no proof).
    resumed = f"resuming from {files['y']}: {saved['edge']}:{saved['position']:.6g}"
    probe.wait_for(lambda: resumed in processes.log(py), 60.0, f"the log line {resumed!r}")
    probe.wait_for(lambda: probe.json("/agv/y/status") and probe.json("/agv/y/status")[-1]["resumed"],
                   30.0, "y's status saying it resumed")
    probe.wait_for(lambda: probe.json("/agv/cspace")[-1]["stop"] is None, 30.0, "resume")
    probe.wait_for(lambda: len(probe.get("/agv/events")) >= n_events + 4, 90.0,
                   "four docking events after the restart")
    ks = [e["index"] for e in probe.json("/agv/events")[n_events:]]
    assert _consecutive(ks[1:]), ks
    seps = _separations(probe)
    assert min(seps) >= min_sep, _near_miss(probe)

    # Kill the supervisor: every vehicle stops by itself (command_timeout or the authority's
    # validity; the latency at the probe is printed).
    processes.end(sup, signal.SIGKILL)
    t_kill = time.monotonic()
    for who in "xy":
        probe.wait_for(lambda who=who: _stopped_since(probe, who, t_kill), 30.0, f"{who} to stop")
        t_stop = min(t for t, m in probe.get(f"/agv/{who}/state")
                     if t > t_kill and m.velocity[0] == 0.0)
        print(f"{who} at rest {t_stop - t_kill:.3f} s after the supervisor was killed "
              f"(command_timeout {command_timeout:g} s)")
        st = probe.wait_for(lambda who=who: (d := probe.json(f"/agv/{who}/status")[-1])["state"] == "protective_stop"
                            and d, 30.0, f"{who}'s protective-stop status")
        # Whichever runs out first (the authority's validity or command_timeout) names the stop.
        reason = st["reason"]
        assert "no valid command" in reason or "movement authority expired" in reason, reason


def test_malformed_commands_are_refused_and_counted(ros_probe, processes):
    # Since issue 10 a command carries a movement authority (position = route, effort = [validity],
    # header.stamp = the state it answers): the cases below give one where the fault is elsewhere.
    from sensor_msgs.msg import JointState

    probe = ros_probe
    _listen(probe, ids=("z",))
    pz = processes.node("vehicle", "vehicle_z", {"agv_id": "z", "initial_edge": "e1",
                                                 "initial_position": 0.5, "command_timeout": 3.0})
    pub = probe.publisher(JointState, "/agv/z/cmd", "command")
    probe.wait_for(lambda: pub.get_subscription_count() >= 1, 60.0, "the vehicle's subscription")

    def send(names, vel, route, validity=5.0):
        msg = JointState(name=names, velocity=vel, position=route, effort=[validity])
        msg.header.stamp = _state(probe, "z").header.stamp  # answers the latest state
        pub.publish(msg)

    def status():
        got = probe.json("/agv/z/status")
        return got[-1] if got else {}

    probe.wait_for(lambda: status().get("state") == "waiting", 30.0, "the vehicle's status")
    probe.wait_for(lambda: probe.get("/agv/z/state"), 30.0, "the vehicle's state")
    bad = [(["e1"], [math.nan], [0.5, 1.0], "finite"), (["e7"], [0.2], [0.5, 1.0], "unknown route edge 'e7'"),
           (["e1", "e2"], [0.2], [0.5, 0.0, 0.0, 0.5], "one velocity per edge"),
           (["e1"], [0.2], [], "carries no movement authority")]
    for n, (names, vel, route, words) in enumerate(bad, 1):
        send(names, vel, route)
        probe.wait_for(lambda n=n: status().get("refused") == n, 30.0, f"refusal #{n}")
        assert words in status()["last_refusal"]
    # A route that does not cover the vehicle is not taken (it was "not at a vertex" before).
    send(["e2"], [0.2], [0.2, 0.9])
    probe.wait_for(lambda: status().get("not_covering") == 1, 30.0, "the authority not taken")
    assert "does not cover the vehicle at e1:0.5" in status()["last_refusal"]
    assert pz.poll() is None
    assert _state(probe, "z").position[0] == 0.5  # nothing moved

    # Slow (0.1) so that neither the route's end (1.0) nor command_timeout comes before the
    # checks below on a busy machine.
    send(["e1"], [0.1], [0.5, 1.0])
    probe.wait_for(lambda: status().get("state") == "moving", 30.0, "moving")
    probe.wait_for(lambda: _state(probe, "z").position[0] > 0.55, 30.0, "motion")
    # A malformed command right after a valid one keeps the valid motion: the vehicle's own
    # status of the refusal says moving, and it goes on moving.
    send(["e1"], [0.1], [0.5, 1.0])
    send(["e1"], [math.inf], [0.5, 1.0])
    st = probe.wait_for(lambda: next((d for d in probe.json("/agv/z/status") if d.get("refused") == 5), None),
                        30.0, "refusal #5")
    assert st["state"] == "moving", st
    p0 = _state(probe, "z").position[0]
    probe.wait_for(lambda: _state(probe, "z").position[0] > p0, 30.0, "motion kept")
    probe.wait_for(lambda: status().get("state") == "protective_stop", 30.0, "the timeout stop")
    assert "no valid command for 3 s" in status()["reason"]
    assert _state(probe, "z").position[0] <= 1.0
    assert pz.poll() is None


@pytest.mark.parametrize("kind, params, words", [
    ("vehicle", {"rate_hz": 0.0}, "rate_hz out of range"),
    ("vehicle", {"max_speed": -1.0}, "max_speed out of range"),
    ("vehicle", {"initial_edge": "e9"}, "unknown edge 'e9'"),
    ("vehicle", {"initial_position": 1.5}, "off edge 'e1'"),
    ("vehicle", {"graph": "/no/such/graph.yaml"}, "graph.yaml"),
    ("vehicle", {"agv_id": "1x"}, "must start with a letter"),
    ("supervisor", {"mode": "bogus"}, "known modes: blocking_zones, circulating, navigate"),
    ("supervisor", {"agv_ids": ["x"]}, "drives 2 AGVs"),
    ("supervisor", {"mode": "navigate", "goal": "x=e1:3,y=e2:0.5"}, "navigation goal"),
])
def test_bad_parameters_are_refused_with_a_clear_message(ros_env, kind, params, words):
    args = [sys.executable, "-m", f"agv_graph_control.nodes.{kind}", "--ros-args"]
    for k, v in params.items():
        v = "[" + ",".join(f"'{x}'" for x in v) + "]" if isinstance(v, list) else \
            f"'{v}'" if isinstance(v, str) else v
        args += ["-p", f"{k}:={v}"]
    res = subprocess.run(args, capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stderr
    assert words in res.stderr


def test_runner_refuses_a_bad_config(ros_env, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot_x:\n  ros__parameters: {agv_id: x}\n")
    res = subprocess.run([sys.executable, "-m", "agv_graph_control.cli.main", "run", str(bad),
                          "--duration", "1"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert "must start with one of vehicle" in res.stderr


def test_runner_forwards_sigterm_and_ends_every_child(ros_env, tmp_path):
    import os

    p = subprocess.Popen([sys.executable, "-m", "agv_graph_control.cli.main", "run", "--json",
                          "--log-dir", str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, start_new_session=True)
    try:
        started = {tmp_path / "vehicle_x.log": "AGV x at", tmp_path / "vehicle_y.log": "AGV y at",
                   tmp_path / "supervisor.log": "mode circulating"}
        deadline = time.monotonic() + 90.0
        while not all(f.exists() and line in f.read_text() for f, line in started.items()):
            assert time.monotonic() < deadline, "the nodes did not start within 90 s"
            time.sleep(0.1)
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(timeout=5)
    assert p.returncode == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["ended_by"] == "signal SIGTERM"
    assert set(summary["pids"]) == {"vehicle_x", "vehicle_y", "supervisor"}
    for pid in summary["pids"].values():
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
