"""Runs recorded as rosbag2 bags (written with rosbags), durable as the run goes.

Layout: BAG/metadata.yaml plus one storage file per finished generation (BAG/BAG_000012.mcap,
or .db3 for sqlite3), exactly as rosbag2's file splitting makes them, so `ros2 bag info/play`,
Foxglove and PlotJuggler open the bag as it is. Each generation is written into a folder of its
own first (BAG/.gen-000012/), closed, moved into place, and only then is metadata.yaml replaced
(atomically) to list it: a run killed with SIGKILL leaves a bag that opens and holds every
generation finished before the kill; the torn folder of the one being written is ignored.

Topics (bag time is the run's timeline of generation windows, fluidfish.timeline, so a replay
shows every recorded generation's best episode in real time; stamps follow the same timeline):

======================  ============================  =========================================
/generation_stats       msgs_spec/GenerationStats     every generation, at the end of its window
/best_genome            msgs_spec/Genome              best so far, every generation
/best/joint_states      sensor_msgs/JointState        the episode of that generation's best fish,
/best/joint_commands    msgs_spec/JointCommands       every `record_every`-th and the last (all
/best/fish_poses        geometry_msgs/PoseArray       fish, under /population/..., with
/best/fluid_forces      msgs_spec/FluidForces         `record_all`), re-simulated in-process:
/best/markers           visualization_msgs/MarkerArray  bit-identical to the run through ROS
/clock                  rosgraph_msgs/Clock           the episode's sim time
/population/genomes     msgs_spec/Population          with `record_all`: every genome of it
======================  ============================  =========================================

Size: about 0.53 MB per recorded best episode of a 2-joint fish (300 steps; the markers are
most of it), so 130 MB for the paper's 250 generations with `record_every` = 1 and 13 MB with 10;
`record_all` multiplies the episode part by the population (x30: 16 MB per generation).
Run metadata (seed, every parameter of every node, package versions, the command line) is in
metadata.yaml's custom_data under "fluidfish.run" (JSON).
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import yaml

from controller_node import Network
from fluid_sim_node import PHYSICS_VERSION, BatchWorld, SimConfig, open_world, streams
from fluidfish import timeline
from fluidfish.files import atomic_write
from fluidfish.params import StartupError

from .evaluator import run_episode
from .loop import best_index

__all__ = [
    "BagRecorder",
    "BagError",
    "STORAGES",
    "episode_messages",
    "TOPIC_TYPES",
    "description_message",
    "package_versions",
]


def package_versions() -> dict:
    """Versions of the packages a run's results depend on."""
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for name in ("fluidfish", "pybullet", "numpy", "rosbags", "ros-rclpy", "cma"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


STORAGES = ("mcap", "sqlite3")
TOPIC_TYPES = {
    "/generation_stats": "msgs_spec/msg/GenerationStats",
    "/best_genome": "msgs_spec/msg/Genome",
    "joint_states": "sensor_msgs/msg/JointState",
    "joint_commands": "msgs_spec/msg/JointCommands",
    "fish_poses": "geometry_msgs/msg/PoseArray",
    "fluid_forces": "msgs_spec/msg/FluidForces",
    "markers": "visualization_msgs/msg/MarkerArray",
    "/clock": "rosgraph_msgs/msg/Clock",
    "/robot_description": "std_msgs/msg/String",
}


#: The QoS each recorded topic is offered with live (evolution node, simulator), as rosbag2
#: records it: `ros2 bag play` and `fluidfish replay` publish with it, so the transient-local
#: subscribers of /generation_stats and /best_genome get the bag's history too.
TOPIC_QOS = {  # topic (or stream name under /best/ and /population/): (history depth, durability)
    "/generation_stats": (1000, "transient_local"),
    "/best_genome": (1, "transient_local"),
    "/population/genomes": (1, "transient_local"),
    "/clock": (1, "volatile"),
    "/robot_description": (1, "transient_local"),  # robot_state_publisher's, the simulator's
}
STREAM_QOS = (2000, "volatile")  # the evolution node's RECORD_QOS for the recorded streams


def offered_qos(topic: str):
    """The rosbags Qos a topic of a Fluid Fish bag is recorded with (reliable, keep-last)."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    depth, durability = TOPIC_QOS.get(topic, STREAM_QOS)
    infinite = QosTime(9223372036, 854775807)  # rosbag2's "no deadline / lifespan / lease"
    return Qos(
        QosHistory.KEEP_LAST,
        depth,
        QosReliability.RELIABLE,
        QosDurability.TRANSIENT_LOCAL
        if durability == "transient_local"
        else QosDurability.VOLATILE,
        infinite,
        infinite,
        QosLiveliness.AUTOMATIC,
        infinite,
        False,
    )


def description_message(sim: SimConfig, t_ns: int) -> tuple:
    """The fish as the simulator publishes it on robot_description (SimConfig.description),
    as a bag message at `t_ns`: RViz's RobotModel and Foxglove's URDF panel read it from a
    replayed bag as from a run."""
    msg = streams.make("std_msgs/msg/String", data=sim.description)
    return ("/robot_description", TOPIC_TYPES["/robot_description"], t_ns, streams.serialize(msg))


def write_messages(path: Path, msgs: list, plugin) -> None:
    """A new one-file rosbag2 bag at `path` holding `msgs` ((topic, type, time ns, CDR bytes),
    any order), with the message definitions of every type and each topic's offered QoS."""
    from rosbags.rosbag2 import Writer

    store = streams.typestore()
    with Writer(path, version=9, storage_plugin=plugin) as w:
        conns = {}
        for topic, typename, t_ns, data in sorted(msgs, key=lambda m: m[2]):
            if topic not in conns:
                conns[topic] = w.add_connection(
                    topic, typename, typestore=store, offered_qos_profiles=[offered_qos(topic)]
                )
            w.write(conns[topic], t_ns, data)


class BagError(StartupError):
    """A bag that cannot be written (exists already, bad storage, not writable)."""


def episode_messages(
    world: BatchWorld,
    genomes: np.ndarray,
    steps: int,
    episode: int,
    t0_ns: int,
    prefix: str,
    lane_spacing: float = 0.0,
):
    """Re-simulate one episode (number `episode`, from t0_ns) of `genomes` in `world` (batch =
    len(genomes)) with the evaluator's
    own loop; return (messages, fitness, distance).

    messages: list of (topic, typename, bag time ns, CDR bytes) in time order, the streams the
    fluid_sim node publishes, for t = 0..steps (steps + 1 states: the final one is the fish the
    fitness scores), but joint_commands for t = 0..steps-1 (no command is due after the last
    state). The simulator's own joint_states stops one state earlier, because each of its
    messages asks the controller for a command; nobody answers the recorded /best/joint_states,
    so it holds the final state too, as long as the poses.
    """
    sim = world.config
    out = run_episode(
        world, Network(sim.joints, genomes, sim.target_limit_deg), steps, record=True
    )
    tr = out.trajectory
    N = world.N
    links = [link.name for link in world.body.links]
    jnames, bnames = streams.joint_names(N, world.joint_names), streams.body_names(N, links)
    msgs = []
    for t in range(steps + 1):
        t_ns = timeline.step_ns(t0_ns, t, sim.time_step)
        pos, quat = tr.body_positions[t], tr.body_orientations[t]
        msgs.append(("/clock", TOPIC_TYPES["/clock"], t_ns, streams.clock(t_ns)))
        msgs.append(
            (
                prefix + "joint_states",
                TOPIC_TYPES["joint_states"],
                t_ns,
                streams.joint_state(t_ns, jnames, tr.theta[t], tr.omega[t]),
            )
        )
        if t < steps:
            msgs.append(
                (
                    prefix + "joint_commands",
                    TOPIC_TYPES["joint_commands"],
                    t_ns,
                    streams.joint_command(t_ns, episode, t, tr.targets[t]),
                )
            )
        msgs.append(
            (
                prefix + "fish_poses",
                TOPIC_TYPES["fish_poses"],
                t_ns,
                streams.pose_array(t_ns, pos, quat),
            )
        )
        msgs.append(
            (
                prefix + "fluid_forces",
                TOPIC_TYPES["fluid_forces"],
                t_ns,
                streams.fluid_forces(t_ns, bnames, tr.buoyancy[t], tr.drag[t], tr.drag_torque[t]),
            )
        )
        msgs.append(
            (
                prefix + "markers",
                TOPIC_TYPES["markers"],
                t_ns,
                streams.markers(t_ns, pos, quat, sim.body.sizes, lane_spacing, clear=t == 0),
            )
        )
    return msgs, out.fitness, out.distance


def _fix_db3_metadata(db: Path, old_name: str, new_name: str) -> None:
    """rosbag2's sqlite3 files carry their own copy of the metadata (table `metadata`): name the
    file as it is named in the bag, and the distro as metadata.yaml does (rosbags writes its
    temporary name and `ros_distro: rosbags`)."""
    import sqlite3

    con = sqlite3.connect(db)
    try:
        rows = con.execute("SELECT id, metadata FROM metadata").fetchall()
        for row_id, text in rows:
            meta = yaml.safe_load(text)
            info = meta.get("rosbag2_bagfile_information", meta)
            info["relative_file_paths"] = [
                new_name if p == old_name else p for p in info.get("relative_file_paths", [])
            ]
            for f in info.get("files", []):
                if f.get("path") == old_name:
                    f["path"] = new_name
            info["ros_distro"] = "jazzy"
            con.execute(
                "UPDATE metadata SET metadata = ? WHERE id = ?",
                (yaml.safe_dump(meta, sort_keys=False), row_id),
            )
        con.commit()
    finally:
        con.close()


class BagRecorder:
    """Records one run; call `generation()` after each finished generation (nothing stays open
    between generations, so there is nothing to close)."""

    def __init__(
        self,
        path: str | Path,
        *,
        sim: SimConfig,
        steps: int,
        run_metadata: dict,
        storage: str = "mcap",
        record_every: int = 1,
        record_all: bool = False,
        lane_spacing: float = 0.0,
        last_generation: int | None = None,
        resume_at: int | None = None,
    ) -> None:
        """resume_at = k: continue the bag of an interrupted run, keeping its generations 0..k-1
        (a later one, written before the run's state was, is dropped and written again)."""
        from rosbags.rosbag2 import StoragePlugin

        self.path = Path(path)
        if storage not in STORAGES:
            raise BagError(f"bag storage must be one of {', '.join(STORAGES)}, got {storage!r}")
        if resume_at is None and self.path.exists():
            raise BagError(
                f"bag {self.path} already exists; choose another path (bags are never overwritten)"
            )
        if isinstance(record_every, bool) or not isinstance(record_every, int) or record_every < 1:
            raise BagError(f"record_every must be a positive integer, got {record_every!r}")
        if resume_at is None:
            try:
                self.path.mkdir(parents=True)
            except OSError as exc:
                raise BagError(f"cannot create bag {self.path}: {exc.strerror}") from None
        self.plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self.ext = ".mcap" if storage == "mcap" else ".db3"
        self.storage = storage
        self.sim, self.steps = sim, steps
        self.record_every, self.record_all = record_every, record_all
        self.last_generation = last_generation  # recorded whatever record_every says
        self.lane_spacing = lane_spacing
        self.window_ns = timeline.window_ns(steps, sim.time_step)
        self.run_metadata = dict(
            run_metadata,
            storage=storage,
            record_every=record_every,
            record_all=record_all,
            window_ns=self.window_ns,
            steps=steps,
            sim=sim.to_dict(),
            physics_version=PHYSICS_VERSION,
        )
        self._meta: dict | None = None
        self._chunks: dict[str, dict] = {}  # storage file -> {topic: message count}
        self._worlds: dict[int, BatchWorld] = {}  # re-simulation worlds by batch size, reused
        if resume_at is not None:
            self._resume(resume_at)

    def _resume(self, k: int) -> None:
        """Keep the bag's generations before k; drop later ones and any torn chunk folder."""
        try:
            meta = yaml.safe_load((self.path / "metadata.yaml").read_text())[
                "rosbag2_bagfile_information"
            ]
            custom = meta.get("custom_data") or {}
            chunks = json.loads(custom["fluidfish.chunks"])
        except FileNotFoundError:
            if k == 0:  # killed before its first generation was written
                self.path.mkdir(parents=True, exist_ok=True)
                for torn in self.path.glob(".gen-*"):
                    shutil.rmtree(torn)
                return
            raise BagError(
                f"cannot resume bag {self.path}: no metadata.yaml (not a bag of a run)"
            ) from None
        except (KeyError, TypeError, ValueError, yaml.YAMLError) as exc:
            raise BagError(
                f"cannot resume bag {self.path}: not a bag written by an evolution run ({exc})"
            ) from None
        if meta.get("storage_identifier") != self.storage:
            raise BagError(
                f"cannot resume bag {self.path}: its storage is {meta.get('storage_identifier')}, "
                f"not {self.storage}"
            )
        names = list(meta["relative_file_paths"])
        gens = [int(Path(n).stem.rsplit("_", 1)[-1]) for n in names]
        if sorted(gens) != list(range(len(gens))) or len(gens) < k:
            raise BagError(
                f"cannot resume bag {self.path}: it holds generations {gens[:3]}..., "
                f"the results {k} (was the bag of another run given?)"
            )
        try:
            first = json.loads(custom["fluidfish.run"])
        except (KeyError, ValueError):
            first = {}
        self.run_metadata = dict(first, resumed_at=first.get("resumed_at", []) + [k])
        for torn in self.path.glob(".gen-*"):
            shutil.rmtree(torn)
        for name, gen in zip(names, gens):
            if gen >= k:
                (self.path / name).unlink(missing_ok=True)
        for name, _gen in sorted(zip(names, gens), key=lambda t: t[1])[:k]:
            self._merge(
                {
                    "files": [f for f in meta["files"] if f["path"] == name],
                    "counts": chunks[name],
                    "template": meta,
                },
                name,
            )
        if k == 0:
            (self.path / "metadata.yaml").unlink()

    def generation(
        self, gen: int, stats: bytes, best_genome: bytes, genomes: np.ndarray, fitness: np.ndarray
    ) -> tuple[list, float | None]:
        """Write generation `gen`; return (its messages, largest |fitness| deviation of the
        re-run).

        stats and best_genome are the CDR bytes of the messages the node published.
        """
        t0 = timeline.episode_start_ns(gen, self.window_ns)
        msgs = []
        deviation = None
        if gen % self.record_every == 0 or gen == self.last_generation:
            if self.record_all:
                idx = np.arange(len(genomes))
                prefix = "/population/"
            else:
                idx = np.array([best_index(fitness)])
                prefix = "/best/"
            world = self._worlds.get(idx.size)
            if world is None:
                world = self._worlds[idx.size] = open_world(self.sim.with_(batch_size=idx.size))
            msgs, fit, _ = episode_messages(
                world, genomes[idx], self.steps, gen, t0, prefix, self.lane_spacing
            )
            if self.record_all:  # what --resimulate needs to re-run every fish
                pop = streams.make(
                    "msgs_spec/msg/Population",
                    generation=gen,
                    genomes=[
                        streams.make(
                            "msgs_spec/msg/Genome",
                            joints=self.sim.joints,
                            values=np.asarray(g, float),
                        )
                        for g in genomes
                    ],
                )
                msgs.insert(
                    0,
                    (
                        "/population/genomes",
                        "msgs_spec/msg/Population",
                        t0,
                        streams.serialize(pop),
                    ),
                )
            deviation = float(np.max(np.abs(fit - np.asarray(fitness)[idx])))
        if gen == 0:  # the body, once, at the run's start (the simulator published it then)
            msgs.insert(0, description_message(self.sim, t0))
        t_end = timeline.generation_end_ns(gen, self.window_ns)
        msgs.append(("/generation_stats", TOPIC_TYPES["/generation_stats"], t_end, stats))
        msgs.append(("/best_genome", TOPIC_TYPES["/best_genome"], t_end, best_genome))
        self._write_chunk(gen, msgs)
        return msgs, deviation

    def _write_chunk(self, gen: int, msgs: list) -> None:
        """Write generation gen's storage file and list it; on a write failure (disk full,
        read-only)
        BagError in one line, the bag left exactly as it was (its earlier generations)."""
        tmp = self.path / f".gen-{gen:06d}"
        name = f"{self.path.name}_{gen:06d}{self.ext}"
        before = (
            None
            if self._meta is None
            else yaml.safe_dump({"rosbag2_bagfile_information": self._meta}, sort_keys=False)
        )
        try:
            if tmp.exists():
                shutil.rmtree(tmp)
            write_messages(tmp, msgs, self.plugin)
            chunk_meta = yaml.safe_load((tmp / "metadata.yaml").read_text())[
                "rosbag2_bagfile_information"
            ]
            (src,) = chunk_meta["relative_file_paths"]
            if self.storage == "sqlite3":
                _fix_db3_metadata(tmp / src, src, name)
            os.replace(tmp / src, self.path / name)
            shutil.rmtree(tmp)
            counts = {
                t["topic_metadata"]["name"]: t["message_count"]
                for t in chunk_meta["topics_with_message_count"]
            }
            self._merge(
                {
                    "files": [dict(f, path=name) for f in chunk_meta.get("files", [])],
                    "counts": counts,
                    "template": chunk_meta,
                },
                name,
            )
        except Exception as exc:  # noqa: BLE001 - OSError, or the storage library's own error around one
            shutil.rmtree(tmp, ignore_errors=True)
            (self.path / name).unlink(missing_ok=True)
            (self.path / ".metadata.yaml.tmp").unlink(missing_ok=True)
            self._meta = (
                None if before is None else yaml.safe_load(before)["rosbag2_bagfile_information"]
            )
            if self._meta is not None:
                self._meta["relative_file_paths"] = [
                    n for n in self._meta["relative_file_paths"] if n != name
                ]
                self._chunks.pop(name, None)
            elif not any(self.path.iterdir()):
                self.path.rmdir()  # nothing was recorded: leave no empty bag behind
            reason = (
                exc.strerror
                if isinstance(exc, OSError) and exc.strerror
                else str(exc).split("\n")[0]
            )
            raise BagError(
                f"cannot write generation {gen} into bag {self.path}: {reason}; the bag holds "
                f"generations 0..{gen - 1}"
                if gen
                else f"cannot write into bag {self.path}: {reason}"
            ) from None

    def _merge(self, chunk: dict, name: str) -> None:
        """Add one storage file (its `files` entries, per-topic `counts`, and a metadata
        `template` for the topic descriptions) to metadata.yaml, replaced atomically."""
        if self._meta is None:
            meta = dict(chunk["template"])
            meta["relative_file_paths"] = []
            meta["files"] = []
            meta["topics_with_message_count"] = []
            meta["message_count"] = 0
            meta["custom_data"] = {"fluidfish.run": json.dumps(self.run_metadata, sort_keys=True)}
            meta["ros_distro"] = "jazzy"
            self._meta = meta
        meta = self._meta
        meta["relative_file_paths"].append(name)
        meta["files"].extend(chunk["files"])
        topics = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
        described = {
            t["topic_metadata"]["name"]: t for t in chunk["template"]["topics_with_message_count"]
        }
        for tname, count in chunk["counts"].items():
            if tname in topics:
                topics[tname]["message_count"] += count
            else:
                meta["topics_with_message_count"].append(
                    dict(described[tname], message_count=count)
                )
        meta["message_count"] += sum(chunk["counts"].values())
        self._chunks[name] = dict(chunk["counts"])
        meta["custom_data"]["fluidfish.chunks"] = json.dumps(self._chunks, sort_keys=True)
        starts = [f["starting_time"]["nanoseconds_since_epoch"] for f in meta["files"]]
        ends = [
            f["starting_time"]["nanoseconds_since_epoch"] + f["duration"]["nanoseconds"]
            for f in meta["files"]
        ]
        meta["starting_time"] = {"nanoseconds_since_epoch": min(starts)}
        meta["duration"] = {"nanoseconds": max(ends) - min(starts)}
        atomic_write(
            self.path / "metadata.yaml",
            yaml.safe_dump({"rosbag2_bagfile_information": meta}, sort_keys=False),
        )
