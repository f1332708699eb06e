"""Bags as untrusted input: crafted metadata.yaml, corrupt and truncated MCAP, compression bombs,
planted symlinks at temporary names, and the recorder's bounded backlog. Every bad input is
refused with one line (a BagError; exit code 2 from the CLI), never a traceback, and nothing
that was recorded is lost."""
from __future__ import annotations

import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import ROOT

from bezier_leap.bag import BagError, BagMetadataError, BagWriteError, BagWriter, bag_info, read_bag, recover_bag
from bezier_leap.bag.format import MAX_CHUNK_BYTES, OP_CHUNK
from bezier_leap.bag.scanner import scan_mcap
from bezier_leap.bag.writer import McapFile

T0_NS = 1_700_000_000_000_000_000
CLI = "import sys\nfrom bezier_leap import cli\nsys.exit(cli.main(sys.argv[1:]))\n"


def string_cdr(text: str) -> bytes:
    """CDR (little endian) of a std_msgs/String: encapsulation header, length with NUL, bytes."""
    raw = text.encode() + b"\x00"
    return b"\x00\x01\x00\x00" + struct.pack("<I", len(raw)) + raw


def make_bag(path: Path, n: int = 60, compression: str = "none", finish: bool = True,
             chunk_bytes: int = 1 << 20) -> BagWriter:
    """A bag with ``n`` /note messages, flushed every 20; closed unless ``finish`` is false
    (what a SIGKILLed recorder leaves)."""
    bag = BagWriter(path, compression=compression, chunk_bytes=chunk_bytes)
    tid = bag.add_topic("/note", "std_msgs/msg/String")
    for k in range(n):
        bag.write(tid, string_cdr(f"message {k:05d} " + "x" * 200), T0_NS + k * 1000)
        if k % 20 == 19:
            bag.flush()
    if finish:
        bag.close()
    else:
        bag.flush()
    return bag


def snapshot(path: Path) -> dict[str, bytes]:
    """Every file (and symlink target name) under ``path``: what must stay untouched."""
    out = {}
    for p in sorted(path.rglob("*")):
        key = str(p.relative_to(path))
        out[key] = os.readlink(p).encode() if p.is_symlink() else p.read_bytes() if p.is_file() else b"<dir>"
    return out


def run_cli(*args: str, cwd: Path) -> tuple[int, str]:
    r = subprocess.run([sys.executable, "-c", CLI, *args], capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)), cwd=str(cwd))
    return r.returncode, r.stdout + r.stderr


def chunk_offsets(data: bytes) -> list[int]:
    """Byte offsets of the top-level chunk records of an MCAP file."""
    out, i = [], 8
    while i + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, i)
        if op == OP_CHUNK:
            out.append(i)
        i += 9 + length
    return out


# --------------------------------------------------------------------------------------------
# metadata.yaml


def _valid_meta(path: Path) -> dict:
    return yaml.safe_load((path / "metadata.yaml").read_text())


def _qos_depth_abc(m: dict) -> str:
    m["rosbag2_bagfile_information"]["topics_with_message_count"][0]["topic_metadata"][
        "offered_qos_profiles"] = [{"history": "keep_last", "depth": "abc"}]
    return yaml.safe_dump(m)


def _qos_v8_string(m: dict) -> str:
    # versions <= 8 store the profiles as a YAML string: it is parsed and checked the same way
    m["rosbag2_bagfile_information"]["topics_with_message_count"][0]["topic_metadata"][
        "offered_qos_profiles"] = "- history: 1\n  depth: [1, 2]\n"
    return yaml.safe_dump(m)


def _set(key: str, value) -> "callable":
    def f(m: dict) -> str:
        m["rosbag2_bagfile_information"][key] = value
        return yaml.safe_dump(m)
    return f


def _billion_laughs(m: dict) -> str:
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, 10)]
    return "rosbag2_bagfile_information:\n  custom_data:\n" + "".join(f"    {x}\n" for x in lines)


