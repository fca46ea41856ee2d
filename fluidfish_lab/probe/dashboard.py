"""`fluidfish watch`'s screen, without ROS: a running evolution's generations as a terminal
dashboard (rich), or as one plain line a generation where stdout is not a terminal.

The evolution's settings come from its node's parameters (`Run`), the rows from its
`generation_stats` (each a `Row`); the arrival times give the seconds a generation and the
time left.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

__all__ = ["Run", "Row", "Dashboard", "sparkline", "plain_line"]

_BARS = "▁▂▃▄▅▆▇█"


def sparkline(values, width: int = 60) -> str:
    """The values (the last `width`) as a row of block characters, lowest to highest."""
    v = [x for x in values if x is not None and math.isfinite(x)][-width:]
    if not v:
        return ""
    lo, hi = min(v), max(v)
    if hi == lo:
        return _BARS[0] * len(v)
    return "".join(_BARS[min(7, int((x - lo) / (hi - lo) * 8))] for x in v)


@dataclass(frozen=True)
class Run:
    """The evolution node's settings that the screen shows (its parameters)."""

    node: str
    algorithm: str = "?"
    seed: int | str = "?"
    population: int = 0
    generations: int = 0
    fluid_density: float = math.nan
    joints: int = 0
    engine: str = "?"
    workers: tuple = ()

    def title(self) -> str:
        return (
            f"Fluid Fish evolution {self.node}: {self.algorithm}, seed {self.seed}, "
            f"{self.population} x {self.generations} generations, fluid {self.fluid_density:g} "
            f"kg/m^3, {self.joints} joints, engine {self.engine}"
        )


@dataclass(frozen=True)
class Row:
    generation: int
    evaluations: int
    best: float
    mean: float
    worst: float
    best_distance: float
    best_so_far: float
    diverged: int
    worker_faults: int
    arrived: float = 0.0  # time.monotonic() when it arrived

    @classmethod
    def of(cls, msg, arrived: float | None = None) -> "Row":
        return cls(
            int(msg.generation),
            int(msg.evaluations),
            float(msg.best_fitness),
            float(msg.mean_fitness),
            float(msg.worst_fitness),
            float(msg.best_distance),
            float(msg.best_fitness_so_far),
            int(msg.diverged),
            int(msg.worker_faults),
            time.monotonic() if arrived is None else arrived,
        )


def plain_line(run: Run, r: Row) -> str:
    """One generation as a line (numbered as the CSV and the topic: from 0)."""
    of = f" ({r.generation + 1} of {run.generations})" if run.generations else ""
    return (
        f"generation {r.generation}{of}: best {r.best:.6f}  mean {r.mean:.6f}  best so far "
        f"{r.best_so_far:.6f}  best distance {r.best_distance:.4f} m"
        + (f"  diverged {r.diverged}" if r.diverged else "")
        + (f"  worker faults {r.worker_faults}" if r.worker_faults else "")
    )


@dataclass
class Dashboard:
    run: Run
    rows: list[Row] = field(default_factory=list)
    state: str = "running"

    def add(self, row: Row) -> None:
        if not self.rows or row.generation > self.rows[-1].generation:
            self.rows.append(row)

    def seconds_per_generation(self) -> float | None:
        """Over the generations that arrived live (a late joiner's history arrives at once)."""
        first = self.rows[0].arrived if self.rows else 0.0
        live = [r for r in self.rows if r.arrived > first + 0.2][-20:]
        if len(live) < 2 or live[-1].arrived - live[0].arrived < 1e-3:
            return None
        return (live[-1].arrived - live[0].arrived) / (live[-1].generation - live[0].generation)

    def time_left(self) -> str:
        per = self.seconds_per_generation()
        if per is None or not self.rows or not self.run.generations:
            return "?"
        s = max(0.0, (self.run.generations - 1 - self.rows[-1].generation) * per)
        return f"{int(s // 60)} min {int(s % 60)} s" if s >= 60 else f"{s:.0f} s"

    def renderable(self):
        """The rich renderable of the screen."""
        from rich.console import Group
        from rich.table import Table
        from rich.text import Text

        last = self.rows[-1] if self.rows else None
        per = self.seconds_per_generation()
        head = [Text(self.run.title(), style="bold")]
        if last is None:
            head.append(Text("waiting for the first generation ..."))
        else:
            head.append(
                Text(
                    f"generation {last.generation} ({last.generation + 1} of "
                    f"{self.run.generations})  evaluations {last.evaluations}  "
                    + (f"{per:.2f} s/gen  " if per else "")
                    + f"time left {self.time_left()}  [{self.state}]"
                )
            )
            head.append(
                Text(f"best so far {last.best_so_far:.6f}  ")
                + Text(sparkline([r.best_so_far for r in self.rows]), style="green")
            )
        table = Table(show_header=True, header_style="bold", box=None)
        for col in ("gen", "best", "mean", "worst", "best distance [m]", "diverged", "faults"):
            table.add_column(col, justify="right")
        for r in self.rows[-10:]:
            table.add_row(
                str(r.generation),
                f"{r.best:.6f}",
                f"{r.mean:.6f}",
                f"{r.worst:.6f}",
                f"{r.best_distance:.4f}",
                str(r.diverged),
                str(r.worker_faults),
            )
        faults = sum(r.worker_faults for r in self.rows)
        workers = ", ".join(self.run.workers) if self.run.workers else "the pair in its namespace"
        tail = Text(f"workers: {workers}; episodes re-run after a worker fault: {faults}")
        return Group(*head, table, tail)
