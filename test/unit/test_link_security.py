"""The driver-link findings of the safety review (docs/safety.md, "Driver link"): each attack
reproduced against wire protocol v3 over real loopback sockets, and shown refused — a clear
reason counted (and logged where an operator needs it), no crash, the genuine traffic unaffected
(nothing lost: the motion stays bit-identical to the in-process MuJoCo driver), the robot damped
where motion is at stake.

The attacker here can send any datagram to the driver and the host (also from the host's address,
through :class:`helpers.link.Relay`), and sees every datagram on the link; it has no key."""
from __future__ import annotations

import math
import os
import socket
import struct
import sys
import threading
import time

import numpy as np
import pytest

from conftest import ROOT

if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bezier_leap.command import ActuatorCommand  # noqa: E402
from bezier_leap.sim.driver import DriverError  # noqa: E402
from bezier_leap.sim.mujoco_driver import MujocoDriver, static_torques  # noqa: E402
from helpers.link import (Relay, header, key_file, of_type, sim_process, sim_thread, v1_command,  # noqa: E402
                          v1_datagram)
from hw_bridge import protocol  # noqa: E402
from hw_bridge.driver_sim import DriverSim  # noqa: E402
from hw_bridge.link_key import load_key  # noqa: E402
from hw_bridge.loop import BridgeLoop  # noqa: E402
from hw_bridge.params import validate_bridge_config  # noqa: E402
from hw_bridge.state_check import StampCheck  # noqa: E402
from hw_bridge.udp_driver import UdpDriver  # noqa: E402

DT_NS = 250_000


@pytest.fixture
def key(tmp_path):
    return key_file(tmp_path)


def _sim(key, **kw):
    kw.setdefault("log", lambda m: None)
    return DriverSim(port=0, key_file=key, **kw)


def _host(port, key, **kw):
    kw.setdefault("driver_timeout_s", 1.0)
    if kw.get("lockstep", True):
        # no resends: every genuine datagram then has exactly one answer, so counts are exact
        kw.setdefault("resend_s", 2.0 * kw["driver_timeout_s"])
    u = UdpDriver(port=port, key_file=key, **kw)
    u.open()
    u.reset(posture="crouch")
    u.arm()
    return u


def _hold():
    m = MujocoDriver()
    m.open()
    return m, static_torques(m.model, m.model.posture_state("crouch")).tolist()


def _step(udp, tau, n=1):
    for _ in range(n):
        udp.write_command(tau)
        assert udp.step(), udp.faults()


# ----------------------------------------------------------------------------- forged commands

def test_forged_commands_are_refused_and_the_motion_is_unchanged(key):
    """Finding: a forged COMMAND with +10 N m on every joint from a never-seen session was
    accepted (keyless CRC32). Now: the version 1 forgery is refused as version 1 (and the
    operator told so), a v3 forgery without the key fails its MAC or names an unknown session;
    the simulation stays bit-identical to the in-process MuJoCo driver run with the genuine
    commands alone."""
    logs = []
    sim = _sim(key, log=logs.append)
    with sim_thread(sim):
        udp = _host(sim.port, key)
        direct, tau = _hold()
        direct.reset(posture="crouch")
        attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for k in range(200):
            if k % 20 == 0:       # forgeries that answer the current state (they would step it)
                st = udp._state
                forged = (v1_command(protocol.new_session(), 1, st.stamp_ns),
                          v1_command(udp.session, 0x7FFFFFFF, st.stamp_ns),
                          protocol.Encoder(os.urandom(32), protocol.new_session()).command(
                              0, [10.0] * 4, state_seq=st.seq, state_stamp_ns=st.stamp_ns),
                          protocol.Encoder(os.urandom(32), udp.session).command(
                              0, [10.0] * 4, state_seq=st.seq, state_stamp_ns=st.stamp_ns))
                for f in forged:
                    attacker.sendto(f, ("127.0.0.1", sim.port))
            udp.write_command(tau)
            direct.write_command(tau)
            assert udp.step()
            direct.step()
            np.testing.assert_array_equal(udp.read_state().tau, direct.read_state().tau)
        attacker.close()
        a, b = udp.read_state(), direct.read_state()
        np.testing.assert_array_equal(a.q_t, b.q_t)
        np.testing.assert_array_equal(a.dq_t, b.dq_t)
        assert a.step == b.step == 200 and sim.steps == 200
        rej = sim.link.rejected
        assert rej["version"] == 20 and rej["session"] == 10 and rej["mac"] == 10, rej
        assert udp.faults() == []
        udp.close()
    said = [m for m in logs if "version 1" in m]
    assert said and "unauthenticated" in said[0] and "version 3" in said[0]


