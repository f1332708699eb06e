"""Fast CDR (de)serialization of the 4 kHz hot-path messages (ROS-free, pure ``struct``/numpy).

rclpy builds a Python message object for every message it takes and serializes every message it
publishes; at 4 kHz lockstep that costs too much, so the nodes exchange these messages as bytes
(raw subscriptions, pre-serialized publishing) with one codec per type:

* :class:`JointStateCodec` — sensor_msgs/JointState: ``encode`` (hw_bridge) into one reused
  buffer; ``read`` (controller_node) and ``decode`` (the demo) parse the first message fully,
  then only the stamp and the arrays while the layout is unchanged;
* :class:`JointCommandCodec` — bezier_leap_msgs/JointCommand: ``encode`` (controller_node),
  ``decode`` (hw_bridge);
* :class:`GroundTruthCodec` — bezier_leap_msgs/GroundTruth, ``encode`` (hw_bridge);
* :func:`encode_clock` — rosgraph_msgs/Clock; :func:`stamp_of` — the header stamp of any
  serialized message that starts with a std_msgs/Header.

Stamps are integer nanoseconds, except where the controller keeps the message's own
``(sec, nanosec)`` pair (:meth:`JointStateCodec.read`, :meth:`JointCommandCodec.encode`).
The format (classic CDR, XCDR1, little endian, after the 4-byte encapsulation header): docs/cdr.md.
``test/unit/test_cdr.py`` checks every codec against ``rclpy.serialization``.
"""
from __future__ import annotations

import struct
from typing import Optional, Sequence

import numpy as np

__all__ = ["ENCAP_LE", "JointStateCodec", "JointCommandCodec", "GroundTruthCodec", "encode_clock", "stamp_of"]

ENCAP_LE = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_U64 = struct.Struct("<Q")
_20D = struct.Struct("<20d")
_CLOCK = struct.Struct("<4siI")
_ZERO4 = (0.0, 0.0, 0.0, 0.0)


def _align(pos: int, n: int) -> int:
    return (pos + n - 1) // n * n


class _Writer:
    """Minimal CDR writer; positions are relative to the data start (after the 4-byte header)."""

    def __init__(self):
        self.b = bytearray(ENCAP_LE)

    @property
    def pos(self) -> int:
        return len(self.b) - 4

    def align(self, n: int) -> None:
        self.b += b"\x00" * (_align(self.pos, n) - self.pos)

    def u32(self, v: int) -> int:
        self.align(4)
        off = len(self.b)
        self.b += _U32.pack(v)
        return off

    def string(self, s: str) -> None:
        data = s.encode() + b"\x00"
        self.u32(len(data))
        self.b += data

    def stamp(self) -> int:
        self.align(4)
        off = len(self.b)
        self.b += _STAMP.pack(0, 0)
        return off

    def f64seq(self, n: int) -> int:
        self.u32(n)
        if n:
            self.align(8)
        off = len(self.b)
        self.b += b"\x00" * (8 * n)
        return off


def stamp_of(data: bytes) -> int:
    """Header stamp [ns] of a serialized message that starts with a std_msgs/Header."""
    sec, nsec = _STAMP.unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec


def encode_clock(stamp_ns: int) -> bytes:
    """Serialized rosgraph_msgs/Clock."""
    return _CLOCK.pack(ENCAP_LE, stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)


