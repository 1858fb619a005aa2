# A user's cell, as an example for docs/testing.md: two AGVs on the Y-graph driven by the
# circulating flow, starting on different edges. Run it with `agv run examples/my_cell.yaml`;
# examples/test_my_cell.py tests it. ROS 2 params-file format (see config/circulating.yaml).
/**:
  ros__parameters:
    graph: "Y"
    max_speed: 1.0
    rate_hz: 50.0

vehicle_x:
  ros__parameters:
    agv_id: "x"
    initial_edge: "e2"
    initial_position: 0.3
    command_timeout: 0.5

vehicle_y:
  ros__parameters:
    agv_id: "y"
    initial_edge: "e3"
    initial_position: 0.7
    command_timeout: 0.5

supervisor:
  ros__parameters:
    mode: "circulating"
    agv_ids: ["x", "y"]
    state_timeout: 0.3
    min_separation: 0.1
    dock_tol: 0.001
