"""bezier_leap.cdr, the hot-path CDR codecs (JointState, JointCommand, GroundTruth, Clock), against
rclpy's own serialization in both directions."""
from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("rclpy")

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from bezier_leap.cdr import (  # noqa: E402
    ENCAP_LE, GroundTruthCodec, JointCommandCodec, JointStateCodec, encode_clock, stamp_of,
)
from bezier_leap.topics import JOINT_STATE_NAMES  # noqa: E402
from bezier_leap_msgs.msg import GroundTruth, JointCommand  # noqa: E402


def _joint_state(sec=12, nanosec=750000, names=JOINT_STATE_NAMES):
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec
    m.name = list(names)
    m.position = [0.1 * i for i in range(7)]
    m.velocity = [-0.3 * i for i in range(7)]
    m.effort = [0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0]
    return m


def test_joint_state_read_matches_rclpy_serialization():
    # the controller's hot path: (sec, nanosec, names, q, dq, efforts) with the layout cached
    m = _joint_state()
    r = JointStateCodec(JOINT_STATE_NAMES)
    sec, nsec, names, q, dq, eff = r.read(serialize_message(m))
    assert (sec, nsec, names) == (12, 750000, JOINT_STATE_NAMES)
    assert list(q) == list(m.position) and list(dq) == list(m.velocity) and list(eff) == list(m.effort)
    m.effort = []                                   # a JointState without efforts: None, still readable
    assert r.read(serialize_message(m))[5] is None
    m.effort = [0.0] * 7
    m.name = list(reversed(JOINT_STATE_NAMES))      # a different layout is re-parsed
    assert r.read(serialize_message(m))[2] == tuple(reversed(JOINT_STATE_NAMES))
    # unreadable messages: None (the controller faults), never an exception
    m.velocity = [0.0] * 3                          # fewer velocities than names
    assert r.read(serialize_message(m)) is None
    good = serialize_message(_joint_state())
    assert r.read(good[:40]) is None                # truncated
    assert r.read(b"\x01\x00\x00\x00" + good[4:]) is None   # big endian
    assert r.read(good)[:3] == (12, 750000, JOINT_STATE_NAMES)


def test_joint_state_encode_and_decode_match_rclpy_serialization():
    codec = JointStateCodec(JOINT_STATE_NAMES)
    q, dq, eff = np.linspace(-1, 1, 7), np.linspace(3, -3, 7), np.r_[0, 0, 0, 1.5, -2.5, 3.5, -4.5]
    b = codec.encode(12_000_250_000, q, dq, eff)
    m = deserialize_message(b, JointState)
    assert (m.header.stamp.sec, m.header.stamp.nanosec) == (12, 250_000)
    assert tuple(m.name) == JOINT_STATE_NAMES
    np.testing.assert_array_equal(m.position, q)
    np.testing.assert_array_equal(m.velocity, dq)
    np.testing.assert_array_equal(m.effort, eff)
    stamp, names, p2, v2, e2 = codec.decode(serialize_message(m))
    assert stamp == 12_000_250_000 == stamp_of(b) and tuple(names) == JOINT_STATE_NAMES
    np.testing.assert_array_equal(p2, q)
    np.testing.assert_array_equal(v2, dq)
    np.testing.assert_array_equal(e2, eff)
    # the numpy views are the message: arrays not given keep their values
    codec.position[0] = 9.0
    again = deserialize_message(codec.encode(13_000_000_000), JointState)
    assert again.header.stamp.sec == 13 and again.position[0] == 9.0
    np.testing.assert_array_equal(again.effort, eff)
    # other frame ids and no efforts decode too; an unreadable message gives None
    other = _joint_state(names=("a", "bc", "def", "ghij", "k", "l", "m"))
    other.header.frame_id = "base"
    other.effort = []
    stamp, names, p3, v3, e3 = codec.decode(serialize_message(other))
    assert stamp == 12_000_750_000 and names == ("a", "bc", "def", "ghij", "k", "l", "m")
    assert list(p3) == list(other.position) and list(v3) == list(other.velocity) and e3 == ()
    assert codec.decode(b"\x01\x00\x00\x00" + bytes(60)) is None
    with_frame = JointStateCodec(JOINT_STATE_NAMES, frame_id="world")
    w = deserialize_message(with_frame.encode(5, q, dq, eff), JointState)
    assert w.header.frame_id == "world" and w.header.stamp.nanosec == 5
    np.testing.assert_array_equal(w.effort, eff)


