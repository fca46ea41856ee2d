"""`fluidfish replay`: a bag's messages back onto ROS topics, as `ros2 bag play` would."""
