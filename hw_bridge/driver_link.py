"""The driver's side of the wire protocol's link layer (ROS-free): handshake responder, the one
active session, the peer address it is pinned to.

:class:`DriverLink` is what ``bezier_leap_driver_sim`` runs and what a driver firmware implements
(docs/wire_protocol.md, "Handshake" and "Receiver rules"). It owns no socket: datagrams come in
through :meth:`DriverLink.receive` and go out through the ``send`` callable. The rules:

* HELLO is authenticated with the handshake key; session id 0, an id in use, or more HELLOs than
  the rate limit are refused. The answer (HELLO_ACK, with a fresh driver nonce) is MACed with the
  new session's key; the session stays *pending* — nothing about the active one changes.
* The first valid datagram of a pending session, from the address its HELLO came from, completes
  the handshake: it becomes the active session, pinned to that address (``on_session``). A live
  active session (a valid datagram within ``takeover_s``) is not replaced (HELLO_ACK says BUSY).
* Datagrams of the active session from another address, with another session id, a bad MAC, or
  a sequence number outside the replay window change nothing (counted by reason).
* CLOSE ends the active session (``on_session(None)``).
"""
from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Callable, Optional

from . import protocol
from .protocol import Encoder, Mac, ProtocolError, ReplayWindow

__all__ = ["DriverLink", "Session"]

MAX_PENDING = 4             # handshakes waiting for their confirmation (older ones are forgotten)
PENDING_TTL_S = 5.0         # [s] a pending handshake not confirmed within this is forgotten
HELLO_RATE = 50.0           # [1/s] HELLO answers per second at most (bucket of the same size)
LOG_LIMIT = 32              # distinct (reason, address) refusals reported through ``log``


@dataclass
class Session:
    """One session as the driver sees it."""

    id: int
    peer: tuple               # (host, port) the handshake came from; the session is pinned to it
    rx_mac: Mac               # host -> driver
    tx: Encoder               # driver -> host
    window: ReplayWindow
    created: float            # monotonic [s]
    last_rx: float            # monotonic [s] of the last valid datagram


