"""A separate ROS process for the cross-process interface tests.

Serves ``/echo/plan`` (bezier_leap_msgs/srv/PlanTrajectory): answers with success=true,
message "echo:<task>" and a trajectory whose task is the request's task and whose overrides
are returned in extra_json. Republishes every Trajectory received on ``/echo/in`` to
``/echo/out`` unchanged. Runs until SIGINT/SIGTERM or --seconds elapse.
"""
from __future__ import annotations

import argparse
import json
import signal
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy

from bezier_leap_msgs.msg import Trajectory
from bezier_leap_msgs.srv import PlanTrajectory


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    args = ap.parse_args()
    rclpy.init()
    node = rclpy.create_node("echo_peer")
    qos = QoSProfile(depth=10, reliability=QoSReliabilityPolicy.RELIABLE,
                     durability=QoSDurabilityPolicy.VOLATILE)
    pub = node.create_publisher(Trajectory, "/echo/out", qos)
    node.create_subscription(Trajectory, "/echo/in", pub.publish, qos)

    def plan(req: PlanTrajectory.Request, resp: PlanTrajectory.Response) -> PlanTrajectory.Response:
        resp.success = True
        resp.message = f"echo:{req.task}"
        resp.trajectory.task = req.task
        resp.trajectory.extra_json = json.dumps({"overrides": list(req.overrides)})
        return resp

    node.create_service(PlanTrajectory, "/echo/plan", plan)
    stop = {"flag": False}
    signal.signal(signal.SIGTERM, lambda *_: stop.update(flag=True))
    deadline = time.monotonic() + args.seconds
    print("echo_peer ready", flush=True)
    try:
        while not stop["flag"] and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
