"""Run results on disk, written as the run goes: a crash leaves every finished generation.
This module owns the results folder, the evolution node's and every in-process experiment
trial's:

<out>/config.json        the run's parameters (written first); a resume must match them
<out>/generations.csv    one row per finished generation (flushed at once)
<out>/best_genome.json   best genome so far, replaced atomically; `fluidfish episode --genome`
reads it
<out>/state.json         the saved state (evolution_node.state): every finished generation's
                         evaluations, replaced atomically after its row; what resume replays
"""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
from dataclasses import fields
from pathlib import Path

from controller_node.genome import save_genome_file
from fluid_sim_node.body import shown
from fluidfish.files import atomic_write
from fluidfish.params import StartupError

from . import state
from .config import EvolutionConfig
from .loop import Evaluation, Generation

__all__ = ["ResultsWriter", "ResultsError", "RunFolder", "generation_count"]


def generation_count(done: int, total: int) -> str:
    """How far a run got, numbered as its log numbers generations (from 0): "after generation
    3 (4 of 12 finished)"; "before its first generation finished" for none."""
    if done <= 0:
        return "before its first generation finished"
    return f"after generation {done - 1} ({done} of {total} finished)"


#: Parameters that may differ between a run and its resumption (they do not change the numbers).
RESUME_FREE = (
    "resume",
    "workers",
    "episode_timeout",
    "server_wait",
    "wait_for_watchers",
    "watch_rate",
)

#: Every run setting's declared default: what a run made before that setting existed had.
_DECLARED = {f.name: f.default for f in fields(EvolutionConfig)}

COLUMNS = [
    "generation",
    "evaluations",
    "best_fitness",
    "mean_fitness",
    "worst_fitness",
    "best_distance",
    "best_fitness_so_far",
    "diverged",
    "worker_faults",
]


class ResultsError(StartupError):
    """The results folder cannot be used (exists and is not empty, or not writable)."""


class RunFolder:
    """A run's results folder, the one place that reads what its files say: config.json (the
    run's settings, which make it a run's folder), generations.csv (a row a generation),
    best_genome.json, and state.json (what a resume replays: the finished generations)."""

    CONFIG = "config.json"

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def is_run(self) -> bool:
        """Whether a run wrote its settings here (then `--resume` continues it)."""
        return (self.path / self.CONFIG).is_file()

    def config(self) -> dict:
        """The run's settings (ResultsError in one line if they cannot be read)."""
        try:
            saved = json.loads((self.path / self.CONFIG).read_text())
        except (OSError, ValueError) as exc:
            raise ResultsError(f"cannot read {self.path / self.CONFIG}: {exc}") from None
        if not isinstance(saved, dict):
            raise ResultsError(f"{self.path / self.CONFIG} holds no run settings")
        return saved

    def finished(self) -> int:
        """How many generations are finished for good: those of the saved state, which a
        resume keeps (a row of generations.csv written after it is done again)."""
        return state.finished(self.path)


