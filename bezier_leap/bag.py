"""rosbag2-compatible MCAP bags: writing (crash-safe), lenient recovery, reading, info.

ROS-free: messages are handled as serialized CDR bytes; decoding for plots goes through
``mcap-ros2-support`` with the definitions stored in the bag itself. The recorder node
(``recorder/node.py``) feeds :class:`BagWriter` from its subscriptions.

Bag layout (the rosbag2 "mcap" storage, metadata version 9, as written by ROS 2 Jazzy)::

    <bag>/                      a directory; must not exist before recording
      metadata.yaml             rosbag2_bagfile_information, version 9
      <bag>_0.mcap              profile "ros2"; schemas "ros2msg" (the .msg text followed by every
                                dependency, each after a "=====...=====\\nMSG: pkg/Type\\n" line);
                                channels "cdr" with metadata offered_qos_profiles (YAML) and
                                topic_type_hash (RIHS01_...); a "rosbag2" metadata record with
                                serialized_metadata (the YAML above) and ROS_DISTRO

Crash safety: messages go into small, uncompressed chunks that are closed and handed to the OS
at least every ``chunk_interval_s`` (0.2 s) or ``chunk_bytes`` (256 KiB), so a SIGKILL loses
at most the last fraction of a second (the page cache survives a killed process; only a power
loss needs ``fsync=True``). ``metadata.yaml`` is written when the bag is opened, rewritten about
once a second while recording (counts so far) and at close. A bag whose recorder was killed has
no MCAP summary/footer: :func:`recover_bag` reads it front to back without seeking, salvages
every complete record (also from a cut-off last chunk) and writes a complete file.

Times are nanoseconds since the Unix epoch (``log_time`` = when the recorder received the
message, ``publish_time`` = the publisher's source timestamp when known).
"""
from __future__ import annotations

import errno
import io
import json
import os
import struct
import sys
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, NamedTuple, Sequence

import yaml

__all__ = [
    "BagError",
    "BagExistsError",
    "BagCorruptError",
    "BagWriteError",
    "UnknownTypeError",
    "QosProfile",
    "BagWriter",
    "BagMessage",
    "BagInfo",
    "TopicInfo",
    "RecoverResult",
    "message_definition",
    "type_description_hash",
    "normalize_type",
    "recover_bag",
    "read_bag",
    "bag_info",
    "bench_writer",
    "bench_recorder",
]

METADATA_VERSION = 9
STORAGE_ID = "mcap"
ROS_DISTRO = "jazzy"
PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
LIBRARY = "bezier_leap 0.1.0 (mcap python writer)"
METADATA_FILE = "metadata.yaml"
#: a chunk is closed (and handed to the OS) at the latest after this long [s] ...
DEFAULT_CHUNK_INTERVAL_S = 0.2
#: ... or when it holds this many bytes
DEFAULT_CHUNK_BYTES = 256 * 1024
#: metadata.yaml is rewritten at most this often while recording [s]
DEFAULT_METADATA_INTERVAL_S = 1.0
DELIMITER = "=" * 80 + "\n"
#: RMW_DURATION_INFINITE as (sec, nsec), what the rmw reports for "no deadline" etc.
INFINITE = (9223372036, 854775807)
ORIG_SUFFIX = ".orig"

MAGIC = b"\x89MCAP0\r\n"
# MCAP opcodes (https://mcap.dev/spec)
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_METADATA, OP_DATA_END = 0x0C, 0x0F


# --------------------------------------------------------------------------------------------
# errors


class BagError(RuntimeError):
    """A bag cannot be created, written, read or recovered. The message names the path and cause."""


class BagExistsError(BagError):
    """The bag path exists already; nothing was touched."""


class BagCorruptError(BagError):
    """A file is not an MCAP file, or is damaged beyond what the operation tolerates."""


class BagWriteError(BagError):
    """Writing failed (disk full, I/O error). What was flushed before the error is kept on disk."""


class UnknownTypeError(BagError):
    """No message definition (.msg) is installed for a type, so it cannot be recorded."""


# --------------------------------------------------------------------------------------------
# message definitions and type hashes from the installed interface packages


def normalize_type(msgtype: str) -> str:
    """``pkg/Type`` or ``pkg/msg/Type`` -> ``pkg/msg/Type`` (the rosbag2 / rclpy spelling)."""
    parts = msgtype.strip().split("/")
    if len(parts) == 2 and all(parts):
        return f"{parts[0]}/msg/{parts[1]}"
    if len(parts) == 3 and all(parts):
        return msgtype.strip()
    raise UnknownTypeError(f"not a ROS message type name: {msgtype!r} (expected pkg/msg/Type)")


def _prefixes() -> list[Path]:
    """Install prefixes to search for ``share/<pkg>/msg``: AMENT_PREFIX_PATH, then this Python's
    prefix (the venv, where the ROS wheels and bezier_leap_msgs are installed)."""
    out: list[Path] = []
    for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) + [sys.prefix, sys.base_prefix]:
        if p and Path(p) not in out and (Path(p) / "share").is_dir():
            out.append(Path(p))
    return out


def _interface_file(pkg: str, kind: str, name: str, ext: str) -> Path | None:
    for prefix in _prefixes():
        f = prefix / "share" / pkg / kind / f"{name}{ext}"
        if f.is_file():
            return f
    return None


_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
               "int32", "uint32", "int64", "uint64", "string", "wstring"}


def _msg_dependencies(text: str, package: str) -> set[str]:
    """Non-primitive field types of a .msg text as ``pkg/Type`` (how rosbag2 names them)."""
    deps: set[str] = set()
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        token = line.split()[0]
        # strip array/bounded suffixes: float64[7], Foo[<=3], string<=10
        base = token.split("[", 1)[0].split("<=", 1)[0]
        if not base or base in _PRIMITIVES or "=" in base:
            continue
        if "/" not in base:
            base = "std_msgs/Header" if base == "Header" else f"{package}/{base}"
        deps.add(base)
    return deps


_DEF_CACHE: dict[str, str] = {}


