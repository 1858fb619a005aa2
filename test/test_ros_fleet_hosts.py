"""The fleet across two "machines": network namespaces joined by a veth pair, DDS discovery over UDP.

Namespace A ("the server") runs the traffic supervisor, the dispatcher and a probe; namespace B
("the vehicle computer") runs the two vehicles (one process, two nodes). Their only link is the
veth pair (198.18.0.0/15, the benchmarking range); shared memory is switched off
(FASTDDS_BUILTIN_TRANSPORTS=UDPv4) so that every message crosses it. Asserted: orders done,
the separation floor kept; printed: the command latency the vehicles measure across the link.
Needs root and ``ip``; skipped with the reason otherwise. Namespaces and links are deleted after
(`netns.network_hosts`, shared with ``test_ros_fleet_regions_hosts.py``).
"""

from __future__ import annotations

import json
import os
import sys

import pytest
from netns import network_hosts

PROBE = r"""
import json, sys, time
from agv_graph_control.graph import load_graph
from agv_graph_control.nodes.fleet_monitor import FleetMonitor
ids, orders, floor = json.loads(sys.argv[1]), json.loads(sys.argv[2]), float(sys.argv[3])
m = FleetMonitor(ids, load_graph("warehouse"), node_name="host_probe")
deadline = time.monotonic() + 180.0
submitted = False
try:
    while time.monotonic() < deadline:
        s = m.snapshot()
        if not submitted and (s["traffic"] or {}).get("started") and m.count_subscribers("/fleet/orders"):
            m.submit(orders)
            submitted = True
        if s["orders_completed"] >= len(orders):
            break
        time.sleep(0.2)
    s = m.snapshot()
    s["latency"] = {a: {k: v.get(k) for k in ("cmd_latency_ms_p50", "cmd_latency_ms_p99", "cmd_rate_hz")}
                    for a, v in m.vehicle_status.items()}
    s.pop("traffic", None)
    print("RESULT " + json.dumps(s), flush=True)
finally:
    m.close()
"""


@pytest.fixture
def two_hosts():
    """Two namespaces joined by a veth pair, multicast routed over it (`netns.network_hosts`)."""
    with network_hosts(2, multicast=True) as hosts:
        yield [h.name for h in hosts]


# `extended`: test_ros_fleet_regions_hosts.py runs a fleet across hosts (three, with regions) in CI.
@pytest.mark.extended
def test_fleet_with_supervisors_and_vehicles_on_two_hosts(two_hosts, processes, tmp_path, ros_env):
    import yaml

    from agv_graph_control.cli.run_fleet import read_fleet_config
    from agv_graph_control.nodes.fleet_runner import plan, vehicle_host_command
    from agv_graph_control.process_client import node_command, wait_until

    ns_a, ns_b = two_hosts
    cfg = tmp_path / "fleet.yaml"
    cfg.write_text(yaml.safe_dump({"fleet": {"graph": "warehouse", "agvs": 2, "seed": 3, "dwell": 1.0,
                                             "max_speed": 2.0, "max_acceleration": 1.0, "deceleration": 4.0}}))
    spec = read_fleet_config(cfg)
    params, _ = plan(spec, tmp_path / "run")
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET", FASTDDS_BUILTIN_TRANSPORTS="UDPv4")

    def on(n, args):
        return ["ip", "netns", "exec", n, *args]

    processes.start(on(ns_a, node_command("traffic", "traffic", params_file=params)), "traffic", env=env)
    processes.start(on(ns_a, node_command("dispatcher", "dispatcher", params_file=params)), "dispatcher", env=env)
    processes.start(on(ns_b, vehicle_host_command([f"vehicle_{a}" for a in spec["ids"]], params)),
                    "vehicles", env=env)
    # Short orders next to the AGVs' start stations (a random pair can take over 90 s here).
    from agv_graph_control.fleet.layout import FleetLayout
    from agv_graph_control.graph import load_graph

    lay = FleetLayout(load_graph("warehouse"))
    taken, orders = set(spec["starts"]), []
    for s in spec["starts"]:
        near = sorted((n for n in lay.station_names if n not in taken),
                      key=lambda n: lay.distance[lay.graph.vertex_index(s), lay.graph.vertex_index(n)])
        taken.update(near[:2])
        orders.append({"pick": near[0], "drop": near[1]})
    probe = processes.start(on(ns_a, [sys.executable, "-c", PROBE, json.dumps(spec["ids"]), json.dumps(orders),
                                      str(spec["fleet"]["min_separation"])]), "probe", env=env)
    # The probe's own deadline (180 s) is for orders that take 18 s on this machine (docs/ros.md).
    wait_until(lambda: probe.poll() is not None, 240.0, "the probe to finish", probe.log_tail)
    line = [x for x in probe.log().splitlines() if x.startswith("RESULT ")]
    assert line, probe.log_tail(30)
    res = json.loads(line[-1][len("RESULT "):])
    print("cross-host command latency (ms):", res["latency"])
    assert res["orders_completed"] == len(orders), res
    assert res["min_separation"] is None or res["min_separation"] >= spec["fleet"]["min_separation"] - 1e-9
    assert sorted(res["agvs_seen"]) == sorted(spec["ids"])  # the vehicles' states crossed the link
