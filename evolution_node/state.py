"""The saved state of a run: what resuming needs, for the RCGA and CMA-ES alike. This module
alone writes and reads it (`state.json` of a results folder, which is also every in-process
experiment trial's folder).

Schema (JSON, replaced atomically after each finished generation):

    {"format": "fluidfish.state", "version": 2,
     "generations": [{"fitness": [...], "distance": [...], "diverged": [i, ...],
                      "worker_faults": 0}, ...]}

one entry per finished generation, in population order. Both optimisers are deterministic
functions of their seed and of the fitnesses told (loop.replay), so these evaluations restore
the optimiser exactly and give back every finished generation's record. Version 1, written by
the evolution node before this module (`{"fitness": [...]}`), is read as version 2 without
distances (the node needs only the optimiser back). The state of an experiment trial of
before (`{"optimizer": ..., "records": ...}`) is refused with LegacyState: it cannot be
replayed, and the experiment runs such a trial again from generation 0 (same seed, same result).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fluidfish.files import atomic_json
from fluidfish.params import StartupError

from .loop import Evaluation

__all__ = ["StateError", "LegacyState", "load", "save", "finished", "FILE"]

FILE = "state.json"
FORMAT, VERSION = "fluidfish.state", 2


class StateError(StartupError):
    """A saved state that cannot be read; the message says why."""


class LegacyState(StateError):
    """The saved state of an experiment trial made before version 2: not replayable."""


def _entry(ev: Evaluation) -> dict:
    return {
        "fitness": [float(x) for x in ev.fitness],
        "distance": [float(x) for x in ev.distance],
        "diverged": np.flatnonzero(ev.diverged).tolist(),
        "worker_faults": int(ev.worker_faults),
    }


def _evaluation(entry: dict) -> Evaluation:
    f = np.asarray(entry["fitness"], dtype=float)
    diverged = np.zeros(f.shape, bool)
    diverged[np.asarray(entry.get("diverged", []), dtype=int)] = True
    d = entry.get("distance")
    return Evaluation(
        f,
        np.full(f.shape, np.nan) if d is None else np.asarray(d, dtype=float),
        diverged,
        int(entry.get("worker_faults", 0)),
    )


def save(folder: str | Path, saved: list[Evaluation]) -> None:
    """Replace FOLDER/state.json with `saved` (OSError if the disk refuses; the old file stays)."""
    atomic_json(
        Path(folder) / FILE,
        {"format": FORMAT, "version": VERSION, "generations": [_entry(e) for e in saved]},
    )


def load(folder: str | Path) -> list[Evaluation]:
    """The finished generations' evaluations saved in FOLDER ([] when it has no state.json)."""
    path = Path(folder) / FILE
    if not path.exists():
        return []
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise StateError(f"cannot read {path}: {exc}") from None
    if not isinstance(data, dict):
        raise StateError(f"{path} is not a saved state of a run")
    if data.get("format") == FORMAT:
        if data.get("version") != VERSION:
            raise StateError(
                f"{path} is saved state version {data.get('version')!r}; this fluidfish reads "
                f"version {VERSION}: continue the run with the fluidfish that made it"
            )
        entries = data.get("generations")
    elif "optimizer" in data or "records" in data:
        raise LegacyState(
            f"{path} is an experiment trial's state from before saved-state version {VERSION}"
        )
    elif "fitness" in data:  # version 1: the evolution node's
        entries = [{"fitness": f} for f in data["fitness"]]
    else:
        raise StateError(f"{path} is not a saved state of a run")
    try:
        return [_evaluation(e) for e in entries]
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise StateError(f"{path} is damaged ({exc}): not a saved state of a run") from None


def finished(folder: str | Path) -> int:
    """How many generations FOLDER's saved state holds (0 without one, or for a legacy one)."""
    try:
        return len(load(folder))
    except StateError:
        return 0
