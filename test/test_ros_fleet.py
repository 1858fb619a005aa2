"""The fleet over ROS 2, real processes: 8 AGVs, traffic supervisor, dispatcher, a vehicle killed.

One system of 8 AGVs on the warehouse layout: six vehicles three to a process (the
multi-threaded host) and two as processes of their own (both routes), the traffic
supervisor and the dispatcher. Orders go in on /fleet/orders; an impossible one is
refused with the reason; one single-process vehicle is killed (SIGKILL) and restarted
from its state file while it carries out an order. Asserted: no two AGVs ever closer than
the authorities' floor (judged from the stamped states), every order done, and each done
order's AGV seen standing at its pick station and then at its drop station.
"""

from __future__ import annotations

import signal

import pytest

from agv_graph_control.process_client import wait_until

pytestmark = pytest.mark.ros


def _short_orders(layout, starts, count):
    """One short order per AGV: the nearest free station as pick, the nearest free one to it as drop."""
    lay = layout
    taken = set(starts)
    out = []
    for s in starts[:count]:
        u = lay.graph.vertex_index(s)
        free = [n for n in lay.station_names if n not in taken]
        pick = min(free, key=lambda n: lay.distance[u, lay.graph.vertex_index(n)])
        taken.add(pick)
        free = [n for n in lay.station_names if n not in taken]
        p = lay.graph.vertex_index(pick)
        drop = min(free, key=lambda n: lay.distance[p, lay.graph.vertex_index(n)])
        taken.add(drop)
        out.append({"pick": pick, "drop": drop})
    return out


def test_eight_agvs_orders_done_safely_and_a_vehicle_killed_and_restarted(processes, tmp_path):
    import yaml

    from agv_graph_control.cli.run_fleet import read_fleet_config
    from agv_graph_control.fleet.layout import FleetLayout
    from agv_graph_control.graph import load_graph
    from agv_graph_control.nodes.fleet_monitor import FleetMonitor
    from agv_graph_control.nodes.fleet_runner import plan, vehicle_host_command
    from agv_graph_control.process_client import node_command

    cfg = tmp_path / "fleet.yaml"
    cfg.write_text(yaml.safe_dump({"fleet": {"graph": "warehouse", "agvs": 8, "seed": 0, "dwell": 1.0,
                                             "max_speed": 2.0, "max_acceleration": 1.0,
                                             "deceleration": 4.0, "vehicles_per_process": 3}}))
    spec = read_fleet_config(cfg)
    params, procs = plan(spec, tmp_path / "run")
    names = [f"vehicle_{a}" for a in spec["ids"]]
    graph = load_graph("warehouse")
    layout = FleetLayout(graph)
    monitor = FleetMonitor(spec["ids"], graph, node_name="test_fleet_monitor")
    try:
        processes.start(node_command("traffic", "traffic", params_file=params), "traffic")
        processes.start(node_command("dispatcher", "dispatcher", params_file=params), "dispatcher")
        processes.start(vehicle_host_command(names[0:3], params), "vehicles_0")
        processes.start(vehicle_host_command(names[3:6], params), "vehicles_1")
        for n in names[6:]:
            processes.start(node_command("vehicle", n, params_file=params), n)

        killed = set()

        def check():
            dead = [p for p in processes.dead() if p.pid not in killed]
            if dead:
                raise AssertionError(f"{dead[0].name} died:\n{dead[0].log_tail(20)}")

        wait_until(lambda: (monitor.snapshot()["traffic"] or {}).get("started"), 60.0,
                   "the traffic supervisor to start", lambda: str(monitor.snapshot()["traffic"]), check=check)
        wait_until(lambda: monitor.count_subscribers("/fleet/orders") > 0, 30.0, "the dispatcher's subscription")
        # The control processes run SCHED_FIFO 40 where this machine permits it, the dispatcher not.
        from agv_graph_control.nodes.realtime import report, rt_permitted

        sched = report(processes.processes)
        assert set(sched) == {"traffic", "vehicles_0", "vehicles_1", "vehicle_a6", "vehicle_a7"}, sched
        if rt_permitted():
            assert set(sched.values()) == {"fifo 40"}, sched
        orders = _short_orders(layout, spec["starts"], 8)
        monitor.submit(orders + [{"pick": "dock0", "drop": "dock0", "request_id": "bad"}])
        wait_until(lambda: sum(1 for o in monitor.order_list() if o["state"] != "queued") >= 8, 30.0,
                   "8 orders assigned", lambda: str(monitor.order_list()), check=check)
        # The reply is on its own topic (/fleet/order_reply): it may come after the order list.
        refused = wait_until(lambda: [r for r in monitor.replies if r.get("request_id") == "bad"], 30.0,
                             "the reply to the bad order", lambda: str(monitor.replies), check=check)
        assert not refused[0]["accepted"] and "same station" in refused[0]["reason"], refused

        # Kill a7 (its own process) while it works on its order, restart it from its state file.
        victim = processes.by_name("vehicle_a7")
        wait_until(lambda: any(o["agv"] == "a7" and o["state"] in ("assigned", "picking", "carrying")
                               for o in monitor.order_list()), 30.0, "a7 to work on an order")
        killed.add(victim.pid)
        victim.send_signal(signal.SIGKILL)
        victim.wait(10.0)
        restarted = processes.start(node_command("vehicle", "vehicle_a7", params_file=params), "vehicle_a7")
        restarted.wait_for_log("resuming from", 30.0)

        def enough_done():
            done = [o for o in monitor.order_list() if o["state"] == "done"]
            return len(done) >= 6 and any(o["agv"] == "a7" for o in done)

        wait_until(enough_done, 150.0, "6 orders done, a7's among them",
                   lambda: str([(o["id"], o["agv"], o["state"]) for o in monitor.order_list()]), check=check)
        snap = monitor.snapshot()
        assert snap["min_separation"] is not None
        assert snap["min_separation"] >= spec["fleet"]["min_separation"] - 1e-9, snap
        assert snap["orders_failed"] == 0
        assert snap["orders_refused"] == 1
        done = [o for o in monitor.order_list() if o["state"] == "done"]
        for o in done:
            assert [s for s, _ in o["history"]] == ["queued", "assigned", "picking", "carrying", "done"], o

        # The visits come from the AGVs' states, the statuses from their own topics: maybe later
        # than the order list. Wait for them, then judge.
        def visited(o):
            seen = [v for v, _ in monitor.visits_of(o["agv"])]
            return o["pick"] in seen and o["drop"] in seen[seen.index(o["pick"]) + 1:]

        wait_until(lambda: all(map(visited, done)), 30.0, "each done order's AGV seen at its pick, then its drop",
                   lambda: str([(o["agv"], o["pick"], o["drop"], [v for v, _ in monitor.visits_of(o["agv"])])
                                for o in done if not visited(o)]), check=check)
        wait_until(lambda: (monitor.vehicle_status.get("a7") or {}).get("resumed") is True, 30.0,
                   "a7's status saying it resumed", lambda: str(monitor.vehicle_status.get("a7")), check=check)
        # Every vehicle watches every other one: a0 and a4 through their process's peer hub (one
        # subscription per peer for the process, nodes/peer_hub.py), a6 through its own.
        for a in ("a0", "a4", "a6"):
            wait_until(lambda a=a: (set((monitor.vehicle_status.get(a) or {}).get("peers", ()))
                                    == set(spec["ids"]) - {a}), 30.0, f"{a} watching the 7 other vehicles", lambda a=a: str(monitor.vehicle_status.get(a)),
                       check=check)
    finally:
        monitor.close()
