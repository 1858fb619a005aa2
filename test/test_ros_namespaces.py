"""Issue 17: two systems in one ROS domain under two namespaces (`agv run --namespace`), no cross-talk;
`agv monitor --namespace` watches one of them."""

from __future__ import annotations

import json
import signal
import sys

AGV = [sys.executable, "-m", "agv_graph_control.cli.main"]
NAMESPACES = ("fleet_a", "fleet_b")


def test_two_circulating_systems_share_a_domain_under_two_namespaces(ros_env, processes, ros_probe, tmp_path):
    from std_msgs.msg import String

    from agv_graph_control.recording import read_recording_so_far

    # --duration is only a deadline: each run is ended (Ctrl-C) once both have docked, not after a
    # fixed time that a busy machine may spend starting the nodes.
    records = {ns: tmp_path / f"{ns}.jsonl" for ns in NAMESPACES}
    runs = {ns: processes.start(AGV + ["run", "circulating", "--namespace", ns, "--duration", "200",
                                       "--no-monitor", "--json", "--record", str(records[ns])], f"run_{ns}")
            for ns in NAMESPACES}
    probe = ros_probe  # in the root namespace: sees both systems' graphs
    for ns in NAMESPACES:
        probe.subscribe(String, f"/{ns}/agv/events", "event")

    def publishers(topic):
        return [(i.node_namespace, i.node_name) for i in probe.get_publishers_info_by_topic(topic)]

    def cross_talk():
        """What is wrong with the graph now (empty when each system is whole and alone)."""
        wrong = []
        for ns in NAMESPACES:
            for i in ("x", "y"):
                # Exactly this namespace's vehicle publishes its state; only this namespace's
                # nodes (supervisor, monitor, the peer vehicle) subscribe to it.
                pubs = publishers(f"/{ns}/agv/{i}/state")
                if pubs != [(f"/{ns}", f"vehicle_{i}")]:
                    wrong.append(f"/{ns}/agv/{i}/state published by {pubs}")
                subs = {(s.node_namespace, s.node_name)
                        for s in probe.get_subscriptions_info_by_topic(f"/{ns}/agv/{i}/state")}
                if {n for n, _ in subs} != {f"/{ns}"} or not {"supervisor", "monitor"} <= {m for _, m in subs}:
                    wrong.append(f"/{ns}/agv/{i}/state subscribed by {sorted(subs)}")
                cmd = publishers(f"/{ns}/agv/{i}/cmd")
                if cmd != [(f"/{ns}", "supervisor")]:
                    wrong.append(f"/{ns}/agv/{i}/cmd published by {cmd}")
        # (the probe itself subscribes to the root namespace's /agv/... topics: nobody publishes there)
        outside = [n for n, _ in probe.get_topic_names_and_types()
                   if n.startswith("/agv/") and probe.count_publishers(n) > 0]
        if outside:
            wrong.append(f"published outside the namespaces: {outside}")
        seen["wrong"] = wrong
        return not wrong

    seen = {"wrong": []}
    try:
        # Discovery reports endpoints before their node names: wait until the graph is complete.
        probe.wait_for(cross_talk, 90.0, "both systems, each alone in its namespace")
    except TimeoutError:
        raise AssertionError("; ".join(seen["wrong"])) from None
    # Two docking events in each namespace, and one in each runner's own recording (its monitor is
    # a subscriber of its own, which may match and receive later than the probe).
    def recorded(ns) -> int:
        rec = read_recording_so_far(records[ns])
        return 0 if rec is None else len(rec.of_kind("event"))

    probe.wait_for(lambda: all(len(probe.get(f"/{ns}/agv/events")) >= 2 and recorded(ns) >= 1 for ns in NAMESPACES),
                   120.0, "two docking events in each namespace, one in each runner's recording")
    # `agv monitor --namespace NS` watches one of them (nothing is published outside the namespaces,
    # checked above: a monitor in the root namespace would hear nothing).
    import subprocess

    watch = subprocess.run(AGV + ["monitor", "--namespace", NAMESPACES[0], "--once", "--json", "--timeout", "40"],
                           capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
    assert watch.returncode == 0, watch.stderr[-2000:]
    snap = json.loads(watch.stdout.strip().splitlines()[-1])
    assert all(snap["agvs"][i] is not None for i in ("x", "y")) and snap["cspace"]["mode"] == "circulating", snap
    for ns in NAMESPACES:
        runs[ns].send_signal(signal.SIGINT)
    for ns in NAMESPACES:
        p = runs[ns]
        assert p.wait(60.0) == 0, p.log()
        summary = json.loads(next(line for line in p.log().splitlines() if line.startswith("{")))
        assert summary["namespace"] == f"/{ns}"
        assert summary["failure"] is None and not summary["safety_violated"]
        # Each supervisor docked its own two AGVs (a protective stop for a late state may
        # happen on a loaded machine: it is the safety response, not cross-talk).
        assert summary["docking_events"] >= 1, summary
        assert set(summary["refused_commands"]) == {"x", "y"}
