"""absorber_ros: Identification-based Predictive Control of a pneumatic shock-absorber rig.

The package root is the ROS-free core; ``absorber_ros.ros`` is the only part that imports rclpy.
"""

__version__ = "0.1.0"
