"""The ROS 2 shell every Fluid Fish node shares: declaring and reading its config dataclass as
parameters, running it, and the lockstep QoS. The only module here that imports rclpy.
"""

from __future__ import annotations

import gc
import os
import secrets
import sys
import threading

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.action import ActionClient
from rclpy.exceptions import ParameterUninitializedException
from rclpy.executors import (
    ExternalShutdownException,
    MultiThreadedExecutor,
    SingleThreadedExecutor,
)
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import uninstall_signal_handlers

from . import trace
from .domain import domain_id_problem
from .lifecycle import interrupt_code, record_and_interrupt, release_signals
from .params import ConfigError, StartupError, coerce_params, param_specs

__all__ = [
    "LOCKSTEP_QOS",
    "COMMAND_QOS",
    "LockedActionClient",
    "SingleExecutor",
    "MultiExecutor",
    "MessageTaker",
    "lockstep_helper",
    "declare_config",
    "read_config",
    "check_choices",
    "run_node",
    "instance_id",
    "in_graph",
    "owner_refusal",
]

#: Lockstep streams: reliable, keep-last 1 (DESIGN.md section 5), on both ends.
LOCKSTEP_QOS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST
)
COMMAND_QOS = QoSProfile(
    depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST
)


def instance_id() -> int:
    """A node's identity in the lockstep's messages (JointCommands.sender, EpisodeResult and
    RunEpisode feedback's simulator, SetGenomes' controller): 64 bits from the OS's entropy,
    drawn once at the node's start, never 0 (which means none). Not from the run's seed: two
    nodes of one run must differ, and it is no part of any result."""
    return secrets.randbits(64) or 1


def owner_refusal(node: Node, owner: str, params, what: str) -> str | None:
    """Why a parameter set is refused because a run owns `node` (its `run_owner` parameter),
    or None: refused while the owner is in the graph, unless the set names run_owner itself
    (the run configuring it, or a user taking it over on purpose)."""
    if owner and all(p.name != "run_owner" for p in params) and in_graph(node, owner):
        return (
            f"the run of {owner} owns this {what} (run_owner); its settings change only with "
            "it, or once it has left the graph"
        )
    return None


def in_graph(node: Node, name: str) -> bool:
    """Whether the node of fully qualified `name` (e.g. /evolution) is in `node`'s graph."""
    return any(ns.rstrip("/") + "/" + n == name for n, ns in node.get_node_names_and_namespaces())


#: s, the GIL switch interval of a node process (see run_node).
SWITCH_INTERVAL = 0.0005

#: Seconds a node has to end after Ctrl-C or SIGTERM (`lifecycle.stop_within`).
STOP_DEADLINE = 10.0


class LockedActionClient(ActionClient):
    """rclpy 7.1's ActionClient sends a goal (result, cancel) request and only then registers
    the future its response completes. When an executor thread takes the response in between,
    it is dropped ("Ignoring unexpected goal response") and the future never completes: seen
    as a 10 s goal timeout that dropped a healthy worker. Sending and registering happen here
    under one lock that the response handling also takes.

    A response to a request already answered is a second action server answering (two
    servers of one name, e.g. two simulators in one namespace): rclpy would only warn ("Ignoring
    unexpected goal response"); here it is dropped quietly and `on_second_answer(kind)` is
    called ("goal", "result" or "cancel"), so that the client's owner can say who."""

    def __init__(self, *args, on_second_answer=None, **kwargs) -> None:
        self._request_lock = threading.RLock()
        self.on_second_answer = on_second_answer
        super().__init__(*args, **kwargs)

    def send_goal_async(self, *args, **kwargs):
        with self._request_lock:
            return super().send_goal_async(*args, **kwargs)

    def _get_result_async(self, goal_handle):
        with self._request_lock:
            return super()._get_result_async(goal_handle)

    def _cancel_goal_async(self, goal_handle):
        with self._request_lock:
            return super()._cancel_goal_async(goal_handle)

    async def execute(self, taken_data):
        with self._request_lock:
            for kind, pending in (
                ("goal", self._pending_goal_requests),
                ("result", self._pending_result_requests),
                ("cancel", self._pending_cancel_requests),
            ):
                if kind in taken_data:
                    future = pending.get(taken_data[kind][0])
                    if future is None or future.done():
                        taken_data = {k: v for k, v in taken_data.items() if k != kind}
                        if self.on_second_answer is not None:
                            self.on_second_answer(kind)
            return await super().execute(taken_data)


