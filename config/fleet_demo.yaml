# The fleet demo (agv run config/fleet_demo.yaml): 8 AGVs on the shipped warehouse layout
# (config/graphs/warehouse.yaml, 54 docks), a stream of random transport orders, the field
# method of `agv simulate fleet` as the traffic supervisor, the dispatcher, and the vehicles
# four to a process. Not a params file: the runner writes the nodes' params file
# (docs/fleet.md, "The fleet over ROS 2").
fleet:
  graph: warehouse
  agvs: 8
  seed: 0                   # start stations, as `agv simulate fleet --seed 0`
  method: field
  separation: 1.0           # delta kept by the fleet controller (m)
  min_separation: 0.8       # floor kept by the movement authorities, whatever the timing (m)
  vehicle_min_separation: 0.5   # the vehicles' own protective stop (m)
  max_speed: 1.0            # m/s
  max_acceleration: 0.5     # the fleet controller's acceleration limit (m/s^2)
  deceleration: 2.0         # the vehicles' braking (m/s^2)
  dwell: 2.0                # at pick and at drop (s)
  control_rate: 10.0        # traffic supervisor steps per second
  validity: 0.5             # movement authority validity (s)
  vehicle_rate: 20.0        # vehicle integration and state rate (Hz)
  vehicles_per_process: 4
  regions: 1                # traffic supervisors by region (2: traffic_r0, traffic_r1; docs/ros.md)
orders:
  stream: random:1          # as `agv simulate fleet --orders random:1`
  in_flight: 8              # generated orders kept queued or active
run:
  duration: 180             # default of --duration (s)
