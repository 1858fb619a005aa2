"""Over ROS, as a user runs it: ``agv monitor --duration D --use-sim-time`` (and the ``monitor``
executable with ``--ros-args -p use_sim_time:=true``, as ``ros2 run`` passes it) beside a system
on simulated time (``agv run`` of the circulating demo, its ``/clock`` 4 times as fast as real
time) ends after D simulated seconds, and its times, stamps and message rates are simulated; so
does ``agv monitor --fleet CONFIG --duration D`` of a fleet config with ``fleet.real_time_factor``.

Judged from the ``/clock`` itself: the test's probe records every ``/clock`` it receives. A
monitor's JSON snapshots carry ``t`` (``elapsed`` for the fleet: seconds since its first
``/clock``) and ``stamp`` (its ROS clock): ``stamp - t`` is its origin, the first ``/clock`` it
took. When the monitor has printed its last snapshot (at the end of its duration), the latest
``/clock`` the probe has received, minus that origin, bounds the simulated time the monitor ran:
far less than the 4 D a monitor on the wall clock would run (its last ``t`` says at least D) (the bound leaves 6
simulated seconds, 1.5 wall seconds at 4x, for the snapshot to reach its log and the test to
read it). Rates are per simulated second: at most the vehicles' 50 Hz (on the wall clock at 4x
they would read about 200 Hz on a quiet machine). What the runs took in wall seconds is printed, never asserted.
"""

import json
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

pytestmark = pytest.mark.ros

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_ros_sim_time_run import FACTOR, sim_time_fleet_config  # noqa: E402
START = 1000.0       # the clock's first time (s): far from the system clock's 1.8e9 s
# The monitors' --duration (simulated s): 6 wall seconds at 4x, time for DDS discovery on a busy
# machine (with 8 s, 2 wall seconds, a loaded fresh-clone run heard neither vehicle).
DURATION = 24.0
STATE_HZ = 50.0      # the vehicles' state rate (rate_hz of the config, simulated Hz)


def _snapshots(text: str) -> list[dict]:
    """The JSON snapshots of a monitor's log (a last line still being written is left out)."""
    out = []
    for line in text.splitlines():
        if line.startswith("{"):
            try:
                out.append(json.loads(line))
            except ValueError:
                pass
    return out


def test_agv_monitor_follows_clock_for_its_duration_times_and_rates(ros_probe, processes, tmp_path):
    import yaml
    from rosgraph_msgs.msg import Clock

    from agv_graph_control.nodes.run_config import find_config

    data = yaml.safe_load(find_config("circulating_sim_time").read_text(encoding="utf-8"))
    data["clock"]["ros__parameters"].update({"real_time_factor": FACTOR, "start_time": START})
    assert data["/**"]["ros__parameters"]["rate_hz"] == STATE_HZ
    cfg = tmp_path / "sim4.yaml"
    cfg.write_text(yaml.safe_dump(data), encoding="utf-8")
    agv = str(Path(sys.executable).with_name("agv"))

    probe = ros_probe
    probe.subscribe(Clock, "/clock", "clock")
    run = processes.start([agv, "run", str(cfg), "--no-monitor"], "run")
    probe.wait_for(lambda: all(probe.states().get(i) for i in "xy") and probe.get("/clock"), 90.0,
                   "states of x and y and a /clock")

    monitors = {
        "agv monitor": processes.start([agv, "monitor", "--duration", f"{DURATION:g}", "--use-sim-time",
                                        "--json", "--refresh", "2"], "agv_monitor"),
        "monitor executable": processes.start(
            [sys.executable, "-m", "agv_graph_control.nodes.monitor", "--duration", f"{DURATION:g}", "--json",
             "--refresh", "2", "--ros-args", "-p", "use_sim_time:=true", "-r", "__node:=monitor2"],
            "monitor_executable")}
    for what, last in _ended_after_duration(probe, monitors, "t", run).items():
        # Rates per simulated second: the vehicles publish 50 Hz of simulated time. A vehicle the
        # monitor has not yet discovered (DDS discovery on a busy machine can take longer than the
        # 6 wall seconds of its duration at 4x) shows None and has no rate to judge; at least one has.
        heard = {i: a for i, a in last["agvs"].items() if a is not None}
        assert heard, (what, last["agvs"])
        # Not judged from below: a busy machine's vehicles fall behind a 4x clock (their 50 Hz of
        # simulated time are 200 Hz of wall time; 13 simulated Hz, and once 0 in the last window,
        # measured in loaded runs).
        for i, a in heard.items():
            assert 0.0 <= a["rate_hz"] <= 1.5 * STATE_HZ, (what, i, last["agvs"])


