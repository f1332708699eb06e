"""The UDP driver: the host side of the wire protocol (:mod:`hw_bridge.protocol`, docs/wire_protocol.md).

:class:`UdpDriver` is a :class:`~bezier_leap.sim.driver.Driver` that talks to a motor driver — a
real one, or ``bezier_leap_driver_sim`` (MuJoCo behind the same protocol) — over one UDP socket
``connect()``-ed to the driver's address. How it steps, detects driver loss and resends:
``docs/bridge.md``.
"""
from __future__ import annotations

import socket
import time
from typing import Optional, Sequence

from bezier_leap.command import MODE_DAMPING, MODE_TORQUE
from bezier_leap.sim.driver import Driver, DriverError, RobotState, SimTruth

from . import protocol

__all__ = ["UdpDriver"]

_MODE = {MODE_TORQUE: protocol.M_TORQUE, MODE_DAMPING: protocol.M_DAMPING}


class UdpDriver(Driver):
    """The host side of the wire protocol (see the module docstring and ``docs/bridge.md``).

    ``host``/``port``: the driver's address; ``local_port``: 0 = any; ``lockstep``: the mode the
    driver must run in; ``driver_timeout_s``: no answer for this long = driver lost;
    ``resend_s``: lockstep resend period of an unanswered command; ``keepalive_s``: period of the
    STATE_REQUEST keep-alives while idle; ``open_timeout_s``: give up :meth:`open` after this
    long; ``timestep``: the nominal step [s]; ``model``: PlanarModel for posture resets.
    """

    name = "udp"

    def __init__(self, host: str = "127.0.0.1", port: int = 47100, local_port: int = 0,
                 lockstep: bool = True, driver_timeout_s: float = 0.1, resend_s: float = 0.005,
                 keepalive_s: float = 0.02, open_timeout_s: float = 5.0, timestep: float = 0.00025,
                 model=None):
        self.host, self.port, self.local_port = host, int(port), int(local_port)
        self.lockstep = bool(lockstep)
        self.driver_timeout_s = float(driver_timeout_s)
        self.resend_s = float(resend_s)
        self.keepalive_s = float(keepalive_s)
        self.open_timeout_s = float(open_timeout_s)
        self.timestep = float(timestep)
        self.self_paced = not self.lockstep
        self.simulated = True
        self._model = model
        self.sock: Optional[socket.socket] = None
        self.enc = protocol.Encoder()
        self.rx = protocol.Receiver()
        self._buf = bytearray(protocol.MAX_PACKET + 64)
        self._state: Optional[protocol.StatePacket] = None
        self._state_wall_ns = 0
        self._last_rx = 0.0
        self._last_tx = 0.0
        self._pending_since: Optional[float] = None   # first datagram sent since the last state received
        self._tau = (0.0, 0.0, 0.0, 0.0)
        self._modes = (protocol.M_DAMPING,) * 4
        self._kd = 0.0
        self.resends = 0
        self.tx_packets = 0
        self.driver_damping = False
        self.driver_fault_code = 0

    # ------------------------------------------------------------------ lifecycle
    def open(self) -> None:
        """Send STATE_REQUEST until the driver answers (``open_timeout_s``); check its LOCKSTEP
        flag against ``lockstep``; ``simulated`` follows its SIMULATED flag (simulated: stamps are
        the driver's sim time; real: local wall time at reception)."""
        if self.sock is not None:
            return
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        local = "127.0.0.1" if self.host.startswith("127.") or self.host == "localhost" else "0.0.0.0"
        s.bind((local, self.local_port))
        s.connect((self.host, self.port))
        self.sock = s
        deadline = time.monotonic() + self.open_timeout_s
        while self._state is None:
            if time.monotonic() > deadline:
                self.close()
                raise DriverError(f"no answer from the driver at {self.host}:{self.port} "
                                  f"within {self.open_timeout_s} s")
            self._send(self.enc.state_request(time.time_ns()))
            self._receive(0.05)
        st = self._state
        if bool(st.flags & protocol.F_LOCKSTEP) != self.lockstep:
            want = "lockstep" if self.lockstep else "realtime"
            got = "lockstep" if st.flags & protocol.F_LOCKSTEP else "realtime"
            self.close()
            raise DriverError(f"the driver runs in {got} mode, the bridge expects {want}")
        self.simulated = bool(st.flags & protocol.F_SIMULATED)

    def close(self) -> None:
        """Send a DAMPING command (best effort), then close the socket."""
        if self.sock is None:
            return
        try:
            st = self._state
            for _ in range(2):    # two datagrams (each with its own sequence number)
                self.sock.send(self.enc.command(time.time_ns(), self._tau, (protocol.M_DAMPING,) * 4, self._kd,
                                                st.seq if st else 0, st.stamp_ns if st else 0))
        except OSError:
            pass
        self.sock.close()
        self.sock = None

    # ------------------------------------------------------------------ I/O
    def _send(self, pkt: bytes) -> None:
        try:
            self.sock.send(pkt)
            self.tx_packets += 1
        except OSError:     # e.g. ECONNREFUSED from a previous datagram to a closed port
            pass
        now = time.monotonic()
        self._last_tx = now
        if self._pending_since is None:
            self._pending_since = now

    def _receive(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for a state datagram; then process all that are queued. True if
        a state packet was accepted."""
        s = self.sock
        got = False
        end = time.monotonic() + timeout
        while True:
            rem = 0.0 if got else end - time.monotonic()
            s.settimeout(rem if rem > 0.0 else 0.0)
            try:
                n = s.recv_into(self._buf)
            except (socket.timeout, BlockingIOError):
                return got
            except ConnectionRefusedError:   # ICMP port unreachable: nobody at the driver's port
                if got or rem <= 0.0:
                    return got
                continue
            p = self.rx.accept(memoryview(self._buf)[:n])
            if p is None or (p.type != protocol.T_STATE and p.type != protocol.T_STATE_TRUTH):
                continue
            self._state = p
            self._state_wall_ns = time.time_ns()
            self._last_rx = time.monotonic()
            self._pending_since = None
            self.driver_damping = bool(p.flags & protocol.F_DRIVER_DAMPING)
            self.driver_fault_code = p.fault_code if p.flags & protocol.F_FAULT else 0
            got = True

    def idle(self) -> None:
        """Drain the socket; send a STATE_REQUEST keep-alive every ``keepalive_s`` so a paused
        bridge still notices driver loss."""
        if self.sock is None:
            return
        self._receive(0.0)
        if time.monotonic() - self._last_tx >= self.keepalive_s:
            self._send(self.enc.state_request(time.time_ns()))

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

    def write_command(self, tau: Sequence[float], mode: int = MODE_TORQUE, kd: float = 0.0) -> None:
        self._tau = tuple(tau)
        m = _MODE.get(mode, protocol.M_DAMPING)
        self._modes = (m, m, m, m)
        self._kd = float(kd)

    def _command_packet(self) -> bytes:
        st = self._state
        return self.enc.command(time.time_ns(), self._tau, self._modes, self._kd, st.seq, st.stamp_ns)

    def step(self, timeout: Optional[float] = None) -> bool:
        """Send a COMMAND answering the latest state. Lockstep: wait for the state that follows,
        resending the command every ``resend_s`` (the driver answers a command for an older state
        by resending its latest one); real time: wait for the next streamed state. False if
        nothing arrived within ``timeout`` (default ``driver_timeout_s``)."""
        if self.sock is None or self._state is None:
            return False
        timeout = self.driver_timeout_s if timeout is None else timeout
        answered = self._state.stamp_ns
        self._send(self._command_packet())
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
            if self.lockstep:
                self.resends += 1
                self._send(self._command_packet())

    def faults(self) -> list[str]:
        """``driver lost`` when a datagram was sent (command, keep-alive) and no valid state came
        back for ``driver_timeout_s``; driver-reported faults (FAULT flag) except the watchdog
        code, which is reported in ``driver_damping``."""
        out = []
        if self.sock is None:
            return ["driver closed"]
        # drain first: datagrams that arrived while this process was not scheduled are not a loss
        # (in lockstep only copies of the current state can be queued here: harmless)
        self._receive(0.0)
        now = time.monotonic()
        pending = self._pending_since
        if pending is not None and now - pending >= self.driver_timeout_s:
            out.append(f"driver lost: no answer from {self.host}:{self.port} for {now - pending:.3f} s, last "
                       f"packet {now - self._last_rx:.3f} s ago (driver_timeout_s {self.driver_timeout_s})")
        if self.driver_fault_code and self.driver_fault_code != protocol.FAULT_WATCHDOG:
            out.append(f"driver fault code {self.driver_fault_code}")
        return out

    def reset(self, q: Optional[Sequence[float]] = None, posture: Optional[str] = None,
              dq: Optional[Sequence[float]] = None) -> RobotState:
        if self.sock is None:
            raise DriverError("reset before open()")
        if dq is not None and any(abs(float(x)) > 0.0 for x in dq):
            raise DriverError("the udp driver resets at rest only")
        qc = self._reset_q(q, posture or "crouch")
        pkt = self.enc.reset(time.time_ns(), [float(x) for x in qc])
        deadline = time.monotonic() + max(1.0, self.driver_timeout_s)
        while time.monotonic() < deadline:
            self._send(pkt)
            t_end = time.monotonic() + 0.05
            while time.monotonic() < t_end:
                if self._receive(t_end - time.monotonic()) and self._state.flags & protocol.F_RESET_ACK:
                    st = self._state
                    if st.flags & protocol.F_FAULT and st.fault_code == protocol.FAULT_RESET_REJECTED:
                        raise DriverError("the driver rejected the reset")
                    return self.read_state()
            pkt = self.enc.reset(time.time_ns(), [float(x) for x in qc])
        raise DriverError("no reset acknowledgement from the driver")

    def stats(self) -> dict:
        """Datagram counters: accepted, rejected by reason, session changes, sent, resends."""
        return {"rx_accepted": self.rx.accepted, "rx_rejected": dict(self.rx.rejected),
                "session_changes": self.rx.session_changes, "tx_packets": self.tx_packets,
                "resends": self.resends}