class SingleExecutor(SingleThreadedExecutor):
    """rclpy's SingleThreadedExecutor, safe to fail in its constructor. A Ctrl-C / SIGTERM
    shuts the context down; an executor built just then fails in `__init__` ("failed to create
    guard_condition") before it sets `_sigint_gc`, and its `__del__` then prints an
    AttributeError traceback on the way out. The class default makes that `__del__` a no-op."""

    _sigint_gc = None


class MultiExecutor(MultiThreadedExecutor):
    """rclpy's MultiThreadedExecutor with the same safe `__del__` (see SingleExecutor)."""

    _sigint_gc = None


class MessageTaker:
    """The lockstep's receive path: wait for and take the next message of one subscription,
    with a wait set built once, on the calling thread, without an executor.

    An rclpy executor rebuilds its wait set from every entity of its nodes on each wake-up
    and runs the message through its task machinery: measured on this machine, a ping-pong of
    the lockstep's messages takes 0.45 ms a round trip through executors and 0.18 ms with
    this (`make bench`). It is what rclpy's own `wait_for_message` does, kept for the
    subscription's life. The subscription's callback is never called (its node must not be
    in an executor, or both would take its messages), and nobody handles its QoS events.
    Not thread safe: one thread takes.
    """

    def __init__(self, subscription, context, woke: int = -1, took: int = -1) -> None:
        self._sub, self._context = subscription, context
        self._woke, self._took = woke, took  # its trace points (fluidfish.trace), if traced
        self._wait_set = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, context.handle)

    def take(self, timeout_s: float):
        """The next message, or None when none came within timeout_s (0: only one waiting).
        Raises RuntimeError once the context is shut down (before or during the wait)."""
        sub, ws = self._sub, self._wait_set
        if not self._context.ok():
            raise RuntimeError("the ROS context is shut down")
        with sub.handle:
            ws.clear_entities()
            ws.add_subscription(sub.handle)
            ws.wait(int(timeout_s * 1e9))
            if not ws.get_ready_entities("subscription"):
                if not self._context.ok():
                    raise RuntimeError("the ROS context is shut down")
                return None
            if trace.ON:
                trace.point(self._woke)
            taken = sub.handle.take_message(sub.msg_type, sub.raw)
            if trace.ON:
                trace.point(self._took)
        return None if taken is None else taken[0]

    def destroy(self) -> None:
        """Release the wait set (before the subscription's node is destroyed)."""
        self._wait_set.destroy_when_not_in_use()


def lockstep_helper(node: Node) -> Node:
    """The private helper node of `node`'s per-step path, named `<node's name>_lockstep`, in
    the node's namespace.

    It is created without the process's global ROS arguments: a user's (or launch_ros's)
    `-r __node:=NAME` is a global remap of every node a process creates, and it would give the
    helper the node's own name (two `/fluid_sim` in the graph). The namespace is passed
    explicitly, so `-r __ns:=...` still moves it, and its topics must be created by the names
    `node.resolve_topic_name` gives (the node's remaps applied), not by relative names. No
    params file reaches it either: a `/**: use_sim_time: true` would have made it take a /clock
    message every step; it reads no clock.
    """
    return rclpy.create_node(
        f"{node.get_name()}_lockstep",
        namespace=node.get_namespace(),
        context=node.context,
        use_global_arguments=False,
        start_parameter_services=False,
    )


def declare_config(node: Node, cls, read_only: bool = False) -> None:
    """Declare one ROS parameter per field of config dataclass `cls`, with descriptor and range.

    Float parameters are dynamically typed so that an integer (`fluid_density:=1000`) is
    accepted; the config dataclass then checks type and range (rclpy checks the range only for
    doubles). read_only: the values given at start (-p, --params-file) hold for the node's life.
    """
    for spec in param_specs(cls):
        is_float = isinstance(spec.default, float)
        desc = ParameterDescriptor(
            description=spec.description, read_only=read_only, dynamic_typing=is_float
        )
        if spec.choices:
            desc.additional_constraints = "one of: " + ", ".join(spec.choices)
        if spec.range is not None and not isinstance(spec.default, (bool, str)):
            if isinstance(spec.default, int):
                desc.integer_range = [
                    IntegerRange(
                        from_value=int(spec.range[0]), to_value=int(spec.range[1]), step=1
                    )
                ]
            else:
                desc.floating_point_range = [
                    FloatingPointRange(
                        from_value=float(spec.range[0]), to_value=float(spec.range[1]), step=0.0
                    )
                ]
        if isinstance(spec.default, tuple):  # a string array; rclpy cannot type an empty default
            node.declare_parameter(spec.name, Parameter.Type.STRING_ARRAY, desc)
        else:
            node.declare_parameter(spec.name, spec.default, desc)
    _check_given_names(node)


