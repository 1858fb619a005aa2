"""Over ROS, as a user runs it: ``agv monitor --duration D --use-sim-time`` (and the ``monitor``
executable with ``--ros-args -p use_sim_time:=true``, as ``ros2 run`` passes it) beside a system
on simulated time (``agv run`` of the circulating demo, its ``/clock`` 4 times as fast as real
time) ends after D simulated seconds, and its times, stamps and message rates are simulated.

Judged from the ``/clock`` itself: the test's probe records every ``/clock`` it receives with its
wall receipt time. A monitor's JSON snapshots carry ``t`` (seconds since its first ``/clock``)
and ``stamp`` (its ROS clock): ``stamp - t`` is its origin, the first ``/clock`` it took. When
the process has exited, the latest ``/clock`` the probe had received then, minus that origin, is
the simulated time the monitor ran: at least D, and far less than the 4 D a monitor on the wall
clock would run (the bound leaves 8 simulated seconds, 2 wall seconds at 4x, for the process to
end and the probe to notice). Rates are per simulated second: about the vehicles' 50 Hz (on the
wall clock at 4x they would read about 200 Hz). What the run took in wall seconds is printed,
never asserted.
"""

import json
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

pytestmark = pytest.mark.ros

FACTOR = 4.0
START = 1000.0       # the clock's first time (s): far from the system clock's 1.8e9 s
DURATION = 8.0       # the monitors' --duration (simulated s)
STATE_HZ = 50.0      # the vehicles' state rate (rate_hz of the config, simulated Hz)


def _snapshots(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines() if line.startswith("{")]


def test_agv_monitor_follows_clock_for_its_duration_times_and_rates(ros_probe, processes, tmp_path):
    import yaml
    from rosgraph_msgs.msg import Clock

    from agv_graph_control.nodes.common import stamp_seconds
    from agv_graph_control.nodes.run_config import find_config
    from agv_graph_control.process_client import wait_until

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

    t0 = time.monotonic()
    monitors = {
        "agv monitor": processes.start([agv, "monitor", "--duration", f"{DURATION:g}", "--use-sim-time",
                                        "--json", "--refresh", "2"], "agv_monitor"),
        "monitor executable": processes.start(
            [sys.executable, "-m", "agv_graph_control.nodes.monitor", "--duration", f"{DURATION:g}", "--json",
             "--refresh", "2", "--ros-args", "-p", "use_sim_time:=true", "-r", "__node:=monitor2"],
            "monitor_executable")}
    ended = {}

    def both_ended():
        for what, p in monitors.items():
            if what not in ended and not p.alive():
                ended[what] = (time.monotonic(), probe.get("/clock")[-1][1])
        return len(ended) == len(monitors)

    wait_until(both_ended, 90.0, "both monitors to end",
               lambda: "; ".join(p.describe() for p in monitors.values()))
    assert run.alive(), run.describe()

    for what, p in monitors.items():
        assert p.returncode == 0, p.describe()
        snaps = _snapshots(p.log())
        assert snaps, (what, p.log_tail())
        last = snaps[-1]
        # On the simulated clock: the stamps are the /clock's (from 1000 s), not the system clock's
        # (before its first /clock a monitor on simulated time reads 0).
        assert all(s["clock"] == "simulated" and (s["stamp"] == 0.0 or START <= s["stamp"] < START + 10_000)
                   for s in snaps), (what, [(s["t"], s["stamp"]) for s in snaps])
        assert last["stamp"] >= START, (what, last)
        origins = [s["stamp"] - s["t"] for s in snaps if s["t"] > 0.0]
        assert origins and max(origins) - min(origins) < 0.01, (what, min(origins), max(origins))
        origin = origins[0]
        # The last snapshot, at the end of --duration: D simulated seconds after the first /clock.
        assert DURATION <= last["t"] <= DURATION + 2.0, (what, last)
        wall_end, clock = ended[what]
        ran = stamp_seconds(clock.clock) - origin
        print(f"{what}: ended {ran:.2f} simulated s after its first /clock (--duration {DURATION:g}), "
              f"{wall_end - t0:.2f} wall s after its start; rates {[a['rate_hz'] for a in last['agvs'].values()]}")
        assert DURATION - 0.5 <= ran <= DURATION + 8.0, (what, ran, last)
        # Rates per simulated second: the vehicles publish 50 Hz of simulated time.
        for i, a in last["agvs"].items():
            assert a is not None and 0.3 * STATE_HZ <= a["rate_hz"] <= 1.5 * STATE_HZ, (what, i, last["agvs"])


def test_agv_monitor_on_simulated_time_without_a_clock_says_so_and_exits(ros_env, tmp_path):
    import subprocess

    agv = str(Path(sys.executable).with_name("agv"))
    done = subprocess.run([agv, "monitor", "--duration", "5", "--use-sim-time", "--timeout", "1", "--json"],
                          capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert done.returncode == 1, (done.stdout[-500:], done.stderr[-1000:])
    assert "no /clock was heard within 1 s" in done.stderr and "drop --use-sim-time" in done.stderr, done.stderr
