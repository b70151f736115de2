"""The one ROS-aware corner of absorber_ros: parameters, message conversion and QoS for the nodes.

`params.py` (the scenario-to-parameter schema) and `convert.py`'s unit helpers import no rclpy at
module level; everything that builds messages imports the ROS packages lazily or in its own module.
"""