# ----------------------------------------------------------------------------- replays

def test_replayed_commands_are_refused_also_after_a_new_session_id(key):
    """Finding: a datagram with a new session id reset the replay window, and 10 of 10 replays of
    old commands were accepted again. Now: replays are refused by the window; a datagram with an
    unknown session id is refused and resets nothing (the replays stay refused); after a genuine
    new session (handshake) the old session's datagrams are refused as unknown."""
    sim = _sim(key)
    with sim_thread(sim):
        relay = Relay(sim.port)
        try:
            udp = _host(relay.port, key)
            _, tau = _hold()
            _step(udp, tau, 50)
            captured = of_type(relay.from_host, protocol.T_COMMAND)[-10:]
            acc, sent, steps = sim.link.accepted, sim.sent, sim.steps
            for d in captured:
                relay.inject(d)                      # from the host's own address
            unknown = protocol.Encoder(os.urandom(32), protocol.new_session())
            relay.inject(unknown.command(0, [10.0] * 4, state_seq=1))   # the v1 window reset
            relay.inject(unknown.state_request())
            for d in captured:
                relay.inject(d)
            _step(udp, tau)                          # queued after the injections: they are all processed
            rej = sim.link.rejected
            assert rej["sequence"] == 20 and rej["session"] == 2, rej
            assert sim.link.accepted == acc + 1 and sim.steps == steps + 1
            assert sim.sent == sent + 1, "no state was sent in answer to a replay"
            # a genuine new session: the old one's datagrams are unknown now
            old = of_type(relay.from_host, protocol.T_COMMAND)[-5:]
            udp.reconnect()
            udp.arm()
            for d in old:
                relay.inject(d)
            steps = sim.steps
            _step(udp, tau, 10)
            assert sim.link.rejected["session"] == 2 + 5 and sim.steps == steps + 10
            assert udp.faults() == []
            udp.close()
        finally:
            relay.close()


def test_replayed_handshake_changes_nothing(key):
    """A recorded HELLO replayed (while the session is live) is answered BUSY with a fresh driver
    nonce — the session, its keys and its peer stay; a recorded HELLO_ACK replayed to the host is
    not part of its session and is refused."""
    sim = _sim(key, watchdog_s=30.0)
    with sim_thread(sim):
        relay = Relay(sim.port)
        try:
            udp = _host(relay.port, key)
            _, tau = _hold()
            _step(udp, tau, 5)
            active = sim.link.active
            hello = of_type(relay.from_host, protocol.T_HELLO)[0]
            acks = len(of_type(relay.from_driver, protocol.T_HELLO_ACK))
            relay.inject(hello)
            attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            attacker.sendto(hello, ("127.0.0.1", sim.port))
            _step(udp, tau, 5)
            assert sim.link.active is active and sim.link.handshakes == 1
            assert sim.link.rejected["session"] == 2, "the HELLO's session id is in use"
            assert len(of_type(relay.from_driver, protocol.T_HELLO_ACK)) == acks
            # an old HELLO_ACK to the host: refused by its session receiver
            ack = of_type(relay.from_driver, protocol.T_HELLO_ACK)[0]
            relay.to_host.sendto(ack, relay.host_addr)
            _step(udp, tau)
            assert udp.rx.rejected["type"] == 1 and udp.faults() == []
            attacker.close()
            udp.close()
        finally:
            relay.close()


# ----------------------------------------------------------------------------- far-ahead sequence numbers

