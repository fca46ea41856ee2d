"""The evolution node's client of one worker pair (a `fluid_sim` and an `ann_controller` in one
namespace): the ROS side of `evolution_node.workers.WorkerLink`.

`WorkerClient` owns the pair's clients (its nodes' parameter services, `set_genomes`,
`run_episode`), configures the pair for the run, starts an episode and reads its result. It is
bound to the instance ids of its nodes (the first message of each after it was configured), so a
second node answering in its namespace is named in one line (`GraphGuard`). `ParameterWatch`
tells the pairs' parameter changes made by anyone but the run (from /parameter_events).

Every wait goes through the node's `wait(future, timeout, what)`, which gives up when the run is
cut short; nothing here blocks without it.
"""

from __future__ import annotations

import threading
import time

import numpy as np
from rcl_interfaces.msg import ParameterEvent
from rcl_interfaces.srv import GetParameters, SetParametersAtomically
from rclpy.parameter import Parameter, parameter_value_to_python

from controller_node.config import ControllerConfig
from fluid_sim_node.config import SimNodeConfig
from fluidfish import trace
from fluidfish.node import LockedActionClient
from fluidfish.params import param_specs
from msgs_spec.action import RunEpisode
from msgs_spec.msg import Genome
from msgs_spec.srv import SetGenomes

from ..workers import (
    CONTROLLER_NODE,
    SIM_NODE,
    EpisodeResult,
    RunFailed,
    SharedWorker,
    WorkerFault,
)

__all__ = ["WorkerClient", "ParameterWatch", "RUN_FREE_PARAMETERS"]


#: Worker parameters a run does not depend on (batch_size: the run resizes it itself, and a
#: wrong size is caught as a worker fault; use_sim_time: only the stamps' clock).
RUN_FREE_PARAMETERS = ("batch_size", "use_sim_time")

#: s a failed episode waits for the messages that would name a second node as its cause
EVIDENCE_S = 2.0
#: s between two looks for that evidence
EVIDENCE_POLL_S = 0.02
#: s a parameter service of a pair's node has to answer
PARAMETERS_TIMEOUT_S = 30.0
#: s `get_parameters`, `set_genomes` and the episode goal have to answer
REQUEST_TIMEOUT_S = 10.0
#: s between two looks for a service or an action server of the pair
SERVICE_POLL_S = 0.2
#: s between two tries of set_genomes while the pair's last episode still runs
BUSY_RETRY_S = 0.1

_UNSET = object()


class ParameterWatch:
    """The pairs' parameters as the run set them, and every change by anyone else."""

    def __init__(self) -> None:
        self.set_by_run: dict[tuple[str, str], object] = {}  # (node, name) -> the run's value
        self.foreign: list[str] = []  # one line per change by another client
        self.nodes: set[str] = set()  # the full names of the pairs' nodes

    def setting(self, node: str, values: dict) -> None:
        """The run is about to set `values` on `node` (before the call: its event may come
        before the answer)."""
        for k, v in values.items():
            self.set_by_run[(node, k)] = v

    def on_event(self, event: ParameterEvent) -> None:
        if event.node not in self.nodes:
            return
        # (New parameters are a node declaring them as it starts; a worker that comes back is
        # configured again before it is used.)
        for kind, params in (
            ("changed", event.changed_parameters),
            ("deleted", event.deleted_parameters),
        ):
            for p in params:
                if p.name in RUN_FREE_PARAMETERS:
                    continue
                value = parameter_value_to_python(p.value) if kind != "deleted" else None
                mine = self.set_by_run.get((event.node, p.name), _UNSET)
                if mine is _UNSET or value != mine:
                    self.foreign.append(f"{event.node} parameter {p.name} {kind} to {value!r}")


