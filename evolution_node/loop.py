"""The one generation loop: an optimiser (ask/tell), an evaluator and observers.

Every way of running evolution drives `optimize` (the shape of pycma's
`optimize(objective, iterations, callback)`): the evolution node with its ROS worker pool,
`fluidfish evolve`'s in-process path and every experiment trial. A generation is

    genomes = optimizer.ask()
    evaluation = evaluate(genomes, generation)      # fitness, distance, diverged, faults
    optimizer.tell(evaluation.fitness)
    record = statistics(...)                        # the one statistics function
    observer(generation) for every observer         # results folder, bag, ROS topics, progress

The optimiser never calls the objective, so the evaluator is whatever runs the episodes: the
in-process batch (`InProcessEvaluator`), the ROS worker pool (the evolution node), a cluster.
Observers are callables of a `Generation`; they never change the run.

Resuming is the same loop with the saved evaluations in place of the evaluator (`replay`):
both optimisers are deterministic functions of their seed and of the fitnesses they were told,
so telling them again restores them exactly, and the records of the finished generations come
back from the same statistics function.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Callable, Iterable, Protocol, Sequence

import numpy as np

from .evaluator import Evaluator

__all__ = [
    "Evaluation",
    "GenerationRecord",
    "Generation",
    "RunOutcome",
    "Evaluate",
    "Observer",
    "statistics",
    "best_index",
    "optimize",
    "replay",
    "InProcessEvaluator",
]


@dataclass(frozen=True)
class Evaluation:
    """What an evaluator returns for one generation, in population order."""

    fitness: np.ndarray  # (N,) paper eq. 11; NaN for a fish whose physics diverged
    distance: np.ndarray  # (N,) m, x(steps)
    diverged: np.ndarray  # (N,) bool
    worker_faults: int = 0  # episodes re-run on another worker (through ROS only)

    @classmethod
    def of(cls, fitness, distance, diverged=None, worker_faults: int = 0) -> "Evaluation":
        f = np.asarray(fitness, dtype=float)
        return cls(
            f,
            np.asarray(distance, dtype=float),
            np.zeros(f.shape, bool) if diverged is None else np.asarray(diverged, bool),
            int(worker_faults),
        )


@dataclass(frozen=True)
class GenerationRecord:
    """One finished generation's statistics (generations.csv's columns, the GenerationStats
    message's scalars)."""

    generation: int
    evaluations: int
    best_fitness: float
    mean_fitness: float
    worst_fitness: float
    best_distance: float
    best_fitness_so_far: float
    best_genome: tuple  # this generation's best
    diverged: int = 0  # fish whose physics diverged (scored worst)
    worker_faults: int = 0  # episodes re-run on another worker (through ROS only)

    def to_dict(self) -> dict:
        return dict(asdict(self), best_genome=list(self.best_genome))


@dataclass(frozen=True)
class Generation:
    """What observers see of a finished generation."""

    record: GenerationRecord
    genomes: np.ndarray  # (N, size), as asked
    evaluation: Evaluation
    best_genome: np.ndarray  # the run's best so far
    best_fitness: float  # ... and its fitness
    generations: int  # of the run


@dataclass
class RunOutcome:
    """Every generation's record and the best genome of the run."""

    generations: list[GenerationRecord] = field(default_factory=list)
    best_genome: np.ndarray | None = None
    best_fitness: float = -np.inf


class Evaluate(Protocol):
    def __call__(self, genomes: np.ndarray, generation: int) -> Evaluation: ...


Observer = Callable[[Generation], None]


def best_index(fitness: np.ndarray) -> int:
    """argmax with NaN scored worst."""
    f = np.asarray(fitness, dtype=float)
    return int(np.argmax(np.where(np.isnan(f), -np.inf, f)))


def statistics(
    generation: int, optimizer, genomes: np.ndarray, ev: Evaluation
) -> GenerationRecord:
    """The statistics of a generation just told to `optimizer`: its best (NaN scored worst),
    mean and worst over the finite fitnesses, and the run's best so far."""
    i = best_index(ev.fitness)
    return GenerationRecord(
        generation,
        optimizer.evaluations,
        float(ev.fitness[i]),
        float(np.nanmean(ev.fitness)),
        float(np.nanmin(ev.fitness)),
        float(ev.distance[i]),
        float(optimizer.best_fitness),
        tuple(np.asarray(genomes[i], dtype=float).tolist()),
        int(ev.diverged.sum()),
        ev.worker_faults,
    )


def _step(optimizer, evaluate: Evaluate, generation: int, generations: int) -> Generation:
    genomes = optimizer.ask()
    ev = evaluate(genomes, generation)
    optimizer.tell(ev.fitness)
    return Generation(
        statistics(generation, optimizer, genomes, ev),
        genomes,
        ev,
        np.asarray(optimizer.best_genome, dtype=float).copy(),
        float(optimizer.best_fitness),
        generations,
    )


def replay(optimizer, saved: Sequence[Evaluation]) -> list[GenerationRecord]:
    """Restore `optimizer` (new, of the run's seed) to after the saved generations by telling
    it their fitnesses again; their records, as the run made them."""
    told = iter(saved)
    return [
        _step(optimizer, lambda _g, _k: next(told), k, len(saved)).record
        for k in range(len(saved))
    ]


def optimize(
    optimizer,
    evaluate: Evaluate,
    generations: int,
    observers: Iterable[Observer] = (),
    saved: Sequence[Evaluation] = (),
) -> RunOutcome:
    """Run generations len(saved) .. generations - 1 (after replaying `saved`, the finished
    generations of an interrupted run); each observer is called after each generation, in order."""
    observers = list(observers)
    out = RunOutcome(generations=replay(optimizer, saved))
    for gen in range(len(saved), generations):
        g = _step(optimizer, evaluate, gen, generations)
        out.generations.append(g.record)
        for observe in observers:
            observe(g)
    if optimizer.best_genome is not None:
        out.best_genome = np.asarray(optimizer.best_genome, dtype=float).copy()
    out.best_fitness = float(optimizer.best_fitness)
    return out


class InProcessEvaluator:
    """The in-process batch as an evaluator: one world of the whole population (the
    evaluator the runs through the nodes are checked against)."""

    def __init__(self, sim, steps: int, threads: int = 1) -> None:
        self._ev = Evaluator(sim, steps=steps, threads=threads)

    def __call__(self, genomes: np.ndarray, generation: int) -> Evaluation:
        out = self._ev.evaluate(genomes)
        return Evaluation.of(out.fitness, out.distance, out.diverged)

    def close(self) -> None:
        self._ev.close()

    def __enter__(self) -> "InProcessEvaluator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
