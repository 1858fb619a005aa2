"""Typed settings of the VDA 5050 pieces (`agv_graph_control.control.settings` has the mechanism).

`Vda5050BridgeSettings` are the ROS parameters of the ``vda5050_bridge`` node (declared by
`nodes.common.declare_settings`; the options of ``agv vda5050 bridge`` take their defaults
from them). `Vda5050AgvSettings` are what a ``vda5050agv_<id>`` section of a run config may
set for the simulated AGV (not a ROS node: the runner turns them into the options of
``agv vda5050 agv``, whose defaults they are); its start position and motion defaults are the
vehicle node's, since it stands in for one.
"""

from __future__ import annotations

from dataclasses import dataclass

from agv_graph_control.control.settings import PAIR_IDS, NodeSettings, VehicleSettings, parameter
from agv_graph_control.vda5050.bridge import DEFAULT_LEAD_TIME
from agv_graph_control.vda5050.protocol import DEFAULT_INTERFACE, DEFAULT_MANUFACTURER

#: The MQTT broker when none is given (a mosquitto on this machine, its standard port).
BROKER_HOST = "127.0.0.1"
BROKER_PORT = 1883


@dataclass(frozen=True)
class Vda5050BridgeSettings(NodeSettings):
    """Parameters of the ``vda5050_bridge`` node."""

    node = "vda5050_bridge"

    agv_ids: tuple = parameter(PAIR_IDS, "the supervisor's AGV ids the bridge stands in for")
    serial_numbers: tuple = parameter((), "VDA 5050 `serialNumber` per AGV id; empty: the ids")
    manufacturer: str = parameter(DEFAULT_MANUFACTURER, "VDA 5050 `manufacturer` (a topic level)")
    interface_name: str = parameter(DEFAULT_INTERFACE, "the first MQTT topic level (`interfaceName`)")
    broker_host: str = parameter(BROKER_HOST, "MQTT broker host")
    broker_port: int = parameter(BROKER_PORT, "MQTT broker port", "", 1, 65535)
    graph: str = parameter(VehicleSettings.graph, "`Y` or the path of a graph YAML file; its coordinates "
                           "are the map's")
    map_id: str = parameter("", "`mapId` of the order nodes; empty: the graph's name")
    max_speed: float = parameter(VehicleSettings.max_speed, "the AGVs' speed limit (sizes the default "
                                 "deceleration)", "edge lengths/s", 1e-6, 100.0)
    deceleration: float = parameter(VehicleSettings.deceleration, "braking deceleration until the factsheet "
                                    "gives `decelerationMax`; 0: the one that stops from `max_speed` within "
                                    "1/16", "edge lengths/s^2", 0.0, 1e6)
    lead_time: float = parameter(DEFAULT_LEAD_TIME, "seconds of travel at the commanded speed released "
                                 "ahead of the AGV (plus the stopping distance)", "s", 0.0, 60.0)
    rate_hz: float = parameter(100.0, "authority-expiry watchdog rate", "Hz", 1.0, 1000.0)
    autostart: bool = parameter(True, "managed (lifecycle) node: configure at start and activate once the "
                                "broker is reached; false: start unconfigured and wait for `ros2 lifecycle "
                                "set` (docs/vda5050.md, \"Lifecycle\")")


@dataclass(frozen=True)
class Vda5050AgvSettings(NodeSettings):
    """What a ``vda5050agv_<id>`` section of a run config sets: the simulated VDA 5050 AGV."""

    node = "vda5050agv"

    agv_id: str = parameter(VehicleSettings.agv_id, "the supervisor's AGV id, and the AGV's `serialNumber`")
    graph: str = parameter(VehicleSettings.graph, "`Y` or the path of a graph YAML file; not set: the "
                           "supervisor's")
    initial_edge: str = parameter(VehicleSettings.initial_edge, "the edge it starts on")
    initial_position: float = parameter(VehicleSettings.initial_position, "start distance from the edge's "
                                        "tail", "edge lengths", 0.0, 1e9)
    max_speed: float = parameter(VehicleSettings.max_speed, "its speed limit (commands are saturated at it)", "edge lengths/s", 1e-6, 100.0)
    deceleration: float = parameter(VehicleSettings.deceleration, "braking deceleration; 0: the one that "
                                    "stops from `max_speed` within 1/16", "edge lengths/s^2", 0.0, 1e6)
    rate_hz: float = parameter(VehicleSettings.rate_hz, "integration and state rate", "Hz", 1.0, 2000.0)
