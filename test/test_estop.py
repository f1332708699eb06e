"""The e-stop and the bridge's input checks: an e-stop that means stop (release -> idle -> arm),
the dead-man heartbeat, bounded step requests that honour the e-stop, non-finite driver states,
the joint-limit guard inside its margin, real-time command stamps and sequences, and the
controller's reaction (ROS-free on BridgeLoop / CommandGuard / PlanExecutor; one ROS round trip)."""
from __future__ import annotations

import math
import sys
import time

import numpy as np
import pytest

from conftest import ROOT

from bezier_leap.command import MODE_DAMPING, ActuatorCommand
from bezier_leap.sim.command_guard import (
    STATE_DAMPING, STATE_ESTOP, STATE_FAULT, STATE_IDLE, STATE_OK, CommandGuard, GuardConfig, joint_limit_guard,
)
from bezier_leap.sim.mujoco_driver import MujocoDriver
from controller_node.executor import ARMED, DAMPING, RUNNING, PlanExecutor
from controller_node.gains import load_gains
from helpers import handmade_plans as handmade
from hw_bridge.loop import MAX_STEP_SIM_S, BridgeLoop
from hw_bridge.params import validate_bridge_config

DT_NS = 250_000
EFFORT = [0.25, -0.5, 0.25, -0.5]
Q_MID = [-1.0, -1.5, -1.0, -1.5]


@pytest.fixture
def cfg():
    return GuardConfig.from_params()


class Loop(BridgeLoop):
    """BridgeLoop with its driver commands and published states recorded."""

    def __init__(self, p: dict):
        super().__init__(p)
        self.published: list = []
        self.modes: list = []
        write = self.driver.write_command

        def spy(tau, mode=0, kd=0.0):
            self.modes.append(mode)
            write(tau, mode, kd)
        self.driver.write_command = spy

    def publish_state(self) -> None:
        self.published.append((self.state.stamp_ns, self.state.q_t.copy()))


def _loop(**params) -> Loop:
    return Loop(validate_bridge_config(params))


def _answer(loop: BridgeLoop, effort=EFFORT) -> None:
    """Lockstep: answer the current state with a pure torque command and step."""
    cmd = ActuatorCommand(effort=list(effort))
    cmd.stamp_ns = loop.state.stamp_ns
    loop._step_with(cmd)


# ----------------------------------------------------------------------------- the guard

def test_guard_release_leads_to_idle_and_only_arm_applies_commands_again(cfg):
    g = CommandGuard(cfg)
    dq = [1.0, 1.0, -1.0, -1.0]
    damped = [-cfg.kd_safe * v for v in dq]
    assert g.submit(ActuatorCommand(effort=[2.0] * 4)) is None
    g.engage_estop()
    assert g.command is None, "engaging drops the held command"
    assert g.torque(Q_MID, dq) == damped and g.state == STATE_ESTOP
    assert g.arm() is not None and "e-stop engaged" in g.arm(), "no arming while engaged"
    g.release_estop()
    assert g.torque(Q_MID, dq) == damped and g.state == STATE_IDLE and "arm" in g.reason
    why = g.submit(ActuatorCommand(effort=[2.0] * 4))
    assert why is not None and "arm" in why and g.counters.commands_ignored == 2 - 1
    assert g.torque(Q_MID, dq) == damped and g.state == STATE_IDLE, "idle: a release never resumes"
    assert g.arm() is None
    assert g.torque(Q_MID, dq) == damped and g.state == STATE_DAMPING, "armed: damping until a command"
    assert g.submit(ActuatorCommand(effort=[2.0] * 4)) is None
    assert g.torque(Q_MID, dq) == [2.0] * 4 and g.state == STATE_OK
    g.set_fault("driver lost")
    assert "fault" in g.arm()


def test_joint_limit_guard_removes_the_push_into_the_stop_inside_the_margin(cfg):
    hi, lo, m = cfg.upper, cfg.lower, cfg.limit_margin
    q = list(Q_MID)
    q[1] = hi[1] - m / 2                      # front knee inside the upper margin, at rest
    tau, hit = joint_limit_guard([0.0, 8.8, 0.0, 0.0], q, [0.0] * 4, cfg)
    assert hit and tau[1] == pytest.approx(-cfg.limit_kp * m / 2) and tau[1] <= 0.0, tau
    # pulling away from the stop passes unchanged (plus the restoring spring)
    tau, _ = joint_limit_guard([0.0, -3.0, 0.0, 0.0], q, [0.0] * 4, cfg)
    assert tau[1] == pytest.approx(-3.0 - cfg.limit_kp * m / 2)
    q = list(Q_MID)
    q[2] = lo[2] + m / 2                      # hind hip inside the lower margin, pushed down
    tau, _ = joint_limit_guard([0.0, 0.0, -8.8, 0.0], q, [0.0] * 4, cfg)
    assert tau[2] == pytest.approx(cfg.limit_kp * m / 2) and tau[2] >= 0.0
    # through the whole guard: the applied torque never pushes into the stop
    g = CommandGuard(cfg)
    g.submit(ActuatorCommand(effort=[0.0, 8.8, 0.0, 0.0]))
    q = list(Q_MID)
    q[1] = hi[1] - m / 3
    assert g.torque(q, [0.0] * 4)[1] <= 0.0 and g.counters.joint_limit_hits == 1


