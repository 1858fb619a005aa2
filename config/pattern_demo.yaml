# The grammar demo: two AGVs on the Y-graph realize a queue of monotone words, one after
# the other, switching without stopping. The scheduler publishes each word goal; the
# supervisor's pattern mode realizes it as an attracting limit cycle (chord-switching
# hybrid controller). Queue more words at run time:
#   agv run config/pattern_demo.yaml   and, in another shell with the same ROS_DOMAIN_ID,
#   ros2 topic pub --once /agv/scheduler/jobs std_msgs/msg/String "{data: '(x1)(x3)(x2)*2'}"
/**:
  ros__parameters:
    graph: "Y"
    max_speed: 1.0
    rate_hz: 50.0

vehicle_x:
  ros__parameters:
    agv_id: "x"
    min_separation: 0.02  # the vehicle's own protective stop, at the supervisor's
    initial_edge: "e1"
    initial_position: 0.3
    command_timeout: 0.5

vehicle_y:
  ros__parameters:
    agv_id: "y"
    min_separation: 0.02  # the vehicle's own protective stop, at the supervisor's
    initial_edge: "e2"
    initial_position: 0.4
    command_timeout: 0.5

supervisor:
  ros__parameters:
    mode: "pattern"
    agv_ids: ["x", "y"]
    dwell: 0.5
    state_timeout: 0.3
    min_separation: 0.02
    dock_tol: 0.001

scheduler:
  ros__parameters:
    jobs: ["(x1)(y2)(x3y2)*2", "(x1y2)(x2y1)*2", "(x1)(y2)(x3)(y1)(x2)(y3)*1"]