class JointStateCodec:
    """sensor_msgs/JointState.

    Encoding: fixed ``names`` and ``frame_id``, n = len(names) values per array, written into one
    reused buffer (``encode`` returns a fresh ``bytes``). Decoding (:meth:`read`, :meth:`decode`):
    any names and frame_id; the layout of the last message parsed is cached (the stream's layout
    does not change), so a message costs only the ``struct`` unpacks of the stamp and the arrays.
    """

    def __init__(self, names: Sequence[str], frame_id: str = ""):
        self.names = tuple(names)
        n = len(self.names)
        w = _Writer()
        self._stamp = w.stamp()
        w.string(frame_id)
        w.u32(n)
        for s in self.names:
            w.string(s)
        self._pos = w.f64seq(n)
        self._vel = w.f64seq(n)
        self._eff = w.f64seq(n)
        self.buf = w.b
        self.n = n
        self.position = np.frombuffer(self.buf, dtype="<f8", count=n, offset=self._pos)
        self.velocity = np.frombuffer(self.buf, dtype="<f8", count=n, offset=self._vel)
        self.effort = np.frombuffer(self.buf, dtype="<f8", count=n, offset=self._eff)
        # decoding: the cached layout of the last message parsed
        self._len = -1
        self._names_span = (0, 0)
        self._names_bytes = b""
        self._rpos = self._rvel = self._reff = 0
        self._rnames: tuple[str, ...] = ()
        self._q_struct = self._e_struct = struct.Struct("<0d")
        self._has_effort = False

    # -- encoding (hw_bridge) ---------------------------------------------------------------------
    def encode(self, stamp_ns: int, position=None, velocity=None, effort=None) -> bytes:
        """Serialized message; arrays not given keep their previous values (the ``position`` /
        ``velocity`` / ``effort`` numpy views may also be written directly)."""
        _STAMP.pack_into(self.buf, self._stamp, stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
        if position is not None:
            self.position[:] = position
        if velocity is not None:
            self.velocity[:] = velocity
        if effort is not None:
            self.effort[:] = effort
        return bytes(self.buf)

    # -- decoding (controller_node, demo) ---------------------------------------------------------
    def _parse(self, data: bytes) -> bool:
        """Parse the layout of ``data`` (names, array offsets) into the cache; False if it is not
        a little-endian JointState with as many positions and velocities as names."""
        if len(data) < 16 or data[:4] != ENCAP_LE:
            return False
        try:
            return self._parse_layout(data)
        except struct.error:    # truncated
            return False

    def _parse_layout(self, data: bytes) -> bool:
        b = 4                                  # data start
        p = 8                                  # after the stamp
        (ln,) = _U32.unpack_from(data, b + p)  # frame_id
        p = _align(p + 4 + ln, 4)
        start = p
        (count,) = _U32.unpack_from(data, b + p)
        p += 4
        names = []
        for _ in range(count):
            p = _align(p, 4)
            (ln,) = _U32.unpack_from(data, b + p)
            names.append(bytes(data[b + p + 4: b + p + 4 + max(ln - 1, 0)]).decode("utf-8", "replace"))
            p += 4 + ln
        end = p
        offs = []
        for _ in range(3):
            p = _align(p, 4)
            (k,) = _U32.unpack_from(data, b + p)
            p += 4
            if k:
                p = _align(p, 8)
            offs.append((k, b + p))
            p += 8 * k
        if len(data) < b + p:
            return False
        if offs[0][0] != count or offs[1][0] != count:
            return False
        self._rnames = tuple(names)
        self._q_struct = struct.Struct(f"<{count}d")
        self._e_struct = struct.Struct(f"<{offs[2][0]}d")
        self._has_effort = offs[2][0] == count   # JointState allows no efforts (or other counts)
        self._rpos, self._rvel, self._reff = offs[0][1], offs[1][1], offs[2][1]
        self._names_span = (b + start, b + end)
        self._names_bytes = bytes(data[b + start: b + end])
        self._len = len(data)
        return True

    def read(self, data: bytes):
        """``(sec, nanosec, names, positions, velocities, efforts)`` (names and arrays as tuples;
        ``efforts`` None unless there is one per name) or None for an unreadable message. The
        controller's hot path."""
        if len(data) != self._len or data[self._names_span[0]:self._names_span[1]] != self._names_bytes:
            if not self._parse(data):
                return None
        sec, nsec = _STAMP.unpack_from(data, 4)
        qs = self._q_struct
        eff = qs.unpack_from(data, self._reff) if self._has_effort else None
        return sec, nsec, self._rnames, qs.unpack_from(data, self._rpos), qs.unpack_from(data, self._rvel), eff

    def decode(self, data: bytes):
        """``(stamp_ns, names, positions, velocities, efforts)`` (names and arrays as tuples) or
        None for an unreadable message (then let rclpy deserialize it)."""
        if len(data) != self._len or data[self._names_span[0]:self._names_span[1]] != self._names_bytes:
            if not self._parse(data):
                return None
        sec, nsec = _STAMP.unpack_from(data, 4)
        qs = self._q_struct
        return (sec * 1_000_000_000 + nsec, self._rnames, qs.unpack_from(data, self._rpos),
                qs.unpack_from(data, self._rvel), self._e_struct.unpack_from(data, self._reff))


class JointCommandCodec:
    """bezier_leap_msgs/JointCommand: header, uint64 sequence, uint8 mode, float64[4] effort,
    position, velocity, kp, kd. ``encode`` writes the given ``frame_id``; ``decode`` reads any."""

    def __init__(self, frame_id: str = ""):
        fid = frame_id.encode() + b"\x00"
        # encap, stamp (sec, nsec), frame_id (uint32 length, bytes, pad to 8), uint64 sequence,
        # uint8 mode (pad 7), float64[4] x 5 (effort, position, velocity, kp, kd)
        pad = _align(12 + len(fid), 8) - (12 + len(fid))
        self._pack = struct.Struct(f"<4siII{len(fid)}s{pad}xQB7x20d").pack
        self._fid = fid
        self._fid_len = len(fid)

    def encode(self, sec: int, nanosec: int, sequence: int, mode: int, effort: Sequence[float],
               position: Sequence[float] = _ZERO4, velocity: Sequence[float] = _ZERO4,
               kp: Sequence[float] = _ZERO4, kd: Sequence[float] = _ZERO4) -> bytes:
        """Serialized command (4 values per array; arrays not given are zero)."""
        return self._pack(ENCAP_LE, sec, nanosec, self._fid_len, self._fid, sequence, mode,
                          effort[0], effort[1], effort[2], effort[3],
                          position[0], position[1], position[2], position[3],
                          velocity[0], velocity[1], velocity[2], velocity[3],
                          kp[0], kp[1], kp[2], kp[3], kd[0], kd[1], kd[2], kd[3])

    @staticmethod
    def decode(data: bytes) -> Optional[tuple]:
        """``(stamp_ns, sequence, mode, values[20])`` (values: effort, position, velocity, kp, kd,
        4 each) or None if the data is not a little-endian JointCommand of the expected size."""
        if len(data) < 4 + 12 or data[:4] != ENCAP_LE:
            return None
        sec, nsec = _STAMP.unpack_from(data, 4)
        (ln,) = _U32.unpack_from(data, 12)
        p = _align(12 + ln, 8)
        if len(data) != 4 + _align(p + 9, 8) + 160:
            return None
        (seq,) = _U64.unpack_from(data, 4 + p)
        mode = data[4 + p + 8]
        vals = _20D.unpack_from(data, 4 + _align(p + 9, 8))
        return sec * 1_000_000_000 + nsec, seq, mode, vals


class GroundTruthCodec:
    """bezier_leap_msgs/GroundTruth: header, float64[7] q, float64[7] dq, float64[2] torso_position,
    float64[2] grf_front, float64[2] grf_hind, bool contact_front, contact_hind, body_contact."""

    def __init__(self, frame_id: str = ""):
        w = _Writer()
        self._stamp = w.stamp()
        w.string(frame_id)
        w.align(8)
        self._arr = len(w.b)
        w.b += b"\x00" * (8 * 20)
        self._flags = len(w.b)
        w.b += b"\x00\x00\x00"
        self.buf = w.b
        self.values = np.frombuffer(self.buf, dtype="<f8", count=20, offset=self._arr)

    def encode(self, stamp_ns: int, q, dq, torso_position, grf_front, grf_hind,
               contact_front: bool, contact_hind: bool, body_contact: bool) -> bytes:
        b, v = self.buf, self.values
        _STAMP.pack_into(b, self._stamp, stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
        v[0:7] = q
        v[7:14] = dq
        v[14:16] = torso_position
        v[16:18] = grf_front
        v[18:20] = grf_hind
        f = self._flags
        b[f], b[f + 1], b[f + 2] = bool(contact_front), bool(contact_hind), bool(body_contact)
        return bytes(b)
