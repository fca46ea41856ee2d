"""Parameters of the `evolution` node (mirrored 1:1 to its ROS parameters)."""
from __future__ import annotations

from dataclasses import dataclass, fields

from fluid_sim_node.config import DRAG_MODELS, ENGINES, WATER_DENSITY, SimConfig
from fluidfish.params import ConfigError, check_fields, param_field

from .optim import GAConfig

__all__ = ["EvolutionConfig", "ALGORITHMS"]

ALGORITHMS = ("rcga", "cmaes")


@dataclass(frozen=True)
class EvolutionConfig:
    """The paper's GA settings, the run's seed, the body and fluid it passes on, the workers."""

    algorithm: str = param_field("rcga", "optimiser: rcga (the paper's) or cmaes (baseline)", choices=ALGORITHMS)
    population: int = param_field(30, "genomes per generation (paper 30)", (2, 100000))
    generations: int = param_field(250, "generations (paper 250)", (1, 10 ** 7))
    crossover_prob: float = param_field(0.05, "RCGA crossover probability per pair (paper 0.05)", (0.0, 1.0))
    mutation_prob: float = param_field(0.85, "RCGA mutation probability per child (paper 0.85)", (0.0, 1.0))
    elite: int = param_field(2, "RCGA individuals copied unchanged", (0, 100000))
    tournament_size: int = param_field(3, "RCGA tournament size", (1, 1000))
    blx_alpha: float = param_field(0.5, "RCGA BLX-alpha crossover spread", (0.0, 10.0))
    gene_mutation_rate: float = param_field(0.2, "RCGA per-gene mutation rate in a mutated child", (0.0, 1.0))
    mutation_sigma: float = param_field(0.1, "RCGA Gaussian mutation sigma, fraction of the gene range", (0.0, 10.0))
    cma_sigma0: float = param_field(0.3, "CMA-ES initial sigma, fraction of the initial range", (0.0, 10.0))
    seed: int = param_field(1, "seed of the run's random generator", (0, 2 ** 31 - 1))
    steps: int = param_field(300, "steps of 1/60 s per episode (paper 300)", (1, 10 ** 7))
    fluid_density: float = param_field(WATER_DENSITY, "fluid density passed on to the simulator, kg/m^3", (1e-6, 1e5))
    body_density: float = param_field(0.0, "body density passed on, kg/m^3 (0 = the fluid's)", (0.0, 1e5))
    joints: int = param_field(2, "hinge actuators passed on to the simulator and the controller", (1, 20))
    drag_model: str = param_field(SimConfig.drag_model, "drag model passed on to the simulator", choices=DRAG_MODELS)
    substeps: int = param_field(SimConfig.substeps, "engine steps per control step, passed on to the simulator", (1, 64))
    engine: str = param_field(SimConfig.engine, "physics engine passed on to the simulator: pybullet or mujoco",
                              choices=ENGINES)
    max_torque: float = param_field(SimConfig.max_torque, "joint torque limit passed on to the simulator, N m", (0.0, 1e4))
    target_limit_deg: float = param_field(SimConfig.target_limit_deg, "joint target limit, deg, passed on to the "
                                          "simulator (its clip) and the controller (its output scale)", (1e-3, 90.0))
    workers: tuple = param_field((), "namespaces of the sim/controller pairs, a string array: [/w0, /w1] "
                                 "(empty = the pair in this node's own namespace)")
    episode_timeout: float = param_field(120.0, "s to wait for one episode's result", (0.1, 1e6))
    server_wait: float = param_field(30.0, "s to wait for the simulator and controller to appear", (0.1, 1e6))
    wait_for_watchers: int = param_field(0, "before the first generation, wait (up to server_wait) for this many "
                                "generation_stats subscribers, e.g. a recorder", (0, 1000))
    bag: str = param_field("", "rosbag2 bag to record the run into ('' = none); must not exist")
    bag_storage: str = param_field("mcap", "bag storage: mcap (the Jazzy default) or sqlite3", choices=("mcap", "sqlite3"))
    record_every: int = param_field(1, "record the best individual's episode streams every k-th generation", (1, 10 ** 7))
    record_all: bool = param_field(False, "record every individual's episode streams (x population in size)")
    watch_rate: float = param_field(0.0, "pace the live recorded streams (best/*) at this x sim speed for people "
                                    "watching (1 = as fast as the fish swims; the newest episode plays whole, "
                                    "older waiting ones are skipped); 0 = each generation's episode in one burst. "
                                    "The bag is not affected", (0.0, 1000.0))
    out_dir: str = param_field("", "folder for generations.csv, best_genome.json, config.json ('' = none); "
                      "must not exist or be empty")
    resume: bool = param_field(False, "continue the interrupted run in out_dir (and its bag) after its last "
                      "finished generation; its other settings must be the same")

    def __post_init__(self) -> None:
        if isinstance(self.workers, list):           # as ROS hands a string array over
            object.__setattr__(self, "workers", tuple(self.workers))
        check_fields(self)
        self._check_workers()
        if self.algorithm not in ALGORITHMS:
            raise ConfigError(f"algorithm must be one of {', '.join(ALGORITHMS)}, got {self.algorithm!r}")
        if self.drag_model not in DRAG_MODELS:
            raise ConfigError(f"drag_model must be one of {', '.join(DRAG_MODELS)}, got {self.drag_model!r}")
        if self.bag_storage not in ("mcap", "sqlite3"):
            raise ConfigError(f"bag_storage must be mcap or sqlite3, got {self.bag_storage!r}")
        if len(self.worker_namespaces) > self.population:
            raise ConfigError(f"{len(self.worker_namespaces)} workers for a population of {self.population}")
        if self.resume and not self.out_dir:
            raise ConfigError("resume needs out_dir: the results folder of the run to continue")
        if self.watch_rate > 0 and not self.bag:
            raise ConfigError("watch_rate paces the recorded episode streams (best/*), which a run without a "
                              "bag does not make: set bag too")
        self.ga_config()   # validates the GA fields
        # Validates the fluid and body fields, and the largest world a worker builds (its slice).
        self.sim_config(batch_size=max(b - a for a, b in self.chunks()))

    @classmethod
    def from_params(cls, values: dict) -> "EvolutionConfig":
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in values.items() if k in known})

    def _check_workers(self) -> None:
        seen = set()
        for w in self.workers:
            name = w.strip("/") if isinstance(w, str) else None
            parts = name.split("/") if name else []
            if not parts or not all(p and (p[0].isalpha() or p[0] == "_") and p.replace("_", "a").isalnum()
                                    for p in parts):
                raise ConfigError(f"workers: {w!r} is not a namespace (letters, digits and _, each part "
                                  "starting with a letter or _, e.g. /w0)")
            if "/" + name in seen:
                raise ConfigError(f"workers: {w!r} is given twice (each pair is one worker)")
            seen.add("/" + name)

    @property
    def worker_namespaces(self) -> list[str]:
        """The workers' namespaces, as "/w0" ('' = relative names: this node's namespace)."""
        return ["/" + w.strip("/") for w in self.workers] or [""]

    def ga_config(self) -> GAConfig:
        return GAConfig(**{f.name: getattr(self, f.name) for f in fields(GAConfig)})

    def sim_config(self, batch_size: int | None = None) -> SimConfig:
        """The simulator settings this run passes on (batch = whole population unless given)."""
        return SimConfig(fluid_density=self.fluid_density, body_density=self.body_density or None,
                         joints=self.joints, drag_model=self.drag_model, substeps=self.substeps, engine=self.engine,
                         max_torque=self.max_torque, target_limit_deg=self.target_limit_deg,
                         batch_size=batch_size or self.population)

    def chunks(self) -> list[tuple[int, int]]:
        """[start, stop) of the population slice each worker evaluates."""
        k = len(self.worker_namespaces)
        edges = [round(i * self.population / k) for i in range(k + 1)]
        return list(zip(edges[:-1], edges[1:]))