CRAFTED_METADATA = [
    ("qos depth abc", _qos_depth_abc, r"topics_with_message_count\[0\]\.topic_metadata\.offered_qos_profiles\[0\]"
                                      r"\.depth: expected an integer"),
    ("qos v8 string, depth a list", _qos_v8_string, r"offered_qos_profiles: offered_qos_profiles\[0\]\.depth"),
    ("deep nesting", lambda m: "rosbag2_bagfile_information:\n  custom_data: " + "[" * 5000 + "]" * 5000 + "\n",
     "nested deeper than 32 levels"),
    ("file list not a list", _set("relative_file_paths", 5), r"relative_file_paths: expected a list, got int 5"),
    ("file name not a string", _set("relative_file_paths", [{"a": 1}]), r"relative_file_paths\[0\]: expected a string"),
    ("custom_data a list", _set("custom_data", [1, 2]), "custom_data: expected a mapping"),
    ("custom_data nested", _set("custom_data", {"a": {"b": 1}}), "custom_data: keys and values must be scalars"),
    ("topics a mapping", _set("topics_with_message_count", {"a": 1}), "topics_with_message_count: expected a list"),
    ("count a string", _set("message_count", "many"), "message_count: expected an integer"),
    ("count 1e400", lambda m: _set("message_count", 0)(m).replace("message_count: 0", "message_count: 1.0e+400"),
     "message_count: expected an integer"),
    ("count 2**70", _set("message_count", 2 ** 70), "message_count: expected an integer"),
    ("count of 5000 digits", lambda m: _set("message_count", 0)(m).replace("message_count: 0",
                                                                            "message_count: " + "9" * 5000),
     "unusable YAML value"),
    ("duration a string", _set("duration", {"nanoseconds": "long"}), r"duration\.nanoseconds: expected an integer"),
    ("alias bomb", _billion_laughs, "YAML anchors are not accepted"),
    ("python tag", lambda m: "rosbag2_bagfile_information: !!python/object/apply:os.system ['true']\n",
     "YAML tags are not accepted"),
    ("binary tag", lambda m: "rosbag2_bagfile_information:\n  ros_distro: !!binary aGVsbG8=\n",
     "YAML tags are not accepted"),
    ("not a mapping", lambda m: "- 1\n- 2\n", "not a rosbag2 metadata file"),
    ("syntax error", lambda m: "rosbag2_bagfile_information: {a: [\n", "not valid YAML"),
    ("not UTF-8", lambda m: b"rosbag2_bagfile_information: \xff\xfe\n", "not UTF-8"),
    ("larger than the cap", lambda m: "#" * (16 * 1024 * 1024 + 10), "larger than 16777216 bytes"),
]


@pytest.mark.parametrize("name,craft,message", CRAFTED_METADATA, ids=[c[0] for c in CRAFTED_METADATA])
def test_crafted_metadata_is_refused_naming_the_field_and_nothing_is_touched(tmp_path, name, craft, message):
    path = tmp_path / "bag"
    make_bag(path, finish=False)
    text = craft(_valid_meta(path))
    (path / "metadata.yaml").write_bytes(text if isinstance(text, bytes) else text.encode())
    before = snapshot(path)
    with pytest.raises(BagMetadataError, match=message) as err:
        bag_info(path)
    assert "\n" not in str(err.value) and str(path / "metadata.yaml") in str(err.value)
    with pytest.raises(BagMetadataError, match=message) as err:
        recover_bag(path)
    assert "move metadata.yaml away" in str(err.value)
    with pytest.raises(BagMetadataError, match=message):
        list(read_bag(path))
    assert snapshot(path) == before  # nothing written, renamed or removed


def test_cli_refuses_crafted_metadata_with_one_line_and_exit_code_2(tmp_path):
    path = tmp_path / "bag"
    make_bag(path, finish=False)
    good = _valid_meta(path)
    for craft, message in ((_qos_depth_abc, ".depth: expected an integer"),
                           (CRAFTED_METADATA[2][1], "nested deeper than 32 levels"),
                           (_billion_laughs, "YAML anchors are not accepted")):
        (path / "metadata.yaml").write_text(craft(yaml.safe_load(yaml.safe_dump(good))))
        before = snapshot(path)
        for action in ("info", "recover"):
            rc, out = run_cli("bag", action, str(path), cwd=tmp_path)
            assert rc == 2, out
            assert out.count("\n") == 1 and out.startswith("error: ") and message in out, out
            assert "Traceback" not in out
        assert snapshot(path) == before
    # the way out the message names: without metadata.yaml the MCAP alone is recovered
    (path / "metadata.yaml").unlink()
    rc, out = run_cli("bag", "recover", str(path), cwd=tmp_path)
    assert rc == 0 and "saved 60 messages" in out, out


