"""Fixed-layout CDR for the controller's two hot-path messages (ROS-free, ``struct`` only).

In lockstep every simulation step costs one ``/joint_states`` take and one ``/joint_command``
publish in the controller process. rclpy builds a Python message (with numpy arrays) for every
message it takes and serializes every message it publishes (~10–15 µs each); with a raw
subscription (``raw=True``) and pre-serialized publishing (``publish(bytes)``) the controller
needs only these two helpers:

* :class:`JointStateReader` — parses the first message fully (names and array offsets), then,
  while the length and the names bytes are unchanged, reads stamp, 7 positions and 7 velocities
  with two ``struct.unpack_from`` calls into tuples of floats;
* :class:`JointCommandWriter` — one ``struct.pack`` of header, sequence, mode and the 20 values.

Format: the ROS 2 serialized message is a 4-byte encapsulation header ``00 01 00 00`` (CDR,
little endian) + XCDR1 with primitives aligned to their size (offsets from the end of the
header). ``test_controller.py`` checks both against ``rclpy.serialization``.
"""
from __future__ import annotations

import struct
from typing import Sequence

ENCAP_LE = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_7D = struct.Struct("<7d")
# JointCommand with an empty frame_id: encap, stamp (sec, nsec), frame_id (len 1, NUL, pad 3),
# uint64 sequence, uint8 mode (pad 7), float64[4] x 5 (effort, position, velocity, kp, kd)
_CMD = struct.Struct("<4siII1s3xQB7x20d")


def _align(p: int, n: int) -> int:
    return (p + n - 1) // n * n


class JointStateReader:
    """Reads sensor_msgs/JointState (serialized) as ``(sec, nanosec, names, q, dq)``."""

    def __init__(self, n: int = 7):
        self.n = n
        self._len = -1
        self._names_span = (0, 0)
        self._names_bytes = b""
        self._pos = self._vel = 0
        self.names: tuple[str, ...] = ()
        self._q_struct = struct.Struct(f"<{n}d")

    def _parse(self, data: bytes) -> bool:
        if len(data) < 16 or data[:4] != ENCAP_LE:
            return False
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
        self.names = tuple(names)
        self._q_struct = struct.Struct(f"<{count}d")
        self._pos, self._vel = offs[0][1], offs[1][1]
        self._names_span = (b + start, b + end)
        self._names_bytes = bytes(data[b + start: b + end])
        self._len = len(data)
        return True

    def read(self, data: bytes):
        """``(sec, nanosec, names, positions, velocities)`` or None for an unreadable message."""
        if len(data) != self._len or data[self._names_span[0]:self._names_span[1]] != self._names_bytes:
            if not self._parse(data):
                return None
        sec, nsec = _STAMP.unpack_from(data, 4)
        qs = self._q_struct
        return sec, nsec, self.names, qs.unpack_from(data, self._pos), qs.unpack_from(data, self._vel)


class JointCommandWriter:
    """Serializes bezier_leap_msgs/JointCommand (empty frame_id)."""

    @staticmethod
    def encode(sec: int, nanosec: int, sequence: int, mode: int, effort: Sequence[float],
               position: Sequence[float], velocity: Sequence[float], kp: Sequence[float],
               kd: Sequence[float]) -> bytes:
        return _CMD.pack(ENCAP_LE, sec, nanosec, 1, b"\x00", sequence, mode,
                         effort[0], effort[1], effort[2], effort[3],
                         position[0], position[1], position[2], position[3],
                         velocity[0], velocity[1], velocity[2], velocity[3],
                         kp[0], kp[1], kp[2], kp[3], kd[0], kd[1], kd[2], kd[3])
