"""The MQTT side of VDA 5050 (paho-mqtt 2.x): a client that reconnects, and the simulated AGV's loop.

QoS as the specification recommends: 0 for ``order``, ``instantActions``, ``state`` and
``visualization``; 1 and retained for ``connection`` (with the last will ``CONNECTIONBROKEN``)
and ``factsheet``.
"""

from __future__ import annotations

import queue
import signal
import threading
import time

from agv_graph_control.vda5050.protocol import DEFAULT_INTERFACE, encode, parse_topic, topic_name

QOS = {"order": 0, "instantActions": 0, "state": 0, "visualization": 0, "connection": 1, "factsheet": 1}
RETAIN = {"connection", "factsheet"}
#: Seconds without the broker after which the simulated AGV says so (and again every as many).
NO_BROKER_EVERY = 5.0


class MqttLink:
    """One paho client on a loopback or remote broker that keeps reconnecting (0.2 s to 1 s apart).

    Parameters
    ----------
    client_id : str
    host, port : the broker
    subscriptions : list of str
        Topic filters, subscribed again on every connect.
    on_message : callable(topic, payload)
        Called in paho's network thread.
    on_connect, on_disconnect : callable(), optional
        Called in paho's network thread.
    will : (topic, bytes), optional
        The last will, published retained with QoS 1 by the broker when the link breaks.
    """

    def __init__(self, client_id: str, host: str, port: int, subscriptions, on_message,
                 on_connect=None, on_disconnect=None, will=None):
        import paho.mqtt.client as mqtt

        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=client_id,
                                  protocol=mqtt.MQTTv311, clean_session=True)
        self.subscriptions = list(subscriptions)
        self._on_message, self._on_connect, self._on_disconnect = on_message, on_connect, on_disconnect
        self.connected = threading.Event()
        self.client.on_connect = self._connected
        self.client.on_disconnect = self._disconnected
        self.client.on_message = lambda _c, _u, m: self._on_message(m.topic, m.payload)
        self.client.reconnect_delay_set(min_delay=0.2, max_delay=1.0)
        if will is not None:
            self.client.will_set(will[0], will[1], qos=1, retain=True)
        self.host, self.port = host, int(port)

    def _connected(self, client, _userdata, _flags, reason_code, _properties):
        if getattr(reason_code, "is_failure", False):
            return
        for t in self.subscriptions:
            client.subscribe(t, qos=1)
        self.connected.set()
        if self._on_connect is not None:
            self._on_connect()

    def _disconnected(self, _client, _userdata, _flags, _reason_code, _properties):
        was = self.connected.is_set()
        self.connected.clear()
        if was and self._on_disconnect is not None:
            self._on_disconnect()

    def start(self) -> None:
        self.client.connect_async(self.host, self.port, keepalive=2)
        self.client.loop_start()

    def publish(self, topic: str, message: dict, kind: str) -> None:
        self.client.publish(topic, encode(message), qos=QOS[kind], retain=kind in RETAIN)

    def stop(self) -> None:
        self.client.loop_stop()
        try:
            self.client.disconnect()
        except Exception:  # noqa: BLE001 - already gone
            pass


def run_agv(agv, host: str, port: int, rate_hz: float = 50.0, interface: str = DEFAULT_INTERFACE,
            visualization_every: int = 10, duration: float | None = None, log=print) -> int:
    """Run a `SimulatedAgv` on a broker until SIGINT/SIGTERM (or ``duration`` s); returns 0.

    It integrates and publishes ``state`` at ``rate_hz``, ``visualization`` every
    ``visualization_every`` states, ``connection`` ONLINE (OFFLINE at a clean end) and its
    ``factsheet`` on every connect. Messages arrive in paho's thread and are taken in this loop.
    """
    t = lambda kind: topic_name(interface, agv.manufacturer, agv.serial, kind)  # noqa: E731
    inbox: queue.Queue = queue.Queue()
    lock = threading.Lock()

    def will():
        # The will is set before connecting, with the headerId it will carry.
        with lock:
            return t("connection"), encode(agv.connection("CONNECTIONBROKEN", time.time()))

    link = None

    def connected():
        with lock:
            link.publish(t("connection"), agv.connection("ONLINE", time.time()), "connection")
            link.publish(t("factsheet"), agv.factsheet(time.time(), 1.0 / rate_hz), "factsheet")
        log(f"connected to {host}:{port}: ONLINE on {t('connection')}")

    def disconnected():
        log(f"lost the broker {host}:{port}; reconnecting (the AGV goes on along its base and stops at its end)")

    link = MqttLink(f"{agv.manufacturer}-{agv.serial}", host, port, [t("order"), t("instantActions")],
                    lambda topic, payload: inbox.put((topic, payload)), connected, disconnected, will=will())
    stop = {"now": False}

    def on_signal(_s, _f):
        stop["now"] = True

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    link.start()
    log(f"simulated VDA 5050 AGV {agv.manufacturer}/{agv.serial} at {agv.kin.edge}:{agv.kin.position:.4g}, "
        f"broker {host}:{port}, state at {rate_hz:g} Hz on {t('state')}")
    period = 1.0 / rate_hz
    last = time.monotonic()
    start = last
    quiet_until = NO_BROKER_EVERY
    n = 0
    try:
        while not stop["now"] and (duration is None or time.monotonic() - start < duration):
            deadline = last + period
            while True:
                timeout = deadline - time.monotonic()
                try:
                    topic, payload = inbox.get(timeout=max(0.0, timeout)) if timeout > 0 else inbox.get_nowait()
                except queue.Empty:
                    break
                kind = parse_topic(topic)[4]
                why = agv.on_message(kind, payload, time.time())
                if why is not None:
                    log(f"refused {kind}: {why}")
            mono = time.monotonic()
            dt, last = min(mono - last, 5 * period), mono
            agv.step(dt)
            if not link.connected.is_set():
                if mono - start >= quiet_until:   # say so, every NO_BROKER_EVERY s, instead of nothing
                    quiet_until += NO_BROKER_EVERY
                    log(f"no broker at {host}:{port} yet ({mono - start:.0f} s); still trying (is mosquitto "
                        "running there? `agv vda5050 broker --port PORT` starts one)")
            else:
                quiet_until = mono - start + NO_BROKER_EVERY
                now = time.time()
                link.publish(t("state"), agv.state(now), "state")
                n += 1
                if n % visualization_every == 0:
                    link.publish(t("visualization"), agv.visualization(now), "visualization")
    finally:
        if link.connected.is_set():
            info = link.client.publish(t("connection"), encode(agv.connection("OFFLINE", time.time())),
                                       qos=1, retain=True)
            try:
                info.wait_for_publish(timeout=2.0)
            except (RuntimeError, ValueError):
                pass
        link.stop()
        for s, h in old.items():
            signal.signal(s, h)
    return 0