def test_spoofed_far_ahead_sequence_number_does_not_lock_out_the_host(key):
    """Finding: one spoofed datagram with the host's session id and a sequence number 2^31 − 1
    ahead locked the real host out (1000 of 1000 genuine commands rejected afterwards). Now: the
    MAC covers the sequence number, so the spoof fails its MAC before the window is looked at;
    the next 1000 genuine commands are all accepted and step the simulation."""
    sim = _sim(key)
    with sim_thread(sim):
        relay = Relay(sim.port)
        try:
            udp = _host(relay.port, key)
            _, tau = _hold()
            _step(udp, tau, 10)
            genuine = bytearray(of_type(relay.from_host, protocol.T_COMMAND)[-1])
            seq = header(bytes(genuine))[5]
            spoof = bytearray(genuine)
            struct.pack_into("<I", spoof, 12, (seq + 2 ** 31 - 1) & 0xFFFFFFFF)
            relay.inject(bytes(spoof))
            highest = sim.link.active.window.highest
            acc, steps = sim.link.accepted, sim.steps
            _step(udp, tau, 1000)
            assert sim.link.rejected["mac"] == 1 and sim.link.rejected_total == 1
            assert sim.link.accepted == acc + 1000 and sim.steps == steps + 1000
            assert sim.link.active.window.highest < highest + 2000, "the spoof did not move the window"
            assert udp.faults() == []
            udp.close()
        finally:
            relay.close()
    # and a key holder's own datagram far ahead is not taken blindly either: refused, nothing moves
    k = load_key(key)
    enc = protocol.Encoder(k, 9)
    rx = protocol.Receiver(k, 9, types=protocol.HOST_TYPES)
    assert rx.accept(enc.state_request()) is not None
    enc.seq = protocol.MAX_AHEAD + 5
    assert rx.accept(enc.state_request()) is None and rx.rejected["ahead"] == 1
    enc.seq = 1
    assert rx.accept(enc.state_request()) is not None and rx.window.highest == 2


# ----------------------------------------------------------------------------- session id 0

def test_session_id_zero_is_never_accepted(key):
    """Finding: session id 0 was accepted. Now: a HELLO proposing 0 is refused even with a valid
    MAC (no answer), a datagram of session 0 is refused, and no encoder makes one."""
    psk = load_key(key)
    sim = _sim(key)
    with sim_thread(sim):
        attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        hello0 = bytearray(protocol.Encoder(protocol.hello_key(psk), 1).hello(0, os.urandom(16)))
        struct.pack_into("<I", hello0, 8, 0)
        hello0 = _remac(hello0, protocol.hello_key(psk))
        data0 = bytearray(protocol.Encoder(psk, 1).state_request())
        struct.pack_into("<I", data0, 8, 0)
        data0 = _remac(data0, psk)
        for d in (hello0, data0, v1_command(0, 1)):
            attacker.sendto(d, ("127.0.0.1", sim.port))
        udp = _host(sim.port, key)          # after the attacker's datagrams: they were processed first
        assert sim.link.hello_answers == udp.hellos_sent, "only the genuine HELLO(s) were answered"
        assert sim.link.rejected["session"] == 2 and sim.link.rejected["version"] == 1
        assert sim.link.active.id == udp.session != 0
        udp.close()
        attacker.close()
    with pytest.raises(ValueError):
        protocol.Encoder(psk, 0)


def _remac(b: bytearray, key: bytes) -> bytes:
    end = len(b) - protocol.MAC_SIZE
    b[end:] = protocol.Mac(key).tag(bytes(b[:end]))
    return bytes(b)


# ----------------------------------------------------------------------------- pinning

