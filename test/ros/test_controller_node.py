"""The controller node in its own process over real DDS, fed ``/joint_states`` by the test itself
(an rclpy publisher in this process; the session's own ROS_DOMAIN_ID, localhost discovery):

* ``/controller/set_plan`` is answered once the plan's control law is built and armed — the
  controller reports ``armed`` for the first state after the answer — while it keeps answering
  the states during the build (lockstep: the same thread serves both);
* in real time a forward jump of the state stamps mid-plan faults to damping instead of skipping
  that much of the plan, and a whole plan without one runs to its end without a fault.
"""
from __future__ import annotations

import sys
import time
from typing import Callable

import pytest

rclpy = pytest.importorskip("rclpy")
pytestmark = pytest.mark.ros

from conftest import ROOT  # noqa: E402
from helpers import handmade_plans as handmade  # noqa: E402

STAMP0_NS = 1_000 * 1_000_000_000         # the fed stamps start at 1000 s (any clock will do) ...
FED_SPAN_NS = 1_000_000 * 1_000_000_000   # ... and stay far below the wall clock's


class _Feeder:
    """A test node: publishes the torso-base state ``q`` on /joint_states every ``period_s`` of wall
    time with the stamps ``stamp_ns(k)`` (k = 0, 1, ...), and records what the controller
    answers (/joint_command by stamp) and reports (/controller/state)."""

    def __init__(self, ctx, q, stamp_ns: Callable[[int], int], period_s: float = 0.002):
        from bezier_leap_msgs.msg import ControllerState, JointCommand
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState

        from bezier_leap import topics
        from node_kit.node import qos_profile

        self.node = rclpy.create_node("controller_node_test", context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)
        self.pub = self.node.create_publisher(JointState, topics.JOINT_STATES, qos_profile(topics.SENSOR_DATA))
        self.node.create_subscription(JointCommand, topics.JOINT_COMMAND, self._on_command,
                                      qos_profile(topics.SENSOR_DATA))
        self.node.create_subscription(ControllerState, topics.CONTROLLER_STATE, self._on_state,
                                      qos_profile(topics.RELIABLE))
        self.msg = JointState()
        self.msg.name = list(topics.JOINT_STATE_NAMES)
        self.msg.position = [float(v) for v in q]
        self.msg.velocity = [0.0] * 7
        self.stamp_ns = stamp_ns
        self.period_s = period_s
        self.sent: list[int] = []                 # stamp [ns] of state k
        self.commands: dict[int, int] = {}        # stamp [ns] -> command mode
        self.states: list = []                    # ControllerState messages, in arrival order
        self._next = 0.0

    def _on_command(self, m) -> None:
        self.commands[m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec] = m.mode

    def _on_state(self, m) -> None:
        self.states.append(m)

    def spin_until(self, pred: Callable[[], bool], timeout: float, what: str) -> None:
        """Publish states and spin until ``pred()``; fails naming ``what`` after ``timeout`` s."""
        end = time.monotonic() + timeout
        while not pred():
            now = time.monotonic()
            if now > end:
                last = self.states[-1] if self.states else None
                raise AssertionError(f"timed out waiting for {what}; last /controller/state: {last}")
            if now >= self._next:
                ns = self.stamp_ns(len(self.sent))
                self.msg.header.stamp.sec, self.msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
                self.pub.publish(self.msg)
                self.sent.append(ns)
                self._next = max(self._next + self.period_s, now)
            self.ex.spin_once(timeout_sec=min(self.period_s, max(0.0, self._next - time.monotonic())))

    def feed(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        self.spin_until(lambda: time.monotonic() >= end, seconds + 1.0, f"{seconds} s of states")

    def call(self, client, request, timeout: float = 30.0):
        """One service call, states published meanwhile: (response, index of the first state
        published after the response arrived)."""
        self.spin_until(client.service_is_ready, 30.0, "the service")
        fut = client.call_async(request)
        self.spin_until(fut.done, timeout, "the service's answer")
        return fut.result(), len(self.sent)

    def first_state_from(self, stamp_ns: int, timeout: float = 10.0):
        """The first /controller/state reporting a fed state stamped at or after ``stamp_ns``
        (until it has answered a state the controller stamps its reports with the wall clock)."""
        def fed_from(m) -> bool:
            ns = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            return stamp_ns <= ns < STAMP0_NS + FED_SPAN_NS

        self.spin_until(lambda: any(fed_from(m) for m in self.states), timeout,
                        f"a /controller/state from stamp {stamp_ns}")
        return next(m for m in self.states if fed_from(m))

    def destroy(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()


def _controller(ros_process, *params: str):
    args = [sys.executable, "-m", "controller_node.node", "--ros-args", "-p", "replan:=false"]
    for p in params:
        args += ["-p", p]
    ctrl = ros_process(args, name="controller", seconds=180, env={"PYTHONPATH": str(ROOT)})
    ctrl.wait_for_output("controller ready", 60)
    return ctrl


def _torso_q(plan):
    from bezier_leap.model import default_model

    qt, _ = default_model().com_to_torso_state(plan.initial_q, plan.initial_dq)
    return [float(v) for v in qt]


def test_set_plan_answers_once_the_law_is_built_and_states_are_answered_meanwhile(ros_process):
    from rclpy.context import Context

    from bezier_leap import topics
    from bezier_leap.command import MODE_DAMPING, MODE_TORQUE
    from bezier_leap.plan import plan_to_msg
    from bezier_leap_msgs import msg as msgs
    from bezier_leap_msgs.msg import ControllerState
    from bezier_leap_msgs.srv import SetPlan

    # 32 stand-ups back to back: the law of the largest plan the checks accept takes longer to
    # build than the shipped tasks' (the answer must wait for it)
    plan = handmade.repeated_plan(handmade.standup_plan(), 32)
    ctrl = _controller(ros_process)                         # lockstep
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        feeder = _Feeder(ctx, _torso_q(plan), lambda k: STAMP0_NS + 250_000 * k)
        cli = feeder.node.create_client(SetPlan, topics.CONTROLLER_SET_PLAN)
        feeder.spin_until(lambda: len(feeder.commands) >= 10, 60, "the controller answering states")

        req = SetPlan.Request()
        req.trajectory = plan_to_msg(plan, msgs)
        k_req = len(feeder.sent)
        res, k_res = feeder.call(cli, req)
        assert res.success and res.message.startswith("plan accepted: task 'standup'"), res.message
        assert "building" not in res.message, res.message
        feeder.feed(0.3)
        during = [feeder.commands[s] for s in feeder.sent[k_req:k_res] if s in feeder.commands]
        after = [feeder.commands[s] for s in feeder.sent[k_res:] if s in feeder.commands]
        # the states that came while the law was being built were answered, by the idle
        # controller (damping) — the last few perhaps by the armed plan, between the build's end
        # and the answer's arrival; every state after the answer by the armed plan's hold
        n_damping = during.count(MODE_DAMPING)
        assert n_damping >= 10, (k_res - k_req, during)
        assert during[:n_damping] == [MODE_DAMPING] * n_damping and set(during[n_damping:]) <= {MODE_TORQUE}, during
        assert after and set(after) == {MODE_TORQUE}, after
        st = feeder.first_state_from(feeder.sent[k_res])
        assert st.mode == ControllerState.MODE_ARMED and st.task == "standup", st

        # with start: answered once armed and started
        req.start = True
        res, k_res = feeder.call(cli, req)
        assert res.success and "; started plan 'standup'" in res.message, res.message
        feeder.feed(0.1)
        st = feeder.first_state_from(feeder.sent[k_res])
        assert st.mode == ControllerState.MODE_RUNNING and not st.fault, st
        feeder.destroy()
    finally:
        rclpy.try_shutdown(context=ctx)
    assert "plan accepted: task 'standup'" in ctrl.output()


def test_realtime_forward_jump_of_the_state_stamps_faults_to_damping(ros_process):
    """Real time: the stamps follow the wall clock; a whole plan runs to its hold without a
    fault; in the next plan the stamps jump 0.4 s forward mid-motion: damping, the fault names
    the jump and the parameter, and the plan time did not skip."""
    from rclpy.context import Context

    from bezier_leap import topics
    from bezier_leap.plan import plan_to_msg
    from bezier_leap_msgs import msg as msgs
    from bezier_leap_msgs.msg import ControllerState
    from bezier_leap_msgs.srv import SetPlan

    # states older than 50 ms (this process's publisher stalled under load) are a different
    # fault: the state timeout is raised so that only the time base's jump can fault here
    ctrl = _controller(ros_process, "mode:=realtime", "rate_hz:=1000.0", "state_timeout_s:=0.5")
    short, long_ = handmade.hold_plan(duration=0.6), handmade.hold_plan(duration=5.0)
    jump = {"ns": 0}
    t0 = time.monotonic_ns()
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        feeder = _Feeder(ctx, _torso_q(short), lambda k: STAMP0_NS + time.monotonic_ns() - t0 + jump["ns"])
        cli = feeder.node.create_client(SetPlan, topics.CONTROLLER_SET_PLAN)
        feeder.spin_until(lambda: len(feeder.commands) >= 10, 60, "the controller answering states")

        def mode() -> str:
            return feeder.states[-1].mode if feeder.states else ""

        req = SetPlan.Request()
        req.trajectory, req.start = plan_to_msg(short, msgs), True
        res, _ = feeder.call(cli, req)
        assert res.success, res.message
        n0 = len(feeder.states)
        feeder.spin_until(lambda: mode() == ControllerState.MODE_HOLD, 20, "the end of the plan without a jump")
        feeder.feed(0.3)
        faults = [(m.mode, m.fault) for m in feeder.states[n0:] if m.mode == ControllerState.MODE_DAMPING or m.fault]
        assert not faults, faults

        req.trajectory = plan_to_msg(long_, msgs)
        res, _ = feeder.call(cli, req)
        assert res.success, res.message
        feeder.spin_until(lambda: mode() == ControllerState.MODE_RUNNING and feeder.states[-1].plan_time > 0.2,
                          20, "the second plan running")
        t_jump = feeder.states[-1].plan_time
        jump["ns"] = 400_000_000
        feeder.spin_until(lambda: mode() == ControllerState.MODE_DAMPING, 10, "damping after the jump")
        st = feeder.states[-1]
        assert "jumped forward" in st.fault and "realtime_max_gap_s" in st.fault, st.fault
        assert t_jump <= st.plan_time < t_jump + 0.3, (t_jump, st.plan_time)   # 0.4 s not skipped
        feeder.destroy()
    finally:
        rclpy.try_shutdown(context=ctx)
    assert "damping: time base jumped forward" in ctrl.output()


def test_a_realtime_gap_bound_within_two_loop_periods_is_refused_at_start_up():
    """Every tick steps the plan clock by a loop period: a bound that small would fault every
    plan, so the node refuses to start, naming the parameter (exit code 2)."""
    import os
    import subprocess

    r = subprocess.run(["timeout", "-k", "5", "60", sys.executable, "-m", "controller_node.node", "--ros-args",
                        "-p", "mode:=realtime", "-p", "rate_hz:=10.0"], capture_output=True, text=True,
                       timeout=90, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert r.returncode == 2, (r.returncode, r.stdout[-2000:], r.stderr[-2000:])
    assert "realtime_max_gap_s: 0.05 s must exceed two loop periods (2 / rate_hz = 0.2 s)" in r.stderr, r.stderr
