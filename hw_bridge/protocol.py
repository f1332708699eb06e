"""Binary UDP wire protocol v3 between hw_bridge (host) and a motor driver (ROS-free).

Specification: ``docs/wire_protocol.md`` (normative; this module is its reference implementation
and its struct formats are the normative layout). Every datagram is

    header (24 B) | payload (type-specific) | MAC (16 B)

little-endian. The MAC is keyed BLAKE2s with a 16-byte digest over header + payload,
keyed with the key of the datagram's direction in its session (HELLO: the handshake key derived
from the pre-shared key). A session is set up by a handshake in which the host and the driver
each contribute a 16-byte random nonce (:func:`session_keys`); its id is never 0. Within a
session each direction numbers its datagrams 1, 2, 3, ... (no wrap-around); a receiver accepts
each number at most once, not older than its replay window and not too far ahead
(:class:`ReplayWindow`). Every check happens before anything changes: a rejected datagram
(counted by reason in :class:`Receiver`) leaves no trace. Version 1 datagrams (keyless CRC32)
and version 2 datagrams (commands of torques only) are refused with their own message.

A COMMAND carries per joint a torque and, about the state it was computed on, a stiffness and a
damping: the driver applies ``torque + kp (position − q) + kd (velocity − q̇)`` on each of its
own steps, so the host's latency and its gaps do not delay the joints' stiffness and damping.

This module is the format and the primitives; the driver's side of the handshake and session is
:mod:`hw_bridge.driver_link`, the host's :mod:`hw_bridge.udp_driver`, key files
:mod:`hw_bridge.link_key`.

Simulated drivers may send STATE_TRUTH (type 5): a STATE payload followed by the simulation's
ground truth of that state. A host treats it as a STATE; a real driver never sends it.
"""
from __future__ import annotations

import hashlib
import hmac
import os
import struct
from dataclasses import dataclass, field
from typing import NamedTuple, Optional, Sequence, Union

from bezier_leap.command import NO_GAINS, JointGains

__all__ = [
    "MAGIC", "VERSION", "HEADER", "MAC_SIZE", "NONCE_SIZE", "KEY_SIZE",
    "T_STATE", "T_COMMAND", "T_RESET", "T_STATE_REQUEST", "T_STATE_TRUTH", "T_HELLO", "T_HELLO_ACK",
    "T_ARM", "T_CLOSE", "HOST_TYPES", "DRIVER_TYPES",
    "STATE_PAYLOAD", "COMMAND_PAYLOAD", "RESET_PAYLOAD", "TRUTH_PAYLOAD", "STATE_TRUTH_PAYLOAD",
    "HELLO_PAYLOAD", "HELLO_ACK_PAYLOAD", "MAX_PACKET",
    "C_FRONT", "C_HIND", "C_BODY", "Truth",
    "F_SIMULATED", "F_LOCKSTEP", "F_DRIVER_DAMPING", "F_FAULT", "F_RESET_ACK", "F_ARMED",
    "M_TORQUE", "M_DAMPING", "M_OFF",
    "FAULT_NONE", "FAULT_WATCHDOG", "FAULT_RESET_REJECTED", "FAULT_BAD_COMMAND", "FAULT_NOT_ARMED",
    "HS_OK", "HS_BUSY", "REASONS", "SEQ_MAX", "WINDOW", "MAX_AHEAD",
    "ProtocolError", "SessionExhausted", "StatePacket", "CommandPacket", "ResetPacket",
    "StateRequestPacket", "HelloPacket", "HelloAckPacket", "ArmPacket", "ClosePacket", "Header",
    "Mac", "SessionKeys", "prf", "hello_key", "session_keys", "new_session", "new_nonce",
    "Encoder", "parse_header", "unpack", "decode", "ReplayWindow", "Receiver",
]

MAGIC = b"BLWP"          # "Bezier Leap Wire Protocol"
VERSION = 3
# magic, version, type, payload length, session, sequence, timestamp [ns]
HEADER = struct.Struct("<4sBBHIIQ")          # 24 bytes
MAC_SIZE = 16            # bytes of keyed BLAKE2s digest after the payload
NONCE_SIZE = 16          # bytes of handshake nonce per side
KEY_SIZE = 32            # bytes of the pre-shared key and of every derived key