def test_driver_is_pinned_to_the_host_that_completed_the_handshake(key):
    """Finding: the simulator answered whoever sent last. Now: a genuine datagram of the session
    (stolen in flight) sent from another address is refused and answered nowhere; states go
    only to the pinned host; a second key holder is told BUSY while the session is live and gets
    the driver once the first host closes its session."""
    sim = _sim(key, watchdog_s=30.0)
    with sim_thread(sim):
        udp = _host(sim.port, key)
        _, tau = _hold()
        _step(udp, tau, 5)
        attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        attacker.bind(("127.0.0.1", 0))
        attacker.setblocking(False)
        stolen = (udp.enc.state_request(), udp.enc.command(0, [10.0] * 4, state_seq=udp._state.seq,
                                                          state_stamp_ns=udp._state.stamp_ns))
        for d in stolen:
            attacker.sendto(d, ("127.0.0.1", sim.port))
        steps = sim.steps
        _step(udp, tau, 5)
        assert sim.link.rejected["peer"] == 2 and sim.steps == steps + 5
        with pytest.raises(BlockingIOError):
            attacker.recv(2048)              # nothing was ever sent to the attacker
        other = UdpDriver(port=sim.port, key_file=key, open_timeout_s=0.4)
        with pytest.raises(DriverError, match="busy"):
            other.open()
        _step(udp, tau, 5)                   # the first host is undisturbed
        assert sim.link.handshakes == 1
        udp.close()                          # CLOSE: the driver is free (and damps)
        other.open_timeout_s = 5.0
        other.open()
        other.arm()
        _step(other, tau, 5)
        assert sim.link.handshakes == 2 and sim.link.peer[1] == other.sock.getsockname()[1]
        other.close()
        attacker.close()


# ----------------------------------------------------------------------------- latching watchdog

def test_realtime_watchdog_latches_until_the_host_rearms(key, tmp_path):
    """Finding: the watchdog cleared on any valid command. Now (a real-time driver simulator in
    its own process): after the host goes silent the watchdog trips, and 200 further torque
    commands are all answered with the driver's own damping (−kd dq, flag DRIVER_DAMPING, fault
    WATCHDOG, reported as a fault by the host) until the host sends ARM. A paused host (its
    keep-alives are damping commands) keeps the session armed."""
    with sim_process(key, tmp_path / "sim.log", "--mode", "realtime", "--watchdog-s", "0.3",
                     "--kd-damping", "0.5") as (port, proc):
        udp = _host(port, key, lockstep=False, driver_timeout_s=0.5)
        _, tau = _hold()
        _step(udp, tau, 400)
        st = udp._state
        assert st.flags & protocol.F_ARMED and st.torque == tuple(tau), "armed: the command is applied"
        end = time.monotonic() + 1.0         # a paused host: damping keep-alives (feed the watchdog)
        while time.monotonic() < end:
            udp.idle()
            time.sleep(0.005)
        udp._receive(0.0)
        st = udp._state
        assert st.flags & protocol.F_ARMED and udp.faults() == [], "a paused host does not trip it"
        assert st.torque != tuple(tau), "... and the driver damps meanwhile"
        _step(udp, tau, 400)
        assert udp._state.torque == tuple(tau)
        time.sleep(1.0)                      # the host goes silent for > the watchdog
        udp._receive(0.0)                    # what queued up while it was silent (partly still armed)
        for _ in range(200):
            udp.write_command(tau)
            assert udp.step()
            st = udp._state
            assert not st.flags & protocol.F_ARMED and st.flags & protocol.F_DRIVER_DAMPING
            assert st.fault_code == protocol.FAULT_WATCHDOG
            assert st.torque != tuple(tau)
        assert any("watchdog tripped" in f for f in udp.faults())
        udp.arm()
        _step(udp, tau, 400)
        assert udp._state.flags & protocol.F_ARMED and udp._state.torque == tuple(tau)
        assert udp.faults() == []
        udp.close()
    log = (tmp_path / "sim.log").read_text()
    assert "watchdog tripped" in log and "armed by the host (after a watchdog trip)" in log


