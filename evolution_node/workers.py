"""The evolution node's worker pool and graph guard, without ROS: how one generation's
population is spread over the sim/controller pairs and survives their faults.

Slice k of the population goes to worker k (so 1, 2 or N workers give the same numbers). A
worker whose episode fails, whose nodes leave the graph for `absent_grace` s, or which gives no
result within `episode_timeout` is dropped; its slice goes to the next free worker (its own
slice first, then one whose worker was dropped; a busy worker keeps its own). Every slice is
evaluated exactly once; each drop is said in one line and counted in the generation's
`worker_faults`. With no worker left the run fails.

The node supplies what is ROS (`WorkerLink`: start an episode, read its result, say whether the
pair is in the graph); `GraphGuard` holds the rules about who else may be in the graph.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from .loop import Evaluation

__all__ = [
    "RunFailed",
    "WorkerFault",
    "SharedWorker",
    "Slice",
    "EpisodeResult",
    "WorkerLink",
    "WorkerState",
    "WorkerPool",
    "GraphGuard",
    "SIM_NODE",
    "CONTROLLER_NODE",
]

#: The node names a worker pair answers under, in its namespace.
SIM_NODE, CONTROLLER_NODE = "fluid_sim", "ann_controller"


class RunFailed(RuntimeError):
    """The run cannot go on; the message is the one line the user sees."""


class SharedWorker(RunFailed):
    """A second simulator or controller answers in a worker's namespace (by its instance id in
    the lockstep's messages): the run stops, its finished generations saved."""


class WorkerFault(RuntimeError):
    """One worker failed an episode; its slice goes to another worker."""


@dataclass(frozen=True)
class Slice:
    """Genomes [start, stop) of the population; `owner` is the worker it belongs to."""

    owner: int
    start: int
    stop: int

    @property
    def size(self) -> int:
        return self.stop - self.start


@dataclass(frozen=True)
class EpisodeResult:
    """What one worker's episode gave for its slice, in slice order."""

    fitness: np.ndarray
    distance: np.ndarray
    diverged: np.ndarray | None = None  # None: the simulator did not say


class WorkerLink(Protocol):
    """The ROS side of one worker pair (the node implements it)."""

    ns: str

    def start(self, genomes: np.ndarray, generation: int):
        """Send the genomes and the episode goal; a future of its result (WorkerFault: refused)."""

    def result(self, future, size: int) -> EpisodeResult:
        """The finished future's result for a slice of `size` (WorkerFault if it failed)."""


@dataclass
class WorkerState:
    """What the pool knows of one worker."""

    ns: str
    alive: bool = True
    absent_since: float | None = None  # monotonic time the pair was first missed from the graph

    def present(self, names: set) -> bool:
        """Both nodes of the pair are in the graph (`names`: (name, namespace) pairs)."""
        return (SIM_NODE, self.ns) in names and (CONTROLLER_NODE, self.ns) in names

    def gone(self, names: set, now: float, grace: float) -> bool:
        """Missing from the graph for `grace` s in a row (a graph that is still being discovered,
        e.g. right after a start, can miss a live node for a moment)."""
        if self.present(names):
            self.absent_since = None
            return False
        if self.absent_since is None:
            self.absent_since = now
        return now - self.absent_since > grace


@dataclass
class _Running:
    """A slice out on a worker."""

    slice: Slice
    future: object  # the link's result future (done(), add_done_callback())
    deadline: float  # monotonic


