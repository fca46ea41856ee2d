"""Read Fluid Fish bags without ROS: every listed storage file on its own, so that a damaged
one costs only itself. MCAP files are read with the `mcap` library, sqlite3 files with Python's
sqlite3; messages are decoded with rosbags' typestore (msgs_spec types registered).
"""

from __future__ import annotations

import json
import sqlite3
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from fluid_sim_node import streams
from fluidfish import timeline

__all__ = ["BagReadError", "RecordedEpisode", "RunBag", "read_bag"]


class BagReadError(RuntimeError):
    """The path is not a readable Fluid Fish bag; the message says why."""


@dataclass(frozen=True)
class RecordedEpisode:
    """One recorded episode of a bag (a generation's best fish, or every fish with record_all),
    times in s from the episode's start."""

    generation: int
    t: np.ndarray  # (S,) times of the poses
    positions: np.ndarray  # (S, B, 3) box centres, m, world frame
    orientations: np.ndarray  # (S, B, 4) box quaternions (x, y, z, w)
    t_joints: np.ndarray  # (S',) times of the joint states
    theta: np.ndarray  # (S', J) joint angles, rad
    omega: np.ndarray  # (S', J) joint speeds, rad/s

    @property
    def com(self) -> np.ndarray:
        """(S, 3) the mean of the box centres (equal boxes: the centre of mass)."""
        return self.positions.mean(axis=1)

    @property
    def forward(self) -> np.ndarray:
        """(S,) x of the centre of mass from its start, m."""
        com = self.com
        return com[:, 0] - com[0, 0]


@dataclass
class RunBag:
    """What a bag holds, decoded: metadata, statistics, and the recorded episodes."""

    path: Path
    metadata: dict
    run: dict  # custom_data "fluidfish.run"
    messages: dict = field(default_factory=dict)  # topic -> list of (bag time ns, message)
    problems: list = field(default_factory=list)  # what could not be read, one line each
    types: dict = field(default_factory=dict)  # topic -> message type name

    def offered_qos(self, topic: str) -> dict | None:
        """The first QoS profile recorded for `topic` in metadata.yaml (rosbag2's keys), or
        None."""
        for t in self.metadata.get("topics_with_message_count", []):
            meta = t.get("topic_metadata", {})
            if meta.get("name") == topic:
                profiles = meta.get("offered_qos_profiles") or []
                if isinstance(profiles, str):  # rosbag2 before Jazzy: a YAML string
                    profiles = yaml.safe_load(profiles) or []
                return profiles[0] if profiles else None
        return None

    @property
    def label(self) -> str:
        sim = self.run.get("sim", {})
        rho, joints = sim.get("fluid_density"), sim.get("joints")
        return f"rho={rho}, {joints} joints, seed {self.run.get('seed')}"

    def stats(self) -> list:
        """GenerationStats messages in generation order."""
        return sorted(
            (m for _, m in self.messages.get("/generation_stats", [])), key=lambda m: m.generation
        )

    def episodes(self, prefix: str = "/best/") -> dict[int, RecordedEpisode]:
        """The recorded episodes by generation, in generation order."""
        window = self.run.get("window_ns")
        if not window:
            return {}
        out: dict = {}
        for t_ns, m in self.messages.get(prefix + "joint_states", []):
            e = out.setdefault(timeline.episode_of(t_ns, window), {"js": [], "poses": []})
            e["js"].append((t_ns, m))
        for t_ns, m in self.messages.get(prefix + "fish_poses", []):
            out.setdefault(timeline.episode_of(t_ns, window), {"js": [], "poses": []})[
                "poses"
            ].append((t_ns, m))
        episodes = {}
        for gen, e in sorted(out.items()):
            js = sorted(e["js"], key=lambda x: x[0])
            poses = sorted(e["poses"], key=lambda x: x[0])
            if not js or not poses:
                continue
            t0 = timeline.episode_start_ns(gen, window)
            episodes[gen] = RecordedEpisode(
                generation=gen,
                t=np.array([(t - t0) / 1e9 for t, _ in poses]),
                t_joints=np.array([(t - t0) / 1e9 for t, _ in js]),
                theta=np.array([np.asarray(m.position) for _, m in js]),
                omega=np.array([np.asarray(m.velocity) for _, m in js]),
                positions=np.array(
                    [
                        [[p.position.x, p.position.y, p.position.z] for p in m.poses]
                        for _, m in poses
                    ]
                ),
                orientations=np.array(
                    [
                        [
                            [p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w]
                            for p in m.poses
                        ]
                        for _, m in poses
                    ]
                ),
            )
        return episodes


def _decode(store, data: bytes, typename: str):
    return data if store is None else store.deserialize_cdr(data, typename)


def _read_mcap(path: Path, out: dict, problems: list, store) -> None:
    """Read records front to back (no summary needed), so a torn file yields all before the
    tear."""
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    schemas, channels, count, bad = {}, {}, 0, 0
    with open(path, "rb") as fh:
        records = iter(StreamReader(fh, skip_magic=False).records)
        while True:
            # A torn or damaged file keeps what was read and says what was not: records that
            # cannot be read end the file, messages whose bytes do not decode as their type
            # (damage inside a record) are skipped and counted.
            try:
                record = next(records)
            except StopIteration:
                break
            except Exception as exc:  # noqa: BLE001 - mcap raises several kinds on a torn file
                problems.append(
                    f"{path.name}: damaged after {count} messages ({type(exc).__name__}); "
                    "the rest skipped"
                )
                break
            if isinstance(record, Schema):
                schemas[record.id] = record.name
            elif isinstance(record, Channel):
                channels[record.id] = (record.topic, schemas[record.schema_id])
            elif isinstance(record, Message):
                if record.channel_id not in channels:
                    bad += 1
                    continue
                topic, typename = channels[record.channel_id]
                try:
                    message = _decode(store, record.data, typename)
                except Exception:  # noqa: BLE001 - rosbags raises several kinds on bad bytes
                    bad += 1
                    continue
                out.setdefault(topic, []).append((record.log_time, message))
                out.setdefault("__types__", {})[topic] = typename
                count += 1
    if bad:
        problems.append(
            f"{path.name}: {bad} damaged message(s) that do not decode as their type; skipped"
        )


