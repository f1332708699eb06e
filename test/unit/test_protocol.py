"""Wire protocol v3 (hw_bridge.protocol): round trips, rejection of bad datagrams with counters, the
replay window, key derivation against the spec's test vector, key files; the UDP driver against the
driver simulator over a real loopback socket (handshake, bit-exact with the direct MuJoCo driver,
loss, clear errors). The attacks on the link: test_link_security.py."""
from __future__ import annotations

import os
import socket
import struct
import sys
import time

import numpy as np
import pytest

from conftest import ROOT

if str(ROOT) not in sys.path:   # hw_bridge importable before the editable install knows it
    sys.path.insert(0, str(ROOT))

from bezier_leap.command import JointGains  # noqa: E402
from bezier_leap.sim.driver import DriverError  # noqa: E402
from bezier_leap.sim.mujoco_driver import MujocoDriver, static_torques  # noqa: E402
from helpers.link import key_file, sim_thread, wait_until  # noqa: E402
from hw_bridge import protocol  # noqa: E402
from hw_bridge.driver_sim import DriverSim  # noqa: E402
from hw_bridge.link_key import KeyFileError, load_key, main as link_key_main, write_key  # noqa: E402
from hw_bridge.udp_driver import UdpDriver  # noqa: E402

KEY = bytes(range(1, 33))


def _enc(session=7, key=KEY):
    return protocol.Encoder(key, session)


def _state_bytes(enc=None, **kw):
    enc = enc or _enc()
    args = dict(stamp_ns=1_250_000, step=5, position=[0.1 * i for i in range(7)],
                velocity=[-0.2 * i for i in range(7)], torque=[1.0, -2.0, 3.0, -4.0], ack_seq=9,
                flags=protocol.F_SIMULATED | protocol.F_LOCKSTEP, fault_code=0)
    args.update(kw)
    return enc.state(**args), args


def _remac(b: bytearray, key=KEY) -> bytes:
    """Recompute the MAC of an edited datagram (what only a key holder can do)."""
    end = len(b) - protocol.MAC_SIZE
    b[end:] = protocol.Mac(key).tag(bytes(b[:end]))
    return bytes(b)