# ----------------------------------------------------------------------------- the bridge loop

def test_bridge_estop_drops_the_command_release_is_idle_and_arm_is_needed():
    loop = _loop()
    try:
        _answer(loop)
        np.testing.assert_allclose(loop.state.tau, EFFORT, atol=1e-12)
        assert loop.guard.state == STATE_OK
        loop.estop_topic(True)
        assert loop.guard.state == STATE_ESTOP and loop.guard.command is None
        ok, msg = loop.arm()
        assert not ok and "e-stop engaged" in msg
        dq = loop.state.dq_t[3:].copy()
        _answer(loop)
        np.testing.assert_allclose(loop.state.tau, -loop.guard.cfg.kd_safe * dq, atol=1e-12)
        assert loop.modes[-1] == MODE_DAMPING
        ok, msg = loop.set_estop(False)
        assert ok and "idle" in msg and "/hw_bridge/arm" in msg and loop.guard.state == STATE_IDLE
        for _ in range(5):                              # the controller keeps commanding: not applied
            dq = loop.state.dq_t[3:].copy()
            _answer(loop)
            np.testing.assert_allclose(loop.state.tau, -loop.guard.cfg.kd_safe * dq, atol=1e-12)
            assert loop.guard.state == STATE_IDLE and loop.modes[-1] == MODE_DAMPING
        assert loop.guard.counters.commands_rejected == 0, "commands while idle are not bad commands"
        ok, msg = loop.arm()
        assert ok and "armed" in msg
        _answer(loop)
        np.testing.assert_allclose(loop.state.tau, EFFORT, atol=1e-12)
        assert loop.guard.state == STATE_OK
        assert loop.arm() == (True, "already armed")
    finally:
        loop.shutdown()


def test_heartbeat_mode_engages_the_estop_when_messages_stop():
    loop = _loop(estop_heartbeat_timeout_s=0.05)
    try:
        _answer(loop)
        loop.estop_topic(False)                        # a heartbeat
        loop._check_heartbeat(time.monotonic())
        assert loop.guard.state == STATE_OK
        loop._check_heartbeat(time.monotonic() + 0.2)   # 0.2 s without a message
        assert loop.guard.estop and loop.guard.state == STATE_ESTOP
        loop.t_estop_msg -= 1.0
        ok, msg = loop.set_estop(False)
        assert not ok and "heartbeat" in msg and "estop_heartbeat_timeout_s" in msg
        loop.estop_topic(False)                        # heartbeats flow again: a release is allowed
        ok, msg = loop.set_estop(False)
        assert ok and loop.guard.state == STATE_IDLE
    finally:
        loop.shutdown()
    off = _loop()
    try:
        off._check_heartbeat(time.monotonic() + 1e6)
        assert not off.guard.estop, "0 = heartbeat off"
    finally:
        off.shutdown()


def test_step_request_is_bounded_to_one_second_of_sim_time():
    loop = _loop()
    try:
        loop.set_paused(True)
        limit = loop.max_step_request
        assert limit == round(MAX_STEP_SIM_S / loop.dt) == 4000
        for n in (limit + 1, 1_000_000, 4_294_967_295):
            ok, msg = loop.step_paused(n)
            assert not ok and "1 s of simulated time" in msg and str(limit) in msg, msg
        assert loop.state.step == 0, "a refused request does not step"
        ok, msg = loop.step_paused(10)
        assert ok and loop.state.step == 10
    finally:
        loop.shutdown()


def test_estop_is_honoured_during_a_step_request():
    loop = _loop()
    polls = []

    def poll():
        polls.append(1)
        if len(polls) == 6:                          # the e-stop arrives while the request runs
            loop.estop_topic(True)
    loop.poll_estop = poll
    try:
        loop.set_paused(True)
        ok, msg = loop.step_paused(100)
        assert not ok and "e-stop engaged after 5 of 100 steps" in msg and "damping" in msg, msg
        assert loop.state.step == 5 and loop.guard.state == STATE_ESTOP
        ok, msg = loop.step_paused(10)
        assert not ok and "e-stop engaged" in msg and loop.state.step == 5
    finally:
        loop.shutdown()


