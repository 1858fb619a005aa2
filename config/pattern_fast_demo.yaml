# The grammar demo with tuning time_optimal: the same queue of words as
# config/pattern_demo.yaml, each realized by tracking its time-optimal lap (within a few %
# of the bound T*; the chord controller takes over away from the lap, so perturbations
# still die out). 200 Hz control, as this mode wants. Run: agv run config/pattern_fast_demo.yaml
/**:
  ros__parameters:
    graph: "Y"
    max_speed: 1.0
    rate_hz: 200.0
    # Vehicles stop from full speed within 0.0025 (as baselines.ros_period): the tuned lap reverses
    # AGVs at full speed, and the default braking (within 1/16) overshoots a reversal past the lap's
    # tracking tube, so the pair falls back to the chords, next to v0 at min_separation (issue 13).
    deceleration: 200.0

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
    tuning: "time_optimal"
    pattern_separation: 0.1
    state_timeout: 0.3
    min_separation: 0.02
    dock_tol: 0.001
    authority_horizon: 0.04  # routes of 8 control periods (baselines.ros_period)
    # Predictive commands (docs/grammar.md): with reported velocities and SCHED_FIFO, as safe and faster: least separation 0.093-0.096 against 0.079-0.083, no stops, lap of (x1y2)(x2y1) 5.48 against 5.60 (docs/ros.md).
    pattern_lookahead: 0.0075

scheduler:
  ros__parameters:
    jobs: ["(x1)(y2)(x3y2)*2", "(x1y2)(x2y1)*2", "(x1)(y2)(x3)(y1)(x2)(y3)*1"]
