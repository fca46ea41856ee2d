"""`fluidfish bag info BAG`: what `ros2 bag info` prints, from the bag's metadata.yaml (as
rosbag2 does: the storage files are not opened), with each topic's offered QoS and, for a bag of
a run, the run's settings (`fluidfish.run` in its custom data)."""

from __future__ import annotations

import json
from datetime import datetime, timezone
from pathlib import Path

import yaml

__all__ = ["bag_info", "BagInfoError"]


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


def bag_info(path: str | Path) -> str:
    """The text of `fluidfish bag info`."""
    path = Path(path)
    meta_file = path / "metadata.yaml"
    if not meta_file.is_file():
        raise BagInfoError(f"{path} is not a rosbag2 bag (no metadata.yaml in it)")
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
    return "\n".join(lines)