def test_malformed_qos_in_an_mcap_channel_is_recorded_as_unknown(tmp_path):
    # the channel's QoS text is informational: unreadable, it is "unknown", and the data is kept
    f = tmp_path / "odd.mcap"
    out = McapFile(f, 1 << 20, "none")
    cid = out.add_channel("/odd", "std_msgs/msg/String", "ros2msg", b"string data\n", "cdr",
                          {"offered_qos_profiles": "- depth: abc\n", "topic_type_hash": ""})
    out.write(cid, string_cdr("hello"), T0_NS, T0_NS, 0)
    out.flush()
    for complete in (False, True):   # scanned front to back, then from the summary
        if complete:
            out.finish({})
        info = bag_info(f)
        assert [(t.name, t.message_count, t.offered_qos_profiles) for t in info.topics] == [("/odd", 1, [])]
        assert "qos unknown" in info.format()
    result = recover_bag(f)
    assert result.messages == {"/odd": 1}
    assert [m.msg.data for m in read_bag(f)] == ["hello"]


# --------------------------------------------------------------------------------------------
# MCAP chunks: compression caps, corrupt and truncated data


def _patch_usize(data: bytearray, offset: int, value: int) -> None:
    # chunk record: opcode, length, message_start_time, message_end_time, uncompressed_size, ...
    struct.pack_into("<Q", data, offset + 9 + 16, value)


def _chunk(path: Path, k: int = 1) -> tuple[Path, bytearray, int]:
    """The bag's MCAP file, its bytes and the offset of chunk ``k``. The first chunk also holds
    the schema and channel records, so the tests damage the second one (20 messages)."""
    f = next(path.glob("*.mcap"))
    data = bytearray(f.read_bytes())
    return f, data, chunk_offsets(bytes(data))[k]


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
@pytest.mark.parametrize("finish", [False, True], ids=["unfinished", "complete"])
def test_compressed_chunk_over_the_declared_size_or_the_cap_is_refused(tmp_path, compression, finish):
    cases = {
        # a chunk that claims more than the cap: refused before decompressing anything
        "declares 2**40": (1 << 40, f"declares {1 << 40} uncompressed bytes, more than the cap of {MAX_CHUNK_BYTES}"),
        # a bomb: the compressed data expands beyond the size the chunk declares; the output is
        # cut at the declared size + 1 (zstd's own content-size field is not trusted)
        "expands beyond 1000": (1000, "decompresses to more than its declared 1000 bytes"),
    }
    for name, (usize, why) in cases.items():
        path = tmp_path / f"{name.replace(' ', '_')}"
        make_bag(path, compression=compression, finish=finish)
        f, data, off = _chunk(path)
        _patch_usize(data, off, usize)
        f.write_bytes(bytes(data))
        info = bag_info(path)
        if not finish:  # a complete file is summarized from its index; it decompresses nothing
            assert any(why in p for p in info.problems), info.problems
            assert info.message_count == 40  # the other two chunks of 20 messages are counted
        with pytest.raises(BagError, match="refused: it " + why.split(" ", 1)[0]):
            list(read_bag(path))
        result = recover_bag(path)
        assert any(why in n for n in result.notes), result.notes
        assert result.messages == {"/note": 40}
        assert (path / (f.name + ".orig")).read_bytes() == bytes(data)  # the original is kept
        assert len(list(read_bag(path))) == 40