# `extended`: CI runs a fleet on simulated time (test_ros_sim_time_run.py) and the monitor on it (above).
@pytest.mark.extended
def test_agv_monitor_fleet_follows_the_clock_of_a_fleet_config_on_simulated_time(ros_probe, processes, tmp_path):
    from rosgraph_msgs.msg import Clock

    cfg = sim_time_fleet_config(tmp_path)
    agv = str(Path(sys.executable).with_name("agv"))
    probe = ros_probe
    probe.subscribe(Clock, "/clock", "clock")
    run = processes.start([agv, "run", str(cfg), "--no-monitor"], "run")
    probe.wait_for(lambda: probe.get("/clock"), 90.0, "a /clock from the fleet")
    # No --use-sim-time: the config's fleet.real_time_factor says the fleet runs on simulated time.
    monitors = {"agv monitor --fleet": processes.start(
        [agv, "monitor", "--fleet", str(cfg), "--duration", f"{DURATION:g}", "--json", "--refresh", "2"],
        "fleet_monitor")}
    last = _ended_after_duration(probe, monitors, "elapsed", run)["agv monitor --fleet"]
    # Both AGVs, unless DDS discovery of one took longer than the monitor's 6 wall seconds.
    assert 1 <= last["agvs_seen"] <= 2, last


def _ended_after_duration(probe, monitors, t_key, run) -> dict:
    """Wait for every monitor process to end; check that each ended `DURATION` simulated seconds
    after its first /clock, judged from the /clock the probe received; its last snapshot by name."""
    from agv_graph_control.nodes.common import stamp_seconds
    from agv_graph_control.process_client import wait_until

    t0 = time.monotonic()
    ended = {}

    def all_ended():
        # A monitor's --duration has ended when it prints its last snapshot (t at least D): the
        # /clock the probe holds then (the process's exit, later, takes its shutdown's wall time too).
        for what, p in monitors.items():
            if what not in ended and (not p.alive() or any(s[t_key] >= DURATION for s in _snapshots(p.log()))):
                ended[what] = (time.monotonic(), probe.get("/clock")[-1][1])
        return len(ended) == len(monitors)

    wait_until(all_ended, 90.0, "the monitors to end", lambda: "; ".join(p.describe() for p in monitors.values()))
    wait_until(lambda: not any(p.alive() for p in monitors.values()), 60.0, "the monitors to exit",
               lambda: "; ".join(p.describe() for p in monitors.values()))
    assert run.alive(), run.describe()
    lasts = {}
    for what, p in monitors.items():
        assert p.returncode == 0, p.describe()
        snaps = _snapshots(p.log())
        assert snaps, (what, p.log_tail())
        last = lasts[what] = snaps[-1]
        # On the simulated clock: the stamps are the /clock's (from 1000 s), not the system clock's
        # (before its first /clock a monitor on simulated time reads 0).
        assert all(s["clock"] == "simulated" and (s["stamp"] == 0.0 or START <= s["stamp"] < START + 10_000)
                   for s in snaps), (what, [(s[t_key], s["stamp"]) for s in snaps])
        assert last["stamp"] >= START, (what, last)
        origins = [s["stamp"] - s[t_key] for s in snaps if s[t_key] > 0.0]
        assert origins and max(origins) - min(origins) < 0.2, (what, min(origins), max(origins))
        origin = origins[0]
        # The last snapshot, at the end of --duration: D simulated seconds after the first /clock.
        assert DURATION <= last[t_key] <= DURATION + 2.0, (what, last)
        wall_end, clock = ended[what]
        ran = stamp_seconds(clock.clock) - origin
        print(f"{what}: its duration ended {ran:.2f} simulated s after its first /clock (--duration "
              f"{DURATION:g}), {wall_end - t0:.2f} wall s after its start")
        # Far less than the 4 D a monitor on the wall clock would run. Not judged from below here:
        # the probe's latest /clock lags the monitor's by its own receive delay (6.36 simulated s
        # for --duration 8 in a fresh-clone run beside a stress run); "at least D" is the last
        # snapshot's own t, on the /clock (above).
        assert ran <= DURATION + 6.0, (what, ran, last)
    return lasts


def test_agv_monitor_on_simulated_time_without_a_clock_says_so_and_exits(ros_env, tmp_path):
    import subprocess

    agv = str(Path(sys.executable).with_name("agv"))
    done = subprocess.run([agv, "monitor", "--duration", "5", "--use-sim-time", "--timeout", "1", "--json"],
                          capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert done.returncode == 1, (done.stdout[-500:], done.stderr[-1000:])
    assert "no /clock was heard within 1 s" in done.stderr and "drop --use-sim-time" in done.stderr, done.stderr