def test_round_trip_all_types():
    mac = protocol.Mac(KEY)
    enc = _enc(0xABCDEF01)
    data, a = _state_bytes(enc)
    s = protocol.decode(data, mac)
    assert isinstance(s, protocol.StatePacket)
    assert (s.session, s.seq, s.stamp_ns, s.step, s.ack_seq, s.flags) == (0xABCDEF01, 1, 1_250_000, 5, 9, a["flags"])
    assert s.position == tuple(a["position"]) and s.velocity == tuple(a["velocity"])
    assert s.torque == tuple(a["torque"])
    assert len(data) == protocol.HEADER.size + protocol.STATE_PAYLOAD.size + protocol.MAC_SIZE == 204

    modes = (protocol.M_TORQUE, protocol.M_DAMPING, protocol.M_OFF, protocol.M_TORQUE)
    c = protocol.decode(enc.command(42, [0.5, -0.5, 1e-300, -9.75], modes,
                                    kd=0.4, state_seq=77, state_stamp_ns=123_456_789_000), mac)
    assert isinstance(c, protocol.CommandPacket) and c.seq == 2 and c.stamp_ns == 42
    assert c.torque == (0.5, -0.5, 1e-300, -9.75) and c.modes == (0, 1, 2, 0)
    assert (c.kd, c.state_seq, c.state_stamp_ns) == (0.4, 77, 123_456_789_000)
    assert c.kp == c.kd_joint == c.position == c.velocity == (0.0,) * 4     # no gains: pure torque
    g = JointGains((-0.5, -2.25, 0.125, -1e-300), (3.5, -7.0, 0.0, 1.0), (20.0, 11.25, 0.0, 5.0),
                   (0.16, 0.09, 0.0, 1e-3))
    data = _enc().command(43, [1.0, 2.0, 3.0, 4.0], state_seq=78, state_stamp_ns=5, gains=g)
    assert len(data) == protocol.HEADER.size + protocol.COMMAND_PAYLOAD.size + protocol.MAC_SIZE == 224
    c = protocol.decode(data, mac)
    assert (c.position, c.velocity, c.kp, c.kd_joint) == tuple(g) and c.torque == (1.0, 2.0, 3.0, 4.0)

    r = protocol.decode(enc.reset(5, [0.0, 0.0918, 0.0, -0.35, -2.44, -0.35, -2.44]), mac)
    assert isinstance(r, protocol.ResetPacket) and r.q[1] == 0.0918 and r.seq == 3
    q = protocol.decode(enc.state_request(6), mac)
    assert isinstance(q, protocol.StateRequestPacket) and q.seq == 4 and q.stamp_ns == 6
    assert isinstance(protocol.decode(enc.arm(7), mac), protocol.ArmPacket)
    assert isinstance(protocol.decode(enc.close(8), mac), protocol.ClosePacket)

    truth = protocol.Truth(tuple(0.01 * i for i in range(7)), tuple(-0.5 * i for i in range(7)), (0.1, 0.2),
                           (1.5, 9.0), (-1.5, 10.25), protocol.C_FRONT | protocol.C_BODY)
    data, a = _state_bytes(enc, truth=truth)
    st = protocol.decode(data, mac)
    assert isinstance(st, protocol.StatePacket) and st.type == protocol.T_STATE_TRUTH and st.seq == 7
    assert st.position == tuple(a["position"]) and st.torque == tuple(a["torque"]) and st.step == 5
    assert st.truth == truth
    assert len(data) == protocol.MAX_PACKET == 368
    assert protocol.decode(_state_bytes(enc)[0], mac).truth is None

    nh, nd = os.urandom(16), os.urandom(16)
    h = protocol.decode(enc.hello(9, nh), mac)
    assert isinstance(h, protocol.HelloPacket) and h.nonce == nh and h.seq == 0
    ack = protocol.decode(enc.hello_ack(10, nh, nd, protocol.HS_BUSY, protocol.F_LOCKSTEP, 250_000), mac)
    assert (ack.nonce_host, ack.nonce_driver, ack.status, ack.flags, ack.timestep_ns) == (
        nh, nd, protocol.HS_BUSY, protocol.F_LOCKSTEP, 250_000)
    assert enc.seq == 8, "handshake datagrams do not use the session's sequence numbers"


@pytest.mark.parametrize("kind", ["mac", "mac_header", "version", "magic", "short", "long", "type",
                                  "payload_len", "wrong_key"])
def test_bad_datagrams_are_rejected_and_counted(kind):
    data, _ = _state_bytes()
    b = bytearray(data)
    if kind == "mac":
        b[40] ^= 0x01                      # one flipped bit in the payload
        expect = "mac"
    elif kind == "mac_header":
        b[12] ^= 0x01                      # the sequence number: the MAC covers the header too
        expect = "mac"
    elif kind == "version":
        b[4] = protocol.VERSION + 1
        b = bytearray(_remac(b))           # even with a valid MAC
        expect = "version"
    elif kind == "magic":
        b[0:4] = b"XXXX"
        expect = "magic"
    elif kind == "short":
        b = b[:-1]
        expect = "length"
    elif kind == "long":
        b += b"\x00"
        expect = "length"
    elif kind == "type":
        b[5] = 99
        b = bytearray(_remac(b))
        expect = "type"
    elif kind == "payload_len":            # a STATE header claiming a COMMAND: payload size mismatch
        b[5] = protocol.T_COMMAND
        b = bytearray(_remac(b))
        expect = "length"
    else:
        b = bytearray(_state_bytes(_enc(key=bytes(32 * [7])))[0])
        expect = "mac"
    with pytest.raises(protocol.ProtocolError) as exc:
        protocol.decode(bytes(b), protocol.Mac(KEY))
    assert exc.value.kind == expect
    rx = protocol.Receiver(KEY, 7)
    assert rx.accept(bytes(b)) is None
    assert rx.rejected[expect] == 1 and rx.rejected_total == 1 and rx.accepted == 0
    assert rx.accept(data) is not None     # a good datagram is still accepted afterwards


