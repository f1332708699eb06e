"""The e-stop and the bridge's input checks: an e-stop that means stop (release -> idle -> arm),
the dead-man heartbeat, bounded step requests that honour the e-stop, non-finite driver states,
the joint-limit guard inside its margin, real-time command stamps and sequences, and the
controller's reaction, ROS-free on BridgeLoop / CommandGuard / PlanExecutor (the round trip through
the node processes: test/ros/test_estop_round_trip.py)."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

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

        def spy(tau, mode=0, kd=0.0, gains=None):
            self.modes.append(mode)
            write(tau, mode, kd, gains)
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
