"""The swimming task over a world (either engine): one episode of paper eq. 11, the one loop every
runner drives.

The sim node's lockstep, the in-process evaluator and the bags' re-simulation all step this
object (dm_control's Task over its Physics), so "through ROS = in-process" rests on one piece
of bookkeeping, not on copies agreeing.

=============  ==================================================================
reset()        every fish at the start pose, t = 0, fitness 0
step(targets)  one control step with joint targets (N, n) rad; returns x(t) (N,) m
t, steps       control steps taken and due
done           t == steps
fitness        F = sum_{t=0}^{t} x(t) so far (N,), m (x(0) = 0), paper eq. 11; NaN for a
               fish whose physics diverged (the optimisers score NaN worst)
distance       x(t) (N,), m: the forward displacement now; NaN for a diverged fish
diverged       (N,) bool: the world's divergence flags
=============  ==================================================================
"""

from __future__ import annotations

import numpy as np

from .world import BatchWorld

__all__ = ["SwimTask", "TaskError"]


class TaskError(RuntimeError):
    """A step the episode does not allow (past its end)."""


class SwimTask:
    """One episode of `steps` control steps of `world` (all its fish at once)."""

    def __init__(self, world: BatchWorld, steps: int) -> None:
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise ValueError(f"steps must be a positive integer, got {steps!r}")
        self.world, self.steps = world, steps
        self.reset()

    def reset(self) -> None:
        """Start pose, t = 0, fitness 0."""
        self.world.reset()
        self.t = 0
        self.fitness = np.zeros(self.world.N)

    @property
    def done(self) -> bool:
        return self.t >= self.steps

    @property
    def distance(self) -> np.ndarray:
        return np.where(self.world.diverged, np.nan, self.world.forward_displacement())

    @property
    def diverged(self) -> np.ndarray:
        return self.world.diverged.copy()

    def step(self, targets) -> np.ndarray:
        """Advance one control step; add x(t + 1) to the fitness and return it."""
        if self.done:
            raise TaskError(f"the episode ended after {self.steps} steps; reset() first")
        self.world.step(targets)
        self.t += 1
        x = self.world.forward_displacement()
        self.fitness += x
        self.fitness[self.world.diverged] = np.nan
        return x