def test_nonfinite_driver_state_is_a_fault_with_damping_and_is_not_published():
    loop = _loop()
    read = loop.driver.read_state
    poison = {"on": False}

    def read_state(ground_truth=False, out=None):
        st = read(ground_truth, out)
        if poison["on"]:
            st.dq_t[4] = math.nan
        return st
    loop.driver.read_state = read_state
    try:
        _answer(loop)
        n_pub = len(loop.published)
        poison["on"] = True
        _answer(loop)
        assert loop.guard.state == STATE_FAULT and "non-finite state: dq_t[4] = nan" in loop.guard.reason
        assert len(loop.published) == n_pub, "the non-finite state is not published"
        loop._fault_loop_once()                      # the fault loop: damping, nothing non-finite published
        assert loop.modes[-1] == MODE_DAMPING and len(loop.published) == n_pub
        loop.set_paused(True)
        ok, msg = loop.step_paused(1)
        assert not ok and "driver fault" in msg
        ok, msg = loop.reset_to("crouch", [])
        assert not ok and "non-finite" in msg, "a reset to a non-finite state keeps the fault"
        poison["on"] = False
        ok, msg = loop.reset_to("crouch", [])
        assert ok and loop.guard.state == STATE_DAMPING
    finally:
        loop.shutdown()


def test_mujoco_driver_reports_a_nonfinite_state_as_a_fault():
    drv = MujocoDriver(posture="crouch")
    drv.open()
    try:
        assert drv.faults() == []
        drv.d.qvel[3] = math.nan
        drv.read_state()
        faults = drv.faults()
        assert faults and "non-finite state: dq_t[3] = nan" in faults[0]
        drv.reset(posture="crouch")
        assert drv.faults() == []
    finally:
        drv.close()


def test_realtime_commands_with_stale_stamps_or_old_sequences_are_refused():
    loop = _loop(mode="realtime")
    try:
        loop.set_paused(True)
        loop.step_paused(2000)                       # 0.5 s of sim time
        loop._publish_state()
        ref = loop.pub_stamp_ns

        def cmd(stamp, seq):
            c = ActuatorCommand(effort=list(EFFORT))
            c.stamp_ns, c.sequence = stamp, seq
            return c
        loop.on_command(cmd(ref, 5))
        assert loop.guard.command is not None and loop.last_sequence == 5
        held = loop.guard.command
        rejected = loop.guard.counters.commands_rejected
        for c, text in ((cmd(ref, 5), "sequence 5 not above the last accepted 5"),
                        (cmd(ref, 3), "sequence 3 not above"),
                        (cmd(ref - 400_000_000, 9), "stale command"),
                        (cmd(ref + DT_NS, 10), "ahead of the newest state")):
            why = loop.order_check(c)
            assert why is not None and text in why, why
            loop.on_command(c)
            assert loop.guard.command is held, "a refused command leaves the held one"
        assert loop.refused == {"sequence": 4, "stale": 2, "ahead": 2}     # order_check + on_command each
        assert loop.guard.counters.commands_rejected == rejected + 4
        loop.on_command(cmd(ref - DT_NS, 6))
        assert loop.guard.command is not held and loop.last_sequence == 6
        ok, _ = loop.reset_to("crouch", [])
        assert ok and loop.last_sequence is None, "a reset starts a new sequence"
        assert "refused_sequence=4" in loop.summary()
    finally:
        loop.shutdown()


# ----------------------------------------------------------------------------- the controller

def _running_executor():
    sup = PlanExecutor(load_gains(), state_timeout_s=1e9)
    plan = handmade.hold_plan()
    assert sup.set_plan(plan)[0] and sup.start()[0]
    from test_controller import _torso_state
    qt, dqt = _torso_state(plan.initial_q)
    return sup, plan, qt, dqt


