"""A simulated VDA 5050 AGV process on a real broker, driven by the bridge's core (no ROS).

mosquitto on a free loopback port (config in tmp_path, ended by its PID), one `agv vda5050
agv` process, and in this process a paho link with a `VdaVehicle` granting authorities as the
supervisor would: the AGV drives; a broker restart is survived with a clean resume; its last will
says CONNECTIONBROKEN when it is killed, and restarted it reconnects and is driven on.
"""

from __future__ import annotations

import os

import signal
import sys
import threading
import time

import pytest

from agv_graph_control.control.kinematics import Motion
from agv_graph_control.control.movement_authority import default_deceleration, grant, route_speeds
from agv_graph_control.graph import load_graph
from agv_graph_control.process_client import NodeProcess, wait_until
from agv_graph_control.vda5050.bridge import VdaVehicle
from agv_graph_control.vda5050.broker import INSTALL_HINT, Broker, find_mosquitto
from agv_graph_control.vda5050.mqtt import MqttLink
from agv_graph_control.vda5050.protocol import DEFAULT_MANUFACTURER, parse_topic, topic_name

pytestmark = pytest.mark.skipif(find_mosquitto() is None,
                                reason=f"needs the MQTT broker mosquitto: {INSTALL_HINT}")
G = load_graph("Y")


class Driver:
    """The bridge's core for AGV x on a paho link, granting a motion towards v0 and out on e2."""

    def __init__(self, port: int):
        self.v = VdaVehicle("x", G, DEFAULT_MANUFACTURER, "x", default_deceleration(1.0), map_id="Y")
        self.lock = threading.Lock()
        t = lambda k: topic_name("uagv", DEFAULT_MANUFACTURER, "x", k)  # noqa: E731
        self.topic = t
        self.refusals = []
        self.link = MqttLink("test-driver", "127.0.0.1", port, [t(k) for k in ("state", "connection", "factsheet")],
                             self.on_message, self.up, self.down)
        self.link.start()

    def up(self):
        with self.lock:
            self.v.broker_back()

    def down(self):
        with self.lock:
            self.v.broker_lost()

    def send(self, out):
        for kind, msg in out:
            self.link.publish(self.topic(kind), msg, kind)

    def on_message(self, topic, payload):
        kind = parse_topic(topic)[4]
        with self.lock:
            now = time.time()
            out, why = self.v.on_message(kind, payload, now)
            if why:
                self.refusals.append(why)
            self.send(out)
            self.send(self.v.tick(now))
            got = self.v.state_for_supervisor() if kind == "state" else None
            if got is not None:
                st, _ = got
                m = Motion("e1", -0.5, "e2", 0.5) if st.edge == "e1" else Motion(st.edge, 0.5 if st.position < 0.9 else 0.0)
                a, m2 = grant(G, st, m, {}, 0.1, 0.5, default_deceleration(1.0), 1.0)
                out, _ = self.v.offer(a, route_speeds(a, m2), now)
                self.send(out)

    def where(self):
        with self.lock:
            st = self.v.last_state
            return None if st is None else (st.edge, st.position)


