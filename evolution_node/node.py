"""The `evolution` node: runs the RCGA (or CMA-ES) with episodes on one or more sim/controller
pairs.

Per generation: ask the optimiser, send each worker's slice of genomes to its controller
(`set_genomes`), run one lockstep episode on each simulator (`run_episode` action, in parallel),
collect the fitnesses, tell the optimiser, publish the statistics.

=======================  =====================================  ==================================
name                     type                                   what
=======================  =====================================  ==================================
generation_stats         msgs_spec/GenerationStats              every generation, in order
                                                                (reliable, transient local)
best_genome              msgs_spec/Genome                       best so far (transient local)
=======================  =====================================  ==================================

Before the first generation it sets the simulator settings a run owns on every simulator
(`EvolutionConfig.worker_parameters`: those declared with run=True in fluid_sim_node.config,
fluid, body, engine, limits and episode length, and the batch size) and the controllers'
`joints` and `target_limit_deg`, so the run is configured in one place. A failure that ends the
run (a
server missing at the start, a refused parameter or genome) is logged in one line and ends the
node with exit code 1; a finished run exits 0.

A worker is bound to the instance ids of its simulator and controller (drawn by each node at its
start, carried by every episode's step-0 feedback and result, SetGenomes' answer and each joint
command): a second node answering in a worker's namespace, whenever it joins, stops the run on
its first message, in one line that names it, with the finished generations saved.

Worker faults (evolution_node.workers.WorkerPool; the ROS side of a pair in worker/node.py,
what the run publishes and records in outputs/node.py): slice k of the population goes to
worker k (so 1, 2 or N workers give the same numbers); a worker that fails is dropped, its
slice goes to the next free worker, every slice is counted once and each fault in the
generation's `worker_faults`. A dropped worker whose nodes are back in the graph is
configured again and used from the next generation on. A re-run slice reuses its generation's
episode number, so that worker's clock goes back to the start of the generation's window once.
"""

from __future__ import annotations

import functools
import os
import sys
import threading
import time
from dataclasses import asdict

import numpy as np
import rclpy
from rcl_interfaces.msg import ParameterEvent
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from controller_node.genome import GenomeLayout
from fluid_sim_node.config import PHYSICS_VERSION
from fluidfish import timeline, trace
from fluidfish.node import declare_config, read_config, run_node

from .config import EvolutionConfig
from .loop import Evaluation, Generation, optimize
from .optim import make_optimizer
from .outputs.node import BEST_QOS, STATS_QOS, RunOutputs
from .recorder import BagError
from .results import ResultsError, ResultsWriter, generation_count
from .worker.node import ParameterWatch, WorkerClient
from .workers import GraphGuard, RunFailed, WorkerPool

__all__ = ["EvolutionNode", "main", "STATS_QOS", "BEST_QOS"]

#: s: the run thread's longest wait without looking whether the run was cut short.
WAIT_SLICE_S = 0.1
#: s the graph is looked at for another run before the first worker is touched, and between looks
GRAPH_LOOK_S, GRAPH_POLL_S = 1.5, 0.1
#: s the run thread is waited for at a signal or at destroy_node (it leaves within a wait slice)
JOIN_S = 5.0
#: s the graph is looked at again for another run when a worker is busy at the start
BUSY_LOOK_S = 5.0

#: s a worker's nodes may be missing from the graph before it counts as gone
ABSENT_GRACE = 3.0


