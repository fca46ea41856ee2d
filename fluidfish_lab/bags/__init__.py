"""Bags of runs: the writer (recording as the run goes), the reader, re-simulation and replay."""
