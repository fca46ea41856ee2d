"""The evolution loop in-process: the node's loop (ask, evaluate, tell) on the in-process
evaluator, for tests, sweeps and experiment trials. The same config and seed give the same
generations as a run through the three nodes (tests/test_nodes.py checks the fitness)."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from controller_node import GenomeLayout

from .config import EvolutionConfig
from .evaluator import Evaluator
from .optim import make_optimizer

__all__ = ["evolve", "GenerationRecord", "RunOutcome"]


@dataclass(frozen=True)
class GenerationRecord:
    """One finished generation: the statistics a run publishes (generations.csv's columns)."""

    generation: int
    evaluations: int
    best_fitness: float
    mean_fitness: float
    worst_fitness: float
    best_distance: float
    best_fitness_so_far: float
    best_genome: tuple                 # this generation's best
    diverged: int = 0                  # fish whose physics diverged (scored worst)
    worker_faults: int = 0             # episodes re-run on another worker (through ROS only)

    def to_dict(self) -> dict:
        return dict(asdict(self), best_genome=list(self.best_genome))


@dataclass
class RunOutcome:
    """Every generation's record and the best genome of the run."""

    generations: list[GenerationRecord] = field(default_factory=list)
    best_genome: np.ndarray | None = None
    best_fitness: float = -np.inf


def evolve(config: EvolutionConfig, on_generation=None, optimizer=None,
           done: list[GenerationRecord] | None = None) -> RunOutcome:
    """Run `config.generations` generations in-process; `on_generation(record, optimizer)` after
    each. To continue a run, pass its restored `optimizer` and the records `done` so far."""
    opt = optimizer or make_optimizer(config.algorithm, GenomeLayout(config.joints), config.ga_config(),
                                      config.seed)
    out = RunOutcome(generations=list(done or []))
    with Evaluator(config.sim_config(), steps=config.steps) as ev:
        for gen in range(len(out.generations), config.generations):
            genomes = opt.ask()
            result = ev.evaluate(genomes)
            opt.tell(result.fitness)
            f = np.where(np.isnan(result.fitness), -np.inf, result.fitness)
            i = int(np.argmax(f))
            rec = GenerationRecord(gen, opt.evaluations, float(result.fitness[i]),
                                   float(np.nanmean(result.fitness)), float(np.nanmin(result.fitness)),
                                   float(result.distance[i]), float(opt.best_fitness), tuple(genomes[i].tolist()),
                                   int(result.diverged.sum()))
            out.generations.append(rec)
            if on_generation is not None:
                on_generation(rec, opt)
    out.best_genome, out.best_fitness = np.asarray(opt.best_genome, dtype=float).copy(), float(opt.best_fitness)
    return out