T_STATE = 1          # driver -> host
T_COMMAND = 2        # host -> driver
T_RESET = 3          # host -> driver (simulators only)
T_STATE_REQUEST = 4  # host -> driver: "send me your latest state" (keep-alive, resync)
T_STATE_TRUTH = 5    # driver -> host (simulated drivers only): STATE + ground truth of that state
T_HELLO = 6          # host -> driver: handshake, the host's nonce (MAC: handshake key)
T_HELLO_ACK = 7      # driver -> host: handshake answer, both nonces (MAC: the new session's key)
T_ARM = 8            # host -> driver: (re-)arm: torque commands are applied again
T_CLOSE = 9          # host -> driver: end the session (the driver damps)
HOST_TYPES = frozenset((T_COMMAND, T_RESET, T_STATE_REQUEST, T_HELLO, T_ARM, T_CLOSE))
DRIVER_TYPES = frozenset((T_STATE, T_STATE_TRUTH, T_HELLO_ACK))

# STATE: ack command seq, flags, fault code, step, position[7], velocity[7], torque[4]
STATE_PAYLOAD = struct.Struct("<IIIQ7d7d4d")          # 164 bytes
# COMMAND: answered state seq, answered state stamp [ns], kd for DAMPING, torque[4], mode[4],
# then for TORQUE: the state the torque is about (position[4], velocity[4]) and kp[4], kd[4]
COMMAND_PAYLOAD = struct.Struct("<IQd4d4B4d4d4d4d")   # 184 bytes
# RESET: CoM-base q (x_com, z_com, q_tor, q_F1, q_F2, q_H1, q_H2), at rest
RESET_PAYLOAD = struct.Struct("<7d")                  # 56 bytes
# ground truth (appended to a STATE payload in STATE_TRUTH): CoM-base q[7] (x_com, z_com, q_tor,
# q_F1..q_H2), dq[7], torso centre (x, z), ground force on the front foot (x, z) and on the hind
# foot [N], contact bits (C_FRONT | C_HIND | C_BODY; C_BODY: a link other than the feet touched the
# ground at any step since the previous STATE_TRUTH)
TRUTH_PAYLOAD = struct.Struct("<7d7d2d2d2dI")          # 164 bytes
STATE_TRUTH_PAYLOAD = struct.Struct("<IIIQ7d7d4d7d7d2d2d2dI")   # 328 bytes = STATE + TRUTH
# HELLO: the host's nonce
HELLO_PAYLOAD = struct.Struct("<16s")                 # 16 bytes
# HELLO_ACK: the host's nonce (echo), the driver's nonce, status (HS_*), driver flags
# (F_SIMULATED | F_LOCKSTEP), the driver's step [ns]
HELLO_ACK_PAYLOAD = struct.Struct("<16s16sIII")       # 44 bytes
PAYLOADS = {T_STATE: STATE_PAYLOAD, T_COMMAND: COMMAND_PAYLOAD, T_RESET: RESET_PAYLOAD, T_STATE_REQUEST: None,
            T_STATE_TRUTH: STATE_TRUTH_PAYLOAD, T_HELLO: HELLO_PAYLOAD, T_HELLO_ACK: HELLO_ACK_PAYLOAD,
            T_ARM: None, T_CLOSE: None}
_PLEN = {t: (s.size if s is not None else 0) for t, s in PAYLOADS.items()}
MAX_PACKET = HEADER.size + STATE_TRUTH_PAYLOAD.size + MAC_SIZE

# state flags
F_SIMULATED = 1        # timestamps are simulation time
F_LOCKSTEP = 2         # the driver steps only on a command answering its latest state
F_DRIVER_DAMPING = 4   # the driver is damping the joints itself (not armed, or its watchdog tripped)
F_FAULT = 8            # fault_code != 0
F_RESET_ACK = 16       # this state is the answer to a RESET
F_ARMED = 32           # the session is armed: torque commands are applied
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
FAULT_WATCHDOG = 1          # the watchdog tripped (no command in time): damping, latched until ARM
FAULT_RESET_REJECTED = 2    # the last RESET was invalid or not supported
FAULT_BAD_COMMAND = 3       # the last command had an unknown mode or non-finite values (ignored)
FAULT_NOT_ARMED = 4         # the session has not been armed yet: damping
# HELLO_ACK status
HS_OK = 0              # the handshake may be completed (the host's first datagram confirms it)
HS_BUSY = 1            # another host holds a live session: try again later

