"""The pytest plugin of agv_graph_control (entry point ``pytest11``: loaded wherever it is installed).

Gives every test session, without a conftest:

* the fixture ``agv_system``: a factory ``agv_system(config="circulating", overrides=None,
  **kwargs) -> AgvSystem`` that starts the system (see `agv_graph_control.testing.AgvSystem`)
  and stops every system it started at the test's teardown, whatever the outcome; a test
  using it is marked ``ros`` and is skipped where rclpy cannot be imported;
* the markers ``ros`` (starts ROS processes) and ``slow`` (a long CPU-bound test), so that
  ``-m "not ros and not slow"`` selects the quick tests and ``--strict-markers`` accepts them;
* on a failed test that used ``agv_system``, a report section with what the probe saw and
  the end of every node's log;
* the option ``--agv-busy-loops N``: N busy processes beside the session (a loaded machine).
"""

from __future__ import annotations

import pytest

MARKERS = {
    "ros": "starts ROS 2 node processes (isolated domain, loopback discovery); deselect with -m 'not ros'",
    "slow": "a long CPU-bound test; deselect with -m 'not slow'",
}
_SYSTEMS = pytest.StashKey[list]()


_BUSY = pytest.StashKey[object]()


def busy_loop(parent: int) -> str:
    """The code of one busy loop: it keeps one core busy until it is ended (by its PID) or
    process ``parent`` (the session, which a signal may kill before its cleanup) is gone.
    The parent's PID is written in: a loop still starting when its parent dies must see it."""
    return (f"import os\nwhile os.getppid() == {int(parent)}:\n"
            "    for _ in range(200000):\n        pass\n")


def pytest_addoption(parser) -> None:
    parser.getgroup("agv_graph_control").addoption(
        "--agv-busy-loops", type=int, default=0, metavar="N",
        help="run N busy processes beside the whole session (started and ended by PID), so that "
             "the tests run on a loaded machine (make test-stress)")


def pytest_configure(config) -> None:
    for name, text in MARKERS.items():
        config.addinivalue_line("markers", f"{name}: {text}")
    n = config.getoption("agv_busy_loops", 0) or 0
    if n < 0:
        raise pytest.UsageError(f"--agv-busy-loops {n}: give a number of busy processes >= 0")
    if n:
        import os
        import sys
        import tempfile

        from agv_graph_control.process_client import ProcessGroup

        group = ProcessGroup(tempfile.mkdtemp(prefix="agv-busy-"))
        for k in range(n):
            group.start([sys.executable, "-c", busy_loop(os.getpid())], f"busy{k}")
        config.stash[_BUSY] = group


def pytest_report_header(config):
    group = config.stash.get(_BUSY, None)
    if group is not None:
        return f"agv_graph_control: {len(group.processes)} busy loops beside the tests (pids " \
               f"{', '.join(str(p.pid) for p in group.processes)})"
    return None


def pytest_unconfigure(config) -> None:
    group = config.stash.get(_BUSY, None)
    if group is not None:
        import shutil

        group.stop_all()
        shutil.rmtree(group.log_dir, ignore_errors=True)


def pytest_collection_modifyitems(items) -> None:
    for item in items:
        if "agv_system" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.ros)


@pytest.fixture
def agv_system(request, tmp_path):
    """Factory: ``agv_system(config="circulating", overrides=None, **kwargs)`` -> a started AgvSystem.

    ``overrides`` maps node names to parameters, e.g. ``{"supervisor": {"min_separation": 0.2}}``;
    ``kwargs`` go to `AgvSystem` (``ready_timeout=``). The node logs are in the test's
    ``tmp_path``. Every system is stopped (every process ended by PID) at teardown.
    """
    pytest.importorskip("rclpy", reason="agv_system needs rclpy (the package's ROS 2 wheels)")
    from agv_graph_control.testing import AgvSystem

    systems: list = []
    request.node.stash[_SYSTEMS] = systems

    def start(config="circulating", overrides=None, **kwargs):
        kwargs.setdefault("log_dir", tmp_path / f"agv-system-{len(systems)}")
        system = AgvSystem(config, overrides, **kwargs)
        systems.append(system)
        return system.start()

    try:
        yield start
    finally:
        for system in reversed(systems):
            system.stop()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item, call):
    report = yield
    systems = item.stash.get(_SYSTEMS, None)
    if systems and report.failed and call.when == "call":
        for k, system in enumerate(systems):
            text = []
            if system.probe is not None:
                text.append("probe saw: " + system.probe.describe())
            for name, path in system.logs.items():
                try:
                    tail = "\n".join(path.read_text(encoding="utf-8", errors="replace").splitlines()[-8:])
                except OSError:
                    tail = "(no log)"
                text.append(f"--- {name} ({path}):\n{tail}")
            report.sections.append((f"agv_system {k}: {system.config.name}", "\n".join(text)))
    return report
