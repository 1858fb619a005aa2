# The circulating demo with two simulated VDA 5050 AGVs instead of vehicle nodes
# (docs/vda5050.md): a section vda5050agv_<id> is a simulated AGV speaking VDA 5050 over
# MQTT; the runner starts mosquitto on a free loopback port and one vda5050_bridge node,
# which makes the AGVs look like vehicle nodes to the supervisor. Needs mosquitto
# (apt-get install -y mosquitto). Run: agv run circulating_vda5050
/**:
  ros__parameters:
    graph: "Y"
    max_speed: 1.0

vda5050agv_x:
  ros__parameters:
    agv_id: "x"
    initial_edge: "e1"
    initial_position: 0.2

vda5050agv_y:
  ros__parameters:
    agv_id: "y"
    initial_edge: "e1"
    initial_position: 0.6

supervisor:
  ros__parameters:
    mode: "circulating"
    agv_ids: ["x", "y"]
    state_timeout: 0.3
    min_separation: 0.1
    dock_tol: 0.001