# rejection reasons, in the order the checks run (docs/wire_protocol.md, "Receiver rules")
REASONS = ("length", "magic", "version", "type", "session", "mac", "peer", "sequence", "ahead", "late",
           "handshake")
SEQ_MAX = 0xFFFFFFFF      # the last sequence number of a session (then: a new handshake)
WINDOW = 64               # replay window: numbers this far below the highest may still arrive (once)
MAX_AHEAD = 1 << 24       # a number more than this above the highest is refused


class ProtocolError(ValueError):
    """A datagram was rejected. ``kind``: one of :data:`REASONS`."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


class SessionExhausted(RuntimeError):
    """A sender used the last sequence number of its session: a new handshake is needed."""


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
    late: bool = False              # accepted from inside the replay window, behind the highest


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
    position: tuple = (0.0,) * 4    # [rad] the joint positions the torque is about
    velocity: tuple = (0.0,) * 4    # [rad/s] the joint rates the torque is about
    kp: tuple = (0.0,) * 4          # [N m/rad] joint stiffness about them, >= 0
    kd_joint: tuple = (0.0,) * 4    # [N m s/rad] joint damping about them, >= 0
    type: int = T_COMMAND
    late: bool = False


@dataclass
class ResetPacket:
    session: int
    seq: int
    stamp_ns: int
    q: tuple            # 7, CoM base
    type: int = T_RESET
    late: bool = False


@dataclass
class StateRequestPacket:
    session: int
    seq: int
    stamp_ns: int
    type: int = T_STATE_REQUEST
    late: bool = False


@dataclass
class HelloPacket:
    session: int
    seq: int
    stamp_ns: int
    nonce: bytes        # the host's nonce
    type: int = T_HELLO
    late: bool = False


@dataclass
class HelloAckPacket:
    session: int
    seq: int
    stamp_ns: int       # the driver's clock when it answered [ns]
    nonce_host: bytes
    nonce_driver: bytes
    status: int         # HS_OK / HS_BUSY
    flags: int          # F_SIMULATED | F_LOCKSTEP
    timestep_ns: int    # the driver's step [ns]
    type: int = T_HELLO_ACK
    late: bool = False


@dataclass
class ArmPacket:
    session: int
    seq: int
    stamp_ns: int
    type: int = T_ARM
    late: bool = False


@dataclass
class ClosePacket:
    session: int
    seq: int
    stamp_ns: int
    type: int = T_CLOSE
    late: bool = False


Packet = Union[StatePacket, CommandPacket, ResetPacket, StateRequestPacket, HelloPacket, HelloAckPacket,
               ArmPacket, ClosePacket]


class Header(NamedTuple):
    """The checked header of a datagram (:func:`parse_header`; a tuple: cheap on the hot path)."""

    type: int
    session: int
    seq: int
    stamp_ns: int
    end: int            # offset of the MAC (= header + payload length)


# ----------------------------------------------------------------------------- keys and MACs

def prf(key: bytes, person: bytes, data: bytes = b"") -> bytes:
    """Keyed BLAKE2s with a 32-byte digest: the key-derivation function. ``person`` (≤ 8 bytes)
    separates the uses of one key."""
    return hashlib.blake2s(data, key=key, digest_size=KEY_SIZE, person=person).digest()


def hello_key(psk: bytes) -> bytes:
    """The key that authenticates HELLO datagrams, derived from the pre-shared key."""
    return prf(psk, b"BLWP2hlo")


@dataclass(frozen=True)
class SessionKeys:
    """The two direction keys of one session."""

    host_to_driver: bytes
    driver_to_host: bytes


def session_keys(psk: bytes, session: int, nonce_host: bytes, nonce_driver: bytes) -> SessionKeys:
    """The keys of session ``session`` from the pre-shared key and both sides' nonces (a replayed
    HELLO meets a fresh driver nonce, so it never recreates an old session's keys)."""
    if len(nonce_host) != NONCE_SIZE or len(nonce_driver) != NONCE_SIZE:
        raise ValueError(f"nonces must be {NONCE_SIZE} bytes")
    ctx = struct.pack("<I", session) + nonce_host + nonce_driver
    return SessionKeys(prf(psk, b"BLWP2h2d", ctx), prf(psk, b"BLWP2d2h", ctx))


