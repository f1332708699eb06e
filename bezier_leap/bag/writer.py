"""Writing bags: :class:`BagWriter` (crash-safe: small chunks handed to the OS at least every
``chunk_interval_s``, metadata.yaml rewritten while recording) on one MCAP file writer
(:class:`McapFile`) that the recovery uses too."""
from __future__ import annotations

import errno
import io
import os
import time
from pathlib import Path
from typing import Any, Iterable, Mapping

from mcap.writer import CompressionType, Writer

from bezier_leap import safe_files

from .definitions import message_definition, normalize_type, type_description_hash
from .errors import BagError, BagExistsError, BagWriteError, os_error_text
from .format import (DEFAULT_CHUNK_BYTES, DEFAULT_CHUNK_INTERVAL_S, DEFAULT_METADATA_INTERVAL_S, LIBRARY,
                     MESSAGE_ENCODING, METADATA_FILE, PROFILE, ROS_DISTRO, SCHEMA_ENCODING)
from .metadata import FileStats, TopicInfo, bag_info_dict, dump_yaml, write_atomic
from .qos import QosProfile, qos_list, qos_yaml


def _open_exclusive(path: Path) -> io.BufferedWriter:
    """Create ``path`` (must not exist; a symlink there is refused, not followed). Kept as a
    function so tests can inject a failing file."""
    return os.fdopen(safe_files.create_new(path), "wb")


class McapFile:
    """One rosbag2-profile MCAP file being written. Not thread-safe (one writer thread)."""

    def __init__(self, path: Path, chunk_bytes: int, compression: str, temp: bool = False) -> None:
        """Create ``path`` (it must not exist; with ``temp`` a leftover regular file of that name
        is replaced, see :func:`bezier_leap.safe_files.create_temp`) and write the MCAP header."""
        comp = {"none": CompressionType.NONE, "": CompressionType.NONE, "zstd": CompressionType.ZSTD,
                "lz4": CompressionType.LZ4}.get(compression)
        if comp is None:
            raise BagError(f"unknown compression {compression!r} (use none, zstd or lz4)")
        self.path = path
        self._f = os.fdopen(safe_files.create_temp(path), "wb") if temp else _open_exclusive(path)
        self._w = Writer(self._f, chunk_size=int(chunk_bytes), compression=comp)
        self._w.start(profile=PROFILE, library=LIBRARY)
        self._schemas: dict[tuple[str, str, bytes], int] = {}
        self.stats = FileStats(path.name)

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

    def finish(self, rosbag2_metadata: Mapping[str, Any], fsync: bool = False) -> None:
        """Write the rosbag2 metadata record, the summary and the footer, and close the file
        (``fsync``: flushed to the disk before it is closed)."""
        self._w.add_metadata("rosbag2", {"serialized_metadata": dump_yaml(dict(rosbag2_metadata)).strip(),
                                         "ROS_DISTRO": ROS_DISTRO})
        self._w.finish()
        self._f.flush()
        if fsync:
            os.fsync(self._f.fileno())
        self._f.close()

    def abandon(self) -> None:
        """Close the file descriptor after a failure without writing anything more."""
        try:
            self._f.close()
        except OSError:
            pass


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
            raise BagError(f"cannot create bag directory {p}: {os_error_text(exc)}"
                           + (f" ({p.parent} is not writable)" if denied else "")) from None
        try:
            self._write_metadata()      # a bag directory is recognizable from the first moment
            self._file = McapFile(self.mcap_path, chunk_bytes, compression)
            self._file.flush(self._fsync)  # header on disk right away
            if self._fsync:
                # the new directory and the new MCAP file's entry must survive a power loss too
                # (metadata.yaml's rename already flushed the bag directory once)
                safe_files.fsync_dir(p)
                safe_files.fsync_dir(p.parent)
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
            raise BagError(f"cannot create bag files in {p}: {os_error_text(exc)}") from None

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
        qos = qos_list(qos_profiles)
        thash = type_hash if type_hash is not None else type_description_hash(full)
        try:
            cid = self._file.add_channel(topic, full, SCHEMA_ENCODING, text.encode(), serialization_format,
                                         {"offered_qos_profiles": qos_yaml(qos), "topic_type_hash": thash})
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
        stats = self._file.stats if hasattr(self, "_file") else FileStats(self.mcap_path.name)
        return bag_info_dict([stats], list(self._topics.values()), self._custom, self._open_ns)

    def _write_metadata(self) -> None:
        write_atomic(self.metadata_path, dump_yaml({"rosbag2_bagfile_information": self._info()}), self._fsync)

    def _check_writable(self) -> None:
        if self._error is not None:
            raise self._error
        if self._closed:
            raise BagError(f"bag {self.path} is closed")

    def _fail(self, exc: OSError) -> BagWriteError:
        self._error = BagWriteError(
            f"writing bag {self.path} failed: {os_error_text(exc)}. The {self._flushed} messages flushed "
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
            self._file.finish(self._info(), self._fsync)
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
