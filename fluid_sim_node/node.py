"""The `fluid_sim` node: the physics core behind ROS 2 topics, a service and an action.

Graph (names relative, so `--ros-args -r __ns:=/w0` moves a whole worker):

=======================  =====================================  ==================================
name                     type                                   what
=======================  =====================================  ==================================
/clock                   rosgraph_msgs/Clock                    sim time, every step
joint_states             sensor_msgs/JointState                 every step; "fish{k}/joint{i}"
joint_commands (sub)     msgs_spec/JointCommands                targets, rad, fish-major (N x n),
                                                                for one episode, step and stamp
fish_poses               geometry_msgs/PoseArray                every body of every fish (COM)
fluid_forces             msgs_spec/FluidForces                  buoyancy, drag, drag torque/body
markers                  visualization_msgs/MarkerArray         boxes for RViz / Foxglove
robot_description        std_msgs/String (transient local)      the fish as a URDF (body.py),
                                                                again when its body changes
reset_episode (srv)      msgs_spec/srv/ResetEpisode             start pose, t = 0
run_episode (action)     msgs_spec/action/RunEpisode            reset + one lockstep episode
                                                                (feedback: step, best x, at most
                                                                every 30 steps and every 0.25 s)
=======================  =====================================  ==================================

Lockstep: during an episode the node publishes the state of step t and advances to t + 1 only
when one valid command has arrived after it: one that answers that state (its episode, step
and stamp), so a stale command or another publisher's is refused. The episode runs on an
action-server thread that
takes the commands itself from the one subscription of a helper node in no executor
(`fluid_sim_lockstep`, `fluidfish.node.MessageTaker`); services and parameters stay served by the
main executor meanwhile; a command outside an episode, of the wrong length
or with NaN/inf is refused with a warning and changes nothing. No command within
`step_timeout` s aborts the episode with a clear error. Poses, forces and markers are built
only when someone subscribes (every `stream_every` steps): they cost more than the physics.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time as RosTime
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from fluidfish import cdr, timeline, trace
from fluidfish.node import (
    COMMAND_QOS,
    LOCKSTEP_QOS,
    MessageTaker,
    check_choices,
    declare_config,
    instance_id,
    lockstep_helper,
    owner_refusal,
    read_config,
    run_node,
)
from msgs_spec.action import RunEpisode
from msgs_spec.msg import EpisodeResult, FluidForces, JointCommands
from msgs_spec.srv import ResetEpisode

from . import streams
from .config import ConfigError, SimNodeConfig
from .engines import open_world
from .task import SwimTask

__all__ = ["FluidSimNode", "main"]

#: s a running episode is given to leave its loop when the node is destroyed
EPISODE_LEAVES_S = 5.0


class _ShuttingDown(Exception):
    """The process is stopping under a running episode (see `_execute`)."""


#: s without an answer to the first state of an episode before it is sent again.
#: robot_description's QoS, robot_state_publisher's: reliable, transient local, the last one.
DESCRIPTION_QOS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
RESEND_FIRST_STATE_S = 0.5
#: The episode action's feedback (step, best x): at most every FEEDBACK_STEPS steps and every
#: FEEDBACK_PERIOD_S s of wall time. Each feedback wakes the action client's executor (~1 ms of
#: its process's CPU in rclpy); by steps alone a MuJoCo episode sent 10 in 0.3 s.
FEEDBACK_STEPS = 30
FEEDBACK_PERIOD_S = 0.25


@dataclass
class _Episode:
    """The episode being run. Read and written on the lockstep thread only: the action's
    execute thread, which also takes the commands (`_on_command`) and publishes each state
    (`_publish_state`); so no lock guards it."""

    episode: int  # the goal's episode_id
    task: SwimTask
    step: int = 0  # steps taken
    awaiting: bool = True  # a state is out, waiting for the command that answers it
    done: bool = False
    error: str | None = None  # why the episode failed (timeout), or None
    last_command: float = field(default_factory=time.monotonic)
    last_feedback: int = 0  # the step of the last action feedback
    last_feedback_at: float = field(default_factory=time.monotonic)  # ... and when
    stamp: tuple[int, int] = (0, 0)  # (sec, nanosec) of the state awaiting its command
    controllers: set = field(default_factory=set)  # senders of this episode's joint commands


# ---------------------------------------------------------------- the node
class FluidSimNode(Node):
    """Wraps a world (`open_world`, either engine); see the module docstring for the graph."""

    def __init__(self) -> None:
        super().__init__("fluid_sim")
        self.instance_id = instance_id()
        declare_config(self, SimNodeConfig)
        self.config: SimNodeConfig = read_config(self, SimNodeConfig)
        self.world = open_world(self.config.sim_config())
        self._lock = threading.Lock()
        self._running = False
        self._stopping = False  # set by destroy_node: the episode thread leaves its loop
        self._episode: _Episode | None = None

        # Relative: /clock in the root namespace, /w0/clock for a worker in /w0 (remap
        # /clock:=/w0/clock for its use_sim_time nodes), so workers never share one clock.
        self.clock_pub = self.create_publisher(Clock, "clock", LOCKSTEP_QOS)
        # The simulator is the clock's source. With use_sim_time its own ROS clock follows the
        # steps directly (set where /clock is published), not through a subscription to /clock:
        # that woke the main executor every step, whose threads then took the GIL from the
        # lockstep (measured on a quiet machine: a generation 6-12x slower, once > 120 s).
        for sub in list(self.subscriptions):
            if sub.msg_type is Clock:  # the TimeSource's (this node subscribes to no other)
                self.destroy_subscription(sub)
        self.state_pub = self.create_publisher(JointState, "joint_states", LOCKSTEP_QOS)
        self.pose_pub = self.create_publisher(PoseArray, "fish_poses", 10)
        self.force_pub = self.create_publisher(FluidForces, "fluid_forces", 10)
        self.marker_pub = self.create_publisher(MarkerArray, "markers", 10)
        # The body as robot_state_publisher offers it: the URDF text, latched for late joiners
        # (RViz's RobotModel, Foxglove's URDF panel); published again when the body changes.
        self.description_pub = self.create_publisher(String, "robot_description", DESCRIPTION_QOS)
        self._description = ""
        # Depth 10, not 1: with depth 1 a malformed command from any other publisher evicts the
        # controller's valid one before it is read, and the episode stalls. Lockstep needs no
        # depth 1 here: exactly one command per published state is consumed, extras are refused.
        # The per-step path lives on a helper node in no executor: its one subscription is
        # taken directly by the episode's thread (MessageTaker). Spinning the main node
        # (parameter services, action server, QoS event handlers) costs ~0.8 ms a wake-up in
        # rclpy, more than the physics step; even a private executor rebuilds its wait set at
        # every wake-up (a ping-pong round trip: 0.45 ms through executors, 0.18 ms without).
        self._lockstep_node = lockstep_helper(self)
        # Raw: the states go out and the commands come in as CDR bytes (fluidfish.cdr), not
        # through rclpy's message conversion (a ping-pong round trip 0.10-0.15 ms against
        # 0.24-0.31 ms typed, `make bench`).
        self._command_sub = self._lockstep_node.create_subscription(
            JointCommands,
            self.resolve_topic_name("joint_commands"),
            self._on_command,
            COMMAND_QOS,
            raw=True,
        )
        self._commands = MessageTaker(
            self._command_sub, self.context, woke=trace.SIM_WOKE, took=trace.SIM_TOOK
        )
        self._lockstep_lock = threading.Lock()  # held by whoever takes commands
        self.create_service(ResetEpisode, "reset_episode", self._on_reset)
        self._action = ActionServer(
            self,
            RunEpisode,
            "run_episode",
            execute_callback=self._execute,
            goal_callback=self._on_goal,
            cancel_callback=lambda _: CancelResponse.ACCEPT,
            callback_group=MutuallyExclusiveCallbackGroup(),
        )
        # Wall time (steady), not the node's ROS clock: it is about idle time between episodes,
        # when sim time (which only moves with the steps) stands still.
        self.create_timer(0.1, self._drain_idle, clock=RosClock(clock_type=ClockType.STEADY_TIME))
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._prepare_messages()
        trace.start("simulator")
        self.get_logger().info(
            f"fluid_sim ready (instance {self.instance_id:016x}): {self.config.batch_size} fish x "
            f"{self.config.joints} joints, "
            f"rho = {self.config.fluid_density} kg/m^3, drag model {self.config.drag_model}, "
            f"engine {self.config.engine}"
        )

    # ------------------------------------------------------------ parameters
    def _on_set_parameters(self, params) -> SetParametersResult:
        reason = check_choices(SimNodeConfig, params)
        if reason:
            return SetParametersResult(successful=False, reason=reason)
        with self._lock:
            if self._running:
                return SetParametersResult(
                    successful=False,
                    reason="an episode is running; change parameters between episodes",
                )
            refused = owner_refusal(self, self.config.run_owner, params, "simulator")
            if refused:
                return SetParametersResult(successful=False, reason=refused)
            try:
                new = read_config(self, SimNodeConfig, {p.name: p.value for p in params})
            except (ConfigError, ValueError, TypeError) as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            if new.sim_config() != self.config.sim_config():
                try:
                    world = open_world(new.sim_config())
                except Exception as exc:  # noqa: BLE001 - the engine refused the model: keep the old world
                    return SetParametersResult(
                        successful=False, reason=f"cannot build the world: {exc}"
                    )
                self.world.close()
                self.world = world
            changed = (
                new.sim_config() != self.config.sim_config() or new.steps != self.config.steps
            )
            self.config = new
            self._prepare_messages()
        if changed:
            self.get_logger().info(
                f"configured by {new.run_owner or 'a parameter set'}: {new.batch_size} fish x "
                f"{new.joints} joints, rho = {new.fluid_density} kg/m^3, drag model "
                f"{new.drag_model}, engine {new.engine}, {new.steps} steps of "
                f"{new.time_step:.6g} s"
            )
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------ messages
    def _prepare_messages(self) -> None:
        description = self.config.description
        if description != self._description:
            self._description = description
            self.description_pub.publish(String(data=description))
        N = self.world.N
        self._joint_names = streams.joint_names(N, self.world.joint_names)
        self._body_names = streams.body_names(N, [link.name for link in self.world.body.links])
        # frame "world"; the step is the stamp on the run's timeline (t0 + step x dt), not a label.
        self._state_writer = cdr.JointStateWriter(self._joint_names, "world")
        self._state_msg = b""  # the last state published (resent while step 0 is unanswered)
        self._step = 0  # the step of the state last published, on the episode's clock
        self._t0_ns = 0

    def _stamp(self) -> Time:
        """Sim time of the current step on the run's timeline (fluidfish.timeline: episode k
        in the window a recorded bag gives generation k, so live stamps equal the bag's)."""
        ns = timeline.step_ns(self._t0_ns, self._step, self.config.time_step)
        sec, nanosec = timeline.sec_nanosec(ns)
        return Time(sec=sec, nanosec=nanosec)

    def _publish_state(self, step: int, final: bool = False) -> None:
        """Publish the state of `step`. The final state goes to /clock and the streams only: a
        joint_states message asks the controller for a command, and none is due after the last."""
        if trace.ON and not final:
            trace.point(trace.SIM_PUBLISHES)
        stamp = self._stamp()
        self.clock_pub.publish(cdr.clock(stamp.sec, stamp.nanosec))
        clock = self.get_clock()
        if clock.ros_time_is_active:
            clock.set_ros_time_override(RosTime(seconds=stamp.sec, nanoseconds=stamp.nanosec))
        ep = self._episode
        if ep is not None:
            ep.stamp = (stamp.sec, stamp.nanosec)  # what the answering command must carry
        if final:
            self._publish_streams(stamp, step)
            return
        self._state_msg = self._state_writer.pack(
            stamp.sec,
            stamp.nanosec,
            self.world.joint_angles().ravel(),
            self.world.joint_velocities().ravel(),
        )
        self.state_pub.publish(self._state_msg)
        if trace.ON:
            trace.point(trace.SIM_PUBLISHED)
        if step % self.config.stream_every == 0:
            self._publish_streams(stamp, step)

    def _publish_streams(self, stamp: Time, step: int) -> None:
        """Poses, fluid forces and markers, built (by `streams`, shared with the recorder) only
        for the streams someone subscribes to."""
        want_poses = self.pose_pub.get_subscription_count() > 0
        want_forces = self.force_pub.get_subscription_count() > 0
        want_markers = self.marker_pub.get_subscription_count() > 0
        if not (want_poses or want_forces or want_markers):
            return
        t_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        pos, quat = self.world.body_positions(), self.world.body_orientations()
        if want_poses:
            self.pose_pub.publish(streams.pose_array(t_ns, pos, quat))
        if want_forces:
            self.force_pub.publish(
                streams.fluid_forces(t_ns, self._body_names, *self.world.fluid_forces())
            )
        if want_markers:
            self.marker_pub.publish(
                streams.markers(
                    t_ns,
                    pos,
                    quat,
                    self.world.box_sizes,
                    self.config.marker_lane_spacing,
                    clear=step == 0,
                )
            )

    # ------------------------------------------------------------ commands (the per-step path)
    def _on_command(self, raw: bytes) -> None:
        """One joint command, as the CDR bytes of a msgs_spec/JointCommands (fluidfish.cdr)."""
        try:
            stamp, episode, step, fish, joints, data, sender = cdr.read_joint_commands(raw)
        except cdr.CDRError as exc:
            self.get_logger().warning(f"refused joint command: {exc}", throttle_duration_sec=1.0)
            return
        ep = self._episode
        if ep is not None and episode == ep.episode:
            # Whoever answers this episode, valid or not: the result names them, and a run
            # that bound this worker to one controller stops on a second (evolution node).
            ep.controllers.add(sender)
        N, n = self.world.N, self.world.n
        if data.size != N * n or (fish, joints) != (N, n):
            self.get_logger().warning(
                f"refused joint command: {data.size} values for {fish} fish x {joints} joints, "
                "expected "
                f"{N * n} ({N} fish x {n} joints)",
                throttle_duration_sec=1.0,
            )
            return
        if not np.all(np.isfinite(data)):
            self.get_logger().warning(
                "refused joint command: NaN or inf values", throttle_duration_sec=1.0
            )
            return
        if ep is None or not ep.awaiting or ep.done:
            self.get_logger().warning(
                "refused joint command: no episode step is waiting for one",
                throttle_duration_sec=1.0,
            )
            return
        if (episode, step) != (ep.episode, ep.step) or stamp != ep.stamp:
            self.get_logger().warning(
                f"refused joint command for episode {episode} step {step} (stamp "
                f"{stamp[0]}.{stamp[1]:09d}): "
                f"waiting for episode {ep.episode} step {ep.step} (stamp "
                f"{ep.stamp[0]}.{ep.stamp[1]:09d}); "
                "a stale command, or another publisher on this topic",
                throttle_duration_sec=1.0,
            )
            return
        ep.awaiting = False
        task = ep.task
        if trace.ON:
            trace.point(trace.SIM_CHECKED)
        task.step(data.reshape(N, n))  # a diverging fish is flagged in the task, not raised
        if trace.ON:
            trace.point(trace.SIM_STEPPED)
        ep.step = task.t
        self._step = task.t
        ep.last_command = time.monotonic()
        if task.done:
            self._publish_state(task.t, final=True)
            ep.done = True
            return
        ep.awaiting = True
        self._publish_state(ep.step)

    # ------------------------------------------------------------ service and action
    def _on_reset(self, request, response):
        with self._lock:
            if self._running:
                response.success, response.message = (
                    False,
                    "an episode is running; wait for it or cancel it",
                )
                return response
            self.world.reset()
            self._step = 0
        response.success, response.message = True, f"reset: {self.world.N} fish at the start pose"
        return response

    def _on_goal(self, goal) -> GoalResponse:
        with self._lock:
            if self._running:
                self.get_logger().warning(
                    f"refused episode {goal.episode_id}: another episode is running"
                )
                return GoalResponse.REJECT
            self._running = True
        return GoalResponse.ACCEPT

    def _take_command(self, timeout_s: float) -> None:
        """Take the next joint command (waiting up to timeout_s) and handle it, if one came."""
        msg = self._commands.take(timeout_s)
        if msg is not None:
            self._on_command(msg)

    def _drain_idle(self) -> None:
        """Timer: between episodes, take (and refuse) commands nobody asked for."""
        if self._lockstep_lock.acquire(blocking=False):
            try:
                self._take_command(0)
            except RuntimeError:  # the context is going away: the process is stopping
                pass
            finally:
                self._lockstep_lock.release()

    def _wait_for_a_controller(self) -> None:
        """The first state is published once: wait (up to step_timeout) until a controller is
        matched both ways, else a state sent before DDS has matched the two ends (a loaded
        machine, a pair just started) is lost and the episode times out. No episode is set yet,
        so a command arriving meanwhile is refused as stale."""
        deadline = time.monotonic() + self.config.step_timeout
        while (
            (
                self.state_pub.get_subscription_count() == 0
                or self._command_sub.get_publisher_count() == 0
            )
            and time.monotonic() < deadline
            and not self._stopping
        ):
            self._take_command(0.01)

    def _feedback(self, handle, ep: _Episode) -> None:
        """The action's feedback, at most every FEEDBACK_STEPS steps and FEEDBACK_PERIOD_S s
        (each one wakes the evolution node's executor)."""
        if (
            ep.step - ep.last_feedback >= FEEDBACK_STEPS
            and time.monotonic() - ep.last_feedback_at >= FEEDBACK_PERIOD_S
        ):
            ep.last_feedback, ep.last_feedback_at = ep.step, time.monotonic()
            handle.publish_feedback(
                RunEpisode.Feedback(
                    step=ep.step,
                    best_x=float(self.world.forward_displacement().max()),
                    simulator=self.instance_id,
                )
            )

    def _execute(self, handle):
        """Run one episode on this thread, spinning the private lockstep executor until the last
        step (or a timeout, a cancel, a physics failure). Services and parameters stay served by
        the main executor's other threads meanwhile (and refuse changes while this runs)."""
        if trace.ON:
            trace.point(trace.SIM_GOAL)
        goal = handle.request
        result = RunEpisode.Result()
        result.result.simulator = self.instance_id  # every result says whose it is
        steps = goal.steps or self.config.steps
        with self._lockstep_lock:
            try:
                for _ in range(2 * COMMAND_QOS.depth):  # stale commands: refused before step 0
                    self._take_command(0)
                task = SwimTask(self.world, steps)  # resets the world: eq. 11 from t = 0
                self._step = 0
                self._t0_ns = timeline.episode_start_ns(
                    goal.episode_id, timeline.window_ns(steps, self.config.time_step)
                )
                self._wait_for_a_controller()
                self._episode = ep = _Episode(goal.episode_id, task)
                # Feedback at step 0, before the first state: the run learns on its first
                # message which simulator took its goal (a second one in the namespace took it
                # too, and says so by its own id).
                handle.publish_feedback(
                    RunEpisode.Feedback(step=0, best_x=0.0, simulator=self.instance_id)
                )
                self._publish_state(0)
                resent = time.monotonic()
                while not ep.done:
                    try:
                        self._take_command(0.05)
                    except Exception:
                        # Ctrl-C / SIGTERM shut the context down under the spin or a publish
                        # (ExternalShutdownException, RCLError "context is invalid"): stop quietly.
                        if self.context.ok():
                            raise
                        self._stopping = True
                    if self._stopping:  # the process is shutting down: no more publishing
                        raise _ShuttingDown()
                    if ep.done:
                        break
                    if handle.is_cancel_requested:
                        handle.canceled()
                        result.success, result.message = (
                            False,
                            f"episode {goal.episode_id} canceled at step {ep.step}",
                        )
                        return result
                    if (
                        ep.step == 0
                        and ep.awaiting
                        and time.monotonic() - resent > RESEND_FIRST_STATE_S
                    ):
                        # The match check above counts any subscriber (a `ros2 topic echo` too),
                        # so the first state can still go out before the controller's
                        # subscription matched and be lost. It is resent until answered; the
                        # controller answers a repeated stamp with the same command.
                        self.state_pub.publish(self._state_msg)
                        resent = time.monotonic()
                    if time.monotonic() - ep.last_command > self.config.step_timeout:
                        ep.error = (
                            f"episode {ep.episode}: timeout, no joint command for step {ep.step} "
                            "within "
                            f"{self.config.step_timeout} s (is the controller running and "
                            "subscribed to "
                            f"{self.resolve_topic_name('joint_states')}?)"
                        )
                        break
                    self._feedback(handle, ep)
                if ep.error:
                    self.get_logger().error(ep.error)
                    handle.abort()
                    result.success, result.message = False, ep.error
                    return result
                handle.succeed()
                result.success, result.message = (
                    True,
                    f"episode {goal.episode_id}: {ep.step} steps",
                )
                result.result = EpisodeResult(
                    episode_id=goal.episode_id,
                    steps=ep.step,
                    fitness=task.fitness.tolist(),
                    distance=task.distance.tolist(),
                    diverged=task.diverged.tolist(),
                    simulator=self.instance_id,
                    controllers=sorted(ep.controllers),
                )
                return result
            except Exception:
                # Ctrl-C / SIGTERM can shut the context down at any point of the episode (the
                # stale-command drain, a publish, the feedback): end it quietly, no traceback.
                if self.context.ok() and not self._stopping:
                    raise
                try:
                    handle.abort()
                except Exception:  # noqa: BLE001 - the action server may be gone already
                    pass
                result.success, result.message = False, "fluid_sim is shutting down"
                return result
            finally:
                self._episode = None
                with self._lock:
                    self._running = False

    def destroy_node(self) -> None:
        # Let a running episode leave its loop (<= one 50 ms spin) before its publishers go.
        self._stopping = True
        if self._lockstep_lock.acquire(timeout=EPISODE_LEAVES_S):
            self._lockstep_lock.release()
        self._commands.destroy()
        self._lockstep_node.destroy_node()
        super().destroy_node()


def main(args=None) -> int:
    """`ros2 run fluid_sim_node fluid_sim_node`."""
    return run_node(FluidSimNode, args, threads=2)


if __name__ == "__main__":
    raise SystemExit(main())
