"""Binary UDP wire protocol between hw_bridge (host) and a motor driver (ROS-free).

Specification: ``docs/wire_protocol.md`` (this module is its reference implementation; the
struct formats below are the normative layout). Summary: every datagram is

    header (24 B) | payload (type-specific) | CRC32 (4 B)

little-endian, CRC32 (zlib/IEEE 802.3) over header + payload. Receivers reject a datagram whose
length, magic, version, CRC, type or payload length is wrong, and one whose sequence number is not
newer than the last accepted one of the same sender session; each rejection is counted
(:class:`Receiver`). Sequence numbers are per sender and session and increase by one per datagram
(wrapping at 2³², compared with serial-number arithmetic).

Simulated drivers may send STATE_TRUTH (type 5) instead of STATE: the same STATE payload followed
by the simulation's ground truth of that state (CoM-base state, torso position, foot contact
forces and flags, body contact). A host treats it as a STATE and may use the truth; a real driver
never sends it (it has no ground truth). ``bezier_leap_driver_sim --ground-truth-every N`` sends it
for every N-th state, so the udp path reports the same ground truth as the in-process MuJoCo
driver.
"""
from __future__ import annotations

import os
import struct
import zlib
from dataclasses import dataclass, field
from typing import Optional, Sequence, Union

__all__ = [
    "MAGIC", "VERSION", "HEADER", "CRC", "T_STATE", "T_COMMAND", "T_RESET", "T_STATE_REQUEST",
    "T_STATE_TRUTH", "STATE_PAYLOAD", "COMMAND_PAYLOAD", "RESET_PAYLOAD", "TRUTH_PAYLOAD",
    "STATE_TRUTH_PAYLOAD", "C_FRONT", "C_HIND", "C_BODY", "Truth",
    "F_SIMULATED", "F_LOCKSTEP", "F_DRIVER_DAMPING", "F_FAULT", "F_RESET_ACK",
    "M_TORQUE", "M_DAMPING", "M_OFF",
    "FAULT_NONE", "FAULT_WATCHDOG", "FAULT_RESET_REJECTED", "FAULT_BAD_COMMAND",
    "ProtocolError", "StatePacket", "CommandPacket", "ResetPacket", "StateRequestPacket",
    "Encoder", "decode", "seq_newer", "Receiver", "new_session",
]

MAGIC = b"BLWP"          # "Bezier Leap Wire Protocol"
VERSION = 1
# magic, version, type, payload length, session, sequence, timestamp [ns]
HEADER = struct.Struct("<4sBBHIIQ")          # 24 bytes
CRC = struct.Struct("<I")                    # 4 bytes, CRC32 of header + payload

T_STATE = 1          # driver -> host
T_COMMAND = 2        # host -> driver
T_RESET = 3          # host -> driver (simulators only)
T_STATE_REQUEST = 4  # host -> driver: "send me your latest state" (keep-alive, resync)
T_STATE_TRUTH = 5    # driver -> host (simulated drivers only): STATE + ground truth of that state

# STATE: ack command seq, flags, fault code, step, position[7], velocity[7], torque[4]
STATE_PAYLOAD = struct.Struct("<IIIQ7d7d4d")          # 164 bytes
# COMMAND: answered state seq, answered state stamp [ns], kd for DAMPING, torque[4], mode[4]
COMMAND_PAYLOAD = struct.Struct("<IQd4d4B")           # 56 bytes
# RESET: CoM-base q (x_com, z_com, q_tor, q_F1, q_F2, q_H1, q_H2), at rest
RESET_PAYLOAD = struct.Struct("<7d")                  # 56 bytes
# ground truth (appended to a STATE payload in STATE_TRUTH): CoM-base q[7] (x_com, z_com, q_tor,
# q_F1..q_H2), dq[7], torso centre (x, z), ground force on the front foot (x, z) and on the hind
# foot [N], contact bits (C_FRONT | C_HIND | C_BODY; C_BODY: a link other than the feet touched the
# ground at any step since the previous STATE_TRUTH)
TRUTH_PAYLOAD = struct.Struct("<7d7d2d2d2dI")          # 164 bytes
STATE_TRUTH_PAYLOAD = struct.Struct("<IIIQ7d7d4d7d7d2d2d2dI")   # 328 bytes = STATE + TRUTH
PAYLOADS = {T_STATE: STATE_PAYLOAD, T_COMMAND: COMMAND_PAYLOAD, T_RESET: RESET_PAYLOAD, T_STATE_REQUEST: None,
            T_STATE_TRUTH: STATE_TRUTH_PAYLOAD}
MAX_PACKET = HEADER.size + STATE_TRUTH_PAYLOAD.size + CRC.size

