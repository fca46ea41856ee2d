"""A bare rclpy ping-pong between two processes: the transport baseline of `make bench`."""
