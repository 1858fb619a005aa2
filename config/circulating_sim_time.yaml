# The circulating demo on simulated time, twice as fast as real time (agv run, docs/ros.md
# "Simulated time"): the clock node publishes /clock, every node takes its time from it
# (use_sim_time), so timers, stamps, watchdogs and the vehicles' motion all run 2x. The
# periods and timeouts below are simulated seconds.
/**:
  ros__parameters:
    use_sim_time: true
    graph: "Y"
    max_speed: 1.0
    rate_hz: 50.0

clock:
  ros__parameters:
    real_time_factor: 2.0
    rate_hz: 200.0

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
    state_timeout: 0.5
    min_separation: 0.1
    dock_tol: 0.001
