"""The evolution run in-process: the one generation loop (loop.optimize) on the in-process
evaluator, for tests, sweeps and experiment trials. The same config and seed give the same
generations as a run through the three nodes (tests/test_nodes.py checks the fitness)."""

from __future__ import annotations

from typing import Iterable, Sequence

from controller_node import GenomeLayout

from .config import EvolutionConfig
from .loop import Evaluation, GenerationRecord, InProcessEvaluator, Observer, RunOutcome, optimize
from .optim import make_optimizer

__all__ = ["evolve", "GenerationRecord", "RunOutcome"]


def evolve(
    config: EvolutionConfig,
    observers: Iterable[Observer] = (),
    saved: Sequence[Evaluation] = (),
    threads: int = 1,
) -> RunOutcome:
    """Run `config.generations` generations in-process, each observer called after each. To
    continue a run, pass the evaluations `saved` of its finished generations. `threads` > 1
    splits each generation over that many threads (the compiled MuJoCo world only; the same
    result)."""
    opt = make_optimizer(
        config.algorithm, GenomeLayout(config.joints), config.ga_config(), config.seed
    )
    with InProcessEvaluator(config.sim_config(), config.steps, threads) as evaluate:
        return optimize(opt, evaluate, config.generations, observers, saved)