# state flags
F_SIMULATED = 1        # timestamps are simulation time
F_LOCKSTEP = 2         # the driver steps only on a command answering its latest state
F_DRIVER_DAMPING = 4   # the driver's own watchdog is damping the joints (no fresh command)
F_FAULT = 8            # fault_code != 0
F_RESET_ACK = 16       # this state is the answer to a RESET
# per-joint command modes (0/1 = JointCommand.MODE_TORQUE / MODE_DAMPING)
M_TORQUE = 0           # apply torque[j]
M_DAMPING = 1          # driver applies -kd dq_j itself at its own rate (torque[j] is the host's estimate)
M_OFF = 2              # zero torque
# STATE_TRUTH contact bits
C_FRONT = 1            # the front foot touches the ground
C_HIND = 2             # the hind foot touches the ground
C_BODY = 4             # another link touched the ground (a fall) since the previous STATE_TRUTH
# fault codes
FAULT_NONE = 0
FAULT_WATCHDOG = 1          # no valid command within the driver's watchdog time (driver is damping)
FAULT_RESET_REJECTED = 2    # the last RESET was invalid or not supported
FAULT_BAD_COMMAND = 3       # the last command had an unknown mode or non-finite values (ignored)


class ProtocolError(ValueError):
    """A datagram was rejected. ``kind``: length, magic, version, crc, type, sequence."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


@dataclass
class Truth:
    """Simulation ground truth carried by a STATE_TRUTH datagram (see TRUTH_PAYLOAD)."""

    q: tuple                # 7, CoM base
    dq: tuple               # 7
    torso_position: tuple   # 2
    grf_front: tuple        # 2 [N], ground on the robot
    grf_hind: tuple         # 2
    contacts: int           # C_FRONT | C_HIND | C_BODY


@dataclass
class StatePacket:
    session: int
    seq: int
    stamp_ns: int
    ack_seq: int
    flags: int
    fault_code: int
    step: int
    position: tuple     # 7: root_x, root_z, root_pitch, q_F1, q_F2, q_H1, q_H2 (torso base)
    velocity: tuple     # 7
    torque: tuple       # 4 applied joint torques
    type: int = T_STATE
    truth: Optional[Truth] = None   # STATE_TRUTH only


@dataclass
class CommandPacket:
    session: int
    seq: int
    stamp_ns: int
    state_seq: int
    state_stamp_ns: int
    kd: float
    torque: tuple       # 4
    modes: tuple        # 4
    type: int = T_COMMAND


@dataclass
class ResetPacket:
    session: int
    seq: int
    stamp_ns: int
    q: tuple            # 7, CoM base
    type: int = T_RESET


@dataclass
class StateRequestPacket:
    session: int
    seq: int
    stamp_ns: int
    type: int = T_STATE_REQUEST


Packet = Union[StatePacket, CommandPacket, ResetPacket, StateRequestPacket]


def new_session() -> int:
    """A random non-zero 32-bit session id."""
    while True:
        s = int.from_bytes(os.urandom(4), "little")
        if s:
            return s


def seq_newer(a: int, b: int) -> bool:
    """True if sequence ``a`` is newer than ``b`` (serial-number arithmetic mod 2³²)."""
    d = (a - b) & 0xFFFFFFFF
    return 0 < d < 0x80000000


class Encoder:
    """Builds datagrams of one sender session; numbers them 1, 2, 3, ... (mod 2³²)."""

    def __init__(self, session: Optional[int] = None):
        self.session = new_session() if session is None else session
        self.seq = 0
        self._buf = bytearray(MAX_PACKET)

    def _next(self) -> int:
        self.seq = (self.seq + 1) & 0xFFFFFFFF
        return self.seq

    def _finish(self, ptype: int, stamp_ns: int, payload_struct, *values) -> bytes:
        buf = self._buf
        n = payload_struct.size if payload_struct is not None else 0
        HEADER.pack_into(buf, 0, MAGIC, VERSION, ptype, n, self.session, self._next(), stamp_ns)
        if payload_struct is not None:
            payload_struct.pack_into(buf, HEADER.size, *values)
        end = HEADER.size + n
        CRC.pack_into(buf, end, zlib.crc32(memoryview(buf)[:end]))
        return bytes(buf[:end + CRC.size])

    def state(self, stamp_ns: int, step: int, position: Sequence[float], velocity: Sequence[float],
              torque: Sequence[float], ack_seq: int = 0, flags: int = 0, fault_code: int = 0,
              truth: Optional[Truth] = None) -> bytes:
        """A STATE datagram; with ``truth`` a STATE_TRUTH (simulated drivers)."""
        if truth is None:
            return self._finish(T_STATE, stamp_ns, STATE_PAYLOAD, ack_seq, flags, fault_code, step,
                                *position, *velocity, *torque)
        g = truth
        return self._finish(T_STATE_TRUTH, stamp_ns, STATE_TRUTH_PAYLOAD, ack_seq, flags, fault_code, step,
                            *position, *velocity, *torque, *g.q, *g.dq, *g.torso_position, *g.grf_front,
                            *g.grf_hind, g.contacts)

    def command(self, stamp_ns: int, torque: Sequence[float], modes: Sequence[int] = (M_TORQUE,) * 4,
                kd: float = 0.0, state_seq: int = 0, state_stamp_ns: int = 0) -> bytes:
        return self._finish(T_COMMAND, stamp_ns, COMMAND_PAYLOAD, state_seq, state_stamp_ns, kd,
                            *torque, *modes)

    def reset(self, stamp_ns: int, q: Sequence[float]) -> bytes:
        return self._finish(T_RESET, stamp_ns, RESET_PAYLOAD, *q)

    def state_request(self, stamp_ns: int = 0) -> bytes:
        return self._finish(T_STATE_REQUEST, stamp_ns, None)


def decode(data: Union[bytes, bytearray, memoryview]) -> Packet:
    """Parse and check one datagram (no sequence check: see :class:`Receiver`). Raises ProtocolError."""
    n = len(data)
    if n < HEADER.size + CRC.size:
        raise ProtocolError("length", f"datagram of {n} bytes is shorter than header + CRC")
    magic, version, ptype, plen, session, seq, stamp = HEADER.unpack_from(data, 0)
    if magic != MAGIC:
        raise ProtocolError("magic", f"bad magic {bytes(magic)!r}")
    if version != VERSION:
        raise ProtocolError("version", f"protocol version {version}, expected {VERSION}")
    if n != HEADER.size + plen + CRC.size:
        raise ProtocolError("length", f"datagram of {n} bytes, header says {HEADER.size + plen + CRC.size}")
    end = HEADER.size + plen
    (crc,) = CRC.unpack_from(data, end)
    if crc != zlib.crc32(memoryview(data)[:end]):
        raise ProtocolError("crc", "CRC32 mismatch")
    if ptype not in PAYLOADS:
        raise ProtocolError("type", f"unknown message type {ptype}")
    ps = PAYLOADS[ptype]
    if plen != (ps.size if ps is not None else 0):
        raise ProtocolError("length", f"type {ptype} payload of {plen} bytes, expected {ps.size if ps else 0}")
    if ptype == T_STATE:
        v = STATE_PAYLOAD.unpack_from(data, HEADER.size)
        return StatePacket(session, seq, stamp, v[0], v[1], v[2], v[3], v[4:11], v[11:18], v[18:22])
    if ptype == T_STATE_TRUTH:
        v = STATE_TRUTH_PAYLOAD.unpack_from(data, HEADER.size)
        truth = Truth(v[22:29], v[29:36], v[36:38], v[38:40], v[40:42], v[42])
        return StatePacket(session, seq, stamp, v[0], v[1], v[2], v[3], v[4:11], v[11:18], v[18:22],
                           T_STATE_TRUTH, truth)
    if ptype == T_COMMAND:
        v = COMMAND_PAYLOAD.unpack_from(data, HEADER.size)
        return CommandPacket(session, seq, stamp, v[0], v[1], v[2], v[3:7], v[7:11])
    if ptype == T_RESET:
        return ResetPacket(session, seq, stamp, RESET_PAYLOAD.unpack_from(data, HEADER.size))
    return StateRequestPacket(session, seq, stamp)


@dataclass
class Receiver:
    """Decodes datagrams of one peer, rejecting stale/duplicate sequence numbers; counts everything.

    A datagram from a new session id (the peer restarted) is accepted and restarts the sequence
    tracking (counted in ``session_changes``).
    """

    accepted: int = 0
    rejected: dict = field(default_factory=lambda: {k: 0 for k in
                                                    ("length", "magic", "version", "crc", "type", "sequence")})
    session_changes: int = 0
    session: Optional[int] = None
    last_seq: Optional[int] = None

    def accept(self, data) -> Optional[Packet]:
        """The packet, or None if rejected (the reason is counted in ``rejected``)."""
        try:
            p = decode(data)
        except ProtocolError as exc:
            self.rejected[exc.kind] += 1
            return None
        if p.session != self.session:
            if self.session is not None:
                self.session_changes += 1
            self.session = p.session
        elif self.last_seq is not None and not seq_newer(p.seq, self.last_seq):
            self.rejected["sequence"] += 1
            return None
        self.last_seq = p.seq
        self.accepted += 1
        return p

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())