class WorkerClient:
    """One sim/controller pair as the run drives it (a `workers.WorkerLink`)."""

    def __init__(
        self, node, ns: str, config, group, guard, watch: ParameterWatch, wait, cut_short
    ) -> None:
        prefix = (ns.rstrip("/") + "/") if ns else ""
        self.ns = node.get_namespace() if not ns else ("/" + ns.strip("/"))
        self.owner = node.get_fully_qualified_name()
        self.config = config  # the run's EvolutionConfig
        self.graph = node.get_node_names_and_namespaces
        self.guard, self.watch, self.wait, self.cut_short = guard, watch, wait, cut_short

        def client(srv, name):
            return node.create_client(srv, prefix + name, callback_group=group)

        self.sim_params = client(SetParametersAtomically, "fluid_sim/set_parameters_atomically")
        self.ctl_params = client(
            SetParametersAtomically, "ann_controller/set_parameters_atomically"
        )
        self.sim_get = client(GetParameters, "fluid_sim/get_parameters")
        self.ctl_get = client(GetParameters, "ann_controller/get_parameters")
        self.genomes = client(SetGenomes, "set_genomes")
        self.episode = LockedActionClient(
            node, RunEpisode, prefix + "run_episode", callback_group=group
        )
        self.node_names = {
            SIM_NODE: self.ns.rstrip("/") + "/" + SIM_NODE,
            CONTROLLER_NODE: self.ns.rstrip("/") + "/" + CONTROLLER_NODE,
        }
        watch.nodes.update(self.node_names.values())
        self.batch = 0  # the simulator's batch_size as last set
        # The instance ids this pair is bound to (0: not yet; the first message of each node
        # after it was configured binds it), and the first second instance seen.
        self.sim_id = self.ctl_id = 0
        self.shared: Exception | None = None
        self.lock = threading.Lock()
        self.generation = 0
        self.episode.on_second_answer = lambda kind: self.second_server(kind, self.generation)

    # ------------------------------------------------------------- binding to the instances
    def second_server(self, kind: str, generation: int) -> None:
        """A second run_episode server answered this pair's `kind` request (LockedActionClient):
        two simulators share its namespace, whatever their ids."""
        with self.lock:
            if self.shared is None:
                self.shared = self.guard.second_server(SIM_NODE, self.ns, kind, generation)

    def bind(self, role: str, seen: int, generation: int) -> None:
        """Bind `role` ("sim" or "ctl") to instance `seen`, or note a second instance."""
        if not seen:  # a node without ids (an older build): nothing to bind
            return
        with self.lock:
            bound = getattr(self, role + "_id")
            if not bound:
                setattr(self, role + "_id", seen)
            elif seen != bound and self.shared is None:
                node = SIM_NODE if role == "sim" else CONTROLLER_NODE
                self.shared = self.guard.second_instance(node, self.ns, bound, seen, generation)

    # ------------------------------------------------------------- the pair's presence
    def serving(self) -> bool:
        """Both ends of the lockstep answer: the simulator's action, the controller's service."""
        return self.episode.server_is_ready() and self.genomes.service_is_ready()

    def wait_until_served(self, start: float, renamed_after: float) -> None:
        """Wait for every service and the action server of the pair, up to the run's
        server_wait after `start` (RunFailed then); a pair serving under other node names is
        refused once `renamed_after` s have passed (GraphGuard.refuse_renamed)."""
        wait_s = self.config.server_wait
        deadline = start + wait_s
        for client in (self.sim_params, self.ctl_params, self.genomes):
            while not client.wait_for_service(timeout_sec=SERVICE_POLL_S):
                if self.cut_short():
                    raise RunFailed("interrupted while waiting for the workers")
                if time.monotonic() - start > renamed_after:
                    self.guard.refuse_renamed(
                        self.graph(),
                        self.ns,
                        self.episode.server_is_ready(),
                        self.genomes.service_is_ready(),
                    )
                if time.monotonic() > deadline:
                    raise RunFailed(
                        f"no {client.srv_name} service after {wait_s} s "
                        f"(start fluid_sim_node and controller_node in namespace {self.ns})"
                    )
        while not self.episode.wait_for_server(timeout_sec=SERVICE_POLL_S):
            if self.cut_short():
                raise RunFailed("interrupted while waiting for the workers")
            if time.monotonic() > deadline:
                raise RunFailed(f"no run_episode action server in {self.ns} after {wait_s} s")

    # ------------------------------------------------------------- parameters
    def get_parameters(self, role: str) -> dict:
        """Every declared parameter of the pair's simulator (`role` "sim") or controller."""
        client, cls = (
            (self.sim_get, SimNodeConfig) if role == "sim" else (self.ctl_get, ControllerConfig)
        )
        names = [s.name for s in param_specs(cls)]
        res = self.wait(
            client.call_async(GetParameters.Request(names=names)),
            REQUEST_TIMEOUT_S,
            client.srv_name,
        )
        return {n: parameter_value_to_python(v) for n, v in zip(names, res.values)}

    def set_parameters(self, role: str, values: dict) -> None:
        """Set `values` on the simulator (`role` "sim") or controller at once (all or none: a
        simulator owned by the run checks a change against the run_owner in the same set)."""
        node = SIM_NODE if role == "sim" else CONTROLLER_NODE
        client = self.sim_params if role == "sim" else self.ctl_params
        self.watch.setting(self.node_names[node], values)
        req = SetParametersAtomically.Request(
            parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        )
        res = self.wait(client.call_async(req), PARAMETERS_TIMEOUT_S, client.srv_name)
        if not res.result.successful:
            given = ", ".join(f"{k}={v!r}" for k, v in values.items())
            raise RunFailed(f"{node} refused the parameters {given}: {res.result.reason}")

    def refuse_started_with(self, run_values: dict) -> None:
        """A node of the pair that no run has configured yet (run_owner empty), started with a
        run setting of its own (its section of a params file, or -p) that this run would set
        otherwise: refused in one line naming the key, never silently replaced."""
        for role, cls, node in (
            ("sim", SimNodeConfig, SIM_NODE),
            ("ctl", ControllerConfig, CONTROLLER_NODE),
        ):
            declared = {s.name: s.default for s in param_specs(cls)}
            mine = {k: v for k, v in run_values[node].items() if k in declared}
            now = self.get_parameters(role)
            if now.get("run_owner"):
                continue  # configured by a run before (this one, resumed, or another)
            for k, v in mine.items():
                if now.get(k) != declared[k] and now.get(k) != v:
                    raise RunFailed(
                        f"{self.ns.rstrip('/')}/{node} was started with {k} = {now[k]!r} (its "
                        f"own section of a params file, or -p), but this run sets {k} = {v!r}: "
                        f"give {k} to the run (the evolution node's section, /**, or `fluidfish "
                        f"evolve --{k.replace('_', '-')}`), or drop it from {node}'s"
                    )

    def configure(self, batch: int) -> None:
        """Push the run's fluid, body and batch to the pair (RunFailed if it refuses)."""
        config = self.config
        sim = config.worker_parameters(batch)
        # What both ends must agree on: the body's joints and the target limit (the sim clips
        # with it, the controller scales its outputs by it).
        ctl = {"joints": config.joints, "target_limit_deg": float(config.target_limit_deg)}
        self.refuse_started_with(
            {
                SIM_NODE: {k: v for k, v in sim.items() if k != "batch_size"},
                CONTROLLER_NODE: {**ctl, "target_limit_deg": config.target_limit_deg},
            }
        )
        self.set_parameters("sim", {**sim, "run_owner": self.owner})
        self.set_parameters("ctl", {**ctl, "run_owner": self.owner})
        self.batch = batch
        with self.lock:  # (re)configured: the next messages bind it (a restarted pair: new ids)
            self.sim_id = self.ctl_id = 0
            self.shared = None

    # ------------------------------------------------------------- one episode
    def start(self, genomes: np.ndarray, generation: int):
        """Genomes to the controller, the episode goal to the simulator; the result future."""
        self.generation = generation
        if trace.ON:
            trace.point(trace.EVO_SENDS_GENOMES)
        try:
            handle = self._send(genomes, generation)
        except RunFailed as exc:
            if isinstance(exc, SharedWorker):
                raise
            if "refused the genomes" in str(exc) and "is running" not in str(exc):
                raise  # a bad genome is the run's fault, not the worker's
            raise WorkerFault(str(exc)) from None
        if not handle.accepted:
            self.shared_or_fault(
                f"simulator in {self.ns} refused episode {generation} (another one running?)"
            )
        return handle.get_result_async()

    def _send(self, genomes: np.ndarray, generation: int):
        """set_genomes, then the goal: the goal's handle (RunFailed if either is refused)."""
        joints, steps = self.config.joints, self.config.steps
        if self.batch != len(genomes):
            self.set_parameters("sim", {"batch_size": len(genomes), "run_owner": self.owner})
            self.batch = len(genomes)
        req = SetGenomes.Request(
            genomes=[Genome(joints=joints, values=g.tolist()) for g in genomes],
            episode_id=generation,
            steps=steps,
        )
        # An episode still running there (one a killed evolution started, before a resume)
        # ends on its own within its steps: wait for it, up to episode_timeout.
        deadline = time.monotonic() + self.config.episode_timeout
        while True:
            res = self.wait(self.genomes.call_async(req), REQUEST_TIMEOUT_S, self.genomes.srv_name)
            if res.success or "is running" not in res.message or time.monotonic() > deadline:
                break
            time.sleep(BUSY_RETRY_S)
        self.bind("ctl", res.controller, generation)
        if self.shared is not None:
            raise self.shared
        if not res.success:
            raise RunFailed(f"controller in {self.ns} refused the genomes: {res.message}")
        goal = RunEpisode.Goal(episode_id=generation, steps=steps)
        if trace.ON:
            trace.point(trace.EVO_SENDS_GOAL)
        # Every simulator that takes the goal says so by its id at step 0 (feedback).
        handle = self.wait(
            self.episode.send_goal_async(
                goal,
                feedback_callback=lambda fb: self.bind("sim", fb.feedback.simulator, generation),
            ),
            REQUEST_TIMEOUT_S,
            f"episode goal in {self.ns}",
        )
        if trace.ON:
            trace.point(trace.EVO_GOAL_ACCEPTED)
        return handle

    def result(self, future, size: int) -> EpisodeResult:
        """The fitnesses of a finished episode (WorkerFault or SharedWorker if it went wrong)."""
        if trace.ON:
            trace.point(trace.EVO_RESULT)
        res = future.result().result if future.exception() is None else None
        if res is not None:
            self.bind("sim", res.result.simulator, self.generation)
            for c in res.result.controllers:
                self.bind("ctl", c, self.generation)
        if self.shared is not None:
            raise self.shared
        if res is None:
            self.shared_or_fault(f"its episode failed: {future.exception()}")
        if not res.success:
            self.shared_or_fault(
                f"its episode failed: {res.message or 'no result (status unknown)'}"
            )
        if len(res.result.fitness) != size:
            raise WorkerFault(
                f"it returned {len(res.result.fitness)} fitnesses for {size} genomes"
            )
        diverged = res.result.diverged if len(res.result.diverged) == size else None
        return EpisodeResult(
            np.asarray(res.result.fitness), np.asarray(res.result.distance), diverged
        )

    def shared_or_fault(self, reason: str) -> None:
        """The pair's episode went wrong: a second node in its namespace if that is the cause
        (SharedWorker), else a WorkerFault. What a second simulator causes (a rejected goal, a
        result from the server that did not run it) comes with the messages that name it (its
        step-0 feedback, its second answer), which can be just behind: they are awaited up to
        EVIDENCE_S, on this failure path only."""
        deadline = time.monotonic() + EVIDENCE_S
        while self.shared is None and time.monotonic() < deadline and not self.cut_short():
            time.sleep(EVIDENCE_POLL_S)
        if self.shared is not None:
            raise self.shared
        raise WorkerFault(reason)
