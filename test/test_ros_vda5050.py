"""The circulating demo through the VDA 5050 bridge: two simulated VDA 5050 AGVs, a real broker.

mosquitto (started here on a free loopback port with its own config in tmp_path, ended by its
PID), two `agv vda5050 agv` processes, the bridge (`agv vda5050 bridge`, the `vda5050_bridge`
node) and the supervisor. Checked:
docking events with every separation at or above min_separation (stamped states), then a
broker restart: the supervisor stops (the states go stale), and after the restart the AGVs'
orders are cleanly restarted and the docking events go on, still with no violation. On a busy
machine this found a standstill after the restart (an AGV reported a rounding error short of a
dead end, docs/vda5050.md "Connection"); the bridge's status ``age_ms`` is printed.
"""

from __future__ import annotations

import signal
import sys

import pytest

from agv_graph_control.process_client import wait_until
from agv_graph_control.vda5050.broker import INSTALL_HINT, Broker, find_mosquitto

pytestmark = pytest.mark.skipif(find_mosquitto() is None,
                                reason=f"needs the MQTT broker mosquitto: {INSTALL_HINT}")

MIN_SEP = 0.1


def _agv(processes, serial: str, edge: str, position: float, port: int):
    return processes.start([sys.executable, "-m", "agv_graph_control.cli.main", "vda5050", "agv",
                            "--serial", serial, "--edge", edge, "--position", str(position),
                            "--port", str(port)], f"agv_{serial}")


def _alive(processes) -> None:
    dead = processes.dead()
    if dead:
        raise RuntimeError("a process ended: " + "; ".join(p.describe() for p in dead))


def _system(processes, ros_probe, port: int, x=("e1", 0.2), y=("e1", 0.6), then=None, cli=False):
    """The two simulated AGVs, the bridge and the circulating supervisor; (AGV processes, bridge).
    ``then(bridge)``, optional, is called once they are started (before their states are awaited).
    ``cli``: the bridge as ``agv vda5050 bridge`` starts it, else as the node executable."""
    agvs = [_agv(processes, "x", *x, port), _agv(processes, "y", *y, port)]
    if cli:
        bridge = processes.start([sys.executable, "-m", "agv_graph_control.cli.main", "vda5050", "bridge",
                                  "--agv-ids", "x", "y", "--port", str(port)], "vda5050_bridge")
    else:
        bridge = processes.node("vda5050_bridge", "vda5050_bridge", {"agv_ids": ["x", "y"], "broker_port": port})
    processes.node("supervisor", "supervisor",
                   {"mode": "circulating", "agv_ids": ["x", "y"], "state_timeout": 0.3,
                    "min_separation": MIN_SEP, "dock_tol": 0.001})
    ros_probe.check = lambda: _alive(processes)
    if then is not None:
        then(bridge)
    # Events may come before the probe's state subscription has matched the bridge (the AGVs may
    # start docked): wait for the states, so that the separations judged later are there.
    ros_probe.wait_ready(60.0)
    return agvs, bridge


def broker_outage(broker, agvs, statuses, check=None, sig=signal.SIGTERM, during=None,
                  timeout: float = 30.0) -> dict:
    """Stop ``broker`` (``sig``), wait for the protective stop, call ``during()``, start the broker
    again on its port.

    The protective stop: every AGV's bridge status (``statuses()``: AGV id -> status) in
    ``protective_stop`` for the lost broker, and every AGV process (``agvs``) logging the loss.
    Returns those statuses (what the bridge held when the broker went: position, authority).
    """
    broker.stop(sig=sig)
    stopped = wait_until(lambda: (st := statuses()) and all(
        d.get("state") == "protective_stop" and "broker" in (d.get("reason") or "") for d in st.values()) and st,
        timeout, "every AGV's bridge status in a protective stop for the lost broker", lambda: str(statuses()),
        check=check)
    for p in agvs:
        p.wait_for_log("lost the broker", timeout)
    if during is not None:
        during()
    broker.start()
    return stopped


def _judged_separation(ros_probe) -> float:
    """The least separation seen, once the probe has judged one (it needs both AGVs' states)."""
    ros_probe.wait_for(lambda: ros_probe.min_separation() is not None, 30.0, "a judged separation")
    return ros_probe.min_separation()


