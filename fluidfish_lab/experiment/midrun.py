"""A trial's mid-run elite (the paper's Fig. 17 and 19): OUT/<condition>/trial-<k>/midrun.json
(this module owns it).

The paper shows the elite of generation 100 of a 250-generation run beside the final one, in
air and in water, and says it oscillates faster (air) and moves less far (both). A trial's bag
holds every generation's best genome (`trialbag`), so the mid-run elite is re-simulated from it
under the trial's own physics (the bag's metadata), bit for bit the episode the run evaluated,
and its numbers are those of the final best fish (`trial.episode_measures`): distance,
frequency and amplitude per joint, the wave's lag, the tail ratio, unbend/bend speeds.

Generations count from 0 here, so the paper's generation 100 is index MID_RUN_GENERATION = 99.
`fluidfish experiment` gives every finished trial its midrun.json when the experiment ends, and
`fluidfish analyze` of an experiment folder those still without one (a trial finished before
this file existed, or an experiment interrupted): one episode per trial.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..bags.reader import read_bag
from .plan import atomic_json

__all__ = ["MID_RUN_GENERATION", "FILE", "elite_genome", "mid_run", "complete_mid_runs"]

#: The paper's "generation 100" (of 250), counted from 0.
MID_RUN_GENERATION = 99
FILE = "midrun.json"


def elite_genome(trial: Path, generation: int):
    """(SimConfig of the trial, steps, the best genome of `generation`, its recorded fitness and
    distance), from the trial's bag."""
    from fluid_sim_node import SimConfig

    bag = read_bag(Path(trial) / "bag")
    stats = {m.generation: m for m in bag.stats()}
    if generation not in stats:
        raise ValueError(f"{trial} has no generation {generation} (it ran {len(stats)})")
    m = stats[generation]
    sim = SimConfig(**bag.run["sim"]).with_(batch_size=1)
    genome = np.asarray(m.best_genome.values, dtype=float)
    return sim, int(bag.run["steps"]), genome, float(m.best_fitness), float(m.best_distance)


def mid_run(trial: Path, generation: int = MID_RUN_GENERATION) -> dict:
    """The mid-run elite's numbers of finished trial folder `trial`, written to its midrun.json
    (read back if it is there)."""
    from .trial import episode_measures

    path = Path(trial) / FILE
    if path.exists():
        return json.loads(path.read_text())
    sim, steps, genome, fitness, distance = elite_genome(trial, generation)
    measures = episode_measures(sim, genome, steps)
    out = {
        "generation": generation,
        "recorded_fitness": fitness,
        "recorded_distance": distance,
        **measures,
    }
    atomic_json(path, out)
    return out


def complete_mid_runs(out: Path, generation: int = MID_RUN_GENERATION) -> int:
    """Give every finished trial of experiment folder `out` that ran past `generation` its
    midrun.json; the number written."""
    written = 0
    for result in sorted(Path(out).glob("*/trial-*/result.json")):
        trial = result.parent
        if (trial / FILE).exists() or not (trial / "bag").is_dir():
            continue
        if json.loads(result.read_text()).get("generations", 0) <= generation:
            continue
        mid_run(trial, generation)
        written += 1
    return written
