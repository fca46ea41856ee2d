"""`fluidfish soak`: many episodes through the three node processes, with their memory watched.

The three nodes run in a ROS domain of their own (discovery on this machine); the evolution
node runs `episodes` generations of `population` fish (one episode a generation). Every
process's resident memory (VmRSS) is sampled as the generations finish. Memory is judged
after a warm-up (the first `warmup` episodes: imports, DDS buffers, PyBullet's first world):
the growth from there to the end, per 100 episodes, must stay under `max_growth_mb`. After the
stop no process of the run may be left. Exit 0 when both hold, 1 otherwise.
"""

from __future__ import annotations

import os
import signal
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

__all__ = ["soak", "SoakResult", "rss_mb"]


def rss_mb(pid: int) -> float | None:
    """Resident memory of `pid`, MB (None once it has gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@dataclass
class SoakResult:
    episodes: int
    samples: dict  # process name -> [(episode, rss MB)]
    growth: dict  # process name -> MB per 100 episodes after the warm-up
    leaked: list  # processes still alive after the stop
    exit_code: int  # the evolution node's
    seconds: float

    def ok(self, max_growth_mb: float) -> bool:
        return (
            self.exit_code == 0
            and not self.leaked
            and all(g <= max_growth_mb for g in self.growth.values())
        )

    def report(self, max_growth_mb: float) -> str:
        lines = [
            f"soak: {self.episodes} episodes through the nodes in {self.seconds:.0f} s "
            f"(evolution node exit {self.exit_code})",
            f"{'process':<16}{'first MB':>10}{'warm MB':>10}{'last MB':>10}{'MB/100 ep':>11}",
        ]
        for name, s in self.samples.items():
            warm = s[min(len(s) - 1, 1)][1] if s else float("nan")
            lines.append(
                f"{name:<16}{s[0][1]:>10.1f}{warm:>10.1f}{s[-1][1]:>10.1f}{self.growth[name]:>11.2f}"
            )
        lines.append(
            f"bound: {max_growth_mb} MB per 100 episodes after the warm-up; "
            f"left after the stop: {', '.join(self.leaked) or 'none'}"
        )
        lines.append("soak: " + ("ok" if self.ok(max_growth_mb) else "FAILED"))
        return "\n".join(lines)


def soak(
    episodes: int = 300, steps: int = 300, population: int = 4, warmup: int = 30, progress=None
) -> SoakResult:
    """Run the soak (see the module docstring); progress(episode) after each sample."""
    from fluidfish.domain import claim_domain
    from fluidfish.process import NodeProcesses, node_command

    domain, lock = claim_domain(230, 20)  # held until this function returns
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    warmup = min(warmup, max(1, episodes // 3))
    samples: dict[str, list] = {"fluid_sim": [], "ann_controller": [], "evolution": []}
    start = time.monotonic()
    with tempfile.TemporaryDirectory() as tmp, NodeProcesses() as procs:
        out = Path(tmp) / "run"
        pids = {
            "fluid_sim": procs.start(
                "fluid_sim",
                node_command("fluid_sim_node"),
                env,
                stdout=open(os.devnull, "w"),
                stderr=open(Path(tmp) / "sim.log", "w"),
            ).pid,
            "ann_controller": procs.start(
                "ann_controller",
                node_command("controller_node"),
                env,
                stdout=open(os.devnull, "w"),
                stderr=open(Path(tmp) / "ctl.log", "w"),
            ).pid,
        }
        evo = procs.start(
            "evolution",
            node_command("evolution_node")
            + [
                "--ros-args",
                "-p",
                f"generations:={episodes}",
                "-p",
                f"population:={population}",
                "-p",
                f"steps:={steps}",
                "-p",
                f"out_dir:={out}",
            ],
            env,
            stdout=open(Path(tmp) / "evo.log", "w"),
            stderr=open(Path(tmp) / "evo.err", "w"),
        )
        pids["evolution"] = evo.pid
        marks = sorted({1, warmup, *range(warmup, episodes + 1, max(1, episodes // 10)), episodes})
        todo = list(marks)
        while evo.poll() is None and todo:
            try:
                done = len((out / "generations.csv").read_text().splitlines()) - 1
            except OSError:
                done = 0
            while todo and done >= todo[0]:
                for name, pid in pids.items():
                    mb = rss_mb(pid)
                    if mb is not None:
                        samples[name].append((done, mb))
                if progress is not None:
                    progress(done)
                todo.pop(0)
            time.sleep(0.05)
        code = evo.wait()
        if code != 0:
            sys.stderr.write((Path(tmp) / "evo.err").read_text()[-2000:])
        procs.stop()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(_alive(p) for p in pids.values()):
            time.sleep(0.05)
        leaked = [f"{name} (pid {pid})" for name, pid in pids.items() if _alive(pid)]
        for pid in pids.values():  # never leave them, whatever the verdict
            if _alive(pid):
                try:
                    os.killpg(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
    growth = {}
    for name, s in samples.items():
        warm = [mb for ep, mb in s if ep >= warmup]
        eps = [ep for ep, mb in s if ep >= warmup]
        growth[name] = (
            (warm[-1] - warm[0]) / max(1, eps[-1] - eps[0]) * 100
            if len(warm) >= 2
            else float("nan")
        )
    return SoakResult(episodes, samples, growth, leaked, code, time.monotonic() - start)