def test_lz4_chunk_had_no_cap_and_now_has_one(tmp_path):
    # lz4 used to be decompressed with no bound at all: an lz4 frame of a few KB that expands to
    # 8 MB inside a chunk that declares 100 bytes is refused at 101 bytes of output
    import lz4.frame

    path = tmp_path / "bag"
    make_bag(path, compression="lz4", finish=False)
    f, data, off = _chunk(path)
    bomb = lz4.frame.compress(b"\x00" * (8 << 20))
    assert len(bomb) < 64 * 1024
    head = bytes(data[off + 9:off + 9 + 28])            # start, end, usize, crc
    name = struct.pack("<I", 3) + b"lz4"
    body = bytearray(head + name + struct.pack("<Q", len(bomb)) + bomb)
    struct.pack_into("<Q", body, 16, 100)               # declared uncompressed size
    struct.pack_into("<I", body, 24, 0)                 # no CRC
    f.write_bytes(bytes(data[:off]) + struct.pack("<BQ", OP_CHUNK, len(body)) + bytes(body))
    scan = scan_mcap(f)
    assert scan.notes == ["a chunk was dropped: it decompresses to more than its declared 100 bytes"]
    rc, out = run_cli("bag", "recover", str(path), cwd=tmp_path)
    assert rc == 0 and "decompresses to more than its declared 100 bytes" in out, out


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_unknown_compression_and_corrupt_compressed_data_drop_the_chunk_with_a_note(tmp_path, compression):
    for case in ("unknown", "corrupt", "cut"):
        path = tmp_path / case
        make_bag(path, compression=compression, finish=False)
        f, data, off = _chunk(path)
        if case == "unknown":
            i = data.index(compression.encode(), off)
            data[i:i + len(compression)] = b"x" * len(compression)
            why = "is not supported"
        elif case == "corrupt":
            length = struct.unpack_from("<Q", data, off + 1)[0]
            end = off + 9 + length
            data[end - 40:end - 8] = bytes(32)   # zero a run inside the compressed payload
            why = "could not be decompressed"
        else:
            length = struct.unpack_from("<Q", data, off + 1)[0]
            data = data[:off + 9 + length // 2]  # the file ends inside a compressed chunk
            why = "cannot be salvaged"
        f.write_bytes(bytes(data))
        info = bag_info(path)
        assert not info.complete
        result = recover_bag(path)
        assert any(why in n for n in result.notes), result.notes
        # the damaged chunk is dropped, the two others are saved (a cut-off one is the last)
        assert result.messages == {"/note": 40 if case != "cut" else 20}, result.messages
        assert len(list(read_bag(path))) == result.messages["/note"]   # complete and readable now


def test_records_longer_than_the_cap_are_stepped_over_not_read(tmp_path):
    path = tmp_path / "bag"
    make_bag(path, n=60, finish=False)
    f = next(path.glob("*.mcap"))
    scan = scan_mcap(f, max_chunk_bytes=1024)   # each chunk of 20 messages is longer than this
    assert scan.counts == {} and len(scan.notes) == 3
    assert all("longer than the cap of 2048 bytes and was skipped" in n for n in scan.notes)
    assert sum(scan_mcap(f).counts.values()) == 60


def test_corrupted_bags_never_raise_anything_but_bag_errors(tmp_path):
    """Random damage (bit flips, length fields set to huge values, truncation) to an unfinished
    and to a complete bag, compressed or not: bag_info, recover_bag and read_bag either work or
    raise BagError — never another exception."""
    rng = np.random.default_rng(12)
    sources = []
    for compression in ("none", "zstd", "lz4"):
        for finish in (False, True):
            src = tmp_path / f"src_{compression}_{finish}"
            make_bag(src, n=45, compression=compression, finish=finish, chunk_bytes=2048)
            sources.append(src)
    tried = 0
    for k in range(150):
        src = sources[k % len(sources)]
        f0 = next(src.glob("*.mcap"))
        data = bytearray(f0.read_bytes())
        kind = k % 3
        if kind == 0:
            for i in rng.integers(8, len(data), 6):
                data[i] ^= 1 << int(rng.integers(0, 8))
        elif kind == 1:
            i = int(rng.integers(8, len(data) - 8))
            data[i:i + 8] = struct.pack("<Q", int(rng.choice([2 ** 63, 2 ** 40, 2 ** 32 - 1, 0])))
        else:
            data = data[:int(rng.integers(8, len(data)))]
        path = tmp_path / f"case{k}"
        path.mkdir()
        (path / "metadata.yaml").write_bytes((src / "metadata.yaml").read_bytes())
        (path / f0.name).write_bytes(bytes(data))
        for op in (lambda p: bag_info(p).format(), lambda p: list(read_bag(p)), recover_bag,
                   lambda p: list(read_bag(p))):
            try:
                op(path)
            except BagError as exc:
                assert "\n" not in str(exc), str(exc)
            tried += 1
    assert tried == 600


# --------------------------------------------------------------------------------------------
# temporary files: O_EXCL|O_NOFOLLOW in the bag directory


@pytest.mark.parametrize("dangling", [False, True], ids=["to a file", "dangling"])
def test_planted_symlink_at_metadata_tmp_is_refused_while_recording(tmp_path, dangling):
    victim = tmp_path / "victim.txt"
    if not dangling:
        victim.write_text("do not touch")
    path = tmp_path / "bag"
    bag = BagWriter(path)
    tid = bag.add_topic("/note", "std_msgs/msg/String")
    bag.write(tid, string_cdr("before"), T0_NS)
    bag.flush()
    link = path / "metadata.yaml.tmp"
    link.symlink_to(victim)
    with pytest.raises(BagWriteError, match=r"metadata\.yaml\.tmp: is a symbolic link; refusing to follow it "
                                            r"\(ELOOP\)\. The 1 messages flushed"):
        bag.add_topic("/other", "std_msgs/msg/String")   # rewrites metadata.yaml at once
    with pytest.raises(BagWriteError):
        bag.close()
    assert link.is_symlink()
    assert (victim.read_text() == "do not touch") if not dangling else not victim.exists()
    # recovery refuses too, before changing anything; without the link nothing was lost
    before = snapshot(path)
    with pytest.raises(BagError, match=r"metadata\.yaml\.tmp: is a symbolic link.*nothing was changed"):
        recover_bag(path)
    assert snapshot(path) == before
    link.unlink()
    assert recover_bag(path).messages == {"/note": 1}
    assert [m.msg.data for m in read_bag(path)] == ["before"]
    assert (victim.read_text() == "do not touch") if not dangling else not victim.exists()


def test_planted_symlink_at_the_recovery_temp_file_is_refused(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("do not touch")
    path = tmp_path / "bag"
    make_bag(path, finish=False)
    (path / "bag_0.mcap.recovering").symlink_to(victim)
    before = snapshot(path)
    rc, out = run_cli("bag", "recover", str(path), cwd=tmp_path)
    assert rc == 2 and out.count("\n") == 1 and "bag_0.mcap.recovering: is a symbolic link" in out, out
    assert snapshot(path) == before and victim.read_text() == "do not touch"


def test_leftover_regular_temp_files_of_a_killed_process_are_replaced(tmp_path):
    # a process killed between creating a temporary file and renaming it leaves a regular file:
    # that is ours, and is replaced (only links and special files are refused)
    path = tmp_path / "bag"
    make_bag(path, finish=False)
    (path / "metadata.yaml.tmp").write_text("half a metadata")
    (path / "bag_0.mcap.recovering").write_bytes(b"half a recovery")
    assert recover_bag(path).messages == {"/note": 60}
    assert not (path / "metadata.yaml.tmp").exists() and not (path / "bag_0.mcap.recovering").exists()
    (path / "bag_0.mcap.orig").unlink()
    os.mkfifo(path / "metadata.yaml.tmp")   # not ours: never opened (a FIFO would block)
    with pytest.raises(BagError, match=r"metadata\.yaml\.tmp: exists and is not a regular file"):
        recover_bag(path)


def test_fsync_mode_writes_the_same_bag(tmp_path):
    # fsync (file, then directory after each rename) changes durability, not content
    for fsync in (False, True):
        path = tmp_path / f"fsync_{fsync}"
        with BagWriter(path, fsync=fsync) as bag:
            tid = bag.add_topic("/note", "std_msgs/msg/String")
            for k in range(30):
                bag.write(tid, string_cdr(f"m{k}"), T0_NS + k)
                bag.flush()
        assert [m.msg.data for m in read_bag(path)] == [f"m{k}" for k in range(30)]
        assert sorted(p.name for p in path.iterdir()) == sorted(["metadata.yaml", f"fsync_{fsync}_0.mcap"])


# --------------------------------------------------------------------------------------------
# the recorder's writer backlog


def test_recorder_backlog_is_bounded_in_bytes_and_by_count_and_drops_are_counted(tmp_path):
    pytest.importorskip("rclpy")
    from recorder.node import _Writer

    bag = BagWriter(tmp_path / "bag")
    tid = bag.add_topic("/note", "std_msgs/msg/String")
    w = _Writer(bag, max_backlog=1000, max_backlog_bytes=1 << 20)
    callback = w.make_callback(tid, with_info=False)
    big = string_cdr("x" * 100_000)
    # the writer thread is not started, so nothing drains: the callback must still return at
    # once for every message (it never waits) and keep at most 1 MiB
    for _ in range(30):
        callback(big)
    assert len(w.queue) == 10 and w.backlog_bytes == 10 * len(big) <= 1 << 20
    assert w.dropped == 20 and w.dropped_bytes == 20 * len(big)
    callback(string_cdr("small"))            # what still fits is taken
    assert len(w.queue) == 11 and w.dropped == 20
    w.start()
    w.stop()
    assert w.done.is_set() and w.error is None and w.backlog_bytes == 0
    assert w.peak_backlog_bytes == 10 * len(big) + len(string_cdr("small"))
    got = [m.msg.data for m in read_bag(tmp_path / "bag")]
    assert len(got) == 11 and got[-1] == "small"

    bag2 = BagWriter(tmp_path / "bag2")
    w2 = _Writer(bag2, max_backlog=5, max_backlog_bytes=1 << 30)
    cb2 = w2.make_callback(bag2.add_topic("/note", "std_msgs/msg/String"), with_info=True)
    for k in range(8):
        cb2(string_cdr(f"m{k}"), {"received_timestamp": T0_NS + k, "source_timestamp": T0_NS})
    assert len(w2.queue) == 5 and w2.dropped == 3
    w2.start()
    w2.stop()
    assert [m.msg.data for m in read_bag(tmp_path / "bag2")] == [f"m{k}" for k in range(5)]
