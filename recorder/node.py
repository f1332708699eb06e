"""The recorder node: raw subscriptions -> queue -> writer thread -> rosbag2 MCAP bag.

Run it as ``recorder [--out DIR] [--topics T ...] [--all] [--seconds S] [--ros-args ...]``,
``bezier_leap record ...`` or ``ros2 run bezier_leap recorder``. It records until SIGINT/SIGTERM
(or ``--seconds``) and then closes the bag; a SIGKILL leaves a bag that ``bezier_leap bag recover``
repairs. Why it is built this way, its parameters and status lines: docs/recording.md.
"""
from __future__ import annotations

import argparse
import collections
import importlib
import json
import signal
import sys
import threading
import time
from typing import Any, Sequence

import rclpy
from bezier_leap_msgs.msg import JointCommand
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy,
                       qos_profile_sensor_data)
from rclpy.signals import SignalHandlerOptions
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import JointState

from bezier_leap import topics as stack_topics
from bezier_leap.bag import BagError, BagWriter, QosProfile, UnknownTypeError
from bezier_leap.live_view import LiveView, LiveViewError
from node_kit.managed import ERROR, OK, WARN, DiagnosticReport
from node_kit.node import DiagnosticsPublisher

NODE_NAME = "recorder"
#: default bound of the writer backlog in payload bytes (parameter max_backlog_bytes) [bytes]
DEFAULT_MAX_BACKLOG_BYTES = 256 * 1024 * 1024
#: a growing drop count is reported at most this often [s]
DROP_REPORT_PERIOD_S = 2.0


def _say(text: str) -> None:
    print(f"[recorder] {text}", flush=True)


def _err(text: str) -> None:
    print(f"[recorder] error: {text}", file=sys.stderr, flush=True)


def stack_topic_names() -> list[str]:
    """Every name in bezier_leap/topics.py that looks like a graph name. Services and actions are
    in there too; they never show up in get_topic_names_and_types, so discovery skips them."""
    return sorted({v for k, v in vars(stack_topics).items()
                   if k.isupper() and isinstance(v, str) and v.startswith("/")})


def message_class(msgtype: str) -> Any:
    """The generated Python class of ``pkg/msg/Type`` (raises ImportError/AttributeError)."""
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def _duration_pair(d: Any) -> tuple[int, int]:
    ns = int(d.nanoseconds)
    return (ns // 1_000_000_000, ns % 1_000_000_000)


def offered_qos(q: QoSProfile) -> QosProfile:
    """rclpy QoS -> the ROS-free rosbag2 (v9) form."""
    return QosProfile(history=q.history.short_key, depth=int(q.depth), reliability=q.reliability.short_key,
                      durability=q.durability.short_key, deadline=_duration_pair(q.deadline),
                      lifespan=_duration_pair(q.lifespan), liveliness=q.liveliness.short_key,
                      liveliness_lease_duration=_duration_pair(q.liveliness_lease_duration),
                      avoid_ros_namespace_conventions=bool(q.avoid_ros_namespace_conventions))


def subscription_qos(offers: Sequence[QoSProfile], depth: int) -> QoSProfile:
    """A request compatible with every offer (rosbag2's adapt_request_to_offers) and deep enough
    to ride out writer hiccups."""
    reliable = bool(offers) and all(o.reliability == QoSReliabilityPolicy.RELIABLE for o in offers)
    latched = bool(offers) and all(o.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL for o in offers)
    return QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=QoSReliabilityPolicy.RELIABLE if reliable else QoSReliabilityPolicy.BEST_EFFORT,
                      durability=QoSDurabilityPolicy.TRANSIENT_LOCAL if latched else QoSDurabilityPolicy.VOLATILE)