class DriverLink:
    """The driver's link layer (see the module docstring).

    ``psk``: the pre-shared key (32 bytes); ``flags``: F_SIMULATED | F_LOCKSTEP as announced in
    HELLO_ACK; ``timestep_ns``: the driver's step [ns]; ``send(data, addr)``: transmit one
    datagram; ``takeover_s``: an active session silent this long may be replaced by a new
    handshake; ``on_session(session or None)``: called when a session becomes active or ends;
    ``log(message)``: refusals worth telling the operator (version 1 peers, busy handshakes);
    ``clock``: monotonic seconds; ``stamp_ns``: the driver clock written into HELLO_ACK [ns]
    (a simulator's simulation time, a real driver's own clock).
    """

    def __init__(self, psk: bytes, flags: int, timestep_ns: int, send: Callable[[bytes, tuple], None],
                 takeover_s: float = 1.0, on_session: Callable[[Optional[Session]], None] = lambda s: None,
                 log: Callable[[str], None] = lambda m: None, clock: Callable[[], float] = time.monotonic,
                 stamp_ns: Callable[[], int] = time.time_ns):
        self._psk = bytes(psk)
        self._hello_mac = Mac(protocol.hello_key(self._psk))
        self.flags = int(flags)
        self.timestep_ns = int(timestep_ns)
        self._send = send
        self.takeover_s = float(takeover_s)
        self.on_session = on_session
        self.log = log
        self.clock = clock
        self.stamp_ns = stamp_ns
        self.active: Optional[Session] = None
        self.pending: "OrderedDict[int, Session]" = OrderedDict()
        self.accepted = 0
        self.rejected = dict.fromkeys(protocol.REASONS, 0)
        self.last_error = ""
        self.handshakes = 0             # sessions that became active
        self.hello_answers = 0
        self._bucket = HELLO_RATE
        self._bucket_t = clock()
        self._logged: set = set()

    # ------------------------------------------------------------------ outgoing
    @property
    def peer(self) -> Optional[tuple]:
        """The address the active session is pinned to (None: no session)."""
        return self.active.peer if self.active is not None else None

    @property
    def encoder(self) -> Optional[Encoder]:
        """The active session's driver-to-host encoder (None: no session)."""
        return self.active.tx if self.active is not None else None

    def send(self, data: bytes) -> None:
        """Send ``data`` to the active session's peer (nowhere without a session)."""
        if self.active is not None:
            self._send(data, self.active.peer)

    def live(self, now: Optional[float] = None) -> bool:
        """True if the active session had a valid datagram within ``takeover_s``."""
        now = self.clock() if now is None else now
        return self.active is not None and now - self.active.last_rx < self.takeover_s

    # ------------------------------------------------------------------ incoming
    def _reject(self, kind: str, message: str, addr: tuple, tell: bool = False) -> None:
        """Count a refusal; ``tell``: also log it (once per reason and address, a bounded number
        of times: a flood must not flood the log)."""
        self.rejected[kind] += 1
        self.last_error = message
        if tell and len(self._logged) < LOG_LIMIT and (kind, addr) not in self._logged:
            self._logged.add((kind, addr))
            self.log(f"refused a datagram from {addr[0]}:{addr[1]}: {message}")

    def receive(self, data, addr: tuple) -> Optional[protocol.Packet]:
        """One datagram from ``addr``: the packet of the active session to act on, or None
        (handshake traffic is handled here; rejections are counted)."""
        try:
            h = protocol.parse_header(data)
        except ProtocolError as exc:
            self._reject(exc.kind, str(exc), addr, tell=exc.kind == "version")
            return None
        if h.type not in protocol.HOST_TYPES:
            self._reject("type", f"message type {h.type} is not sent to a driver", addr)
            return None
        now = self.clock()
        if h.type == protocol.T_HELLO:
            self._hello(h, data, addr, now)
            return None
        if h.session == 0:
            self._reject("session", "session id 0 is never valid", addr)
            return None
        s = self.active if (self.active is not None and self.active.id == h.session) else self.pending.get(h.session)
        if s is None:
            self._reject("session", f"unknown session {h.session:#010x}", addr)
            return None
        if not s.rx_mac.verify(data, h.end):
            self._reject("mac", "MAC mismatch (wrong key, or the datagram was altered)", addr)
            return None
        if addr != s.peer:
            self._reject("peer", f"session {h.session:#010x} belongs to {s.peer[0]}:{s.peer[1]}", addr)
            return None
        why = s.window.check(h.seq)
        if why is not None:
            self._reject(why, f"sequence {h.seq} refused ({why}; highest {s.window.highest})", addr)
            return None
        if h.seq < s.window.highest and h.type != protocol.T_STATE_REQUEST:
            self._reject("late", f"sequence {h.seq} arrived after {s.window.highest}", addr)
            return None
        if s is not self.active:
            if self.live(now):           # raced by another host that completed first
                self._reject("handshake", "another host holds a live session", addr)
                return None
            self._promote(s)
        late = s.window.commit(h.seq)
        s.last_rx = now
        p = protocol.unpack(h, data)
        p.late = late
        self.accepted += 1
        if p.type == protocol.T_CLOSE:
            self.active = None
            self.on_session(None)
        return p

    def _promote(self, s: Session) -> None:
        self.pending.clear()
        self.active = s
        self.handshakes += 1
        self.on_session(s)

    def _hello(self, h: protocol.Header, data, addr: tuple, now: float) -> None:
        if not self._hello_mac.verify(data, h.end):
            self._reject("mac", "HELLO with a bad MAC (is the key the same on both ends?)", addr, tell=True)
            return
        if h.session == 0:
            self._reject("session", "HELLO with session id 0 (never valid)", addr)
            return
        if (self.active is not None and self.active.id == h.session) or h.session in self.pending:
            self._reject("session", f"HELLO for session {h.session:#010x}, which is in use", addr)
            return
        self._bucket = min(HELLO_RATE, self._bucket + (now - self._bucket_t) * HELLO_RATE)
        self._bucket_t = now
        if self._bucket < 1.0:
            self._reject("handshake", "HELLO rate limit", addr)
            return
        self._bucket -= 1.0
        for sid in [k for k, v in self.pending.items() if now - v.created > PENDING_TTL_S]:
            del self.pending[sid]
        nonce_host = protocol.unpack(h, data).nonce
        nonce_driver = protocol.new_nonce()
        keys = protocol.session_keys(self._psk, h.session, nonce_host, nonce_driver)
        tx = Encoder(keys.driver_to_host, h.session)
        busy = self.live(now)
        status = protocol.HS_BUSY if busy else protocol.HS_OK
        if busy:
            self._reject("handshake", f"HELLO while {self.active.peer[0]}:{self.active.peer[1]} holds a live "
                                      "session: answered BUSY", addr, tell=True)
        else:
            self.pending[h.session] = Session(h.session, addr, Mac(keys.host_to_driver), tx, ReplayWindow(),
                                              now, now)
            while len(self.pending) > MAX_PENDING:
                self.pending.popitem(last=False)
        self.hello_answers += 1
        self._send(tx.hello_ack(self.stamp_ns(), nonce_host, nonce_driver, status, self.flags, self.timestep_ns),
                   addr)

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())
