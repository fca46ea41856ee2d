"""Shared test setup: the venv prefix on AMENT_PREFIX_PATH, an isolated ROS domain per session."""
from __future__ import annotations

import os
import sys

# ament_index_python raises until AMENT_PREFIX_PATH is set; the venv is the install prefix.
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
# Each test session gets its own DDS domain and stays on this machine.
os.environ["ROS_DOMAIN_ID"] = str(1 + os.getpid() % 100)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
