"""The evolution loop in-process: the node's loop (ask, evaluate, tell) on the in-process
evaluator, for tests, sweeps and experiment trials. The same config and seed give the same
generations as a run through the three nodes (tests/test_nodes.py checks the fitness)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from controller_node import GenomeLayout

from .config import EvolutionConfig
from .evaluator import Evaluator
from .optim import make_optimizer

__all__ = ["evolve", "GenerationRecord", "RunOutcome"]


@dataclass(frozen=True)
class GenerationRecord:
    """One finished generation: the statistics a run publishes."""

    generation: int
    best_fitness: float
    mean_fitness: float
    best_distance: float
    best_fitness_so_far: float
    best_genome: np.ndarray          # this generation's best


@dataclass
class RunOutcome:
    """Every generation's record and the best genome of the run."""

    generations: list[GenerationRecord] = field(default_factory=list)
    best_genome: np.ndarray | None = None
    best_fitness: float = -np.inf


def evolve(config: EvolutionConfig, on_generation=None) -> RunOutcome:
    """Run `config.generations` generations in-process; `on_generation(record)` after each."""
    layout = GenomeLayout(config.joints)
    opt = make_optimizer(config.algorithm, layout, config.ga_config(), config.seed)
    out = RunOutcome()
    with Evaluator(config.sim_config(), steps=config.steps) as ev:
        for gen in range(config.generations):
            genomes = opt.ask()
            result = ev.evaluate(genomes)
            opt.tell(result.fitness)
            f = np.where(np.isnan(result.fitness), -np.inf, result.fitness)
            i = int(np.argmax(f))
            rec = GenerationRecord(gen, float(result.fitness[i]), float(np.nanmean(result.fitness)),
                                   float(result.distance[i]), float(opt.best_fitness), genomes[i].copy())
            out.generations.append(rec)
            if on_generation is not None:
                on_generation(rec)
    out.best_genome, out.best_fitness = opt.best_genome.copy(), float(opt.best_fitness)
    return out
