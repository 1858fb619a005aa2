"""agv_graph_control: safe cooperative AGV dynamics on guide-path graphs.

The math core (``graph``, ``single``, ``ygraph``, ``grammar``, ``sim``,
``baselines``) is pure numpy/scipy and never imports rclpy; the ROS 2 nodes
live in ``nodes`` only.
"""

__version__ = "0.1.0"
