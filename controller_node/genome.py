"""The one genome layout, shared by the controller, the evolution code and the messages.

For n joints the network has I = 2n + 1 inputs, H = I hidden neurons and n outputs
(paper Table 1-2: 5-5-2 for n = 2). A genome is a flat float64 vector:

=============  ==============  ============================================================
slice          length          meaning
=============  ==============  ============================================================
W1             H * I           input -> hidden weights, row-major: W1[h, i] at h * I + i
W2             n * H           hidden -> output weights, row-major: W2[o, h] at o * H + h
alpha          1               gain of the transfer function (paper eq. 10), > 0
beta           1               offset of the transfer function's two steps
=============  ==============  ============================================================

Inputs, in order: theta_1..theta_n (rad), omega_1..omega_n (rad/s), then the constant 1 (bias).

Bounds (the GA's search box) and the initial distribution (uniform within `init_low/high`):
weights in [-5, 5], initialised in [-1, 1]; alpha in [0.05, 5], initialised in [0.1, 2];
beta in [0, 10], initialised in [0, 5]. An all-zero weight vector makes every output 0 for any
alpha > 0 and beta (f(0) = 0): the body is held straight.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fluidfish.files import atomic_write

__all__ = ["GenomeLayout", "GenomeError", "load_genome_file", "save_genome_file"]

WEIGHT_BOUND = 5.0
WEIGHT_INIT = 1.0
ALPHA_BOUNDS = (0.05, 5.0)
ALPHA_INIT = (0.1, 2.0)
BETA_BOUNDS = (0.0, 10.0)
BETA_INIT = (0.0, 5.0)


class GenomeError(ValueError):
    """A genome that cannot drive the network; the message says which and why."""


@dataclass(frozen=True)
class GenomeLayout:
    """Sizes and slices of the genome of an n-joint fish."""

    joints: int

    def __post_init__(self) -> None:
        if isinstance(self.joints, bool) or not isinstance(self.joints, int) or self.joints < 1:
            raise GenomeError(f"joints must be a positive integer, got {self.joints!r}")

    @property
    def inputs(self) -> int:
        """Input neurons: theta and omega per joint, plus the bias."""
        return 2 * self.joints + 1

    @property
    def hidden(self) -> int:
        """Hidden neurons (= inputs, paper)."""
        return self.inputs

    @property
    def outputs(self) -> int:
        """Output neurons, one target angle per joint."""
        return self.joints

    @property
    def n_w1(self) -> int:
        return self.hidden * self.inputs

    @property
    def n_w2(self) -> int:
        return self.outputs * self.hidden

    @property
    def size(self) -> int:
        """Genome length: H*I + n*H + 2 (37 for 2 joints)."""
        return self.n_w1 + self.n_w2 + 2

    @property
    def alpha_index(self) -> int:
        return self.n_w1 + self.n_w2

    @property
    def beta_index(self) -> int:
        return self.n_w1 + self.n_w2 + 1

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bound of every gene (the search box)."""
        low = np.full(self.size, -WEIGHT_BOUND)
        high = np.full(self.size, WEIGHT_BOUND)
        low[self.alpha_index], high[self.alpha_index] = ALPHA_BOUNDS
        low[self.beta_index], high[self.beta_index] = BETA_BOUNDS
        return low, high

    def init_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Range of the uniform initial distribution of every gene."""
        low = np.full(self.size, -WEIGHT_INIT)
        high = np.full(self.size, WEIGHT_INIT)
        low[self.alpha_index], high[self.alpha_index] = ALPHA_INIT
        low[self.beta_index], high[self.beta_index] = BETA_INIT
        return low, high

    def random(self, rng: np.random.Generator, count: int | None = None) -> np.ndarray:
        """Genomes drawn from the initial distribution: (size,) or (count, size)."""
        low, high = self.init_bounds()
        shape = (self.size,) if count is None else (count, self.size)
        return rng.uniform(low, high, size=shape)

    def zeros(self, alpha: float = 1.0, beta: float = 0.0) -> np.ndarray:
        """All weights zero (holds the body straight), with the given alpha and beta."""
        g = np.zeros(self.size)
        g[self.alpha_index], g[self.beta_index] = alpha, beta
        return g

    def validate(self, genomes) -> np.ndarray:
        """Return genomes as a float64 (count, size) array, or raise GenomeError saying why."""
        try:
            arr = np.asarray(genomes, dtype=float)
        except (TypeError, ValueError) as exc:
            raise GenomeError(f"genome is not a list of numbers: {exc}") from None
        single = arr.ndim == 1
        arr = arr.reshape(1, -1) if single else arr
        if arr.ndim != 2:
            raise GenomeError(
                f"genomes must be a vector or a (count, size) array, got shape {arr.shape}"
            )
        for k, g in enumerate(arr):
            where = "genome" if single else f"genome {k}"
            if g.size != self.size:
                raise GenomeError(
                    f"{where} has {g.size} values but a {self.joints}-joint fish needs "
                    f"{self.size} ({self.n_w1} + {self.n_w2} weights, alpha, beta)"
                )
            bad = np.flatnonzero(~np.isfinite(g))
            if bad.size:
                raise GenomeError(
                    f"{where} has a non-finite value ({float(g[bad[0]])}) at index {bad[0]}"
                )
            if g[self.alpha_index] <= 0:
                raise GenomeError(
                    f"{where} has alpha = {float(g[self.alpha_index])!r} at index "
                    f"{self.alpha_index}; alpha must be > 0 (it divides x in eq. 10)"
                )
        return arr

    def split(self, genomes: np.ndarray):
        """(W1 (P,H,I), W2 (P,n,H), alpha (P,), beta (P,)) views of validated genomes (P, size)."""
        P = genomes.shape[0]
        W1 = genomes[:, : self.n_w1].reshape(P, self.hidden, self.inputs)
        W2 = genomes[:, self.n_w1 : self.alpha_index].reshape(P, self.outputs, self.hidden)
        return W1, W2, genomes[:, self.alpha_index], genomes[:, self.beta_index]


def load_genome_file(path: str | Path) -> tuple[int, np.ndarray]:
    """Read a genome JSON file {"joints": n, "genome": [...]}; return (joints, validated genome).

    Raises GenomeError with a one-line reason for a missing, unreadable or malformed file.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise GenomeError(f"genome file {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise GenomeError(f"cannot read genome file {path}: {exc}") from None
    except json.JSONDecodeError as exc:
        raise GenomeError(
            f"genome file {path} is not valid JSON: {exc.msg} at line {exc.lineno}"
        ) from None
    if not isinstance(data, dict) or "genome" not in data or "joints" not in data:
        raise GenomeError(
            f"genome file {path} must hold an object with keys 'joints' and 'genome'"
        )
    joints = data["joints"]
    if isinstance(joints, bool) or not isinstance(joints, int) or joints < 1:
        raise GenomeError(
            f"genome file {path}: 'joints' must be a positive integer, got {joints!r}"
        )
    values = data["genome"]
    if not isinstance(values, list):
        raise GenomeError(f"genome file {path}: 'genome' must be a list of numbers")
    for k, v in enumerate(values):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise GenomeError(f"genome file {path}: value {k} is {v!r}, not a number")
    layout = GenomeLayout(joints)
    genome = layout.validate(values)[0]
    low, high = layout.bounds()
    outside = np.flatnonzero((genome < low) | (genome > high))
    if outside.size:
        k = int(outside[0])
        raise GenomeError(
            f"genome file {path}: value {k} = {float(genome[k])!r} is outside its bounds "
            f"[{float(low[k])}, {float(high[k])}]"
        )
    return joints, genome


def save_genome_file(path: str | Path, joints: int, genome, **extra) -> None:
    """Write a genome JSON file readable by `load_genome_file` (extra keys are kept as
    metadata)."""
    genome = GenomeLayout(joints).validate(genome)[0]
    data = {"joints": joints, "genome": [float(x) for x in genome], **extra}
    atomic_write(path, json.dumps(data, indent=1) + "\n")
