"""Fluid Fish evolution core: RCGA and CMA-ES behind ask/tell, the one run loop, the in-process
evaluator; names are imported on first use."""

from fluidfish.lazy import lazy_exports

_WHERE = {
    **dict.fromkeys(("EpisodeOutcome", "Evaluator", "Trajectory", "run_episode"), ".evaluator"),
    **dict.fromkeys(("CMAES", "RCGA", "GAConfig", "OptimizerError", "make_optimizer"), ".optim"),
}
__all__ = list(_WHERE)
__getattr__, __dir__ = lazy_exports(__name__, _WHERE)