class Mac:
    """The 16-byte keyed BLAKE2s MAC of one key. The keyed state is computed once and copied per
    datagram (cheaper than re-keying)."""

    __slots__ = ("_base",)

    def __init__(self, key: bytes):
        if len(key) != KEY_SIZE:
            raise ValueError(f"MAC key must be {KEY_SIZE} bytes, got {len(key)}")
        self._base = hashlib.blake2s(key=key, digest_size=MAC_SIZE)

    def tag(self, data) -> bytes:
        h = self._base.copy()
        h.update(data)
        return h.digest()

    def verify(self, data, end: int) -> bool:
        """True if the 16 bytes at ``end`` are the MAC of ``data[:end]`` (constant-time compare)."""
        mv = memoryview(data)
        return hmac.compare_digest(self.tag(mv[:end]), mv[end:end + MAC_SIZE])


def new_session() -> int:
    """A random non-zero 32-bit session id."""
    while True:
        s = int.from_bytes(os.urandom(4), "little")
        if s:
            return s


def new_nonce() -> bytes:
    """A fresh 16-byte handshake nonce from the OS's random source."""
    return os.urandom(NONCE_SIZE)


# ----------------------------------------------------------------------------- encoding

class Encoder:
    """Builds the datagrams of one direction of one session, MACed with ``key``; numbers them
    1, 2, 3, ... up to :data:`SEQ_MAX` (then raises SessionExhausted: a new handshake is needed).
    Handshake datagrams (HELLO, HELLO_ACK) carry sequence number 0 and do not use the counter."""

    def __init__(self, key: bytes, session: int):
        if not 0 < session <= 0xFFFFFFFF:
            raise ValueError(f"session id must be 1..2^32-1, got {session}")
        self.session = session
        self.seq = 0
        self._mac = Mac(key)
        self._buf = bytearray(MAX_PACKET)

    def _next(self) -> int:
        if self.seq >= SEQ_MAX:
            raise SessionExhausted(f"session {self.session:#010x} used all sequence numbers: new handshake")
        self.seq += 1
        return self.seq

    def _finish(self, ptype: int, stamp_ns: int, payload_struct, *values, seq: Optional[int] = None) -> bytes:
        buf = self._buf
        n = payload_struct.size if payload_struct is not None else 0
        HEADER.pack_into(buf, 0, MAGIC, VERSION, ptype, n, self.session, self._next() if seq is None else seq,
                         stamp_ns)
        if payload_struct is not None:
            payload_struct.pack_into(buf, HEADER.size, *values)
        end = HEADER.size + n
        buf[end:end + MAC_SIZE] = self._mac.tag(memoryview(buf)[:end])
        return bytes(buf[:end + MAC_SIZE])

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
                kd: float = 0.0, state_seq: int = 0, state_stamp_ns: int = 0,
                gains: Optional[JointGains] = None) -> bytes:
        """A COMMAND: ``torque`` [N m] per joint, ``modes`` (M_*), ``kd`` [N m s/rad] for M_DAMPING;
        ``gains``: the torque's stiffness and damping about a state (None: none)."""
        g = NO_GAINS if gains is None else gains
        return self._finish(T_COMMAND, stamp_ns, COMMAND_PAYLOAD, state_seq, state_stamp_ns, kd,
                            *torque, *modes, *g.position, *g.velocity, *g.kp, *g.kd)

    def reset(self, stamp_ns: int, q: Sequence[float]) -> bytes:
        """A RESET to the CoM-base ``q`` (7) at rest."""
        return self._finish(T_RESET, stamp_ns, RESET_PAYLOAD, *q)

    def state_request(self, stamp_ns: int = 0) -> bytes:
        return self._finish(T_STATE_REQUEST, stamp_ns, None)

    def arm(self, stamp_ns: int = 0) -> bytes:
        return self._finish(T_ARM, stamp_ns, None)

    def close(self, stamp_ns: int = 0) -> bytes:
        return self._finish(T_CLOSE, stamp_ns, None)

    def hello(self, stamp_ns: int, nonce_host: bytes) -> bytes:
        """HELLO (this encoder keyed with :func:`hello_key`, its session the proposed id)."""
        return self._finish(T_HELLO, stamp_ns, HELLO_PAYLOAD, nonce_host, seq=0)

    def hello_ack(self, stamp_ns: int, nonce_host: bytes, nonce_driver: bytes, status: int, flags: int,
                  timestep_ns: int) -> bytes:
        """HELLO_ACK (this encoder keyed with the new session's driver-to-host key)."""
        return self._finish(T_HELLO_ACK, stamp_ns, HELLO_ACK_PAYLOAD, nonce_host, nonce_driver, status, flags,
                            timestep_ns, seq=0)


