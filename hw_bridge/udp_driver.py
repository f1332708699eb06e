"""The UDP driver: the host side of the wire protocol (:mod:`hw_bridge.protocol`, docs/wire_protocol.md).

:class:`UdpDriver` is a :class:`~bezier_leap.sim.driver.Driver` that talks to a motor driver — a
real one, or ``bezier_leap_driver_sim`` (MuJoCo behind the same protocol) — over one UDP socket
``connect()``-ed to the driver's address (the kernel then delivers datagrams from that address
only). :meth:`UdpDriver.open` runs the handshake (pre-shared key from ``key_file``), every state
is authenticated, sequence-checked and checked for plausibility (:mod:`hw_bridge.state_check`)
before it is used; an implausible one is dropped and latched as a driver fault. How it steps,
detects driver loss and resends: ``docs/bridge.md``.
"""
from __future__ import annotations

import socket
import time
from typing import Optional, Sequence

from bezier_leap.command import MODE_DAMPING, MODE_TORQUE, JointGains
from bezier_leap.robot_params import load_robot_params
from bezier_leap.sim.driver import Driver, DriverError, RobotState, SimTruth

from . import protocol
from .link_key import KeyFileError, load_key
from .protocol import ProtocolError, SessionExhausted
from .state_check import StampCheck, StateEnvelope

__all__ = ["UdpDriver"]

_MODE = {MODE_TORQUE: protocol.M_TORQUE, MODE_DAMPING: protocol.M_DAMPING}
_STATES = frozenset((protocol.T_STATE, protocol.T_STATE_TRUTH))
HELLO_WAIT_S = 0.25    # [s] wait for a HELLO_ACK before a new HELLO (new id and nonce)
REQUEST_WAIT_S = 0.05  # [s] wait for the answer to an ARM / RESET / confirming request before resending


