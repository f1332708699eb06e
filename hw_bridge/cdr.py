"""Fast CDR (de)serialization of the bridge's hot-path messages (ROS-free, pure ``struct``/numpy).

rclpy builds a Python message object for every message taken (~13 µs for a JointState or a
JointCommand with its numpy arrays) and serializes every message published. At 4 kHz lockstep
those costs matter, so the bridge publishes ``/joint_states`` and ``/clock`` as pre-serialized
bytes (``Publisher.publish(bytes)``) and takes ``/joint_command`` raw (``raw=True``
subscriptions), with these codecs. Controllers may use them the same way (see
:class:`JointStateCodec.decode` and :class:`JointCommandCodec.encode`).

Format: the ROS 2 serialized message = 4-byte encapsulation header ``00 01 00 00`` (CDR, little
endian) + classic CDR (XCDR1): primitives aligned to their size relative to the end of the
encapsulation header, strings as ``uint32 length (incl. NUL)`` + bytes + NUL, sequences as
``uint32 count`` + elements. The layouts are checked against ``rclpy.serialization`` in the tests.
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


class JointStateCodec:
    """sensor_msgs/JointState with fixed ``names`` and ``frame_id`` and n = len(names) values per
    array. ``encode`` writes into one reused buffer (returns a fresh ``bytes``)."""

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

    @staticmethod
    def decode(data: bytes):
        """``(stamp_ns, names, position, velocity, effort)`` of any serialized JointState (arrays
        as numpy, copied)."""
        if data[:4] != ENCAP_LE:
            raise ValueError("not little-endian CDR")
        sec, nsec = _STAMP.unpack_from(data, 4)
        p = 8
        (ln,) = _U32.unpack_from(data, 4 + p)
        p += 4 + ln
        p = _align(p, 4)
        (count,) = _U32.unpack_from(data, 4 + p)
        p += 4
        names = []
        for _ in range(count):
            p = _align(p, 4)
            (ln,) = _U32.unpack_from(data, 4 + p)
            names.append(bytes(data[4 + p + 4: 4 + p + 4 + ln - 1]).decode())
            p += 4 + ln
        arrays = []
        for _ in range(3):
            p = _align(p, 4)
            (k,) = _U32.unpack_from(data, 4 + p)
            p += 4
            if k:
                p = _align(p, 8)
            arrays.append(np.frombuffer(data, dtype="<f8", count=k, offset=4 + p).copy())
            p += 8 * k
        return sec * 1_000_000_000 + nsec, names, arrays[0], arrays[1], arrays[2]


class JointCommandCodec:
    """bezier_leap_msgs/JointCommand: header, uint64 sequence, uint8 mode, float64[4] effort,
    position, velocity, kp, kd."""

    def __init__(self, frame_id: str = ""):
        w = _Writer()
        self._stamp = w.stamp()
        w.string(frame_id)
        w.align(8)
        self._seq = len(w.b)
        w.b += _U64.pack(0)
        self._mode = len(w.b)
        w.b += b"\x00"
        w.align(8)
        self._arr = len(w.b)
        w.b += b"\x00" * 160
        self.buf = w.b
        self.values = np.frombuffer(self.buf, dtype="<f8", count=20, offset=self._arr).reshape(5, 4)

    def encode(self, stamp_ns: int, sequence: int, mode: int = 0, effort=None, position=None,
               velocity=None, kp=None, kd=None) -> bytes:
        """Serialized command; arrays not given keep their previous values (``values`` is the
        5×4 numpy view: rows effort, position, velocity, kp, kd)."""
        b = self.buf
        _STAMP.pack_into(b, self._stamp, stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
        _U64.pack_into(b, self._seq, sequence)
        b[self._mode] = mode
        v = self.values
        for i, a in enumerate((effort, position, velocity, kp, kd)):
            if a is not None:
                v[i] = a
        return bytes(b)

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


def encode_clock(stamp_ns: int) -> bytes:
    """Serialized rosgraph_msgs/Clock."""
    return _CLOCK.pack(ENCAP_LE, stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
