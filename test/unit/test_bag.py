"""Bags: rosbag2-compatible MCAP written by BagWriter/the recorder node, read back by rosbags and
mcap-ros2-support with equal values; crash recovery; bad input; plots of plans and bags."""
from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import ROOT
from test_plan import sample_dict

from bezier_leap import bag as bagmod
from bezier_leap.bag import writer as bag_writer
from bezier_leap import bezier, topics
from bezier_leap.bag import (BagCorruptError, BagError, BagExistsError, BagWriteError, BagWriter, QosProfile,
                             UnknownTypeError, bag_info, read_bag, recover_bag)
from bezier_leap.plan import Plan, plan_from_msg, plan_to_msg
from bezier_leap.plots import SAMPLES_PER_PHASE, PlotError, plot_bag, plot_path, plot_plan

rclpy = pytest.importorskip("rclpy")
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

from bezier_leap_msgs import msg as msgs  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import String  # noqa: E402

T0_NS = 1_700_000_000_000_000_000  # an arbitrary epoch time for synthetic stamps
RECORDER = [sys.executable, "-m", "recorder.node"]


def exact_cdr(msg) -> bytes:
    """CDR bytes of ``msg`` as DDS would deliver them.

    Jazzy's rmw_fastrtps ``rmw_serialize`` (behind rclpy's serialize_message) reports the
    *estimated* size, so the buffer can end in a few uninitialized bytes; rosbags then rejects the
    message ("CDR message size mismatch") while messages received over DDS are exact. Trim to the
    shortest prefix that still deserializes to an equal message."""
    data = serialize_message(msg)
    for n in range(max(4, len(data) - 16), len(data) + 1):
        try:
            if deserialize_message(data[:n], type(msg)) == msg:
                return data[:n]
        except Exception:  # noqa: BLE001 - too short
            continue
    return data


def joint_state(k: int, stamp_ns: int) -> JointState:
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    m.header.frame_id = "world"
    m.name = list(topics.JOINT_STATE_NAMES)
    m.position = [float(k), 0.1 * k, -0.2, 0.3, -0.4, 0.5, -0.6]
    m.velocity = [0.5 * k] * 7
    return m


def ground_truth(k: int, stamp_ns: int) -> msgs.GroundTruth:
    m = msgs.GroundTruth()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    t = k * 0.002
    m.q = [0.1 * t, 0.09 + 0.05 * t, 0.01 * k, -0.35, -2.44, -0.35, -2.44]
    m.dq = [0.1, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0]
    m.grf_hind = [1.0 + t, 9.0 + k * 0.01]
    m.grf_front = [-0.5, 8.0 - k * 0.01]
    m.contact_hind = True
    m.contact_front = k % 2 == 0
    return m


def sample_plan() -> Plan:
    return Plan.from_dict(sample_dict())


def read_rosbags(path: Path) -> list[tuple[str, int, object]]:
    from rosbags.highlevel import AnyReader

    out = []
    # AnyReader builds its typestore from the bag's own definitions and checks them against the
    # recorded RIHS01 type hashes (it raises on a mismatch)
    with AnyReader([path]) as reader:
        for conn, stamp, raw in reader.messages():
            out.append((conn.topic, stamp, reader.deserialize(raw, conn.msgtype)))
    return out


def metadata(path: Path) -> dict:
    return yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


# --------------------------------------------------------------------------------------------
# BagWriter, no ROS graph


