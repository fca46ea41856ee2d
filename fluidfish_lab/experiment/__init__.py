"""The paper's experiments as trials on disk: plan, run, resume, and the numbers behind each claim.

Layout of an experiment folder OUT, each file with one owner:

    OUT/experiment.json                 what was asked (kind, scale, seed, physics); --resume
                                        checks it (`plan`)
    OUT/<condition>/trial-<k>/          a results folder (evolution_node.results: config.json,
                                        generations.csv, best_genome.json, state.json), written
                                        as the trial goes, and at its end:
    OUT/<condition>/trial-<k>/bag/           the trial's bag: statistics, the final best episode
                                        (`trialbag`)
    OUT/<condition>/trial-<k>/result.json    the trial's final numbers: it marks the trial done
                                        (`trial`)
    OUT/<condition>/gaits.json          the best hand-designed sine gait of the condition
                                        (`baselines`)

The grid (conditions, seeds) is `fluidfish_lab.grid`. A finished trial is never run again; an
interrupted trial continues from its saved state through the one resume of every run
(evolution_node.state, loop.replay) and ends exactly as an uninterrupted one. Trials run
in-process (the evaluator the nodes' run is checked against) or through the three nodes, on a
pool of processes (`pool`).
"""

from ..grid import KINDS, Condition, ExperimentError, TrialSpec, conditions, trial_seed
from .baselines import gait_baseline
from .plan import plan
from .pool import run_experiment
from .trial import episode_measures, run_trial
from .trialbag import write_trial_bag

__all__ = [
    "KINDS",
    "Condition",
    "ExperimentError",
    "TrialSpec",
    "conditions",
    "trial_seed",
    "gait_baseline",
    "plan",
    "run_experiment",
    "episode_measures",
    "run_trial",
    "write_trial_bag",
]
