"""A long experiment's finished trials, kept in the repository so that the next session continues
it: `runs/` is not committed and does not outlive a machine, and the robustness study's
variants take longer than one session each.

    python tools/finished_trials.py save RUN DEST      (after or during a run)
    python tools/finished_trials.py restore DEST RUN   (before `fluidfish experiment --resume`)

`save` copies the experiment's plan (RUN/experiment.json), each condition's open-loop
baselines (RUN/*/gaits.json) and, of every finished trial (one with a result.json), its
result.json, generations.csv, timing.json and midrun.json, its best genome and the gait
measures RULES.md judges by (TRIAL_FILES), into DEST in the same layout, and removes from DEST
nothing. That is what `--resume` needs to count a trial as done and what the statistics
(`summary.json`, rules.json, the robustness table) are computed from: about 40 kB a trial, of
text. The experiment's trials an hour (its timing.json) is counted from the results' file
times, which a checkout resets; each trial's own wall time is kept. A trial's bag
and optimiser state are not kept. The figures are drawn from bags (`fluidfish analyze`), so a
restored trial is in the statistics and not in the figures until it is run again, which gives
the same trial bit for bit. `restore` copies those files back into RUN and never writes over a
file that is already there. Both print one line: what they copied.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

TRIAL_FILES = (
    "result.json",
    "generations.csv",
    "timing.json",
    "midrun.json",
    "best_genome.json",  # the final best fish: its gait measured again (analysis/limits.py)
    "rules_measures.json",  # ... and those measures, cached
    "rules_midrun.json",  # the mid-run elite's, measured from the bag (analysis/verdicts.py)
)


def kept(run: Path) -> list[Path]:
    """The files of `run` that `save` keeps, relative to it."""
    run = Path(run)
    files = [Path("experiment.json")] if (run / "experiment.json").is_file() else []
    files += sorted(p.relative_to(run) for p in run.glob("*/gaits.json"))
    for result in sorted(run.glob("*/trial-*/result.json")):
        files += [
            (result.parent / name).relative_to(run)
            for name in TRIAL_FILES
            if (result.parent / name).is_file()
        ]
    return files


def copy(src: Path, dest: Path, files, overwrite: bool) -> int:
    """Copy `files` (relative paths) from src to dest; the number copied."""
    count = 0
    for rel in files:
        target = Path(dest) / rel
        if target.exists() and not overwrite:
            continue
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(Path(src) / rel, target)
        count += 1
    return count


def save(run: Path, dest: Path) -> int:
    """Copy the finished trials of experiment folder `run` into `dest`; the files copied."""
    if not (Path(run) / "experiment.json").is_file():
        raise SystemExit(
            f"finished_trials: {run} is not an experiment folder (no experiment.json)"
        )
    files = kept(run)
    done = sum(1 for f in files if f.name == "result.json")
    n = copy(run, dest, files, overwrite=True)
    print(f"finished_trials: {done} finished trial(s) of {run} kept in {dest} ({n} files)")
    return n


def restore(src: Path, run: Path) -> int:
    """Copy the kept files of `src` into experiment folder `run`, none over an existing file."""
    if not Path(src).is_dir():
        print(f"finished_trials: nothing kept in {src}; {run} starts from what it holds")
        return 0
    files = [p.relative_to(src) for p in sorted(Path(src).rglob("*")) if p.is_file()]
    n = copy(src, run, files, overwrite=False)
    done = sum(1 for f in files if f.name == "result.json")
    print(f"finished_trials: {n} of {len(files)} kept files ({done} trials) restored into {run}")
    return n


def main(argv: list[str]) -> int:
    if len(argv) != 3 or argv[0] not in ("save", "restore"):
        print("usage: finished_trials.py save RUN DEST | restore DEST RUN", file=sys.stderr)
        return 2
    (save if argv[0] == "save" else restore)(Path(argv[1]), Path(argv[2]))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
