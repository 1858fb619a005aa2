"""Two traffic supervisors by region over ROS 2, real processes: hand-overs under message loss, a
region supervisor killed (SIGKILL) and restarted from its state file.

Six AGVs on the warehouse layout split into two regions (`control.regions.partition`), a stream
of random orders (most cross the border), each region dropping 30 % of the hand-over messages it
receives (`handover_drop`). Asserted: an AGV handed over (seen in both regions' status), hand-over
messages dropped, no two AGVs ever closer than the authorities' floor (from the stamped states),
on every region status received no AGV commanded by two regions and none owned by none; region
1 SIGKILLed while it commands a moving AGV: its AGVs come to a stop and stay, region 0's go on;
restarted, it owns what its state file says and its AGVs move again.
"""

from __future__ import annotations

import json
import signal
import time

import pytest

from agv_graph_control.process_client import wait_until

pytestmark = pytest.mark.ros


def region_fleet(tmp_path, regions: int = 2, vehicles_per_process: int = 3):
    """A fleet config of six AGVs on the warehouse in ``regions`` regions with a random order
    stream, its params file and processes (`fleet_runner.plan`): (spec, params, procs, names)."""
    import yaml

    from agv_graph_control.nodes.fleet_config import read_fleet_config
    from agv_graph_control.nodes.fleet_runner import plan

    cfg = tmp_path / "fleet.yaml"
    cfg.write_text(yaml.safe_dump({
        "fleet": {"graph": "warehouse", "agvs": 6, "seed": 0, "dwell": 1.0, "max_speed": 2.0,
                  "max_acceleration": 1.0, "deceleration": 4.0, "vehicles_per_process": vehicles_per_process,
                  "regions": regions},
        "orders": {"stream": "random:1", "in_flight": 6}}))
    spec = read_fleet_config(cfg)
    params, procs = plan(spec, tmp_path / "run")
    assert [n for n, _ in procs][:regions] == [f"traffic_r{r}" for r in range(regions)]
    return spec, params, procs, [f"vehicle_{a}" for a in spec["ids"]]


