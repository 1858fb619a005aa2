# One AGV on a non-trivial layout (config/graphs/demo.yaml: a hub of degree 5, two loops,
# three dead ends) realizing a pattern block with the single-AGV hybrid controller
# (edge point fields switched by the graph controller G). Run: agv run config/single_demo.yaml
/**:
  ros__parameters:
    graph: "demo"
    max_speed: 1.0
    rate_hz: 50.0

vehicle_x:
  ros__parameters:
    agv_id: "x"
    initial_edge: "spur_w"
    initial_position: 0.3
    command_timeout: 0.5

supervisor:
  ros__parameters:
    mode: "single"
    agv_ids: ["x"]
    goal: "spur_n,top,right,spur_e,b,a"
    state_timeout: 0.3
    dock_tol: 0.001