def test_lockstep_watchdog_latches_until_the_host_rearms(key):
    """The same in lockstep: a host silent for longer than the watchdog finds the driver damping
    (the torques of the following steps are −kd dq, bit for bit) until it re-arms."""
    sim = _sim(key, watchdog_s=0.2, kd_damping=0.5)
    with sim_thread(sim):
        udp = _host(sim.port, key)
        _, tau = _hold()
        _step(udp, tau, 20)
        time.sleep(0.6)
        for _ in range(50):
            dq = np.array(udp._state.velocity[3:])
            udp.write_command(tau)
            assert udp.step()
            expect = np.clip(-0.5 * dq, -10.0, 10.0)
            np.testing.assert_array_equal(udp.read_state().tau, expect)
        assert sim.tripped and any("watchdog" in f for f in udp.faults())
        udp.arm()
        _step(udp, tau, 5)
        assert udp._state.torque == tuple(tau) and udp.faults() == []
        udp.close()


# ----------------------------------------------------------------------------- implausible states

class FaultySim(DriverSim):
    """The simulator playing a faulty driver: from step ``at`` on, ``spoil`` alters the state it
    reports (the MAC is genuine: the driver itself is wrong). Records the modes of the commands
    it receives."""

    at = 10 ** 9
    spoil = None

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.modes_seen: list = []

    def state_values(self):
        v = list(super().state_values())
        if self.spoil is not None and self.drv.steps >= self.at:
            v[2], v[3], v[4] = list(v[2]), list(v[3]), list(v[4])
            self.spoil(v)
        return tuple(v)

    def handle(self, p):
        if p.type == protocol.T_COMMAND:
            self.modes_seen.append((self.drv.steps, p.modes))
        super().handle(p)


def _nan_position(v):
    v[2][3] = math.nan


def _huge_velocity(v):
    v[3][:] = [1e308] * 7


def _future_stamp(v):
    v[0] += 31 * 365 * 86400 * 10 ** 9


def _stamp_back(v):
    v[0] -= 10 * DT_NS


def _knee_outside(v):
    v[2][4] = 1.0


def _torque(v):
    v[4][0] = 1e3


def _truth_nan(v):
    if v[5] is not None:
        g = v[5]
        v[5] = protocol.Truth((math.nan,) * 7, g.dq, g.torso_position, g.grf_front, g.grf_hind, g.contacts)
    else:
        v[2][3] = math.nan


SPOILS = {"nan_position": (_nan_position, "position q_F1 = nan"),
          "1e308_velocity": (_huge_velocity, "velocity root_x = 1e+308"),
          "stamp_31_years_ahead": (_future_stamp, "simulation time advanced"),
          "stamp_back": (_stamp_back, "stamp went back"),
          "knee_outside_range": (_knee_outside, "position q_F2 = 1.0"),
          "torque": (_torque, "torque q_F1 = 1000.0"),
          "truth_nan": (_truth_nan, "nan")}


@pytest.mark.parametrize("case", sorted(SPOILS))
def test_implausible_states_are_dropped_and_a_driver_fault(key, case):
    """Finding: a STATE with NaN positions, 1e308 velocities and a stamp 31 years ahead was
    accepted and published verbatim. Now the host checks every state before using it: the state
    is dropped, step() fails at once, faults() names the violation, the last plausible state is
    what read_state() still returns; a reset (a new session) clears it."""
    spoil, why = SPOILS[case]
    sim = FaultySim(port=0, key_file=key, log=lambda m: None, ground_truth_every=1)
    with sim_thread(sim):
        udp = _host(sim.port, key)
        _, tau = _hold()
        _step(udp, tau, 20)
        before = udp.read_state()
        sim.at, sim.spoil = sim.drv.steps + 1, spoil
        udp.write_command(tau)
        assert udp.step() is False
        f = udp.faults()
        assert any("implausible state" in x and why in x for x in f), f
        after = udp.read_state()
        assert after.stamp_ns == before.stamp_ns and np.array_equal(after.q_t, before.q_t)
        assert udp.stats()["implausible_states"] >= 1
        sim.spoil = None
        udp.reset(posture="crouch")
        udp.arm()
        _step(udp, tau, 5)
        assert udp.faults() == [] and udp.handshakes == 2
        udp.close()