def test_writer_bag_reads_back_equal_in_rosbags_and_mcap_ros2(tmp_path):
    from mcap.reader import make_reader

    path = tmp_path / "run1"
    plan = sample_plan()
    traj = plan_to_msg(plan, msgs)
    js = [joint_state(k, T0_NS + k * 250_000) for k in range(50)]
    gt = [ground_truth(k, T0_NS + k * 250_000) for k in range(50)]
    with BagWriter(path) as bag:
        a = bag.add_topic(topics.JOINT_STATES, "sensor_msgs/msg/JointState",
                          qos_profiles=[QosProfile(reliability="best_effort", depth=5)])
        b = bag.add_topic(topics.PLAN_TOPIC, "bezier_leap_msgs/Trajectory",  # short spelling accepted
                          qos_profiles=[QosProfile(durability="transient_local", depth=1)])
        c = bag.add_topic(topics.GROUND_TRUTH, "bezier_leap_msgs/msg/GroundTruth")
        d = bag.add_topic("/note", "std_msgs/msg/String")
        bag.write(b, exact_cdr(traj), T0_NS - 1000)
        for k in range(50):
            bag.write(a, exact_cdr(js[k]), T0_NS + k * 250_000)
            bag.write(c, exact_cdr(gt[k]), T0_NS + k * 250_000 + 1)
        bag.write(d, exact_cdr(String(data="hello ünïcode")), T0_NS + 50 * 250_000)

    # rosbags, typestore from the bag's own (dependency-carrying) definitions
    got = read_rosbags(path)
    by_topic: dict[str, list] = {}
    for topic, stamp, m in got:
        by_topic.setdefault(topic, []).append((stamp, m))
    assert [len(by_topic[t]) for t in (topics.JOINT_STATES, topics.PLAN_TOPIC, topics.GROUND_TRUTH, "/note")] == \
        [50, 1, 50, 1]
    for k, (stamp, m) in enumerate(by_topic[topics.JOINT_STATES]):
        assert stamp == T0_NS + k * 250_000
        assert list(m.name) == list(topics.JOINT_STATE_NAMES)
        np.testing.assert_array_equal(m.position, js[k].position)
        np.testing.assert_array_equal(m.velocity, js[k].velocity)
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == (js[k].header.stamp.sec, js[k].header.stamp.nanosec)
    for k, (_, m) in enumerate(by_topic[topics.GROUND_TRUTH]):
        np.testing.assert_array_equal(m.q, gt[k].q)
        np.testing.assert_array_equal(m.grf_front, gt[k].grf_front)
        assert m.contact_front == gt[k].contact_front
    t_rb = by_topic[topics.PLAN_TOPIC][0][1]
    assert t_rb.task == "leap" and len(t_rb.phases) == 3
    np.testing.assert_array_equal(t_rb.phases[0].grf[1].fz.coefficients, plan.phases[0].grf["front"].fz)
    assert by_topic["/note"][0][1].data == "hello ünïcode"

    # mcap-ros2-support (bezier_leap.bag.read_bag): the Trajectory converts back to the same plan
    decoded = list(read_bag(path))
    assert [m.topic for m in decoded].count(topics.JOINT_STATES) == 50
    tr = [m for m in decoded if m.topic == topics.PLAN_TOPIC][0]
    assert tr.type == "bezier_leap_msgs/msg/Trajectory"
    assert plan_from_msg(tr.msg).to_dict() == sample_dict()
    js_back = [m.msg for m in decoded if m.topic == topics.JOINT_STATES]
    assert [list(m.position) for m in js_back] == [list(m.position) for m in js]

    # the MCAP itself: ros2 profile, ros2msg schemas with dependencies, cdr, channel metadata
    with open(bag.mcap_path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        schemas = {s.name: s for s in summary.schemas.values()}
        text = schemas["sensor_msgs/msg/JointState"].data.decode()
        assert schemas["sensor_msgs/msg/JointState"].encoding == "ros2msg"
        assert "=" * 80 + "\nMSG: std_msgs/Header\n" in text
        assert "=" * 80 + "\nMSG: builtin_interfaces/Time\n" in text
        ttext = schemas["bezier_leap_msgs/msg/Trajectory"].data.decode()
        for dep in ("bezier_leap_msgs/ContactPhase", "bezier_leap_msgs/FootForce", "bezier_leap_msgs/BezierCurve",
                    "bezier_leap_msgs/SolverReport", "std_msgs/Header", "builtin_interfaces/Time"):
            assert ttext.count(f"\nMSG: {dep}\n") == 1, dep
        channels = {c.topic: c for c in summary.channels.values()}
        ch = channels[topics.JOINT_STATES]
        assert ch.message_encoding == "cdr"
        assert yaml.safe_load(ch.metadata["offered_qos_profiles"])[0]["reliability"] == "best_effort"
        assert ch.metadata["topic_type_hash"] == bagmod.type_description_hash("sensor_msgs/msg/JointState")
        assert ch.metadata["topic_type_hash"].startswith("RIHS01_")
        records = list(reader.iter_metadata())
        assert [r.name for r in records] == ["rosbag2"]
        assert records[0].metadata["ROS_DISTRO"] == "jazzy"
        inner = yaml.safe_load(records[0].metadata["serialized_metadata"])
        assert inner["version"] == 9 and inner["message_count"] == 102

    # metadata.yaml: version 9, counts, times, files
    meta = metadata(path)
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap" and meta["ros_distro"] == "jazzy"
    assert meta["relative_file_paths"] == ["run1_0.mcap"]
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    assert counts == {topics.JOINT_STATES: 50, topics.PLAN_TOPIC: 1, topics.GROUND_TRUTH: 50, "/note": 1}
    assert meta["message_count"] == 102
    assert meta["starting_time"]["nanoseconds_since_epoch"] == T0_NS - 1000
    assert meta["duration"]["nanoseconds"] == 50 * 250_000 + 1000
    assert meta["files"][0]["message_count"] == 102
    tm = {t["topic_metadata"]["name"]: t["topic_metadata"] for t in meta["topics_with_message_count"]}
    assert tm[topics.PLAN_TOPIC]["offered_qos_profiles"][0]["durability"] == "transient_local"
    assert tm[topics.PLAN_TOPIC]["type_description_hash"] == bagmod.type_description_hash(
        "bezier_leap_msgs/msg/Trajectory")
    assert tm[topics.JOINT_STATES]["type"] == "sensor_msgs/msg/JointState"
    assert isinstance(meta["custom_data"], dict)


def test_metadata_is_written_at_open_and_topics_right_away(tmp_path):
    path = tmp_path / "early"
    bag = BagWriter(path)
    meta = metadata(path)
    assert meta["version"] == 9 and meta["message_count"] == 0 and meta["topics_with_message_count"] == []
    tid = bag.add_topic("/note", "std_msgs/msg/String")
    assert [t["topic_metadata"]["name"] for t in metadata(path)["topics_with_message_count"]] == ["/note"]
    bag.write(tid, exact_cdr(String(data="x")), T0_NS)
    bag.close()
    assert metadata(path)["message_count"] == 1
    with pytest.raises(BagError, match="closed"):
        bag.write(tid, b"", T0_NS)


def test_unknown_type_is_a_clear_error_and_recording_goes_on(tmp_path):
    path = tmp_path / "unknown"
    with BagWriter(path) as bag:
        tid = bag.add_topic("/note", "std_msgs/msg/String")
        bag.write(tid, exact_cdr(String(data="before")), T0_NS)
        with pytest.raises(UnknownTypeError, match=r"nope_msgs/msg/Nope.*not found"):
            bag.add_topic("/mystery", "nope_msgs/msg/Nope")
        with pytest.raises(UnknownTypeError, match="not a ROS message type"):
            bag.add_topic("/bad", "justaname")
        bag.write(tid, exact_cdr(String(data="after")), T0_NS + 1)
    assert [m.msg.data for m in read_bag(path)] == ["before", "after"]


def _snapshot(path: Path) -> dict[str, tuple[bytes, int]]:
    return {str(p.relative_to(path)): (p.read_bytes(), p.stat().st_mtime_ns) for p in path.rglob("*") if p.is_file()}


def test_existing_bag_path_is_refused_and_left_untouched(tmp_path):
    path = tmp_path / "keep"
    with BagWriter(path) as bag:
        bag.write(bag.add_topic("/note", "std_msgs/msg/String"), exact_cdr(String(data="precious")), T0_NS)
    before = _snapshot(path)
    with pytest.raises(BagExistsError, match=f"{path}.*already exists"):
        BagWriter(path)
    assert _snapshot(path) == before
    assert [m.msg.data for m in read_bag(path)] == ["precious"]


def test_unwritable_directory_is_a_clear_error(tmp_path):
    if os.geteuid() == 0:
        # root ignores directory permissions; sysfs refuses new directories even to root
        target = Path("/sys/bezier_leap_test_bag")
        with pytest.raises(BagError, match=r"cannot create bag directory /sys/bezier_leap_test_bag: .*"
                                           r"\(/sys is not writable\)"):
            BagWriter(target)
        assert not target.exists()
        return
    parent = tmp_path / "readonly"
    parent.mkdir()
    os.chmod(parent, 0o555)
    try:
        with pytest.raises(BagError, match=rf"cannot create bag directory {parent}/bag: .*not writable"):
            BagWriter(parent / "bag")
        assert not (parent / "bag").exists()
    finally:
        os.chmod(parent, 0o755)


class _FullDisk:
    """A file that accepts ``limit`` bytes, then fails like a full disk (ENOSPC)."""

    def __init__(self, path: Path, limit: int) -> None:
        self._f = open(path, "xb")
        self.limit = limit

    def write(self, data) -> int:
        if self._f.tell() + len(data) > self.limit:
            room = max(0, self.limit - self._f.tell())
            self._f.write(bytes(data[:room]))  # a partial write, then the error, like the kernel
            self._f.flush()
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return self._f.write(data)

    def flush(self) -> None:
        self._f.flush()

    def fileno(self) -> int:
        return self._f.fileno()

    def tell(self) -> int:
        return self._f.tell()

    def close(self) -> None:
        self._f.close()


def test_disk_full_is_reported_and_flushed_messages_survive(tmp_path, monkeypatch):
    monkeypatch.setattr(bag_writer, "_open_exclusive", lambda p: _FullDisk(p, 60_000))
    path = tmp_path / "full"
    bag = BagWriter(path, chunk_bytes=4096)
    tid = bag.add_topic(topics.JOINT_STATES, "sensor_msgs/msg/JointState")
    sent = []
    with pytest.raises(BagWriteError) as info:
        for k in range(100_000):
            bag.write(tid, exact_cdr(joint_state(k, T0_NS + k)), T0_NS + k)
            sent.append(k)
            if k % 20 == 19:
                bag.flush()
    msg = str(info.value)
    assert "No space left on device" in msg and str(path) in msg and "bag recover" in msg
    with pytest.raises(BagWriteError):
        bag.close()
    monkeypatch.undo()
    flushed_before = (len(sent) // 20) * 20
    result = recover_bag(path)
    saved = [int(m.msg.position[0]) for m in read_bag(path)]
    assert saved == list(range(len(saved)))  # a prefix, in order, values intact
    assert len(saved) >= flushed_before > 100
    assert result.messages[topics.JOINT_STATES] == len(saved)


def _write_unfinished(path: Path, n: int) -> BagWriter:
    """A bag whose writer is never closed (what a SIGKILL leaves): chunks flushed every 25 messages."""
    bag = BagWriter(path, chunk_bytes=1 << 20)
    tid = bag.add_topic(topics.JOINT_STATES, "sensor_msgs/msg/JointState")
    note = bag.add_topic("/note", "std_msgs/msg/String")
    bag.write(note, exact_cdr(String(data="start")), T0_NS)
    for k in range(n):
        bag.write(tid, exact_cdr(joint_state(k, T0_NS + k * 250_000)), T0_NS + k * 250_000 + 1)
        if k % 25 == 24:
            bag.flush()
    bag.flush()
    return bag


def test_recover_truncated_bag_saves_every_complete_message(tmp_path):
    src = tmp_path / "src"
    bag = _write_unfinished(src, 1000)
    full = bag.mcap_path.read_bytes()
    rng = np.random.default_rng(1)
    # where each message's record ends in the file (the CDR bytes are the end of a message record)
    ends = [full.find(exact_cdr(joint_state(k, T0_NS + k * 250_000))) + len(exact_cdr(joint_state(k, 0)))
            for k in range(1000)]
    assert all(e > 0 for e in ends)
    for cut in sorted(rng.integers(8000, len(full), 4).tolist()) + [len(full)]:
        path = tmp_path / f"cut{cut}"
        path.mkdir()
        (path / "metadata.yaml").write_text((src / "metadata.yaml").read_text())
        (path / bag.mcap_path.name).write_bytes(full[:cut])
        info = bag_info(path)
        assert not info.complete and "recover" in info.format()
        with pytest.raises(BagCorruptError, match="bag recover"):
            list(read_bag(path))
        result = recover_bag(path)
        assert "saved" in result.summary()
        assert (path / (bag.mcap_path.name + ".orig")).read_bytes() == full[:cut]  # original kept
        msgs_back = read_rosbags(path)  # a complete, readable bag now
        ks = [int(m.position[0]) for t, _, m in msgs_back if t == topics.JOINT_STATES]
        assert ks == list(range(len(ks)))
        # exactly the messages that are complete before the cut are saved (also from a cut-off chunk)
        assert ks == [k for k in range(1000) if ends[k] <= cut]
        assert result.messages.get(topics.JOINT_STATES, 0) == len(ks)
        meta = metadata(path)
        assert meta["message_count"] == len(ks) + 1 and meta["version"] == 9
        if cut == len(full):
            assert len(ks) == 1000
        with pytest.raises(BagError, match="exists already"):
            recover_bag(path)  # never overwrites the kept original


def test_recover_and_read_reject_non_mcap_files(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(np.random.default_rng(0).bytes(5000))
    with pytest.raises(BagCorruptError, match=f"{junk}.*not an MCAP file"):
        recover_bag(junk)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["junk.mcap"]  # nothing written or renamed
    with pytest.raises(BagCorruptError, match="not an MCAP file"):
        list(read_bag(junk))
    with pytest.raises(BagCorruptError, match="not an MCAP file"):
        bag_info(junk)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(BagCorruptError, match="is empty"):
        recover_bag(empty)
    with pytest.raises(BagError, match="no such bag"):
        recover_bag(tmp_path / "missing")


# --------------------------------------------------------------------------------------------
# plots


def _expected_grf(plan: Plan, foot: str, axis: str) -> np.ndarray:
    chunks = []
    for k, ph in enumerate(plan.phases):
        tau = np.linspace(0.0, ph.duration, SAMPLES_PER_PHASE)
        g = ph.grf.get(foot)
        chunks.append(bezier.evaluate(getattr(g, axis), tau, ph.duration) if g else np.zeros(SAMPLES_PER_PHASE))
        if k < len(plan.phases) - 1:
            chunks.append([np.nan])
    return np.concatenate(chunks)


def test_plot_plan_writes_figures_of_the_bezier_curves(tmp_path):
    plan = sample_plan()
    figs = plot_plan(plan, tmp_path / "plots")
    assert set(figs) == {"grf", "com", "angles"}
    for d in figs.values():
        assert d.path.is_file() and d.path.stat().st_size > 10_000, d.path
        assert d.boundaries == [0.0, 0.2, 0.36, pytest.approx(0.61)]
    grf = figs["grf"].series
    for foot in ("hind", "front"):
        for axis in ("fx", "fz"):
            s = grf[f"{foot} {axis}/planned"]
            np.testing.assert_allclose(s.y, _expected_grf(plan, foot, axis), equal_nan=True)
            assert np.nanmin(s.x) == 0.0 and np.nanmax(s.x) == pytest.approx(plan.duration)
    # node markers sit on the curves
    ph = plan.phases[1]
    nodes = grf["hind fz/nodes"]
    sel = (nodes.x >= ph.t_start) & (nodes.x <= ph.t_end)
    np.testing.assert_allclose(nodes.y[sel][-3:], bezier.evaluate(ph.grf["hind"].fz, ph.node_t[-3:] - ph.t_start,
                                                                  ph.duration))
    # swing curves: the aerial phase's hind knee Bézier; NaN where the joint is in stance
    sw = figs["angles"].series["q_H2/swing"]
    aerial = plan.phases[2]
    seg = sw.y[-SAMPLES_PER_PHASE:]
    np.testing.assert_allclose(seg, bezier.evaluate(aerial.swing["q_H2"], np.linspace(0, aerial.duration,
                                                                                    SAMPLES_PER_PHASE),
                                                    aerial.duration))
    assert np.all(np.isnan(sw.y[:SAMPLES_PER_PHASE]))
    np.testing.assert_array_equal(figs["angles"].series["q_tor/nodes"].y,
                                  np.concatenate([p.node_q[:, 2] for p in plan.phases]))
    # closed-form CoM: starts each phase at its first node; z'' = (Σ fz)/m - g inside the phase
    from bezier_leap.robot_params import load_robot_params

    p = load_robot_params()
    m, g = p.total_mass, p.gravity
    assert m == pytest.approx(31 / 30 * 1.9)
    com = figs["com"].series
    x, z, t = com["x_com/closed_form"].y, com["z_com/closed_form"].y, com["z_com/closed_form"].x
    for k, ph in enumerate(plan.phases):
        i0 = k * (SAMPLES_PER_PHASE + 1)
        assert (x[i0], z[i0]) == pytest.approx(tuple(ph.node_q[0, :2]), abs=1e-12)
        seg_t, seg_z = t[i0:i0 + SAMPLES_PER_PHASE], z[i0:i0 + SAMPLES_PER_PHASE]
        dt = seg_t[1] - seg_t[0]
        # fourth-order central difference (truncation ~dt^4: far below the tolerance)
        zdd = (-seg_z[4:] + 16 * seg_z[3:-1] - 30 * seg_z[2:-2] + 16 * seg_z[1:-3] - seg_z[:-4]) / (12 * dt ** 2)
        fz = sum(bezier.evaluate(gc.fz, seg_t[2:-2] - ph.t_start, ph.duration) for gc in ph.grf.values()) \
            if ph.grf else 0.0
        np.testing.assert_allclose(zdd, fz / m - g, atol=1e-5 * max(1.0, np.max(np.abs(fz / m - g))))
    assert any("m = 1.963333" in n for n in figs["com"].notes)


def test_plot_rejects_corrupt_and_truncated_input(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(np.random.default_rng(2).bytes(3000))
    with pytest.raises(BagCorruptError, match=f"{junk}.*not an MCAP file"):
        plot_path(junk, tmp_path / "out")
    bad_json = tmp_path / "plan.json"
    bad_json.write_text('{"format": "bezier_leap/plan@1", "task": ')
    with pytest.raises(PlotError, match=f"{bad_json}.*not valid JSON"):
        plot_path(bad_json)
    src = tmp_path / "unfinished"
    _write_unfinished(src, 100)
    with pytest.raises(BagCorruptError, match="unfinished.*bag recover"):
        plot_path(src, tmp_path / "out2")
    with pytest.raises(PlotError, match="no such file"):
        plot_path(tmp_path / "nothing")


def test_cli_bag_info_recover_and_plot(tmp_path):
    src = tmp_path / "cli_bag"
    _write_unfinished(src, 60)
    sample_plan().save(tmp_path / "plan.json")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    code = "import sys\nfrom bezier_leap import cli\nsys.exit(cli.main(sys.argv[1:]))\n"

    def run(*args):
        r = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=env,
                           cwd=str(tmp_path), timeout=120)
        return r.returncode, r.stdout + r.stderr

    rc, out = run("bag", "info", str(src))
    assert rc == 0 and "UNFINISHED" in out and "/joint_states" in out and "60 msgs" in out, out
    rc, out = run("bag", "recover", str(src))
    assert rc == 0 and "saved 61 messages" in out and "/joint_states: 60" in out, out
    rc, out = run("bag", "info", str(src))
    assert rc == 0 and "complete" in out, out
    rc, out = run("bag", "recover", str(tmp_path / "plan.json"))
    assert rc == 2 and "not an MCAP file" in out, out
    rc, out = run("plot", str(tmp_path / "plan.json"), "--out", str(tmp_path / "pp"))
    assert rc == 0 and (tmp_path / "pp" / "grf.png").is_file(), out
    rc, out = run("record", "--help")
    assert rc == 0 and "--seconds" in out, out


# --------------------------------------------------------------------------------------------
# the recorder node over real DDS


@pytest.fixture
def ros_node():
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("bag_test_publisher", context=ctx)
    yield node
    node.destroy_node()
    rclpy.shutdown(context=ctx)


def _wait_subscribed(node, pubs, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if all(p.get_subscription_count() >= 1 for p in pubs):
            time.sleep(0.3)  # matching completes on the recorder's side too
            return
        time.sleep(0.05)
    missing = [p.topic_name for p in pubs if not p.get_subscription_count()]
    raise AssertionError(f"recorder did not subscribe to {missing}")


def _latched_qos():
    from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy

    return QoSProfile(depth=1, reliability=QoSReliabilityPolicy.RELIABLE,
                      durability=QoSDurabilityPolicy.TRANSIENT_LOCAL)


@pytest.mark.ros
def test_recorder_records_stack_topics_and_plots_the_run(ros_process, ros_node, tmp_path):
    from rclpy.qos import qos_profile_sensor_data

    node = ros_node
    plan = sample_plan()
    # the plan is latched and published before the recorder exists: transient local delivers it
    traj_pub = node.create_publisher(msgs.Trajectory, topics.PLAN_TOPIC, _latched_qos())
    traj_pub.publish(plan_to_msg(plan, msgs))
    js_pub = node.create_publisher(JointState, topics.JOINT_STATES, qos_profile_sensor_data)
    gt_pub = node.create_publisher(msgs.GroundTruth, topics.GROUND_TRUTH, 100)
    cs_pub = node.create_publisher(msgs.ControllerState, topics.CONTROLLER_STATE, 100)
    path = tmp_path / "run"
    try:
        import foxglove  # noqa: F401
        live = ["--live-view", "0"]  # and stream to a Foxglove WebSocket on any free loopback port
    except ImportError:
        live = []
    rec = ros_process([*RECORDER, "--out", str(path), *live], name="recorder")  # default: the stack's topics
    rec.wait_for_output("[recorder] recording to", timeout=30)
    _wait_subscribed(node, [js_pub, gt_pub, cs_pub, traj_pub])
    rec.wait_for_output(f"subscribed {topics.PLAN_TOPIC}", timeout=10)
    n, dt_ns = 800, 2_000_000  # 500 Hz for 1.6 s; synthetic sim-time stamps T0 + k * 2 ms
    t_start = time.perf_counter()
    for k in range(n):
        stamp = T0_NS + k * dt_ns
        js_pub.publish(joint_state(k, stamp))
        gt_pub.publish(ground_truth(k, stamp))
        if k % 10 == 0:
            cs = msgs.ControllerState()
            cs.header.stamp.sec, cs.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            # the plan starts at k = 100; before that the controller is idle
            cs.mode = "running" if k >= 100 else "idle"
            cs.plan_time = max(0.0, (k - 100) * dt_ns * 1e-9)
            cs.period_p99_us, cs.period_max_us, cs.rate_hz_mean = 250.0 + k * 0.01, 300.0 + k * 0.1, 4000.0
            cs_pub.publish(cs)
        delay = t_start + (k + 1) * 0.002 - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    time.sleep(0.5)
    if live:
        # a viewer that connects after the plan was published still gets it (latched topic)
        import re

        url = re.search(r"live view: (ws://127\.0\.0\.1:\d+)", rec.output()).group(1)
        with _fox_client(url) as ws:
            chans = _fox_subscribe(ws, [topics.PLAN_TOPIC])
            [(sub, _, payload)] = _fox_messages(ws, 1)
            assert chans[sub]["topic"] == topics.PLAN_TOPIC
            assert plan_from_msg(deserialize_message(payload, msgs.Trajectory)).to_dict() == sample_dict()
    rc = rec.stop()
    log = rec.log_path.read_text()
    assert rc == 0 and "[recorder] bag closed" in log, log

    got = read_rosbags(path)
    gt_back = [m for t, _, m in got if t == topics.GROUND_TRUTH]
    assert len(gt_back) == n  # reliable: every message
    for k, m in enumerate(gt_back):
        ref = ground_truth(k, T0_NS + k * dt_ns)
        np.testing.assert_array_equal(m.q, ref.q)
        np.testing.assert_array_equal(m.grf_hind, ref.grf_hind)
        assert m.contact_front == ref.contact_front
    js_back = [m for t, _, m in got if t == topics.JOINT_STATES]
    ks = [int(m.position[0]) for m in js_back]
    assert ks == sorted(set(ks)) and len(ks) >= 0.95 * n  # best effort: in order, no duplicates
    for m in js_back:
        k = int(m.position[0])
        np.testing.assert_array_equal(m.position, joint_state(k, 0).position)
        assert m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec == T0_NS + k * dt_ns
    traj_back = [m for m in read_bag(path, topics=[topics.PLAN_TOPIC])]
    assert len(traj_back) == 1 and plan_from_msg(traj_back[0].msg).to_dict() == sample_dict()
    meta = metadata(path)
    tm = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    assert tm[topics.GROUND_TRUTH]["message_count"] == n
    assert tm[topics.PLAN_TOPIC]["topic_metadata"]["offered_qos_profiles"][0]["durability"] == "transient_local"
    assert tm[topics.JOINT_STATES]["topic_metadata"]["offered_qos_profiles"][0]["reliability"] == "best_effort"
    assert tm[topics.GROUND_TRUTH]["topic_metadata"]["type_description_hash"] == \
        bagmod.type_description_hash("bezier_leap_msgs/msg/GroundTruth")
    # ... and /diagnostics: the recorder's own report (the stack's nodes would add theirs)
    assert set(tm) == {topics.PLAN_TOPIC, topics.JOINT_STATES, topics.GROUND_TRUTH, topics.CONTROLLER_STATE,
                       topics.DIAGNOSTICS}
    diag = [m for m in read_bag(path, topics=[topics.DIAGNOSTICS])]
    assert diag and any(st.name == "recorder: bag" for d in diag for st in d.msg.status)

    # plots from the recorded run: executed data on plan time (t = 0 at k = 100), plan from the bag
    figs = plot_bag(path, tmp_path / "plots")
    assert {"grf", "com", "angles", "controller"} <= set(figs)
    for d in figs.values():
        assert d.path.stat().st_size > 10_000
    ex = figs["grf"].series["hind fz/executed"]
    np.testing.assert_allclose(ex.x, (np.arange(n) - 100) * dt_ns * 1e-9, atol=1e-9)
    np.testing.assert_allclose(ex.y, [ground_truth(k, 0).grf_hind[1] for k in range(n)])
    np.testing.assert_allclose(figs["grf"].series["front fz/planned"].y, _expected_grf(plan, "front", "fz"),
                               equal_nan=True)
    com = figs["com"].series["z_com/executed"]
    np.testing.assert_allclose(com.y, [ground_truth(k, 0).q[1] for k in range(n)])
    tor = figs["angles"].series["q_tor/executed"]  # from /joint_states torso_pitch
    np.testing.assert_allclose(tor.x, (np.array(ks) - 100) * dt_ns * 1e-9, atol=1e-9)
    np.testing.assert_allclose(tor.y, -0.2)
    win = figs["controller"].series["window/p99"]
    np.testing.assert_allclose(win.y, [250.0 + k * 0.01 for k in range(0, n, 10)])


def _child_pid(pid: int) -> int:
    """The command that `timeout` (RosProcess) runs: its only child (found through /proc)."""
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        for stat in Path("/proc").glob("[0-9]*/stat"):
            try:
                ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            if ppid == pid:
                return int(stat.parent.name)
        time.sleep(0.05)
    raise AssertionError(f"no child of {pid}")


@pytest.mark.ros
def test_sigkilled_recorder_leaves_a_recoverable_bag(ros_process, ros_node, tmp_path):
    from rclpy.qos import QoSProfile

    node = ros_node
    pub = node.create_publisher(JointState, topics.JOINT_STATES, QoSProfile(depth=1000))
    path = tmp_path / "killed"
    rec = ros_process([*RECORDER, "--out", str(path), "--topics", topics.JOINT_STATES], name="recorder_kill")
    rec.wait_for_output("[recorder] recording to", timeout=30)
    _wait_subscribed(node, [pub])
    sent: list[tuple[int, int]] = []  # (k, wall time published [ns])
    t_start = time.perf_counter()
    k = 0
    while time.perf_counter() - t_start < 2.0:  # 1 kHz for 2 s
        now = time.time_ns()
        pub.publish(joint_state(k, now))
        sent.append((k, now))
        k += 1
        delay = t_start + k * 0.001 - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    kill_ns = time.time_ns()
    os.kill(_child_pid(rec.proc.pid), signal.SIGKILL)  # the recorder itself, not the timeout wrapper
    rec.proc.wait(10)
    assert "bag closed" not in rec.output()

    info = bag_info(path)
    assert not info.complete
    with pytest.raises(BagCorruptError, match="bag recover"):
        list(read_bag(path))
    result = recover_bag(path)
    back = [m for m in read_bag(path)]
    ks = [int(m.msg.position[0]) for m in back]
    assert ks == list(range(len(ks)))  # reliable, in order, nothing duplicated
    for m in back:
        k = int(m.msg.position[0])
        np.testing.assert_array_equal(m.msg.position, joint_state(k, 0).position)
        assert m.msg.header.stamp.sec * 1_000_000_000 + m.msg.header.stamp.nanosec == sent[k][1]
    old = [k for k, t in sent if t <= kill_ns - 500_000_000]
    assert len(old) > 1000
    assert len(ks) >= len(old)  # everything older than 0.5 s before the kill survived
    assert result.messages[topics.JOINT_STATES] == len(ks)
    assert metadata(path)["message_count"] == len(ks)


@pytest.mark.ros
def test_recorder_refuses_an_existing_bag_path(ros_process, tmp_path):
    path = tmp_path / "exists"
    with BagWriter(path) as bag:
        bag.write(bag.add_topic("/note", "std_msgs/msg/String"), exact_cdr(String(data="keep me")), T0_NS)
    before = _snapshot(path)
    rec = ros_process([*RECORDER, "--out", str(path)], name="recorder_exists")
    rc = rec.proc.wait(60)
    out = rec.output()
    assert rc == 2, out
    assert f"bag path {path} already exists" in out, out
    assert _snapshot(path) == before


# --------------------------------------------------------------------------------------------
# live view (Foxglove WebSocket on loopback)


def _fox_client(url: str):
    sync_client = pytest.importorskip("websockets.sync.client")
    return sync_client.connect(url, subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"], open_timeout=10)


def _fox_subscribe(ws, topics_wanted: list[str], timeout: float = 10.0) -> dict[int, dict]:
    """Read serverInfo/advertise until all topics are advertised; subscribe (subscription id =
    channel id). Returns {channel id: channel}."""
    import json

    seen: dict[str, dict] = {}
    deadline = time.monotonic() + timeout
    while not all(t in seen for t in topics_wanted):
        msg = ws.recv(timeout=max(0.1, deadline - time.monotonic()))
        if isinstance(msg, str) and json.loads(msg).get("op") == "advertise":
            for ch in json.loads(msg)["channels"]:
                seen[ch["topic"]] = ch
    chans = {seen[t]["id"]: seen[t] for t in topics_wanted}
    ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": cid, "channelId": cid} for cid in chans]}))
    return chans


def _fox_messages(ws, n: int, timeout: float = 10.0) -> list[tuple[int, int, bytes]]:
    """(subscription id, log time [ns], payload) of the next n binary message-data frames."""
    import struct

    out = []
    deadline = time.monotonic() + timeout
    while len(out) < n:
        msg = ws.recv(timeout=max(0.1, deadline - time.monotonic()))
        if isinstance(msg, bytes) and msg[0] == 0x01:
            sub_id, log_time = struct.unpack_from("<IQ", msg, 1)
            out.append((sub_id, log_time, msg[13:]))
    return out


def test_live_view_streams_cdr_with_ros2msg_schemas_and_resends_latched():
    pytest.importorskip("foxglove")
    from bezier_leap.live_view import LiveView, LiveViewError

    with pytest.raises(LiveViewError, match="not a loopback address"):
        LiveView(port=0, host="0.0.0.0")
    plan_bytes = exact_cdr(plan_to_msg(sample_plan(), msgs))
    with LiveView(port=0) as live:
        assert live.url.startswith("ws://127.0.0.1:")
        live.add_topic(topics.PLAN_TOPIC, "bezier_leap_msgs/msg/Trajectory", latched=True)
        live.add_topic(topics.JOINT_STATES, "sensor_msgs/msg/JointState")
        live.log(topics.PLAN_TOPIC, plan_bytes, T0_NS)  # before any client: kept for late joiners
        with _fox_client(live.url) as ws:
            chans = _fox_subscribe(ws, [topics.PLAN_TOPIC, topics.JOINT_STATES])
            by_topic = {c["topic"]: c for c in chans.values()}
            assert by_topic[topics.PLAN_TOPIC]["encoding"] == "cdr"
            assert by_topic[topics.PLAN_TOPIC]["schemaEncoding"] == "ros2msg"
            assert by_topic[topics.PLAN_TOPIC]["schema"] == bagmod.message_definition("bezier_leap_msgs/msg/Trajectory")
            [(sub, stamp, payload)] = _fox_messages(ws, 1)
            assert chans[sub]["topic"] == topics.PLAN_TOPIC and stamp == T0_NS
            assert plan_from_msg(deserialize_message(payload, msgs.Trajectory)).to_dict() == sample_dict()
            time.sleep(0.2)
            js = [exact_cdr(joint_state(k, T0_NS + k)) for k in range(5)]
            for k, data in enumerate(js):
                live.log(topics.JOINT_STATES, data, T0_NS + k)
            got = _fox_messages(ws, 5)
            assert [p for _, _, p in got] == js and [t for _, t, _ in got] == [T0_NS + k for k in range(5)]