def message_definition(msgtype: str) -> str:
    """The ``ros2msg`` schema text of a message type: its .msg file, then every dependency
    (recursively, each once) after a ``====...====\\nMSG: pkg/Type`` delimiter, exactly the
    layout rosbag2's LocalMessageDefinitionSource writes.

    Raises UnknownTypeError naming the type and the searched prefixes if a definition is missing.
    """
    full = normalize_type(msgtype)
    if full in _DEF_CACHE:
        return _DEF_CACHE[full]
    seen: set[str] = set()

    def load(pkg: str, name: str) -> tuple[str, set[str]]:
        f = _interface_file(pkg, "msg", name, ".msg")
        if f is None:
            searched = ", ".join(str(p / "share") for p in _prefixes()) or "(no prefixes)"
            raise UnknownTypeError(
                f"no message definition for {pkg}/msg/{name}: {pkg}/msg/{name}.msg not found under {searched} "
                f"(is the interface package installed? set AMENT_PREFIX_PATH)")
        text = f.read_text()
        return text, _msg_dependencies(text, pkg)

    def append(pkg: str, name: str, depth: int) -> str:
        if depth > 50:
            raise UnknownTypeError(f"message definition of {full} nests too deeply (recursive type?)")
        text, deps = load(pkg, name)
        for dep in sorted(deps):
            if dep in seen:
                continue
            seen.add(dep)
            dpkg, dname = dep.split("/")
            text += "\n" + DELIMITER + f"MSG: {dep}\n" + append(dpkg, dname, depth + 1)
        return text

    pkg, _, name = full.split("/")
    out = append(pkg, name, 0)
    _DEF_CACHE[full] = out
    return out


def type_description_hash(msgtype: str) -> str:
    """The RIHS01 type hash of an installed type (from ``share/<pkg>/msg/<Type>.json``, which
    rosidl generates), or "" if unknown. The recorder prefers the hash the graph reports."""
    try:
        pkg, kind, name = normalize_type(msgtype).split("/")
    except UnknownTypeError:
        return ""
    f = _interface_file(pkg, kind, name, ".json")
    if f is None:
        return ""
    try:
        for entry in json.loads(f.read_text()).get("type_hashes", []):
            if entry.get("type_name") == f"{pkg}/{kind}/{name}":
                return str(entry.get("hash_string", ""))
    except (OSError, ValueError, AttributeError):
        pass
    return ""


# --------------------------------------------------------------------------------------------
# QoS (the rosbag2 v9 YAML form)


@dataclass(frozen=True)
class QosProfile:
    """An offered QoS profile, in rosbag2's version-9 YAML vocabulary (rmw ``*_to_str`` names).

    Durations are (sec, nsec); (0, 0) means "unspecified" and :data:`INFINITE` "infinite".
    """

    history: str = "keep_last"          # keep_last | keep_all | system_default | unknown
    depth: int = 10
    reliability: str = "reliable"       # reliable | best_effort | system_default | best_available
    durability: str = "volatile"        # volatile | transient_local | system_default | best_available
    deadline: tuple[int, int] = (0, 0)
    lifespan: tuple[int, int] = (0, 0)
    liveliness: str = "automatic"       # automatic | manual_by_topic | system_default | best_available
    liveliness_lease_duration: tuple[int, int] = (0, 0)
    avoid_ros_namespace_conventions: bool = False

    def to_dict(self) -> dict[str, Any]:
        def d(t: tuple[int, int]) -> dict[str, int]:
            return {"sec": int(t[0]), "nsec": int(t[1])}

        return {"history": self.history, "depth": int(self.depth), "reliability": self.reliability,
                "durability": self.durability, "deadline": d(self.deadline), "lifespan": d(self.lifespan),
                "liveliness": self.liveliness, "liveliness_lease_duration": d(self.liveliness_lease_duration),
                "avoid_ros_namespace_conventions": bool(self.avoid_ros_namespace_conventions)}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "QosProfile":
        def t(v: Any) -> tuple[int, int]:
            return (int(v.get("sec", 0)), int(v.get("nsec", 0))) if isinstance(v, Mapping) else (0, 0)

        def s(v: Any, names: Sequence[str], default: str) -> str:
            # version <= 8 bags store enum integers (the rmw enum order)
            if isinstance(v, bool) or v is None:
                return default
            if isinstance(v, int):
                return names[v] if 0 <= v < len(names) else "unknown"
            return str(v)

        return cls(
            history=s(d.get("history"), ("system_default", "keep_last", "keep_all"), "keep_last"),
            depth=int(d.get("depth", 0) or 0),
            reliability=s(d.get("reliability"), ("system_default", "reliable", "best_effort"), "reliable"),
            durability=s(d.get("durability"), ("system_default", "transient_local", "volatile"), "volatile"),
            deadline=t(d.get("deadline")), lifespan=t(d.get("lifespan")),
            liveliness=s(d.get("liveliness"), ("system_default", "automatic", "manual_by_node", "manual_by_topic"),
                         "automatic"),
            liveliness_lease_duration=t(d.get("liveliness_lease_duration")),
            avoid_ros_namespace_conventions=bool(d.get("avoid_ros_namespace_conventions", False)),
        )


def _qos_list(profiles: Iterable[QosProfile | Mapping[str, Any]]) -> list[dict[str, Any]]:
    return [p.to_dict() if isinstance(p, QosProfile) else QosProfile.from_dict(p).to_dict() for p in profiles]


def _qos_yaml(qos: list[dict[str, Any]]) -> str:
    return yaml.safe_dump(qos, sort_keys=False, default_flow_style=False) if qos else "[]"


def _parse_qos_yaml(text: str) -> list[dict[str, Any]]:
    if not text:
        return []
    try:
        items = yaml.safe_load(text)
    except yaml.YAMLError:
        return []
    return _qos_list(items) if isinstance(items, list) and all(isinstance(x, Mapping) for x in items) else []


# --------------------------------------------------------------------------------------------
# metadata.yaml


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
class _FileStats:
    path: str
    start_ns: int | None = None
    end_ns: int | None = None
    count: int = 0

    def add(self, t: int) -> None:
        self.start_ns = t if self.start_ns is None or t < self.start_ns else self.start_ns
        self.end_ns = t if self.end_ns is None or t > self.end_ns else self.end_ns
        self.count += 1


def _bag_info_dict(files: Sequence[_FileStats], topics: Sequence[TopicInfo], custom: Mapping[str, str],
                   empty_start_ns: int = 0) -> dict[str, Any]:
    """``rosbag2_bagfile_information`` (version 9), keys in rosbag2's order."""
    starts = [f.start_ns for f in files if f.start_ns is not None]
    ends = [f.end_ns for f in files if f.end_ns is not None]
    start = min(starts) if starts else empty_start_ns
    duration = (max(ends) - start) if ends else 0

    def fstart(f: _FileStats) -> int:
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


def _dump_yaml(data: Any) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=False, allow_unicode=True)