def test_joint_command_codec_matches_rclpy_serialization():
    # the controller's encode: one struct.pack
    data = JointCommandCodec().encode(12, 750000, 99, 1, (1, 2, 3, 4), (.1, .2, .3, .4), (0, 0, 0, 1),
                                      (5, 5, 5, 5), (.5, .5, .5, .5))
    c = deserialize_message(data, JointCommand)
    assert (c.header.stamp.sec, c.header.stamp.nanosec, c.sequence, c.mode) == (12, 750000, 99, 1)
    assert list(c.effort) == [1, 2, 3, 4] and list(c.kd) == [.5] * 4 and list(c.velocity) == [0, 0, 0, 1]
    # arrays not given are zero (the echo controller sends only efforts)
    z = deserialize_message(JointCommandCodec().encode(1, 2, 3, 0, (1.0, -1.0, 2.0, -2.0)), JointCommand)
    assert list(z.effort) == [1.0, -1.0, 2.0, -2.0] and z.header.frame_id == ""
    assert list(z.position) == list(z.velocity) == list(z.kp) == list(z.kd) == [0.0] * 4
    # the bridge's decode, and encode with any frame id
    for frame_id in ("", "a", "abc", "abcd", "base_link_12"):
        cmd = JointCommand()
        cmd.header.frame_id = frame_id
        cmd.header.stamp.sec, cmd.header.stamp.nanosec = 7, 999_999_999
        cmd.sequence, cmd.mode = 2 ** 40 + 3, 1
        cmd.effort, cmd.position = [1.0, -2.0, math.inf, 4.0], [0.1, 0.2, 0.3, 0.4]
        cmd.velocity, cmd.kp, cmd.kd = [5.0, 6.0, 7.0, 8.0], [10.0, 20.0, 30.0, 40.0], [0.5, 0.6, 0.7, 0.8]
        stamp, seq, mode, v = JointCommandCodec.decode(serialize_message(cmd))
        assert (stamp, seq, mode) == (7_999_999_999, 2 ** 40 + 3, 1)
        assert list(v) == [*cmd.effort, *cmd.position, *cmd.velocity, *cmd.kp, *cmd.kd]
        encoded = JointCommandCodec(frame_id).encode(
            7, 999_999_999, 2 ** 40 + 3, 1, cmd.effort, cmd.position, cmd.velocity, cmd.kp, cmd.kd)
        assert len(encoded) == len(serialize_message(cmd))   # (rclpy leaves its padding bytes undefined)
        back = deserialize_message(encoded, JointCommand)
        assert back.header.frame_id == frame_id and back.sequence == cmd.sequence
        assert list(back.kd) == list(cmd.kd) and list(back.effort) == list(cmd.effort)
    assert JointCommandCodec.decode(b"\x00\x01\x00\x00" + bytes(10)) is None


def test_ground_truth_and_clock_match_rclpy_serialization():
    for fid in ("", "ab", "world"):
        g = deserialize_message(GroundTruthCodec(fid).encode(
            5_000_250_000, np.arange(7.0), -np.arange(7.0), [0.5, 0.25], [1.0, 9.0], [-1.0, 8.0], True, False, True),
            GroundTruth)
        assert (g.header.stamp.sec, g.header.stamp.nanosec, g.header.frame_id) == (5, 250_000, fid)
        assert list(g.q) == list(range(7)) and list(g.dq) == [-x for x in range(7)]
        assert list(g.torso_position) == [0.5, 0.25] and list(g.grf_front) == [1.0, 9.0]
        assert list(g.grf_hind) == [-1.0, 8.0]
        assert (g.contact_front, g.contact_hind, g.body_contact) == (True, False, True)
    c = deserialize_message(encode_clock(3_000_000_009), Clock)
    assert (c.clock.sec, c.clock.nanosec) == (3, 9)
    ref = Clock()
    ref.clock.sec, ref.clock.nanosec = 3, 9
    assert encode_clock(3_000_000_009) == bytes(serialize_message(ref))
    assert serialize_message(ref)[:4] == ENCAP_LE
