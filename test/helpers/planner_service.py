"""planner_node as its own process, for the tests that talk to it over DDS: the process, a
client node, the plan service client, and calls that time out and retry (a request made right
after discovery can be lost)."""
from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any, Iterator, Sequence

import rclpy

from bezier_leap import topics
from bezier_leap_msgs.srv import PlanTrajectory

EXE = Path(sys.executable).parent / "planner_node"


def wait(node: Any, fut: Any, timeout: float) -> bool:
    """Spin ``node`` until ``fut`` is done or ``timeout`` [s] passed; whether it is done."""
    deadline = time.monotonic() + timeout
    while not fut.done() and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.01)
    return fut.done()


def call(node: Any, client: Any, req: Any, timeout: float = 60.0, attempts: int = 3) -> Any:
    """Call with a timeout and retries."""
    for _ in range(attempts):
        fut = client.call_async(req)
        if wait(node, fut, timeout):
            return fut.result()
        client.remove_pending_request(fut)
    raise AssertionError(f"no reply to {req}")


def planner_process(params: Sequence[str], log_path: Path, seconds: float) -> Iterator[Any]:
    """Run planner_node with ``-p`` parameters ``params`` until the generator is closed (a
    fixture body: it asserts the node did not die)."""
    from conftest import RosProcess

    args = [str(EXE), "--ros-args"] + [a for p in params for a in ("-p", p)]
    p = RosProcess(args, log_path, seconds=seconds)
    p.wait_for_output("planner ready", timeout=60)
    yield p
    assert p.proc.poll() is None, "planner_node died:\n" + p.output()
    p.stop()


def client_node(name: str) -> Iterator[Any]:
    """An rclpy context and node for the test's side (a fixture body)."""
    rclpy.init()
    node = rclpy.create_node(name)
    yield node
    node.destroy_node()
    rclpy.try_shutdown()


def plan_client(node: Any) -> Any:
    """The /planner/plan client of ``node``, once the service is there."""
    cl = node.create_client(PlanTrajectory, topics.PLAN_SERVICE)
    assert cl.wait_for_service(timeout_sec=30)
    return cl
