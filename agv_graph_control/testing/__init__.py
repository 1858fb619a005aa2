"""Integration tests of the ROS system, for users and for the package itself.

``AgvSystem`` starts a run config (a bundled name such as ``circulating`` or a params
file, with parameter overrides per node) as separate node processes on a fresh ROS
domain with loopback discovery; its ``probe`` (a ``SystemProbe``) waits for docking events
with deadlines and reads the configuration-space state, positions, separations and
stops; ``stop()`` (or leaving a ``with`` block) ends every process by PID.

With the package installed, pytest gets the fixture ``agv_system`` and the markers
``ros`` and ``slow`` from the plugin `agv_graph_control.testing.pytest_plugin` (entry
point ``pytest11``); no conftest is needed. Guide: docs/testing.md.

The layer ``testing/`` sits above ``nodes/`` and ``cli/`` (docs/ARCHITECTURE.md). Importing
this package does not import rclpy; the probe is imported when first used.
"""

from __future__ import annotations

from agv_graph_control.process_client import NodeProcess, ProcessGroup, wait_until
from agv_graph_control.testing.agv_system import AgvSystem, merge_overrides

__all__ = ["AgvSystem", "NodeProcess", "ProcessGroup", "Stop", "SystemProbe", "merge_overrides", "wait_until"]


def __getattr__(name):
    # rclpy only when the probe is asked for (the pytest plugin imports this package in
    # every test session, ROS or not).
    if name in ("SystemProbe", "Stop"):
        from agv_graph_control.nodes import system_probe

        return getattr(system_probe, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