def _write_atomic(path: Path, text: str, fsync: bool = False) -> None:
    """Replace ``path`` atomically (tmp + rename), so a crash never leaves half a metadata.yaml."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        if fsync:
            os.fsync(f.fileno())
    os.replace(tmp, path)


def _os_error_text(exc: OSError) -> str:
    name = errno.errorcode.get(exc.errno or 0, "")
    return f"{exc.strerror or exc}" + (f" ({name})" if name else "")


# --------------------------------------------------------------------------------------------
# the MCAP file (write side), shared by BagWriter and recover_bag


def _open_exclusive(path: Path) -> io.BufferedWriter:
    """Create ``path`` (must not exist). Kept as a function so tests can inject a failing file."""
    return open(path, "xb")


class _McapFile:
    """One rosbag2-profile MCAP file being written. Not thread-safe (one writer thread)."""

    def __init__(self, path: Path, chunk_bytes: int, compression: str) -> None:
        from mcap.writer import CompressionType, Writer

        comp = {"none": CompressionType.NONE, "": CompressionType.NONE, "zstd": CompressionType.ZSTD,
                "lz4": CompressionType.LZ4}.get(compression)
        if comp is None:
            raise BagError(f"unknown compression {compression!r} (use none, zstd or lz4)")
        self.path = path
        self._f = _open_exclusive(path)
        self._w = Writer(self._f, chunk_size=int(chunk_bytes), compression=comp)
        self._w.start(profile=PROFILE, library=LIBRARY)
        self._schemas: dict[tuple[str, str, bytes], int] = {}
        self.stats = _FileStats(path.name)

    def add_channel(self, topic: str, schema_name: str, schema_encoding: str, schema_data: bytes,
                    message_encoding: str, metadata: Mapping[str, str]) -> int:
        key = (schema_name, schema_encoding, schema_data)
        sid = self._schemas.get(key)
        if sid is None:
            sid = self._w.register_schema(name=schema_name, encoding=schema_encoding, data=schema_data)
            self._schemas[key] = sid
        return self._w.register_channel(topic=topic, message_encoding=message_encoding, schema_id=sid,
                                        metadata=dict(metadata))

    def write(self, channel_id: int, data: bytes, log_time: int, publish_time: int, sequence: int) -> None:
        self._w.add_message(channel_id=channel_id, log_time=log_time, data=data,
                            publish_time=publish_time, sequence=sequence)
        self.stats.add(log_time)

    def flush(self, fsync: bool = False) -> None:
        """Close the open chunk and hand everything to the OS (survives a killed process)."""
        self._w.flush()
        if fsync:
            os.fsync(self._f.fileno())

    def finish(self, rosbag2_metadata: Mapping[str, Any]) -> None:
        self._w.add_metadata("rosbag2", {"serialized_metadata": _dump_yaml(dict(rosbag2_metadata)).strip(),
                                         "ROS_DISTRO": ROS_DISTRO})
        self._w.finish()
        self._f.flush()
        self._f.close()

    def abandon(self) -> None:
        """Close the file descriptor after a failure without writing anything more."""
        try:
            self._f.close()
        except OSError:
            pass


# --------------------------------------------------------------------------------------------
# BagWriter


class BagWriter:
    """Write a rosbag2-layout MCAP bag (see the module docstring for the layout).

    Usage::

        with BagWriter("run1") as bag:
            tid = bag.add_topic("/joint_states", "sensor_msgs/msg/JointState",
                                qos_profiles=[QosProfile(reliability="best_effort", depth=5)])
            bag.write(tid, cdr_bytes, log_time_ns=time.time_ns())

    Not thread-safe: use it from one thread (the recorder's writer thread). Call :meth:`poll`
    when idle so the last chunk is flushed within ``chunk_interval_s`` even if messages stop.

    Errors are :class:`BagError` subclasses naming the path and the cause. After a write error
    (e.g. disk full) the writer refuses further writes; everything flushed before stays on disk
    and ``recover_bag`` makes it readable.
    """

    def __init__(self, path: str | os.PathLike[str], *, chunk_bytes: int = DEFAULT_CHUNK_BYTES,
                 chunk_interval_s: float = DEFAULT_CHUNK_INTERVAL_S,
                 metadata_interval_s: float = DEFAULT_METADATA_INTERVAL_S, compression: str = "none",
                 custom_data: Mapping[str, str] | None = None, fsync: bool = False) -> None:
        if chunk_bytes <= 0 or chunk_interval_s <= 0:
            raise BagError(f"chunk_bytes and chunk_interval_s must be > 0 (got {chunk_bytes}, {chunk_interval_s})")
        self.path = Path(path)
        self.mcap_path = self.path / f"{self.path.name}_0.mcap"
        self.metadata_path = self.path / METADATA_FILE
        self._chunk_interval = float(chunk_interval_s)
        self._metadata_interval = float(metadata_interval_s)
        self._fsync = bool(fsync)
        self._custom = {"recorder": LIBRARY, **{str(k): str(v) for k, v in (custom_data or {}).items()}}
        self._topics: dict[int, TopicInfo] = {}
        self._by_name: dict[str, int] = {}
        self._unflushed = 0           # messages in the open chunk
        self._flushed = 0             # messages handed to the OS
        self._last_flush = time.monotonic()
        self._last_meta = self._last_flush
        self._meta_dirty = False
        self._open_ns = time.time_ns()
        self._error: BagError | None = None
        self._closed = False
        self._create(chunk_bytes, compression)

    # ---- creation ----------------------------------------------------------------------
    def _create(self, chunk_bytes: int, compression: str) -> None:
        p = self.path
        if p.exists() or p.is_symlink():
            raise BagExistsError(f"bag path {p} already exists; refusing to overwrite it "
                                 f"(choose another output path or remove the old bag)")
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
            os.mkdir(p)  # atomic: if someone else created it meanwhile, we fail and touch nothing
        except FileExistsError:
            raise BagExistsError(f"bag path {p} already exists; refusing to overwrite it") from None
        except OSError as exc:
            denied = exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS)
            raise BagError(f"cannot create bag directory {p}: {_os_error_text(exc)}"
                           + (f" ({p.parent} is not writable)" if denied else "")) from None
        try:
            self._write_metadata()      # a bag directory is recognizable from the first moment
            self._file = _McapFile(self.mcap_path, chunk_bytes, compression)
            self._file.flush()          # header on disk right away
        except (OSError, BagError) as exc:
            # nothing was recorded yet: remove what we created so a retry can use the same path
            for f in (self.mcap_path, self.metadata_path, self.metadata_path.with_name(METADATA_FILE + ".tmp")):
                try:
                    f.unlink()
                except OSError:
                    pass
            try:
                p.rmdir()
            except OSError:
                pass
            if isinstance(exc, BagError):
                raise
            raise BagError(f"cannot create bag files in {p}: {_os_error_text(exc)}") from None

    # ---- topics ------------------------------------------------------------------------
    def add_topic(self, topic: str, msgtype: str, *, qos_profiles: Iterable[QosProfile | Mapping[str, Any]] = (),
                  type_hash: str | None = None, definition: str | None = None,
                  serialization_format: str = MESSAGE_ENCODING) -> int:
        """Register a topic; returns its id for :meth:`write`. The definition is gathered from
        the installed .msg files unless given (raises UnknownTypeError if there is none); the
        type hash defaults to the installed one."""
        self._check_writable()
        if topic in self._by_name:
            existing = self._topics[self._by_name[topic]]
            if existing.type != normalize_type(msgtype):
                raise BagError(f"topic {topic} is already recorded with type {existing.type}, not {msgtype}")
            return self._by_name[topic]
        full = normalize_type(msgtype)
        text = definition if definition is not None else message_definition(full)
        qos = _qos_list(qos_profiles)
        thash = type_hash if type_hash is not None else type_description_hash(full)
        try:
            cid = self._file.add_channel(topic, full, SCHEMA_ENCODING, text.encode(), serialization_format,
                                         {"offered_qos_profiles": _qos_yaml(qos), "topic_type_hash": thash})
        except OSError as exc:
            raise self._fail(exc) from None
        self._topics[cid] = TopicInfo(topic, full, serialization_format, qos, thash)
        self._by_name[topic] = cid
        self._meta_dirty = True
        self._maybe_metadata(force=True)  # the topic list is known right away, even after a crash
        return cid

    @property
    def topics(self) -> list[TopicInfo]:
        return list(self._topics.values())

    @property
    def message_count(self) -> int:
        return self._file.stats.count

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        return {t.name: t.message_count for t in self._topics.values()}

    @property
    def closed(self) -> bool:
        return self._closed

    # ---- writing -----------------------------------------------------------------------
    def write(self, topic: int | str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None,
              sequence: int = 0) -> None:
        """Append one serialized (CDR) message. ``topic`` is an id from add_topic or a topic name."""
        self._check_writable()
        cid = self._by_name.get(topic) if isinstance(topic, str) else topic
        info = self._topics.get(cid) if cid is not None else None
        if info is None:
            raise BagError(f"write to unknown topic {topic!r} in bag {self.path}: call add_topic first")
        try:
            self._file.write(cid, data, int(log_time_ns),
                             int(log_time_ns if publish_time_ns is None else publish_time_ns),
                             int(sequence) & 0xFFFFFFFF)
        except OSError as exc:
            raise self._fail(exc) from None
        info.message_count += 1
        self._unflushed += 1
        self._meta_dirty = True
        now = time.monotonic()
        if now - self._last_flush >= self._chunk_interval:
            self._flush(now)
        elif now - self._last_meta >= self._metadata_interval:
            self._maybe_metadata()

    def poll(self) -> None:
        """Flush the open chunk if it is older than ``chunk_interval_s``; rewrite metadata.yaml if
        due. Call this regularly when no messages arrive."""
        if self._closed or self._error is not None:
            return
        now = time.monotonic()
        if self._unflushed and now - self._last_flush >= self._chunk_interval:
            self._flush(now)
        elif now - self._last_meta >= self._metadata_interval:
            self._maybe_metadata()

    def flush(self) -> None:
        """Close the open chunk now and hand all data to the OS."""
        self._check_writable()
        self._flush(time.monotonic())

    def _flush(self, now: float) -> None:
        try:
            self._file.flush(self._fsync)
        except OSError as exc:
            raise self._fail(exc) from None
        self._flushed += self._unflushed
        self._unflushed = 0
        self._last_flush = now
        self._maybe_metadata()

    def _maybe_metadata(self, force: bool = False) -> None:
        now = time.monotonic()
        if not (force or (self._meta_dirty and now - self._last_meta >= self._metadata_interval)):
            return
        try:
            self._write_metadata()
        except OSError as exc:
            raise self._fail(exc) from None
        self._last_meta = now
        self._meta_dirty = False

    def _info(self) -> dict[str, Any]:
        stats = self._file.stats if hasattr(self, "_file") else _FileStats(self.mcap_path.name)
        return _bag_info_dict([stats], list(self._topics.values()), self._custom, self._open_ns)

    def _write_metadata(self) -> None:
        _write_atomic(self.metadata_path, _dump_yaml({"rosbag2_bagfile_information": self._info()}), self._fsync)

    def _check_writable(self) -> None:
        if self._error is not None:
            raise self._error
        if self._closed:
            raise BagError(f"bag {self.path} is closed")

    def _fail(self, exc: OSError) -> BagWriteError:
        self._error = BagWriteError(
            f"writing bag {self.path} failed: {_os_error_text(exc)}. The {self._flushed} messages flushed "
            f"before the error are kept in {self.mcap_path}; run `bezier_leap bag recover {self.path}` "
            f"to make them readable")
        return self._error

    # ---- closing -----------------------------------------------------------------------
    def close(self) -> None:
        """Finish the MCAP (summary, footer, rosbag2 metadata record) and write metadata.yaml.
        Idempotent. After an earlier write error only metadata.yaml is attempted and the
        stored error is raised again."""
        if self._closed:
            return
        self._closed = True
        if self._error is not None:
            self._file.abandon()
            try:
                self._write_metadata()
            except OSError:
                pass
            raise self._error
        try:
            self._file.finish(self._info())
            self._write_metadata()
        except OSError as exc:
            self._file.abandon()
            raise self._fail(exc) from None

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc: Any) -> None:
        if exc[0] is not None and self._error is not None:
            # the original error is already propagating; still close the file descriptor
            self._closed = True
            self._file.abandon()
            return
        self.close()


# --------------------------------------------------------------------------------------------
# lenient, non-seeking MCAP scanner (recovery, info on unfinished bags)


@dataclass
class _Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class _Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass
class _Scan:
    path: Path
    size: int
    profile: str = ""
    schemas: dict[int, _Schema] = field(default_factory=dict)
    channels: dict[int, _Channel] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)       # channel id -> messages seen
    orphans: int = 0                                            # messages of unknown channels
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    complete: bool = False                                      # footer + closing magic read
    problem: str = ""                                           # why the scan stopped early
    good_bytes: int = 0                                         # parsed up to this offset
    notes: list[str] = field(default_factory=list)
    start_ns: int | None = None
    end_ns: int | None = None


OnMessage = Callable[[_Channel, _Schema | None, int, int, int, bytes], None]


class _Buf:
    """Little-endian reader over a bytes object; raises _Short when data runs out."""

    __slots__ = ("b", "i")

    def __init__(self, b: bytes | memoryview, i: int = 0) -> None:
        self.b, self.i = b, i

    def take(self, n: int) -> bytes:
        if n < 0 or self.i + n > len(self.b):
            raise _Short()
        v = bytes(self.b[self.i:self.i + n])
        self.i += n
        return v

    def u16(self) -> int:
        return struct.unpack("<H", self.take(2))[0]

    def u32(self) -> int:
        return struct.unpack("<I", self.take(4))[0]

    def u64(self) -> int:
        return struct.unpack("<Q", self.take(8))[0]

    def string(self) -> str:
        return self.take(self.u32()).decode("utf-8", errors="replace")

    def strmap(self) -> dict[str, str]:
        end = self.u32() + self.i
        if end > len(self.b):
            raise _Short()
        out = {}
        while self.i < end:
            k = self.string()
            out[k] = self.string()
        return out


class _Short(Exception):
    pass


def _parse_records(scan: _Scan, body: bytes | memoryview, on_message: OnMessage | None, in_chunk: bool) -> int:
    """Parse a run of records (a chunk's content); returns the number of bytes of complete records."""
    b = _Buf(body)
    ok = 0
    while b.i + 9 <= len(body):
        op, length = struct.unpack_from("<BQ", body, b.i)
        if b.i + 9 + length > len(body):
            break
        rec = memoryview(body)[b.i + 9:b.i + 9 + length]
        b.i += 9 + length
        try:
            _handle_record(scan, op, rec, on_message)
        except _Short:
            scan.notes.append(f"malformed record (opcode 0x{op:02x}) {'in a chunk' if in_chunk else ''} skipped")
        ok = b.i
    return ok


def _handle_record(scan: _Scan, op: int, rec: bytes | memoryview, on_message: OnMessage | None) -> None:
    r = _Buf(rec)
    if op == OP_SCHEMA:
        sid = r.u16()
        name, enc = r.string(), r.string()
        data = r.take(r.u32())
        if sid:
            scan.schemas[sid] = _Schema(sid, name, enc, data)
    elif op == OP_CHANNEL:
        cid, sid = r.u16(), r.u16()
        topic, enc = r.string(), r.string()
        scan.channels[cid] = _Channel(cid, sid, topic, enc, r.strmap())
    elif op == OP_MESSAGE:
        cid, seq, log_time, pub_time = struct.unpack_from("<HIQQ", rec, 0) if len(rec) >= 22 else (None,) * 4
        if cid is None:
            raise _Short()
        ch = scan.channels.get(cid)
        if ch is None:
            scan.orphans += 1
            return
        scan.counts[cid] = scan.counts.get(cid, 0) + 1
        scan.start_ns = log_time if scan.start_ns is None else min(scan.start_ns, log_time)
        scan.end_ns = log_time if scan.end_ns is None else max(scan.end_ns, log_time)
        if on_message is not None:
            on_message(ch, scan.schemas.get(ch.schema_id), log_time, pub_time, seq, bytes(rec[22:]))
    elif op == OP_METADATA:
        name = r.string()
        scan.metadata[name] = r.strmap()


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise ValueError(f"unsupported chunk compression {compression!r}")


def _scan_mcap(path: Path, on_message: OnMessage | None = None) -> _Scan:
    """Read an MCAP front to back, tolerating a cut-off end; never seeks backwards.

    Raises BagCorruptError if the file is not an MCAP file at all. Otherwise returns what was
    found; ``scan.problem`` says why the scan stopped before the footer, if it did.
    """
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise BagError(f"cannot open {path}: {_os_error_text(exc)}") from None
    with f:
        size = os.fstat(f.fileno()).st_size
        scan = _Scan(path=path, size=size)
        head = f.read(len(MAGIC))
        if head != MAGIC:
            what = "is empty" if not head else f"starts with {head[:8]!r}, not the MCAP magic {MAGIC!r}"
            raise BagCorruptError(f"{path} is not an MCAP file: it {what}")
        scan.good_bytes = len(MAGIC)
        first = True
        while True:
            hdr = f.read(9)
            if len(hdr) == 0:
                scan.problem = "the file ends without an MCAP footer (recording was not closed)"
                break
            if len(hdr) < 9:
                scan.problem = f"the file is cut off inside a record header at byte {scan.good_bytes}"
                break
            op, length = struct.unpack("<BQ", hdr)
            if first and op != OP_HEADER:
                raise BagCorruptError(f"{path} is not a valid MCAP file: first record has opcode 0x{op:02x}, "
                                      f"expected a header")
            first = False
            remaining = size - (scan.good_bytes + 9)
            if length > remaining:
                # the last record is cut off: salvage what is complete inside a cut-off chunk
                body = f.read(remaining)
                scan.problem = (f"the file is cut off inside a record (opcode 0x{op:02x}, {length} bytes) "
                                f"at byte {scan.good_bytes}")
                if op == OP_CHUNK:
                    _salvage_chunk(scan, body, on_message, partial=True)
                break
            body = f.read(length)
            if len(body) < length:
                scan.problem = f"short read at byte {scan.good_bytes}"
                break
            try:
                if op == OP_HEADER:
                    b = _Buf(body)
                    scan.profile = b.string()
                elif op == OP_CHUNK:
                    _salvage_chunk(scan, body, on_message, partial=False)
                elif op == OP_FOOTER:
                    scan.good_bytes += 9 + length
                    tail = f.read(len(MAGIC))
                    if tail == MAGIC:
                        scan.complete = True
                        scan.problem = ""
                    else:
                        scan.problem = "the footer is not followed by the closing MCAP magic"
                    break
                else:
                    _handle_record(scan, op, body, on_message)
            except _Short:
                scan.notes.append(f"malformed record (opcode 0x{op:02x}) at byte {scan.good_bytes} skipped")
            scan.good_bytes += 9 + length
    return scan


def _salvage_chunk(scan: _Scan, body: bytes, on_message: OnMessage | None, partial: bool) -> None:
    b = _Buf(body)
    try:
        b.u64(), b.u64()
        usize = b.u64()
        crc = b.u32()
        compression = b.string()
        rlen = b.u64()
    except _Short:
        scan.notes.append("a cut-off chunk too short to hold any message was dropped")
        return
    records = memoryview(body)[b.i:b.i + rlen]
    if partial or len(records) < rlen:
        if compression:
            scan.notes.append(f"a cut-off {compression}-compressed chunk cannot be salvaged and was dropped")
            return
        _parse_records(scan, records, on_message, in_chunk=True)
        return
    try:
        data = _decompress(compression, bytes(records), usize)
    except Exception as exc:  # noqa: BLE001 - any decompressor failure means: this chunk is lost
        scan.notes.append(f"a chunk could not be decompressed ({exc}) and was dropped")
        return
    if crc and zlib.crc32(data) != crc:
        scan.notes.append("a chunk failed its CRC check; its complete records were kept")
    _parse_records(scan, data, on_message, in_chunk=True)


# --------------------------------------------------------------------------------------------
# recovery


@dataclass
class RecoverResult:
    """What :func:`recover_bag` did. ``messages`` counts saved messages per topic."""

    path: Path                       # the bag directory (or the file, for a lone .mcap)
    files: list[Path]                # recovered, complete MCAP files (same names as before)
    originals: list[Path]            # the original bytes, kept as <file>.orig
    messages: dict[str, int]
    was_complete: bool               # every file already had a valid footer
    problems: list[str]              # per file: why it was incomplete
    notes: list[str]
    bytes_salvaged: int
    bytes_total: int

    @property
    def total(self) -> int:
        return sum(self.messages.values())

    def summary(self) -> str:
        lines = [f"recovered {self.path}: saved {self.total} messages"
                 + (" (the bag was already complete)" if self.was_complete else "")]
        for topic, n in sorted(self.messages.items()):
            lines.append(f"  {topic}: {n}")
        for p in self.problems:
            lines.append(f"  problem: {p}")
        for n in self.notes:
            lines.append(f"  note: {n}")
        if self.bytes_total:
            lines.append(f"  read {self.bytes_salvaged} of {self.bytes_total} bytes; originals kept as "
                         + ", ".join(str(o.name) for o in self.originals))
        return "\n".join(lines)


def _bag_files(path: Path) -> tuple[Path | None, list[Path], dict[str, Any] | None]:
    """(bag dir or None, its MCAP files, parsed metadata or None) for a bag dir or an .mcap file."""
    if not path.exists():
        raise BagError(f"no such bag or file: {path}")
    if path.is_file():
        parent = path.parent
        meta = _read_metadata(parent) if (parent / METADATA_FILE).is_file() else None
        return (parent if meta is not None else None), [path], meta
    meta = _read_metadata(path) if (path / METADATA_FILE).is_file() else None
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


def _read_metadata(bag_dir: Path) -> dict[str, Any] | None:
    """The parsed ``rosbag2_bagfile_information``, or None if metadata.yaml is unreadable."""
    try:
        data = yaml.safe_load((bag_dir / METADATA_FILE).read_text())
    except (OSError, yaml.YAMLError, UnicodeDecodeError):
        return None
    info = data.get("rosbag2_bagfile_information") if isinstance(data, dict) else None
    return info if isinstance(info, dict) else None


def recover_bag(path: str | os.PathLike[str]) -> RecoverResult:
    """Turn an unfinished or truncated bag (e.g. a SIGKILLed recorder) into a readable one.

    ``path`` is a bag directory or an .mcap file. Each MCAP file is read front to back without
    seeking (complete records only, including those of a cut-off last chunk) and rewritten as a
    complete MCAP under its own name; **the original bytes are kept as ``<file>.mcap.orig``**
    (recovery refuses to run if such a file exists, so nothing is ever overwritten). For a bag
    directory metadata.yaml is rewritten with the recovered counts.

    Raises BagCorruptError naming the file if it is not an MCAP file, BagError for other problems.
    """
    path = Path(path)
    bag_dir, files, meta = _bag_files(path)
    for f in files:
        orig = f.with_name(f.name + ORIG_SUFFIX)
        if orig.exists():
            raise BagError(f"{orig} exists already (an earlier recovery?); move it away first — "
                           f"recovery never overwrites a kept original")
    # check all files are MCAP before touching anything
    for f in files:
        with open(f, "rb") as fh:
            head = fh.read(len(MAGIC))
        if head != MAGIC:
            what = "is empty" if not head else f"starts with {head[:8]!r}, not the MCAP magic"
            raise BagCorruptError(f"cannot recover {f}: not an MCAP file (it {what})")

    topics: dict[str, TopicInfo] = {}
    stats: list[_FileStats] = []
    result = RecoverResult(path=bag_dir or path, files=[], originals=[], messages={}, was_complete=True,
                           problems=[], notes=[], bytes_salvaged=0, bytes_total=0)
    for f in files:
        tmp = f.with_name(f.name + ".recovering")
        if tmp.exists():
            tmp.unlink()  # our own leftover from an interrupted recovery
        out = _McapFile(tmp, DEFAULT_CHUNK_BYTES * 4, "none")
        mapping: dict[int, int] = {}

        def on_message(ch: _Channel, schema: _Schema | None, log_time: int, pub_time: int, seq: int,
                       data: bytes, _out: _McapFile = out, _map: dict[int, int] = mapping) -> None:
            cid = _map.get(ch.id)
            if cid is None:
                name = schema.name if schema else ""
                cid = _out.add_channel(ch.topic, name, schema.encoding if schema else "",
                                       schema.data if schema else b"", ch.message_encoding, ch.metadata)
                _map[ch.id] = cid
                if ch.topic not in topics:
                    topics[ch.topic] = TopicInfo(
                        ch.topic, name, ch.message_encoding,
                        _parse_qos_yaml(ch.metadata.get("offered_qos_profiles", "")),
                        ch.metadata.get("topic_type_hash", ""))
            _out.write(cid, data, log_time, pub_time, seq)
            topics[ch.topic].message_count += 1

        try:
            scan = _scan_mcap(f, on_message)
        except BaseException:
            out.abandon()
            tmp.unlink(missing_ok=True)
            raise
        # topics that were announced but have no message survive too
        for ch in scan.channels.values():
            if ch.id not in mapping:
                schema = scan.schemas.get(ch.schema_id)
                mapping[ch.id] = out.add_channel(ch.topic, schema.name if schema else "",
                                                 schema.encoding if schema else "",
                                                 schema.data if schema else b"", ch.message_encoding, ch.metadata)
                topics.setdefault(ch.topic, TopicInfo(
                    ch.topic, schema.name if schema else "", ch.message_encoding,
                    _parse_qos_yaml(ch.metadata.get("offered_qos_profiles", "")),
                    ch.metadata.get("topic_type_hash", "")))
        out.stats.path = f.name
        custom = dict((meta or {}).get("custom_data") or {})
        custom.update({"recovered_from": f.name + ORIG_SUFFIX, "recovered_by": LIBRARY})
        info = _bag_info_dict([out.stats], [t for t in topics.values()], custom)
        out.finish(info)
        os.replace(f, f.with_name(f.name + ORIG_SUFFIX))
        os.replace(tmp, f)
        stats.append(out.stats)
        result.files.append(f)
        result.originals.append(f.with_name(f.name + ORIG_SUFFIX))
        result.was_complete &= scan.complete
        if scan.problem:
            result.problems.append(f"{f.name}: {scan.problem}")
        result.notes += [f"{f.name}: {n}" for n in dict.fromkeys(scan.notes)]
        if scan.orphans:
            result.notes.append(f"{f.name}: {scan.orphans} messages of channels whose definition was lost were dropped")
        result.bytes_salvaged += scan.good_bytes
        result.bytes_total += scan.size
    result.messages = {t.name: t.message_count for t in topics.values()}
    if bag_dir is not None:
        custom = dict((meta or {}).get("custom_data") or {})
        custom.update({"recovered_by": LIBRARY})
        info = _bag_info_dict(stats, list(topics.values()), custom)
        _write_atomic(bag_dir / METADATA_FILE, _dump_yaml({"rosbag2_bagfile_information": info}))
    return result


# --------------------------------------------------------------------------------------------
# reading


class BagMessage(NamedTuple):
    """One decoded message: topic, type (pkg/msg/Type), receive time [ns since epoch], message."""

    topic: str
    type: str
    stamp_ns: int
    msg: Any


def _open_reader(f: Path) -> Any:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    fh = open(f, "rb")
    return fh, make_reader(fh, decoder_factories=[DecoderFactory()])


def read_bag(path: str | os.PathLike[str], topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """Decode every message of a bag (directory or .mcap file) in time order, with the
    definitions stored in the bag (mcap-ros2-support). ``topics`` restricts to those topics.

    Raises BagCorruptError naming the file if it is not a complete, readable MCAP (an
    unfinished recording needs ``bezier_leap bag recover`` first).
    """
    from mcap.exceptions import McapError

    _, files, _ = _bag_files(Path(path))
    wanted = list(topics) if topics is not None else None
    for f in files:
        with open(f, "rb") as fh:
            head = fh.read(len(MAGIC))
        if head != MAGIC:
            what = "is empty" if not head else f"starts with {head[:8]!r}"
            raise BagCorruptError(f"cannot read {f}: not an MCAP file (it {what})")
        scan_hint = f"; if the recorder was killed, run `bezier_leap bag recover {path}` first"
        try:
            fh, reader = _open_reader(f)
        except OSError as exc:
            raise BagError(f"cannot open {f}: {_os_error_text(exc)}") from None
        with fh:
            try:
                summary = reader.get_summary()
            except (McapError, struct.error, ValueError, EOFError) as exc:
                raise BagCorruptError(f"cannot read {f}: the MCAP summary is damaged ({exc}){scan_hint}") from None
            if summary is None:
                raise BagCorruptError(f"cannot read {f}: the MCAP file is unfinished (no summary/footer){scan_hint}")
            try:
                for schema, channel, message, decoded in reader.iter_decoded_messages(topics=wanted):
                    yield BagMessage(channel.topic, normalize_type(schema.name) if schema else "",
                                     message.log_time, decoded)
            except (McapError, struct.error, ValueError, EOFError, IndexError, KeyError) as exc:
                raise BagCorruptError(f"cannot read {f}: {type(exc).__name__}: {exc}{scan_hint}") from None


@dataclass
class BagInfo:
    """Summary of a bag, computed from the MCAP files themselves (no ROS graph needed)."""

    path: Path
    files: list[Path]
    topics: list[TopicInfo]
    message_count: int
    start_ns: int | None
    end_ns: int | None
    complete: bool                   # every file has its footer (closed cleanly)
    problems: list[str]
    size_bytes: int
    ros_distro: str = ""
    custom_data: dict[str, str] = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return 0.0 if self.start_ns is None or self.end_ns is None else (self.end_ns - self.start_ns) * 1e-9

    def format(self) -> str:
        import datetime

        lines = [f"bag:        {self.path}"]
        lines.append(f"files:      {', '.join(f.name for f in self.files)} ({self.size_bytes / 1e6:.2f} MB)")
        lines.append(f"state:      {'complete' if self.complete else 'UNFINISHED — run `bezier_leap bag recover`'}")
        for p in self.problems:
            lines.append(f"            {p}")
        if self.start_ns is not None:
            start = datetime.datetime.fromtimestamp(self.start_ns * 1e-9, tz=datetime.timezone.utc)
            lines.append(f"start:      {start.isoformat(timespec='milliseconds')} ({self.start_ns * 1e-9:.3f})")
        lines.append(f"duration:   {self.duration_s:.3f} s")
        lines.append(f"messages:   {self.message_count}")
        if self.ros_distro:
            lines.append(f"ros_distro: {self.ros_distro}")
        lines.append("topics:")
        width = max([len(t.name) for t in self.topics] + [5])
        for t in sorted(self.topics, key=lambda t: t.name):
            qos = t.offered_qos_profiles[0] if t.offered_qos_profiles else {}
            q = f"{qos.get('reliability', '?')}/{qos.get('durability', '?')}" if qos else "qos unknown"
            rate = (f"{t.message_count / self.duration_s:8.1f} Hz" if self.duration_s > 0 and t.message_count > 1
                    else " " * 11)
            lines.append(f"  {t.name:<{width}}  {t.message_count:8d} msgs {rate}  {t.type}  [{q}]")
        return "\n".join(lines)


def _summary_scan(f: Path) -> _Scan | None:
    """A _Scan filled from a complete file's summary section (fast: no pass over the data), or
    None if the file has no usable summary (then the caller scans it front to back)."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    try:
        with open(f, "rb") as fh:
            if fh.read(len(MAGIC)) != MAGIC:
                return None
            fh.seek(0)
            reader = make_reader(fh)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                return None
            metadata = {r.name: dict(r.metadata) for r in reader.iter_metadata()}
            size = os.fstat(fh.fileno()).st_size
    except (McapError, struct.error, ValueError, EOFError, OSError):
        return None
    st = summary.statistics
    scan = _Scan(path=f, size=size, complete=True, good_bytes=size, metadata=metadata)
    scan.schemas = {i: _Schema(i, x.name, x.encoding, x.data) for i, x in summary.schemas.items()}
    scan.channels = {i: _Channel(i, c.schema_id, c.topic, c.message_encoding, dict(c.metadata))
                     for i, c in summary.channels.items()}
    scan.counts = {int(i): int(n) for i, n in st.channel_message_counts.items()}
    if st.message_count:
        scan.start_ns, scan.end_ns = int(st.message_start_time), int(st.message_end_time)
    return scan


def bag_info(path: str | os.PathLike[str]) -> BagInfo:
    """Topics, types, counts, times and state of a bag. Works on unfinished bags too (counts
    what a recovery would save). Raises BagCorruptError for a file that is not an MCAP."""
    p = Path(path)
    bag_dir, files, meta = _bag_files(p)
    topics: dict[str, TopicInfo] = {}
    total, starts, ends, problems, complete, size = 0, [], [], [], True, 0
    custom: dict[str, str] = {}
    distro = str((meta or {}).get("ros_distro", "") or "")
    for f in files:
        scan = _summary_scan(f) or _scan_mcap(f)
        size += scan.size
        complete &= scan.complete
        if scan.problem:
            problems.append(f"{f.name}: {scan.problem}")
        for cid, ch in scan.channels.items():
            schema = scan.schemas.get(ch.schema_id)
            t = topics.setdefault(ch.topic, TopicInfo(
                ch.topic, schema.name if schema else "", ch.message_encoding,
                _parse_qos_yaml(ch.metadata.get("offered_qos_profiles", "")), ch.metadata.get("topic_type_hash", "")))
            t.message_count += scan.counts.get(cid, 0)
            total += scan.counts.get(cid, 0)
        if scan.start_ns is not None:
            starts.append(scan.start_ns)
            ends.append(scan.end_ns)
        rec = scan.metadata.get("rosbag2", {})
        if rec.get("ROS_DISTRO"):
            distro = distro or rec["ROS_DISTRO"]
    if meta is not None:
        custom = {str(k): str(v) for k, v in (meta.get("custom_data") or {}).items()}
    return BagInfo(path=bag_dir or p, files=files, topics=list(topics.values()), message_count=total,
                   start_ns=min(starts) if starts else None, end_ns=max(ends) if ends else None,
                   complete=complete, problems=problems, size_bytes=size, ros_distro=distro, custom_data=custom)


# --------------------------------------------------------------------------------------------
# benchmarks


def bench_writer(n: int = 40000, payload_bytes: int = 120, out_dir: str | os.PathLike[str] | None = None) -> dict[str, float]:
    """ROS-free BagWriter throughput: ``n`` messages of ``payload_bytes`` on two topics.
    Returns {"messages": n, "seconds": s, "rate_hz": n/s, "us_per_message": ...}."""
    import tempfile

    base = Path(out_dir) if out_dir else Path(tempfile.mkdtemp(prefix="bezier_leap_bench."))
    bag_path = base / f"bench_writer_{os.getpid()}_{time.time_ns()}"
    data = bytes(range(256)) * (payload_bytes // 256 + 1)
    data = b"\x00\x01\x00\x00" + data[: max(0, payload_bytes - 4)]
    with BagWriter(bag_path) as bag:
        a = bag.add_topic("/bench/a", "std_msgs/msg/String")
        b = bag.add_topic("/bench/b", "std_msgs/msg/String")
        t0 = time.perf_counter()
        now = time.time_ns()
        for i in range(n):
            bag.write(a if i & 1 else b, data, now + i * 125_000)
        bag.poll()
        dt = time.perf_counter() - t0
    size = bag.mcap_path.stat().st_size
    return {"messages": float(n), "seconds": dt, "rate_hz": n / dt, "us_per_message": dt / n * 1e6,
            "bytes": float(size)}


def _cpu_seconds(pid: int) -> float | None:
    """utime + stime of a process [s] from /proc (Linux), None elsewhere."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def bench_recorder(rate_hz: float = 4000.0, seconds: float = 5.0, out_dir: str | os.PathLike[str] | None = None,
                   quiet: bool = False, recorder_args: Sequence[str] = ()) -> dict[str, Any]:
    """Sustained recorder throughput over real DDS: a publisher process sends ``/joint_states``
    and ``/joint_command`` at ``rate_hz`` each for ``seconds``; a recorder process records them.
    Afterwards the bag is read and the received sequence numbers counted.

    Returns a dict with per-topic published/recorded counts, loss fraction, achieved publish
    rate and recorded rate [Hz]. Runs ``python -m recorder.node`` (needs the ROS environment;
    set ROS_DOMAIN_ID to isolate it).
    """
    import signal
    import subprocess
    import tempfile

    base = Path(out_dir) if out_dir else Path(tempfile.mkdtemp(prefix="bezier_leap_bench."))
    base.mkdir(parents=True, exist_ok=True)
    bag_path = base / f"bench_recorder_{os.getpid()}_{time.time_ns()}"
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ)
    env["PYTHONPATH"] = str(root) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    log = open(base / f"{bag_path.name}.recorder.log", "w+")
    rec = subprocess.Popen([sys.executable, "-m", "recorder.node", "--out", str(bag_path),
                            "--topics", "/joint_states", "/joint_command", *recorder_args],
                           stdout=log, stderr=subprocess.STDOUT, env=env, cwd=str(root))
    pub_out = ""
    try:
        deadline = time.monotonic() + 30
        while "recording to" not in (log.seek(0) or log.read()):
            if rec.poll() is not None or time.monotonic() > deadline:
                raise BagError(f"recorder did not start:\n{log.read()}")
            time.sleep(0.05)
        cpu0, wall0 = _cpu_seconds(rec.pid), time.monotonic()
        pub = subprocess.run([sys.executable, "-m", "recorder.node", "--bench-publish", "--rate", str(rate_hz),
                              "--seconds", str(seconds), "--wait-subscribers", "2"],
                             capture_output=True, text=True, env=env, cwd=str(root), timeout=seconds + 60)
        pub_out = pub.stdout + pub.stderr
        if pub.returncode != 0:
            raise BagError(f"bench publisher failed ({pub.returncode}):\n{pub_out}")
        cpu1, wall1 = _cpu_seconds(rec.pid), time.monotonic()
        time.sleep(0.5)  # let the last messages arrive before stopping
    finally:
        if rec.poll() is None:
            rec.send_signal(signal.SIGINT)
            try:
                rec.wait(20)
            except subprocess.TimeoutExpired:
                rec.kill()
                rec.wait(5)
        log.seek(0)
        rec_out = log.read()
        log.close()
    published = json.loads(pub_out.strip().splitlines()[-1])
    seqs: dict[str, set[int]] = {"/joint_states": set(), "/joint_command": set()}
    stamps: dict[str, list[int]] = {"/joint_states": [], "/joint_command": []}
    for m in read_bag(bag_path):
        if m.topic == "/joint_command":
            seqs[m.topic].add(int(m.msg.sequence))
        else:
            seqs[m.topic].add(int(round(m.msg.position[0])))
        stamps[m.topic].append(m.stamp_ns)
    out: dict[str, Any] = {"rate_hz_target": rate_hz, "seconds": seconds,
                           "publish_rate_hz": published["rate_hz"], "bag": str(bag_path),
                           # recorder CPU while the publisher ran (incl. its ~1 s start/match wait)
                           "recorder_cpu_fraction": ((cpu1 - cpu0) / (wall1 - wall0)
                                                     if cpu0 is not None and cpu1 is not None else float("nan"))}
    for topic in seqs:
        n_pub = int(published["count"])
        n_rec = len(seqs[topic])
        st = sorted(stamps[topic])
        span = (st[-1] - st[0]) * 1e-9 if len(st) > 1 else 0.0
        out[topic] = {"published": n_pub, "recorded": n_rec, "loss": 1.0 - n_rec / n_pub if n_pub else 0.0,
                      "recorded_rate_hz": (len(st) - 1) / span if span > 0 else 0.0}
    out["recorder_log_tail"] = rec_out.strip().splitlines()[-3:]
    if not quiet:
        print(f"recorder benchmark: {rate_hz:.0f} Hz x 2 topics for {seconds:.1f} s "
              f"(publisher achieved {published['rate_hz']:.0f} Hz per topic)")
        print(f"  {'topic':16s} {'published':>10s} {'recorded':>10s} {'loss':>8s} {'rate [Hz]':>10s}")
        for topic in seqs:
            r = out[topic]
            print(f"  {topic:16s} {r['published']:10d} {r['recorded']:10d} {r['loss'] * 100:7.2f}% "
                  f"{r['recorded_rate_hz']:10.1f}")
        print(f"  recorder CPU: {out['recorder_cpu_fraction'] * 100:.0f}% of one core")
    return out