# ----------------------------------------------------------------------------- decoding

def parse_header(data) -> Header:
    """Check everything that needs no key: length, magic, version, type, payload length. Raises
    ProtocolError; a version 1 datagram gets its own message."""
    n = len(data)
    if n < HEADER.size:
        raise ProtocolError("length", f"datagram of {n} bytes is shorter than the {HEADER.size}-byte header")
    magic, version, ptype, plen, session, seq, stamp = HEADER.unpack_from(data, 0)
    if magic != MAGIC:
        raise ProtocolError("magic", f"bad magic {bytes(magic)!r}")
    if version != VERSION:
        if version == 1:
            raise ProtocolError("version", "wire protocol version 1 datagram refused: version 1 is "
                                           "unauthenticated (keyless CRC32); this peer speaks version 3 "
                                           "(keyed MAC, handshake): update the peer (docs/wire_protocol.md)")
        if version == 2:
            raise ProtocolError("version", "wire protocol version 2 datagram refused: version 2 commands carry "
                                           "torques only; this peer speaks version 3 (per-joint stiffness and "
                                           "damping applied by the driver): update the peer (docs/wire_protocol.md)")
        raise ProtocolError("version", f"wire protocol version {version} refused: this peer speaks version {VERSION}")
    if ptype not in _PLEN:
        raise ProtocolError("type", f"unknown message type {ptype}")
    if n != HEADER.size + plen + MAC_SIZE:
        raise ProtocolError("length", f"datagram of {n} bytes, header says {HEADER.size + plen + MAC_SIZE}")
    if plen != _PLEN[ptype]:
        raise ProtocolError("length", f"type {ptype} payload of {plen} bytes, expected {_PLEN[ptype]}")
    return Header(ptype, session, seq, stamp, HEADER.size + plen)


def unpack(h: Header, data) -> Packet:
    """The packet of a datagram whose header ``h`` and MAC have been checked."""
    ptype, session, seq, stamp = h.type, h.session, h.seq, h.stamp_ns
    o = HEADER.size
    if ptype == T_STATE:
        v = STATE_PAYLOAD.unpack_from(data, o)
        return StatePacket(session, seq, stamp, v[0], v[1], v[2], v[3], v[4:11], v[11:18], v[18:22])
    if ptype == T_COMMAND:
        v = COMMAND_PAYLOAD.unpack_from(data, o)
        return CommandPacket(session, seq, stamp, v[0], v[1], v[2], v[3:7], v[7:11], v[11:15], v[15:19],
                             v[19:23], v[23:27])
    if ptype == T_STATE_TRUTH:
        v = STATE_TRUTH_PAYLOAD.unpack_from(data, o)
        truth = Truth(v[22:29], v[29:36], v[36:38], v[38:40], v[40:42], v[42])
        return StatePacket(session, seq, stamp, v[0], v[1], v[2], v[3], v[4:11], v[11:18], v[18:22],
                           T_STATE_TRUTH, truth)
    if ptype == T_STATE_REQUEST:
        return StateRequestPacket(session, seq, stamp)
    if ptype == T_RESET:
        return ResetPacket(session, seq, stamp, RESET_PAYLOAD.unpack_from(data, o))
    if ptype == T_HELLO:
        return HelloPacket(session, seq, stamp, HELLO_PAYLOAD.unpack_from(data, o)[0])
    if ptype == T_HELLO_ACK:
        v = HELLO_ACK_PAYLOAD.unpack_from(data, o)
        return HelloAckPacket(session, seq, stamp, v[0], v[1], v[2], v[3], v[4])
    if ptype == T_ARM:
        return ArmPacket(session, seq, stamp)
    return ClosePacket(session, seq, stamp)


