"""Parameters of the `evolution` node (mirrored 1:1 to its ROS parameters): the run declared once.

The run's settings are composed of the cores' declarations, not listed again: the optimiser's
(`GAConfig`), the simulator's settings a run owns (`fluid_sim_node.config.RUN_NODE_FIELDS`,
declared there with run=True: fluid, body, engine, limits, episode length) and the node's own
(algorithm, seed, workers, recording, results). The ROS parameters, `fluidfish evolve`'s flags,
the parameters set on every worker, the run's metadata and the resume check all come from these
fields.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, make_dataclass

from fluid_sim_node.config import RUN_FIELDS, RUN_NODE_FIELDS, SimConfig, SimNodeConfig
from fluidfish.params import ConfigError, check_fields, copied_fields, param_field, run_fields

from .optim import GAConfig

__all__ = ["EvolutionConfig", "ALGORITHMS", "RUN_SETTINGS"]

ALGORITHMS = ("rcga", "cmaes", "ars", "openes", "random")

#: The simulator's settings as the run's own fields (set on every simulator it drives).
_RunPhysics = make_dataclass(
    "RunPhysics",
    copied_fields(SimNodeConfig, RUN_NODE_FIELDS, "; the run sets it on every simulator"),
    frozen=True,
)


@dataclass(frozen=True)
class EvolutionConfig(_RunPhysics, GAConfig):
    """The paper's GA settings, the run's seed, the body and fluid it passes on, the workers."""

    algorithm: str = param_field(
        "rcga",
        "optimiser: rcga (the paper's), or a baseline: cmaes, ars, openes (evosax), random "
        "(random search from the RCGA's initial distribution: the control of claim 4)",
        choices=ALGORITHMS,
        run=True,
    )
    seed: int = param_field(1, "seed of the run's random generator", (0, 2**31 - 1), run=True)
    workers: tuple = param_field(
        (),
        "namespaces of the sim/controller pairs, a string array: [/w0, /w1] "
        "(empty = the pair in this node's own namespace)",
    )
    episode_timeout: float = param_field(120.0, "s to wait for one episode's result", (0.1, 1e6))
    server_wait: float = param_field(
        30.0, "s to wait for the simulator and controller to appear", (0.1, 1e6)
    )
    wait_for_watchers: int = param_field(
        0,
        "before the first generation, wait (up to server_wait) for this many "
        "generation_stats subscribers, e.g. a recorder",
        (0, 1000),
    )
    bag: str = param_field("", "rosbag2 bag to record the run into ('' = none); must not exist")
    bag_storage: str = param_field(
        "mcap", "bag storage: mcap (the Jazzy default) or sqlite3", choices=("mcap", "sqlite3")
    )
    record_every: int = param_field(
        1, "record the best individual's episode streams every k-th generation", (1, 10**7)
    )
    record_all: bool = param_field(
        False, "record every individual's episode streams (x population in size)"
    )
    watch_rate: float = param_field(
        0.0,
        "pace the live recorded streams (best/*) at this x sim speed for people "
        "watching (1 = as fast as the fish swims; the newest episode plays whole, "
        "older waiting ones are skipped); 0 = each generation's episode in one burst. "
        "The bag is not affected",
        (0.0, 1000.0),
    )
    out_dir: str = param_field(
        "",
        "folder for generations.csv, best_genome.json, config.json ('' = none); "
        "must not exist or be empty",
    )
    resume: bool = param_field(
        False,
        "continue the interrupted run in out_dir (and its bag) after its last "
        "finished generation; its other settings must be the same",
    )

    def __post_init__(self) -> None:
        if isinstance(self.workers, list):  # as ROS hands a string array over
            object.__setattr__(self, "workers", tuple(self.workers))
        check_fields(self)
        self._check_workers()
        if len(self.worker_namespaces) > self.population:
            raise ConfigError(
                f"{len(self.worker_namespaces)} workers for a population of {self.population}"
            )
        if self.resume and not self.out_dir:
            raise ConfigError("resume needs out_dir: the results folder of the run to continue")
        if self.watch_rate > 0 and not self.bag:
            raise ConfigError(
                "watch_rate paces the recorded episode streams (best/*), which a run without a "
                "bag does not make: set bag too"
            )
        self.ga_config()  # validates the GA fields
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
            if not parts or not all(
                p and (p[0].isalpha() or p[0] == "_") and p.replace("_", "a").isalnum()
                for p in parts
            ):
                raise ConfigError(
                    f"workers: {w!r} is not a namespace (letters, digits and _, each part "
                    "starting with a letter or _, e.g. /w0)"
                )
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
        values = {name: getattr(self, name) for name in RUN_FIELDS}
        return SimConfig(
            **values | {"body_density": self.body_density or None},
            batch_size=batch_size or self.population,
        )

    def worker_parameters(self, batch_size: int) -> dict:
        """What the run sets on a `fluid_sim` node that evaluates `batch_size` of its genomes."""
        return {
            **{name: getattr(self, name) for name in RUN_NODE_FIELDS},
            "batch_size": batch_size,
        }

    def chunks(self) -> list[tuple[int, int]]:
        """[start, stop) of the population slice each worker evaluates."""
        k = len(self.worker_namespaces)
        edges = [round(i * self.population / k) for i in range(k + 1)]
        return list(zip(edges[:-1], edges[1:]))


#: The settings that make a run what it is (each declared with run=True): the flags of
#: `fluidfish evolve`, and what an experiment trial through the nodes passes on.
RUN_SETTINGS = run_fields(EvolutionConfig)