def test_stamp_rules_of_a_real_driver():
    """A real driver's clock (any epoch) must advance like the host's: 31 years ahead, a frozen or
    a backwards clock are refused; a small offset and drift are fine."""
    s = 10 ** 9
    c = StampCheck(simulated=False, lockstep=False, timestep_ns=DT_NS, tolerance_ns=s // 2,
                   anchor_driver_ns=123 * s, anchor_host_ns=7 * s)
    assert c.check(123 * s + 10 * s + s // 10, 0, False, 17 * s, 0, False) is None
    c.commit(133 * s, 0)
    assert "ahead" in c.check(123 * s + 31 * 365 * 86400 * s, 0, False, 18 * s, 0, False)
    assert "behind" in c.check(133 * s, 0, False, 20 * s, 0, False), "a frozen clock"
    assert "went back" in c.check(132 * s, 0, False, 17 * s, 0, False)


class ScriptedBridge(BridgeLoop):
    """The ROS-free bridge loop with a built-in hold controller answering every state, and
    recorders for what it publishes. Stops when ``done()`` is true (or after ``limit_s``)."""

    def __init__(self, p, tau, done, limit_s=60.0):
        self.published, self.statuses = [], []
        self._tau, self._done = tau, done
        self._end = time.monotonic() + limit_s
        super().__init__(p)

    def wait(self, timeout_s):
        if self.answer is None and not self.guard.fault:
            self.on_command(ActuatorCommand(effort=self._tau, stamp_ns=self.state.stamp_ns))
        if self._done(self) or time.monotonic() > self._end:
            self.stop_event.set()

    def publish_state(self):
        self.published.append(self.state.copy())

    def publish_status(self, now):
        self.statuses.append((self.guard.state, self.guard.reason))

    def log_error(self, msg):
        self.statuses.append(("log", msg))


def test_bridge_reports_an_implausible_state_as_a_driver_fault_and_damps(key):
    """At the bridge: the NaN / 1e308 / 31-years state of the finding is never published; the
    bridge enters its fault state with the reason in its status and commands damping."""
    sim = FaultySim(port=0, key_file=key, log=lambda m: None)
    sim.at = 200

    def spoil(v):
        _nan_position(v)
        _huge_velocity(v)
        _future_stamp(v)

    sim.spoil = spoil
    with sim_thread(sim):
        p = validate_bridge_config({"driver": "udp", "udp_port": sim.port, "udp_key_file": key,
                                    "driver_timeout_s": 0.5})
        _, tau = _hold()

        def done(b):
            return sum(1 for s, m in sim.modes_seen if s >= sim.at and m == (protocol.M_DAMPING,) * 4) >= 5

        bridge = ScriptedBridge(p, tau, done)
        bridge.run()
        bridge.shutdown()
    assert done(bridge), "the bridge commands damping after the fault"
    assert bridge.guard.fault and "implausible state" in bridge.guard.fault
    assert any(s == "fault" and "implausible" in r for s, r in bridge.statuses), bridge.statuses[-5:]
    assert len(bridge.published) >= 199
    for st in bridge.published:
        assert np.all(np.isfinite(st.q_t)) and np.all(np.abs(st.dq_t) < 1e3) and st.step < sim.at


# ----------------------------------------------------------------------------- version 1 peers

def test_version_1_driver_is_refused_by_the_host_with_a_clear_error(key):
    """A driver that still speaks version 1 (answers anything with a v1 STATE): the host refuses
    every answer and says why."""
    srv = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    srv.bind(("127.0.0.1", 0))
    srv.settimeout(0.05)
    stop = threading.Event()

    def serve():
        payload = protocol.STATE_PAYLOAD.pack(0, 3, 0, 0, *[0.0] * 18)
        n = 0
        while not stop.is_set():
            try:
                _, addr = srv.recvfrom(2048)
            except socket.timeout:
                continue
            n += 1
            srv.sendto(v1_datagram(protocol.T_STATE, 5, n, 0, payload), addr)

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    try:
        udp = UdpDriver(port=srv.getsockname()[1], key_file=key, open_timeout_s=0.5)
        with pytest.raises(DriverError) as exc:
            udp.open()
        assert "version 1" in str(exc.value) and "version 3" in str(exc.value)
        assert udp.pre_rejected["version"] >= 1
    finally:
        stop.set()
        th.join(2)
        srv.close()