def test_controller_stops_its_plan_clock_on_an_estop_and_needs_a_new_plan():
    sup, plan, qt, dqt = _running_executor()
    for k in range(40):
        sup.update(k * DT_NS * 1e-9, qt, dqt, 0.0, k * DT_NS)
    assert sup.mode == RUNNING and sup.plan_time > 0
    sup.external_stop("e-stop (/estop)")
    t_stop = sup.plan_time
    for k in range(40, 80):
        cmd = sup.update(k * DT_NS * 1e-9, qt, dqt, 0.0, k * DT_NS)
        assert cmd.mode == MODE_DAMPING
    assert sup.mode == DAMPING and sup.plan_time == t_stop, "the plan clock stands still"
    ok, msg = sup.start()
    assert not ok and "load a new plan" in msg, "a release never resumes or restarts the old plan"
    sup.set_blocked("the bridge is in idle: arm first")
    ok, msg = sup.set_plan(plan)
    assert not ok and "idle" in msg
    ok, msg = sup.start()
    assert not ok and "idle" in msg
    sup.set_blocked("")
    assert sup.set_plan(plan)[0] and sup.mode == ARMED and not sup.needs_plan
    assert sup.start()[0] and sup.mode == RUNNING


def test_estop_drops_a_plan_being_built_with_its_queued_start():
    sup = PlanExecutor(load_gains(), state_timeout_s=1e9)
    ok, _ = sup.set_plan(handmade.standup_plan(), start=True, background=True)
    assert ok
    sup.external_stop("e-stop (/estop)")
    t_end = time.monotonic() + 30
    while any(t.name == "plan-build" for t in __import__("threading").enumerate()) and time.monotonic() < t_end:
        time.sleep(0.01)
    assert sup.mode == DAMPING and sup.law is None and not sup.building


# ----------------------------------------------------------------------------- ROS: the round trip

rclpy = pytest.importorskip("rclpy")


