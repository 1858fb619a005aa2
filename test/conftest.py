"""Shared fixtures of the package's own tests: thin wrappers over `agv_graph_control.testing`.

* ``ros_env``: one free ROS_DOMAIN_ID for the session, localhost-only discovery, ROS logs in
  a temporary folder, set in ``os.environ`` before any child starts;
* ``ros_probe``: a `SystemProbe` (an rclpy node in its own Context, spun in a thread) on
  that domain, for tests that start their own nodes;
* ``processes``: a `ProcessGroup` whose every process is ended by its PID at teardown.

A SIGTERM (``timeout`` cutting a run short, a CI runner cancelling it) ends the session the way an
interrupt does (`pytest.exit`), so that every fixture's finalizer still runs: the processes the
tests started are ended by their PIDs, the network namespaces of ``netns.network_hosts`` deleted.
Without it Python dies at once on SIGTERM, and the children (each in its own process group, so the
signal does not reach them) and the namespaces stay behind. A second SIGTERM kills at once.

The fixture ``agv_system`` (a whole run config) comes from the package's pytest plugin.
Tests using these fixtures are marked ``ros``; they are skipped when rclpy is not
importable (for example under the system Python before ``make venv``).
"""

from __future__ import annotations

import os
import signal

import pytest

from agv_graph_control.process_client import NodeProcess, ProcessGroup

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: Fixtures that start ROS: a test using one is marked ``ros``.
ROS_FIXTURES = {"ros_env", "ros_probe", "processes", "agv_system"}


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node):
    """pytest-xdist (controller): tell each worker the --dist mode (a worker's own option says "no")."""
    node.workerinput["agv_dist"] = node.config.getoption("dist")


#: The long simulations of the two-AGV Y-graph mathematics (the patterns, words, tuned laps,
#: navigation and their pictures; issues 4-13, unchanged since): their `slow` tests are
#: `extended` (make test-extended), so that CI keeps within its 20 minutes on a loaded 2-core
#: machine (docs/testing.md). Their quick tests stay in make test.
Y_GRAPH_SIMULATIONS = frozenset(f"test_{name}.py" for name in (
    "time_tuned", "time_tuned_grammar", "time_tuned_margin", "pattern_words", "pattern_words_winding1",
    "pattern_switching", "fin_patterns", "navigation_sim", "exact_solution", "grammar_tuned_cycle",
    "properties_grammar", "properties_fields", "baselines_blocking_zones", "baselines_bench", "plot_geometry",
    "pushforward", "circulating_flow"))


def pytest_collection_modifyitems(config, items):
    for item in items:
        if ROS_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.ros)
        elif item.path.name in Y_GRAPH_SIMULATIONS and item.get_closest_marker("slow"):
            item.add_marker(pytest.mark.extended)
    if getattr(config, "workerinput", {}).get("agv_dist") == "worksteal":
        # `make test`: the long tests first (ROS, then the slow CPU-bound ones), each group in
        # collection order. The first worker starts on them while the second runs the quick tests,
        # then steals from the end of the first one's queue: no long test is left for the end, and
        # two ROS systems seldom run at once. Only with worksteal: xdist's default (load) hands
        # each worker a fixed first block, and would leave every ROS test to one worker.
        items.sort(key=lambda item: 0 if item.get_closest_marker("ros") else 1 if item.get_closest_marker("slow") else 2)


def _on_sigterm(signum, frame):
    """SIGTERM: end the session as an interrupt does, with every fixture's finalizer (module doc)."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)   # a second one kills at once
    pytest.exit(f"SIGTERM (signal {signum}): the session ends, its fixtures' finalizers run "
                "(processes ended by PID, namespaces deleted)", returncode=128 + signal.SIGTERM)


def pytest_configure(config):
    # Only in the main thread (signal handlers can be set nowhere else), and only if no one else
    # (an embedding runner) set a handler already.
    import threading

    if (threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, None)):
        signal.signal(signal.SIGTERM, _on_sigterm)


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


@pytest.fixture
def ros_probe(ros_env):
    """A `SystemProbe` for AGVs x and y on the session's domain (``subscribe`` more topics at will)."""
    from agv_graph_control.testing import SystemProbe

    probe = SystemProbe(("x", "y"), node_name="test_probe")
    try:
        yield probe
    finally:
        probe.close()


class Processes(ProcessGroup):
    """The processes one test starts (`ProcessGroup`), with the names the tests use."""

    @staticmethod
    def log(p: NodeProcess) -> str:
        return p.log()

    @staticmethod
    def end(p: NodeProcess, sig=signal.SIGINT, timeout: float = 10.0) -> int:
        return p.stop(sig, timeout)

    def close(self) -> None:
        self.stop_all(timeout=10.0)


@pytest.fixture
def processes(ros_env, tmp_path):
    procs = Processes(tmp_path)
    try:
        yield procs
    finally:
        procs.close()
