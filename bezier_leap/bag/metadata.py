"""``metadata.yaml`` (``rosbag2_bagfile_information``, version 9): the per-topic and per-file
records, writing it atomically, reading it back, and finding a bag's MCAP files."""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml

from .errors import BagError
from .format import MESSAGE_ENCODING, METADATA_FILE, METADATA_VERSION, ROS_DISTRO, STORAGE_ID


@dataclass
class TopicInfo:
    """A recorded topic: name, type (pkg/msg/Type), offered QoS (v9 dicts), RIHS01 hash, count."""

    name: str
    type: str
    serialization_format: str = MESSAGE_ENCODING
    offered_qos_profiles: list[dict[str, Any]] = field(default_factory=list)
    type_description_hash: str = ""
    message_count: int = 0


@dataclass
class FileStats:
    """One MCAP file's message count and first/last log time [ns], as metadata.yaml lists it."""

    path: str
    start_ns: int | None = None
    end_ns: int | None = None
    count: int = 0

    def add(self, t: int) -> None:
        self.start_ns = t if self.start_ns is None or t < self.start_ns else self.start_ns
        self.end_ns = t if self.end_ns is None or t > self.end_ns else self.end_ns
        self.count += 1


def bag_info_dict(files: Sequence[FileStats], topics: Sequence[TopicInfo], custom: Mapping[str, str],
                   empty_start_ns: int = 0) -> dict[str, Any]:
    """``rosbag2_bagfile_information`` (version 9), keys in rosbag2's order."""
    starts = [f.start_ns for f in files if f.start_ns is not None]
    ends = [f.end_ns for f in files if f.end_ns is not None]
    start = min(starts) if starts else empty_start_ns
    duration = (max(ends) - start) if ends else 0

    def fstart(f: FileStats) -> int:
        return f.start_ns if f.start_ns is not None else start

    return {
        "version": METADATA_VERSION,
        "storage_identifier": STORAGE_ID,
        "duration": {"nanoseconds": int(duration)},
        "starting_time": {"nanoseconds_since_epoch": int(start)},
        "message_count": int(sum(f.count for f in files)),
        "topics_with_message_count": [
            {"topic_metadata": {"name": t.name, "type": t.type, "serialization_format": t.serialization_format,
                                "offered_qos_profiles": list(t.offered_qos_profiles),
                                "type_description_hash": t.type_description_hash},
             "message_count": int(t.message_count)}
            for t in topics],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f.path for f in files],
        "files": [{"path": f.path, "starting_time": {"nanoseconds_since_epoch": int(fstart(f))},
                   "duration": {"nanoseconds": int((f.end_ns - fstart(f)) if f.end_ns is not None else 0)},
                   "message_count": int(f.count)} for f in files],
        "custom_data": {str(k): str(v) for k, v in custom.items()},
        "ros_distro": ROS_DISTRO,
    }


def dump_yaml(data: Any) -> str:
    """YAML in rosbag2's key order (no sorting), block style."""
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=False, allow_unicode=True)


def write_atomic(path: Path, text: str, fsync: bool = False) -> None:
    """Replace ``path`` atomically (tmp + rename), so a crash never leaves half a metadata.yaml."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        if fsync:
            os.fsync(f.fileno())
    os.replace(tmp, path)


def bag_files(path: Path) -> tuple[Path | None, list[Path], dict[str, Any] | None]:
    """(bag dir or None, its MCAP files, parsed metadata or None) for a bag dir or an .mcap file."""
    if not path.exists():
        raise BagError(f"no such bag or file: {path}")
    if path.is_file():
        parent = path.parent
        meta = read_metadata(parent) if (parent / METADATA_FILE).is_file() else None
        return (parent if meta is not None else None), [path], meta
    meta = read_metadata(path) if (path / METADATA_FILE).is_file() else None
    files: list[Path] = []
    if meta is not None:
        files = [path / Path(p).name for p in meta.get("relative_file_paths", []) or []]
        files = [f for f in files if f.exists()]
    if not files:
        files = sorted(p for p in path.glob("*.mcap") if p.is_file())
    if not files:
        raise BagError(f"{path} is not a bag: it holds no .mcap file"
                       + ("" if meta is not None else " and no metadata.yaml"))
    return path, files, meta


def read_metadata(bag_dir: Path) -> dict[str, Any] | None:
    """The parsed ``rosbag2_bagfile_information``, or None if metadata.yaml is unreadable."""
    try:
        data = yaml.safe_load((bag_dir / METADATA_FILE).read_text())
    except (OSError, yaml.YAMLError, UnicodeDecodeError):
        return None
    info = data.get("rosbag2_bagfile_information") if isinstance(data, dict) else None
    return info if isinstance(info, dict) else None
