"""The one ROS-aware corner of absorber_ros: rclpy, messages, QoS, the wire format, parameters, recorder.

Only `schema.py` and `docgen.py` import no rclpy (the parameter schema and the generated contract);
every other module here imports rclpy or the message packages at module level. The core below
(`absorber_ros/*`) never imports this package.
"""
