"""Optimisers behind one ask/tell interface: the paper's real-coded GA, a CMA-ES baseline, and
the field's evolution strategies ARS and OpenAI-ES from evosax (the `optimisers` extra).

The optimiser never calls the objective (pycma's `ask()` / `tell()` style), so the same loop runs
in-process or over ROS. Fitness is maximised (paper eq. 11); a NaN fitness scores worst.

RCGA operators (not in the paper; standard real-coded choices, all parameters):

- elitism: the `elite` best individuals pass unchanged into the next generation, so with a
  deterministic evaluation the best fitness never decreases;
- selection: tournaments of `tournament_size`, without replacement inside a tournament;
- crossover: with probability `crossover_prob` per pair (paper 0.05), BLX-alpha
  (`blx_alpha` = 0.5): each child gene is uniform in [min - a d, max + a d], d = |p1 - p2|;
- mutation: with probability `mutation_prob` per child (paper 0.85), each gene independently with
  probability `gene_mutation_rate` gets Gaussian noise of `mutation_sigma` x the gene's range;
- genes are clipped to the genome bounds.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from fluidfish.params import ConfigError, check_fields, param_field

__all__ = ["GAConfig", "RCGA", "CMAES", "EvosaxES", "make_optimizer", "OptimizerError"]


class OptimizerError(RuntimeError):
    """ask/tell called in the wrong order or with the wrong number of fitnesses."""


@dataclass(frozen=True)
class GAConfig:
    """Settings of the evolutionary search (paper Table 2 where it says), declared once: the
    evolution node's parameters and the CLI's flags come from these fields."""

    population: int = param_field(30, "genomes per generation (paper 30)", (2, 100000), run=True)
    generations: int = param_field(250, "generations (paper 250)", (1, 10**7), run=True)
    crossover_prob: float = param_field(
        0.05, "RCGA crossover probability per pair (paper 0.05)", (0.0, 1.0)
    )
    mutation_prob: float = param_field(
        0.85, "RCGA mutation probability per child (paper 0.85)", (0.0, 1.0)
    )
    elite: int = param_field(2, "RCGA individuals copied unchanged", (0, 100000))
    tournament_size: int = param_field(3, "RCGA tournament size", (1, 1000))
    blx_alpha: float = param_field(0.5, "RCGA BLX-alpha crossover spread", (0.0, 10.0))
    gene_mutation_rate: float = param_field(
        0.2, "RCGA per-gene mutation rate in a mutated child", (0.0, 1.0)
    )
    mutation_sigma: float = param_field(
        0.1, "RCGA Gaussian mutation sigma, fraction of the gene range", (0.0, 10.0)
    )
    cma_sigma0: float = param_field(
        0.3, "CMA-ES initial sigma, fraction of the initial range", (0.0, 10.0)
    )
    # ARS and OpenAI-ES, in units of each gene's initial range (EvosaxES); the defaults are the
    # best of a pilot (`make optimisers-pilot`, docs/gymnasium.md).
    ars_sigma: float = param_field(
        0.3, "ARS noise std, fraction of each gene's initial range", (0.0, 10.0)
    )
    ars_step: float = param_field(
        0.2, "ARS step size (a plain gradient step), in initial ranges", (0.0, 10.0)
    )
    openes_sigma: float = param_field(
        0.1, "OpenAI-ES noise std, fraction of each gene's initial range", (0.0, 10.0)
    )
    openes_learning_rate: float = param_field(
        0.2, "OpenAI-ES Adam learning rate, in initial ranges", (0.0, 10.0)
    )

    def __post_init__(self) -> None:
        check_fields(self)
        if self.elite >= self.population:
            raise ConfigError(
                f"elite ({self.elite}) must be smaller than population ({self.population})"
            )

    def to_dict(self) -> dict:
        return asdict(self)


def _clean(fitness, count: int) -> np.ndarray:
    """Fitnesses as floats, a failed evaluation (NaN, or an infinity, which no episode can
    score) made the worst: never the best of a generation or of the run."""
    f = np.asarray(fitness, dtype=float).reshape(-1)
    if f.size != count:
        raise OptimizerError(f"tell() got {f.size} fitnesses for {count} asked genomes")
    return np.where(np.isfinite(f), f, -np.inf)


def tournament(rng: np.random.Generator, fitness: np.ndarray, size: int, count: int) -> np.ndarray:
    """Indices of `count` tournament winners (highest fitness of `size` drawn without
    replacement)."""
    size = min(size, fitness.size)
    winners = np.empty(count, dtype=int)
    for k in range(count):
        entrants = rng.choice(fitness.size, size=size, replace=False)
        winners[k] = entrants[np.argmax(fitness[entrants])]
    return winners


def blx_crossover(
    rng, p1: np.ndarray, p2: np.ndarray, alpha: float
) -> tuple[np.ndarray, np.ndarray]:
    """Two BLX-alpha children of parents p1, p2."""
    lo, hi = np.minimum(p1, p2), np.maximum(p1, p2)
    d = hi - lo
    return (
        rng.uniform(lo - alpha * d, hi + alpha * d),
        rng.uniform(lo - alpha * d, hi + alpha * d),
    )


def gaussian_mutation(rng, x: np.ndarray, rate: float, sigma: np.ndarray) -> np.ndarray:
    """x with each gene perturbed by N(0, sigma) with probability `rate`."""
    mask = rng.random(x.size) < rate
    return x + mask * rng.normal(0.0, 1.0, x.size) * sigma


class _Budget:
    """The generation budget every optimiser here stops on (`config.generations`)."""

    def stop(self) -> dict:
        """Reasons to stop (empty while the run should go on)."""
        return (
            {"generations": self.config.generations}
            if self.generation >= self.config.generations
            else {}
        )


class RCGA(_Budget):
    """Real-coded GA, ask/tell. A deterministic function of its seed and the fitnesses told:
    telling them again continues a run identically (the one resume, loop.replay)."""

    algorithm = "rcga"

    def __init__(
        self, low, high, config: GAConfig, seed: int, init_low=None, init_high=None
    ) -> None:
        self.low, self.high = np.asarray(low, float), np.asarray(high, float)
        self.config = config
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        il = self.low if init_low is None else np.asarray(init_low, float)
        ih = self.high if init_high is None else np.asarray(init_high, float)
        self.population = self.rng.uniform(il, ih, size=(config.population, self.low.size))
        self.fitness: np.ndarray | None = None
        self.generation = 0  # generations told so far
        self.evaluations = 0
        self.best_genome: np.ndarray | None = None
        self.best_fitness = -np.inf
        self._asked = False

    def ask(self) -> np.ndarray:
        """The genomes (population, dim) to evaluate next."""
        if self._asked:
            raise OptimizerError("ask() called twice without tell()")
        self._asked = True
        return self.population.copy()

    def tell(self, fitness) -> None:
        """Fitnesses of the asked genomes (higher is better); breeds the next population."""
        if not self._asked:
            raise OptimizerError("tell() called before ask()")
        f = _clean(fitness, self.config.population)
        self._asked = False
        self.fitness = f
        self.generation += 1
        self.evaluations += f.size
        i = int(np.argmax(f))
        if f[i] > self.best_fitness or self.best_genome is None:
            self.best_fitness, self.best_genome = float(f[i]), self.population[i].copy()
        self.population = self._breed(self.population, f)

    def _breed(self, pop: np.ndarray, f: np.ndarray) -> np.ndarray:
        c, rng = self.config, self.rng
        order = np.argsort(-f, kind="stable")
        children = [pop[i].copy() for i in order[: c.elite]]
        sigma = c.mutation_sigma * (self.high - self.low)
        while len(children) < c.population:
            a, b = (pop[i] for i in tournament(rng, f, c.tournament_size, 2))
            if rng.random() < c.crossover_prob:
                a, b = blx_crossover(rng, a, b, c.blx_alpha)
            else:
                a, b = a.copy(), b.copy()
            for child in (a, b):
                if len(children) == c.population:
                    break
                if rng.random() < c.mutation_prob:
                    child = gaussian_mutation(rng, child, c.gene_mutation_rate, sigma)
                children.append(np.clip(child, self.low, self.high))
        return np.array(children)


class CMAES(_Budget):
    """CMA-ES (pycma) baseline behind the same ask/tell interface and budget as the RCGA.

    Same population size and number of generations, hence the same number of evaluations.
    Starts from the centre of the initial distribution with sigma0 = cma_sigma0 x the mean
    initial range; bounds are the genome bounds. pycma minimises: fitness is negated inside.
    """

    algorithm = "cmaes"

    def __init__(
        self, low, high, config: GAConfig, seed: int, init_low=None, init_high=None
    ) -> None:
        import cma  # optional heavy import only when the baseline is used

        self.low, self.high = np.asarray(low, float), np.asarray(high, float)
        self.config = config
        self.seed = int(seed)
        il = self.low if init_low is None else np.asarray(init_low, float)
        ih = self.high if init_high is None else np.asarray(init_high, float)
        x0 = (il + ih) / 2
        sigma0 = config.cma_sigma0 * float(np.mean(ih - il))
        opts = {
            "popsize": config.population,
            "seed": self.seed + 1,  # pycma: seed 0 = random
            "bounds": [self.low.tolist(), self.high.tolist()],
            "verbose": -9,
            "maxiter": config.generations,
            "CMA_elitist": False,
        }
        self.es = cma.CMAEvolutionStrategy(x0, sigma0, opts)
        self.generation = 0
        self.evaluations = 0
        self.best_genome: np.ndarray | None = None
        self.best_fitness = -np.inf
        self.fitness: np.ndarray | None = None
        self._asked: list | None = None

    def ask(self) -> np.ndarray:
        if self._asked is not None:
            raise OptimizerError("ask() called twice without tell()")
        self._asked = self.es.ask()
        return np.array(self._asked)

    def tell(self, fitness) -> None:
        if self._asked is None:
            raise OptimizerError("tell() called before ask()")
        f = _clean(fitness, len(self._asked))
        self.fitness = f
        self.es.tell(self._asked, [float(-x) if np.isfinite(x) else 1e300 for x in f])
        i = int(np.argmax(f))
        if f[i] > self.best_fitness or self.best_genome is None:
            self.best_fitness, self.best_genome = float(f[i]), np.array(self._asked[i])
        self._asked = None
        self.generation += 1
        self.evaluations += f.size


class EvosaxES(_Budget):
    """ARS (Mania et al. 2018) or OpenAI-ES (Salimans et al. 2017), evosax's implementations,
    behind the same ask/tell interface and budget as the RCGA.

    The search runs in genome coordinates scaled per gene by the initial range (u = (x - x0) /
    (init_high - init_low)), from the centre x0 of the initial distribution (as the CMA-ES),
    with its noise std and step in those units: ARS (`ars_sigma`, `ars_step`) with a plain
    gradient step and evosax's fixed top half of its `population / 2` antithetic directions;
    OpenAI-ES (`openes_sigma`, `openes_learning_rate`) with antithetic sampling, centred-rank
    fitness and Adam. Asked genomes are clipped
    to the genome box (the clipped genome is what is evaluated and recorded); evosax is told the
    fitness of the point it sampled. evosax minimises: fitness is negated inside, and a failed
    evaluation (NaN) gets the worst fitness of its generation. Generation g's random key is
    folded from the seed and g, so the run is a deterministic function of its seed and the
    fitnesses told (telling them again continues it identically: the one resume). JAX runs on
    the CPU in float64.
    """

    NAMES = {"ars": "ARS", "openes": "Open_ES"}

    def __init__(
        self, algorithm: str, low, high, config: GAConfig, seed: int, init_low=None, init_high=None
    ) -> None:
        if config.population % 2:
            raise ConfigError(
                f"population must be even for {algorithm} (antithetic pairs), got "
                f"{config.population}"
            )
        try:
            import jax

            jax.config.update("jax_enable_x64", True)
            jax.config.update("jax_platforms", "cpu")
            import evosax.algorithms as algorithms
            import optax
        except ImportError as exc:
            raise ConfigError(
                f"algorithm {algorithm} needs evosax ({exc.name} is not installed): "
                "pip install -e '.[optimisers]' (make setup does)"
            ) from None
        self.algorithm = algorithm
        self.low, self.high = np.asarray(low, float), np.asarray(high, float)
        il = self.low if init_low is None else np.asarray(init_low, float)
        ih = self.high if init_high is None else np.asarray(init_high, float)
        self.x0, self.scale = (il + ih) / 2, ih - il
        self.config = config
        self.seed = int(seed)
        self._jax = jax
        cls = getattr(algorithms, self.NAMES[algorithm])
        zero = jax.numpy.zeros(self.low.size)
        if algorithm == "ars":
            step, sigma = optax.sgd(config.ars_step), config.ars_sigma
        else:
            step, sigma = optax.adam(config.openes_learning_rate), config.openes_sigma
        self.es = cls(
            config.population, zero, optimizer=step, std_schedule=optax.constant_schedule(sigma)
        )
        self.params = self.es.default_params
        self._key = jax.random.key(self.seed)
        self.state = self.es.init(jax.random.fold_in(self._key, 2**31 - 1), zero, self.params)
        self.generation = 0
        self.evaluations = 0
        self.best_genome: np.ndarray | None = None
        self.best_fitness = -np.inf
        self.fitness: np.ndarray | None = None
        self._asked = None

    def _keys(self):
        return self._jax.random.split(self._jax.random.fold_in(self._key, self.generation))

    def ask(self) -> np.ndarray:
        if self._asked is not None:
            raise OptimizerError("ask() called twice without tell()")
        key, _ = self._keys()
        u, self.state = self.es.ask(key, self.state, self.params)
        self._asked = u
        return np.clip(self.x0 + self.scale * np.asarray(u, float), self.low, self.high)

    def tell(self, fitness) -> None:
        if self._asked is None:
            raise OptimizerError("tell() called before ask()")
        f = _clean(fitness, self.config.population)
        self.fitness = f
        finite = f[np.isfinite(f)]
        loss = -np.where(np.isfinite(f), f, finite.min() if finite.size else 0.0)
        _, key = self._keys()
        self.state, _ = self.es.tell(key, self._asked, loss, self.state, self.params)
        i = int(np.argmax(f))
        if f[i] > self.best_fitness or self.best_genome is None:
            genome = self.x0 + self.scale * np.asarray(self._asked[i], float)
            self.best_fitness, self.best_genome = float(f[i]), np.clip(genome, self.low, self.high)
        self._asked = None
        self.generation += 1
        self.evaluations += f.size


class RandomSearch(_Budget):
    """Random search, ask/tell: every generation a fresh population drawn from the RCGA's own
    initial distribution (uniform in the genome layout's initial box), no selection and no
    variation. The control of claim 4 (RULES.md): with the same budget, what evolution adds is
    what the RCGA finds beyond the best of as many random draws. A function of its seed alone."""

    algorithm = "random"

    def __init__(
        self, low, high, config: GAConfig, seed: int, init_low=None, init_high=None
    ) -> None:
        self.low, self.high = np.asarray(low, float), np.asarray(high, float)
        self.il = self.low if init_low is None else np.asarray(init_low, float)
        self.ih = self.high if init_high is None else np.asarray(init_high, float)
        self.config, self.seed = config, int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.generation = self.evaluations = 0
        self.best_genome: np.ndarray | None = None
        self.best_fitness = -np.inf
        self.fitness: np.ndarray | None = None
        self._asked: np.ndarray | None = None

    def ask(self) -> np.ndarray:
        if self._asked is not None:
            raise OptimizerError("ask() called twice without tell()")
        self._asked = self.rng.uniform(
            self.il, self.ih, size=(self.config.population, self.il.size)
        )
        return self._asked.copy()

    def tell(self, fitness) -> None:
        if self._asked is None:
            raise OptimizerError("tell() called before ask()")
        f = _clean(fitness, self.config.population)
        self.fitness = f
        i = int(np.argmax(f))
        if f[i] > self.best_fitness or self.best_genome is None:
            self.best_fitness, self.best_genome = float(f[i]), self._asked[i].copy()
        self._asked = None
        self.generation += 1
        self.evaluations += f.size


def make_optimizer(algorithm: str, layout, config: GAConfig, seed: int):
    """An RCGA, CMA-ES, ARS, OpenAI-ES or random search over the genome box of `layout` (a
    controller_node GenomeLayout)."""
    low, high = layout.bounds()
    il, ih = layout.init_bounds()
    if algorithm == "rcga":
        return RCGA(low, high, config, seed, il, ih)
    if algorithm == "random":
        return RandomSearch(low, high, config, seed, il, ih)
    if algorithm == "cmaes":
        return CMAES(low, high, config, seed, il, ih)
    if algorithm in EvosaxES.NAMES:
        return EvosaxES(algorithm, low, high, config, seed, il, ih)
    raise ValueError(
        f"algorithm must be 'rcga', 'cmaes', 'ars', 'openes' or 'random', got {algorithm!r}"
    )
