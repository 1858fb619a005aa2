# Navigation on the Y-graph (mode navigate, MATH.md section 6): the navigation field brings
# the two AGVs from wherever they are to a goal pair, x crossing v0 from e1 to e3 while y
# moves from e2 onto e1, and keeps them there. Run: agv run config/navigate_demo.yaml
# A new goal at run time, in another shell with the same ROS_DOMAIN_ID:
#   ros2 topic pub --once /agv/nav_goal std_msgs/msg/String "{data: 'x=e2:0.5,y=e1:0.25'}"
# (the supervisor's goal echo: ros2 topic echo --full-length /agv/supervisor/goal).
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
    min_separation: 0.02  # the vehicle's own protective stop, at the supervisor's

vehicle_y:
  ros__parameters:
    agv_id: "y"
    initial_edge: "e2"
    initial_position: 0.5
    command_timeout: 0.5
    min_separation: 0.02

supervisor:
  ros__parameters:
    mode: "navigate"
    agv_ids: ["x", "y"]
    goal: "x=e3:0.6,y=e1:0.3"
    state_timeout: 0.3
    min_separation: 0.02
    dock_tol: 0.001
