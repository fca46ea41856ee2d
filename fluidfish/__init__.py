"""Plumbing shared by the three node packages: parameter declaration (`params`, pure) and the
ROS node shell (`node`: declaring, reading, running; the only rclpy here), ROS domains claimed
per process (`domain`) and children that die with their parent (`process`)."""