class _Writer(threading.Thread):
    """Drains the message deque into the BagWriter; owns all BagWriter calls except add_topic,
    which the executor thread makes under ``lock``.

    The backlog (messages received but not yet written) is bounded by count (``max_backlog``)
    and by payload size (``max_backlog_bytes`` [bytes]). When either bound is reached the new
    message is dropped and counted (``dropped``, ``dropped_bytes``): the subscription callback
    never blocks and never waits for the disk, so a slow disk cannot stall the executor nor,
    through it, DDS. Memory stays bounded when messages are large.
    """

    def __init__(self, bag: BagWriter, max_backlog: int, live: Any = None,
                 max_backlog_bytes: int = DEFAULT_MAX_BACKLOG_BYTES) -> None:
        super().__init__(name="recorder-writer", daemon=True)
        self.bag = bag
        self.live = live                      # optional bezier_leap.live_view.LiveView
        self.live_topics: dict[int, str] = {}  # channel id -> topic, for the live view
        self.lock = threading.Lock()
        self.queue: collections.deque = collections.deque()
        self.max_backlog = max_backlog
        self.max_backlog_bytes = max_backlog_bytes
        # the backlog in bytes is queued_bytes - written_bytes: each counter has a single writer
        # (the executor thread, which runs every callback, and this thread), so neither needs a lock
        self.queued_bytes = 0
        self.written_bytes = 0
        self.dropped = 0
        self.dropped_bytes = 0
        self.peak_backlog = 0
        self.peak_backlog_bytes = 0
        self.error: BaseException | None = None
        self._stop_flag = threading.Event()
        self.done = threading.Event()

    @property
    def backlog_bytes(self) -> int:
        """Payload bytes received and not yet written [bytes]."""
        return self.queued_bytes - self.written_bytes

    def _full(self, n: int) -> bool:
        """True if a message of ``n`` bytes does not fit; then it is counted as dropped."""
        if len(self.queue) >= self.max_backlog or self.queued_bytes - self.written_bytes + n > self.max_backlog_bytes:
            self.dropped += 1  # the writer cannot keep up: drop (counted) rather than exhaust memory
            self.dropped_bytes += n
            return True
        self.queued_bytes += n
        return False

    def make_callback(self, cid: int, with_info: bool) -> Any:
        """The subscription callback for channel ``cid``. With ``with_info`` it takes rclpy's
        message info (receive and source timestamps from the middleware); Jazzy's EventsExecutor
        cannot call such callbacks (SystemError), so there we stamp on arrival."""
        q, full, now = self.queue, self._full, time.time_ns

        def callback_info(data: bytes, info: dict) -> None:  # two parameters: rclpy passes message info
            if full(len(data)):
                return
            recv = info.get("received_timestamp") or now()
            q.append((cid, data, recv, info.get("source_timestamp") or recv))

        def callback(data: bytes) -> None:
            if full(len(data)):
                return
            t = now()
            q.append((cid, data, t, t))

        return callback_info if with_info else callback

    def run(self) -> None:
        q, bag = self.queue, self.bag
        try:
            while True:
                if q:
                    self.peak_backlog = max(self.peak_backlog, len(q))
                    self.peak_backlog_bytes = max(self.peak_backlog_bytes, self.backlog_bytes)
                    live, live_topics = self.live, self.live_topics
                    with self.lock:
                        for _ in range(min(len(q), 512)):
                            cid, data, recv, src = q.popleft()
                            self.written_bytes += len(data)
                            bag.write(cid, data, recv, src)
                            if live is not None and cid in live_topics:
                                live.log(live_topics[cid], data, recv)
                        bag.poll()
                elif self._stop_flag.is_set():
                    break
                else:
                    with self.lock:
                        bag.poll()
                    time.sleep(0.002)
        except BaseException as exc:  # noqa: BLE001 - reported by the main thread
            self.error = exc
        finally:
            try:
                with self.lock:
                    bag.close()
            except BaseException as exc:  # noqa: BLE001
                self.error = self.error or exc
            self.done.set()

    def stop(self, timeout: float = 30.0) -> None:
        self._stop_flag.set()
        self.join(timeout)


