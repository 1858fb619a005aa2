"""Over ROS, through ``agv run`` (the command a user types): a run on simulated time
(``use_sim_time`` and a ``/clock`` 4 times as fast as real time) runs ``--duration`` in
simulated seconds, and its summary and recording are in simulated seconds, for a two-AGV
run config and for a fleet config (``fleet.real_time_factor``).

What is asserted is behaviour, not timings: the summary says ``clock: simulated`` and a
duration of at least the one asked (simulated seconds); the recording's times are on the
same clock as the states' stamps (the simulated time, which starts at 1000 s: a wall-clock
``t`` would drift from the stamps by 3 s per wall second at 4x). The wall time the run took
is printed (a busy machine reaches less than 4x), never asserted.

``agv run`` runs as a process with a bounded wait (``subprocess.run`` timeout); its node
processes end with it (they watch the runner's pipe). The domain comes from ``ros_env``.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

pytestmark = pytest.mark.ros

FACTOR = 4.0
START = 1000.0        # the clock's first time (s): far from the wall clock's 1.8e9 s
RUN_TIMEOUT = 150.0   # wall seconds for one whole `agv run` (start-up, run, teardown) on a busy machine


def _agv_run(config: Path, duration: float, record: Path) -> dict:
    agv = Path(sys.executable).with_name("agv")
    cmd = [str(agv), "run", str(config), "--duration", f"{duration:g}", "--json", "--no-monitor",
           "--record", str(record)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=RUN_TIMEOUT, env=dict(os.environ),
                          stdin=subprocess.DEVNULL)
    assert done.returncode == 0, (done.returncode, done.stdout[-2000:], done.stderr[-3000:])
    return json.loads(done.stdout.strip().splitlines()[-1])


def _records(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines()[1:]]


def _assert_on_the_stamps_clock(states, what):
    """The state records' ``t`` (the monitor's clock) keep one offset to the states' stamps (the
    vehicle's clock) within 1.5 s: both simulated. On the wall clock at 4x the offset would drift by
    3 s for every wall second of the run (the runs here take 2 wall seconds or more): the offset
    stamp - t would grow by 0.75 s per simulated second, 6 s between the halves of a 16 s run.
    Judged on the states received soonest in each half (the largest offset), and one-sided: the
    monitor reads the states with a deep queue (QoS sensor_record), so a monitor short of CPU
    receives them late, and the lag can grow through a run (the offset then falls: by 2.46 s in
    a fresh-clone CI run, 5.0 in a stress run), where the shallow queue used to drop them."""
    assert all(START <= r["stamp"] < START + 10_000 for r in states), (what, states[:1], states[-1:])
    # Until its first /clock the monitor's clock reads 0 (t = 0.0): states it received before
    # that (its discovery of the clock's publisher may come seconds after the vehicles' on a busy
    # machine: 5.6 simulated s in one stress run) have no simulated time of receipt to judge.
    timed = [r for r in states if r["t"] > 0.0]
    assert len(timed) >= 20, (what, len(timed), len(states))
    timed.sort(key=lambda r: r["stamp"])
    half = len(timed) // 2
    soonest = [max(r["stamp"] - r["t"] for r in part) for part in (timed[:half], timed[half:])]
    assert soonest[1] - soonest[0] < 3.0, (what, soonest)


def test_a_run_config_on_simulated_time_runs_its_duration_in_simulated_seconds(ros_env, tmp_path):
    import yaml

    from agv_graph_control.nodes.run_config import find_config

    data = yaml.safe_load(find_config("circulating_sim_time").read_text(encoding="utf-8"))
    data["clock"]["ros__parameters"].update({"real_time_factor": FACTOR, "start_time": START})
    cfg = tmp_path / "sim4.yaml"
    cfg.write_text(yaml.safe_dump(data), encoding="utf-8")
    # 16 simulated s (4 wall s at 4x): the runner's monitor may match the supervisor's events topic
    # 1.6 wall s after the system is up on a busy machine (a fresh-clone CI run beside other work
    # heard its first event at supervisor_t 6.3 of 8), and the check below needs two events after that.
    duration = 16.0
    rec = tmp_path / "run.jsonl"
    s = _agv_run(cfg, duration, rec)
    print(f"two-AGV run: {s['duration']} simulated s in {s['wall_duration']} wall s "
          f"(factor {s['duration'] / max(s['wall_duration'], 1e-9):.2f} of {FACTOR:g} asked), "
          f"startup {s['startup']} s, {s['docking_events']} docking events")
    assert s["clock"] == "simulated" and s["ended_by"] == "duration" and s["failure"] is None, s
    assert not s["safety_violated"]
    # --duration in simulated seconds: at least the duration asked, and not far past it (the
    # runner polls every 20 ms of wall time, 80 ms simulated at 4x).
    assert duration <= s["duration"] <= duration + 2.0, s
    records = _records(rec)
    for agv in ("x", "y"):
        states = [r for r in records if r["kind"] == "vehicle_state" and r["agv_id"] == agv]
        assert states, agv
        _assert_on_the_stamps_clock(states, agv)
        # The recording spans simulated seconds: on the wall clock at 4x it would span a quarter of
        # the duration. Not the whole duration: a busy machine hears the first states late and
        # still holds the last ones in the monitor's queue when the run ends (a run at load 6-9 with
        # a duration of 9.64 simulated s recorded x's states over 7.16 of them).
        assert states[-1]["t"] - states[0]["t"] >= duration / 2, (agv, states[0], states[-1])
    # Docking events in simulated time: each event the monitor heard live keeps one offset between
    # its t (the monitor's clock) and the supervisor's own t (its simulated time). The events
    # docked before the monitor matched the events topic arrive at once as its history (measured
    # at load 11: three, 13 simulated seconds late), so only those at least 1 s after the first count,
    # and not the ones of the supervisor's first instant (supervisor_t 0: the start's symbol, published
    # before any subscriber matched and delivered from the history whenever discovery gets there; a
    # fresh-clone run at load 3-4 recorded it 2 s nearer the supervisor's clock than the live ones).
    events = [r for r in records if r["kind"] == "event"]
    assert len(events) == s["docking_events"] and events, s
    live = [e for e in events if e["t"] >= events[0]["t"] + 1.0 and e["supervisor_t"] > 0.0]
    assert len(live) >= 2, events
    offsets = [e["t"] - e["supervisor_t"] for e in live]
    assert max(offsets) - min(offsets) < 0.5, live


def sim_time_fleet_config(tmp_path: Path) -> Path:
    """A 2-AGV fleet config on loop_spurs whose clock runs at `FACTOR` (also used by
    test_ros_monitor_sim_time)."""
    import yaml

    cfg = tmp_path / "fleet_sim4.yaml"
    cfg.write_text(yaml.safe_dump({
        "fleet": {"graph": "loop_spurs", "agvs": 2, "seed": 0, "dwell": 0.5, "max_speed": 2.0,
                  "max_acceleration": 1.0, "deceleration": 4.0, "vehicles_per_process": 2,
                  "real_time_factor": FACTOR},
        "orders": {"stream": "random:3", "in_flight": 2}}), encoding="utf-8")
    return cfg


def test_a_fleet_on_simulated_time_runs_its_duration_in_simulated_seconds(ros_env, tmp_path):
    cfg = sim_time_fleet_config(tmp_path)
    duration = 40.0
    rec = tmp_path / "fleet.jsonl"
    s = _agv_run(cfg, duration, rec)
    print(f"fleet run: {s['duration']} simulated s in {s['wall_duration']} wall s, orders {s['orders']}, "
          f"least separation {s['min_separation']}")
    assert s["clock"] == "simulated" and s["ended_by"] == "duration" and s["failure"] is None, s
    assert s["started"] and not s["safety_violated"], s
    assert duration <= s["duration"] <= duration + 2.0, s
    # Throughput per simulated second.
    assert s["throughput"] == pytest.approx(s["orders_completed"] / s["duration"])
    records = _records(rec)
    for agv in ("a0", "a1"):
        states = [r for r in records if r["kind"] == "vehicle_state" and r["agv_id"] == agv]
        assert states, agv
        _assert_on_the_stamps_clock(states, agv)
    # Order events on the same (simulated) clock: within the run's span of states.
    orders = [r for r in records if r["kind"] == "order_event"]
    last = max(r["t"] for r in records if r["kind"] == "vehicle_state")
    assert all(0.0 <= r["t"] <= last + 1.0 for r in orders), orders[-3:]


def test_a_use_sim_time_that_is_not_a_boolean_is_refused_before_anything_starts(tmp_path):
    from agv_graph_control.nodes.run_config import ConfigError, check_run, find_config

    text = find_config("circulating_sim_time").read_text(encoding="utf-8")
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(text.replace("use_sim_time: true", "use_sim_time: sometimes"), encoding="utf-8")
    with pytest.raises(ConfigError, match="use_sim_time: 'sometimes' is not a boolean; give true or false"):
        check_run(cfg)
    assert check_run(find_config("circulating_sim_time")).sim_time()
    assert not check_run(find_config("circulating")).sim_time()

    vda = tmp_path / "vda.yaml"
    vda.write_text(find_config("circulating_vda5050").read_text(encoding="utf-8").replace(
        "/**:\n  ros__parameters:\n", "/**:\n  ros__parameters:\n    use_sim_time: true\n", 1), encoding="utf-8")
    assert "use_sim_time: true" in vda.read_text(encoding="utf-8")
    with pytest.raises(ConfigError, match="use_sim_time with simulated VDA 5050 AGVs"):
        check_run(vda)


def test_agv_run_refuses_simulated_time_with_simulated_vda5050_agvs_saying_why_and_what_instead(tmp_path, capsys):
    """Known and deliberate: simulated VDA 5050 AGVs run on the wall clock, as real ones do. ``agv
    run`` (the command a user types) refuses a run config or a fleet config that asks for simulated
    time with them, before anything starts, saying why and what to run instead."""
    from agv_graph_control.cli.main import main
    from agv_graph_control.nodes.run_config import find_config

    vda = tmp_path / "vda_sim.yaml"
    vda.write_text(find_config("circulating_vda5050").read_text(encoding="utf-8").replace(
        "/**:\n  ros__parameters:\n", "/**:\n  ros__parameters:\n    use_sim_time: true\n", 1), encoding="utf-8")
    fleet = tmp_path / "fleet_vda_sim.yaml"
    fleet.write_text("fleet: {agvs: 2, vehicle_kind: vda5050, real_time_factor: 4}\n", encoding="utf-8")
    for cfg, instead in ((vda, "set use_sim_time false, or run vehicle nodes"),
                         (fleet, "set real_time_factor null (wall time), or vehicle_kind node")):
        assert main(["run", str(cfg), "--duration", "5"]) == 2
        err = capsys.readouterr().err
        assert "run on the wall clock, as real VDA 5050 AGVs do" in err and instead in err, err
