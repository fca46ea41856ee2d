"""`colcon build` of this package (tools/ament_setup.py; `make setup` uses pyproject.toml)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
from ament_setup import ament_setup

ament_setup("controller_node")