@pytest.mark.slow
def test_an_agv_process_on_a_broker_drives_survives_a_broker_restart_and_its_will_is_heard(tmp_path):
    broker = Broker(tmp_path / "broker").start()
    agv = NodeProcess("agv_x", [sys.executable, "-m", "agv_graph_control.cli.main", "vda5050", "agv",
                                "--serial", "x", "--edge", "e1", "--position", "0.5", "--port", str(broker.port)],
                      tmp_path / "agv_x.log")
    drv = Driver(broker.port)
    try:
        wait_until(lambda: (drv.where() or ("", 1.0))[0] == "e2", 30.0, "the AGV driving onto e2",
                   lambda: f"{drv.where()}, {drv.v.status()}, log: {agv.log_tail()}")
        assert drv.v.counts["orders"] > 3 and drv.v.factsheet is not None
        assert drv.v.deceleration == pytest.approx(default_deceleration(1.0))
        broker.stop()
        wait_until(lambda: "lost the broker" in agv.log(), 30.0, "the AGV noticing the lost broker")
        # The bridge side hears of the lost broker through its own client, which may be later than
        # the AGV on a busy machine: wait for it (the supervisor would see the state go stale).
        wait_until(lambda: drv.v.state_for_supervisor() is None, 30.0, "the bridge withholding the state",
                   lambda: f"{drv.v.status()}")
        broker.start()
        wait_until(lambda: drv.v.state_for_supervisor() is not None, 30.0, "a clean resume after the restart",
                   lambda: f"{drv.v.status()}")
        assert drv.v.held is None or drv.v.planner.order_id != "x-1"
        here = drv.where()
        wait_until(lambda: drv.where() != here, 30.0, "the AGV moving again", lambda: f"{drv.v.status()}")
        # Killed without a goodbye: the broker publishes its last will.
        agv.send_signal(signal.SIGKILL)
        wait_until(lambda: drv.v.connection == "CONNECTIONBROKEN", 30.0, "the last will CONNECTIONBROKEN",
                   lambda: f"{drv.v.status()}")
        assert drv.v.state_for_supervisor() is None
        # The AGV comes back (restarted where it stood, as a real AGV reconnects): ONLINE, its
        # states flow again after the old order is cancelled, and a new order drives it on.
        orders = drv.v.counts["orders"]
        edge, position = drv.where()
        agv = NodeProcess("agv_x", [sys.executable, "-m", "agv_graph_control.cli.main", "vda5050", "agv",
                                    "--serial", "x", "--edge", edge, "--position", f"{position:.4f}",
                                    "--port", str(broker.port)], tmp_path / "agv_x.2.log")
        wait_until(lambda: drv.v.connection == "ONLINE" and drv.v.state_for_supervisor() is not None, 30.0,
                   "the reconnected AGV's states forwarded again", lambda: f"{drv.v.status()}, log: {agv.log_tail()}")
        wait_until(lambda: drv.v.counts["orders"] > orders, 30.0, "a new order for the reconnected AGV",
                   lambda: f"{drv.where()}, {drv.v.status()}")
        back = drv.where()
        print(f"\nkilled at {edge}:{position:.3f}; reconnected, new orders {drv.v.counts['orders'] - orders}")
        if edge == "e1" or position < 0.85:  # the driver grants motion up to e2:0.9
            wait_until(lambda: (w := drv.where()) is not None and (w[0] != back[0] or abs(w[1] - back[1]) > 1e-3),
                       30.0, "the reconnected AGV driven on", lambda: f"{back} -> {drv.where()}, {drv.v.status()}")
        assert not [r for r in drv.refusals if "schema" in r], drv.refusals[:3]
    finally:
        drv.link.stop()
        agv.stop()
        broker.stop()


def _dead(pid: int) -> bool:
    """Gone, or a zombie (it ended; its new parent has not reaped it yet)."""
    try:
        with open(f"/proc/{pid}/status", encoding="utf-8") as f:
            return "\nState:\tZ" in f.read()
    except FileNotFoundError:
        return True


def test_the_broker_ends_with_the_process_that_started_it_even_sigkilled(tmp_path):
    """mosquitto is no node of ours: it used to run on under PID 1 after its starter was killed."""
    import subprocess

    code = ("import sys, time\n"
            "from agv_graph_control.vda5050.broker import Broker\n"
            f"b = Broker({str(tmp_path / 'b')!r}).start()\n"
            "print(b.proc.proc.pid, flush=True)\n"
            "time.sleep(120)\n")
    starter = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        pid = int(starter.stdout.readline())
        assert not _dead(pid)
        starter.send_signal(signal.SIGKILL)
        starter.wait(10)
        deadline = time.monotonic() + 10
        while not _dead(pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _dead(pid), "mosquitto outlived the process that started it"
    finally:
        starter.kill()
        try:
            os.kill(pid, signal.SIGKILL)
        except (ProcessLookupError, UnboundLocalError):
            pass
