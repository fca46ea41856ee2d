"""The `ann_controller` node: one network per fish, a command for every joint state.

=======================  =====================================  ==================================
name                     type                                   what
=======================  =====================================  ==================================
joint_states (sub)       sensor_msgs/JointState                 theta, omega of N fish x n joints
joint_commands           std_msgs/Float64MultiArray             targets, rad, fish-major (N x n)
set_genomes (srv)        msgs_spec/srv/SetGenomes               one genome per fish
=======================  =====================================  ==================================

Genomes are checked as a whole: one bad genome refuses the call with the reason and the
previous genomes stay. A joint state whose size does not match the genomes held is refused
with a warning (no command: the simulator then times out with a clear message).
"""
from __future__ import annotations

import array
import threading

import numpy as np
import rclpy
from msgs_spec.srv import SetGenomes
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from fluidfish.node import LOCKSTEP_QOS, declare_config, read_config, run_node

from .config import ControllerConfig
from .genome import GenomeError, GenomeLayout
from .network import Network

__all__ = ["ControllerNode", "main"]


class ControllerNode(Node):
    """Runs the batched network on every joint state; see the module docstring."""

    def __init__(self) -> None:
        super().__init__("ann_controller")
        declare_config(self, ControllerConfig)
        self.config: ControllerConfig = read_config(self, ControllerConfig)
        self.network: Network | None = None
        # The per-step path (joint_states in, joint_commands out) runs on a helper node spun by
        # a private executor on its own thread: a wake-up of the main node (parameter services,
        # set_genomes, QoS event handlers) costs rclpy ~0.25 ms, a fifth of a lockstep step.
        self._hot = rclpy.create_node("ann_controller_lockstep", namespace=self.get_namespace(),
                                      context=self.context, start_parameter_services=False)
        self.cmd_pub = self._hot.create_publisher(Float64MultiArray, "joint_commands", LOCKSTEP_QOS)
        self._hot.create_subscription(JointState, "joint_states", self._on_state, LOCKSTEP_QOS)
        self._hot_executor = SingleThreadedExecutor(context=self.context)
        self._hot_executor.add_node(self._hot)
        self._hot_thread = threading.Thread(target=self._spin_hot, name="lockstep", daemon=True)
        self._hot_thread.start()
        self.create_service(SetGenomes, "set_genomes", self._on_set_genomes)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._cmd = Float64MultiArray()
        self.get_logger().info(f"ann_controller ready for {self.config.joints}-joint fish; waiting for genomes")

    def _spin_hot(self) -> None:
        while self.context.ok():
            try:
                self._hot_executor.spin_once(timeout_sec=0.1)
            except (ExternalShutdownException, RuntimeError):
                break

    def destroy_node(self) -> None:
        self._hot_executor.shutdown()
        self._hot_thread.join(2.0)
        self._hot.destroy_node()
        super().destroy_node()

    def _on_set_parameters(self, params) -> SetParametersResult:
        try:
            new = read_config(self, ControllerConfig, {p.name: p.value for p in params})
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if self.network is not None and new.joints != self.network.layout.joints:
            self.network = None   # genomes of another body; new ones must come through set_genomes
            self.get_logger().info(f"joints changed to {new.joints}: genomes cleared")
        self.config = new
        return SetParametersResult(successful=True)

    def _on_set_genomes(self, request, response):
        n = self.config.joints
        if not request.genomes:
            response.success, response.message = False, "no genomes given"
            return response
        try:
            for k, g in enumerate(request.genomes):
                if g.joints not in (0, n):
                    raise GenomeError(f"genome {k} is for a {g.joints}-joint fish, this controller drives {n} joints")
            values = [np.asarray(g.values, dtype=float) for g in request.genomes]
            lengths = {v.size for v in values}
            if len(lengths) != 1:
                bad = next(k for k, v in enumerate(values) if v.size != GenomeLayout(n).size)
                raise GenomeError(f"genome {bad} has {values[bad].size} values but a {n}-joint fish needs "
                                  f"{GenomeLayout(n).size}")
            network = Network(n, np.stack(values), self.config.target_limit_deg)
        except GenomeError as exc:
            response.success, response.message = False, f"refused, previous genomes kept: {exc}"
            self.get_logger().warning(response.message)
            return response
        self.network = network
        self._prepare_command(network.count, n)
        response.success, response.message = True, f"{network.count} genomes set"
        return response

    def _prepare_command(self, fish: int, joints: int) -> None:
        self._cmd = Float64MultiArray()
        self._cmd.layout.dim = [MultiArrayDimension(label="fish", size=fish, stride=fish * joints),
                                MultiArrayDimension(label="joint", size=joints, stride=joints)]

    def _on_state(self, msg: JointState) -> None:
        net = self.network
        if net is None:
            self.get_logger().warning("joint state received but no genomes set yet", throttle_duration_sec=2.0)
            return
        P, n = net.count, net.layout.joints
        pos = np.frombuffer(msg.position, dtype=np.float64) if isinstance(msg.position, array.array) else np.asarray(msg.position, float)
        vel = np.frombuffer(msg.velocity, dtype=np.float64) if isinstance(msg.velocity, array.array) else np.asarray(msg.velocity, float)
        if pos.size != P * n or vel.size != P * n:
            self.get_logger().warning(
                f"refused joint state: {pos.size} positions / {vel.size} velocities, expected {P * n} "
                f"({P} genomes x {n} joints)", throttle_duration_sec=2.0)
            return
        targets = net.targets(pos.reshape(P, n), vel.reshape(P, n))
        self._cmd.data = array.array("d", targets.ravel().tobytes())
        self.cmd_pub.publish(self._cmd)


def main(args=None) -> int:
    """`ros2 run controller_node controller_node`."""
    return run_node(ControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
