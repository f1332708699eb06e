"""``metadata.yaml`` (``rosbag2_bagfile_information``, version 9): the per-topic and per-file
records, writing it atomically, reading it back, and finding a bag's MCAP files."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml

from bezier_leap import safe_files

from .errors import BagError, BagMetadataError, os_error_text
from .qos import QosProfile, parse_qos_text
from bezier_leap.safe_yaml import YamlInputError, load_yaml
from .format import MESSAGE_ENCODING, METADATA_FILE, METADATA_MAX_BYTES, METADATA_VERSION, ROS_DISTRO, STORAGE_ID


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
    """Replace ``path`` atomically (``<path>.tmp`` + rename in the same directory), so a crash
    never leaves half a metadata.yaml. The temporary file is created with O_EXCL|O_NOFOLLOW: a
    symlink planted at ``metadata.yaml.tmp`` is refused (UnsafePathError), not written through.
    ``fsync``: the file and then the directory are flushed, so the rename survives a power loss."""
    safe_files.write_atomic(path, text.encode("utf-8"), fsync)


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
        # only the names: a path in metadata.yaml never reaches outside the bag directory
        names = [Path(p).name for p in meta.get("relative_file_paths") or []]
        files = [path / n for n in dict.fromkeys(names) if n not in ("", ".", "..") and (path / n).is_file()]
    if not files:
        files = sorted(p for p in path.glob("*.mcap") if p.is_file())
    if not files:
        raise BagError(f"{path} is not a bag: it holds no .mcap file"
                       + ("" if meta is not None else " and no metadata.yaml"))
    return path, files, meta


def read_metadata(bag_dir: Path) -> dict[str, Any]:
    """The parsed and checked ``rosbag2_bagfile_information`` of ``bag_dir/metadata.yaml``.

    The file is bag input like the MCAP data, so it is read with bounds (at most
    :data:`METADATA_MAX_BYTES`, no YAML aliases or tags, nesting-depth limit) and every field
    this package uses or passes on is type-checked. Raises BagError with one line naming the
    file and the field (e.g. ``...topic_metadata.offered_qos_profiles[0].depth: expected an
    integer, got 'abc'``); rosbag2 and this writer never produce such a file (it is written
    atomically), so it was damaged or crafted.
    """
    f = bag_dir / METADATA_FILE
    try:
        raw = safe_files.read_bounded(f, METADATA_MAX_BYTES)
    except safe_files.NotRegularFileError:
        raise BagMetadataError(f"cannot read {f}: not a regular file") from None
    except OSError as exc:
        raise BagError(f"cannot read {f}: {os_error_text(exc)}") from None
    if len(raw) > METADATA_MAX_BYTES:
        raise BagMetadataError(f"{f}: larger than {METADATA_MAX_BYTES} bytes; refusing to parse it")
    try:
        data = load_yaml(raw.decode("utf-8"), METADATA_MAX_BYTES)
    except UnicodeDecodeError as exc:
        raise BagMetadataError(f"{f}: not UTF-8 text (byte {exc.start})") from None
    except YamlInputError as exc:
        raise BagMetadataError(f"{f}: {exc}") from None
    key = "rosbag2_bagfile_information"
    info = data.get(key) if isinstance(data, dict) else None
    if not isinstance(info, dict):
        raise BagMetadataError(f"{f}: not a rosbag2 metadata file (no '{key}' mapping)")
    try:
        _check_info(info, key)
    except _FieldError as exc:
        raise BagMetadataError(f"{f}: {exc}") from None
    return info


class _FieldError(Exception):
    """A metadata field has the wrong type or range; the message starts with its path."""


_INT64 = (-(1 << 63), (1 << 64) - 1)   # what rosbag2 stores (int64 times, uint64 counts)


def _int(v: Any, where: str, lo: int = _INT64[0]) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= _INT64[1]:
        raise _FieldError(f"{where}: expected an integer in [{lo}, {_INT64[1]}], got {_short(v)}")
    return v


def _str(v: Any, where: str) -> str:
    if not isinstance(v, str):
        raise _FieldError(f"{where}: expected a string, got {_short(v)}")
    return v


def _map(v: Any, where: str) -> dict[Any, Any]:
    if not isinstance(v, dict):
        raise _FieldError(f"{where}: expected a mapping, got {_short(v)}")
    return v


def _list(v: Any, where: str) -> list[Any]:
    if not isinstance(v, list):
        raise _FieldError(f"{where}: expected a list, got {_short(v)}")
    return v


def _short(v: Any) -> str:
    text = repr(v)
    return f"{type(v).__name__} {text if len(text) <= 60 else text[:57] + '...'}"


def _time(d: Any, key: str, where: str) -> None:
    _int(_map(d, where).get(key, 0), f"{where}.{key}")


def _check_info(info: dict[str, Any], where: str) -> None:
    """Type-check the fields of a rosbag2_bagfile_information mapping (absent ones are fine:
    older versions lack some). Raises _FieldError."""
    for key in ("version", "message_count"):
        if key in info:
            _int(info[key], f"{where}.{key}", 0)
    for key in ("storage_identifier", "compression_format", "compression_mode", "ros_distro"):
        if info.get(key) is not None:
            _str(info[key], f"{where}.{key}")
    if "duration" in info:
        _time(info["duration"], "nanoseconds", f"{where}.duration")
    if "starting_time" in info:
        _time(info["starting_time"], "nanoseconds_since_epoch", f"{where}.starting_time")
    for i, p in enumerate(_list(info.get("relative_file_paths") or [], f"{where}.relative_file_paths")):
        _str(p, f"{where}.relative_file_paths[{i}]")
    for i, fr in enumerate(_list(info.get("files") or [], f"{where}.files")):
        w = f"{where}.files[{i}]"
        fr = _map(fr, w)
        _str(fr.get("path", ""), f"{w}.path")
        _int(fr.get("message_count", 0), f"{w}.message_count", 0)
        if "starting_time" in fr:
            _time(fr["starting_time"], "nanoseconds_since_epoch", f"{w}.starting_time")
        if "duration" in fr:
            _time(fr["duration"], "nanoseconds", f"{w}.duration")
    for i, t in enumerate(_list(info.get("topics_with_message_count") or [], f"{where}.topics_with_message_count")):
        w = f"{where}.topics_with_message_count[{i}]"
        t = _map(t, w)
        _int(t.get("message_count", 0), f"{w}.message_count", 0)
        tm = _map(t.get("topic_metadata", {}), f"{w}.topic_metadata")
        for key in ("name", "type", "serialization_format", "type_description_hash"):
            if tm.get(key) is not None:
                _str(tm[key], f"{w}.topic_metadata.{key}")
        qos = tm.get("offered_qos_profiles")
        if qos is not None:
            _check_qos(qos, f"{w}.topic_metadata.offered_qos_profiles")
    custom = _map(info.get("custom_data") or {}, f"{where}.custom_data")
    for k, v in custom.items():
        if isinstance(k, (dict, list)) or isinstance(v, (dict, list)):
            raise _FieldError(f"{where}.custom_data: keys and values must be scalars, got {_short(k)}: {_short(v)}")


def _check_qos(qos: Any, where: str) -> None:
    # version 9 stores a list of profiles; versions 4..8 a YAML string holding that list
    if isinstance(qos, str):
        try:
            qos = parse_qos_text(qos)
        except (YamlInputError, BagError) as exc:
            raise _FieldError(f"{where}: {exc}") from None
        return
    for i, p in enumerate(_list(qos, where)):
        try:
            QosProfile.from_dict(_map(p, f"{where}[{i}]"), f"{where}[{i}]")
        except BagError as exc:
            raise _FieldError(str(exc)) from None
