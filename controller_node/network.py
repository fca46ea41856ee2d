"""The fish's brain: a three-layer feed-forward network, evaluated for a whole population at once.

Paper Table 1-2 and eq. 10. Hidden and output neurons use the same transfer function

    f(x) = 1 / (1 + exp(-x/alpha - beta)) + 1 / (1 + exp(-x/alpha + beta)) - 1,

one alpha and beta per genome (evolved with the weights). f(0) = 0, f is odd, f maps onto
(-1, 1). The output A_i = 30 deg * f(.) is joint i's target angle.

Determinism: each weighted sum is accumulated input by input in a fixed order with elementwise
array operations, so a genome's outputs do not depend on how many genomes are evaluated with it
or in which slot (no BLAS reductions whose blocking varies with the batch size).
"""

from __future__ import annotations

import math

import numpy as np

from .genome import GenomeLayout

__all__ = ["transfer", "Network"]


def transfer(x, alpha, beta):
    """The paper's double-sigmoid f(x) (eq. 10), written with tanh so it is exactly odd.

    1/(1+e^-z) = (1 + tanh(z/2)) / 2, hence f(x) = (tanh((x/a + b)/2) + tanh((x/a - b)/2)) / 2.
    """
    z = np.asarray(x, dtype=float) / alpha
    return 0.5 * (np.tanh(0.5 * (z + beta)) + np.tanh(0.5 * (z - beta)))


class Network:
    """The networks of P genomes for an n-joint fish: `targets(theta, omega)` -> (P, n) rad."""

    def __init__(self, joints: int, genomes, target_limit_deg: float = 30.0) -> None:
        self.layout = GenomeLayout(joints)
        self.genomes = self.layout.validate(genomes).copy()
        self.W1, self.W2, alpha, beta = self.layout.split(self.genomes)
        self.alpha = alpha[:, None]
        self.beta = beta[:, None]
        self.scale = math.radians(target_limit_deg)

    @property
    def count(self) -> int:
        """Number of genomes P."""
        return self.genomes.shape[0]

    def targets(self, theta, omega) -> np.ndarray:
        """Joint target angles (P, n) in rad, in [-30 deg, 30 deg], for states theta, omega (P,
        n): the target limit (rad) times `actions`."""
        return self.scale * self.actions(theta, omega)

    def actions(self, theta, omega) -> np.ndarray:
        """The outputs f(.) in (-1, 1) (P, n): the targets as fractions of the target limit, what
        the Gymnasium environment takes as its action (and multiplies by the same limit)."""
        theta = np.asarray(theta, dtype=float)
        omega = np.asarray(omega, dtype=float)
        P, n = self.count, self.layout.joints
        if theta.shape != (P, n) or omega.shape != (P, n):
            raise ValueError(
                f"theta and omega must have shape ({P}, {n}), got {theta.shape} and {omega.shape}"
            )
        x = np.concatenate([theta, omega, np.ones((P, 1))], axis=1)  # (P, I)
        h = self.W1[:, :, 0] * x[:, 0:1]
        for i in range(1, self.layout.inputs):
            h = h + self.W1[:, :, i] * x[:, i : i + 1]
        h = transfer(h, self.alpha, self.beta)  # (P, H)
        o = self.W2[:, :, 0] * h[:, 0:1]
        for j in range(1, self.layout.hidden):
            o = o + self.W2[:, :, j] * h[:, j : j + 1]
        return transfer(o, self.alpha, self.beta)