class ResultsWriter:
    """Writes a run's results into a new (or empty) folder; never overwrites earlier results.
    An observer of the run loop: called with each finished generation."""

    def __init__(self, out: str | Path, joints: int, config: dict, resume: bool = False) -> None:
        self.out = Path(out)
        self.joints = joints
        self.saved: list[Evaluation] = []  # per finished generation: what resume replays
        self._fresh = False  # made by this writer, for this run (not a resumed one)
        if resume:
            self._resume(config)
            return
        if self.out.exists() and (not self.out.is_dir() or any(self.out.iterdir())):
            raise ResultsError(
                f"results folder {self.out} already exists and is not empty; "
                "choose another one (earlier results are never overwritten), or resume it"
            )
        created = not self.out.exists()
        try:
            self.out.mkdir(parents=True, exist_ok=True)
            atomic_write(
                self.out / RunFolder.CONFIG, json.dumps(config, indent=1, sort_keys=True) + "\n"
            )
            self._fh = open(self.out / "generations.csv", "w", newline="")
        except OSError as exc:
            if created:  # leave no partial folder behind
                shutil.rmtree(self.out, ignore_errors=True)
            raise ResultsError(f"cannot write results into {self.out}: {exc.strerror}") from None
        self._csv = csv.writer(self._fh)
        self._csv.writerow(COLUMNS)
        self._fh.flush()
        self._fresh, self._made_dir = True, created

    def discard_if_empty(self) -> bool:
        """A run that failed before its first generation (no worker came, a refused setting):
        remove what this writer made (config.json, the header-only generations.csv, and the
        folder if it made it), so that the same --out can be used again. True if it did."""
        if not self._fresh or self.saved:
            return False
        self.close()
        for name in ("generations.csv", "config.json", ".best_genome.json.tmp"):
            (self.out / name).unlink(missing_ok=True)
        if self._made_dir:
            try:
                self.out.rmdir()
            except OSError:
                pass
        self._fresh = False
        return True

    def _resume(self, config: dict) -> None:
        """Continue the run in out: its settings must match; keep its finished generations."""
        try:
            old = json.loads((self.out / "config.json").read_text())
            rows = list(csv.reader(open(self.out / "generations.csv", newline="")))
            self.saved = state.load(self.out)
        except FileNotFoundError as exc:
            raise ResultsError(
                f"cannot resume {self.out}: {Path(exc.filename).name} is missing "
                "(not the results folder of an evolution run)"
            ) from None
        except state.StateError as exc:
            raise ResultsError(f"cannot resume {self.out}: {exc}") from None
        except (OSError, ValueError) as exc:
            raise ResultsError(f"cannot resume {self.out}: {exc}") from None
        # A setting the run's config.json does not hold came after it: the run had its default.
        old = {**_DECLARED, **old}
        differ = [
            f"{k} was {shown(old.get(k))}, now {shown(v)}"
            for k, v in config.items()
            if k not in RESUME_FREE and old.get(k) != v
        ]
        if differ:
            raise ResultsError(
                f"cannot resume {self.out} with other settings: {'; '.join(differ)}"
            )
        k = len(self.saved)
        if rows[:1] != [COLUMNS] or len(rows) < k + 1:
            raise ResultsError(
                f"cannot resume {self.out}: generations.csv does not hold the {k} "
                "generations of state.json"
            )
        try:  # a row written after the last state (killed in between) is redone
            kept = io.StringIO(newline="")
            csv.writer(kept).writerows(rows[: k + 1])
            atomic_write(self.out / "generations.csv", kept.getvalue())
            self._fh = open(self.out / "generations.csv", "a", newline="")
        except OSError as exc:
            raise ResultsError(f"cannot write results into {self.out}: {exc.strerror}") from None
        self._csv = csv.writer(self._fh)

    def __call__(self, g: Generation) -> None:
        """Append finished generation `g`: its row, best_genome.json, then the saved state
        (ResultsError in one line if the disk refuses: full, read-only)."""
        row = g.record.to_dict()
        try:
            self._csv.writerow(
                [repr(row[c]) if isinstance(row[c], float) else row[c] for c in COLUMNS]
            )
            self._fh.flush()
            os.fsync(self._fh.fileno())
            save_genome_file(
                self.out / "best_genome.json",
                self.joints,
                g.best_genome,
                fitness=g.best_fitness,
                generation=row["generation"],
            )
        except OSError as exc:
            raise ResultsError(
                f"cannot write generation {row['generation']} into results {self.out}: "
                f"{exc.strerror}"
            ) from None
        try:
            state.save(self.out, self.saved + [g.evaluation])
        except OSError as exc:
            raise ResultsError(
                f"cannot write the state of generation {row['generation']} into results "
                f"{self.out}: {exc.strerror}"
            ) from None
        self.saved.append(g.evaluation)

    def close(self) -> None:
        """Close the CSV file (idempotent)."""
        if not self._fh.closed:
            self._fh.close()