def test_version_1_datagram_is_refused_with_a_clear_message():
    from helpers.link import v1_command
    with pytest.raises(protocol.ProtocolError) as exc:
        protocol.parse_header(v1_command(7, 1))
    assert exc.value.kind == "version"
    assert "version 1" in str(exc.value) and "unauthenticated" in str(exc.value) and "version 3" in str(exc.value)


def test_version_2_datagram_is_refused_with_a_clear_message():
    """A version 2 peer's COMMAND (torques only) with a valid version 2 MAC: refused on its
    version, before any key is tried, with the reason."""
    from helpers.link import OLD_COMMAND_PAYLOAD
    payload = OLD_COMMAND_PAYLOAD.pack(0, 0, 0.0, *(1.0,) * 4, *(protocol.M_TORQUE,) * 4)
    body = protocol.HEADER.pack(protocol.MAGIC, 2, protocol.T_COMMAND, len(payload), 7, 1, 0) + payload
    data = body + protocol.Mac(KEY).tag(body)
    with pytest.raises(protocol.ProtocolError) as exc:
        protocol.decode(data, protocol.Mac(KEY))
    assert exc.value.kind == "version"
    assert "version 2" in str(exc.value) and "torques only" in str(exc.value) and "version 3" in str(exc.value)
    rx = protocol.Receiver(KEY, 7)
    assert rx.accept(data) is None and rx.rejected["version"] == 1


def test_replay_window_rules():
    w = protocol.ReplayWindow(size=8, max_ahead=100)
    assert w.check(0) == "sequence", "0 is never a valid sequence number"
    for s in (1, 2, 5):
        assert w.check(s) is None and w.commit(s) is False
    assert w.check(5) == "sequence"                      # duplicate
    assert w.check(3) is None and w.commit(3) is True    # reordered, not seen yet: late
    assert w.check(3) == "sequence"                      # ... but only once
    assert w.check(106) == "ahead" and w.highest == 5    # refused: nothing moved
    assert w.check(105) is None and w.commit(105) is False
    assert w.check(97) == "sequence" and w.check(98) is None   # older than the window / inside it
    with pytest.raises(ValueError):
        protocol.Encoder(KEY, 0)                         # session id 0 cannot even be encoded
    enc = _enc()
    enc.seq = protocol.SEQ_MAX - 1
    enc.state_request()
    with pytest.raises(protocol.SessionExhausted):       # no wrap-around within a session
        enc.state_request()


def test_receiver_refuses_late_commands_but_answers_late_requests():
    enc = _enc()
    a, b = enc.command(0, [0.0] * 4), enc.command(0, [1.0] * 4)
    r1, r2 = enc.state_request(), enc.state_request()
    rx = protocol.Receiver(KEY, 7, types=protocol.HOST_TYPES, late_ok=frozenset((protocol.T_STATE_REQUEST,)))
    assert rx.accept(b) is not None
    assert rx.accept(a) is None and rx.rejected["late"] == 1, "an older command never overrides a newer one"
    assert rx.accept(r2) is not None and rx.accept(r1).late is True
    assert rx.accept(r1) is None and rx.rejected["sequence"] == 1


def test_key_derivation_matches_the_spec_test_vector():
    """docs/wire_protocol.md prints the keys and two datagrams of a fixed handshake; an
    implementation in another language checks itself against them."""
    psk, nh, nd, sid = bytes(range(32)), bytes(range(0x10, 0x20)), bytes(range(0x20, 0x30)), 0x01020304
    keys = protocol.session_keys(psk, sid, nh, nd)
    doc = (ROOT / "docs" / "wire_protocol.md").read_text()
    for value in (protocol.hello_key(psk).hex(), keys.host_to_driver.hex(), keys.driver_to_host.hex(),
                  protocol.Encoder(protocol.hello_key(psk), sid).hello(0, nh).hex(),
                  protocol.Encoder(keys.host_to_driver, sid).state_request(0).hex()):
        assert value in doc.replace("\n", "").replace(" ", ""), value
    # both nonces matter: the same HELLO met by another driver nonce gives other keys
    assert protocol.session_keys(psk, sid, nh, bytes(16)) != keys
    assert protocol.session_keys(psk, sid, bytes(16), nd) != keys
    assert protocol.session_keys(psk, sid + 1, nh, nd) != keys