def _check_given_names(node: Node) -> None:
    """A value given for a parameter the node does not have (`-p`, --params-file) is ignored by
    rclpy without a word, so a typo ran the default (`fluid_densty:=1.2` evolved in water).
    A name close to one of the node's parameters is refused (ConfigError: the one-line bad
    parameter error, exit 2); any other unknown name, which a params file shared by several nodes
    (`/**:`) can carry, is ignored with a warning that says so."""
    import difflib

    declared = sorted(node._parameters)
    given = getattr(node, "_parameter_overrides", {})
    for name in sorted(set(given) - set(declared)):
        if name.startswith("qos_overrides."):
            continue  # rclpy declares these with the publishers that accept them
        close = difflib.get_close_matches(name, declared, n=1, cutoff=0.75)
        if close:
            raise ConfigError(
                f"{name!r} is not a parameter of {node.get_name()} (did you mean {close[0]!r}?)"
            )
        node.get_logger().warning(
            f"ignoring the value given for {name!r}: {node.get_name()} has no such parameter "
            "(`ros2 param list` names them)"
        )


def read_config(node: Node, cls, overrides: dict | None = None):
    """Build `cls` from the node's parameters (with `overrides` by name); raises
    ConfigError/ValueError."""
    values = {}
    for spec in param_specs(cls):
        try:
            values[spec.name] = node.get_parameter(spec.name).value
        except ParameterUninitializedException:  # a string array nobody set: its default
            values[spec.name] = spec.default
    values.update(overrides or {})
    return cls.from_params(coerce_params(cls, values))


def check_choices(cls, params) -> str | None:
    """The reason a parameter change breaks a field's choices, or None."""
    choices = {s.name: s.choices for s in param_specs(cls) if s.choices}
    for p in params:
        if p.name in choices and p.value not in choices[p.name]:
            return f"{p.name} must be one of {', '.join(choices[p.name])}, got {p.value!r}"
    return None


