"""The pilot that chose ARS's and OpenAI-ES's noise and step (`make optimisers-pilot`): each
setting of {0.05, 0.2} (step) x {0.1, 0.3} (noise std, in initial ranges), 50 generations x 30
of the paper's task (water, 2 joints, MuJoCo), seeds 11 and 12 (not the experiment's trial
seeds); prints the mean best fitness per setting and writes every run to a CSV."""

from __future__ import annotations

import csv
import itertools
import sys
from multiprocessing import Pool

FIELDS = {"ars": ("ars_step", "ars_sigma"), "openes": ("openes_learning_rate", "openes_sigma")}
STEPS, SIGMAS, SEEDS = (0.05, 0.2), (0.1, 0.3), (11, 12)


def run(job):
    algorithm, step, sigma, seed = job
    from evolution_node.config import EvolutionConfig
    from evolution_node.inprocess import evolve

    step_field, sigma_field = FIELDS[algorithm]
    config = EvolutionConfig(
        algorithm=algorithm,
        generations=50,
        population=30,
        seed=seed,
        engine="mujoco",
        fluid_density=998.2,
        joints=2,
        **{step_field: step, sigma_field: sigma},
    )
    outcome = evolve(config)
    return (
        algorithm,
        step,
        sigma,
        seed,
        outcome.best_fitness,
        outcome.generations[-1].best_distance,
    )


def main(out: str) -> None:
    jobs = list(itertools.product(FIELDS, STEPS, SIGMAS, SEEDS))
    with Pool(2) as pool:
        rows = pool.map(run, jobs)
    with open(out, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["algorithm", "step", "sigma", "seed", "best_fitness", "best_distance"])
        w.writerows(rows)
    for (a, step, sigma), group in itertools.groupby(rows, key=lambda r: r[:3]):
        f = [r[4] for r in group]
        print(f"{a:7s} step {step:<5g} sigma {sigma:<5g} mean best fitness {sum(f) / len(f):.2f}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "optimiser_pilot.csv")
