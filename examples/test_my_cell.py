"""A worked example of an integration test of your own cell (docs/testing.md).

Needs only the installed package: the fixture ``agv_system`` comes from its pytest plugin
(no conftest). Run it with ``python -m pytest examples/test_my_cell.py``; it is part of
``make test``. Each test starts the cell of ``my_cell.yaml`` as separate node processes on
a fresh ROS domain and ends every process at teardown, pass or fail.
"""

from pathlib import Path

CELL = Path(__file__).with_name("my_cell.yaml")


def consecutive(indices):
    """The circulating flow docks the twelve symbols in disc order: k, k+1, k+2 ... (mod 12)."""
    return all((k1 - k0) % 12 == 1 for k0, k1 in zip(indices, indices[1:]))


def test_my_cell_circulates_safely(agv_system):
    system = agv_system(CELL)
    probe = system.probe
    symbols = probe.wait_for_events(7, timeout=90)      # TimeoutError naming what was seen
    assert len(symbols) >= 7
    assert consecutive([e["index"] for e in probe.events()])
    # The states come on their own topic: wait until those of the events' time have been judged.
    assert probe.wait_for_separation(timeout=30) >= system.settings["min_separation"]
    assert not [s for s in probe.stops() if "separation" in s.reason]


def test_my_cell_recovers_from_a_push(agv_system):
    # Parameters per node for this test only; the supervisor's reach the settings too.
    system = agv_system(CELL, overrides={"supervisor": {"min_separation": 0.05}})
    assert system.settings["min_separation"] == 0.05
    probe = system.probe
    probe.wait_for_events(2, timeout=90)
    # Push x along its edge, to the one of three points furthest from y.
    edge, _ = probe.positions()["x"]
    y = probe.positions()["y"]
    target = max((0.1, 0.5, 0.9), key=lambda d: probe.graph.distance((edge, d), y))
    n = len(probe.symbols())
    probe.displace("x", f"{edge}:{target}")
    probe.wait_for_events(n + 4, timeout=90)            # it keeps docking after the push
    assert consecutive([e["index"] for e in probe.events()[n + 1:]])
    assert probe.wait_for_separation(timeout=30) > 0.0
    assert all(system.node(name).alive() for name in system.pids)
