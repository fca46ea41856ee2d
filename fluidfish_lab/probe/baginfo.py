"""`fluidfish bag info BAG`: what `ros2 bag info` prints, from the bag's metadata.yaml, with each
topic's offered QoS and, for a bag of a run, the run's settings (`fluidfish.run` in its custom
data). Unlike rosbag2 it also opens each storage file and counts its messages against what the
metadata lists (`damage`): a torn or truncated file is named, one line each. A single .mcap file
is described from its own records, as `ros2 bag info FILE.mcap` does."""

from __future__ import annotations

import json
from datetime import datetime, timezone
from pathlib import Path

import yaml

__all__ = ["bag_info", "damage", "BagInfoError"]


class BagInfoError(ValueError):
    """Not a bag, or a metadata.yaml that cannot be read: one line."""


def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{n} B"
        n /= 1024
    return f"{n} B"


def _stamp(ns: int) -> str:
    t = datetime.fromtimestamp(ns // 1_000_000_000, tz=timezone.utc)
    return f"{t:%b %d %Y %H:%M:%S}.{ns % 1_000_000_000:09d} ({ns // 10**9}.{ns % 10**9:09d})"


def _qos(profiles) -> str:
    if not profiles:
        return "none recorded"
    if isinstance(profiles, str):  # rosbag2 before Jazzy: a YAML string
        profiles = yaml.safe_load(profiles) or []
    out = []
    for p in profiles:
        depth = "" if p.get("history") == "keep_all" else f" {p.get('depth')}"
        out.append(f"{p.get('reliability')}, {p.get('durability')}, {p.get('history')}{depth}")
    return "; ".join(out)


def _count_mcap(path: Path) -> tuple[int, str | None, dict, list]:
    """(messages read, why the file ended early or None, {channel id: (topic, type, count)},
    [log times of the first and last message]) of one MCAP file, read record by record."""
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    count, schemas, channels, times = 0, {}, {}, []
    with open(path, "rb") as fh:
        records = iter(StreamReader(fh, skip_magic=False).records)
        while True:
            try:
                record = next(records)
            except StopIteration:
                return count, None, channels, times
            except Exception as exc:  # noqa: BLE001 - mcap raises several kinds on a torn file
                return count, type(exc).__name__, channels, times
            if isinstance(record, Schema):
                schemas[record.id] = record.name
            elif isinstance(record, Channel):
                channels[record.id] = [record.topic, schemas.get(record.schema_id, "?"), 0]
            elif isinstance(record, Message):
                count += 1
                if record.channel_id in channels:
                    channels[record.channel_id][2] += 1
                times = [times[0] if times else record.log_time, record.log_time]


def _count_db3(path: Path) -> tuple[int, str | None]:
    import sqlite3

    try:
        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            return int(con.execute("SELECT COUNT(*) FROM messages").fetchone()[0]), None
        finally:
            con.close()
    except sqlite3.Error as exc:
        return 0, str(exc)


def damage(path: str | Path) -> list[str]:
    """One line per storage file of the bag at `path` that is missing, cannot be read whole,
    or holds fewer messages than metadata.yaml lists for it ([] for a sound bag)."""
    path = Path(path)
    if path.is_file():
        got, why, _, _ = _count_mcap(path)
        return [f"{path.name}: damaged after {got} messages ({why})"] if why else []
    info = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    listed = {
        str(e.get("path")): e.get("message_count")
        for e in info.get("files") or []
        if isinstance(e, dict)
    }
    out = []
    for name in info.get("relative_file_paths") or []:
        f = path / name
        if not f.is_file():
            out.append(f"{name}: listed in metadata.yaml but missing")
            continue
        got, why = _count_mcap(f)[:2] if f.suffix == ".mcap" else _count_db3(f)
        expected = listed.get(name)
        if why or (isinstance(expected, int) and got < expected):
            of = f" of the {expected} metadata.yaml lists" if isinstance(expected, int) else ""
            out.append(
                f"{name}: damaged, {got} messages{of} readable" + (f" ({why})" if why else "")
            )
    return out


def _mcap_info(path: Path) -> str:
    """`ros2 bag info FILE.mcap`: one MCAP file from its own records."""
    got, why, channels, times = _count_mcap(path)
    start, end = (times[0], times[1]) if times else (0, 0)
    label = 19
    lines = [
        f"{'Files:':{label}}{path.name}",
        f"{'Bag size:':{label}}{_size(path.stat().st_size)}",
        f"{'Storage id:':{label}}mcap",
        f"{'Duration:':{label}}{(end - start) // 10**9}.{(end - start) % 10**9:09d}s",
        f"{'Start:':{label}}{_stamp(start)}",
        f"{'End:':{label}}{_stamp(end)}",
        f"{'Messages:':{label}}{got}",
    ]
    for k, (topic, typ, count) in enumerate(sorted(channels.values())):
        lines.append(
            f"{'Topic information:' if k == 0 else '':{label}}Topic: {topic} | Type: {typ} | "
            f"Count: {count} | Serialization Format: cdr"
        )
    return "\n".join(lines)


def bag_info(path: str | Path) -> str:
    """The text of `fluidfish bag info` (a bag folder, or one .mcap file)."""
    path = Path(path)
    if path.is_file() and path.suffix == ".mcap":
        return _mcap_info(path)
    meta_file = path / "metadata.yaml"
    if not meta_file.is_file():
        raise BagInfoError(
            f"{path} is not a rosbag2 bag (no metadata.yaml in it; a bag is a folder, or one "
            ".mcap file)"
        )
    try:
        info = yaml.safe_load(meta_file.read_text())["rosbag2_bagfile_information"]
    except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
        raise BagInfoError(f"{meta_file} cannot be read: {exc}") from None
    files = info.get("relative_file_paths") or []
    size = sum((path / f).stat().st_size for f in files if (path / f).is_file())
    missing = [f for f in files if not (path / f).is_file()]
    start = int(info.get("starting_time", {}).get("nanoseconds_since_epoch", 0))
    duration = int(info.get("duration", {}).get("nanoseconds", 0))
    label = 19
    lines = [
        f"{'Files:':{label}}{files[0] if files else ''}",
        *[f"{'':{label}}{f}" for f in files[1:]],
        f"{'Bag size:':{label}}{_size(size)}",
        f"{'Storage id:':{label}}{info.get('storage_identifier', '?')}",
        f"{'ROS Distro:':{label}}{info.get('ros_distro', '?')}",
        f"{'Duration:':{label}}{duration // 10**9}.{duration % 10**9:09d}s",
        f"{'Start:':{label}}{_stamp(start)}",
        f"{'End:':{label}}{_stamp(start + duration)}",
        f"{'Messages:':{label}}{info.get('message_count', 0)}",
    ]
    topics = info.get("topics_with_message_count") or []
    for k, t in enumerate(topics):
        m = t["topic_metadata"]
        lines.append(
            f"{'Topic information:' if k == 0 else '':{label}}Topic: {m['name']} | Type: "
            f"{m['type']} | Count: {t['message_count']} | Serialization Format: "
            f"{m.get('serialization_format', 'cdr')} | QoS: {_qos(m.get('offered_qos_profiles'))}"
        )
    if not topics:
        lines.append(f"{'Topic information:':{label}}")
    if missing:
        lines.append(f"{'Missing files:':{label}}{', '.join(missing)}")
    return "\n".join(lines + _run_lines(info, label))


def _run_lines(info: dict, label: int) -> list[str]:
    """The run a fluidfish bag records (its custom data), in three lines; none for a bag
    without one."""
    lines: list[str] = []
    run = (info.get("custom_data") or {}).get("fluidfish.run")
    if run:
        try:
            r = json.loads(run)
        except ValueError:
            r = None
        if isinstance(r, dict):
            sim = r.get("sim", {})
            evo = r.get("parameters", {}).get("evolution", {})
            lines += [
                f"{'Run:':{label}}{evo.get('algorithm', '?')}, seed {r.get('seed', '?')}, "
                f"{evo.get('generations', '?')} generations x {evo.get('population', '?')}, "
                f"{r.get('steps', '?')} steps an episode",
                f"{'':{label}}fluid {sim.get('fluid_density', '?')} kg/m^3, "
                f"{sim.get('joints', '?')} joints, engine {sim.get('engine', '?')}, drag "
                f"{sim.get('drag_model', '?')}, physics version {r.get('physics_version', '?')}",
                f"{'':{label}}fluidfish {r.get('versions', {}).get('fluidfish', '?')}",
            ]
    return lines