def test_circulating_through_the_bridge_and_a_broker_restart(processes, ros_probe, tmp_path):
    broker = Broker(tmp_path / "broker").start()
    try:
        agvs, bridge = _system(processes, ros_probe, broker.port, cli=True)  # `agv vda5050 bridge`
        syms = ros_probe.wait_for_events(4, timeout=60.0)
        sep = _judged_separation(ros_probe)
        assert sep >= MIN_SEP, ros_probe.describe()
        before = len(ros_probe.stops())
        # The statuses are on their own topics: wait for one that has counted the orders.
        status = ros_probe.wait_for(lambda: (st := ros_probe.statuses()).get("x", {}).get("orders", 0) > 0
                                    and "y" in st and st, 30.0, "x's status counting its orders")
        assert status["x"]["vda5050"], status
        orders = {i: status[i]["orders"] for i in ("x", "y")}

        broker_outage(broker, agvs, ros_probe.statuses, ros_probe.check, during=lambda: ros_probe.wait_for(
            lambda: any(s.source == "supervisor" and "stale" in s.reason for s in ros_probe.stops()[before:]),
            30.0, "the supervisor's protective stop for stale states"))
        n = len(ros_probe.symbols())
        ros_probe.wait_for_events(n + 3, timeout=60.0)
        sep = _judged_separation(ros_probe)
        assert sep >= MIN_SEP, ros_probe.describe()
        # The statuses are on their own topics, maybe later than the events: wait for both online
        # and driven on by orders sent after the reconnection.
        status = ros_probe.wait_for(lambda: (st := ros_probe.statuses()) and all(
            st.get(i, {}).get("connection") == "ONLINE" and st[i].get("broker") and st[i]["orders"] > orders[i]
            for i in ("x", "y")) and st, 30.0, "both AGVs' statuses online with the broker, with new orders")
        for i in ("x", "y"):
            assert status[i]["refused"] == 0, status[i]  # nothing refused either way
        bridge.wait_for_log("lost the MQTT broker", 30.0)  # its log, not inferred from the statuses
        print(f"\nevents before the restart {len(syms)}, after {len(ros_probe.symbols()) - n}; "
              f"min separation {sep:.4f}; " + "; ".join(f"{i}: orders {d['orders']}, expired {d['expired']}, "
                                                         f"age_ms {d['age_ms']}" for i, d in status.items()))
    finally:
        broker.stop()


def test_two_agvs_standing_at_dead_ends_circulate_on(processes, ros_probe, tmp_path):
    # Where the AGVs stood for good after a broker restart on a busy machine: the dead ends of
    # e1 and e2, with no order (the bridge places them by their agvPosition). The broker starts
    # after the bridge: with autostart it waits inactive, and activates itself once it is reached.
    from test_ros_lifecycle import get_state

    broker = Broker(tmp_path / "broker")

    def start_broker(bridge):
        bridge.wait_for_log("activates once the broker is reached", 30.0)
        assert get_state(ros_probe, "vda5050_bridge") == "inactive"
        broker.start()

    try:
        _system(processes, ros_probe, broker.port, x=("e1", 1.0), y=("e2", 1.0), then=start_broker)
        ros_probe.wait_for(lambda: get_state(ros_probe, "vda5050_bridge") == "active", 30.0,
                           "the bridge active (it activated itself once the broker was reached)")
        syms = ros_probe.wait_for_events(3, timeout=60.0)
        sep = _judged_separation(ros_probe)
        assert sep >= MIN_SEP, ros_probe.describe()
        assert syms[0] == "(x1y2)", syms
        ros_probe.wait_for(lambda: ros_probe.statuses().get("x", {}).get("orders", 0) > 0, 30.0,
                           "x's status counting its orders")
    finally:
        broker.stop()


def test_agv_run_circulating_vda5050_runs_the_demo_through_the_bridge(ros_env, tmp_path):
    """`agv run circulating_vda5050`, as a user types it: the runner starts the loopback broker, the
    two simulated VDA 5050 AGVs, the bridge and the supervisor from the config's sections; the demo
    docks through the bridge, the separation kept, and everything ends at --duration."""
    import json
    import subprocess

    done = subprocess.run([sys.executable, "-m", "agv_graph_control.cli.main", "run", "circulating_vda5050",
                           "--duration", "10", "--json", "--no-monitor"], capture_output=True, text=True,
                          timeout=180, stdin=subprocess.DEVNULL)
    assert done.returncode == 0, (done.stdout[-2000:], done.stderr[-3000:])
    s = json.loads(done.stdout.strip().splitlines()[-1])
    print(f"\nagv run circulating_vda5050: {s['docking_events']} docking events in {s['duration']} s, "
          f"least separation {s['min_separation']}, startup {s['startup']} s")
    assert s["ended_by"] == "duration" and s["failure"] is None and not s["safety_violated"], s
    assert s["docking_events"] >= 1 and s["min_separation"] >= s["min_separation_allowed"], s
    assert {"vda5050agv_x", "vda5050agv_y", "vda5050_bridge", "supervisor"} <= set(s["pids"]), s["pids"]
