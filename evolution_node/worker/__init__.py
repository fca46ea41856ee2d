"""The ROS side of one worker pair, as the evolution node drives it (`node.py`)."""
