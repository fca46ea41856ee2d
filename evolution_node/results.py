"""Run results on disk, written as the run goes: a crash leaves every finished generation.

<out>/config.json        the run's parameters (written first)
<out>/generations.csv    one row per finished generation (flushed at once)
<out>/best_genome.json   best genome so far, replaced atomically; `fluidfish episode --genome` reads it
"""
from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np

from controller_node.genome import save_genome_file

__all__ = ["ResultsWriter", "ResultsError"]

COLUMNS = ["generation", "evaluations", "best_fitness", "mean_fitness", "worst_fitness",
           "best_distance", "best_fitness_so_far", "diverged", "worker_faults"]


class ResultsError(RuntimeError):
    """The results folder cannot be used (exists and is not empty, or not writable)."""


class ResultsWriter:
    """Writes a run's results into a new (or empty) folder; never overwrites earlier results."""

    def __init__(self, out: str | Path, joints: int, config: dict) -> None:
        self.out = Path(out)
        if self.out.exists() and (not self.out.is_dir() or any(self.out.iterdir())):
            raise ResultsError(f"results folder {self.out} already exists and is not empty; "
                               "choose another one (earlier results are never overwritten)")
        try:
            self.out.mkdir(parents=True, exist_ok=True)
            (self.out / "config.json").write_text(json.dumps(config, indent=1, sort_keys=True) + "\n")
            self._fh = open(self.out / "generations.csv", "w", newline="")
        except OSError as exc:
            raise ResultsError(f"cannot write results into {self.out}: {exc.strerror}") from None
        self._csv = csv.writer(self._fh)
        self._csv.writerow(COLUMNS)
        self._fh.flush()
        self.joints = joints

    def generation(self, row: dict, best_genome: np.ndarray, best_fitness: float) -> None:
        """Append one finished generation and replace best_genome.json."""
        self._csv.writerow([repr(row[c]) if isinstance(row[c], float) else row[c] for c in COLUMNS])
        self._fh.flush()
        os.fsync(self._fh.fileno())
        tmp = self.out / ".best_genome.json.tmp"
        save_genome_file(tmp, self.joints, best_genome, fitness=best_fitness,
                         generation=row["generation"])
        os.replace(tmp, self.out / "best_genome.json")

    def close(self) -> None:
        """Close the CSV file (idempotent)."""
        if not self._fh.closed:
            self._fh.close()
