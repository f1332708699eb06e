"""Wire protocol (hw_bridge.protocol): round trips, rejection of bad datagrams with counters, the
UDP driver against the driver simulator over a real loopback socket (bit-exact with the direct
MuJoCo driver). The CDR codecs of the hot path: test_cdr.py."""
from __future__ import annotations

import socket
import struct
import sys
import threading
import time
import zlib

import numpy as np
import pytest

from conftest import ROOT

if str(ROOT) not in sys.path:   # hw_bridge importable before the editable install knows it
    sys.path.insert(0, str(ROOT))

from bezier_leap.sim.driver import DriverError  # noqa: E402
from bezier_leap.sim.mujoco_driver import MujocoDriver, static_torques  # noqa: E402
from hw_bridge import protocol  # noqa: E402
from hw_bridge.driver_sim import DriverSim  # noqa: E402
from hw_bridge.udp_driver import UdpDriver  # noqa: E402


def _state_bytes(enc=None, **kw):
    enc = enc or protocol.Encoder(session=7)
    args = dict(stamp_ns=1_250_000, step=5, position=[0.1 * i for i in range(7)],
                velocity=[-0.2 * i for i in range(7)], torque=[1.0, -2.0, 3.0, -4.0], ack_seq=9,
                flags=protocol.F_SIMULATED | protocol.F_LOCKSTEP, fault_code=0)
    args.update(kw)
    return enc.state(**args), args


def _recrc(b: bytearray) -> bytes:
    end = len(b) - 4
    b[end:] = struct.pack("<I", zlib.crc32(bytes(b[:end])))
    return bytes(b)


def test_round_trip_all_types():
    enc = protocol.Encoder(session=0xABCDEF01)
    data, a = _state_bytes(enc)
    s = protocol.decode(data)
    assert isinstance(s, protocol.StatePacket)
    assert (s.session, s.seq, s.stamp_ns, s.step, s.ack_seq, s.flags) == (0xABCDEF01, 1, 1_250_000, 5, 9, a["flags"])
    assert s.position == tuple(a["position"]) and s.velocity == tuple(a["velocity"])
    assert s.torque == tuple(a["torque"])
    assert len(data) == protocol.HEADER.size + protocol.STATE_PAYLOAD.size + protocol.CRC.size == 192

    modes = (protocol.M_TORQUE, protocol.M_DAMPING, protocol.M_OFF, protocol.M_TORQUE)
    c = protocol.decode(enc.command(42, [0.5, -0.5, 1e-300, -9.75], modes,
                                    kd=0.4, state_seq=77, state_stamp_ns=123_456_789_000))
    assert isinstance(c, protocol.CommandPacket) and c.seq == 2 and c.stamp_ns == 42
    assert c.torque == (0.5, -0.5, 1e-300, -9.75) and c.modes == (0, 1, 2, 0)
    assert (c.kd, c.state_seq, c.state_stamp_ns) == (0.4, 77, 123_456_789_000)

    r = protocol.decode(enc.reset(5, [0.0, 0.0918, 0.0, -0.35, -2.44, -0.35, -2.44]))
    assert isinstance(r, protocol.ResetPacket) and r.q[1] == 0.0918 and r.seq == 3
    q = protocol.decode(enc.state_request(6))
    assert isinstance(q, protocol.StateRequestPacket) and q.seq == 4 and q.stamp_ns == 6

    truth = protocol.Truth(tuple(0.01 * i for i in range(7)), tuple(-0.5 * i for i in range(7)), (0.1, 0.2),
                           (1.5, 9.0), (-1.5, 10.25), protocol.C_FRONT | protocol.C_BODY)
    data, a = _state_bytes(enc, truth=truth)
    st = protocol.decode(data)
    assert isinstance(st, protocol.StatePacket) and st.type == protocol.T_STATE_TRUTH and st.seq == 5
    assert st.position == tuple(a["position"]) and st.torque == tuple(a["torque"]) and st.step == 5
    assert st.truth == truth
    size = protocol.HEADER.size + protocol.STATE_TRUTH_PAYLOAD.size + protocol.CRC.size
    assert len(data) == size == protocol.MAX_PACKET == 356
    assert protocol.decode(_state_bytes(enc)[0]).truth is None


@pytest.mark.parametrize("kind", ["crc", "version", "magic", "short", "long", "type", "payload_len"])
def test_bad_datagrams_are_rejected_and_counted(kind):
    data, _ = _state_bytes()
    b = bytearray(data)
    if kind == "crc":
        b[40] ^= 0x01                      # one flipped bit in the payload
        expect = "crc"
    elif kind == "version":
        b[4] = protocol.VERSION + 1
        data2 = _recrc(b)                  # even with a valid CRC
        b = bytearray(data2)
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
        b = bytearray(_recrc(b))
        expect = "type"
    else:                                  # a STATE header claiming a COMMAND: payload size mismatch
        b[5] = protocol.T_COMMAND
        b = bytearray(_recrc(b))
        expect = "length"
    with pytest.raises(protocol.ProtocolError) as exc:
        protocol.decode(bytes(b))
    assert exc.value.kind == expect
    rx = protocol.Receiver()
    assert rx.accept(bytes(b)) is None
    assert rx.rejected[expect] == 1 and rx.rejected_total == 1 and rx.accepted == 0
    assert rx.accept(data) is not None     # a good datagram is still accepted afterwards


