# Blocking-zone control, the industrial baseline, on the same queue of words as
# config/pattern_demo.yaml: the guide paths are cut into zones (each edge beyond the
# junction, and the junction J reaching junction_radius along every edge); an AGV enters
# only a free zone and holds it until it has wholly left it. Compare the periods with
# agv bench patterns. Run: agv run config/blocking_zones_demo.yaml
/**:
  ros__parameters:
    graph: "Y"
    max_speed: 1.0
    rate_hz: 50.0

vehicle_x:
  ros__parameters:
    agv_id: "x"
    initial_edge: "e1"
    initial_position: 0.3
    command_timeout: 0.5

vehicle_y:
  ros__parameters:
    agv_id: "y"
    initial_edge: "e2"
    initial_position: 0.4
    command_timeout: 0.5

supervisor:
  ros__parameters:
    mode: "blocking_zones"
    agv_ids: ["x", "y"]
    dwell: 0.5
    state_timeout: 0.3
    min_separation: 0.05
    junction_radius: 0.1
    dock_tol: 0.001

scheduler:
  ros__parameters:
    jobs: ["(x1)(y2)(x3y2)*2", "(x1y2)(x2y1)*2", "(x1)(y2)(x3)(y1)(x2)(y3)*1"]