class RecorderNode(Node):
    """Discovers topics, subscribes raw, and hands messages to the writer thread."""

    def __init__(self, overrides: dict[str, Any] | None = None) -> None:
        super().__init__(NODE_NAME, parameter_overrides=[Parameter(k, value=v) for k, v in (overrides or {}).items()])
        d = self._declare
        self.output: str = d("output", "", "bag directory to create (must not exist); '' = "
                             "bezier_leap_<date>-<time> in the working directory")
        self.topic_list: list[str] = list(d("topics", Parameter.Type.STRING_ARRAY,
                                            "topics to record; unset = all of the stack's topics (bezier_leap.topics)")
                                          or [])
        self.all_topics: bool = d("all_topics", False, "record every (non-hidden) topic discovered")
        self.seconds: float = d("seconds", 0.0, "stop after this long [s]; 0 = until SIGINT/SIGTERM",
                                frange=(0.0, 1e7))
        self.discovery_period: float = d("discovery_period_s", 0.2, "how often to look for new topics [s]",
                                         frange=(0.01, 60.0))
        self.depth: int = d("queue_depth", 2000, "history depth of each subscription [messages]", irange=(1, 1_000_000))
        self.max_backlog: int = d("max_backlog", 500_000, "messages waiting for the writer before new ones are "
                                  "dropped (and counted)", irange=(1000, 100_000_000))
        self.max_backlog_bytes: int = d("max_backlog_bytes", DEFAULT_MAX_BACKLOG_BYTES,
                                        "payload bytes waiting for the writer before new messages are dropped "
                                        "(and counted) [bytes]", irange=(1 << 20, 1 << 40))
        self.chunk_interval: float = d("chunk_interval_s", 0.2, "close and flush a chunk at least this often [s]; "
                                       "bounds what a SIGKILL loses", frange=(0.01, 60.0))
        self.chunk_bytes: int = d("chunk_bytes", 256 * 1024, "close a chunk at this size [bytes]",
                                  irange=(1024, 1 << 30))
        self.compression: str = d("compression", "none", "chunk compression: none, zstd or lz4 (a cut-off "
                                  "compressed chunk cannot be salvaged by recover)")
        self.fsync: bool = d("fsync", False, "fsync after every chunk (survives power loss, costs I/O)")
        self.executor_kind: str = d("executor", "events", "events (rclpy C++ EventsExecutor) or single "
                                    "(SingleThreadedExecutor)")
        self.live_view_port: int = d("live_view_port", -1, "Foxglove WebSocket live view on 127.0.0.1 at this "
                                     "port; -1 = off, 0 = any free port", irange=(-1, 65535))
        diag_period: float = d("diagnostics_period_s", 1.0, "period of the node's /diagnostics report [s]",
                               frange=(0.05, 60.0))
        self.diagnostics = DiagnosticsPublisher(self, diag_period)
        self.live: Any = None
        self.writer: _Writer | None = None
        self.bag: BagWriter | None = None
        self._subs: dict[str, Any] = {}
        self._rejected: set[str] = set()
        self._t_start = time.monotonic()
        self._drops_reported = 0
        self._drops_said_at = -DROP_REPORT_PERIOD_S
        self.finished = threading.Event()

    def _declare(self, name: str, default: Any, description: str, frange: tuple[float, float] | None = None,
                 irange: tuple[int, int] | None = None) -> Any:
        desc = ParameterDescriptor(description=description)
        if frange:
            desc.floating_point_range = [FloatingPointRange(from_value=frange[0], to_value=frange[1], step=0.0)]
        if irange:
            desc.integer_range = [IntegerRange(from_value=irange[0], to_value=irange[1], step=0)]
        return self.declare_parameter(name, default, desc).value

    # ---- bag -----------------------------------------------------------------------------
    def open_bag(self) -> BagWriter:
        out = self.output or f"bezier_leap_{time.strftime('%Y%m%d-%H%M%S')}"
        if self.compression not in ("none", "zstd", "lz4"):
            raise BagError(f"parameter compression: {self.compression!r} is not none, zstd or lz4")
        if self.executor_kind not in ("events", "single"):
            raise BagError(f"parameter executor: {self.executor_kind!r} is not events or single")
        self.bag = BagWriter(out, chunk_bytes=self.chunk_bytes, chunk_interval_s=self.chunk_interval,
                             compression=self.compression, fsync=self.fsync,
                             custom_data={"recorder_topics": ",".join(self.topic_list) or
                                          ("all" if self.all_topics else "stack")})
        if self.live_view_port >= 0:
            try:
                self.live = LiveView(port=self.live_view_port, name="bezier_leap recorder")
                _say(f"live view: {self.live.url} (Foxglove: Open connection -> Foxglove WebSocket)")
            except LiveViewError as exc:
                _err(f"{exc}; recording without the live view")  # the bag matters more than the view
        self.writer = _Writer(self.bag, self.max_backlog, self.live, self.max_backlog_bytes)
        self.writer.start()
        self._t_start = time.monotonic()
        _say(f"recording to {self.bag.path} (topics: "
             f"{'all' if self.all_topics else ', '.join(self.wanted_names()) or '-'})")
        self.create_timer(self.discovery_period, self.discover)
        self.discover()
        return self.bag

    def wanted_names(self) -> list[str]:
        if self.all_topics:
            return []
        if self.topic_list:
            return [t if t.startswith("/") else "/" + t for t in self.topic_list]
        return stack_topic_names()

    # ---- discovery -----------------------------------------------------------------------
    def discover(self) -> None:
        """Subscribe to every wanted topic that has a publisher (its type and QoS come from the
        publishers). Unknown types are reported once and skipped; recording goes on."""
        if self.seconds > 0 and time.monotonic() - self._t_start >= self.seconds:
            self.finished.set()
            return
        if self.writer is None or self.writer.done.is_set():
            self.finished.set()
            return
        self._report_drops()
        self.diagnostics.publish_if_due(self.diagnostic_reports)
        wanted = None if self.all_topics else set(self.wanted_names())
        for name, _types in self.get_topic_names_and_types():
            if name in self._subs or name in self._rejected:
                continue
            if wanted is not None and name not in wanted:
                continue
            if wanted is None and topic_or_service_is_hidden(name):
                continue
            pubs = self.get_publishers_info_by_topic(name)
            if not pubs:
                continue  # only subscribers so far: the type is not authoritative; look again later
            msgtype = pubs[0].topic_type
            if len({p.topic_type for p in pubs}) > 1:
                self.get_logger().warning(f"{name}: publishers disagree on the type "
                                          f"({sorted({p.topic_type for p in pubs})}); recording {msgtype}")
                pubs = [p for p in pubs if p.topic_type == msgtype]
            try:
                cls = message_class(msgtype)
            except (ImportError, AttributeError, ValueError) as exc:
                self._reject(name, f"type {msgtype} is not installed here ({exc}); not recorded")
                continue
            thash = str(pubs[0].topic_type_hash)
            try:
                with self.writer.lock:
                    cid = self.bag.add_topic(name, msgtype, qos_profiles=[offered_qos(p.qos_profile) for p in pubs],
                                             type_hash="" if thash == "INVALID" else thash)
            except UnknownTypeError as exc:
                self._reject(name, f"{exc}; not recorded")
                continue
            except BagError as exc:
                _err(str(exc))
                self.finished.set()
                return
            qos = subscription_qos([p.qos_profile for p in pubs], self.depth)
            if self.live is not None:
                try:
                    self.live.add_topic(name, msgtype, latched=qos.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL)
                    self.writer.live_topics[cid] = name
                except Exception as exc:  # noqa: BLE001 - the live view is optional
                    _err(f"live view: cannot advertise {name}: {exc}")
            self._subs[name] = self.create_subscription(
                cls, name, self.writer.make_callback(cid, with_info=self.executor_kind != "events"), qos, raw=True)
            _say(f"subscribed {name} ({msgtype}, {qos.reliability.short_key}/{qos.durability.short_key})")

    def _report_drops(self) -> None:
        """Say so (throttled) while the writer backlog is full and messages are being dropped."""
        w = self.writer
        now = time.monotonic()
        if w is not None and w.dropped > self._drops_reported and now - self._drops_said_at >= DROP_REPORT_PERIOD_S:
            _err(f"writer backlog full: {w.dropped} messages ({w.dropped_bytes} bytes) dropped so far "
                 f"(max_backlog {w.max_backlog} messages, max_backlog_bytes {w.max_backlog_bytes})")
            self._drops_reported, self._drops_said_at = w.dropped, now

    def diagnostic_reports(self) -> list[DiagnosticReport]:
        """The recorder's ``/diagnostics``: messages written and dropped, the writer's backlog, a
        write error."""
        w, bag = self.writer, self.bag
        if w is None or bag is None:
            return [DiagnosticReport("recorder: bag", WARN, "no bag open", "recorder")]
        level = ERROR if w.error is not None else WARN if w.dropped else OK
        msg = (f"write error: {w.error}" if w.error is not None else
               f"recording to {bag.path}" + (f", {w.dropped} dropped (backlog full)" if w.dropped else ""))
        values = {"messages": bag.message_count, "topics": len(self._subs), "dropped": w.dropped,
                  "dropped_bytes": w.dropped_bytes, "backlog_bytes": w.backlog_bytes,
                  "peak_backlog": w.peak_backlog, "peak_backlog_bytes": w.peak_backlog_bytes,
                  "elapsed_s": time.monotonic() - self._t_start}
        return [DiagnosticReport("recorder: bag", level, msg, str(bag.path), values)]

    def _reject(self, name: str, why: str) -> None:
        self._rejected.add(name)
        _err(f"topic {name}: {why}")

    # ---- shutdown --------------------------------------------------------------------------
    def close(self) -> int:
        """Stop subscriptions, drain the queue, close the bag. Returns the exit code."""
        for sub in self._subs.values():
            self.destroy_subscription(sub)
        self._subs.clear()
        if self.writer is None:
            return 2
        self.writer.stop()
        if self.live is not None:
            self.live.close()
        bag = self.bag
        assert bag is not None
        if self.writer.is_alive():
            _err(f"writer thread did not finish; {bag.path} may be unfinished (run `bezier_leap bag recover`)")
            return 1
        counts = ", ".join(f"{t}: {n}" for t, n in sorted(bag.counts.items())) or "no messages"
        if self.writer.error is not None:
            _err(str(self.writer.error))
            _say(f"stopped after a write error; {bag.message_count} messages recorded ({counts})")
            return 1
        w = self.writer
        extra = f", {w.dropped} dropped ({w.dropped_bytes} bytes; writer backlog full)" if w.dropped else ""
        _say(f"bag closed: {bag.path}, {bag.message_count} messages ({counts}){extra}, "
             f"peak backlog {w.peak_backlog} messages / {w.peak_backlog_bytes} bytes")
        return 0


