"""The recorder's benchmarks: the ROS-free :class:`~bezier_leap.bag.BagWriter` alone
(:func:`bench_writer`), and a recorder process recording two topics from a publisher process
over DDS (:func:`bench_recorder`). docs/recording.md shows how to run them.

``python -m recorder.bench [--rate HZ] [--seconds S] [--writer]``.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Sequence

from bezier_leap.bag import BagError, BagWriter, read_bag


def bench_writer(n: int = 40000, payload_bytes: int = 120,
                 out_dir: str | os.PathLike[str] | None = None) -> dict[str, float]:
    """ROS-free BagWriter throughput: ``n`` messages of ``payload_bytes`` on two topics.
    Returns {"messages": n, "seconds": s, "rate_hz": n/s, "us_per_message": ...}."""
    base = Path(out_dir) if out_dir else Path(tempfile.mkdtemp(prefix="bezier_leap_bench."))
    bag_path = base / f"bench_writer_{os.getpid()}_{time.time_ns()}"
    data = bytes(range(256)) * (payload_bytes // 256 + 1)
    data = b"\x00\x01\x00\x00" + data[: max(0, payload_bytes - 4)]
    with BagWriter(bag_path) as bag:
        a = bag.add_topic("/bench/a", "std_msgs/msg/String")
        b = bag.add_topic("/bench/b", "std_msgs/msg/String")
        t0 = time.perf_counter()
        now = time.time_ns()
        for i in range(n):
            bag.write(a if i & 1 else b, data, now + i * 125_000)
        bag.poll()
        dt = time.perf_counter() - t0
    size = bag.mcap_path.stat().st_size
    return {"messages": float(n), "seconds": dt, "rate_hz": n / dt, "us_per_message": dt / n * 1e6,
            "bytes": float(size)}


def _cpu_seconds(pid: int) -> float | None:
    """utime + stime of a process [s] from /proc (Linux), None elsewhere."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def bench_recorder(rate_hz: float = 4000.0, seconds: float = 5.0, out_dir: str | os.PathLike[str] | None = None,
                   quiet: bool = False, recorder_args: Sequence[str] = ()) -> dict[str, Any]:
    """Sustained recorder throughput over real DDS: a publisher process sends ``/joint_states``
    and ``/joint_command`` at ``rate_hz`` each for ``seconds``; a recorder process records them.
    Afterwards the bag is read and the received sequence numbers counted.

    Returns a dict with per-topic published/recorded counts, loss fraction, achieved publish
    rate and recorded rate [Hz]. Runs ``python -m recorder.node`` (needs the ROS environment;
    set ROS_DOMAIN_ID to isolate it).
    """
    base = Path(out_dir) if out_dir else Path(tempfile.mkdtemp(prefix="bezier_leap_bench."))
    base.mkdir(parents=True, exist_ok=True)
    bag_path = base / f"bench_recorder_{os.getpid()}_{time.time_ns()}"
    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ)
    env["PYTHONPATH"] = str(root) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    log = open(base / f"{bag_path.name}.recorder.log", "w+")
    rec = subprocess.Popen([sys.executable, "-m", "recorder.node", "--out", str(bag_path),
                            "--topics", "/joint_states", "/joint_command", *recorder_args],
                           stdout=log, stderr=subprocess.STDOUT, env=env, cwd=str(root))
    pub_out = ""
    try:
        deadline = time.monotonic() + 30
        while "recording to" not in (log.seek(0) or log.read()):
            if rec.poll() is not None or time.monotonic() > deadline:
                raise BagError(f"recorder did not start:\n{log.read()}")
            time.sleep(0.05)
        cpu0, wall0 = _cpu_seconds(rec.pid), time.monotonic()
        pub = subprocess.run([sys.executable, "-m", "recorder.node", "--bench-publish", "--rate", str(rate_hz),
                              "--seconds", str(seconds), "--wait-subscribers", "2"],
                             capture_output=True, text=True, env=env, cwd=str(root), timeout=seconds + 60)
        pub_out = pub.stdout + pub.stderr
        if pub.returncode != 0:
            raise BagError(f"bench publisher failed ({pub.returncode}):\n{pub_out}")
        cpu1, wall1 = _cpu_seconds(rec.pid), time.monotonic()
        time.sleep(0.5)  # let the last messages arrive before stopping
    finally:
        if rec.poll() is None:
            rec.send_signal(signal.SIGINT)
            try:
                rec.wait(20)
            except subprocess.TimeoutExpired:
                rec.kill()
                rec.wait(5)
        log.seek(0)
        rec_out = log.read()
        log.close()
    published = json.loads(pub_out.strip().splitlines()[-1])
    seqs: dict[str, set[int]] = {"/joint_states": set(), "/joint_command": set()}
    stamps: dict[str, list[int]] = {"/joint_states": [], "/joint_command": []}
    for m in read_bag(bag_path):
        if m.topic == "/joint_command":
            seqs[m.topic].add(int(m.msg.sequence))
        else:
            seqs[m.topic].add(int(round(m.msg.position[0])))
        stamps[m.topic].append(m.stamp_ns)
    out: dict[str, Any] = {"rate_hz_target": rate_hz, "seconds": seconds,
                           "publish_rate_hz": published["rate_hz"], "bag": str(bag_path),
                           # recorder CPU while the publisher ran (incl. its ~1 s start/match wait)
                           "recorder_cpu_fraction": ((cpu1 - cpu0) / (wall1 - wall0)
                                                     if cpu0 is not None and cpu1 is not None else float("nan"))}
    for topic in seqs:
        n_pub = int(published["count"])
        n_rec = len(seqs[topic])
        st = sorted(stamps[topic])
        span = (st[-1] - st[0]) * 1e-9 if len(st) > 1 else 0.0
        out[topic] = {"published": n_pub, "recorded": n_rec, "loss": 1.0 - n_rec / n_pub if n_pub else 0.0,
                      "recorded_rate_hz": (len(st) - 1) / span if span > 0 else 0.0}
    out["recorder_log_tail"] = rec_out.strip().splitlines()[-3:]
    if not quiet:
        print(f"recorder benchmark: {rate_hz:.0f} Hz x 2 topics for {seconds:.1f} s "
              f"(publisher achieved {published['rate_hz']:.0f} Hz per topic)")
        print(f"  {'topic':16s} {'published':>10s} {'recorded':>10s} {'loss':>8s} {'rate [Hz]':>10s}")
        for topic in seqs:
            r = out[topic]
            print(f"  {topic:16s} {r['published']:10d} {r['recorded']:10d} {r['loss'] * 100:7.2f}% "
                  f"{r['recorded_rate_hz']:10.1f}")
        print(f"  recorder CPU: {out['recorder_cpu_fraction'] * 100:.0f}% of one core")
    return out


def main(argv: Sequence[str] | None = None) -> int:  # pragma: no cover - manual tool
    """`python -m recorder.bench`: the recorder benchmark (a table) or, with --writer, the BagWriter alone (JSON)."""
    ap = argparse.ArgumentParser(prog="python -m recorder.bench", description="recorder benchmarks")
    ap.add_argument("--rate", type=float, default=4000.0, help="messages per second per topic")
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--writer", action="store_true", help="only the ROS-free BagWriter (JSON)")
    args = ap.parse_args(argv)
    if args.writer:
        print(json.dumps(bench_writer()))
    else:
        bench_recorder(args.rate, args.seconds)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