class WorkerPool:
    """Evaluates a generation on the workers (see the module docstring)."""

    def __init__(
        self,
        links: list[WorkerLink],
        chunks: list[tuple[int, int]],
        episode_timeout: float,
        graph: Callable[[], set],
        warn: Callable[[str], None],
        cut_short: Callable[[], bool],
        absent_grace: float = 3.0,
        wait_slice: float = 0.1,
    ) -> None:
        if len(links) != len(chunks):
            raise ValueError(f"{len(links)} workers for {len(chunks)} slices")
        self.links, self.chunks = links, chunks
        self.states = [WorkerState(link.ns) for link in links]
        self.episode_timeout, self.absent_grace, self.wait_slice = (
            episode_timeout,
            absent_grace,
            wait_slice,
        )
        self._graph, self._warn, self._cut_short = graph, warn, cut_short

    def alive(self) -> list[WorkerState]:
        return [s for s in self.states if s.alive]

    def evaluate(self, genomes: np.ndarray, generation: int) -> Evaluation:
        """Every slice of `genomes` evaluated exactly once; the population's evaluation with the
        generation's worker faults."""
        P = len(genomes)
        got = (np.full(P, np.nan), np.full(P, np.nan), np.zeros(P, dtype=bool))
        todo = deque(Slice(k, a, b) for k, (a, b) in enumerate(self.chunks))
        running: dict[int, _Running] = {}  # worker index -> its slice out
        faults = 0
        names, seen_at = set(), -1.0
        # Woken by a finished episode (each result future sets it), else every 0.25 s for the
        # graph, the deadlines and a signal: no polling while the episodes run (a 5 ms poll
        # cost the node 6 % of a core that the simulator and the controller share).
        wake = threading.Event()
        while todo or running:
            if self._cut_short():
                raise RunFailed(f"generation {generation} interrupted")
            if time.monotonic() - seen_at > 0.25:  # the graph query is not free
                names, seen_at = set(self._graph()), time.monotonic()
            faults += self._hand_out(todo, running, genomes, generation, wake)
            if not self.alive():
                raise RunFailed(
                    f"generation {generation}: every worker failed (see the warnings above); "
                    "start the sim/controller pairs again and rerun with --resume"
                )
            wake.wait(self.wait_slice if todo else 0.25)
            wake.clear()
            faults += self._collect(todo, running, names, generation, got)
        return Evaluation.of(*got, faults)

    def _hand_out(self, todo, running, genomes, generation: int, wake) -> int:
        """Give each free, alive worker a slice (its own first, else a dropped worker's); the
        faults of workers that could not start one."""
        faults = 0
        for k, state in enumerate(self.states):
            if not todo or k in running or not state.alive:
                continue
            item = next((s for s in todo if s.owner == k), None) or next(
                (s for s in todo if not self.states[s.owner].alive), None
            )
            if item is None:
                continue
            todo.remove(item)
            try:
                fut = self.links[k].start(genomes[item.start : item.stop], generation)
            except WorkerFault as exc:
                faults += self._drop(k, generation, str(exc), item.size)
                todo.appendleft(item)
                continue
            fut.add_done_callback(lambda _f: wake.set())
            running[k] = _Running(item, fut, time.monotonic() + self.episode_timeout)
        return faults

    def _collect(self, todo, running, names, generation: int, got) -> int:
        """Take every finished slice's results into `got` (fitness, distance, diverged); drop
        the workers whose slice failed, left the graph or ran past the deadline, their slices
        back in `todo`; the faults."""
        fitness, distance, diverged = got
        faults = 0
        for k, out in list(running.items()):
            reason, s = None, out.slice
            if out.future.done():
                try:
                    res = self.links[k].result(out.future, s.size)
                except WorkerFault as exc:
                    reason = str(exc)
                else:
                    fitness[s.start : s.stop], distance[s.start : s.stop] = (
                        res.fitness,
                        res.distance,
                    )
                    if res.diverged is not None:
                        diverged[s.start : s.stop] = res.diverged
                    del running[k]
                    continue
            elif self.states[k].gone(names, time.monotonic(), self.absent_grace):
                reason = (
                    f"its {SIM_NODE} or {CONTROLLER_NODE} left the graph "
                    f"({self.absent_grace:.0f} s)"
                )
            elif time.monotonic() > out.deadline:
                reason = f"no episode result within episode_timeout = {self.episode_timeout} s"
            if reason is not None:
                del running[k]
                faults += self._drop(k, generation, reason, s.size)
                todo.appendleft(s)
        return faults

    def _drop(self, k: int, generation: int, reason: str, count: int) -> int:
        """Mark worker k failed; say it; 1 (the fault counted in the generation's statistics)."""
        self.states[k].alive = False
        others = ", ".join(s.ns for s in self.alive()) or "no worker"
        self._warn(
            f"generation {generation}: worker {self.states[k].ns} dropped ({reason}); "
            f"its {count} genomes go to {others}"
        )
        return 1

    def revived(self, k: int) -> None:
        """Worker k is back (configured again by the node): it takes part again."""
        self.states[k].alive, self.states[k].absent_since = True, None


