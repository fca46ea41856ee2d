"""What the evolution node publishes and records (`node.py`)."""