def test_two_regions_hand_over_under_loss_and_a_killed_region_resumes(processes, tmp_path):
    from agv_graph_control.graph import load_graph
    from agv_graph_control.nodes.fleet_monitor import FleetMonitor
    from agv_graph_control.nodes.fleet_runner import vehicle_host_command
    from agv_graph_control.process_client import node_command

    spec, params, procs, names = region_fleet(tmp_path)
    cfg, workdir = tmp_path / "fleet.yaml", tmp_path / "run"
    graph = load_graph("warehouse")
    from agv_graph_control.recording import RunRecorder

    record = tmp_path / "run.jsonl"
    recorder = RunRecorder(record, {"source": "test", "fleet": True, "graph": "warehouse", "agv_ids": spec["ids"],
                                    "min_separation": spec["fleet"]["min_separation"], "regions": 2})
    monitor = FleetMonitor(spec["ids"], graph, node_name="test_regions_monitor", recorder=recorder)
    drop = {"handover_drop": 0.3}

    def traffic(r):
        return processes.start(node_command("traffic", f"traffic_r{r}", params_file=params, params=drop),
                               f"traffic_r{r}")

    try:
        traffic(0)
        traffic(1)
        processes.start(node_command("dispatcher", "dispatcher", params_file=params), "dispatcher")
        processes.start(vehicle_host_command(names[0:3], params), "vehicles_0")
        processes.start(vehicle_host_command(names[3:6], params), "vehicles_1")
        killed = set()

        def check():
            dead = [p for p in processes.dead() if p.pid not in killed]
            if dead:
                raise AssertionError(f"{dead[0].name} died:\n{dead[0].log_tail(20)}")

        def regions():
            return (monitor.snapshot()["traffic"] or {}).get("regions") or {}

        wait_until(lambda: (monitor.snapshot()["traffic"] or {}).get("started"), 60.0,
                   "both region supervisors to start", lambda: str(monitor.snapshot()["traffic"]), check=check)

        def handed_over():
            own = monitor.snapshot()["ownership"]["owners"]
            return [a for a, seq in own.items() if len(set(seq)) >= 2]

        wait_until(lambda: handed_over() and sum(r.get("handover_dropped", 0) for r in regions().values()) > 0,
                   60.0, "an AGV handed over with hand-over messages dropped",
                   lambda: str(monitor.snapshot()["ownership"]), check=check)

        # agv monitor --fleet sees the running fleet: both regions, every AGV.
        import sys

        view = processes.start([sys.executable, "-m", "agv_graph_control.cli.main", "monitor", "--fleet", str(cfg),
                                "--once", "--json", "--timeout", "30"], "agv_monitor_fleet")
        killed.add(view.pid)   # it exits by itself
        wait_until(lambda: view.poll() is not None, 45.0, "agv monitor --fleet --once to print", view.log_tail,
                   check=check)
        lines = [ln for ln in view.log().splitlines() if ln.startswith("{")]
        assert view.poll() == 0 and lines, view.log_tail(20)
        seen = json.loads(lines[-1])
        assert sorted(seen["regions"]) == ["0", "1"] and seen["agvs_seen"] == 6 and seen["started"], seen

        # Kill region 1 while it commands an AGV that moves.
        def r1_moving():
            r1 = regions().get("1") or {}
            states = dict(monitor.states)
            return [a for a in r1.get("commanding", []) if a in states and abs(states[a].velocity) > 0.05]

        wait_until(r1_moving, 60.0, "region 1 to command a moving AGV", lambda: str(regions().get("1")),
                   check=check)
        victim = processes.by_name("traffic_r1")
        killed.add(victim.pid)
        kill_time = time.monotonic()
        victim.send_signal(signal.SIGKILL)
        victim.wait(10.0)
        persisted = json.loads((workdir / "traffic_r1.json").read_text())
        theirs = set(persisted["owned"])
        assert theirs, persisted
        ours = set(spec["ids"]) - theirs

        def standing(ids):
            states = dict(monitor.states)
            return all(a in states and states[a].velocity == 0.0 for a in ids)

        wait_until(lambda: standing(theirs), 20.0, f"region 1's AGVs {sorted(theirs)} to stop",
                   lambda: str({a: monitor.states[a] for a in theirs}), check=check)
        stopped = {a: (monitor.states[a].edge, monitor.states[a].position) for a in theirs}
        at_stop = {a: (monitor.states[a].edge, monitor.states[a].position) for a in ours}
        wait_until(lambda: any((monitor.states[a].edge, monitor.states[a].position) != at_stop[a] for a in ours),
                   30.0, "region 0's AGVs to go on", check=check)
        assert {a: (monitor.states[a].edge, monitor.states[a].position) for a in theirs} == stopped

        restarted = traffic(1)
        restarted.wait_for_log("resumed from", 30.0)
        # It took back exactly what its state file said when it was killed.
        assert f"(owns {', '.join(sorted(theirs))})" in restarted.log_tail(60), restarted.log_tail(60)
        wait_until(lambda: (regions().get("1") or {}).get("resumed") and (regions().get("1") or {}).get("started"),
                   30.0, "region 1 to report its resume", lambda: str(regions().get("1")), check=check)
        wait_until(lambda: any((monitor.states[a].edge, monitor.states[a].position) != stopped[a] for a in theirs),
                   40.0, f"region 1's AGVs {sorted(theirs)} to move again", check=check)

        snap = monitor.snapshot()
        assert snap["min_separation"] is not None
        assert snap["min_separation"] >= spec["fleet"]["min_separation"] - 1e-9, snap["min_separation"]
        own = snap["ownership"]
        assert own["checks"] > 10
        assert own["two_commanders"] == [], own["two_commanders"][:5]
        assert own["no_owner"] == [], (own["no_owner"][:5], own["owners"], kill_time)
        assert snap["orders_failed"] == 0
        for r in ("0", "1"):
            assert regions()[r]["step_errors"] == 0, regions()[r]
        print(f"\nregions: handed over {handed_over()}, dropped "
              f"{[regions()[r].get('handover_dropped') for r in ('0', '1')]}, hand-overs in "
              f"{[regions()[r].get('handovers_in') for r in ('0', '1')]}, killed region owned {sorted(theirs)}, "
              f"{own['checks']} ownership checks ({own['apparent']} with two lists naming one AGV at disjoint times, "
              f"{own['apparent_no_owner']} with none at disjoint times, first "
              f"{(own['apparent_examples'] or [None])[0]}), least separation {snap['min_separation']:.3f} m, "
              f"orders done {snap['orders_completed']}, replica disagreements "
              f"{[regions()[r].get('disagreements') for r in ('0', '1')]}, resyncs "
              f"{[regions()[r].get('resyncs') for r in ('0', '1')]}; restart: "
              f"{[ln for ln in restarted.log_tail(40).splitlines() if 'resum' in ln][-1:]}")
    finally:
        monitor.close()   # closes the recording
    # The recording (agv run --record does the same) holds every AGV's states and region 1's
    # AGVs' protective stops after the kill; `agv plot run` draws it.
    from agv_graph_control.recording import read_recording

    rec = read_recording(record)
    assert sorted(rec.vehicle_series()) == sorted(spec["ids"])
    stopped = {r["agv_id"] for r in rec.of_kind("protective_stop") if r["active"]}
    assert stopped & theirs, (stopped, theirs)
    import matplotlib

    matplotlib.use("Agg")
    from agv_graph_control.plot.fleet_plot import plot_fleet_recording

    drawn = plot_fleet_recording(rec).agv_fleet_run
    # Its least separation samples every AGV's latest recorded state every 0.5 s (the drawing's
    # step), not one instant: two AGVs close in or part by at most 2 v_max per second between
    # samples, so the drawn least is the judged one to within 2 v_max 0.5 s (2 m here; 0.50 m
    # was seen with two busy loops, so a tighter bound needs a quiet machine).
    resolution = 2.0 * spec["fleet"]["max_speed"] * 0.5
    assert len(drawn["least"]) > 10
    assert abs(drawn["least"].min() - snap["min_separation"]) <= resolution, (
        drawn["least"].min(), snap["min_separation"])


