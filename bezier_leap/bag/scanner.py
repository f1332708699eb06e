"""A lenient MCAP scanner: reads a file front to back without seeking, tolerates a cut-off end
and salvages the complete records (also of a cut-off last chunk). Used by the recovery and by
``bag_info`` on unfinished bags."""
from __future__ import annotations

import io
import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Callable

from .errors import BagCorruptError, BagError, os_error_text
from .format import (MAGIC, MAX_CHUNK_BYTES, OP_CHANNEL, OP_CHUNK, OP_FOOTER, OP_HEADER, OP_MESSAGE, OP_METADATA,
                     OP_SCHEMA)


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


def _open(path: str) -> tuple[IO[bytes], int]:
    """The bag file opened for reading, and its size [bytes]. Raises BagError."""
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise BagError(f"cannot open {path}: {os_error_text(exc)}") from None
    return f, os.fstat(f.fileno()).st_size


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


class ChunkRefused(Exception):
    """A chunk is not decompressed: unknown compression, or over the size cap."""


def decompress_chunk(compression: str, data: bytes, declared: int, cap: int = MAX_CHUNK_BYTES) -> bytes:
    """A chunk's records, decompressed with bounds [bytes].

    The chunk's declared uncompressed size must be at most ``cap``, and the decompressor is
    never allowed to produce more than the declared size: zstd is read as a stream (a frame's
    own content-size field would otherwise make ``zstandard.decompress`` allocate whatever it
    claims), lz4 with ``max_length``. Raises ChunkRefused (say why) or the decompressor's error.
    """
    if compression == "":
        return data
    if declared > cap:
        raise ChunkRefused(f"it declares {declared} uncompressed bytes, more than the cap of {cap}")
    # the decompressors are imported only for a compressed chunk: optional, and most bags have none
    if compression == "zstd":
        import zstandard

        with zstandard.ZstdDecompressor().stream_reader(io.BytesIO(data)) as reader:
            out = reader.read(declared + 1)
    elif compression == "lz4":
        import lz4.frame

        out = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=declared + 1)
    else:
        raise ChunkRefused(f"its compression {compression[:40]!r} is not supported (none, zstd, lz4)")
    if len(out) > declared:
        raise ChunkRefused(f"it decompresses to more than its declared {declared} bytes")
    return out


def scan_mcap(path: Path, on_message: OnMessage | None = None, max_chunk_bytes: int = MAX_CHUNK_BYTES) -> Scan:
    """Read an MCAP front to back, tolerating a cut-off end; never seeks backwards.

    Memory is bounded by ``max_chunk_bytes`` [bytes]: a record longer than that is skipped
    (with a note) instead of read, and a compressed chunk is decompressed only up to its
    declared size, which must be within the cap (:func:`decompress_chunk`).

    Raises BagCorruptError if the file is not an MCAP file at all. Otherwise returns what was
    found; ``scan.problem`` says why the scan stopped before the footer, if it did; ``scan.notes``
    what was skipped or dropped.
    """
    max_record = max_chunk_bytes + _CHUNK_HEADER_SLACK
    f, size = _open(path)
    with f:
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
                scan.problem = (f"the file is cut off inside a record (opcode 0x{op:02x}, {length} bytes) "
                                f"at byte {scan.good_bytes}")
                if op == OP_CHUNK:
                    _salvage_chunk(scan, f.read(min(remaining, max_record)), on_message, True, max_chunk_bytes)
                break
            if length > max_record:
                # never read a record this long into memory: step over it (forwards)
                scan.notes.append(f"a record (opcode 0x{op:02x}) of {length} bytes at byte {scan.good_bytes} is "
                                  f"longer than the cap of {max_record} bytes and was skipped")
                f.seek(length, os.SEEK_CUR)
                scan.good_bytes += 9 + length
                continue
            body = f.read(length)
            if len(body) < length:
                scan.problem = f"short read at byte {scan.good_bytes}"
                break
            try:
                if op == OP_HEADER:
                    b = _Buf(body)
                    scan.profile = b.string()
                elif op == OP_CHUNK:
                    _salvage_chunk(scan, body, on_message, False, max_chunk_bytes)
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


#: bytes of a chunk record besides its records: times, sizes, CRC, compression name
_CHUNK_HEADER_SLACK = 1024


def _chunk_header(b: _Buf) -> tuple[int, int, str, int]:
    """(declared uncompressed size, CRC, compression, records length) of a chunk record body;
    ``b`` is left at the start of the records. Raises _Short."""
    b.u64(), b.u64()
    usize = b.u64()
    crc = b.u32()
    compression = b.string()
    return usize, crc, compression, b.u64()


def _salvage_chunk(scan: Scan, body: bytes, on_message: OnMessage | None, partial: bool, cap: int) -> None:
    b = _Buf(body)
    try:
        usize, crc, compression, rlen = _chunk_header(b)
    except _Short:
        scan.notes.append("a cut-off chunk too short to hold any message was dropped")
        return
    records = memoryview(body)[b.i:b.i + rlen]
    if partial or len(records) < rlen:
        if compression:
            scan.notes.append(f"a cut-off {compression[:40]}-compressed chunk cannot be salvaged and was dropped")
            return
        _parse_records(scan, records, on_message, in_chunk=True)
        return
    try:
        data = decompress_chunk(compression, bytes(records), usize, cap)
    except ChunkRefused as exc:
        scan.notes.append(f"a chunk was dropped: {exc}")
        return
    except Exception as exc:  # noqa: BLE001 - any decompressor failure means: this chunk is lost
        scan.notes.append(f"a chunk could not be decompressed ({' '.join(str(exc).split())[:200]}) and was dropped")
        return
    if crc and zlib.crc32(data) != crc:
        scan.notes.append("a chunk failed its CRC check; its complete records were kept")
    _parse_records(scan, data, on_message, in_chunk=True)


def check_chunks(path: Path, cap: int = MAX_CHUNK_BYTES) -> None:
    """Refuse a file whose compressed chunks exceed the decompression cap, before a reader that
    decompresses without bounds (the ``mcap`` package) sees it.

    Steps over the records front to back (reading only chunk records, each at most the cap);
    every compressed chunk is decompressed once with :func:`decompress_chunk`'s bounds. Raises
    BagCorruptError naming the file and the chunk's offset; a cut-off end is left to the reader.
    """
    f, size = _open(path)
    with f:
        pos = f.seek(len(MAGIC))
        while pos + 9 <= size:
            op, length = struct.unpack("<BQ", f.read(9))
            if length > size - pos - 9:
                return
            if op == OP_CHUNK:
                if length > cap + _CHUNK_HEADER_SLACK:
                    raise BagCorruptError(f"cannot read {path}: the chunk at byte {pos} is {length} bytes long, "
                                          f"more than the cap of {cap}")
                b = _Buf(f.read(length))
                try:
                    usize, _crc, compression, rlen = _chunk_header(b)
                    if compression:
                        decompress_chunk(compression, b.take(rlen), usize, cap)
                except _Short:
                    pass  # malformed: the reader reports it
                except ChunkRefused as exc:
                    raise BagCorruptError(f"cannot read {path}: the chunk at byte {pos} is refused: {exc}") from None
                except Exception as exc:  # noqa: BLE001 - a decompressor error: the chunk is damaged
                    raise BagCorruptError(f"cannot read {path}: the chunk at byte {pos} cannot be decompressed "
                                          f"({' '.join(str(exc).split())[:200]})") from None
            elif op == OP_FOOTER:
                return
            else:
                f.seek(length, os.SEEK_CUR)
            pos += 9 + length
