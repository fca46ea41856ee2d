"""The `ann_controller` node: one network per fish, a command for every joint state.

=======================  =====================================  ==================================
name                     type                                   what
=======================  =====================================  ==================================
joint_states (sub)       sensor_msgs/JointState                 theta, omega of N fish x n joints
joint_commands           msgs_spec/JointCommands                targets, rad, fish-major (N x n),
                                                                with the answered state's episode,
                                                                step and stamp
set_genomes (srv)        msgs_spec/srv/SetGenomes               one genome per fish, for an episode
=======================  =====================================  ==================================

Genomes are checked as a whole: one bad genome refuses the call with the reason and the
previous genomes stay. They are set for one episode (`episode_id`, `steps`): the commands carry
that episode and the step of the state they answer (0 for the start pose, counted per state),
so the simulator can refuse every other command. New genomes are refused while that episode
runs (after its first state and before its last step), unless no state came for
`IDLE_EPISODE_S` s (the episode was abandoned). A joint state whose size does not match the
genomes held is refused with a warning (no command: the simulator then times out with a clear
message).

Threads: `set_genomes` runs on the main executor, the joint states on the lockstep thread. They
share one reference, `_active` (network, episode, command message, answered count), which
set_genomes replaces in one assignment: a state is answered wholly with the old genomes or
wholly with the new ones, never a mix.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import JointState

from fluidfish import cdr, trace
from fluidfish.node import (
    LOCKSTEP_QOS,
    MessageTaker,
    declare_config,
    instance_id,
    lockstep_helper,
    owner_refusal,
    read_config,
    run_node,
)
from msgs_spec.msg import JointCommands
from msgs_spec.srv import SetGenomes

from .config import ControllerConfig
from .genome import GenomeError, GenomeLayout
from .kernels import NetworkKernel
from .network import Network

__all__ = ["ControllerNode", "main", "IDLE_EPISODE_S"]

#: s the hot path's thread is given to stop when the node is destroyed
HOT_THREAD_JOIN_S = 2.0

#: s without a joint state after which a started episode counts as abandoned (new genomes
#: accepted).
IDLE_EPISODE_S = 2.0


@dataclass
class _Active:
    """The genomes of one episode and what the lockstep thread has answered of it."""

    network: Network
    kernel: NetworkKernel  # the same networks compiled (what each step runs)
    episode: int
    steps: int  # 0 = length not known
    command: cdr.JointCommandsWriter
    answered: int = 0  # joint states answered (the next state's step)
    last_state: float = field(default_factory=time.monotonic)
    last_stamp: tuple[int, int] | None = None  # (sec, nanosec) of the last state answered
    last_command: bytes = b""  # the answer to it

    def running(self) -> bool:
        return (
            self.steps > 0
            and 0 < self.answered < self.steps
            and time.monotonic() - self.last_state < IDLE_EPISODE_S
        )


class ControllerNode(Node):
    """Runs the batched network on every joint state; see the module docstring."""

    def __init__(self) -> None:
        super().__init__("ann_controller")
        self.instance_id = instance_id()
        declare_config(self, ControllerConfig)
        self.config: ControllerConfig = read_config(self, ControllerConfig)
        self._active: _Active | None = None
        # The per-step path (joint_states in, joint_commands out) runs on a helper node in no
        # executor, its states taken directly on a thread of its own (MessageTaker): a wake-up
        # of the main node (parameter services, set_genomes, QoS event handlers) costs rclpy
        # ~0.25 ms, a fifth of a lockstep step, and even a private executor rebuilds its wait
        # set at every wake-up.
        self._hot = lockstep_helper(self)
        self.cmd_pub = self._hot.create_publisher(
            JointCommands, self.resolve_topic_name("joint_commands"), LOCKSTEP_QOS
        )
        # Raw: states in and commands out as CDR bytes (fluidfish.cdr), without rclpy's message
        # conversion (60 joint-name strings a state for 30 fish).
        self._states = MessageTaker(
            self._hot.create_subscription(
                JointState,
                self.resolve_topic_name("joint_states"),
                self._on_state,
                LOCKSTEP_QOS,
                raw=True,
            ),
            self.context,
            woke=trace.CTL_WOKE,
            took=trace.CTL_TOOK,
        )
        self._state_reader = cdr.JointStateReader()
        # The compiled network loads (from numba's cache, or compiles) now, not at an
        # episode's first state: the simulator would wait on it.
        n = self.config.joints
        NetworkKernel(Network(n, GenomeLayout(n).random(np.random.default_rng(0), 1))).targets(
            np.zeros(n), np.zeros(n)
        )
        self._hot_stop = False
        # Not a daemon: the interpreter's exit waits for it (it leaves within 0.1 s of the
        # context's shutdown, which run_node always does). A daemon thread still inside the
        # C++ wait when the interpreter finalised aborted the process ("terminate called
        # without an active exception", exit -6): 2 in 30 Ctrl-Cs sent as the node joined the
        # graph, 0 in 80 since.
        self._hot_thread = threading.Thread(target=self._spin_hot, name="lockstep")
        self.create_service(SetGenomes, "set_genomes", self._on_set_genomes)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        # Started last: a Ctrl-C during the build above leaves no thread spinning inside rclpy's
        # C++ executor while the process exits (that aborted it: "terminate called without an
        # active exception", 2-3 in 30 Ctrl-Cs 0.4 s after start).
        self._hot_thread.start()
        trace.start("controller")
        self.get_logger().info(
            f"ann_controller ready (instance {self.instance_id:016x}) for "
            f"{self.config.joints}-joint fish; waiting for genomes"
        )

    def _spin_hot(self) -> None:
        while not self._hot_stop and self.context.ok():
            try:
                msg = self._states.take(0.1)
            except (ExternalShutdownException, RuntimeError):
                break  # the context went away under the wait: the process is stopping
            if msg is not None:
                try:
                    self._on_state(msg)
                except RuntimeError:
                    if self.context.ok():
                        raise
                    break  # a publish raced the shutdown

    def destroy_node(self) -> None:
        self._hot_stop = True
        self._hot_thread.join(HOT_THREAD_JOIN_S)
        if not self._hot_thread.is_alive():
            self._states.destroy()
        self._hot.destroy_node()
        super().destroy_node()

    def _on_set_parameters(self, params) -> SetParametersResult:
        refused = owner_refusal(self, self.config.run_owner, params, "controller")
        if refused:
            return SetParametersResult(successful=False, reason=refused)
        active = self._active
        if active is not None and active.running():
            return SetParametersResult(
                successful=False,
                reason=f"episode {active.episode} is running (step {active.answered} of "
                f"{active.steps}); change parameters between episodes",
            )
        try:
            new = read_config(self, ControllerConfig, {p.name: p.value for p in params})
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if active is not None and new.joints != active.network.layout.joints:
            self._active = None  # genomes of another body; new ones must come through set_genomes
            self.get_logger().info(f"joints changed to {new.joints}: genomes cleared")
        self.config = new
        return SetParametersResult(successful=True)

    def _on_set_genomes(self, request, response):
        response.controller = self.instance_id
        n = self.config.joints
        active = self._active
        if active is not None and active.running():
            response.success = False
            response.message = (
                f"refused, previous genomes kept: episode {active.episode} is running "
                f"(step {active.answered} of {active.steps}); set genomes between episodes"
            )
            self.get_logger().warning(response.message, throttle_duration_sec=1.0)
            return response
        if not request.genomes:
            response.success, response.message = False, "no genomes given"
            return response
        try:
            for k, g in enumerate(request.genomes):
                if g.joints not in (0, n):
                    raise GenomeError(
                        f"genome {k} is for a {g.joints}-joint fish, this controller drives {n} "
                        "joints"
                    )
            values = [np.asarray(g.values, dtype=float) for g in request.genomes]
            lengths = {v.size for v in values}
            if len(lengths) != 1:
                bad = next(k for k, v in enumerate(values) if v.size != GenomeLayout(n).size)
                raise GenomeError(
                    f"genome {bad} has {values[bad].size} values but a {n}-joint fish needs "
                    f"{GenomeLayout(n).size}"
                )
            network = Network(n, np.stack(values), self.config.target_limit_deg)
        except GenomeError as exc:
            response.success, response.message = False, f"refused, previous genomes kept: {exc}"
            self.get_logger().warning(response.message)
            return response
        command = cdr.JointCommandsWriter(
            request.episode_id, network.count, n, "world", sender=self.instance_id
        )
        self._active = _Active(  # one swap
            network, NetworkKernel(network), request.episode_id, request.steps, command
        )
        if trace.ON:
            trace.point(trace.CTL_GENOMES_SET)
        response.success = True
        response.message = f"{network.count} genomes set for episode {request.episode_id}"
        return response

    def _on_state(self, raw: bytes) -> None:
        """One joint state, as the CDR bytes of a sensor_msgs/JointState (fluidfish.cdr)."""
        active = self._active
        if active is None:
            self.get_logger().warning(
                "joint state received but no genomes set yet", throttle_duration_sec=2.0
            )
            return
        try:
            stamp, pos, vel = self._state_reader.read(raw)
        except cdr.CDRError as exc:
            self.get_logger().warning(f"refused joint state: {exc}", throttle_duration_sec=2.0)
            return
        if stamp == active.last_stamp:
            # The same state again (the simulator resends an unanswered first state, in case
            # it was published before this subscription matched): the same answer again.
            self.cmd_pub.publish(active.last_command)
            return
        if trace.ON:
            trace.point(trace.CTL_READ)
        net = active.network
        P, n = net.count, net.layout.joints
        if pos.size != P * n or vel.size != P * n:
            self.get_logger().warning(
                f"refused joint state: {pos.size} positions / {vel.size} velocities, expected "
                f"{P * n} "
                f"({P} genomes x {n} joints)",
                throttle_duration_sec=2.0,
            )
            return
        # Compiled, bit for bit `net.targets` (tests/test_compiled.py): 30 networks took 35-64 us
        # a step here, against 160-183 us in numpy, a fifth of a MuJoCo lockstep step
        # (docs/performance.md, "Where a lockstep step's time goes").
        targets = active.kernel.targets(pos, vel)
        if trace.ON:
            trace.point(trace.CTL_COMPUTED)
        command = active.command.pack(stamp[0], stamp[1], active.answered, targets)
        active.answered += 1
        active.last_state = time.monotonic()
        active.last_stamp = stamp
        active.last_command = command
        self.cmd_pub.publish(command)
        if trace.ON:
            trace.point(trace.CTL_PUBLISHED)


def main(args=None) -> int:
    """`ros2 run controller_node controller_node`."""
    return run_node(ControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