class UdpDriver(Driver):
    """The host side of the wire protocol (see the module docstring and ``docs/bridge.md``).

    ``host``/``port``: the driver's address; ``local_port``: 0 = any; ``lockstep``: the mode the
    driver must run in; ``driver_timeout_s``: no answer for this long = driver lost;
    ``resend_s``: lockstep resend period of an unanswered command; ``keepalive_s``: period of the
    STATE_REQUEST keep-alives while idle; ``open_timeout_s``: give up :meth:`open` after this
    long; ``timestep``: the nominal step [s] (the driver must announce the same); ``model``:
    PlanarModel for posture resets; ``key_file``: the pre-shared key file (mode 0600), or ``psk``
    the key itself; ``envelope``: state bounds (default: from ``config/robot.yaml``);
    ``clock_tolerance_s``: how far a driver's clock may run from the host's [s]; ``idle_kd``:
    damping gain of the real-time keep-alive [N m s/rad].
    """

    name = "udp"

    def __init__(self, host: str = "127.0.0.1", port: int = 47100, local_port: int = 0,
                 lockstep: bool = True, driver_timeout_s: float = 0.1, resend_s: float = 0.005,
                 keepalive_s: float = 0.02, open_timeout_s: float = 5.0, timestep: float = 0.00025,
                 model=None, key_file: str = "", psk: Optional[bytes] = None,
                 envelope: Optional[StateEnvelope] = None, clock_tolerance_s: float = 0.5,
                 idle_kd: float = 0.5):
        self.host, self.port, self.local_port = host, int(port), int(local_port)
        self.lockstep = bool(lockstep)
        self.driver_timeout_s = float(driver_timeout_s)
        self.resend_s = float(resend_s)
        self.keepalive_s = float(keepalive_s)
        self.open_timeout_s = float(open_timeout_s)
        self.timestep = float(timestep)
        self.timestep_ns = int(round(self.timestep * 1e9))
        self.self_paced = not self.lockstep
        self.simulated = True
        self._model = model
        self.key_file = str(key_file)
        self._psk = psk
        self.envelope = envelope
        self.clock_tolerance_ns = int(clock_tolerance_s * 1e9)
        self.idle_kd = float(idle_kd)
        self.sock: Optional[socket.socket] = None
        self.session = 0
        self.enc: Optional[protocol.Encoder] = None
        self.rx: Optional[protocol.Receiver] = None
        self.stamps: Optional[StampCheck] = None
        self._buf = bytearray(protocol.MAX_PACKET + 64)
        self._state: Optional[protocol.StatePacket] = None
        self._state_wall_ns = 0
        self._last_rx = 0.0
        self._last_tx = 0.0
        self._pending_since: Optional[float] = None   # first datagram sent since the last state received
        self._stepping_sent = 0      # COMMAND + RESET datagrams sent in this session
        self._reset_sent = False     # a RESET was sent, no reset state seen since
        self._tau = (0.0, 0.0, 0.0, 0.0)
        self._modes = (protocol.M_DAMPING,) * 4
        self._kd = 0.0
        self._gains: Optional[JointGains] = None
        self._fault: Optional[str] = None      # latched: implausible state, exhausted session
        self._bad_state = False                # an implausible state arrived in this receive
        self.armed = False                     # this host armed the current session
        self.resends = 0
        self.tx_packets = 0
        self.handshakes = 0
        self.hellos_sent = 0
        self.implausible = 0
        self.driver_damping = False
        self.driver_fault_code = 0
        self.pre_rejected = dict.fromkeys(protocol.REASONS, 0)   # before / between sessions
        self.last_refusal = ""
        self._busy = False

    # ------------------------------------------------------------------ lifecycle
    def open(self) -> None:
        """Load the key, run the handshake until the driver answers (``open_timeout_s``), check its
        mode (LOCKSTEP flag) and step against ours; ``simulated`` follows its SIMULATED flag
        (simulated: stamps are the driver's sim time; real: local wall time at reception). The
        session starts disarmed: :meth:`arm` before torque commands take effect."""
        if self.sock is not None:
            return
        if self._psk is None:
            try:
                self._psk = load_key(self.key_file)
            except KeyFileError as exc:
                raise DriverError(f"udp driver: {exc}") from None
        if self.envelope is None:
            self.envelope = StateEnvelope.from_params(load_robot_params())
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        local = "127.0.0.1" if self.host.startswith("127.") or self.host == "localhost" else "0.0.0.0"
        s.bind((local, self.local_port))
        s.connect((self.host, self.port))
        self.sock = s
        try:
            self._connect(self.open_timeout_s)
        except DriverError:
            self.close()
            raise

    def _connect(self, timeout_s: float) -> None:
        """Handshake, then one confirmed state, within ``timeout_s``. Raises DriverError."""
        deadline = time.monotonic() + timeout_s
        ack, t_rx_ns = self._handshake(deadline, timeout_s)
        if bool(ack.flags & protocol.F_LOCKSTEP) != self.lockstep:
            want = "lockstep" if self.lockstep else "realtime"
            got = "lockstep" if ack.flags & protocol.F_LOCKSTEP else "realtime"
            raise DriverError(f"the driver runs in {got} mode, the bridge expects {want}")
        if ack.timestep_ns != self.timestep_ns:
            raise DriverError(f"the driver steps every {ack.timestep_ns * 1e-9:g} s, the bridge expects "
                              f"{self.timestep:g} s")
        self.simulated = bool(ack.flags & protocol.F_SIMULATED)
        self.stamps = StampCheck(self.simulated, self.lockstep, self.timestep_ns, self.clock_tolerance_ns,
                                 ack.stamp_ns, t_rx_ns)
        self._state = None
        self._fault = None
        self.armed = False
        # the first datagram of the session confirms the handshake to the driver
        while self._state is None:
            if time.monotonic() > deadline:
                raise DriverError(f"the driver at {self.host}:{self.port} completed no session "
                                  f"within {timeout_s} s")
            self._send(self.enc.state_request(time.time_ns()))
            self._receive(REQUEST_WAIT_S)
            if self._bad_state:
                raise DriverError(f"udp driver: {self._fault}")

    def _handshake(self, deadline: float, timeout_s: float) -> tuple:
        """HELLO until an authentic HELLO_ACK (status OK) answers it; the session's encoder and
        receiver are set up. Returns (the HELLO_ACK, the host's monotonic clock at its reception
        [ns]). Raises DriverError."""
        hk = protocol.hello_key(self._psk)
        self._busy = False
        while True:
            if time.monotonic() > deadline:
                raise DriverError(self._no_answer(timeout_s))
            sid, nonce = protocol.new_session(), protocol.new_nonce()
            self._raw_send(protocol.Encoder(hk, sid).hello(time.time_ns(), nonce))
            self.hellos_sent += 1
            end = min(deadline, time.monotonic() + HELLO_WAIT_S)
            while True:
                data = self._recv_one(end - time.monotonic())
                if data is None:
                    break
                try:
                    h = protocol.parse_header(data)
                except ProtocolError as exc:
                    self._pre_reject(exc.kind, str(exc))
                    continue
                if h.type != protocol.T_HELLO_ACK or h.session != sid:
                    self._pre_reject("session", f"datagram of type {h.type}, session {h.session:#010x} "
                                                "during the handshake")
                    continue
                ack = protocol.unpack(h, data)
                keys = protocol.session_keys(self._psk, sid, nonce, ack.nonce_driver)
                if ack.nonce_host != nonce or not protocol.Mac(keys.driver_to_host).verify(data, h.end):
                    self._pre_reject("mac", "HELLO_ACK not authentic (wrong key?)")
                    continue
                t_rx = time.monotonic_ns()
                if ack.status == protocol.HS_BUSY:
                    self._busy = True
                    break
                if self.rx is not None:     # keep the counts of the session this one replaces
                    for k, v in self.rx.rejected.items():
                        self.pre_rejected[k] += v
                self.session = sid
                self.enc = protocol.Encoder(keys.host_to_driver, sid)
                self.rx = protocol.Receiver(keys.driver_to_host, sid, types=_STATES)
                self._stepping_sent, self._reset_sent = 0, False
                self.handshakes += 1
                return ack, t_rx
            if self._busy:
                time.sleep(HELLO_WAIT_S)    # another host holds the driver: ask again later

    def _no_answer(self, timeout_s: float) -> str:
        msg = f"no answer from the driver at {self.host}:{self.port} within {timeout_s} s"
        if self.pre_rejected["version"]:
            return msg + f" ({self.last_refusal})"
        if self._busy:
            return msg + ": the driver is busy in a live session with another host"
        if self.pre_rejected["mac"]:
            return msg + f": its answers were not authentic (the driver uses another key than {self.key_file})"
        return msg + f" (is it running, with the same key as {self.key_file or 'this host'}?)"

    def _pre_reject(self, kind: str, message: str) -> None:
        self.pre_rejected[kind] += 1
        self.last_refusal = message

    def reconnect(self, timeout: Optional[float] = None) -> None:
        """End the session (CLOSE, best effort) and run a new handshake: clears a latched fault.
        The new session starts disarmed. ``timeout`` [s]: default ``open_timeout_s`` for a
        driver that answers (it may answer BUSY until it noticed the CLOSE or the old session
        went silent), a short one for a lost driver. Raises DriverError."""
        if self.sock is None:
            raise DriverError("reconnect before open()")
        lost = self._lost()
        self._send_close()
        if timeout is None:
            timeout = max(1.0, self.driver_timeout_s) if lost else self.open_timeout_s
        t = timeout
        self._pending_since = None
        self._connect(t)

    def close(self) -> None:
        """Send DAMPING commands and CLOSE (best effort), then close the socket."""
        if self.sock is None:
            return
        try:
            st = self._state
            if self.enc is not None:
                for _ in range(2):    # two datagrams (each with its own sequence number)
                    self.sock.send(self.enc.command(time.time_ns(), self._tau, (protocol.M_DAMPING,) * 4, self._kd,
                                                    st.seq if st else 0, st.stamp_ns if st else 0))
        except (OSError, SessionExhausted):
            pass
        self._send_close()
        self.sock.close()
        self.sock = None
        self.enc = None

    def _send_close(self) -> None:
        if self.enc is not None:
            try:
                self.sock.send(self.enc.close(time.time_ns()))
            except (OSError, SessionExhausted):
                pass

    # ------------------------------------------------------------------ I/O
    def _raw_send(self, pkt: bytes) -> None:
        try:
            self.sock.send(pkt)
            self.tx_packets += 1
        except OSError:     # e.g. ECONNREFUSED from a previous datagram to a closed port
            pass

    def _send(self, pkt: bytes) -> None:
        self._raw_send(pkt)
        now = time.monotonic()
        self._last_tx = now
        if self._pending_since is None:
            self._pending_since = now

    def _recv_one(self, timeout: float) -> Optional[memoryview]:
        """One datagram within ``timeout`` s (0: only if one is queued), or None."""
        s = self.sock
        while True:
            s.settimeout(timeout if timeout > 0.0 else 0.0)
            try:
                n = s.recv_into(self._buf)
            except (socket.timeout, BlockingIOError):
                return None
            except ConnectionRefusedError:   # ICMP port unreachable: nobody at the driver's port
                if timeout <= 0.0:
                    return None
                continue
            return memoryview(self._buf)[:n]

    def _receive(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for a state datagram; then process all that are queued. True if
        a plausible state was accepted. An implausible one sets ``_bad_state`` and ends the wait."""
        got = False
        self._bad_state = False
        end = time.monotonic() + timeout
        rx = self.rx
        while True:
            data = self._recv_one(0.0 if got else end - time.monotonic())
            if data is None:
                return got
            p = rx.accept(data)
            if p is None:
                continue
            why = self._implausible(p)
            if why is not None:
                self.implausible += 1
                if self._fault is None:
                    self._fault = f"implausible state from the driver (dropped): {why}"
                self._bad_state = True
                return got
            self._state = p
            self._state_wall_ns = time.time_ns()
            self._last_rx = time.monotonic()
            self._pending_since = None
            self.driver_damping = bool(p.flags & protocol.F_DRIVER_DAMPING)
            self.driver_fault_code = p.fault_code if p.flags & protocol.F_FAULT else 0
            got = True

    def _implausible(self, p: protocol.StatePacket) -> Optional[str]:
        """Why state ``p`` is not plausible, or None (then its stamp is recorded)."""
        why = self.envelope.check(p.position, p.velocity, p.torque)
        if why is None and p.truth is not None:
            g = p.truth
            why = self.envelope.check_truth((*g.q, *g.dq, *g.torso_position, *g.grf_front, *g.grf_hind))
        if why is None:
            why = self.stamps.check(p.stamp_ns, p.step, bool(p.flags & protocol.F_RESET_ACK), time.monotonic_ns(),
                                    self._stepping_sent, self._reset_sent)
        if why is None:
            if p.flags & protocol.F_RESET_ACK or p.step < self.stamps.last_step:
                self._reset_sent = False
            self.stamps.commit(p.stamp_ns, p.step)
        return why

    def idle(self) -> None:
        """Drain the socket; send a keep-alive every ``keepalive_s`` so a paused bridge still
        notices driver loss: lockstep a STATE_REQUEST (the driver holds still anyway); real time a
        DAMPING command with ``idle_kd`` (a real-time driver keeps moving: a paused host asks it
        to damp, explicitly, rather than leaving it to the watchdog)."""
        if self.sock is None or self.enc is None:
            return
        self._receive(0.0)
        if time.monotonic() - self._last_tx >= self.keepalive_s:
            try:
                if self.lockstep or self._state is None:
                    self._send(self.enc.state_request(time.time_ns()))
                else:
                    st = self._state
                    self._send(self.enc.command(time.time_ns(), (0.0,) * 4, (protocol.M_DAMPING,) * 4,
                                                self.idle_kd, st.seq, st.stamp_ns))
            except SessionExhausted as exc:
                self._fault = self._fault or str(exc)

    # ------------------------------------------------------------------ Driver API
    def read_state(self, ground_truth: bool = False, out: Optional[RobotState] = None) -> RobotState:
        st = self._state
        if out is None:
            out = RobotState()
        out.stamp_ns = st.stamp_ns if self.simulated else self._state_wall_ns
        out.step = st.step
        out.q_t[:] = st.position
        out.dq_t[:] = st.velocity
        out.tau[:] = st.torque
        out.truth = None
        if ground_truth and st.truth is not None and self.simulated:
            out.truth = self.ground_truth()
        return out

    def ground_truth(self, out: Optional[SimTruth] = None) -> Optional[SimTruth]:
        """The simulation ground truth of the current state if the driver sent it (STATE_TRUTH
        from a simulated driver), else None."""
        st = self._state
        g = st.truth if (st is not None and self.simulated) else None
        if g is None:
            return None
        out = out if out is not None else SimTruth()
        out.q[:] = g.q
        out.dq[:] = g.dq
        out.torso_position[:] = g.torso_position
        out.grf_front[:] = g.grf_front
        out.grf_hind[:] = g.grf_hind
        out.contact_front = bool(g.contacts & protocol.C_FRONT)
        out.contact_hind = bool(g.contacts & protocol.C_HIND)
        out.body_contact = bool(g.contacts & protocol.C_BODY)
        return out

    def write_command(self, tau: Sequence[float], mode: int = MODE_TORQUE, kd: float = 0.0,
                      gains: Optional[JointGains] = None) -> None:
        """The next COMMAND: ``tau`` and, in torque mode, its ``gains`` about the state it was
        computed on, which the driver applies on each of its steps until the next command."""
        self._tau = tuple(tau)
        m = _MODE.get(mode, protocol.M_DAMPING)
        self._modes = (m, m, m, m)
        self._kd = float(kd)
        self._gains = gains if m == protocol.M_TORQUE else None

    def _send_command(self) -> None:
        st = self._state
        self._send(self.enc.command(time.time_ns(), self._tau, self._modes, self._kd, st.seq, st.stamp_ns,
                                    self._gains))
        self._stepping_sent += 1

    def step(self, timeout: Optional[float] = None) -> bool:
        """Send a COMMAND answering the latest state. Lockstep: wait for the state that follows,
        resending the command every ``resend_s`` (the driver answers a command for an older state
        by resending its latest one); real time: wait for the next streamed state. False if
        nothing plausible arrived within ``timeout`` (default ``driver_timeout_s``), or at once
        when an implausible state arrived (see :meth:`faults`)."""
        if self.sock is None or self._state is None or self.enc is None:
            return False
        timeout = self.driver_timeout_s if timeout is None else timeout
        answered = self._state.stamp_ns
        try:
            self._send_command()
            deadline = self._last_tx + timeout
            while True:
                now = time.monotonic()
                if now >= deadline:
                    # one last look at the socket: if this process itself was descheduled past the
                    # deadline, the driver's answer is already waiting (not a lost driver)
                    return self._receive(0.0) and (not self.lockstep or self._state.stamp_ns != answered)
                wait = min(self.resend_s, deadline - now) if self.lockstep else deadline - now
                if self._receive(wait):
                    if not self.lockstep or self._state.stamp_ns != answered:
                        return True
                    continue    # a resent copy of the state we answered: the command is (still) in flight
                if self._bad_state:
                    return False
                if self.lockstep:
                    self.resends += 1
                    self._send_command()
        except SessionExhausted as exc:
            self._fault = self._fault or str(exc)
            return False

    def _lost(self) -> bool:
        p = self._pending_since
        return p is not None and time.monotonic() - p >= self.driver_timeout_s

    def faults(self) -> list[str]:
        """``driver lost`` when a datagram was sent (command, keep-alive) and no valid state came
        back for ``driver_timeout_s``; a latched implausible state; the driver's watchdog
        tripped (or the driver otherwise disarmed) after this host armed it; other
        driver-reported fault codes."""
        out = []
        if self.sock is None or self.enc is None:
            return ["driver closed"]
        # drain first: datagrams that arrived while this process was not scheduled are not a loss
        # (in lockstep only copies of the current state can be queued here: harmless)
        self._receive(0.0)
        now = time.monotonic()
        pending = self._pending_since
        if pending is not None and now - pending >= self.driver_timeout_s:
            out.append(f"driver lost: no answer from {self.host}:{self.port} for {now - pending:.3f} s, last "
                       f"packet {now - self._last_rx:.3f} s ago (driver_timeout_s {self.driver_timeout_s})")
        if self._fault:
            out.append(self._fault)
        st = self._state
        code = self.driver_fault_code
        if self.armed and st is not None and not st.flags & protocol.F_ARMED:
            why = ("its watchdog tripped (no command in time)" if code == protocol.FAULT_WATCHDOG
                   else f"fault code {code}")
            out.append(f"driver disarmed: {why}; it damps until re-armed (reset)")
        elif code and code not in (protocol.FAULT_WATCHDOG, protocol.FAULT_NOT_ARMED):
            out.append(f"driver fault code {code}")
        return out

    def arm(self) -> None:
        """Ask the driver to apply torque commands (after the handshake, a reset or a tripped
        watchdog — an explicit act: the driver never re-arms by itself). A lost driver or a
        latched fault first gets a new session. Sends ARM until a state flagged ARMED arrives.
        Raises DriverError."""
        if self.sock is None:
            raise DriverError("arm before open()")
        if self._fault is not None or self._lost():
            self.reconnect()
        deadline = time.monotonic() + max(1.0, self.driver_timeout_s)
        while time.monotonic() < deadline:
            self._send(self.enc.arm(time.time_ns()))
            t_end = time.monotonic() + REQUEST_WAIT_S
            while time.monotonic() < t_end:
                if self._receive(t_end - time.monotonic()) and self._state.flags & protocol.F_ARMED:
                    self.armed = True
                    return
        raise DriverError("the driver did not confirm ARM")

    def reset(self, q: Optional[Sequence[float]] = None, posture: Optional[str] = None,
              dq: Optional[Sequence[float]] = None) -> RobotState:
        """Reset a simulated driver to ``q`` / ``posture`` at rest (a real driver refuses). A lost
        driver or a latched fault first gets a new session. Raises DriverError."""
        if self.sock is None:
            raise DriverError("reset before open()")
        if dq is not None and any(abs(float(x)) > 0.0 for x in dq):
            raise DriverError("the udp driver resets at rest only")
        qc = self._reset_q(q, posture or "crouch")
        if self._fault is not None or self._lost():
            self.reconnect()
        deadline = time.monotonic() + max(1.0, self.driver_timeout_s)
        while time.monotonic() < deadline:
            self._send(self.enc.reset(time.time_ns(), [float(x) for x in qc]))
            self._stepping_sent += 1
            self._reset_sent = True
            t_end = time.monotonic() + REQUEST_WAIT_S
            while time.monotonic() < t_end:
                if self._receive(t_end - time.monotonic()) and self._state.flags & protocol.F_RESET_ACK:
                    st = self._state
                    if st.flags & protocol.F_FAULT and st.fault_code == protocol.FAULT_RESET_REJECTED:
                        raise DriverError("the driver rejected the reset")
                    return self.read_state()
                if self._bad_state:
                    raise DriverError(f"reset: {self._fault}")
        raise DriverError("no reset acknowledgement from the driver")

    def stats(self) -> dict:
        """Datagram counters: accepted, rejected by reason (this session and before it), sent,
        resends, handshakes, implausible states."""
        rej = dict(self.pre_rejected)
        if self.rx is not None:
            for k, v in self.rx.rejected.items():
                rej[k] += v
        return {"rx_accepted": self.rx.accepted if self.rx else 0, "rx_rejected": rej,
                "tx_packets": self.tx_packets, "resends": self.resends, "handshakes": self.handshakes,
                "implausible_states": self.implausible, "session": self.session}