def test_sequence_numbers_reject_duplicates_and_old_packets():
    enc = protocol.Encoder(session=1)
    pkts = [enc.state_request(i) for i in range(4)]   # seq 1..4
    rx = protocol.Receiver()
    assert rx.accept(pkts[0]) is not None
    assert rx.accept(pkts[2]) is not None             # a gap is fine (loss)
    assert rx.accept(pkts[1]) is None                 # older: out of order
    assert rx.accept(pkts[2]) is None                 # duplicate
    assert rx.accept(pkts[3]) is not None
    assert rx.rejected["sequence"] == 2 and rx.accepted == 3
    # wrap-around: 0xFFFFFFFF -> 0 -> 1 are newer
    enc = protocol.Encoder(session=3)
    enc.seq = 0xFFFFFFFD
    rx = protocol.Receiver()
    assert rx.accept(enc.state_request()) is not None and enc.seq == 0xFFFFFFFE
    assert rx.accept(enc.state_request()) is not None and enc.seq == 0xFFFFFFFF
    assert rx.accept(enc.state_request()) is not None and enc.seq == 0
    assert rx.accept(enc.state_request()) is not None and enc.seq == 1
    assert rx.rejected_total == 0
    assert protocol.seq_newer(1, 0xFFFFFFFF) and not protocol.seq_newer(0xFFFFFFFF, 1)
    assert not protocol.seq_newer(5, 5)
    # a restarted peer (new session) starts again at 1 and is accepted
    assert rx.accept(protocol.Encoder(session=2).state_request()) is not None
    assert rx.session_changes == 1


# ----------------------------------------------------------------------------- udp end to end (in process)

@pytest.fixture
def driver_sim():
    sim = DriverSim(port=0, lockstep=True)
    th = threading.Thread(target=sim.run, daemon=True)
    th.start()
    yield sim
    sim.stop = True
    th.join(5)
    sim.close()


def test_driver_sim_refuses_non_loopback():
    with pytest.raises(SystemExit, match="loopback"):
        DriverSim(host="0.0.0.0", port=0)


def test_udp_driver_matches_direct_mujoco_bit_for_bit(driver_sim):
    """The same torques through the wire protocol and directly into MuJoCo give identical states."""

    udp = UdpDriver(port=driver_sim.port, lockstep=True, driver_timeout_s=1.0)
    udp.open()
    direct = MujocoDriver()
    direct.open()
    s_u = udp.reset(posture="crouch")
    s_d = direct.reset(posture="crouch")
    np.testing.assert_array_equal(s_u.q_t, s_d.q_t)
    tau0 = static_torques(direct.model, direct.model.posture_state("crouch"))
    rng = np.random.default_rng(3)
    for k in range(300):
        tau = (tau0 + 0.3 * rng.standard_normal(4)).tolist()
        udp.write_command(tau)
        direct.write_command(tau)
        assert udp.step()
        direct.step()
    a, b = udp.read_state(), direct.read_state()
    assert a.stamp_ns == b.stamp_ns and a.step == b.step == 300
    np.testing.assert_array_equal(a.q_t, b.q_t)
    np.testing.assert_array_equal(a.dq_t, b.dq_t)
    np.testing.assert_array_equal(a.tau, b.tau)
    assert udp.faults() == []
    assert udp.stats()["rx_rejected"]["crc"] == 0
    udp.close()


def test_udp_ground_truth_from_the_simulator_equals_the_direct_driver(driver_sim):
    """STATE_TRUTH: every 10th state (the simulator's default) carries MuJoCo's ground truth, bit
    for bit what the in-process driver reports on the same cadence — including the body-contact
    latch of a collapse (zero torque: the robot sinks onto its belly)."""

    assert driver_sim.gt_every == 10
    udp = UdpDriver(port=driver_sim.port, lockstep=True, driver_timeout_s=1.0)
    udp.open()
    direct = MujocoDriver()
    direct.open()
    udp.reset(posture="crouch")
    direct.reset(posture="crouch")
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


def test_udp_driver_does_not_count_its_own_stall_as_driver_loss(driver_sim):
    """A lockstep driver is silent while nobody asks, and datagrams that arrived while the host was
    not scheduled are not a lost driver: the loss clock runs from the first unanswered datagram,
    faults() drains the socket first, step() looks once more at its deadline."""


    udp = UdpDriver(port=driver_sim.port, lockstep=True, driver_timeout_s=0.05)
    udp.open()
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


def test_driver_sim_survives_garbage_and_counts_it(driver_sim):
    udp = UdpDriver(port=driver_sim.port, lockstep=True)
    udp.open()
    s0 = udp.read_state().stamp_ns
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    good, _ = _state_bytes()
    bad_crc = bytearray(good)
    bad_crc[30] ^= 0xFF
    for junk in (b"", b"hello", bytes(bad_crc), good[:-3], b"BLWP" + bytes(40)):
        raw.sendto(junk, ("127.0.0.1", driver_sim.port))
    raw.close()
    udp.write_command([0.0] * 4)
    assert udp.step()
    assert udp.read_state().stamp_ns == s0 + 250_000
    rej = driver_sim.rx.rejected
    assert rej["length"] >= 3 and rej["crc"] >= 1
    udp.close()


def test_udp_driver_reports_loss():
    sim = DriverSim(port=0, lockstep=True)
    th = threading.Thread(target=sim.run, daemon=True)
    th.start()
    udp = UdpDriver(port=sim.port, lockstep=True, driver_timeout_s=0.05)
    udp.open()
    assert udp.step() and udp.faults() == []
    sim.stop = True
    th.join(5)
    sim.close()
    assert udp.step() is False
    f = udp.faults()
    assert f and "driver lost" in f[0]
    udp.close()


def test_udp_open_fails_cleanly_without_driver():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(DriverError, match="no answer"):
        UdpDriver(port=port, open_timeout_s=0.3).open()