def run_node(factory, args=None, threads: int = 1, interrupted_while_starting=None) -> int:
    """init, build the node (one-line error for bad parameters), spin, shut down cleanly.

    Ctrl-C (SIGINT) or SIGTERM at any moment, while the node is still being built (it joins
    the ROS graph early in `Node.__init__`), while it spins or while it is torn down, ends it
    without a traceback: exit code 0, or what the node's `on_interrupt(130 | 143)` says (the
    evolution node: 130 / 143 when its run was cut short). A signal before the node is built
    exits 0, or with `interrupted_while_starting(130 | 143)` when given (a node with a run).
    Whatever happens, the process is gone STOP_DEADLINE seconds after the first signal
    (`lifecycle.stop_within`: one line and every thread's stack if something held it up).
    """
    node = executor = None
    # Every node runs callbacks on more than one thread (its executor and the lockstep's, or an
    # executor's pool). A thread woken by a message waits for the GIL until the running thread
    # blocks or the switch interval ends: 5 ms by default, as long as a whole lockstep step.
    # With use_sim_time every node takes a /clock message each step on its main executor, and
    # at 5 ms a generation through the nodes took 1.39-1.45x the time without sim time; at
    # 0.5 ms, 0.99-1.24x (2026-12-15, quiet machine, docs/performance.md).
    sys.setswitchinterval(SWITCH_INTERVAL)
    problem = domain_id_problem(os.environ.get("ROS_DOMAIN_ID"))
    if problem:  # before anything joins a graph (Fast DDS's own errors would follow)
        print(f"error: {problem}", file=sys.stderr, flush=True)
        return 2
    # rclpy's own handlers shut the context down and then call these (the handlers installed
    # before rclpy.init): the first signal names the exit code, whichever way the shutdown
    # reaches the code below (a KeyboardInterrupt, or an RCLError of the invalid context).
    received: list[int] = []
    record_and_interrupt(
        received, STOP_DEADLINE, (lambda c: c) if interrupted_while_starting else (lambda c: 0)
    )
    try:
        try:
            rclpy.init(args=args)
        except (
            RuntimeError
        ) as exc:  # rcl refuses the --ros-args (e.g. `-p name:=` without a value)
            reason = str(exc).split(", at /")[0].replace("\n", " ")
            print(f"error: bad command line: {reason}", file=sys.stderr, flush=True)
            return 2
        # A Ctrl-C / SIGTERM held since the process started (`<package>/entry.py`,
        # fluidfish.lifecycle) lands here, now
        # that rclpy's handlers are in place: the build below stays interruptible.
        release_signals()
        built = _build(factory)
        if isinstance(built, int):
            return built
        node = built
        # Everything built so far (rclpy, numpy, numba, the engine: some 10^5-10^6 objects)
        # lives as long as the process: out of the collector's reach, so that its full
        # collections, which the lockstep's allocations trigger, no longer walk them.
        gc.freeze()
        try:
            if not rclpy.ok():  # SIGTERM, delivered at the release: rclpy shut the context down
                raise ExternalShutdownException()
            # Built here, inside the guard: a signal just after the node's build shuts the
            # context down under the executor's constructor (RCLError, "failed to create
            # guard_condition"), which is an interruption like any other.
            executor = MultiExecutor(num_threads=threads) if threads > 1 else SingleExecutor()
            executor.add_node(node)
            executor.spin()
        except RuntimeError:  # RCLError: the context went away under the wait set
            if rclpy.ok():
                raise
            raise ExternalShutdownException() from None
        if hasattr(node, "on_interrupt"):
            # spin() also returns (rather than raising) when SIGTERM shut the context down
            # between two waits; the node says whether its run had finished.
            return node.on_interrupt(interrupt_code(received, 143))
        return getattr(node, "exit_code", 0)
    except (KeyboardInterrupt, ExternalShutdownException) as exc:
        code = interrupt_code(received, 130 if isinstance(exc, KeyboardInterrupt) else 143)
        if node is None:
            return interrupted_while_starting(code) if interrupted_while_starting else 0
        return (
            node.on_interrupt(code)
            if hasattr(node, "on_interrupt")
            else getattr(node, "exit_code", 0)
        )
    finally:
        try:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
        except (KeyboardInterrupt, ExternalShutdownException):
            pass  # a second Ctrl-C during teardown: the process is ending anyway
        except RuntimeError:
            pass  # RCLError "rcl_shutdown already called": a signal shut the context down first
        finally:
            # Always, also when a signal already shut the context down (rclpy's own handler
            # does that, and try_shutdown then leaves the handlers installed).
            uninstall_signal_handlers()
            _release_pool(executor)


def _build(factory):
    """The node `factory` builds, or the exit code 2 of a one-line refusal: bad parameters, or a
    StartupError (e.g. a results folder that cannot be used). A signal that shut the context
    down mid-build is an interruption (ExternalShutdownException); anything else is a bug, and
    its traceback says where."""
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

    try:
        return factory()
    except KeyboardInterrupt:
        raise
    except Exception as exc:
        if not rclpy.ok():  # SIGTERM shut the context down mid-build (whatever it broke)
            raise ExternalShutdownException() from None
        if isinstance(
            exc, (InvalidParameterValueException, InvalidParameterTypeException, ConfigError)
        ):
            print(f"error: bad parameter: {exc}".replace("\n", " "), file=sys.stderr, flush=True)
            return 2
        if isinstance(exc, StartupError):
            print(f"error: {exc}", file=sys.stderr, flush=True)
            return 2
        raise


def _release_pool(executor) -> None:
    """Tell the worker threads of a multi-threaded executor's pool to end. The interpreter's
    exit wakes only the pool threads it registered, and a Ctrl-C landing inside the pool's
    `submit`, between a new thread's start and its registration, leaves that thread waiting on
    the pool's queue for ever, and the exit joining it (seen once in the any-moment signal
    test: the stop deadline ended it 10 s later). A None on the queue ends every worker."""
    pool = getattr(executor, "_executor", None)
    if pool is None:
        return
    try:
        pool.shutdown(wait=False, cancel_futures=True)
    except Exception:  # noqa: BLE001 - the process is ending; the deadline still holds
        pass
