"""What the evolution node gives out: `generation_stats` and `best_genome` every generation, the
bag of the run and its recorded episode streams (`/best/*`, or `/population/*` with
record_all), published live with the bag's own bytes, paced for watchers with watch_rate.

`RunOutputs.publish` is the generation loop's ROS observer (loop.optimize): the generation goes
into the bag first (whatever was published is recorded), then out on the topics.
"""

from __future__ import annotations

import functools
import sys
import time
from dataclasses import asdict
from pathlib import Path

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message

from fluid_sim_node.config import SimNodeConfig
from fluidfish import timeline
from fluidfish.interfaces import message_class
from msgs_spec.msg import GenerationStats, Genome

from ..loop import Generation
from ..recorder import TOPIC_TYPES, BagError, BagRecorder, package_versions
from ..watch import Pacer
from ..workers import RunFailed

__all__ = ["RunOutputs", "STATS_QOS", "BEST_QOS", "RECORD_QOS"]

STATS_QOS = QoSProfile(
    depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
BEST_QOS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)
#: The recorded episode streams go out in one burst per generation: a deep, reliable queue.
RECORD_QOS = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)

#: s the last statistics may take to reach every subscriber before the node goes away
ACKED_WAIT_S = 5.0
#: s a finished run gives its watchers beyond the last episode's paced length
WATCHERS_GRACE_S = 5.0
#: s between two looks for watchers, or at the pacer
POLL_S = 0.05
#: The episode streams of the bag that the run publishes itself (the rest are the sim's).
STREAMS = ("joint_states", "joint_commands", "fish_poses", "fluid_forces", "markers")


class RunOutputs:
    """The run's publishers, its bag and its pacer, for one EvolutionNode."""

    def __init__(self, node, config) -> None:
        if config.bag and Path(config.bag).exists() and not config.resume:
            raise BagError(
                f"bag {config.bag} already exists; choose another path (bags are never "
                "overwritten)"
            )
        self.node, self.config = node, config
        self.stats_pub = node.create_publisher(GenerationStats, "generation_stats", STATS_QOS)
        self.best_pub = node.create_publisher(Genome, "best_genome", BEST_QOS)
        self.recorder: BagRecorder | None = None
        self._record_pubs: dict = {}
        self.pacer = Pacer(config.watch_rate) if config.watch_rate > 0 else None
        self.window_ns = 0  # one episode window on the run's sim timeline (set by the node)

    def start_recording(self, sim_params: dict, ctl_params: dict, resume_at: int) -> None:
        """Open the bag with every parameter of the nodes (the physics to re-simulate with)."""
        c = self.config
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
            resume_at=resume_at if c.resume else None,
            record_all=c.record_all,
            lane_spacing=sim.marker_lane_spacing,
        )
        prefix = "/population/" if c.record_all else "/best/"
        for stream in STREAMS:
            self._publisher(prefix + stream, TOPIC_TYPES[stream])
        self.node.get_logger().info(f"recording into bag {c.bag} ({c.bag_storage})")

    def wait_for_watchers(self, cut_short) -> None:
        """Wait for `wait_for_watchers` subscribers on the statistics and every recorded stream,
        up to server_wait."""
        need = self.config.wait_for_watchers
        deadline = time.monotonic() + self.config.server_wait
        pubs = [self.stats_pub, *self._record_pubs.values()]
        while need and any(p.get_subscription_count() < need for p in pubs):
            if cut_short():
                raise RunFailed("interrupted while waiting for watchers")
            if time.monotonic() > deadline:
                short = [p.topic_name for p in pubs if p.get_subscription_count() < need]
                raise RunFailed(
                    f"fewer than {need} watcher(s) on {', '.join(short)} after "
                    f"{self.config.server_wait} s"
                )
            time.sleep(POLL_S)

    def _publisher(self, topic: str, typename: str):
        pub = self._record_pubs.get(topic)
        if pub is None:
            # Relative names (no leading /): a namespaced run publishes under its namespace.
            pub = self._record_pubs[topic] = self.node.create_publisher(
                message_class(typename), topic.lstrip("/"), RECORD_QOS
            )
        return pub

    def publish(self, g: Generation) -> None:
        """The run loop's ROS observer: the generation into the bag, then on generation_stats
        and best_genome."""
        r, ev = g.record, g.evaluation
        joints = self.config.joints
        msg = GenerationStats()
        # On the run's sim timeline: the end of generation gen's window, as in the bag.
        t_ns = timeline.generation_end_ns(r.generation, self.window_ns)
        msg.header.stamp.sec, msg.header.stamp.nanosec = timeline.sec_nanosec(t_ns)
        msg.header.frame_id = "world"
        msg.generation, msg.evaluations = r.generation, r.evaluations
        msg.best_fitness, msg.mean_fitness = r.best_fitness, r.mean_fitness
        msg.worst_fitness = r.worst_fitness
        msg.best_distance, msg.best_fitness_so_far = r.best_distance, r.best_fitness_so_far
        msg.best_genome = Genome(joints=joints, values=list(r.best_genome))
        msg.diverged, msg.worker_faults = r.diverged, r.worker_faults
        msg.fitness, msg.distance = ev.fitness.tolist(), ev.distance.tolist()
        best = Genome(joints=joints, values=g.best_genome.tolist())
        if self.recorder is not None:
            self._record(r.generation, msg, best, g.genomes, ev.fitness)
        self.stats_pub.publish(msg)
        self.best_pub.publish(best)

    def _record(self, gen, stats, best, genomes, fitness) -> None:
        """Write the generation into the bag and publish its recorded streams (same bytes) live."""
        msgs, deviation = self.recorder.generation(
            gen, serialize_message(stats), serialize_message(best), genomes, fitness
        )
        if deviation is not None and deviation != 0.0:
            self.node.get_logger().warning(
                f"generation {gen}: the recorded re-simulation differs from the run by "
                f"{deviation:.3g} in fitness (were the simulator's parameters changed?)"
            )
        live = [
            (t, self._publisher(topic, typename), data)
            for topic, typename, t, data in msgs
            if topic not in ("/clock", "/generation_stats", "/best_genome", "/robot_description")
        ]  # the simulator's (the clock, the body), or published below
        if self.pacer is None:
            for _, pub, data in live:
                pub.publish(data)
            return
        if self.pacer.error is not None:
            raise RunFailed(f"the watch_rate pacer failed: {self.pacer.error!r}")
        self.pacer.offer([(t, functools.partial(pub.publish, data)) for t, pub, data in live])

    def finish(self, failed: bool, cut_short) -> None:
        """At the run's end: a bag this run made and recorded nothing into is removed (as the
        results are), watchers see the last episode whole, and every subscriber gets the last
        statistics before the process goes away (unless a signal already tears the node down:
        its publishers are gone)."""
        if failed and self.recorder is not None and not self.config.resume:
            try:
                Path(self.config.bag).rmdir()  # fails, as it should, once anything is in it
            except OSError:
                pass
        if self.pacer is not None:
            deadline = time.monotonic() + self.window_ns / 1e9 / self.pacer.rate
            deadline += WATCHERS_GRACE_S
            while not cut_short() and not self.pacer.idle() and time.monotonic() < deadline:
                time.sleep(POLL_S)
            self.pacer.close()
        try:
            for pub in (self.stats_pub, self.best_pub, *self._record_pubs.values()):
                if not cut_short():
                    pub.wait_for_all_acked(Duration(seconds=ACKED_WAIT_S))
        except Exception:  # noqa: BLE001 - InvalidHandle / RCLError once destroy_node has begun
            pass
