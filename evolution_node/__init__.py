"""Fluid Fish evolution core: RCGA and CMA-ES behind ask/tell, the in-process evaluator."""
from .evaluator import EpisodeOutcome, Evaluator, Trajectory, run_episode
from .optim import CMAES, RCGA, GAConfig, OptimizerError, make_optimizer

__all__ = ["GAConfig", "RCGA", "CMAES", "make_optimizer", "OptimizerError", "Evaluator",
           "EpisodeOutcome", "Trajectory", "run_episode"]
