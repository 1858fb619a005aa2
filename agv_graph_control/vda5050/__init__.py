"""VDA 5050 (2.x) for the traffic controller: schemas, mapping, a simulated AGV, the bridge's core.

Pure Python (jsonschema; paho-mqtt in `mqtt` only; no rclpy). The ROS node is
`agv_graph_control.nodes.vda5050_bridge`; docs/vda5050.md describes the mapping.
"""