# ----------------------------------------------------------------------------- key files

def test_key_file_round_trip_and_never_overwritten(tmp_path):
    k = write_key(tmp_path / "k")
    assert (k.stat().st_mode & 0o777) == 0o600
    key = load_key(k)
    assert len(key) == 32
    with pytest.raises(KeyFileError, match="exists already"):
        write_key(k)
    assert load_key(k) == key
    assert link_key_main(["check", str(k)]) == 0


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o660])
def test_key_file_readable_by_others_is_refused_naming_file_and_mode(tmp_path, mode):
    k = write_key(tmp_path / "k")
    os.chmod(k, mode)
    with pytest.raises(KeyFileError) as exc:
        load_key(k)
    assert str(k) in str(exc.value) and f"{mode:04o}" in str(exc.value) and "0600" in str(exc.value)


@pytest.mark.parametrize("content, why", [("abc\n", "64 hex digits"), ("00" * 32, "all-zero"),
                                          ("zz" * 32, "64 hex digits"), ("ab" * 31, "64 hex digits")])
def test_key_file_that_is_not_a_key_is_refused(tmp_path, content, why):
    k = tmp_path / "k"
    fd = os.open(k, os.O_WRONLY | os.O_CREAT, 0o600)
    os.write(fd, content.encode())
    os.close(fd)
    with pytest.raises(KeyFileError, match=why):
        load_key(k)


def test_missing_or_odd_key_files_are_refused(tmp_path):
    with pytest.raises(KeyFileError, match="does not exist"):
        load_key(tmp_path / "nope")
    with pytest.raises(KeyFileError, match="no key file"):
        load_key("")
    d = tmp_path / "dir"
    d.mkdir(mode=0o700)
    with pytest.raises(KeyFileError, match="not a regular file"):
        load_key(d)


# ----------------------------------------------------------------------------- udp end to end (in process)

@pytest.fixture
def key(tmp_path):
    return key_file(tmp_path)


@pytest.fixture
def driver_sim(key):
    with sim_thread(DriverSim(port=0, lockstep=True, key_file=key, log=lambda m: None)) as sim:
        yield sim


def _udp(sim, key, **kw):
    kw.setdefault("driver_timeout_s", 1.0)
    u = UdpDriver(port=sim.port, lockstep=True, key_file=key, **kw)
    u.open()
    return u


def test_driver_sim_refuses_non_loopback(key):
    with pytest.raises(SystemExit, match="loopback"):
        DriverSim(host="0.0.0.0", port=0, key_file=key)


def test_handshake_then_arm(driver_sim, key):
    udp = _udp(driver_sim, key)
    st = udp._state
    assert udp.session != 0 and driver_sim.link.active.id == udp.session
    assert not st.flags & protocol.F_ARMED and st.fault_code == protocol.FAULT_NOT_ARMED
    assert st.flags & protocol.F_DRIVER_DAMPING, "a new session damps until armed"
    assert udp.faults() == [], "not being armed yet is not a fault"
    udp.arm()
    assert udp._state.flags & protocol.F_ARMED and driver_sim.armed
    assert udp.faults() == []
    udp.close()
    assert wait_until(lambda: driver_sim.link.active is None), "CLOSE ends the session"
    assert not driver_sim.armed, "... and the driver damps"


