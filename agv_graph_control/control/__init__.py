"""Control core of the ROS system (pure Python, no rclpy).

* `kinematics`: vehicle kinematics on a guide-path graph, command validation, the state file.
* `docking`: docking events from sampled configurations.
* `modes`: the supervisor's controller interface and the mode registry.

The ROS nodes (`agv_graph_control.nodes`) are thin adapters over these modules.
"""
