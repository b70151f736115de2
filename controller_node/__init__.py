"""controller_node: thin rclpy adapter over the absorber_ros core."""
