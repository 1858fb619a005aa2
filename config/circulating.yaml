# The circulating demo (agv run, make demo): two AGVs on the Y-graph, both
# starting on edge e1, driven by the circulating flow. ROS 2 params-file format:
# each top-level key is a node name; the runner starts the executable named by
# the key's prefix (vehicle_x -> vehicle). '/**' applies to every node.
/**:
  ros__parameters:
    graph: "Y"
    max_speed: 1.0
    rate_hz: 50.0

vehicle_x:
  ros__parameters:
    agv_id: "x"
    initial_edge: "e1"
    initial_position: 0.2
    command_timeout: 0.5

vehicle_y:
  ros__parameters:
    agv_id: "y"
    initial_edge: "e1"
    initial_position: 0.6
    command_timeout: 0.5

supervisor:
  ros__parameters:
    mode: "circulating"
    agv_ids: ["x", "y"]
    state_timeout: 0.3
    min_separation: 0.1
    dock_tol: 0.001
