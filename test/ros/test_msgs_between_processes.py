"""Interfaces (bezier_leap_msgs) between processes: a service call and a topic round trip work
between two separate processes over real DDS (the peer: ros_peer_echo.py)."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy  # noqa: E402

PEER = Path(__file__).parent / "ros_peer_echo.py"


@pytest.mark.ros
def test_service_and_topic_between_processes(ros_process):
    from bezier_leap_msgs.msg import BezierCurve, ContactPhase, Trajectory
    from bezier_leap_msgs.srv import PlanTrajectory

    peer = ros_process([sys.executable, str(PEER), "--seconds", "60"], name="echo")
    peer.wait_for_output("echo_peer ready", timeout=30)
    rclpy.init()
    try:
        node = rclpy.create_node("interface_test")
        client = node.create_client(PlanTrajectory, "/echo/plan")
        assert client.wait_for_service(timeout_sec=20), "service /echo/plan not discovered"
        req = PlanTrajectory.Request(task="leap", overrides=["targets.distance=0.3"])
        resp = None
        # a call made right after discovery can be lost: time out and retry
        for _ in range(5):
            fut = client.call_async(req)
            deadline = time.monotonic() + 3.0
            while not fut.done() and time.monotonic() < deadline:
                rclpy.spin_once(node, timeout_sec=0.01)
            if fut.done():
                resp = fut.result()
                break
            client.remove_pending_request(fut)
        assert resp is not None, "no reply after 5 attempts"
        assert resp.success and resp.message == "echo:leap"
        assert json.loads(resp.trajectory.extra_json) == {"overrides": ["targets.distance=0.3"]}

        qos = QoSProfile(depth=10, reliability=QoSReliabilityPolicy.RELIABLE,
                         durability=QoSDurabilityPolicy.VOLATILE)
        received = []
        node.create_subscription(Trajectory, "/echo/out", received.append, qos)
        pub = node.create_publisher(Trajectory, "/echo/in", qos)
        sent = Trajectory(task="standup", format="bezier_leap/plan@1")
        ph = ContactPhase(type="double_stance", t_start=0.0, duration=0.7)
        ph.swing.append(BezierCurve(name="q_F1", duration=0.7, coefficients=[0.1, -0.2, 0.3]))
        ph.node_q = list(np.linspace(-1, 1, 14))
        sent.phases.append(ph)
        deadline = time.monotonic() + 20
        while not received and time.monotonic() < deadline:
            pub.publish(sent)  # re-publish until the echo's subscription is matched
            t_end = time.monotonic() + 0.2
            while time.monotonic() < t_end and not received:
                rclpy.spin_once(node, timeout_sec=0.02)
        assert received, "no echo on /echo/out"
        assert received[0] == sent
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