def _read_db3(path: Path, out: dict, problems: list, store) -> None:
    try:
        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        topics = {
            tid: (name, typ) for tid, name, typ in con.execute("SELECT id, name, type FROM topics")
        }
        for tid, ts, data in con.execute(
            "SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp"
        ):
            name, typ = topics[tid]
            out.setdefault(name, []).append((ts, _decode(store, data, typ)))
            out.setdefault("__types__", {})[name] = typ
        con.close()
    except sqlite3.Error as exc:
        problems.append(f"{path.name}: not a readable sqlite3 bag file ({exc}); skipped")


def bag_folder(path: str | Path) -> tuple[Path, Path | None]:
    """(the bag's folder, the one storage file asked for or None): a bag is a folder, or one of
    its .mcap/.db3 files beside its metadata.yaml; BagReadError in one line otherwise."""
    path = Path(path)
    if not path.exists():
        raise BagReadError(f"{path} does not exist")
    if path.is_file() and path.suffix in (".mcap", ".db3"):
        # One storage file of a bag (e.g. one generation): its folder's metadata, that file alone.
        if not (path.parent / "metadata.yaml").is_file():
            raise BagReadError(
                f"{path} is a storage file without its bag's metadata.yaml next to it; "
                "give the bag folder"
            )
        return path.parent, path
    if not path.is_dir():
        raise BagReadError(
            f"{path} is not a rosbag2 bag (a bag is a folder with metadata.yaml, "
            "or one of its .mcap/.db3 files)"
        )
    return path, None


def _metadata(path: Path, problems: list) -> tuple[dict, list[Path]]:
    """The bag's metadata and its storage files; without metadata.yaml (a run stopped before its
    first generation finished), the storage files found, said in `problems`."""
    meta_file = path / "metadata.yaml"
    if meta_file.is_file():
        try:
            meta = yaml.safe_load(meta_file.read_text())["rosbag2_bagfile_information"]
        except (yaml.YAMLError, KeyError, TypeError) as exc:
            raise BagReadError(f"{meta_file} is not rosbag2 metadata ({exc})") from None
        return meta, [path / f for f in meta.get("relative_file_paths", [])]
    files = sorted(list(path.glob("*.mcap")) + list(path.glob("*.db3")))
    if not files:
        raise BagReadError(
            f"{path} is not a rosbag2 bag (no metadata.yaml and no .mcap/.db3 files)"
        )
    problems.append(
        "no metadata.yaml (the run stopped before its first generation finished?); "
        "read the storage files found instead"
    )
    return {}, files


def _read_files(path: Path, files: list, meta: dict, problems: list, store) -> dict:
    """Every message of `files`, by topic; a file that yields fewer messages than metadata.yaml
    lists for it is damaged, and said in `problems`."""
    messages: dict = {}
    listed = {
        str(e.get("path")): e.get("message_count")
        for e in meta.get("files") or []
        if isinstance(e, dict)
    }
    for f in files:
        before = sum(len(v) for k, v in messages.items() if k != "__types__")
        if not f.is_file():
            problems.append(f"{f.name}: listed in metadata.yaml but missing; skipped")
        elif f.suffix == ".mcap":
            _read_mcap(f, messages, problems, store)
        elif f.suffix == ".db3":
            _read_db3(f, messages, problems, store)
        else:
            problems.append(f"{f.name}: unknown storage file; skipped")
        got = sum(len(v) for k, v in messages.items() if k != "__types__") - before
        expected = listed.get(f.relative_to(path).as_posix())
        if isinstance(expected, int) and got < expected:
            problems.append(
                f"{f.name}: {got} of the {expected} messages metadata.yaml lists could be read "
                "(the file is damaged); the rest skipped"
            )
    return messages


def read_bag(path: str | Path, raw: bool = False) -> RunBag:
    """Read a bag folder written by a Fluid Fish run (or one storage file of it); raise
    BagReadError if it is none.

    raw=True keeps each message as its CDR bytes (for replay) instead of decoding it.
    """
    path, only = bag_folder(path)
    problems: list = []
    meta, files = _metadata(path, problems)
    for torn in sorted(path.glob(".gen-*")):
        problems.append(
            f"{torn.name}: the generation being written when the run stopped; not readable, "
            "skipped"
        )
    try:
        run = json.loads((meta.get("custom_data") or {}).get("fluidfish.run", "{}"))
    except json.JSONDecodeError:
        run = {}
    if meta and not run:
        raise BagReadError(
            f"{path} is a rosbag2 bag but not one recorded by a Fluid Fish run "
            "(no fluidfish.run metadata)"
        )
    store = None if raw else streams.typestore()
    messages = _read_files(path, [only] if only is not None else files, meta, problems, store)
    types = messages.pop("__types__", {})
    for msgs in messages.values():
        msgs.sort(key=lambda x: x[0])
    return RunBag(path, meta, run, messages, problems, types)
