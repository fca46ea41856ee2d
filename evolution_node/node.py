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

Worker faults (evolution_node.workers.WorkerPool, with the ROS side here): slice k of the
population goes to worker k (so 1, 2 or N workers give the same numbers); a worker that fails
is dropped, its slice goes to the next free worker, every slice is counted once and each fault
in the generation's `worker_faults`. A dropped worker whose nodes are back in the graph is
configured again and used from the next generation on. A re-run slice reuses its generation's
episode number, so that worker's clock goes back to the start of the generation's window once.
"""

from __future__ import annotations

import functools
import os
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import rclpy
from rcl_interfaces.msg import Parameter, ParameterEvent, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParametersAtomically
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.client import Client
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message

from controller_node.config import ControllerConfig
from controller_node.genome import GenomeLayout
from fluid_sim_node.config import PHYSICS_VERSION, SimNodeConfig
from fluidfish import timeline, trace
from fluidfish.interfaces import message_class
from fluidfish.node import LockedActionClient, declare_config, read_config, run_node
from fluidfish.params import param_specs
from msgs_spec.action import RunEpisode
from msgs_spec.msg import GenerationStats, Genome
from msgs_spec.srv import SetGenomes

from .config import EvolutionConfig
from .loop import Evaluation, Generation, optimize
from .optim import make_optimizer
from .recorder import TOPIC_TYPES, BagError, BagRecorder, package_versions
from .results import ResultsError, ResultsWriter, generation_count
from .watch import Pacer
from .workers import (
    CONTROLLER_NODE,
    SIM_NODE,
    EpisodeResult,
    GraphGuard,
    RunFailed,
    SharedWorker,
    WorkerFault,
    WorkerPool,
)

__all__ = ["EvolutionNode", "main", "STATS_QOS", "BEST_QOS"]

STATS_QOS = QoSProfile(
    depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
BEST_QOS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
#: The recorded episode streams go out in one burst per generation: a deep, reliable queue.
RECORD_QOS = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)


#: Worker parameters a run does not depend on (batch_size: the run resizes it itself, and a
#: wrong size is caught as a worker fault; use_sim_time: only the stamps' clock).
RUN_FREE_PARAMETERS = ("batch_size", "use_sim_time")

#: s: the run thread's longest wait without looking whether the run was cut short.
WAIT_SLICE_S = 0.1
_UNSET = object()

#: s a failed episode waits for the messages that would name a second node as its cause
EVIDENCE_S = 2.0
#: s the graph is looked at again for another run when a worker is busy at the start
BUSY_LOOK_S = 5.0

#: s a worker's nodes may be missing from the graph before it counts as gone
ABSENT_GRACE = 3.0


@dataclass
class Worker:
    """One sim/controller pair: the clients that drive it."""

    ns: str
    sim_params: Client  # SetParametersAtomically of its fluid_sim
    ctl_params: Client  # SetParametersAtomically of its ann_controller
    genomes: Client  # SetGenomes
    episode: LockedActionClient  # RunEpisode
    sim_get: Client  # GetParameters of its fluid_sim
    ctl_get: Client  # GetParameters of its ann_controller
    batch: int = 0  # the simulator's batch_size as last set
    # The instance ids this worker is bound to (0: not yet; the first message of each node
    # after the worker was configured binds it), and the first second instance seen.
    sim_id: int = 0
    ctl_id: int = 0
    shared: Exception | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)

    def second_server(self, kind: str, generation: int, guard) -> None:
        """A second run_episode server answered this worker's `kind` request (LockedActionClient):
        two simulators share its namespace, whatever their ids."""
        with self.lock:
            if self.shared is None:
                self.shared = guard.second_server(SIM_NODE, self.ns, kind, generation)

    def bind(self, role: str, seen: int, generation: int, guard) -> None:
        """Bind `role` ("sim" or "ctl") to instance `seen`, or note a second instance."""
        if not seen:  # a node without ids (an older build): nothing to bind
            return
        with self.lock:
            bound = getattr(self, role + "_id")
            if not bound:
                setattr(self, role + "_id", seen)
            elif seen != bound and self.shared is None:
                node = SIM_NODE if role == "sim" else CONTROLLER_NODE
                self.shared = guard.second_instance(node, self.ns, bound, seen, generation)


class _Link:
    """The worker pool's ROS side of one worker (workers.WorkerLink)."""

    def __init__(self, node: "EvolutionNode", worker: Worker) -> None:
        self.node, self.worker, self.ns = node, worker, worker.ns
        self.generation = 0
        worker.episode.on_second_answer = lambda kind: worker.second_server(
            kind, self.generation, node.guard
        )

    def start(self, genomes: np.ndarray, generation: int):
        self.generation = generation
        return self.node._start_episode(self.worker, genomes, generation)

    def result(self, future, size: int) -> EpisodeResult:
        if trace.ON:
            trace.point(trace.EVO_RESULT)
        res = future.result().result if future.exception() is None else None
        w = self.worker
        if res is not None:
            w.bind("sim", res.result.simulator, self.generation, self.node.guard)
            for c in res.result.controllers:
                w.bind("ctl", c, self.generation, self.node.guard)
        if w.shared is not None:
            raise w.shared
        if res is None:
            self.node._shared_or_fault(w, f"its episode failed: {future.exception()}")
        if not res.success:
            self.node._shared_or_fault(
                w, f"its episode failed: {res.message or 'no result (status unknown)'}"
            )
        if len(res.result.fitness) != size:
            raise WorkerFault(
                f"it returned {len(res.result.fitness)} fitnesses for {size} genomes"
            )
        diverged = res.result.diverged if len(res.result.diverged) == size else None
        return EpisodeResult(
            np.asarray(res.result.fitness), np.asarray(res.result.distance), diverged
        )


