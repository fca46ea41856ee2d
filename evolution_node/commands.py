"""Subcommands of `fluidfish` beyond `episode`: `evolve` (the three nodes) and `bench`."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

__all__ = ["register", "NodeProcesses", "node_command"]

NODES = (("fluid_sim_node", "fluid_sim_node"), ("controller_node", "controller_node"),
         ("evolution_node", "evolution_node"))


def node_command(executable: str) -> list[str]:
    """The command starting a node: the console script next to this interpreter."""
    return [str(Path(sys.prefix) / "bin" / executable)]


class NodeProcesses:
    """Processes started together and stopped together (SIGINT, then SIGTERM, then SIGKILL)."""

    def __init__(self) -> None:
        self.procs: list[tuple[str, subprocess.Popen]] = []

    def start(self, name: str, argv: list[str], env: dict | None = None, **kw) -> subprocess.Popen:
        proc = subprocess.Popen(argv, env=env, start_new_session=True, **kw)
        self.procs.append((name, proc))
        return proc

    def stop(self, grace: float = 5.0) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            alive = [p for _, p in self.procs if p.poll() is None]
            if not alive:
                return
            for p in alive:
                try:
                    os.killpg(p.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + grace
            while time.monotonic() < deadline and any(p.poll() is None for p in alive):
                time.sleep(0.05)

    def __enter__(self) -> "NodeProcesses":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def cmd_evolve(args) -> int:
    """Start fluid_sim, ann_controller and evolution as three processes; wait for the run."""
    from evolution_node.cli import UserError

    if args.params_file is not None and not Path(args.params_file).is_file():
        raise UserError(f"--params-file {args.params_file} does not exist")
    out = Path(args.out) if args.out else Path("runs") / datetime.now(timezone.utc).strftime("evolve-%Y%m%dT%H%M%SZ")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UserError(f"--out {out} already exists and is not empty; choose another folder "
                        "(earlier results are never overwritten)")
    evo = ["-p", f"generations:={args.generations}", "-p", f"population:={args.population}",
           "-p", f"seed:={args.seed}", "-p", f"fluid_density:={float(args.fluid_density)}",
           "-p", f"joints:={args.joints}", "-p", f"algorithm:={args.algorithm}",
           "-p", f"drag_model:={args.drag_model}", "-p", f"steps:={args.steps}",
           "-p", f"out_dir:={out.resolve()}"]
    common = ["--params-file", str(Path(args.params_file).resolve())] if args.params_file else []
    env = dict(os.environ)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    print(f"fluidfish evolve: {args.algorithm}, {args.generations} generations x {args.population}, "
          f"seed {args.seed}, rho = {args.fluid_density} kg/m^3, {args.joints} joints; results in {out}",
          flush=True)
    with NodeProcesses() as procs:
        sim = procs.start("fluid_sim", node_command("fluid_sim_node") + ["--ros-args"] + common, env)
        ctl = procs.start("ann_controller", node_command("controller_node") + ["--ros-args"] + common, env)
        evo_p = procs.start("evolution", node_command("evolution_node") + ["--ros-args"] + common + evo, env)
        try:
            while True:
                rc = evo_p.poll()
                if rc is not None:
                    break
                for name, p in (("fluid_sim", sim), ("ann_controller", ctl)):
                    if p.poll() is not None:
                        procs.stop()
                        print(f"fluidfish evolve: error: {name} exited with code {p.returncode}; run stopped",
                              file=sys.stderr)
                        return 1
                time.sleep(0.1)
        except KeyboardInterrupt:
            procs.stop()
            print("fluidfish evolve: interrupted; every node stopped. Finished generations are in "
                  f"{out}", file=sys.stderr)
            return 130
    if rc != 0:
        print(f"fluidfish evolve: error: the evolution node failed (exit code {rc}); see its log above",
              file=sys.stderr)
        return 1
    print(f"fluidfish evolve: done. Results: {out}/generations.csv (one row per generation), "
          f"{out}/best_genome.json. Watch the best swim: "
          f"fluidfish episode --genome {out}/best_genome.json --out best.csv", flush=True)
    return 0


def cmd_bench(args) -> int:
    from evolution_node import bench
    return bench.main(args.quick)


def register(sub, positive_int, positive_float) -> None:
    """Add this module's subcommands to the `fluidfish` subparsers."""
    ev = sub.add_parser("evolve", help="run the three ROS 2 nodes together and evolve a fish")
    ev.add_argument("--generations", type=positive_int, default=250, help="default 250 (paper)")
    ev.add_argument("--population", type=positive_int, default=30, help="default 30 (paper)")
    ev.add_argument("--seed", type=int, default=1)
    ev.add_argument("--fluid-density", type=positive_float, default=998.2, help="kg/m^3 (default water)")
    ev.add_argument("--joints", type=positive_int, default=2)
    ev.add_argument("--algorithm", choices=["rcga", "cmaes"], default="rcga")
    ev.add_argument("--drag-model", choices=["paper", "faces"], default="paper")
    ev.add_argument("--steps", type=positive_int, default=300, help="steps of 1/60 s per episode")
    ev.add_argument("--out", default=None, help="results folder (default runs/evolve-<UTC time>)")
    ev.add_argument("--params-file", default=None, help="ROS 2 YAML parameters for the nodes (the rest)")
    ev.set_defaults(func=cmd_evolve)

    be = sub.add_parser("bench", help="benchmarks: ratios measured side by side in one run")
    be.add_argument("--quick", action="store_true", help="fewer repetitions")
    be.set_defaults(func=cmd_bench)