@pytest.mark.parametrize("with_gains", [False, True])
def test_udp_driver_matches_direct_mujoco_bit_for_bit(driver_sim, key, with_gains):
    """The same torques through the wire protocol and directly into MuJoCo give identical states;
    also with joint stiffness and damping about each state a command answers (in lockstep the
    driver steps from that very state: they add exactly nothing)."""
    udp = _udp(driver_sim, key)
    direct = MujocoDriver()
    direct.open()
    s_u = udp.reset(posture="crouch")
    s_d = direct.reset(posture="crouch")
    udp.arm()
    np.testing.assert_array_equal(s_u.q_t, s_d.q_t)
    tau0 = static_torques(direct.model, direct.model.posture_state("crouch"))
    rng = np.random.default_rng(3)
    for _ in range(300):
        tau = (tau0 + 0.3 * rng.standard_normal(4)).tolist()
        st = udp.read_state()
        gains = JointGains(tuple(st.q_t[3:7]), tuple(st.dq_t[3:7]), (20.0, 11.0, 25.0, 11.0),
                           (0.2, 0.1, 0.2, 0.1)) if with_gains else None
        udp.write_command(tau, gains=gains)
        direct.write_command(tau)
        assert udp.step()
        direct.step()
    a, b = udp.read_state(), direct.read_state()
    assert a.stamp_ns == b.stamp_ns and a.step == b.step == 300
    np.testing.assert_array_equal(a.q_t, b.q_t)
    np.testing.assert_array_equal(a.dq_t, b.dq_t)
    np.testing.assert_array_equal(a.tau, b.tau)
    assert udp.faults() == []
    assert sum(udp.stats()["rx_rejected"].values()) == 0 and driver_sim.link.rejected_total == 0
    udp.close()


def test_a_realtime_driver_applies_the_gains_on_each_of_its_steps(key):
    """Real time: one command with a stiffness and damping about a front-hip position 0.15 rad
    from the crouch, then the host stays silent (within the watchdog). The driver servoes the
    hip toward it on its own steps, with a torque that changes step by step; the same command
    without the gains holds a constant torque (open loop: the stand drifts, one way or the other)."""
    def run(with_gains: bool) -> tuple[float, float, set]:
        sim = DriverSim(port=0, lockstep=False, key_file=key, log=lambda m: None, watchdog_s=2.0)
        with sim_thread(sim):
            udp = UdpDriver(port=sim.port, lockstep=False, key_file=key, driver_timeout_s=1.0)
            udp.open()
            st = udp.reset(posture="crouch")
            udp.arm()
            model = MujocoDriver().model
            tau = static_torques(model, model.posture_state("crouch")).tolist()
            q0 = float(st.q_t[3])
            target = (q0 + 0.15, *st.q_t[4:7])
            gains = JointGains(target, (0.0,) * 4, (20.0,) * 4, (0.3,) * 4) if with_gains else None
            udp.write_command(tau, gains=gains)
            assert udp.step()
            seen = set()
            end = time.monotonic() + 0.4
            while time.monotonic() < end:            # the host sends nothing more
                udp._receive(0.01)
                if udp._state.ack_seq:               # a state stepped with the command applied
                    seen.add(round(udp._state.torque[0], 6))
            q_end = float(udp._state.position[3])
            udp.close()
        return q0, q_end, seen

    q0, q_end, seen = run(True)
    assert 0.1 < q_end - q0 < 0.16 and len(seen) > 10      # toward it, short by the leg's load / kp
    _, _, seen = run(False)
    assert len(seen) == 1


