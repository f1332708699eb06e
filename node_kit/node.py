"""The ROS plumbing every node of the stack shares (the only node_kit module that imports rclpy):
parameters declared from a :mod:`node_kit.params` table, QoS profiles from the
:class:`bezier_leap.topics.QosSpec` data, and one way to run and stop a node.

Managed nodes: :func:`autostart` drives a ``rclpy.lifecycle`` node through the start-up
transitions its ``autostart`` parameter names; :class:`DiagnosticsPublisher` publishes
:class:`~node_kit.managed.DiagnosticReport` lists on ``/diagnostics``.

Stopping: ``ros_session`` initialises rclpy without its signal handlers and installs handlers for
SIGINT/SIGTERM that only set an event. The node's main loop sees it and shuts down in order, once:
a second signal while a node is already tearing down (``destroy_node``) can leave it spinning.
After a signal, further ones are ignored to the end: ``timeout`` (the tests' and the demo's
wrapper) sends its signal to the node and again to the node's process group, and the second one,
arriving during the teardown (or once the interpreter, finalizing, has put the default handlers
back), would otherwise kill the process (exit code −2).
"""
from __future__ import annotations

import contextlib
import functools
import signal
import threading
import time
from typing import Any, Callable, Iterator, Mapping, Sequence

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from bezier_leap import topics
from bezier_leap.topics import QosSpec

from .managed import DiagnosticReport, autostart_transitions
from .params import ParamError, ParamSpec, validate_value

__all__ = ["DiagnosticsPublisher", "autostart", "descriptor", "declare_parameters", "lifecycle_state",
           "logged_transition", "qos_profile", "ros_session", "spin_until"]

_RELIABILITY = {"reliable": QoSReliabilityPolicy.RELIABLE, "best_effort": QoSReliabilityPolicy.BEST_EFFORT}
_DURABILITY = {"volatile": QoSDurabilityPolicy.VOLATILE, "transient_local": QoSDurabilityPolicy.TRANSIENT_LOCAL}


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ROS parameter descriptor of a table row: description, range or choices, read-only."""
    d = ParameterDescriptor(name=spec.name, description=spec.description, read_only=not spec.dynamic)
    if spec.choices is not None:
        d.additional_constraints = "one of: " + ", ".join(spec.choices)
    elif spec.lo is not None and spec.kind == "int":
        d.integer_range = [IntegerRange(from_value=int(spec.lo), to_value=int(spec.hi), step=1)]
    elif spec.lo is not None and spec.kind == "float":
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.lo), to_value=float(spec.hi), step=0.0)]
    return d


def declare_parameters(node: Node, table: Sequence[ParamSpec], defaults: Mapping[str, Any] | None = None,
                       ) -> dict[str, Any]:
    """Declare every parameter of ``table`` on ``node`` (its default: ``defaults[name]`` if given,
    e.g. from a YAML file, else the table's; ``--ros-args -p`` overrides win) and return the
    values, validated. Raises :class:`~node_kit.params.ParamError` naming the parameter."""
    defaults = defaults or {}
    out = {}
    for spec in table:
        value = defaults.get(spec.name, spec.default)
        if spec.kind == "float" and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        try:
            value = node.declare_parameter(spec.name, value, descriptor(spec)).value
        except Exception as exc:   # wrong type or out of range (--ros-args or the YAML)
            raise ParamError(f"parameter {spec.name}: {exc}") from None
        out[spec.name] = validate_value(spec, value)
    return out


def qos_profile(spec: QosSpec) -> QoSProfile:
    """The rclpy profile of a :class:`~bezier_leap.topics.QosSpec` (keep-last history)."""
    return QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=spec.depth,
                      reliability=_RELIABILITY[spec.reliability], durability=_DURABILITY[spec.durability])


@contextlib.contextmanager
def ros_session(args: Sequence[str] | None = None) -> Iterator[threading.Event]:
    """``rclpy.init`` with our own SIGINT/SIGTERM handlers, which only set the yielded event;
    ``rclpy.try_shutdown`` on exit, and the previous handlers restored unless a signal ended the
    session (then further ones are ignored until the process exits)."""
    stop = threading.Event()
    rclpy.init(args=None if args is None else list(args), signal_handler_options=SignalHandlerOptions.NO)
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for s, h in previous.items():
            signal.signal(s, h if not stop.is_set() else signal.SIG_IGN)
        rclpy.try_shutdown()


def spin_until(executor: Any, stop: threading.Event, period_s: float = 0.1) -> None:
    """Spin ``executor`` until ``stop`` is set or the context shuts down."""
    while not stop.is_set() and rclpy.ok(context=executor.context):
        executor.spin_once(timeout_sec=period_s)


def lifecycle_state(node: LifecycleNode) -> str:
    """The label of the node's current lifecycle state (``unconfigured``, ``inactive``, ``active``,
    ``finalized`` or a transition state)."""
    return node._state_machine.current_state[1]     # rclpy (Jazzy) has no public accessor for it


def logged_transition(fn: Callable) -> Callable:
    """Decorator of a lifecycle transition callback: an unexpected error is logged with the node's
    logger and becomes ERROR (rclpy's own handling turns it into ERROR without a word)."""
    @functools.wraps(fn)
    def wrapper(self, state):
        try:
            return fn(self, state)
        except Exception as exc:  # noqa: BLE001 - reported, then the lifecycle's error processing
            self.get_logger().error(f"{fn.__name__}: {type(exc).__name__}: {exc}")
            return TransitionCallbackReturn.ERROR
    return wrapper


def autostart(node: LifecycleNode, target: str) -> None:
    """Drive an unconfigured ``node`` to ``target`` (``unconfigured``, ``inactive``, ``active``).
    Raises RuntimeError naming the transition that failed (the node's own log says why)."""
    for transition in autostart_transitions(target):
        ret = node.trigger_configure() if transition == "configure" else node.trigger_activate()
        if ret != TransitionCallbackReturn.SUCCESS:
            raise RuntimeError(f"autostart: {transition} failed ({ret.to_label()}); the node is "
                               f"{lifecycle_state(node)}")


def _value_text(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, bool):
        return "true" if v else "false"
    return str(v)


class DiagnosticsPublisher:
    """``/diagnostics`` (diagnostic_msgs/DiagnosticArray, reliable) for one node: :meth:`publish`
    sends a list of reports as one array; :meth:`publish_if_due` does so once per period, for a
    caller that has no timer of that period."""

    def __init__(self, node: Node, period_s: float):
        self.node = node
        self.period_s = float(period_s)
        self.pub = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos_profile(topics.RELIABLE))
        self._next = 0.0

    def publish_if_due(self, reports: Callable[[], Sequence[DiagnosticReport]]) -> None:
        """Publish ``reports()`` if a period has passed since the last time (monotonic clock);
        ``reports`` is only called then."""
        now = time.monotonic()
        if now < self._next:
            return
        self._next = now + self.period_s
        self.publish(reports())

    def publish(self, reports: Sequence[DiagnosticReport]) -> None:
        """One DiagnosticArray stamped with the node's clock."""
        arr = DiagnosticArray()
        arr.header.stamp = self.node.get_clock().now().to_msg()
        for r in reports:
            st = DiagnosticStatus(level=bytes([int(r.level)]), name=r.name, message=r.message,
                                  hardware_id=r.hardware_id)
            st.values = [KeyValue(key=str(k), value=_value_text(v)) for k, v in r.values.items()]
            arr.status.append(st)
        self.pub.publish(arr)