class EvolutionNode(Node):
    """Orchestrates the run in a thread of its own; the executor serves the ROS traffic."""

    def __init__(self) -> None:
        super().__init__("evolution")
        trace.start("evolution")
        # Read-only: a run's settings are fixed once it starts (a change would silently not apply).
        declare_config(self, EvolutionConfig, read_only=True)
        self.config: EvolutionConfig = read_config(self, EvolutionConfig)
        self.layout = GenomeLayout(self.config.joints)
        self.exit_code = 0
        self.generations_done = 0
        self._finished = False  # the run ended, completed or failed
        self._window_ns = 0  # one episode window on the run's sim timeline (set in _configure)
        self._interrupted = False
        self._destroying = False
        self._group = ReentrantCallbackGroup()
        self.outputs = RunOutputs(self, self.config)
        self.guard = GraphGuard(os.environ.get("ROS_DOMAIN_ID", "0"))
        # Parameters of the workers' nodes changed by anyone but this run (from /parameter_events,
        # where every ROS node announces its parameter changes): the run stops at the generation.
        self.watch = ParameterWatch()
        shared = (self.config, self._group, self.guard, self.watch, self._wait, self._cut_short)
        self.workers = [WorkerClient(self, ns, *shared) for ns in self.config.worker_namespaces]
        self.pool = WorkerPool(
            self.workers,
            self.config.chunks(),
            self.config.episode_timeout,
            graph=self.get_node_names_and_namespaces,
            warn=lambda line: self.get_logger().warning(line),
            cut_short=self._cut_short,
            absent_grace=ABSENT_GRACE,
            wait_slice=WAIT_SLICE_S,
        )
        self.create_subscription(
            ParameterEvent,
            "/parameter_events",
            self.watch.on_event,
            QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE),
            callback_group=self._group,
        )
        self.results = None
        if self.config.out_dir:
            self.results = ResultsWriter(
                self.config.out_dir,
                self.config.joints,
                {"node": "evolution", "physics_version": PHYSICS_VERSION, **asdict(self.config)},
                resume=self.config.resume,
            )
        self.resume_at = len(self.results.saved) if self.results is not None else 0
        # Not a daemon: the interpreter's exit waits for it, so it is never frozen inside an rclpy
        # call at finalisation (that aborted the controller once: "terminate called without an
        # active exception"). Every wait in it is sliced and watches _cut_short(), so it ends
        # within about 0.1 s of a signal or of destroy_node.
        self._thread = threading.Thread(target=self._run_guarded, name="evolution")
        self._thread.start()

    # ------------------------------------------------------- waiting on futures from this thread
    def _wait(self, future, timeout: float, what: str):
        done = threading.Event()
        future.add_done_callback(lambda _: done.set())
        deadline = time.monotonic() + timeout
        while not done.wait(WAIT_SLICE_S):
            if self._cut_short():
                raise RunFailed(f"interrupted while waiting for {what}")
            if time.monotonic() > deadline:
                raise RunFailed(f"timeout after {timeout} s waiting for {what}")
        if future.exception() is not None:
            raise RunFailed(f"{what} failed: {future.exception()}")
        return future.result()

    # ------------------------------------------------------------ the run
    def on_interrupt(self, code: int) -> int:
        """Ctrl-C (code 130) or SIGTERM (143): the exit code, and a line if the run was cut short.

        The results folder and the bag already hold every finished generation (each is written
        atomically), so nothing more is written here. The run thread is stopped first (within a
        wait slice): a generation it was writing as the signal came is then counted in the line."""
        self._interrupted = True
        thread = getattr(self, "_thread", None)
        if thread is not None and thread is not threading.current_thread():
            thread.join(JOIN_S)
        if self._finished:
            return self.exit_code
        how_far = generation_count(self.generations_done, self.config.generations)
        print(
            f"evolution: interrupted {how_far}; the results and bag hold the finished generations",
            file=sys.stderr,
            flush=True,
        )
        return code

    def _cut_short(self) -> bool:
        """A signal ended the run (Ctrl-C seen by main, or SIGTERM that shut the context down),
        or the node is being destroyed."""
        return self._interrupted or self._destroying or not self.context.ok()

    def destroy_node(self) -> None:
        # The run thread leaves within a wait slice; its publishers and clients go after it.
        self._destroying = True
        thread = getattr(self, "_thread", None)
        if thread is not None and thread.is_alive() and thread is not threading.current_thread():
            thread.join(JOIN_S)
        super().destroy_node()

    def _run_guarded(self) -> None:
        try:
            self._run()
        except (RunFailed, BagError, ResultsError) as exc:
            self.exit_code = 1
            if not self._cut_short():
                self.get_logger().error(str(exc))
        except Exception as exc:  # noqa: BLE001 - a bug: said in one line, the traceback in the log
            self.exit_code = 1
            if not self._cut_short():
                self.get_logger().error(f"evolution crashed: {type(exc).__name__}: {exc}")
                import traceback

                traceback.print_exc()
        finally:
            self._finished = not self._cut_short()
            if self.results is not None:
                if self.exit_code and self.results.discard_if_empty():
                    self.get_logger().info(
                        f"no generation finished: {self.config.out_dir} removed (start again "
                        "with the same --out)"
                    )
                self.results.close()
            self.outputs.finish(bool(self.exit_code), self._cut_short)
            rclpy.try_shutdown(context=self.context)  # ends the executor: main() returns exit_code

    def _connect(self) -> None:
        """Wait for every worker pair's servers, then refuse a graph another run shares."""
        start = time.monotonic()
        for w in self.workers:
            w.wait_until_served(start, ABSENT_GRACE)
        self._refuse_shared_graph()

    def _refuse_shared_graph(self, seconds: float = GRAPH_LOOK_S) -> None:
        """Refuse to start where another run could interfere (GraphGuard)."""
        # Discovery of the rest of the graph takes a moment (longer on a loaded machine): look
        # for a while, for another evolution node by name or by a second publisher of this
        # namespace's statistics, before the run touches a worker (an early courtesy: a busy
        # worker at the start is looked into again, _configure).
        deadline = time.monotonic() + seconds
        names = self.get_node_names_and_namespaces()
        while not self._cut_short():
            names = self._refuse_another_run()
            if time.monotonic() > deadline:
                break
            time.sleep(GRAPH_POLL_S)
        self._refuse_shared_workers(names)

    def _refuse_another_run(self) -> list:
        """RunFailed if another evolution node shares the graph; the graph's names."""
        names = self.get_node_names_and_namespaces()
        stats_publishers = self.count_publishers(self.outputs.stats_pub.topic_name)
        self.guard.refuse_another_run(names, self.get_namespace(), stats_publishers)
        return names

    def _refuse_shared_workers(self, names=None) -> None:
        """RunFailed if a worker namespace holds a second simulator or controller."""
        names = self.get_node_names_and_namespaces() if names is None else names
        for w in self.workers:
            self.guard.refuse_shared_worker(names, w.ns)

    def _configure(self) -> None:
        c = self.config
        time_step = self.workers[0].get_parameters("sim")["time_step"]
        self._window_ns = timeline.window_ns(c.steps, time_step)
        for w, (a, b) in zip(self.workers, c.chunks()):
            try:
                w.configure(b - a)
            except RunFailed as exc:
                if "episode is running" not in str(exc):
                    raise
                # Before this run's first episode its simulator runs one: another run uses the
                # worker (or a killed run's last episode, which ends within its steps). Look
                # again, longer, for the other run (its node, its statistics' publisher), and
                # say which it is; else try once more after an episode's length.
                self._refuse_shared_graph(BUSY_LOOK_S)
                time.sleep(min(c.episode_timeout, self._window_ns / 1e9))
                try:
                    w.configure(b - a)
                except RunFailed as again:
                    raise RunFailed(
                        f"{again}; the simulator in {w.ns} runs episodes this run did not "
                        "start: another evolution node uses this worker (stop it, or use "
                        "another namespace or domain)"
                    ) from None
        self.outputs.window_ns = self._window_ns
        if c.bag:
            w = self.workers[0]
            sim_params, ctl_params = w.get_parameters("sim"), w.get_parameters("ctl")
            self.outputs.start_recording(sim_params, ctl_params, self.resume_at)

    def _revive(self, generation: int) -> None:
        """Dropped workers whose nodes are back: configure them again and use them."""
        dead = [k for k, state in enumerate(self.pool.states) if not state.alive]
        if not dead:
            return
        names = set(self.get_node_names_and_namespaces())
        for k in dead:
            w = self.workers[k]
            if self.pool.states[k].present(names) and w.serving():
                try:
                    w.configure(w.batch or 1)
                except RunFailed as exc:
                    self.get_logger().warning(
                        f"worker {w.ns} is back but refused its configuration: {exc}"
                    )
                    continue
                self.pool.revived(k)
                self.get_logger().info(
                    f"generation {generation}: worker {w.ns} is back and takes part again"
                )

    def _run(self) -> None:
        c = self.config
        self._connect()
        self._configure()
        self.outputs.wait_for_watchers(self._cut_short)
        opt = make_optimizer(c.algorithm, self.layout, c.ga_config(), c.seed)
        first = self.generations_done = self.resume_at
        self.get_logger().info(
            f"evolving: {c.algorithm}, population {c.population}, {c.generations} generations, "
            f"seed {c.seed}, rho = {c.fluid_density} kg/m^3, {c.joints} joints, "
            f"{len(self.workers)} worker(s)"
            + (f"; resumed after generation {first}" if c.resume else "")
        )
        observers = (
            [self.outputs.publish]
            + ([self.results] if self.results is not None else [])
            + [functools.partial(self._progress, first, time.monotonic())]
        )
        # Resume: the loop replays the saved evaluations into the new optimiser (loop.replay);
        # the results and the bag keep those generations.
        outcome = optimize(
            opt,
            self._evaluate,
            c.generations,
            observers,
            self.results.saved if self.results is not None else (),
        )
        self.get_logger().info(
            f"done: best fitness {outcome.best_fitness:.6g} after {opt.evaluations} evaluations"
        )

    def _evaluate(self, genomes: np.ndarray, gen: int) -> Evaluation:
        """The run loop's evaluator: one generation on the worker pool (workers.WorkerPool),
        dropped workers that are back taking part again; discarded if another client changed
        the workers' parameters meanwhile."""
        self._revive(gen)
        # The start's look at the graph again around the first generation: discovery under
        # load takes seconds. Not later: a killed worker's nodes linger in the graph for a while
        # after its restarted ones join, which is no second pair (the worker pool's faults).
        first = gen == self.resume_at
        if first:  # the graph has had the configuration's time to be discovered
            self._refuse_another_run()
            self._refuse_shared_workers()
        ev = self.pool.evaluate(genomes, gen)
        if first:
            self._refuse_shared_workers()
        if self.watch.foreign:
            raise RunFailed(
                f"generation {gen} discarded and the run stopped: {self.watch.foreign[0]} by "
                f"another client during the run (a run's fluid, body and controller are "
                f"fixed); the results hold generations 0..{gen - 1}. Undo the change and "
                "continue with resume"
            )
        if ev.diverged.any():
            self.get_logger().warning(
                f"generation {gen}: {int(ev.diverged.sum())} fish diverged (genomes "
                f"{np.flatnonzero(ev.diverged).tolist()}); scored worst, the run goes on"
            )
        return ev

    def _progress(self, first: int, start: float, g: Generation) -> None:
        """The run loop's progress observer: the log line of each finished generation."""
        gen, c = g.record.generation, self.config
        self.generations_done = gen + 1
        per_gen = (time.monotonic() - start) / (gen + 1 - first)
        left = per_gen * (c.generations - gen - 1)
        f = g.evaluation.fitness
        self.get_logger().info(
            f"generation {gen} ({gen + 1} of {c.generations}): best {np.nanmax(f):.6g}  mean "
            f"{np.nanmean(f):.6g}  "
            f"best so far {g.best_fitness:.6g}  ({per_gen:.2f} s/gen, {left:.0f} s left)"
        )


def main(args=None) -> int:
    """`ros2 run evolution_node evolution_node`."""
    return run_node(
        EvolutionNode, args, threads=2, interrupted_while_starting=_interrupted_while_starting
    )


def _interrupted_while_starting(code: int) -> int:
    print(
        "evolution: interrupted while starting, before its first generation; nothing was run "
        "or written",
        file=sys.stderr,
        flush=True,
    )
    return code


if __name__ == "__main__":
    raise SystemExit(main())