@pytest.mark.parametrize("age_ms", [0.0, 1.0, 10.0])
def test_a_driver_holds_the_commands_targets_however_old_its_state(key, age_ms):
    """The driver's law on a state ``age_ms`` after the one a command is about: the torque plus
    the stiffness and damping about that state's position and velocity, the targets held (the
    bridge advanced the controller's target up to the state it hands over; the driver's hop does
    not advance it again)."""
    sim = DriverSim(port=0, lockstep=False, key_file=key, log=lambda m: None)
    sim.armed = True
    q = np.array(sim.drv.d.qpos[3:7], dtype=float)      # copies: the step moves the state
    dq = np.array(sim.drv.d.qvel[3:7], dtype=float)
    kp, kd = np.array([20.0, 0.0, 5.0, 0.0]), np.array([0.2, 0.0, 0.1, 0.3])
    pos, vel = q + [0.01, 0.0, -0.02, 0.0], dq + [2.0, 0.0, -3.0, 1.0]
    p = protocol.CommandPacket(session=1, seq=1, stamp_ns=0, state_seq=1,
                               state_stamp_ns=sim.drv.stamp_ns - int(age_ms * 1e6), kd=0.5,
                               torque=(0.25, 0.0, 0.0, 0.0), modes=(protocol.M_TORQUE,) * 4,
                               position=tuple(pos), velocity=tuple(vel), kp=tuple(kp), kd_joint=tuple(kd))
    assert sim._take_command(p, time.monotonic())
    sim._apply_and_step(False)
    expect = np.array([0.25, 0.0, 0.0, 0.0]) + kp * (pos - q) + kd * (vel - dq)
    np.testing.assert_allclose(sim.drv.d.ctrl[:4], expect, rtol=1e-12, atol=1e-15)
    sim.close()


def test_udp_ground_truth_from_the_simulator_equals_the_direct_driver(driver_sim, key):
    """STATE_TRUTH: every 10th state (the simulator's default) carries MuJoCo's ground truth, bit
    for bit what the in-process driver reports on the same cadence — including the body-contact
    latch of a collapse (zero torque: the robot sinks onto its belly)."""
    assert driver_sim.gt_every == 10
    udp = _udp(driver_sim, key)
    direct = MujocoDriver()
    direct.open()
    udp.reset(posture="crouch")
    direct.reset(posture="crouch")
    udp.arm()
    assert udp.ground_truth() is None            # the reset state: no truth
    n_truth, body = 0, False
    for k in range(1, 2001):
        udp.write_command([0.0] * 4)
        direct.write_command([0.0] * 4)
        assert udp.step()
        direct.step()
        g = udp.ground_truth()
        if k % 10:
            assert g is None
            continue
        n_truth += 1
        h = direct.ground_truth()
        for f in ("q", "dq", "torso_position", "grf_front", "grf_hind"):
            np.testing.assert_array_equal(getattr(g, f), getattr(h, f), err_msg=f)
        assert (g.contact_front, g.contact_hind, g.body_contact) == (h.contact_front, h.contact_hind, h.body_contact)
        body |= g.body_contact
        s = udp.read_state(ground_truth=True)
        assert s.truth is not None and s.truth.body_contact == g.body_contact
    assert n_truth == 200 and body, "the collapse must show up as a body contact"
    udp.close()


def test_udp_driver_does_not_count_its_own_stall_as_driver_loss(driver_sim, key):
    """A lockstep driver is silent while nobody asks, and datagrams that arrived while the host was
    not scheduled are not a lost driver: the loss clock runs from the first unanswered datagram,
    faults() drains the socket first, step() looks once more at its deadline."""
    udp = _udp(driver_sim, key, driver_timeout_s=0.05)
    udp.arm()
    assert udp.step() and udp.faults() == []
    time.sleep(0.15)                         # nothing sent, nothing expected (e.g. the bridge starting up)
    assert udp.faults() == []
    udp._send(udp.enc.state_request())       # the driver answers at once ...
    time.sleep(0.15)                         # ... while this host "stalls" for 3x driver_timeout_s
    assert udp.faults() == []
    send = udp._send

    def send_then_stall(pkt):
        send(pkt)
        time.sleep(0.15)                     # stalled right after sending the command

    udp._send = send_then_stall
    s0 = udp.read_state().stamp_ns
    assert udp.step() is True                # the answer is waiting in the socket
    udp._send = send
    assert udp.read_state().stamp_ns == s0 + 250_000 and udp.faults() == []
    udp.close()