def _parse_cli(argv: Sequence[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="recorder", description="Record the stack's topics into a rosbag2 MCAP bag.")
    p.add_argument("--out", "-o", help="bag directory to create (must not exist)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="topics to record (default: the stack's topics)")
    p.add_argument("--all", action="store_true", help="record every topic discovered")
    p.add_argument("--seconds", type=float, help="stop after S seconds")
    p.add_argument("--compression", choices=("none", "zstd", "lz4"))
    p.add_argument("--live-view", nargs="?", type=int, const=8765, metavar="PORT",
                   help="also serve a Foxglove WebSocket live view on 127.0.0.1 (default port 8765)")
    # benchmark helper (recorder.bench.bench_recorder): publish instead of recording
    p.add_argument("--bench-publish", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--rate", type=float, default=4000.0, help=argparse.SUPPRESS)
    p.add_argument("--wait-subscribers", type=int, default=1, help=argparse.SUPPRESS)
    return p.parse_args(list(argv))


def main(args: Sequence[str] | None = None) -> int:
    """Console entry point (``recorder = recorder.node:main``). Returns the exit code: 0 after a
    clean stop, 1 after a write error, 2 if the bag could not be created."""
    argv = list(sys.argv[1:] if args is None else args)
    cli = _parse_cli(remove_ros_args(["recorder", *argv])[1:])
    if cli.bench_publish:
        return bench_publish(cli.rate, cli.seconds or 5.0, cli.wait_subscribers, argv)

    overrides: dict[str, Any] = {}
    if cli.out is not None:
        overrides["output"] = cli.out
    if cli.topics:
        overrides["topics"] = list(cli.topics)
    if cli.all:
        overrides["all_topics"] = True
    if cli.seconds is not None:
        overrides["seconds"] = float(cli.seconds)
    if cli.compression:
        overrides["compression"] = cli.compression
    if cli.live_view is not None:
        overrides["live_view_port"] = int(cli.live_view)

    # our own handlers: a signal only sets a flag, the main loop then closes the bag in order
    stop = threading.Event()
    rclpy.init(args=["recorder", *argv], signal_handler_options=SignalHandlerOptions.NO)
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    node = None
    rc = 2
    try:
        node = RecorderNode(overrides)
        try:
            node.open_bag()
        except BagError as exc:
            _err(str(exc))
            return 2
        if node.executor_kind == "events":
            executor = EventsExecutor()
        else:
            executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop.is_set() and not node.finished.is_set():
            executor.spin_once(timeout_sec=0.1)
        # close the bag before tearing down ROS: destroy_node can hang after a signal
        rc = node.close()
        executor.remove_node(node)
        return rc
    finally:
        for s, h in previous.items():   # after a signal a second one (timeout's, to the group) is ignored
            signal.signal(s, h if not stop.is_set() else signal.SIG_IGN)
        if node is not None:
            if node.writer is not None and node.writer.is_alive():
                node.close()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


def bench_publish(rate_hz: float, seconds: float, wait_subscribers: int, argv: Sequence[str]) -> int:
    """Publish /joint_states (sensor-data QoS) and /joint_command (reliable) at ``rate_hz`` each
    with sequence numbers (JointState.position[0], JointCommand.sequence); print a JSON line
    {"count", "rate_hz"} at the end. Used by recorder.bench.bench_recorder."""
    rclpy.init(args=["recorder_bench", *argv])
    node = Node("recorder_bench_publisher")
    try:
        js_pub = node.create_publisher(JointState, stack_topics.JOINT_STATES, qos_profile_sensor_data)
        cmd_pub = node.create_publisher(JointCommand, stack_topics.JOINT_COMMAND, 10)
        deadline = time.monotonic() + 20.0
        while (js_pub.get_subscription_count() < 1 or cmd_pub.get_subscription_count() < 1) and \
                time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        time.sleep(0.5)  # let the recorder's matching finish on its side too
        js = JointState()
        js.name = list(stack_topics.JOINT_STATE_NAMES)
        cmd = JointCommand()
        n = int(rate_hz * seconds)
        period = 1.0 / rate_hz
        t0 = time.perf_counter()
        for k in range(n):
            target = t0 + k * period
            while True:
                now = time.perf_counter()
                if now >= target:
                    break
                if target - now > 3e-4:
                    time.sleep(target - now - 2e-4)
            stamp = time.time_ns()
            js.header.stamp.sec, js.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            js.position = [float(k), 0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
            js.velocity = [0.0] * 7
            js_pub.publish(js)
            cmd.header.stamp = js.header.stamp
            cmd.sequence = k
            cmd.effort = [0.1 * (k % 10), 0.0, 0.0, 0.0]
            cmd_pub.publish(cmd)
        dt = time.perf_counter() - t0
        print(json.dumps({"count": n, "rate_hz": n / dt}), flush=True)
        return 0
    finally:
        node.destroy_node()
        rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())
