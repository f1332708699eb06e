"""Recovering a bag whose recorder was killed: :func:`recover_bag` rewrites each MCAP file as a
complete one from what the scanner salvages, and keeps the original bytes as ``<file>.orig``."""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from .errors import BagCorruptError, BagError
from .format import DEFAULT_CHUNK_BYTES, LIBRARY, MAGIC, METADATA_FILE, ORIG_SUFFIX
from .metadata import FileStats, TopicInfo, bag_files, bag_info_dict, dump_yaml, write_atomic
from .qos import parse_qos_yaml
from .scanner import Channel, Schema, scan_mcap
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
    seeking (complete records only, including those of a cut-off last chunk) and rewritten as a
    complete MCAP under its own name; **the original bytes are kept as ``<file>.mcap.orig``**
    (recovery refuses to run if such a file exists, so nothing is ever overwritten). For a bag
    directory metadata.yaml is rewritten with the recovered counts.

    Raises BagCorruptError naming the file if it is not an MCAP file, BagError for other problems.
    """
    path = Path(path)
    bag_dir, files, meta = bag_files(path)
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
    stats: list[FileStats] = []
    result = RecoverResult(path=bag_dir or path, files=[], originals=[], messages={}, was_complete=True,
                           problems=[], notes=[], bytes_salvaged=0, bytes_total=0)
    for f in files:
        tmp = f.with_name(f.name + ".recovering")
        if tmp.exists():
            tmp.unlink()  # our own leftover from an interrupted recovery
        out = McapFile(tmp, DEFAULT_CHUNK_BYTES * 4, "none")
        mapping: dict[int, int] = {}

        def on_message(ch: Channel, schema: Schema | None, log_time: int, pub_time: int, seq: int,
                       data: bytes, _out: McapFile = out, _map: dict[int, int] = mapping) -> None:
            cid = _map.get(ch.id)
            if cid is None:
                name = schema.name if schema else ""
                cid = _out.add_channel(ch.topic, name, schema.encoding if schema else "",
                                       schema.data if schema else b"", ch.message_encoding, ch.metadata)
                _map[ch.id] = cid
                if ch.topic not in topics:
                    topics[ch.topic] = TopicInfo(
                        ch.topic, name, ch.message_encoding,
                        parse_qos_yaml(ch.metadata.get("offered_qos_profiles", "")),
                        ch.metadata.get("topic_type_hash", ""))
            _out.write(cid, data, log_time, pub_time, seq)
            topics[ch.topic].message_count += 1

        try:
            scan = scan_mcap(f, on_message)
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
                    parse_qos_yaml(ch.metadata.get("offered_qos_profiles", "")),
                    ch.metadata.get("topic_type_hash", "")))
        out.stats.path = f.name
        custom = dict((meta or {}).get("custom_data") or {})
        custom.update({"recovered_from": f.name + ORIG_SUFFIX, "recovered_by": LIBRARY})
        info = bag_info_dict([out.stats], [t for t in topics.values()], custom)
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
        info = bag_info_dict(stats, list(topics.values()), custom)
        write_atomic(bag_dir / METADATA_FILE, dump_yaml({"rosbag2_bagfile_information": info}))
    return result
