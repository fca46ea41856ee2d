"""The comparison of PPO's rewards behind docs/gymnasium.md, "PPO learns from the credited reward"
(`make optimisers-ppo-rewards`): PPO with the optimisers study's settings on the paper's task
(water, 2 joints, MuJoCo, 30 environments), 60 rollouts, seed 1, learning from each of the
credited reward (the study's), the environment's own (the position x(t + 1)) and Swimmer's
speed. Prints each one's deterministic fish (distance, return = fitness) and writes them to a
CSV. Needs `make rl-setup`."""

from __future__ import annotations

import csv
import sys
import tempfile
from pathlib import Path

ROLLOUTS, SEED, POPULATION = 60, 1, 30


def main(out: str) -> None:
    from fluidfish_lab.experiment.ppo import REWARDS, run_ppo_trial
    from fluidfish_lab.grid import Condition, TrialSpec

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for reward in REWARDS:
            spec = TrialSpec(
                folder=str(Path(tmp) / reward),
                condition=Condition(998.2, 2, "ppo", engine="mujoco"),
                index=0,
                seed=SEED,
                generations=ROLLOUTS,
                population=POPULATION,
            )
            r = run_ppo_trial(spec, reward=reward)
            rows.append((reward, ROLLOUTS, SEED, r["distance"], r["fitness"], r["best_fitness"]))
            print(
                f"{reward:9s} deterministic fish {r['distance']:.4f} m, return {r['fitness']:.2f}"
                f" (best training episode {r['best_fitness']:.2f})",
                flush=True,
            )
    with open(out, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["reward", "rollouts", "seed", "distance", "return", "best_training_return"])
        w.writerows(rows)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "ppo_rewards.csv")
