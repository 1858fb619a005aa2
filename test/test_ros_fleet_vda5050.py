"""The fleet through the VDA 5050 bridge (``fleet.vehicle_kind: vda5050``), real processes.

What ``agv run FLEET_CONFIG`` starts for such a config (`fleet_runner.plan` and
`fleet_runner.start_vda_fleet`): a mosquitto broker on a free loopback port, one simulated VDA
5050 AGV per AGV docked at its start station, one bridge, the traffic supervisor and the
dispatcher. Three AGVs on loop_spurs, one short order each. Asserted, each after a bounded wait
for the very data: no two AGVs closer than the authorities' floor (judged from the stamped
states the bridge publishes), at least one order done with its whole history and its AGV seen at
its pick and then its drop, every AGV's commands from the traffic node alone and its states from
the bridge alone, the dispatcher's assignments and the traffic node's orders in agreement (no
AGV with two orders, no order on two AGVs), nothing refused by the bridge.
"""

from __future__ import annotations

import pytest

from agv_graph_control.process_client import wait_until
from agv_graph_control.vda5050.broker import INSTALL_HINT, find_mosquitto

pytestmark = [pytest.mark.ros,
              pytest.mark.skipif(find_mosquitto() is None, reason=f"needs the MQTT broker mosquitto: {INSTALL_HINT}")]

WAIT = 30.0   # generous: a busy machine
DONE_WAIT = 90.0  # one short order takes about 15 s on a quiet machine


def _short_orders(layout, starts):
    """One short order per AGV: the nearest free station as pick, the nearest free one to it as drop."""
    taken = set(starts)
    out = []
    for s in starts:
        u = layout.graph.vertex_index(s)
        free = [n for n in layout.station_names if n not in taken]
        pick = min(free, key=lambda n: layout.distance[u, layout.graph.vertex_index(n)])
        taken.add(pick)
        free = [n for n in layout.station_names if n not in taken]
        p = layout.graph.vertex_index(pick)
        drop = min(free, key=lambda n: layout.distance[p, layout.graph.vertex_index(n)])
        taken.add(drop)
        out.append({"pick": pick, "drop": drop})
    return out