def decode(data, mac: Mac) -> Packet:
    """Parse and authenticate one datagram with ``mac`` (no session or sequence check: see
    :class:`Receiver`). Raises ProtocolError."""
    h = parse_header(data)
    if not mac.verify(data, h.end):
        raise ProtocolError("mac", "MAC mismatch (wrong key, or the datagram was altered)")
    return unpack(h, data)


class ReplayWindow:
    """Sequence numbers seen in one direction of one session. A number is acceptable once, if it
    is at most ``max_ahead`` above the highest accepted and above ``highest − size``; numbers
    below the highest that were not seen yet are *late* (reordered). 0 is never valid (the
    sequence starts at 1). :meth:`check` changes nothing; :meth:`commit` records an accepted one."""

    __slots__ = ("size", "max_ahead", "highest", "bits")

    def __init__(self, size: int = WINDOW, max_ahead: int = MAX_AHEAD):
        self.size = int(size)
        self.max_ahead = int(max_ahead)
        self.highest = 0
        self.bits = 0            # bit i: highest − i was accepted

    def check(self, seq: int) -> Optional[str]:
        """None if acceptable, else the reason: ``sequence`` (0, duplicate, or older than the
        window) or ``ahead`` (too far above the highest)."""
        hi = self.highest
        if seq > hi:
            return None if seq - hi <= self.max_ahead else "ahead"
        d = hi - seq
        if seq == 0 or d >= self.size or (self.bits >> d) & 1:
            return "sequence"
        return None

    def commit(self, seq: int) -> bool:
        """Record an acceptable ``seq``; True if it was late (below the highest)."""
        hi = self.highest
        if seq > hi:
            shift = seq - hi
            self.bits = ((self.bits << shift) | 1) & ((1 << self.size) - 1) if shift < self.size else 1
            self.highest = seq
            return False
        self.bits |= 1 << (hi - seq)
        return True


@dataclass
class Receiver:
    """Accepts the datagrams of one direction of one session: version, type (``types``: the ones
    this side may receive), session id, MAC, replay window; counts every rejection by reason and
    keeps the last message. A late (reordered) datagram is accepted only if its type is in
    ``late_ok`` (idempotent requests); other late ones are rejected as ``late``: a command,
    an ARM or a state never overrides a newer one."""

    key: bytes
    session: int
    types: frozenset = DRIVER_TYPES
    late_ok: frozenset = frozenset()
    window: ReplayWindow = field(default_factory=ReplayWindow)
    accepted: int = 0
    rejected: dict = field(default_factory=lambda: dict.fromkeys(REASONS, 0))
    last_error: str = ""

    def __post_init__(self):
        self._mac = Mac(self.key)

    def reject(self, kind: str, message: str) -> None:
        self.rejected[kind] += 1
        self.last_error = message

    def accept(self, data) -> Optional[Packet]:
        """The packet, or None if rejected (the reason is counted in ``rejected``)."""
        try:
            h = parse_header(data)
        except ProtocolError as exc:
            self.reject(exc.kind, str(exc))
            return None
        return self.accept_parsed(h, data)

    def accept_parsed(self, h: Header, data) -> Optional[Packet]:
        """:meth:`accept` for a datagram whose header was already parsed."""
        if h.type not in self.types or h.type in (T_HELLO, T_HELLO_ACK):
            self.reject("type", f"message type {h.type} is not valid here")
            return None
        if h.session != self.session:
            self.reject("session", f"unknown session {h.session:#010x}")
            return None
        if not self._mac.verify(data, h.end):
            self.reject("mac", "MAC mismatch (wrong key, or the datagram was altered)")
            return None
        why = self.window.check(h.seq)
        if why is not None:
            self.reject(why, f"sequence {h.seq} refused ({why}; highest accepted {self.window.highest})")
            return None
        if h.seq < self.window.highest and h.type not in self.late_ok:
            self.reject("late", f"sequence {h.seq} arrived after {self.window.highest} (type {h.type})")
            return None
        late = self.window.commit(h.seq)
        p = unpack(h, data)
        p.late = late
        self.accepted += 1
        return p

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())
