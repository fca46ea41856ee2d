"""Speed and endurance: `make bench` ratios, the soak, and the bare rclpy ping-pong reference."""
