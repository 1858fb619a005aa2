"""Shared test fixtures: an isolated ROS 2 environment and a probe node for integration tests.

Tests that start ROS use the ``ros_env`` fixture (one free ROS_DOMAIN_ID for
the session, localhost-only discovery, logs in a temporary folder, set in
``os.environ`` before any child starts) and ``ros_probe`` (an rclpy node in its
own Context, spun in a thread, that records what it hears). They are skipped
when rclpy is not importable (for example under the system Python before
``make venv``).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _have_rclpy() -> bool:
    try:
        import rclpy  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.fixture(scope="session")
def ros_env(tmp_path_factory):
    """Isolated ROS environment for the session; yields the domain id."""
    if not _have_rclpy():
        pytest.skip("rclpy is not importable: run with .venv/bin/python (make venv)")
    from domain_coordinator import domain_id

    saved = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                                             "ROS_LOG_DIR")}
    with domain_id() as did:
        os.environ["ROS_DOMAIN_ID"] = str(did)
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        os.environ["ROS_LOG_DIR"] = str(tmp_path_factory.mktemp("ros_log"))
        try:
            yield did
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v


class RosProbe:
    """A test-side rclpy node: subscribe, publish, wait with deadlines."""

    def __init__(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context)
        self.node = rclpy.create_node("test_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self.messages: dict[str, list] = {}
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while not self._stop.is_set() and self.context.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def subscribe(self, msg_type, topic: str, qos: str):
        """Record (receipt time, message) of ``topic`` under ``self.messages[topic]``."""
        from agv_graph_control.nodes.common import QOS

        self.messages.setdefault(topic, [])

        def cb(msg, topic=topic):
            with self.lock:
                self.messages[topic].append((time.monotonic(), msg))

        self.node.create_subscription(msg_type, topic, cb, QOS[qos])

    def publisher(self, msg_type, topic: str, qos: str):
        from agv_graph_control.nodes.common import QOS

        return self.node.create_publisher(msg_type, topic, QOS[qos])

    def get(self, topic: str) -> list:
        with self.lock:
            return list(self.messages.get(topic, []))

    def json(self, topic: str) -> list:
        return [json.loads(m.data) for _, m in self.get(topic)]

    def separations(self, ids=("x", "y")) -> list:
        """Y-graph separation after every state received on ``/agv/<id>/state`` of the two ids.

        The probe must subscribe to both state topics first.
        """
        from agv_graph_control.ygraph.configuration import separation

        merged = sorted([(t, who, m) for who in ids for t, m in self.get(f"/agv/{who}/state")],
                        key=lambda r: r[0])
        last, out = {}, []
        for _, who, m in merged:
            last[who] = (int(m.name[0][1]) if m.position[0] > 0 else 0, float(m.position[0]))
            if len(last) == 2:
                (ix, a), (iy, b) = last[ids[0]], last[ids[1]]
                out.append(float(separation(ix, a, iy, b)))
        return out

    def wait_for(self, predicate, timeout: float, what: str):
        """Poll ``predicate()`` until truthy; fail the test after ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = predicate()
            if value:
                return value
            time.sleep(0.02)
        raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")

    def close(self):
        self._stop.set()
        self.thread.join(timeout=5.0)
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


@pytest.fixture
def ros_probe(ros_env):
    probe = RosProbe()
    try:
        yield probe
    finally:
        probe.close()


class Processes:
    """Processes started by one test; every one is ended by its own PID at teardown."""

    def __init__(self, log_dir):
        self.log_dir = log_dir
        self.procs: list[subprocess.Popen] = []

    def start(self, args, name: str, **kwargs) -> subprocess.Popen:
        log = open(os.path.join(self.log_dir, f"{name}.{len(self.procs)}.log"), "w")
        p = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                             start_new_session=True, **kwargs)
        p.log_path = log.name
        p.log_file = log
        self.procs.append(p)
        return p

    def node(self, kind: str, name: str, params: dict) -> subprocess.Popen:
        """Start ``agv_graph_control.nodes.<kind>`` as node ``name`` with ``-p`` parameters."""
        args = [sys.executable, "-m", f"agv_graph_control.nodes.{kind}", "--ros-args",
                "-r", f"__node:={name}"]
        for k, v in params.items():
            if isinstance(v, str):
                v = f"'{v}'"  # quoted: YAML would read Y or 1x as another type
            elif isinstance(v, bool):
                v = str(v).lower()
            elif isinstance(v, list):
                v = "[" + ",".join(f"'{x}'" for x in v) + "]"
            args += ["-p", f"{k}:={v}"]
        return self.start(args, name)

    @staticmethod
    def log(p) -> str:
        p.log_file.flush()
        with open(p.log_path, encoding="utf-8", errors="replace") as f:
            return f.read()

    def end(self, p, sig=signal.SIGINT, timeout: float = 10.0) -> int:
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                p.send_signal(sig)
            try:
                p.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5.0)
        return p.returncode

    def close(self):
        for p in self.procs:
            self.end(p)
            p.log_file.close()


@pytest.fixture
def processes(ros_env, tmp_path):
    procs = Processes(str(tmp_path))
    try:
        yield procs
    finally:
        procs.close()
