"""Reading bags: :func:`read_bag` decodes the messages with the definitions stored in the bag
(mcap-ros2-support); :func:`bag_info` summarizes a bag, unfinished ones too."""
from __future__ import annotations

import datetime
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator, NamedTuple

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from .definitions import normalize_type
from .errors import BagCorruptError, BagError, os_error_text
from .format import MAGIC
from .metadata import TopicInfo, bag_files
from .qos import parse_qos_yaml
from .scanner import Channel, Scan, Schema, check_chunks, scan_mcap


def _printable(text: str) -> str:
    """``text`` with control characters escaped: names from a bag file go to a terminal."""
    return text if text.isprintable() else text.encode("unicode_escape").decode("ascii")


def _one_line(exc: BaseException) -> str:
    """An exception's text on one line, at most 200 characters (it may quote crafted bytes)."""
    return " ".join(str(exc).split())[:200]


class BagMessage(NamedTuple):
    """One decoded message: topic, type (pkg/msg/Type), receive time [ns since epoch], message."""

    topic: str
    type: str
    stamp_ns: int
    msg: Any


def _open_reader(f: Path) -> Any:
    fh = open(f, "rb")
    return fh, make_reader(fh, decoder_factories=[DecoderFactory()])


def read_bag(path: str | os.PathLike[str], topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """Decode every message of a bag (directory or .mcap file) in time order, with the
    definitions stored in the bag (mcap-ros2-support). ``topics`` restricts to those topics.

    Raises BagCorruptError naming the file if it is not a complete, readable MCAP (an
    unfinished recording needs ``bezier_leap bag recover`` first).
    """
    _, files, _ = bag_files(Path(path))
    wanted = list(topics) if topics is not None else None
    for f in files:
        try:
            with open(f, "rb") as fh:
                head = fh.read(len(MAGIC))
        except OSError as exc:
            raise BagError(f"cannot read {f}: {os_error_text(exc)}") from None
        if head != MAGIC:
            what = "is empty" if not head else f"starts with {head[:8]!r}"
            raise BagCorruptError(f"cannot read {f}: not an MCAP file (it {what})")
        scan_hint = f"; if the recorder was killed, run `bezier_leap bag recover {path}` first"
        check_chunks(f)  # the mcap package decompresses without a size bound: refuse bombs first
        try:
            fh, reader = _open_reader(f)
        except OSError as exc:
            raise BagError(f"cannot open {f}: {os_error_text(exc)}") from None
        with fh:
            try:
                summary = reader.get_summary()
            except Exception as exc:  # noqa: BLE001 - whatever a damaged summary makes the mcap package raise
                raise BagCorruptError(f"cannot read {f}: the MCAP summary is damaged "
                                      f"({_one_line(exc)}){scan_hint}") from None
            if summary is None:
                raise BagCorruptError(f"cannot read {f}: the MCAP file is unfinished (no summary/footer){scan_hint}")
            try:
                for schema, channel, message, decoded in reader.iter_decoded_messages(topics=wanted):
                    yield BagMessage(channel.topic, normalize_type(schema.name) if schema else "",
                                     message.log_time, decoded)
            except BagError:
                raise
            except Exception as exc:  # noqa: BLE001 - damaged records or CDR that does not decode
                raise BagCorruptError(f"cannot read {f}: {type(exc).__name__}: {_one_line(exc)}{scan_hint}") from None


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
        lines = [f"bag:        {self.path}"]
        lines.append(f"files:      {', '.join(f.name for f in self.files)} ({self.size_bytes / 1e6:.2f} MB)")
        lines.append(f"state:      {'complete' if self.complete else 'UNFINISHED — run `bezier_leap bag recover`'}")
        for p in self.problems:
            lines.append(f"            {_printable(p)}")
        if self.start_ns is not None:
            try:
                start = datetime.datetime.fromtimestamp(self.start_ns * 1e-9, tz=datetime.timezone.utc)
                when = start.isoformat(timespec="milliseconds")
            except (ValueError, OverflowError, OSError):  # a log time no calendar holds (crafted)
                when = "out of the calendar's range"
            lines.append(f"start:      {when} ({self.start_ns * 1e-9:.3f})")
        lines.append(f"duration:   {self.duration_s:.3f} s")
        lines.append(f"messages:   {self.message_count}")
        if self.ros_distro:
            lines.append(f"ros_distro: {_printable(self.ros_distro)}")
        lines.append("topics:")
        width = max([len(t.name) for t in self.topics] + [5])
        for t in sorted(self.topics, key=lambda t: t.name):
            qos = t.offered_qos_profiles[0] if t.offered_qos_profiles else {}
            q = f"{qos.get('reliability', '?')}/{qos.get('durability', '?')}" if qos else "qos unknown"
            rate = (f"{t.message_count / self.duration_s:8.1f} Hz" if self.duration_s > 0 and t.message_count > 1
                    else " " * 11)
            lines.append(f"  {_printable(t.name):<{width}}  {t.message_count:8d} msgs {rate}  {_printable(t.type)}  "
                         f"[{_printable(q)}]")
        return "\n".join(lines)


def _summary_scan(f: Path) -> Scan | None:
    """A Scan filled from a complete file's summary section (fast: no pass over the data), or
    None if the file has no usable summary (then the caller scans it front to back)."""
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
    except Exception:  # noqa: BLE001 - no usable summary (damaged or crafted): scan front to back
        return None
    st = summary.statistics
    scan = Scan(path=f, size=size, complete=True, good_bytes=size, metadata=metadata)
    scan.schemas = {i: Schema(i, x.name, x.encoding, x.data) for i, x in summary.schemas.items()}
    scan.channels = {i: Channel(i, c.schema_id, c.topic, c.message_encoding, dict(c.metadata))
                     for i, c in summary.channels.items()}
    scan.counts = {int(i): int(n) for i, n in st.channel_message_counts.items()}
    if st.message_count:
        scan.start_ns, scan.end_ns = int(st.message_start_time), int(st.message_end_time)
    return scan


def bag_info(path: str | os.PathLike[str]) -> BagInfo:
    """Topics, types, counts, times and state of a bag. Works on unfinished bags too (counts
    what a recovery would save). Raises BagCorruptError for a file that is not an MCAP."""
    p = Path(path)
    bag_dir, files, meta = bag_files(p)
    topics: dict[str, TopicInfo] = {}
    total, starts, ends, problems, complete, size = 0, [], [], [], True, 0
    custom: dict[str, str] = {}
    distro = str((meta or {}).get("ros_distro", "") or "")
    for f in files:
        scan = _summary_scan(f) or scan_mcap(f)
        size += scan.size
        complete &= scan.complete
        if scan.problem:
            problems.append(f"{f.name}: {scan.problem}")
        problems += [f"{f.name}: {n}" for n in dict.fromkeys(scan.notes)]
        for cid, ch in scan.channels.items():
            schema = scan.schemas.get(ch.schema_id)
            t = topics.setdefault(ch.topic, TopicInfo(
                ch.topic, schema.name if schema else "", ch.message_encoding,
                parse_qos_yaml(ch.metadata.get("offered_qos_profiles", "")), ch.metadata.get("topic_type_hash", "")))
            t.message_count += scan.counts.get(cid, 0)
            total += scan.counts.get(cid, 0)
        if scan.start_ns is not None:
            starts.append(scan.start_ns)
            ends.append(scan.end_ns)
        rec = scan.metadata.get("rosbag2", {})
        if rec.get("ROS_DISTRO"):
            distro = distro or rec["ROS_DISTRO"]
    if meta is not None:  # checked by read_metadata: a mapping of scalars
        custom = {str(k): str(v) for k, v in (meta.get("custom_data") or {}).items()}
    return BagInfo(path=bag_dir or p, files=files, topics=list(topics.values()), message_count=total,
                   start_ns=min(starts) if starts else None, end_ns=max(ends) if ends else None,
                   complete=complete, problems=problems, size_bytes=size, ros_distro=distro, custom_data=custom)
