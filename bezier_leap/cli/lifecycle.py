"""`bezier_leap lifecycle NODE [get|configure|activate|deactivate|cleanup|shutdown]`: the state of a
managed node, or one transition (what ``ros2 lifecycle get/set`` does; the PyPI wheels of ROS 2
carry no ``ros2`` command line). `bezier_leap lifecycle --diagnostics` prints the ``/diagnostics``
reports the nodes publish, one line per status, for ``--seconds``.

Exit codes: 0 done, 1 the transition was refused (the node's log says why), 2 the node did not
answer.
"""
from __future__ import annotations

import argparse
import sys
import time

TRANSITIONS = ("configure", "activate", "deactivate", "cleanup", "shutdown")
LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("node", nargs="?", help="managed node: hw_bridge or controller (a leading / is optional)")
    parser.add_argument("action", nargs="?", default="get", choices=("get",) + TRANSITIONS,
                        help="get the state (default) or request a transition")
    parser.add_argument("--timeout", type=float, default=10.0, help="[s] wait this long for the node")
    parser.add_argument("--diagnostics", action="store_true", help="print /diagnostics instead")
    parser.add_argument("--seconds", type=float, default=3.0, help="[s] with --diagnostics: listen this long")


def _wait(executor, future, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while not future.done() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    return future.done()


def _lifecycle(node, executor, name: str, action: str, timeout_s: float) -> int:
    from lifecycle_msgs.srv import ChangeState, GetState

    base = "/" + name.strip("/")
    get = node.create_client(GetState, f"{base}/get_state")
    end = time.monotonic() + timeout_s
    while not get.service_is_ready() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    if not get.service_is_ready():
        print(f"{base}: no lifecycle services (is the node running, and a managed node?)", file=sys.stderr)
        return 2
    if action != "get":
        change = node.create_client(ChangeState, f"{base}/change_state")
        while not change.service_is_ready() and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        req = ChangeState.Request()
        req.transition.label = action
        fut = change.call_async(req)
        if not _wait(executor, fut, max(0.1, end - time.monotonic())):
            print(f"{base}: no answer to {action}", file=sys.stderr)
            return 2
        if not fut.result().success:
            state = _get(executor, get, end)
            print(f"{base}: {action} refused (now {state}); the node's log says why", file=sys.stderr)
            return 1
    state = _get(executor, get, end)
    if state is None:
        print(f"{base}: no answer to get_state", file=sys.stderr)
        return 2
    print(f"{base}: {state}")
    return 0


def _get(executor, client, end: float) -> str | None:
    from lifecycle_msgs.srv import GetState

    fut = client.call_async(GetState.Request())
    if not _wait(executor, fut, max(0.1, end - time.monotonic())):
        return None
    return fut.result().current_state.label


def _diagnostics(node, executor, seconds: float) -> int:
    from diagnostic_msgs.msg import DiagnosticArray

    from bezier_leap import topics
    from node_kit.node import qos_profile

    seen = []

    def on_array(msg) -> None:
        for st in msg.status:
            values = " ".join(f"{kv.key}={kv.value}" for kv in st.values)
            print(f"[{LEVELS.get(st.level[0], st.level[0])}] {st.name} ({st.hardware_id}): {st.message} | {values}",
                  flush=True)
            seen.append(st.name)

    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_array, qos_profile(topics.RELIABLE))
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    return 0 if seen else 2


def run(args: argparse.Namespace) -> int:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    if not args.diagnostics and not args.node:
        print("lifecycle: give a NODE (hw_bridge, controller) or --diagnostics", file=sys.stderr)
        return 2
    rclpy.init()
    try:
        node = rclpy.create_node("bezier_leap_lifecycle")
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        if args.diagnostics:
            return _diagnostics(node, executor, args.seconds)
        return _lifecycle(node, executor, args.node, args.action, args.timeout)
    finally:
        rclpy.try_shutdown()
