"""The fleet through the VDA 5050 bridge (``fleet.vehicle_kind: vda5050``), real processes.

What ``agv run FLEET_CONFIG`` starts for such a config (`fleet_runner.plan` and
`fleet_runner.start_vda_fleet`): a mosquitto broker on a free loopback port, one simulated VDA
5050 AGV per AGV docked at its start station, one bridge, the traffic supervisor and the
dispatcher. Three AGVs on loop_spurs, one short order each. Asserted, each after a bounded wait
for the very data: no two AGVs closer than the authorities' floor (judged from the stamped
states the bridge publishes), every order done with its whole history and an AGV seen at its
pick and then its drop, every AGV's commands from the traffic node alone and its states from
the bridge alone, the dispatcher's assignments and the traffic node's orders in agreement (no
AGV with two orders, no order on two AGVs), nothing refused by the bridge.

Mid-run, the orders under way and an AGV moving, the broker is killed (SIGKILL: no clean
shutdown, no will published by it) and restarted on its port (`test_ros_vda5050.broker_outage`):
every AGV's bridge status makes its protective stop for the lost broker; no AGV moves beyond the
authority it held when the broker went (the broker stays down until the traffic node sees every
AGV's state older than the authorities' validity; the first state after the restart lies on that
route, between where it was and the limit, and shows it standing); after the restart every AGV is
ONLINE again with new orders and every order completes, with the separations above.
"""

from __future__ import annotations

import pytest

import signal
import time

from agv_graph_control.process_client import wait_until
from agv_graph_control.vda5050.broker import INSTALL_HINT, find_mosquitto
from test_ros_vda5050 import _alive, broker_outage

pytestmark = [pytest.mark.ros,
              pytest.mark.skipif(find_mosquitto() is None, reason=f"needs the MQTT broker mosquitto: {INSTALL_HINT}")]

WAIT = 30.0   # generous: a busy machine
DONE_WAIT = 90.0  # one short order takes about 15 s on a quiet machine


class _StateLog:
    """Every stamped state the monitor receives, in order (its ``recorder`` hook, from its spin thread)."""

    def __init__(self):
        self.rows = []

    def write(self, kind, _t, data) -> None:
        if kind == "vehicle_state":
            self.rows.append(data)

    def close(self) -> None:
        pass

    def first_after(self, agv: str, stamp: float):
        return next((r for r in list(self.rows) if r["agv_id"] == agv and r["stamp"] > stamp), None)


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
    log = _StateLog()
    monitor = FleetMonitor(ids, graph, node_name="test_vda_fleet_monitor", recorder=log)
    broker = None
    try:
        for name, args in procs:
            processes.start(args, name)
        broker, vda = start_vda_fleet(spec, tmp_path / "run", None)
        processes.processes.extend(vda)  # ended by PID with the others
        agvs = [p for p in vda if p.kind == "vda5050agv"]

        def check():
            _alive(processes)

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

        # The broker killed mid-run (an AGV moving) and restarted.
        wait_until(lambda: any(abs(st.velocity) > 0.05 for st in list(monitor.states.values())), WAIT,
                   "an AGV moving", check=check)
        counts = {a: (monitor.vehicle_status.get(a) or {}).get("orders", 0) for a in ids}
        stops = monitor.snapshot()["protective_stops_per_agv"]
        killed = time.monotonic()
        gone = max(spec["fleet"]["validity"], spec["fleet"]["state_timeout"])

        def stale():  # the traffic node's view, while the broker is gone: every authority expired
            tr = ((monitor.snapshot()["traffic"] or {}).get("agvs") or {})
            return all((tr.get(a) or {}).get("state_age", 0.0) > gone for a in ids)

        held = broker_outage(broker, agvs, lambda: {a: monitor.vehicle_status.get(a) or {} for a in ids}, check,
                             sig=signal.SIGKILL, during=lambda: wait_until(
                                 stale, WAIT, f"the traffic status: every AGV's state older than {gone:g} s",
                                 lambda: str((monitor.snapshot()["traffic"] or {}).get("agvs")), check=check))
        restarted = time.time()  # states stamped after this went through the new broker
        outage = time.monotonic() - killed
        back = wait_until(lambda: (st := {a: monitor.vehicle_status.get(a) or {} for a in ids}) and all(
            d.get("connection") == "ONLINE" and d.get("broker") and d.get("orders", 0) > counts[a]
            for a, d in st.items()) and st, WAIT, "every AGV online with the broker again, with new orders",
            lambda: str({a: monitor.vehicle_status.get(a) for a in ids}), check=check)
        t_back = time.monotonic() - killed
        assert all(monitor.snapshot()["protective_stops_per_agv"][a] > stops[a] for a in ids), monitor.snapshot()
        resumed = []
        for a in ids:
            # Nothing moved it beyond the authority it held when the broker went: its first state
            # through the new broker is on that route, between where it was and the limit, standing.
            first_back = wait_until(lambda: log.first_after(a, restarted), WAIT, f"a state of {a} after the restart")
            p0, p1 = (held[a]["edge"], held[a]["position"]), (first_back["edge"], first_back["position"])
            auth = held[a]["authority"]
            if auth is None:
                assert graph.distance(p0, p1) <= 1e-9, (a, held[a], first_back)
            else:
                lim = tuple(auth["limit"])
                assert p1[0] in auth["edges"], (a, auth, first_back)
                assert graph.distance(p0, p1) <= graph.distance(p0, lim) + 1e-6, (a, auth, held[a], first_back)
                assert graph.distance(p1, lim) <= graph.distance(p0, lim) + 1e-6, (a, auth, held[a], first_back)
            assert first_back["velocity"] == 0.0, (a, first_back)
            resumed.append(f"{a} {p0[0]}:{p0[1]:.3f} -> {p1[0]}:{p1[1]:.3f} (limit "
                           f"{'-' if auth is None else '%s:%.3f' % tuple(auth['limit'])})")

        def done():
            return [o for o in monitor.order_list() if o["state"] == "done"]

        wait_until(lambda: len(done()) == len(ids), DONE_WAIT, "every order done after the restart",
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
        print(f"\nbroker down {outage:.2f} s (SIGKILL to restarted), resumed " + ", ".join(resumed) + "; back "
              f"online with new orders {t_back:.2f} s after the kill")
        print(f"{len(done())} order(s) done, least separation {snap['min_separation']:.3f} m (floor {floor:g}), "
              + "; ".join(f"{a}: {d['orders']} VDA orders, {d['commands']} commands" for a, d in st.items()))
    finally:
        monitor.close()
        processes.stop_all()
        if broker is not None:
            broker.stop()