def test_a_region_started_late_joins_the_running_fleet(processes, tmp_path):
    """Region 0 alone does not start (it waits for region 1's status). Region 1 comes up
    inactive (lifecycle: configured, no control step): region 0 starts and its AGVs move. Region 1
    activated late finds the fleet running and joins it from region 0's replica (no docked fleet
    needed): it takes the AGVs in its region that region 0 does not own and commands them; on
    every pair of region statuses no AGV is commanded by two regions and none is owned by none.
    Before the join existed, region 1 refused its start for good ("not docked at a station")."""
    from lifecycle_msgs.msg import Transition

    from agv_graph_control.graph import load_graph
    from agv_graph_control.nodes.fleet_monitor import FleetMonitor
    from agv_graph_control.nodes.fleet_runner import vehicle_host_command
    from agv_graph_control.process_client import node_command
    from agv_graph_control.testing import SystemProbe

    spec, params, _, names = region_fleet(tmp_path)
    monitor = FleetMonitor(spec["ids"], load_graph("warehouse"), node_name="test_regions_join_monitor")
    probe = SystemProbe(spec["ids"], graph="warehouse", node_name="test_regions_join_probe")
    wait = 60.0
    try:
        r0 = processes.start(node_command("traffic", "traffic_r0", params_file=params), "traffic_r0")
        processes.start(node_command("dispatcher", "dispatcher", params_file=params), "dispatcher")
        processes.start(vehicle_host_command(names[0:3], params), "vehicles_0")
        processes.start(vehicle_host_command(names[3:6], params), "vehicles_1")

        def check():
            if processes.dead():
                raise AssertionError(f"{processes.dead()[0].name} died:\n{processes.dead()[0].log_tail(20)}")

        def regions():
            return (monitor.snapshot()["traffic"] or {}).get("regions") or {}

        wait_until(lambda: all(a in monitor.states for a in spec["ids"]), wait, "every AGV's state", check=check)
        r0.wait_for_log("waiting for the status of region(s) r1", wait)
        assert not (regions().get("0") or {}).get("started"), regions()
        r1 = processes.start(node_command("traffic", "traffic_r1", params_file=params,
                                          params={"autostart": False}), "traffic_r1")
        assert probe.change_lifecycle_state("/traffic_r1", Transition.TRANSITION_CONFIGURE, wait)
        wait_until(lambda: (regions().get("0") or {}).get("started"), wait, "region 0 to start",
                   lambda: str(regions()), check=check)
        ours = set(regions()["0"]["owned"])
        assert ours and ours != set(spec["ids"]), regions()["0"]

        def moved(ids, since):
            return [a for a in ids if a in monitor.states and
                    (monitor.states[a].edge, monitor.states[a].position) != since[a]]

        docked = {a: (monitor.states[a].edge, monitor.states[a].position) for a in spec["ids"]}
        wait_until(lambda: moved(ours, docked), wait, "an AGV of region 0 to leave its station", check=check)
        assert probe.change_lifecycle_state("/traffic_r1", Transition.TRANSITION_ACTIVATE, wait)
        r1.wait_for_log("joined the running fleet", wait)
        wait_until(lambda: (regions().get("1") or {}).get("started"), wait, "region 1 to report its start",
                   lambda: str(regions().get("1")), check=check)
        r1_status = regions()["1"]
        assert r1_status["joined"] and not r1_status["resumed"], r1_status
        theirs = set(r1_status["owned"])
        assert theirs and not theirs & set(regions()["0"]["owned"]), regions()
        wait_until(lambda: moved(theirs, docked), wait, f"region 1's AGVs {sorted(theirs)} to move", check=check)
        wait_until(lambda: monitor.snapshot()["ownership"]["checks"] > 5, wait, "ownership checks on both regions",
                   check=check)
        snap = monitor.snapshot()
        assert snap["min_separation"] >= spec["fleet"]["min_separation"] - 1e-9, snap["min_separation"]
        own = snap["ownership"]
        assert own["two_commanders"] == [] and own["no_owner"] == [], own
        for r in ("0", "1"):
            assert regions()[r]["step_errors"] == 0, regions()[r]
        print(f"\nregion 1 joined: took {sorted(theirs)}; region 0 owned {sorted(ours)} at its start; "
              f"{own['checks']} ownership checks; least separation {snap['min_separation']:.3f} m")
    finally:
        probe.close()
        monitor.close()
