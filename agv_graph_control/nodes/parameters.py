"""Every executable's typed settings, by executable name (pure Python: no rclpy).

`NODE_SETTINGS` joins the nodes' settings of `agv_graph_control.control.settings` and the
VDA 5050 ones of `agv_graph_control.vda5050.settings` (a layer above ``control``, so the
table is made here). `known_parameters` is what a section of a run config may set: ``agv run``
and the launch files refuse any other name before anything starts.
"""

from __future__ import annotations

from agv_graph_control.control.settings import BUILTIN_PARAMETERS, CONTROL_SETTINGS
from agv_graph_control.vda5050.settings import Vda5050AgvSettings, Vda5050BridgeSettings

#: executable (or run-config section kind) -> its settings class.
NODE_SETTINGS = {**CONTROL_SETTINGS, Vda5050BridgeSettings.node: Vda5050BridgeSettings,
                 Vda5050AgvSettings.node: Vda5050AgvSettings}


def known_parameters(kind: str) -> frozenset:
    """Parameter names a section of ``kind`` may set: its settings' and rclpy's own."""
    return NODE_SETTINGS[kind].names() | BUILTIN_PARAMETERS