@pytest.mark.ros
def test_estop_round_trip_with_real_nodes(ros_process):
    """Bridge and controller in their own processes; a best-effort /estop publisher stops the
    plan and takes both managed nodes out of *active*; the release leaves the bridge idle;
    arming the bridge, activating the controller, then a new plan, is needed."""
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, QoSReliabilityPolicy
    from std_msgs.msg import Bool
    from lifecycle_msgs.srv import ChangeState, GetState
    from std_srvs.srv import SetBool, Trigger

    from bezier_leap import topics
    from bezier_leap.plan import plan_to_msg
    from bezier_leap_msgs import msg as msgs
    from bezier_leap_msgs.msg import BridgeStatus, ControllerState
    from bezier_leap_msgs.srv import SetPlan, Step

    env = {"PYTHONPATH": str(ROOT)}
    bridge = ros_process([sys.executable, "-m", "hw_bridge.node"], name="hw_bridge", seconds=120, env=env)
    ctrl = ros_process([sys.executable, "-m", "controller_node.node", "--ros-args", "-p", "replan:=false"],
                       name="controller", seconds=120, env=env)
    bridge.wait_for_output("hw_bridge ready", 60)
    ctrl.wait_for_output("controller ready", 60)
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("estop_test", context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        seen = {"bridge": None, "ctrl": None}
        node.create_subscription(BridgeStatus, topics.BRIDGE_STATUS, lambda m: seen.__setitem__("bridge", m), 10)
        node.create_subscription(ControllerState, topics.CONTROLLER_STATE, lambda m: seen.__setitem__("ctrl", m), 10)
        estop_pub = node.create_publisher(Bool, topics.ESTOP_TOPIC,
                                          QoSProfile(depth=10, reliability=QoSReliabilityPolicy.BEST_EFFORT))
        clients = {"set_plan": (node.create_client(SetPlan, topics.CONTROLLER_SET_PLAN), SetPlan),
                   "start": (node.create_client(Trigger, topics.CONTROLLER_START), Trigger),
                   "estop": (node.create_client(SetBool, topics.ESTOP_SERVICE), SetBool),
                   "arm": (node.create_client(Trigger, topics.ARM_SERVICE), Trigger),
                   "pause": (node.create_client(SetBool, topics.PAUSE_SERVICE), SetBool),
                   "step": (node.create_client(Step, topics.STEP_SERVICE), Step),
                   "ctrl_change": (node.create_client(ChangeState, "/controller/change_state"), ChangeState),
                   "ctrl_get": (node.create_client(GetState, "/controller/get_state"), GetState),
                   "bridge_get": (node.create_client(GetState, "/hw_bridge/get_state"), GetState)}

        def spin_until(pred, timeout, what):
            end = time.monotonic() + timeout
            while time.monotonic() < end:
                if pred():
                    return
                ex.spin_once(timeout_sec=0.01)
            raise AssertionError(f"timed out waiting for {what}: bridge={seen['bridge']} ctrl={seen['ctrl']}")

        def call(name, timeout=10.0, **fields):
            cli, typ = clients[name]
            spin_until(cli.service_is_ready, 30, f"service {name}")
            req = typ.Request()
            for k, v in fields.items():
                setattr(req, k, v)
            for _ in range(3):
                fut = cli.call_async(req)
                end = time.monotonic() + timeout
                while not fut.done() and time.monotonic() < end:
                    ex.spin_once(timeout_sec=0.01)
                if fut.done():
                    return fut.result()
                cli.remove_pending_request(fut)
            raise AssertionError(f"no reply from {name}")

        def lifecycle(name):
            return call(name).current_state.label

        def activate_controller():
            cli, typ = clients["ctrl_change"]
            spin_until(cli.service_is_ready, 30, "controller change_state")
            req = typ.Request()
            req.transition.label = "activate"
            fut = cli.call_async(req)
            spin_until(fut.done, 10, "activate answer")
            return fut.result().success

        def plan_request(start=True):
            return plan_to_msg(handmade.hold_plan(duration=5.0), msgs), start

        def mode():
            return seen["ctrl"].mode if seen["ctrl"] is not None else None

        traj, start = plan_request()
        r = call("set_plan", trajectory=traj, start=start)
        assert r.success, r.message
        spin_until(lambda: mode() == ControllerState.MODE_RUNNING and seen["ctrl"].plan_time > 0.01, 60, "running")
        spin_until(lambda: seen["bridge"] is not None and seen["bridge"].state == "ok", 30, "bridge ok")

        # a best-effort publisher is heard by both nodes
        end = time.monotonic() + 20
        while time.monotonic() < end and not (seen["bridge"].state == "estop"
                                              and mode() == ControllerState.MODE_DAMPING):
            estop_pub.publish(Bool(data=True))
            for _ in range(10):
                ex.spin_once(timeout_sec=0.01)
        assert seen["bridge"].state == "estop", seen["bridge"]
        assert mode() == ControllerState.MODE_DAMPING and "e-stop" in seen["ctrl"].fault, seen["ctrl"]
        assert lifecycle("ctrl_get") == "inactive" and lifecycle("bridge_get") == "inactive"
        t_stop = seen["ctrl"].plan_time
        t_end = time.monotonic() + 0.5
        spin_until(lambda: time.monotonic() > t_end, 5, "half a second")
        assert seen["ctrl"].plan_time == t_stop, "the controller's plan clock stands still"

        r = call("estop", data=False)
        assert r.success and "idle" in r.message, r.message
        spin_until(lambda: seen["bridge"].state == "idle", 10, "bridge idle")
        # the controller is inactive: starts and plans are refused, and activation too while the
        # bridge still reports the e-stop
        r = call("start")
        assert not r.success and "inactive" in r.message, r.message
        traj, _ = plan_request()
        r = call("set_plan", trajectory=traj, start=True)
        assert not r.success and "inactive" in r.message, r.message
        assert mode() == ControllerState.MODE_DAMPING, "a release never resumes the plan"

        r = call("arm")
        assert r.success, r.message
        assert lifecycle("bridge_get") == "active"
        spin_until(lambda: seen["bridge"].state in ("damping", "ok"), 10, "bridge armed")
        for _ in range(50):                 # the controller sees the armed status at its next message
            if activate_controller():
                break
            time.sleep(0.1)
        assert lifecycle("ctrl_get") == "active"
        r = call("start")
        assert not r.success and "new plan" in r.message, r.message
        traj, _ = plan_request()
        r = call("set_plan", trajectory=traj, start=True)
        assert r.success, r.message
        spin_until(lambda: mode() == ControllerState.MODE_RUNNING and seen["bridge"].state == "ok", 60,
                   "running again after arm, activate and a new plan")

        # a step request of the paused bridge: bounded, and ended by an e-stop that arrives meanwhile
        r = call("pause", data=True)
        assert r.success
        r = call("step", steps=4001)
        assert not r.success and "at most 1 s of simulated time" in r.message, r.message
        cli, typ = clients["step"]
        req = typ.Request()
        req.steps = 4000
        fut = cli.call_async(req)
        t_sent = time.monotonic()
        while not fut.done() and time.monotonic() < t_sent + 30:
            if time.monotonic() > t_sent + 0.05:     # once the request is being served
                estop_pub.publish(Bool(data=True))
            ex.spin_once(timeout_sec=0.001)
        assert fut.done()
        r = fut.result()
        assert not r.success and "e-stop engaged after" in r.message and "of 4000 steps" in r.message, r.message
        spin_until(lambda: seen["bridge"].state == "estop" and mode() == ControllerState.MODE_DAMPING, 10,
                   "e-stop after the step request")
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    assert ctrl.stop() == 0 and bridge.stop() == 0
    for proc in (bridge, ctrl):
        assert "Traceback" not in proc.log_path.read_text()