def _param(name: str, value) -> Parameter:
    v = ParameterValue()
    if isinstance(value, bool):
        v.type, v.bool_value = ParameterType.PARAMETER_BOOL, value
    elif isinstance(value, int):
        v.type, v.integer_value = ParameterType.PARAMETER_INTEGER, value
    elif isinstance(value, float):
        v.type, v.double_value = ParameterType.PARAMETER_DOUBLE, value
    else:
        v.type, v.string_value = ParameterType.PARAMETER_STRING, str(value)
    return Parameter(name=name, value=v)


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
        self.stats_pub = self.create_publisher(GenerationStats, "generation_stats", STATS_QOS)
        self.best_pub = self.create_publisher(Genome, "best_genome", BEST_QOS)
        self.workers = []
        for ns in self.config.worker_namespaces:
            prefix = (ns.rstrip("/") + "/") if ns else ""
            self.workers.append(
                Worker(
                    ns=self.get_namespace() if not ns else ("/" + ns.strip("/")),
                    sim_params=self.create_client(
                        SetParametersAtomically,
                        prefix + "fluid_sim/set_parameters_atomically",
                        callback_group=self._group,
                    ),
                    ctl_params=self.create_client(
                        SetParametersAtomically,
                        prefix + "ann_controller/set_parameters_atomically",
                        callback_group=self._group,
                    ),
                    genomes=self.create_client(
                        SetGenomes, prefix + "set_genomes", callback_group=self._group
                    ),
                    episode=LockedActionClient(
                        self, RunEpisode, prefix + "run_episode", callback_group=self._group
                    ),
                    sim_get=self.create_client(
                        GetParameters,
                        prefix + "fluid_sim/get_parameters",
                        callback_group=self._group,
                    ),
                    ctl_get=self.create_client(
                        GetParameters,
                        prefix + "ann_controller/get_parameters",
                        callback_group=self._group,
                    ),
                )
            )
        self.pool = WorkerPool(
            [_Link(self, w) for w in self.workers],
            self.config.chunks(),
            self.config.episode_timeout,
            graph=self.get_node_names_and_namespaces,
            warn=lambda line: self.get_logger().warning(line),
            cut_short=self._cut_short,
            absent_grace=ABSENT_GRACE,
            wait_slice=WAIT_SLICE_S,
        )
        self.guard = GraphGuard(os.environ.get("ROS_DOMAIN_ID", "0"))
        # Parameters of the workers' nodes changed by anyone but this run (from /parameter_events,
        # where every ROS node announces its parameter changes): the run stops at the generation.
        self._set_by_run: dict[
            tuple[str, str], object
        ] = {}  # (node, name) -> the value this run set
        self._foreign: list[str] = []
        self._node_of = {}  # id(SetParametersAtomically client) -> the node's full name
        for w in self.workers:
            self._node_of[id(w.sim_params)] = w.ns.rstrip("/") + "/fluid_sim"
            self._node_of[id(w.ctl_params)] = w.ns.rstrip("/") + "/ann_controller"
        self._watched_nodes = set(self._node_of.values())
        self.create_subscription(
            ParameterEvent,
            "/parameter_events",
            self._on_parameter_event,
            QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE),
            callback_group=self._group,
        )
        self.recorder = None
        self._record_pubs = {}
        self.pacer = Pacer(self.config.watch_rate) if self.config.watch_rate > 0 else None
        if self.config.bag and Path(self.config.bag).exists() and not self.config.resume:
            raise BagError(
                f"bag {self.config.bag} already exists; choose another path (bags are never "
                "overwritten)"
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

    def _on_parameter_event(self, event: ParameterEvent) -> None:
        if event.node not in self._watched_nodes:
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
                mine = self._set_by_run.get((event.node, p.name), _UNSET)
                if mine is _UNSET or value != mine:
                    self._foreign.append(f"{event.node} parameter {p.name} {kind} to {value!r}")

    def _set_parameters(self, client, node_name: str, values: dict) -> None:
        """Set `values` on a node at once (all or none: a simulator owned by the run checks a
        change against the run_owner in the same set)."""
        node = self._node_of[id(client)]
        for k, v in values.items():  # before the call: its event may come before the answer
            self._set_by_run[(node, k)] = v
        req = SetParametersAtomically.Request(parameters=[_param(k, v) for k, v in values.items()])
        res = self._wait(client.call_async(req), 30.0, f"{client.srv_name}")
        if not res.result.successful:
            given = ", ".join(f"{k}={v!r}" for k, v in values.items())
            raise RunFailed(f"{node_name} refused the parameters {given}: {res.result.reason}")

    # ------------------------------------------------------------ the run
    def on_interrupt(self, code: int) -> int:
        """Ctrl-C (code 130) or SIGTERM (143): the exit code, and a line if the run was cut short.

        The results folder and the bag already hold every finished generation (each is written
        atomically), so nothing more is written here. The run thread is stopped first (within a
        wait slice): a generation it was writing as the signal came is then counted in the line."""
        self._interrupted = True
        thread = getattr(self, "_thread", None)
        if thread is not None and thread is not threading.current_thread():
            thread.join(5.0)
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
            thread.join(5.0)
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
            if self.exit_code and self.recorder is not None and not self.config.resume:
                try:  # a bag this run made and recorded nothing into: gone, as the results
                    Path(self.config.bag).rmdir()
                except OSError:
                    pass
            if (
                self.pacer is not None
            ):  # a finished run lets its watchers see the last episode whole
                deadline = time.monotonic() + self._window_ns / 1e9 / self.pacer.rate + 5.0
                while (
                    not self._cut_short() and not self.pacer.idle() and time.monotonic() < deadline
                ):
                    time.sleep(0.05)
                self.pacer.close()
            # Let every subscriber receive the last statistics before the process goes away
            # (unless a signal is already tearing the node down: its publishers are gone).
            try:
                for pub in (self.stats_pub, self.best_pub, *self._record_pubs.values()):
                    if not self._cut_short():
                        pub.wait_for_all_acked(Duration(seconds=5))
            except Exception:  # noqa: BLE001 - InvalidHandle / RCLError once destroy_node has begun
                pass
            rclpy.try_shutdown(context=self.context)  # ends the executor: main() returns exit_code

    def _connect(self) -> None:
        start = time.monotonic()
        deadline = start + self.config.server_wait
        for w in self.workers:
            for client in (w.sim_params, w.ctl_params, w.genomes):
                while not client.wait_for_service(timeout_sec=0.2):
                    if self._cut_short():
                        raise RunFailed("interrupted while waiting for the workers")
                    if time.monotonic() - start > ABSENT_GRACE:
                        self._refuse_renamed(w)
                    if time.monotonic() > deadline:
                        raise RunFailed(
                            f"no {client.srv_name} service after {self.config.server_wait} s "
                            f"(start fluid_sim_node and controller_node in namespace {w.ns})"
                        )
            while not w.episode.wait_for_server(timeout_sec=0.2):
                if self._cut_short():
                    raise RunFailed("interrupted while waiting for the workers")
                if time.monotonic() > deadline:
                    raise RunFailed(
                        f"no run_episode action server in {w.ns} after {self.config.server_wait} s"
                    )
        self._refuse_shared_graph()

    def _refuse_renamed(self, w: Worker) -> None:
        """A worker pair serving under other node names: refused in one line (GraphGuard)."""
        self.guard.refuse_renamed(
            self.get_node_names_and_namespaces(),
            w.ns,
            w.episode.server_is_ready(),
            w.genomes.service_is_ready(),
        )

    def _refuse_shared_graph(self, seconds: float = 1.5) -> None:
        """Refuse to start where another run could interfere (GraphGuard)."""
        # Discovery of the rest of the graph takes a moment (longer on a loaded machine): look
        # for 1.5 s, for another evolution node by name or by a second publisher of this
        # namespace's statistics, before the run touches a worker (an early courtesy: a busy
        # worker at the start is looked into again, _configure).
        deadline = time.monotonic() + seconds
        names = self.get_node_names_and_namespaces()
        while not self._cut_short():
            names = self.get_node_names_and_namespaces()
            self.guard.refuse_another_run(
                names, self.get_namespace(), self.count_publishers(self.stats_pub.topic_name)
            )
            if time.monotonic() > deadline:
                break
            time.sleep(0.1)
        self._refuse_shared_workers(names)

    def _refuse_shared_workers(self, names=None) -> None:
        """RunFailed if a worker namespace holds a second simulator or controller."""
        names = self.get_node_names_and_namespaces() if names is None else names
        for w in self.workers:
            self.guard.refuse_shared_worker(names, w.ns)

    def _wait_for_watchers(self) -> None:
        """Wait for `wait_for_watchers` subscribers on the statistics and every recorded stream."""
        need = self.config.wait_for_watchers
        deadline = time.monotonic() + self.config.server_wait
        pubs = [self.stats_pub, *self._record_pubs.values()]
        while need and any(p.get_subscription_count() < need for p in pubs):
            if self._cut_short():
                raise RunFailed("interrupted while waiting for watchers")
            if time.monotonic() > deadline:
                short = [p.topic_name for p in pubs if p.get_subscription_count() < need]
                raise RunFailed(
                    f"fewer than {need} watcher(s) on {', '.join(short)} after "
                    f"{self.config.server_wait} s"
                )
            time.sleep(0.05)

    def _configure(self) -> None:
        c = self.config
        time_step = self._get_parameters(self.workers[0].sim_get, SimNodeConfig)["time_step"]
        self._window_ns = timeline.window_ns(c.steps, time_step)
        for w, (a, b) in zip(self.workers, c.chunks()):
            try:
                self._configure_worker(w, b - a)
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
                    self._configure_worker(w, b - a)
                except RunFailed as again:
                    raise RunFailed(
                        f"{again}; the simulator in {w.ns} runs episodes this run did not "
                        "start: another evolution node uses this worker (stop it, or use "
                        "another namespace or domain)"
                    ) from None
        if c.bag:
            self._start_recording()

    def _refuse_started_with(self, w: Worker, run_values: dict) -> None:
        """A node of the pair that no run has configured yet (run_owner empty), started with a
        run setting of its own (its section of a params file, or -p) that this run would set
        otherwise: refused in one line naming the key, never silently replaced."""
        for client, cls, node in (
            (w.sim_get, SimNodeConfig, SIM_NODE),
            (w.ctl_get, ControllerConfig, CONTROLLER_NODE),
        ):
            declared = {s.name: s.default for s in param_specs(cls)}
            mine = {k: v for k, v in run_values[node].items() if k in declared}
            now = self._get_parameters(client, cls)
            if now.get("run_owner"):
                continue  # configured by a run before (this one, resumed, or another)
            for k, v in mine.items():
                if now.get(k) != declared[k] and now.get(k) != v:
                    raise RunFailed(
                        f"{w.ns.rstrip('/')}/{node} was started with {k} = {now[k]!r} (its own "
                        f"section of a params file, or -p), but this run sets {k} = {v!r}: give "
                        f"{k} to the run (the evolution node's section, /**, or `fluidfish "
                        f"evolve --{k.replace('_', '-')}`), or drop it from {node}'s"
                    )

    def _configure_worker(self, w: Worker, batch: int) -> None:
        """Push the run's fluid, body and batch to one pair (RunFailed if it refuses)."""
        c = self.config
        self._refuse_started_with(
            w,
            {
                SIM_NODE: {
                    k: v for k, v in c.worker_parameters(batch).items() if k != "batch_size"
                },
                CONTROLLER_NODE: {"joints": c.joints, "target_limit_deg": c.target_limit_deg},
            },
        )
        self._set_parameters(
            w.sim_params,
            "fluid_sim",
            {**c.worker_parameters(batch), "run_owner": self.get_fully_qualified_name()},
        )
        # What both ends must agree on: the body's joints and the target limit (the sim clips
        # with it, the controller scales its outputs by it).
        self._set_parameters(
            w.ctl_params,
            "ann_controller",
            {
                "joints": c.joints,
                "target_limit_deg": float(c.target_limit_deg),
                "run_owner": self.get_fully_qualified_name(),
            },
        )
        w.batch = batch
        with w.lock:  # (re)configured: the next messages bind it (a restarted pair has new ids)
            w.sim_id = w.ctl_id = 0
            w.shared = None

    def _get_parameters(self, client, cls) -> dict:
        names = [s.name for s in param_specs(cls)]
        res = self._wait(
            client.call_async(GetParameters.Request(names=names)), 10.0, client.srv_name
        )
        return {n: parameter_value_to_python(v) for n, v in zip(names, res.values)}

    def _start_recording(self) -> None:
        """Read every parameter of every node (the physics to re-simulate with), open the bag."""
        c = self.config
        w = self.workers[0]
        sim_params = self._get_parameters(w.sim_get, SimNodeConfig)
        ctl_params = self._get_parameters(w.ctl_get, ControllerConfig)
        sim = SimNodeConfig.from_params(sim_params)
        meta = {
            "seed": c.seed,
            "command_line": sys.argv,
            "versions": package_versions(),
            "parameters": {
                "evolution": asdict(c),
                "fluid_sim": sim_params,
                "ann_controller": ctl_params,
            },
        }
        self.recorder = BagRecorder(
            c.bag,
            sim=sim.sim_config().with_(batch_size=1),
            steps=c.steps,
            run_metadata=meta,
            storage=c.bag_storage,
            record_every=c.record_every,
            last_generation=c.generations - 1,
            resume_at=self.resume_at if c.resume else None,
            record_all=c.record_all,
            lane_spacing=sim.marker_lane_spacing,
        )
        prefix = "/population/" if c.record_all else "/best/"
        for stream in ("joint_states", "joint_commands", "fish_poses", "fluid_forces", "markers"):
            self._record_publisher(prefix + stream, TOPIC_TYPES[stream])
        self.get_logger().info(f"recording into bag {c.bag} ({c.bag_storage})")

    def _record_publisher(self, topic: str, typename: str):
        pub = self._record_pubs.get(topic)
        if pub is None:
            msg_type = message_class(typename)
            # Relative names (no leading /): a namespaced run publishes under its namespace.
            pub = self._record_pubs[topic] = self.create_publisher(
                msg_type, topic.lstrip("/"), RECORD_QOS
            )
        return pub

    def _start_episode(self, w: Worker, genomes: np.ndarray, generation: int):
        """Genomes to w's controller, the episode goal to its simulator; the result future."""
        c = self.config
        if trace.ON:
            trace.point(trace.EVO_SENDS_GENOMES)
        try:
            if w.batch != len(genomes):
                self._set_parameters(
                    w.sim_params,
                    "fluid_sim",
                    {"batch_size": len(genomes), "run_owner": self.get_fully_qualified_name()},
                )
                w.batch = len(genomes)
            req = SetGenomes.Request(
                genomes=[Genome(joints=c.joints, values=g.tolist()) for g in genomes],
                episode_id=generation,
                steps=c.steps,
            )
            # An episode still running there (one a killed evolution started, before a resume)
            # ends on its own within its steps: wait for it, up to episode_timeout.
            deadline = time.monotonic() + c.episode_timeout
            while True:
                res = self._wait(w.genomes.call_async(req), 10.0, f"{w.genomes.srv_name}")
                if res.success or "is running" not in res.message or time.monotonic() > deadline:
                    break
                time.sleep(0.1)
            w.bind("ctl", res.controller, generation, self.guard)
            if w.shared is not None:
                raise w.shared
            if not res.success:
                raise RunFailed(f"controller in {w.ns} refused the genomes: {res.message}")
            goal = RunEpisode.Goal(episode_id=generation, steps=c.steps)
            if trace.ON:
                trace.point(trace.EVO_SENDS_GOAL)
            # Every simulator that takes the goal says so by its id at step 0 (feedback).
            handle = self._wait(
                w.episode.send_goal_async(
                    goal,
                    feedback_callback=lambda fb: w.bind(
                        "sim", fb.feedback.simulator, generation, self.guard
                    ),
                ),
                10.0,
                f"episode goal in {w.ns}",
            )
            if trace.ON:
                trace.point(trace.EVO_GOAL_ACCEPTED)
        except RunFailed as exc:
            if isinstance(exc, SharedWorker):
                raise
            if "refused the genomes" in str(exc) and "is running" not in str(exc):
                raise  # a bad genome is the run's fault, not the worker's
            raise WorkerFault(str(exc)) from None
        if not handle.accepted:
            self._shared_or_fault(
                w, f"simulator in {w.ns} refused episode {generation} (another one running?)"
            )
        return handle.get_result_async()

    def _shared_or_fault(self, w: Worker, reason: str) -> None:
        """A worker's episode went wrong: a second node in its namespace if that is the cause
        (SharedWorker), else a WorkerFault. What a second simulator causes (a rejected goal, a
        result from the server that did not run it) comes with the messages that name it (its
        step-0 feedback, its second answer), which can be just behind: they are awaited up to
        EVIDENCE_S, on this failure path only."""
        deadline = time.monotonic() + EVIDENCE_S
        while w.shared is None and time.monotonic() < deadline and not self._cut_short():
            time.sleep(0.02)
        if w.shared is not None:
            raise w.shared
        raise WorkerFault(reason)

    def _revive(self, generation: int) -> None:
        """Dropped workers whose nodes are back: configure them again and use them."""
        dead = [k for k, state in enumerate(self.pool.states) if not state.alive]
        if not dead:
            return
        names = set(self.get_node_names_and_namespaces())
        for k in dead:
            w = self.workers[k]
            if (
                self.pool.states[k].present(names)
                and w.episode.server_is_ready()
                and w.genomes.service_is_ready()
            ):
                try:
                    self._configure_worker(w, w.batch or 1)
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
        self._wait_for_watchers()
        opt = make_optimizer(c.algorithm, self.layout, c.ga_config(), c.seed)
        first = self.generations_done = self.resume_at
        self.get_logger().info(
            f"evolving: {c.algorithm}, population {c.population}, {c.generations} generations, "
            f"seed {c.seed}, rho = {c.fluid_density} kg/m^3, {c.joints} joints, "
            f"{len(self.workers)} worker(s)"
            + (f"; resumed after generation {first}" if c.resume else "")
        )
        observers = (
            [self._publish]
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
            self.guard.refuse_another_run(
                self.get_node_names_and_namespaces(),
                self.get_namespace(),
                self.count_publishers(self.stats_pub.topic_name),
            )
            self._refuse_shared_workers()
        ev = self.pool.evaluate(genomes, gen)
        if first:
            self._refuse_shared_workers()
        if self._foreign:
            raise RunFailed(
                f"generation {gen} discarded and the run stopped: {self._foreign[0]} by another "
                f"client during the run (a run's fluid, body and controller are fixed); the "
                f"results hold generations 0..{gen - 1}. Undo the change and continue with resume"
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

    def _record(self, gen, stats, best, genomes, fitness) -> None:
        """Write the generation into the bag and publish its recorded streams (same bytes) live."""
        msgs, deviation = self.recorder.generation(
            gen, serialize_message(stats), serialize_message(best), genomes, fitness
        )
        if deviation is not None and deviation != 0.0:
            self.get_logger().warning(
                f"generation {gen}: the recorded re-simulation differs from the run by "
                f"{deviation:.3g} in fitness (were the simulator's parameters changed?)"
            )
        live = [
            (t, self._record_publisher(topic, typename), data)
            for topic, typename, t, data in msgs
            if topic not in ("/clock", "/generation_stats", "/best_genome")
        ]  # the sim's; published above
        if self.pacer is None:
            for _, pub, data in live:
                pub.publish(data)
            return
        if self.pacer.error is not None:
            raise RunFailed(f"the watch_rate pacer failed: {self.pacer.error!r}")
        self.pacer.offer([(t, functools.partial(pub.publish, data)) for t, pub, data in live])

    def _publish(self, g: Generation) -> None:
        """The run loop's ROS observer: the generation into the bag (first: whatever was
        published is recorded), then on generation_stats and best_genome."""
        r, ev = g.record, g.evaluation
        msg = GenerationStats()
        # On the run's sim timeline: the end of generation gen's window, as in the bag.
        t_ns = timeline.generation_end_ns(r.generation, self._window_ns)
        msg.header.stamp.sec, msg.header.stamp.nanosec = timeline.sec_nanosec(t_ns)
        msg.header.frame_id = "world"
        msg.generation, msg.evaluations = r.generation, r.evaluations
        msg.best_fitness, msg.mean_fitness, msg.worst_fitness = (
            r.best_fitness,
            r.mean_fitness,
            r.worst_fitness,
        )
        msg.best_distance, msg.best_fitness_so_far = r.best_distance, r.best_fitness_so_far
        msg.best_genome = Genome(joints=self.config.joints, values=list(r.best_genome))
        msg.diverged, msg.worker_faults = r.diverged, r.worker_faults
        msg.fitness, msg.distance = ev.fitness.tolist(), ev.distance.tolist()
        best = Genome(joints=self.config.joints, values=g.best_genome.tolist())
        if self.recorder is not None:
            self._record(r.generation, msg, best, g.genomes, ev.fitness)
        self.stats_pub.publish(msg)
        self.best_pub.publish(best)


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
