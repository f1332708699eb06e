"""Recovering a bag whose recorder was killed: :func:`recover_bag` rewrites each MCAP file as a
complete one from what the scanner salvages, and keeps the original bytes as ``<file>.orig``."""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from bezier_leap import safe_files

from .errors import BagCorruptError, BagError, BagMetadataError, os_error_text
from .format import DEFAULT_CHUNK_BYTES, LIBRARY, MAGIC, METADATA_FILE, ORIG_SUFFIX
from .metadata import FileStats, TopicInfo, bag_files, bag_info_dict, dump_yaml, write_atomic
from .qos import parse_qos_yaml
from .scanner import Channel, Scan, Schema, scan_mcap
from .writer import McapFile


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


def recover_bag(path: str | os.PathLike[str]) -> RecoverResult:
    """Turn an unfinished or truncated bag (e.g. a SIGKILLed recorder) into a readable one.

    ``path`` is a bag directory or an .mcap file. Each MCAP file is read front to back without
    seeking (complete records only, including those of a cut-off last chunk; chunks over the
    decompression cap are dropped with a note) and rewritten as a complete MCAP under its own
    name; **the original bytes are kept as ``<file>.mcap.orig``** (recovery refuses to run if
    such a name exists, so nothing is ever overwritten). For a bag directory metadata.yaml is
    rewritten with the recovered counts. The new files are fsynced before they replace the old
    names, and the directory after.

    Raises BagCorruptError naming the file if it is not an MCAP file, BagMetadataError if
    metadata.yaml is damaged (nothing is touched; move it away to recover from the MCAP files
    alone), BagError for other problems (an I/O error while writing leaves the original in place).
    """
    path = Path(path)
    try:
        bag_dir, files, meta = bag_files(path)
    except BagMetadataError as exc:
        raise BagMetadataError(f"{exc}; nothing was changed — move {METADATA_FILE} away to recover "
                               f"from the MCAP files alone") from None
    for f in files:
        orig = f.with_name(f.name + ORIG_SUFFIX)
        if os.path.lexists(orig):
            raise BagError(f"{orig} exists already (an earlier recovery?); move it away first — "
                           f"recovery never overwrites a kept original")
    # refuse planted symlinks at the names we will create, and check all files are MCAP,
    # before touching anything
    temps = [f.with_name(f.name + ".recovering") for f in files]
    if bag_dir is not None:
        temps.append(bag_dir / (METADATA_FILE + ".tmp"))
    for t in temps:
        try:
            safe_files.check_temp(t)
        except OSError as exc:
            raise BagError(f"cannot recover {bag_dir or path}: {os_error_text(exc)}; nothing was changed") from None
    for f in files:
        try:
            with open(f, "rb") as fh:
                head = fh.read(len(MAGIC))
        except OSError as exc:
            raise BagError(f"cannot read {f}: {os_error_text(exc)}") from None
        if head != MAGIC:
            what = "is empty" if not head else f"starts with {head[:8]!r}, not the MCAP magic"
            raise BagCorruptError(f"cannot recover {f}: not an MCAP file (it {what})")

    topics: dict[str, TopicInfo] = {}
    stats: list[FileStats] = []
    result = RecoverResult(path=bag_dir or path, files=[], originals=[], messages={}, was_complete=True,
                           problems=[], notes=[], bytes_salvaged=0, bytes_total=0)
    for f in files:
        tmp = f.with_name(f.name + ".recovering")
        try:
            # a leftover regular file of an interrupted recovery is replaced; a symlink is refused
            out = McapFile(tmp, DEFAULT_CHUNK_BYTES * 4, "none", temp=True)
        except OSError as exc:
            raise BagError(f"cannot recover {f}: cannot create {tmp}: {os_error_text(exc)}") from None
        try:
            scan = _copy_file(f, out, topics)
            out.stats.path = f.name
            custom = dict((meta or {}).get("custom_data") or {})
            custom.update({"recovered_from": f.name + ORIG_SUFFIX, "recovered_by": LIBRARY})
            out.finish(bag_info_dict([out.stats], [t for t in topics.values()], custom), fsync=True)
        except BaseException as exc:
            out.abandon()
            tmp.unlink(missing_ok=True)
            if isinstance(exc, OSError):
                raise BagError(f"cannot recover {f}: writing {tmp} failed: {os_error_text(exc)}; "
                               f"the original is unchanged") from None
            raise
        orig = f.with_name(f.name + ORIG_SUFFIX)
        try:
            os.replace(f, orig)
            os.replace(tmp, f)
            safe_files.fsync_dir(f.parent)
        except OSError as exc:
            raise BagError(f"cannot recover {f}: renaming failed: {os_error_text(exc)} "
                           f"(the recovered file is {tmp}, the original {orig if orig.exists() else f})") from None
        stats.append(out.stats)
        result.files.append(f)
        result.originals.append(orig)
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
        info = bag_info_dict(stats, list(topics.values()), custom)
        try:
            write_atomic(bag_dir / METADATA_FILE, dump_yaml({"rosbag2_bagfile_information": info}), fsync=True)
        except OSError as exc:
            raise BagError(f"recovered the MCAP files of {bag_dir}, but writing {METADATA_FILE} failed: "
                           f"{os_error_text(exc)}") from None
    return result


def _topic(ch: Channel, schema: Schema | None) -> TopicInfo:
    # the QoS text comes from the file: unreadable or malformed QoS is recorded as unknown
    return TopicInfo(ch.topic, schema.name if schema else "", ch.message_encoding,
                     parse_qos_yaml(ch.metadata.get("offered_qos_profiles", "")),
                     ch.metadata.get("topic_type_hash", ""))


def _copy_file(f: Path, out: McapFile, topics: dict[str, TopicInfo]) -> Scan:
    """Scan ``f`` and write every salvaged message (and every announced channel) to ``out``."""
    mapping: dict[int, int] = {}

    def channel(ch: Channel, schema: Schema | None) -> int:
        cid = mapping.get(ch.id)
        if cid is None:
            cid = mapping[ch.id] = out.add_channel(ch.topic, schema.name if schema else "",
                                                   schema.encoding if schema else "",
                                                   schema.data if schema else b"", ch.message_encoding, ch.metadata)
            topics.setdefault(ch.topic, _topic(ch, schema))
        return cid

    def on_message(ch: Channel, schema: Schema | None, log_time: int, pub_time: int, seq: int, data: bytes) -> None:
        out.write(channel(ch, schema), data, log_time, pub_time, seq)
        topics[ch.topic].message_count += 1

    scan = scan_mcap(f, on_message)
    # topics that were announced but have no message survive too
    for ch in scan.channels.values():
        channel(ch, scan.schemas.get(ch.schema_id))
    return scan
