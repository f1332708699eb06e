"""A lenient MCAP scanner: reads a file front to back without seeking, tolerates a cut-off end
and salvages the complete records (also of a cut-off last chunk). Used by the recovery and by
``bag_info`` on unfinished bags."""
from __future__ import annotations

import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from .errors import BagCorruptError, BagError, os_error_text
from .format import MAGIC, OP_CHANNEL, OP_CHUNK, OP_FOOTER, OP_HEADER, OP_MESSAGE, OP_METADATA, OP_SCHEMA


@dataclass
class Schema:
    """An MCAP schema record."""

    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class Channel:
    """An MCAP channel record."""

    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass
class Scan:
    """What a scan found: schemas, channels, message counts per channel, metadata records, the
    time range [ns], whether the file was complete and, if not, why the scan stopped."""

    path: Path
    size: int
    profile: str = ""
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)       # channel id -> messages seen
    orphans: int = 0                                            # messages of unknown channels
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    complete: bool = False                                      # footer + closing magic read
    problem: str = ""                                           # why the scan stopped early
    good_bytes: int = 0                                         # parsed up to this offset
    notes: list[str] = field(default_factory=list)
    start_ns: int | None = None
    end_ns: int | None = None


OnMessage = Callable[[Channel, Schema | None, int, int, int, bytes], None]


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


def _parse_records(scan: Scan, body: bytes | memoryview, on_message: OnMessage | None, in_chunk: bool) -> int:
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


def _handle_record(scan: Scan, op: int, rec: bytes | memoryview, on_message: OnMessage | None) -> None:
    r = _Buf(rec)
    if op == OP_SCHEMA:
        sid = r.u16()
        name, enc = r.string(), r.string()
        data = r.take(r.u32())
        if sid:
            scan.schemas[sid] = Schema(sid, name, enc, data)
    elif op == OP_CHANNEL:
        cid, sid = r.u16(), r.u16()
        topic, enc = r.string(), r.string()
        scan.channels[cid] = Channel(cid, sid, topic, enc, r.strmap())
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
    # the decompressors are imported only for a compressed chunk: optional, and most bags have none
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise ValueError(f"unsupported chunk compression {compression!r}")


def scan_mcap(path: Path, on_message: OnMessage | None = None) -> Scan:
    """Read an MCAP front to back, tolerating a cut-off end; never seeks backwards.

    Raises BagCorruptError if the file is not an MCAP file at all. Otherwise returns what was
    found; ``scan.problem`` says why the scan stopped before the footer, if it did.
    """
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise BagError(f"cannot open {path}: {os_error_text(exc)}") from None
    with f:
        size = os.fstat(f.fileno()).st_size
        scan = Scan(path=path, size=size)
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


def _salvage_chunk(scan: Scan, body: bytes, on_message: OnMessage | None, partial: bool) -> None:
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