def test_a_fleet_through_the_vda5050_bridge_does_orders_safely(processes, tmp_path):
    import yaml

    from agv_graph_control.fleet.layout import FleetLayout
    from agv_graph_control.graph import load_graph
    from agv_graph_control.nodes.fleet_config import read_fleet_config
    from agv_graph_control.nodes.fleet_monitor import FleetMonitor
    from agv_graph_control.nodes.fleet_runner import plan, start_vda_fleet

    cfg = tmp_path / "fleet.yaml"
    cfg.write_text(yaml.safe_dump({"fleet": {"graph": "loop_spurs", "agvs": 3, "seed": 0, "dwell": 0.5,
                                             "max_speed": 2.0, "max_acceleration": 1.0, "deceleration": 4.0,
                                             "vehicle_kind": "vda5050"}}))
    spec = read_fleet_config(cfg)
    ids, floor = spec["ids"], spec["fleet"]["min_separation"]
    params, procs = plan(spec, tmp_path / "run")
    assert [n for n, _ in procs] == ["traffic", "dispatcher"]  # no vehicle nodes: the bridge stands in
    graph = load_graph("loop_spurs")
    monitor = FleetMonitor(ids, graph, node_name="test_vda_fleet_monitor")
    broker = None
    try:
        for name, args in procs:
            processes.start(args, name)
        broker, vda = start_vda_fleet(spec, tmp_path / "run", None)
        processes.processes.extend(vda)  # ended by PID with the others

        def check():
            dead = processes.dead()
            if dead:
                raise AssertionError(f"{dead[0].name} ended:\n{dead[0].log_tail(20)}")

        wait_until(lambda: (monitor.snapshot()["traffic"] or {}).get("started"), 60.0,
                   "the traffic supervisor to start (every VDA 5050 AGV docked)",
                   lambda: str((monitor.snapshot()["traffic"] or {}).get("reason")), check=check)
        wait_until(lambda: monitor.count_subscribers("/fleet/orders") > 0, WAIT, "the dispatcher's subscription",
                   check=check)
        monitor.submit(_short_orders(FleetLayout(graph), spec["starts"]))
        wait_until(lambda: sum(o["state"] != "queued" for o in monitor.order_list()) == len(ids), WAIT,
                   "every order assigned", lambda: str(monitor.order_list()), check=check)

        # The dispatcher's orders and the traffic node's agree: while the orders are under way,
        # wait for the traffic status that reports the dispatcher's latest assignments, then judge it.
        def agree():
            orders = {str(o["id"]): o["agv"] for o in monitor.order_list() if o["state"] in ("assigned", "picking",
                                                                                         "carrying")}
            tr = (monitor.snapshot()["traffic"] or {}).get("agvs") or {}
            on = {a: str(d["order"]) for a, d in tr.items() if d.get("order") is not None}
            return (orders, on) if orders and {o: a for a, o in on.items()} == orders else None

        orders, on = wait_until(agree, WAIT, "the traffic status agreeing with the dispatcher's orders",
                                lambda: str((monitor.order_list(), (monitor.snapshot()["traffic"] or {}).get("agvs"))),
                                check=check)
        assert len(set(orders.values())) == len(orders) and len(set(on.values())) == len(on)

        def done():
            return [o for o in monitor.order_list() if o["state"] == "done"]

        wait_until(done, DONE_WAIT, "an order done",
                   lambda: str([(o["id"], o["agv"], o["state"]) for o in monitor.order_list()]), check=check)
        for o in done():
            assert [s for s, _ in o["history"]] == ["queued", "assigned", "picking", "carrying", "done"], o
        first = done()[0]

        # Safety, from the stamped states the bridge publishes (every AGV's, judged pairwise).
        wait_until(lambda: set(monitor.snapshot()["agvs_seen"]) == set(ids) and
                   monitor.snapshot()["min_separation"] is not None, WAIT, "every AGV's states, a separation")
        snap = monitor.snapshot()
        assert snap["min_separation"] >= floor - 1e-9, snap
        assert snap["orders_failed"] == 0, snap

        # The done order's AGV was seen standing at its pick, then at its drop (its states).
        def visited():
            seen = [v for v, _ in monitor.visits_of(first["agv"])]
            return first["pick"] in seen and first["drop"] in seen[seen.index(first["pick"]) + 1:]

        wait_until(visited, WAIT, f"{first['agv']} seen at {first['pick']}, then at {first['drop']}",
                   lambda: str(monitor.visits_of(first["agv"])), check=check)

        # One commander per AGV (the traffic node), one state source (the bridge: no vehicle node).
        for a in ids:
            for topic in (f"/agv/{a}/cmd", f"/agv/{a}/state"):
                wait_until(lambda: monitor.count_publishers(topic) > 0, WAIT, f"a publisher of {topic}")
                assert monitor.count_publishers(topic) == 1, topic

        # The bridge turned authorities into VDA 5050 orders and refused nothing (its statuses).
        def bridged():
            st = {a: monitor.vehicle_status.get(a) or {} for a in ids}
            ok = all(d.get("vda5050") and d.get("connection") == "ONLINE" and d.get("commands", 0) > 0
                     for d in st.values()) and st[first["agv"]].get("orders", 0) > 0
            return st if ok else None

        st = wait_until(bridged, WAIT, "the bridge's statuses: every AGV online and commanded",
                        lambda: str({a: monitor.vehicle_status.get(a) for a in ids}), check=check)
        for a in ids:
            assert st[a]["refused"] == 0, st[a]
        print(f"\n{len(done())} order(s) done, least separation {snap['min_separation']:.3f} m (floor {floor:g}), "
              + "; ".join(f"{a}: {d['orders']} VDA orders, {d['commands']} commands" for a, d in st.items()))
    finally:
        monitor.close()
        processes.stop_all()
        if broker is not None:
            broker.stop()
