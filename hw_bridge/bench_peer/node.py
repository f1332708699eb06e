"""The loop benchmark's peer process: answers every bridge state with a zero-torque command.

``python -m hw_bridge.bench_peer.node [--seconds S] [--warmup W] [--measure M]`` runs
:class:`EchoController`; with ``--measure`` it prints one JSON line with the sim-time rate seen
over M seconds after W seconds of warm-up, then exits. :mod:`hw_bridge.bench` starts it.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Callable, Optional, Sequence

import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState

from bezier_leap_msgs.msg import JointCommand
from bezier_leap import topics
from bezier_leap.cdr import JointCommandCodec, stamp_of
from bezier_leap.command import MODE_TORQUE

from node_kit.node import ros_session

from ..node import SENSOR_QOS, FastWait

__all__ = ["EchoController", "main"]


class EchoController:
    """A trivial lockstep controller: answers every JointState with a command carrying its stamp
    (``effort`` [N m], default zero torque). ``spin(seconds)`` runs it; ``rate()`` reports the
    states seen and the sim-time rate."""

    def __init__(self, node: Node, effort: Sequence[float] = (0.0, 0.0, 0.0, 0.0), mode: int = MODE_TORQUE):
        self.node = node
        self.codec = JointCommandCodec()
        self.effort = list(map(float, effort))
        self.mode = mode
        self.seq = 0
        self.answering = True
        self.last_stamp = -1
        self.first = None      # (stamp_ns, wall) of the first new state
        self.latest = None
        self.n_states = 0
        self.mark = None       # (stamp_ns, wall) at mark_now()
        self.pub = node.create_publisher(JointCommand, topics.JOINT_COMMAND, SENSOR_QOS)
        self.sub = node.create_subscription(JointState, topics.JOINT_STATES, self.on_state, SENSOR_QOS, raw=True)
        self.fast = FastWait(node, [self.sub], [])

    def on_state(self, data: bytes) -> None:
        stamp = stamp_of(data)
        now = time.monotonic()
        if stamp != self.last_stamp:
            self.n_states += 1
            self.last_stamp = stamp
            self.latest = (stamp, now)
            if self.first is None:
                self.first = (stamp, now)
        if self.answering:
            self.seq += 1
            sec, nsec = divmod(stamp, 1_000_000_000)
            self.pub.publish(self.codec.encode(sec, nsec, self.seq, self.mode, self.effort))

    def spin(self, seconds: float, stop: Callable[[], bool] = lambda: False) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end and not stop():
            self.fast.wait(0.05)

    def mark_now(self) -> None:
        """Start the measured interval at the latest state."""
        self.mark = self.latest

    def rate(self) -> dict:
        """Sim seconds per wall second between mark_now() (or the first state) and the latest:
        ``sim_s``, ``wall_s``, ``rtf``, ``states``."""
        a = self.mark or self.first
        b = self.latest
        if a is None or b is None or b[1] <= a[1]:
            return {"sim_s": 0.0, "wall_s": 0.0, "rtf": 0.0, "states": self.n_states}
        sim = (b[0] - a[0]) * 1e-9
        wall = b[1] - a[1]
        return {"sim_s": sim, "wall_s": wall, "rtf": sim / wall, "states": self.n_states}


def main(argv: Optional[list] = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hw_bridge.bench_peer.node", description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--warmup", type=float, default=0.5)
    ap.add_argument("--measure", type=float, default=0.0)
    args, ros_args = ap.parse_known_args(argv)
    with ros_session(["echo", *ros_args]) as stop:
        node = rclpy.create_node("hw_bridge_echo")
        echo = EchoController(node)
        print("echo ready", flush=True)
        deadline = time.monotonic() + args.seconds
        if args.measure > 0:
            while echo.first is None and time.monotonic() < deadline and not stop.is_set():
                echo.spin(0.05)
            echo.spin(args.warmup, stop.is_set)
            echo.mark_now()
            echo.spin(args.measure, stop.is_set)
            print(json.dumps(echo.rate()), flush=True)
        else:
            echo.spin(args.seconds, stop.is_set)
    return 0

if __name__ == "__main__":
    sys.exit(main())