def test_driver_sim_survives_garbage_and_counts_it(driver_sim, key):
    udp = _udp(driver_sim, key)
    udp.arm()
    s0 = udp.read_state().stamp_ns
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    good = udp.enc.state_request()           # a genuine datagram, then mangled copies of it
    bad_mac = bytearray(good)
    bad_mac[30] ^= 0xFF
    for junk in (b"", b"hello", good[:-3], b"BLWP" + bytes(40), bytes(bad_mac)):
        raw.sendto(junk, ("127.0.0.1", driver_sim.port))
    raw.close()
    udp.write_command([0.0] * 4)
    assert udp.step()
    assert udp.read_state().stamp_ns == s0 + 250_000
    rej = driver_sim.link.rejected
    assert rej["length"] >= 3 and rej["session"] + rej["mac"] >= 1
    udp.close()


def test_udp_driver_reports_loss(key):
    sim = DriverSim(port=0, lockstep=True, key_file=key, log=lambda m: None)
    with sim_thread(sim):
        udp = _udp(sim, key, driver_timeout_s=0.05)
        udp.arm()
        assert udp.step() and udp.faults() == []
    assert udp.step() is False
    f = udp.faults()
    assert f and "driver lost" in f[0]
    with pytest.raises(DriverError, match="no answer"):
        udp.reset(posture="crouch")           # a lost driver is not reset
    udp.close()


def test_udp_open_fails_cleanly_without_driver(key):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(DriverError, match="no answer"):
        UdpDriver(port=port, open_timeout_s=0.3, key_file=key).open()


def test_udp_open_with_another_key_says_so(driver_sim, tmp_path):
    other = key_file(tmp_path, "other.key")
    with pytest.raises(DriverError, match="no answer.*same key"):
        UdpDriver(port=driver_sim.port, open_timeout_s=0.3, key_file=other).open()
    assert driver_sim.link.rejected["mac"] >= 1 and driver_sim.link.active is None


def test_udp_open_refuses_an_unsafe_key_file(driver_sim, key):
    os.chmod(key, 0o644)
    with pytest.raises(DriverError) as exc:
        UdpDriver(port=driver_sim.port, open_timeout_s=0.3, key_file=key).open()
    assert key in str(exc.value) and "0644" in str(exc.value)
    with pytest.raises(DriverError, match="no key file"):
        UdpDriver(port=driver_sim.port, open_timeout_s=0.3).open()


def test_udp_open_refuses_a_driver_in_the_other_mode_or_step(driver_sim, key):
    with pytest.raises(DriverError, match="runs in lockstep mode, the bridge expects realtime"):
        UdpDriver(port=driver_sim.port, lockstep=False, open_timeout_s=1.0, key_file=key).open()
    with pytest.raises(DriverError, match="steps every 0.00025 s, the bridge expects 0.001 s"):
        UdpDriver(port=driver_sim.port, timestep=0.001, open_timeout_s=1.0, key_file=key).open()


def test_driver_sim_cli_refuses_an_unsafe_key_file(tmp_path):
    import subprocess
    k = write_key(tmp_path / "k")
    os.chmod(k, 0o640)
    p = subprocess.run([sys.executable, "-m", "hw_bridge.driver_sim", "--key-file", str(k), "--port", "0",
                        "--seconds", "1"], capture_output=True, text=True, timeout=120, cwd=str(ROOT),
                       env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert p.returncode == 2, p.stdout + p.stderr
    assert str(k) in p.stderr and "0640" in p.stderr and "Traceback" not in p.stderr


def test_struct_sizes_are_the_spec():
    assert protocol.HEADER.size == 24 and protocol.MAC_SIZE == 16
    sizes = {protocol.T_STATE: 164, protocol.T_COMMAND: 184, protocol.T_RESET: 56, protocol.T_STATE_REQUEST: 0,
             protocol.T_STATE_TRUTH: 328, protocol.T_HELLO: 16, protocol.T_HELLO_ACK: 44, protocol.T_ARM: 0,
             protocol.T_CLOSE: 0}
    for t, n in sizes.items():
        s = protocol.PAYLOADS[t]
        assert (s.size if s is not None else 0) == n, t
    assert struct.calcsize("<IIIQ7d7d4d") == 164