class GraphGuard:
    """Who else may be in the graph of a run: refusals in one line (RunFailed)."""

    def __init__(self, domain: str) -> None:
        self.domain = domain

    def refuse_another_run(self, names, own_ns: str, stats_publishers: int) -> None:
        """A second evolution node in this namespace (by name, or a second publisher of its
        statistics): two runs would corrupt each other."""
        own = sum(1 for n, ns in names if n == "evolution" and ns == own_ns)
        if own > 1 or stats_publishers > 1:
            raise RunFailed(
                f"another evolution node runs in namespace {own_ns} of ROS_DOMAIN_ID "
                f"{self.domain}; two runs would corrupt each other: stop it, or use another "
                "namespace or domain"
            )

    def second_instance(
        self, node: str, ns: str, bound: int, other: int, generation: int
    ) -> SharedWorker:
        """The one line for a second `node` in `ns` seen by its instance id in a message of
        `generation` (the protocol's guard; refuse_shared_worker is the look at the graph)."""
        return self._shared(
            node, ns, f"instances {bound:016x} and {other:016x}, seen in", generation
        )

    def second_server(self, node: str, ns: str, kind: str, generation: int) -> SharedWorker:
        """The one line for two servers answering one `kind` request of a worker."""
        return self._shared(node, ns, f"two answered the {kind} request of", generation)

    def _shared(self, node: str, ns: str, how: str, generation: int) -> SharedWorker:
        kept = f"0..{generation - 1}" if generation > 0 else "none yet"
        return SharedWorker(
            f"2 {node} nodes answer in namespace {ns} of ROS_DOMAIN_ID {self.domain} ({how} "
            f"generation {generation}); the run stopped, generation {generation} discarded "
            f"(saved: {kept}): stop the extra one (a worker pair must be alone in its "
            "namespace), then continue with resume"
        )

    def refuse_shared_worker(self, names, ns: str) -> None:
        """Two simulators or controllers in one worker namespace, as the graph shows them at the
        start: an early courtesy only. The safeguard is the protocol (second_instance,
        second_server): every reply names its sender, whenever a second node joins."""
        for node in (SIM_NODE, CONTROLLER_NODE):
            count = sum(1 for n, space in names if n == node and space == ns)
            if count > 1:
                raise RunFailed(
                    f"{count} {node} nodes answer in namespace {ns} of ROS_DOMAIN_ID "
                    f"{self.domain}; stop the extra ones (a worker pair must be alone in its "
                    "namespace)"
                )

    def refuse_renamed(self, names, ns: str, sim_serving: bool, controller_serving: bool) -> None:
        """A simulator (controller) serving the worker's namespace under another node name: the
        run configures a worker through its nodes' parameter services, which are then not
        where it looks."""
        here = sorted(n for n, space in names if space == ns and not n.endswith("_lockstep"))
        for node, serving, what in (
            (SIM_NODE, sim_serving, "run_episode"),
            (CONTROLLER_NODE, controller_serving, "set_genomes"),
        ):
            if serving and node not in here:
                full = ns.rstrip("/") + "/" + node
                raise RunFailed(
                    f"a node serves {what} in namespace {ns} but none there is named {node} "
                    f"(nodes there: {', '.join(here) or 'none'}); the run configures its worker "
                    f"through {full}: start the simulator and the controller under their own "
                    "names (no -r __node:=...)"
                )
