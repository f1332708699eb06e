"""The simulation layer and hw_bridge: MuJoCo driver physics (stand, contact forces, ground truth,
falls), the command guard, the in-process LockstepSim, and the bridge node as a separate process
over real DDS (lockstep clock, services, e-stop, NaN/huge commands, command timeout) plus the udp
driver end to end with a driver_sim process that gets SIGKILLed."""
from __future__ import annotations

import math
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import ROOT

if str(ROOT) not in sys.path:   # hw_bridge importable before the editable install knows it
    sys.path.insert(0, str(ROOT))

from bezier_leap.model import default_model  # noqa: E402
from bezier_leap.command import MODE_DAMPING, ActuatorCommand  # noqa: E402
from bezier_leap.sim.command_guard import (  # noqa: E402
    STATE_DAMPING, STATE_ESTOP, STATE_FAULT, STATE_OK, CommandGuard, GuardConfig, clamp_torque, command_timed_out,
    joint_limit_guard, validate_command,
)
from bezier_leap.sim.driver import DriverError  # noqa: E402
from bezier_leap.sim.lockstep import LockstepSim  # noqa: E402
from bezier_leap.sim.mujoco_driver import MujocoDriver, static_torques  # noqa: E402
from hw_bridge.link_key import write_key  # noqa: E402

DT_NS = 250_000


@pytest.fixture(scope="module")
def model():
    return default_model()


@pytest.fixture
def drv():
    d = MujocoDriver()
    d.open()
    yield d
    d.close()


def _hold_command(model, posture="crouch", kp=3.0, kd=0.02):
    q = model.posture_state(posture)
    return ActuatorCommand(effort=static_torques(model, q).tolist(), position=q[3:].tolist(), kp=[kp] * 4, kd=[kd] * 4)


# ----------------------------------------------------------------------------- MuJoCo physics

def test_stand_holds_crouch_without_sinking_or_creep(model, drv):
    """Static torques of the model (+ a small joint PD: constant torques alone leave the closed
    chain at an unstable equilibrium) hold the crouch: feet neither sink nor slide."""
    cmd = _hold_command(model)
    p0 = drv.foot_positions()
    assert np.allclose(p0[:, 1], 0.0, atol=1e-12), "reset puts the foot points on the ground (z = 0)"
    worst_sink = 0.0
    for k in range(8000):                                      # 2 s
        s = drv.read_state()
        tau = np.asarray(cmd.effort) + 3.0 * (np.asarray(cmd.position) - s.q_t[3:]) - 0.02 * s.dq_t[3:]
        drv.write_command(tau)
        drv.step()
        if k % 100 == 0:
            worst_sink = max(worst_sink, -drv.foot_positions()[:, 1].min())
    p1 = drv.foot_positions()
    slide = np.abs(p1[:, 0] - p0[:, 0]).max()
    assert worst_sink < 1e-3, f"feet sank {worst_sink * 1e3:.3f} mm"
    assert slide < 1e-3, f"feet slid {slide * 1e3:.3f} mm"
    s = drv.read_state()
    pd_part = 3.0 * np.abs(np.asarray(cmd.position) - s.q_t[3:]).max()
    assert pd_part < 0.02, "the stand is held by the static torques, not by the PD"
    assert not drv.fell


def test_contact_forces_balance_gravity_standing(model, drv):
    cmd = _hold_command(model)
    for _ in range(2000):
        s = drv.read_state()
        drv.write_command(np.asarray(cmd.effort) + 3.0 * (np.asarray(cmd.position) - s.q_t[3:]) - 0.02 * s.dq_t[3:])
        drv.step()
    g = drv.read_state(ground_truth=True).truth
    mg = model.mass * model.gravity
    total = g.grf_front + g.grf_hind
    assert g.contact_front and g.contact_hind and not g.body_contact
    assert abs(total[1] - mg) < 0.005 * mg, f"sum F_z = {total[1]:.4f} N vs m g = {mg:.4f} N"
    assert abs(total[0]) < 0.01 * mg
    assert g.grf_front[1] > 0 and g.grf_hind[1] > 0, "force of the ground on the robot points up"
    # no net moment about the CoM at rest: sum (c_i - r) x F_i = 0
    feet = {f: model.foot_position_np(g.q, f) for f in ("front", "hind")}
    r = g.q[:2]
    moment = sum((feet[f][0] - r[0]) * F[1] - (feet[f][1] - r[1]) * F[0]
                 for f, F in (("front", g.grf_front), ("hind", g.grf_hind)))
    assert abs(moment) < 0.01, f"net moment about the CoM {moment:.4f} N m"


def test_ground_truth_com_equals_model_and_mujoco(model, drv):
    import mujoco

    rng = np.random.default_rng(0)
    body = drv.m.body("torso").id
    for _ in range(5):
        q = model.posture_state("crouch") + np.r_[0.3, 0.2, 0.3 * rng.standard_normal(5)]
        dq = rng.standard_normal(7)
        drv.reset(q=q, dq=dq)
        g = drv.read_state(ground_truth=True).truth
        np.testing.assert_allclose(g.q, q, atol=1e-12)       # the model's CoM (reset went through it)
        np.testing.assert_allclose(g.dq, dq, atol=1e-12)
        np.testing.assert_allclose(g.torso_position, model.torso_center_np(q), atol=1e-12)
        # and after free motion: MuJoCo's CoM state == the model's torso_to_com_state
        for _ in range(200):
            drv.write_command(rng.standard_normal(4))
            drv.step()
        g = drv.read_state(ground_truth=True).truth
        qc, dqc = drv.com_state_model()
        np.testing.assert_allclose(g.q, qc, atol=1e-12)
        np.testing.assert_allclose(g.dq, dqc, atol=1e-12)
        mujoco.mj_forward(drv.m, drv.d)
        np.testing.assert_allclose(drv.d.subtree_com[body][[0, 2]], qc[:2], atol=1e-12)


def test_zero_torque_collapse_is_detected_as_fall_and_reset_clears_it(drv):
    assert not drv.read_state(ground_truth=True).truth.body_contact
    for _ in range(4000):
        drv.write_command([0.0] * 4)
        drv.step()
    assert drv.fell and drv.read_state(ground_truth=True).truth.body_contact
    t = drv.stamp_ns
    s = drv.reset(posture="crouch")
    assert not drv.fell and s.step == 0 and s.stamp_ns == t + DT_NS, "clock monotonic across resets"


def test_kinematic_link_contact_criterion_is_mujocos_geometry(drv):
    """The summary's fall check without ground truth (a real driver) is exact: a link capsule
    touches MuJoCo's ground exactly when a hip, knee or shank-capsule end is below
    link_radius − foot_radius (from config/robot.yaml, −2 mm), for random postures shifted to
    1 µm above / below that height."""
    import mujoco

    from bezier_leap.run_summary import RunRecord, _points, summarize
    from bezier_leap.robot_description import link_ground_contact_z
    from helpers import handmade_plans as handmade

    p = drv.params
    z_touch = link_ground_contact_z(p)
    assert z_touch == pytest.approx(p.mujoco.link_radius - p.mujoco.foot_radius) and z_touch < 0
    ground = drv.m.geom("ground").id
    feet = {drv.m.geom("front_foot").id, drv.m.geom("hind_foot").id}
    names = [f"{leg}_{k}" for leg in ("front", "hind") for k in ("hip", "knee", "shank_end")]
    plan = handmade.hold_plan()
    rng = np.random.default_rng(11)
    (hl, hu), (kl, ku) = p.hip_range, p.knee_range
    checked = 0
    for _ in range(40):
        q = np.array([0.0, 0.0, rng.uniform(-0.6, 0.6), rng.uniform(hl, hu), rng.uniform(kl, ku),
                      rng.uniform(hl, hu), rng.uniform(kl, ku)])
        low = min(float(_points(q[None, :], p)[k][0, 1]) for k in names)
        for eps, touching in ((1e-6, False), (-1e-6, True)):
            qt = q.copy()
            qt[1] = z_touch + eps - low
            drv.d.qpos[:] = qt
            drv.d.qvel[:] = 0.0
            mujoco.mj_forward(drv.m, drv.d)
            link = any((int(c.geom1) == ground and int(c.geom2) not in feet)
                       or (int(c.geom2) == ground and int(c.geom1) not in feet)
                       for c in drv.d.contact[:drv.d.ncon])
            assert link == touching, (q, eps)
            rec = RunRecord(js_t=np.array([0.0, 0.00025]), js_q=np.stack([qt, qt]), js_tau=np.zeros((2, 4)),
                            plan_start=0.0)
            s = summarize(plan, rec, torso_bound_rad=10.0)
            assert s["fell"] == touching, s["fall_reason"]
            assert s["contacts_from"] == "kinematics"
            checked += 1
    assert checked == 80
    drv.reset(posture="crouch")


def test_reset_rejects_bad_input(drv):
    with pytest.raises(DriverError, match="unknown posture"):
        drv.reset(posture="no_such_posture")
    with pytest.raises(DriverError):
        drv.reset(q=[0.0] * 3)
    with pytest.raises(DriverError):
        drv.reset(q=[math.nan] * 7)


def test_bare_steps_advance_the_clock_exactly(drv):
    """What the bare stepping loop must do (its speed is the loop benchmark's, not a test's): each
    step advances the step count by one and the stamp by exactly one timestep, and the state
    stays finite."""
    s0 = drv.read_state().copy()
    n = 4000
    for _ in range(n):
        assert drv.step()
    s = drv.read_state()
    assert s.step == s0.step + n and s.stamp_ns == s0.stamp_ns + n * DT_NS
    assert np.all(np.isfinite(s.q_t)) and np.all(np.isfinite(s.dq_t))
    assert drv.faults() == []


def test_unstable_simulation_is_a_driver_fault(model, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)              # MuJoCo writes MUJOCO_LOG.TXT into the working directory
    sim = LockstepSim()
    sim.apply(_hold_command(model))
    sim.step(10)
    assert sim.status()["state"] == "ok" and sim.driver.faults() == []
    sim.driver.d.qvel[1] = math.nan          # MuJoCo resets itself on NaN: must not pass silently
    sim.step(1)
    st = sim.status()
    assert st["state"] == STATE_FAULT and "unstable" in st["reason"]
    dq = sim.state().dq_t[3:].copy()
    s = sim.step(1)
    np.testing.assert_allclose(s.tau, -sim.guard.cfg.kd_safe * dq, atol=1e-12)
    sim.reset(posture="crouch")
    assert sim.driver.faults() == [] and sim.status()["state"] == "damping"
    sim.close()


# ----------------------------------------------------------------------------- safety

@pytest.fixture
def cfg():
    return GuardConfig.from_params(kd_safe=0.5)


def test_validation_rejects_malformed_commands(cfg):
    ok = ActuatorCommand(effort=[1.0, 2.0, 3.0, 4.0])
    assert validate_command(ok, cfg) is None
    assert "non-finite effort[2]" in validate_command(ActuatorCommand(effort=[0, 0, math.nan, 0]), cfg)
    assert "non-finite position" in validate_command(ActuatorCommand(position=[math.inf, 0, 0, 0]), cfg)
    assert "kp[1]" in validate_command(ActuatorCommand(kp=[0, -1.0, 0, 0]), cfg)
    assert "kd[3]" in validate_command(ActuatorCommand(kd=[0, 0, 0, 1e9]), cfg)
    assert "unknown mode" in validate_command(ActuatorCommand(mode=7), cfg)
    assert "lengths" in validate_command(ActuatorCommand(effort=[0.0] * 3), cfg)
    huge = ActuatorCommand(effort=[1e300, -1e300, 1e300, 1e300])
    assert validate_command(huge, cfg) is None, "huge is clamped, not rejected"


def test_nan_command_is_rejected_and_gives_damping(cfg):
    sup = CommandGuard(cfg)
    q, dq = [-0.3, -2.4, -0.3, -2.4], [1.0, -2.0, 3.0, -4.0]
    assert sup.submit(ActuatorCommand(effort=[1.0, 1.0, 1.0, 1.0])) is None
    assert sup.torque(q, dq) == [1.0, 1.0, 1.0, 1.0] and sup.state == STATE_OK
    assert sup.submit(ActuatorCommand(effort=[1.0, math.nan, 1.0, 1.0])) is not None
    tau = sup.torque(q, dq)
    assert tau == [-0.5, 1.0, -1.5, 2.0] and sup.state == STATE_DAMPING, "no hold of the previous command"
    assert "rejected" in sup.reason and sup.counters.commands_rejected == 1
    assert sup.submit(ActuatorCommand(effort=[0.5] * 4)) is None
    assert sup.torque(q, dq) == [0.5] * 4 and sup.state == STATE_OK


def test_huge_torque_is_clamped_and_counted(cfg):
    sup = CommandGuard(cfg)
    sup.submit(ActuatorCommand(effort=[1e6, -1e6, 5.0, -1e300]))
    tau = sup.torque([-0.3, -2.4, -0.3, -2.4], [0.0] * 4)
    assert tau == [10.0, -10.0, 5.0, -10.0]
    assert sup.counters.torque_clamps == 3
    assert clamp_torque([math.nan, 0.0, 0.0, 0.0], 10.0) == ([0.0, 0.0, 0.0, 0.0], 1)


def test_estop_latches_damping_until_released(cfg):
    sup = CommandGuard(cfg)
    sup.submit(ActuatorCommand(effort=[2.0] * 4))
    dq = [1.0, 1.0, -1.0, -1.0]
    sup.engage_estop()
    assert sup.torque([-0.3, -2.4, -0.3, -2.4], dq) == [-0.5, -0.5, 0.5, 0.5] and sup.state == STATE_ESTOP
    sup.submit(ActuatorCommand(effort=[2.0] * 4))          # commands keep arriving: still damping
    assert sup.torque([-0.3, -2.4, -0.3, -2.4], dq) == [-0.5, -0.5, 0.5, 0.5] and sup.state == STATE_ESTOP
    sup.release_estop()                                    # idle: still damping, commands not applied
    assert sup.submit(ActuatorCommand(effort=[2.0] * 4)) is not None
    assert sup.torque([-0.3, -2.4, -0.3, -2.4], dq) == [-0.5, -0.5, 0.5, 0.5] and sup.state == "idle"
    assert sup.arm() is None
    sup.submit(ActuatorCommand(effort=[2.0] * 4))
    assert sup.torque([-0.3, -2.4, -0.3, -2.4], dq) == [2.0] * 4 and sup.state == STATE_OK


def test_command_timeout_gives_damping(cfg):
    sup = CommandGuard(cfg)
    q, dq = [-0.3, -2.4, -0.3, -2.4], [2.0] * 4
    sup.submit(ActuatorCommand(effort=[1.0] * 4), now=10.0)
    assert sup.torque(q, dq, now=10.2) == [1.0] * 4
    assert sup.torque(q, dq, now=10.26) == [-1.0] * 4 and sup.state == STATE_DAMPING
    assert "timeout" in sup.reason and sup.counters.timeouts == 1
    assert command_timed_out(None, 0.0, 1.0) and not command_timed_out(1.0, 1.5, 1.0)
    sup.submit(ActuatorCommand(effort=[1.0] * 4), now=11.0)
    assert sup.torque(q, dq, now=11.0) == [1.0] * 4 and sup.state == STATE_OK


def test_driver_fault_has_priority_and_needs_clearing(cfg):
    sup = CommandGuard(cfg)
    sup.submit(ActuatorCommand(effort=[1.0] * 4))
    sup.set_fault("driver lost")
    assert sup.torque([-0.3] * 4, [1.0] * 4) == [-0.5] * 4 and sup.state == STATE_FAULT and sup.reason == "driver lost"
    sup.engage_estop()
    assert sup.state == STATE_FAULT or sup.torque([-0.3] * 4, [0.0] * 4) and sup.state == STATE_FAULT
    sup.clear_fault()
    sup.release_estop()
    assert sup.arm() is None
    sup.submit(ActuatorCommand(effort=[1.0] * 4))
    assert sup.torque([-0.3] * 4, [0.0] * 4) == [1.0] * 4


def test_damping_mode_command(cfg):
    sup = CommandGuard(cfg)
    sup.submit(ActuatorCommand(effort=[9.0] * 4, mode=MODE_DAMPING))
    assert sup.torque([-0.3] * 4, [2.0, 0.0, -2.0, 0.0]) == [-1.0, 0.0, 1.0, 0.0]


def test_joint_limit_guard(cfg):
    hi, lo, m = cfg.upper, cfg.lower, cfg.limit_margin
    q_mid = [(a + b) / 2 for a, b in zip(lo, hi)]
    tau, hit = joint_limit_guard([1.0] * 4, q_mid, [0.0] * 4, cfg)
    assert tau == [1.0] * 4 and not hit, "inactive inside the range"
    # front knee 0.01 rad into the upper guard zone, moving outward at 2 rad/s, pushed outward by
    # 1 N m: the push is removed, the spring and the damper act
    q = list(q_mid)
    q[1] = hi[1] - m + 0.01
    tau, hit = joint_limit_guard([0.0, 1.0, 0.0, 0.0], q, [0.0, 2.0, 0.0, 0.0], cfg)
    assert hit and tau[1] == pytest.approx(-cfg.limit_kp * 0.01 - cfg.limit_kd * 2.0)
    # past the lower hip limit: the outward (negative) command is zeroed, the spring pushes back
    q = list(q_mid)
    q[2] = lo[2] - 0.01
    tau, hit = joint_limit_guard([0.0, 0.0, -5.0, 0.0], q, [0.0] * 4, cfg)
    assert hit and tau[2] == pytest.approx(cfg.limit_kp * (m + 0.01)) and tau[2] > 0
    sup = CommandGuard(cfg)
    sup.submit(ActuatorCommand(effort=[0.0, 1.0, 0.0, 0.0]))
    q = list(q_mid)
    q[1] = hi[1]
    sup.torque(q, [0.0] * 4)
    assert sup.counters.joint_limit_hits == 1


# ----------------------------------------------------------------------------- LockstepSim

def test_lockstep_sim_holds_crouch_and_applies_safety(model):
    sim = LockstepSim(posture="crouch")
    cmd = _hold_command(model)
    s0 = sim.state().copy()
    for _ in range(2000):
        assert sim.apply(cmd) is None
        sim.step()
    s = sim.state()
    assert s.step == 2000 and s.stamp_ns == s0.stamp_ns + 2000 * DT_NS
    assert np.abs(s.q_t - s0.q_t).max() < 1e-3
    st = sim.status()
    assert st["state"] == "ok" and st["commands_accepted"] == 2000
    # NaN: the very next step is damping (applied torque = -kd_safe dq of the step's start state)
    dq = sim.state().dq_t[3:].copy()
    assert sim.apply(ActuatorCommand(effort=[math.nan] * 4)) is not None
    s = sim.step()
    np.testing.assert_allclose(s.tau, -sim.guard.cfg.kd_safe * dq, atol=1e-12)
    assert sim.status()["state"] == "damping"
    # huge torque: clamped to the limit on the next step
    sim.apply(ActuatorCommand(effort=[1e6, -1e6, 0.0, 0.0]))
    s = sim.step()
    assert s.tau[0] == 10.0 and s.tau[1] == -10.0
    # e-stop: damping on the next step
    sim.apply(cmd)
    sim.set_estop(True)
    dq = sim.state().dq_t[3:].copy()
    s = sim.step()
    np.testing.assert_allclose(s.tau, -sim.guard.cfg.kd_safe * dq, atol=1e-12)
    assert sim.status()["state"] == "estop"
    sim.set_estop(False)
    assert sim.status()["state"] == "idle"
    assert sim.arm() is None
    sim.reset(posture="crouch")
    assert sim.state().step == 0 and sim.status()["state"] == "damping"
    sim.close()


def test_lockstep_sim_command_timeout_on_sim_time(model):
    sim = LockstepSim(command_timeout_s=0.01)
    sim.apply(_hold_command(model))
    sim.step(41)                  # steps starting at t = 0 ... 0.01 s: age <= timeout
    assert sim.status()["state"] == "ok"
    sim.step(1)
    assert sim.status()["state"] == "damping" and "timeout" in sim.status()["reason"]
    sim.close()


def test_lockstep_sim_is_deterministic(model):
    runs = []
    for _ in range(2):
        sim = LockstepSim()
        cmd = _hold_command(model, kp=5.0)
        for k in range(500):
            cmd.effort = [e + 0.1 * math.sin(0.01 * k) for e in _hold_command(model).effort]
            sim.apply(cmd)
            sim.step()
        runs.append(sim.state().copy())
        sim.close()
    np.testing.assert_array_equal(runs[0].q_t, runs[1].q_t)
    np.testing.assert_array_equal(runs[0].tau, runs[1].tau)


def test_lockstep_sim_offline_loop_api(model):
    """What an offline closed loop needs from the sim layer: reset from a CoM-base (q, dq) and from
    a torso-base state, a command through the guard, one step, and ground truth on every step."""
    q = model.posture_state("crouch")
    dq = np.zeros(7)
    dq[0] = 0.1                                   # moving CoM
    sim = LockstepSim(posture=None, ground_truth=True)
    s = sim.reset(q=q, dq=dq)
    assert s.step == 0 and s.stamp_ns == 0, "no reset at construction: the first reset is t = 0"
    qt, dqt = model.com_to_torso_state(q, dq)
    np.testing.assert_allclose(s.q_t, qt, atol=1e-12)
    np.testing.assert_allclose(s.dq_t, dqt, atol=1e-12)
    np.testing.assert_allclose(s.truth.q, q, atol=1e-12)
    np.testing.assert_allclose(s.truth.dq, dq, atol=1e-12)
    cmd = _hold_command(model)
    assert sim.apply(cmd) is None
    s = sim.step()
    assert s.truth.contact_front and s.truth.contact_hind and not s.truth.body_contact
    assert s.truth.grf_front[1] > 0.0 and s.truth.grf_hind[1] > 0.0
    assert sim.last_tau == s.tau.tolist()
    # torso-base reset: the same state as the CoM-base one, one step later on the clock
    t_before = sim.state().stamp_ns
    s = sim.reset_torso(qt, dqt)
    assert s.step == 0 and s.stamp_ns == t_before + DT_NS
    np.testing.assert_array_equal(s.q_t, qt)
    assert sim.status()["state"] == "damping", "a reset drops the held command"
    sim.close()


def test_guard_defaults_are_the_bridge_parameters():
    from bezier_leap.sim.command_guard import load_guard_config
    from hw_bridge.params import PARAMS, guard_config, load_bridge_config

    assert load_guard_config() == guard_config(load_bridge_config())
    assert GuardConfig.from_params() == guard_config({p.name: p.default for p in PARAMS})
    cmd = ActuatorCommand(effort=[1.0] * 4)
    assert cmd.tau == cmd.effort and cmd.mode == 0 and cmd.phase == -1 and cmd.sequence == 0


def test_bridge_loop_runs_without_ros(model):
    """The bridge's loop is ROS-free: lockstep answers are matched by stamp, a paused bridge steps
    on request (damping without a command), resets clear the held command."""
    from hw_bridge.loop import BridgeLoop
    from hw_bridge.params import validate_bridge_config

    published = []

    class Loop(BridgeLoop):
        def publish_state(self) -> None:
            published.append(self.state.stamp_ns)

    loop = Loop(validate_bridge_config({}))
    cmd = _hold_command(model)
    cmd.stamp_ns = loop.state.stamp_ns + DT_NS          # answers a state that does not exist yet
    loop.on_command(cmd)
    assert loop.answer is None and loop.stale_commands == 1
    cmd.stamp_ns = loop.state.stamp_ns
    loop.on_command(cmd)
    assert loop.answer is cmd
    assert loop.step_paused(1)[0] is False, "stepping on request only while paused"
    loop.set_paused(True)
    ok, msg = loop.step_paused(3)
    assert ok and msg == "stepped 3 of 3" and loop.state.step == 3 and published[-1] == loop.state.stamp_ns
    assert loop.guard.state == STATE_DAMPING
    assert loop.reset_to("", [])[0] is False
    ok, msg = loop.reset_to("crouch", [])
    assert ok and loop.state.step == 0 and loop.answer is None
    loop.shutdown()


# ----------------------------------------------------------------------------- the node (separate process)

rclpy = pytest.importorskip("rclpy")


@pytest.fixture(scope="module")
def ros():
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("bridge_test", context=ctx)
    yield node
    rclpy.try_shutdown(context=ctx)


class BridgeClient:
    """The test's side: subscribes the bridge outputs, answers states (a tiny lockstep controller),
    calls services. Runs in the test process."""

    def __init__(self, node):
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, QoSReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Bool
        from std_srvs.srv import SetBool, Trigger

        from bezier_leap import topics
        from bezier_leap_msgs.msg import BridgeStatus, GroundTruth, JointCommand
        from bezier_leap_msgs.srv import Reset, Step

        self.node = node
        self.JointCommand, self.Bool = JointCommand, Bool
        be = QoSProfile(depth=10, reliability=QoSReliabilityPolicy.BEST_EFFORT)
        self.ex = SingleThreadedExecutor(context=node.context)
        self.ex.add_node(node)
        self.states = {}            # stamp -> (position, velocity, effort)
        self.order = []             # distinct stamps in arrival order
        self.clock = None
        self.status = None
        self.gt = None
        self.policy = None          # state (stamp, pos, vel, eff) -> JointCommand fields dict, or None
        self.answered = set()
        self.seq = 0
        self.subs = [
            node.create_subscription(JointState, topics.JOINT_STATES, self._on_state, be),
            node.create_subscription(Clock, topics.CLOCK, self._on_clock, be),
            node.create_subscription(BridgeStatus, topics.BRIDGE_STATUS, self._on_status,
                                     QoSProfile(depth=10, reliability=QoSReliabilityPolicy.RELIABLE)),
            node.create_subscription(GroundTruth, topics.GROUND_TRUTH, self._on_gt, be),
        ]
        self.pub = node.create_publisher(JointCommand, topics.JOINT_COMMAND, be)
        self.estop_pub = node.create_publisher(Bool, topics.ESTOP_TOPIC, 10)
        self.cli = {"reset": node.create_client(Reset, topics.RESET_SERVICE),
                    "pause": node.create_client(SetBool, topics.PAUSE_SERVICE),
                    "step": node.create_client(Step, topics.STEP_SERVICE),
                    "estop": node.create_client(SetBool, topics.ESTOP_SERVICE),
                    "arm": node.create_client(Trigger, topics.ARM_SERVICE)}
        self.types = {"reset": Reset, "pause": SetBool, "step": Step, "estop": SetBool, "arm": Trigger}

    def close(self):
        for s in self.subs:
            self.node.destroy_subscription(s)
        self.node.destroy_publisher(self.pub)
        self.node.destroy_publisher(self.estop_pub)
        for c in self.cli.values():
            self.node.destroy_client(c)

    # --- callbacks
    def _on_state(self, m):
        stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        if stamp not in self.states:
            self.order.append(stamp)
        self.states[stamp] = (np.array(m.position), np.array(m.velocity), np.array(m.effort))
        if self.policy is not None:      # answer re-published states too (their answer may be lost)
            fields = self.policy(stamp, *self.states[stamp])
            if fields is not None:
                self.answer(stamp, **fields)

    def answer(self, stamp, effort=(0.0,) * 4, mode=0, kp=(0.0,) * 4, kd=(0.0,) * 4, position=(0.0,) * 4):
        c = self.JointCommand()
        c.header.stamp.sec, c.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        self.seq += 1
        c.sequence = self.seq
        c.mode = mode
        c.effort = [float(x) for x in effort]
        c.kp = [float(x) for x in kp]
        c.kd = [float(x) for x in kd]
        c.position = [float(x) for x in position]
        self.answered.add(stamp)
        self.pub.publish(c)

    def _on_clock(self, m):
        self.clock = m.clock.sec * 1_000_000_000 + m.clock.nanosec

    def _on_status(self, m):
        self.status = m

    def _on_gt(self, m):
        self.gt = m

    # --- helpers
    @property
    def latest(self):
        return self.order[-1] if self.order else None

    def spin(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.002)

    def spin_until(self, pred, timeout=10.0, what="condition"):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return
            self.ex.spin_once(timeout_sec=0.002)
        raise AssertionError(f"timed out waiting for {what}; status={self.status}")

    def call(self, name, timeout=10.0, **fields):
        cli = self.cli[name]
        self.spin_until(lambda: cli.service_is_ready(), timeout, f"service {name}")
        req = self.types[name].Request()
        for k, v in fields.items():
            setattr(req, k, v)
        fut = cli.call_async(req)
        self.spin_until(fut.done, timeout, f"{name} response")
        return fut.result()

    def run_steps(self, n, policy=None, timeout=30.0):
        """Answer n new states (distinct stamps) with ``policy`` (default zero torque)."""
        self.policy = policy or (lambda stamp, p, v, e: {})
        start = len(self.answered)
        if self.latest is not None and self.latest not in self.answered:
            self.answer(self.latest, **self.policy(self.latest, *self.states[self.latest]))
        self.spin_until(lambda: len(self.answered) - start >= n, timeout, f"{n} lockstep steps")
        self.policy = None
        # the bridge now waits at the state after the last answered one
        self.spin_until(lambda: self.latest not in self.answered, timeout, "the next (unanswered) state")


def _bridge_cmd(*params):
    args = [sys.executable, "-m", "hw_bridge.node", "--ros-args"]
    for p in params:
        args += ["-p", p]
    return args


def _hold_policy(model, effort_scale=1.0):
    cmd = _hold_command(model)

    def policy(stamp, pos, vel, eff):
        return {"effort": [effort_scale * e for e in cmd.effort], "kp": cmd.kp, "kd": cmd.kd, "position": cmd.position}
    return policy


@pytest.mark.ros
def test_node_lockstep_services_estop_faults(ros, ros_process, model):
    kd_safe = 0.5
    bridge = ros_process(_bridge_cmd("command_timeout_s:=0.4", f"kd_safe:={kd_safe}", "ground_truth_every:=4"),
                         name="hw_bridge", seconds=90)
    bridge.wait_for_output("hw_bridge ready", timeout=30)
    c = BridgeClient(ros)
    try:
        c.spin_until(lambda: c.latest is not None and c.status is not None, 15, "first state and status")
        assert c.status.driver == "mujoco" and c.status.lockstep
        t0 = c.latest
        c.spin(0.6)                      # > command_timeout_s: held until the first command (no free run)
        assert c.latest == t0, "the simulation waits for its first command"

        # --- /clock advances exactly one step per command
        n = 300
        c.run_steps(n, _hold_policy(model))
        c.spin(0.1)                      # < command_timeout_s: nothing moves without commands
        assert c.latest == t0 + n * DT_NS, (c.latest - t0) / DT_NS
        assert c.clock == c.latest
        stamps = [s for s in c.order if s >= t0]
        assert np.all(np.diff(stamps) == DT_NS), "every state of the run was seen once, one step apart"
        c.spin_until(lambda: c.status.state == "ok", 5, "status ok")
        c.spin_until(lambda: c.gt is not None, 5, "ground truth")
        assert abs(c.gt.grf_front[1] + c.gt.grf_hind[1] - model.mass * model.gravity) < 0.5

        # --- pause / step
        assert not c.call("step", steps=5).success, "step needs pause"
        assert c.call("pause", data=True).success
        tp = c.latest
        c.policy = _hold_policy(model)
        c.spin(0.1)
        c.policy = None
        assert c.latest == tp, "paused: answers do not advance"
        r = c.call("step", steps=10)
        assert r.success and abs(r.sim_time - (tp + 10 * DT_NS) * 1e-9) < 1e-12
        c.spin_until(lambda: c.clock == tp + 10 * DT_NS, 5, "clock after step")
        assert c.call("pause", data=False).success
        c.run_steps(20, _hold_policy(model))

        # --- reset
        r = c.call("reset", posture="no_such_posture")
        assert not r.success and "unknown posture" in r.message
        r = c.call("reset", q=[0.0, 0.1, 0.0])
        assert not r.success
        r = c.call("reset", q=[math.nan] * 7)
        assert not r.success
        before = c.latest
        r = c.call("reset", posture="crouch")
        assert r.success, r.message
        c.spin_until(lambda: c.latest == before + DT_NS, 5, "the reset state (one step later)")
        qt_expected, _ = model.com_to_torso_state(model.posture_state("crouch"), np.zeros(7))
        np.testing.assert_allclose(c.states[c.latest][0], qt_expected, atol=1e-12)
        c.run_steps(40, _hold_policy(model))

        # --- e-stop via the topic: once engaged, the next step is damped
        c.estop_pub.publish(c.Bool(data=True))
        c.spin_until(lambda: c.status.state == "estop", 5, "estop status (topic)")
        k = c.latest
        c.answer(k, **_hold_policy(model)(k, *c.states[k]))
        c.spin_until(lambda: c.latest == k + DT_NS, 5, "the step after the e-stop")
        v_k = c.states[k][1]
        np.testing.assert_allclose(c.states[k + DT_NS][2][3:], -kd_safe * v_k[3:], atol=1e-12)
        c.run_steps(10, _hold_policy(model))
        assert c.status.state == "estop"
        r = c.call("estop", data=False)
        assert r.success and "idle" in r.message
        c.spin_until(lambda: c.status.state == "idle", 5, "idle after the release")
        k = c.latest
        c.answer(k, effort=[0.25, 0.5, 0.25, 0.5])
        c.spin_until(lambda: c.latest == k + DT_NS, 5, "step while idle")
        np.testing.assert_allclose(c.states[k + DT_NS][2][3:], -kd_safe * c.states[k][1][3:], atol=1e-12)
        assert c.call("arm").success
        c.run_steps(5, _hold_policy(model))
        k = c.latest
        c.answer(k, effort=[0.25, 0.5, 0.25, 0.5])
        c.spin_until(lambda: c.latest == k + DT_NS, 5, "step after release")
        np.testing.assert_allclose(c.states[k + DT_NS][2][3:], [0.25, 0.5, 0.25, 0.5], atol=1e-12)
        # e-stop via the service
        assert c.call("estop", data=True).success
        k = c.latest
        c.answer(k, effort=[1.0] * 4)
        c.spin_until(lambda: c.latest == k + DT_NS, 5, "step after the e-stop service")
        np.testing.assert_allclose(c.states[k + DT_NS][2][3:], -kd_safe * c.states[k][1][3:], atol=1e-12)
        c.spin_until(lambda: c.status.state == "estop", 5, "estop status (service)")
        assert c.call("estop", data=False).success
        assert c.call("arm").success
        c.run_steps(5, _hold_policy(model))

        # --- NaN command: rejected, that step is damped
        rejected = c.status.commands_rejected
        k = c.latest
        c.answer(k, effort=[math.nan, 0.0, 0.0, 0.0])
        c.spin_until(lambda: c.latest == k + DT_NS, 5, "step after NaN")
        np.testing.assert_allclose(c.states[k + DT_NS][2][3:], -kd_safe * c.states[k][1][3:], atol=1e-12)
        c.spin_until(lambda: c.status.commands_rejected == rejected + 1, 5, "rejection counted")
        assert c.status.state == "damping" and "non-finite" in c.status.fault
        # --- huge torque: clamped on that step
        clamps = c.status.torque_clamps
        k = c.latest
        c.answer(k, effort=[1e6, -1e6, 0.0, 0.0])
        c.spin_until(lambda: c.latest == k + DT_NS, 5, "step after huge torque")
        assert c.states[k + DT_NS][2][3] == 10.0 and c.states[k + DT_NS][2][4] == -10.0
        c.spin_until(lambda: c.status.torque_clamps >= clamps + 2 and c.status.state == "ok", 5, "clamps counted")

        # --- controller stops: command timeout, damped free run at real time, then recovery
        c.run_steps(5, _hold_policy(model))
        stopped_at = c.latest
        c.spin_until(lambda: c.status.state == "damping" and "timeout" in c.status.fault, 5, "command timeout")
        c.spin_until(lambda: c.latest > stopped_at + 20 * DT_NS, 5, "free-running in damping")
        pairs = [(a, b) for a, b in zip(c.order[:-1], c.order[1:]) if a > stopped_at and b == a + DT_NS]
        assert pairs, "consecutive free-run states seen"
        for a, b in pairs[-5:]:
            np.testing.assert_allclose(c.states[b][2][3:], -kd_safe * c.states[a][1][3:], atol=1e-12)
        # answer every state (also re-published ones) until strict lockstep has resumed: answers to
        # free-run states end the free run, the answer to the state after it resumes lockstep
        c.policy = _hold_policy(model)
        c.spin_until(lambda: c.status.state == "ok", 5, "recovered")
        c.policy = None
        assert bridge.proc.poll() is None
    finally:
        c.close()
    assert bridge.stop() == 0
    out = bridge.log_path.read_text()
    assert "hw_bridge stopped" in out and "Traceback" not in out


@pytest.mark.ros
def test_node_udp_driver_end_to_end_and_driver_loss(ros, ros_process, model, tmp_path, request):
    # not under `timeout` (SIGKILL must hit the simulator itself); it exits by itself after 90 s
    log = open(tmp_path / "driver_sim.log", "wb")
    key = str(write_key(tmp_path / "link.key"))
    sim = subprocess.Popen([sys.executable, "-m", "hw_bridge.driver_sim", "--key-file", key, "--port", "0",
                            "--seconds", "90"], stdout=log, stderr=subprocess.STDOUT, cwd=str(ROOT))
    request.addfinalizer(lambda: (sim.poll() is None and sim.kill(), sim.wait(10), log.close()))
    deadline = time.monotonic() + 30
    while "driver_sim ready" not in (tmp_path / "driver_sim.log").read_text():
        assert sim.poll() is None and time.monotonic() < deadline, (tmp_path / "driver_sim.log").read_text()
        time.sleep(0.05)
    port = int(re.search(r"port=(\d+)", (tmp_path / "driver_sim.log").read_text()).group(1))
    bridge = ros_process(_bridge_cmd("driver:=udp", f"udp_port:={port}", f"udp_key_file:={key}",
                                     "driver_timeout_s:=0.1", "command_timeout_s:=0.4"), name="hw_bridge_udp",
                         seconds=90)
    bridge.wait_for_output("hw_bridge ready", timeout=30)
    c = BridgeClient(ros)
    try:
        c.spin_until(lambda: c.latest is not None and c.status is not None, 15, "first state")
        assert c.status.driver == "udp" and c.status.lockstep
        t0 = c.latest
        c.run_steps(300, _hold_policy(model))
        c.spin(0.05)
        assert c.latest == t0 + 300 * DT_NS and c.clock == c.latest
        qt_expected, _ = model.com_to_torso_state(model.posture_state("crouch"), np.zeros(7))
        assert np.abs(c.states[c.latest][0] - qt_expected).max() < 2e-3, "the crouch holds over udp"
        c.spin_until(lambda: c.status.state == "ok", 5, "ok")
        # kill the driver mid-run
        c.policy = _hold_policy(model)
        sim.send_signal(signal.SIGKILL)
        sim.wait(10)
        c.spin_until(lambda: c.status.state == "fault", 10, "fault after driver loss")
        assert "driver lost" in c.status.fault
        c.policy = None
        c.spin(0.3)
        assert bridge.proc.poll() is None, "the bridge keeps running"
        c.spin_until(lambda: c.status.state == "fault", 5, "fault is latched and reported")
        r = c.call("reset", posture="crouch")
        assert not r.success, "no reset of a lost driver"
    finally:
        c.close()
    assert bridge.stop() == 0
    assert "Traceback" not in bridge.log_path.read_text()


@pytest.mark.ros
@pytest.mark.parametrize("param, message", [("mode:=bogus", "not one of"), ("kd_safe:=5.0", "out of range"),
                                            ("driver:=udp", "no answer from the driver"),
                                            ("driver:=udp key:none", "no key file"),
                                            ("driver:=udp key:0644", "has mode 0644")])
def test_node_rejects_bad_parameters_with_a_clear_error(ros_process, tmp_path, param, message):
    extra = []
    if param.startswith("driver"):
        param, _, key_case = param.partition(" ")
        extra = ["udp_port:=9", "udp_connect_timeout_s:=0.3"]
        if key_case != "key:none":
            key = write_key(tmp_path / "link.key")
            if key_case == "key:0644":
                key.chmod(0o644)
            extra.append(f"udp_key_file:={key}")
    p = ros_process(_bridge_cmd(param, *extra), name="hw_bridge_bad", seconds=60)
    assert p.proc.wait(60) == 2
    assert message in p.output() and "Traceback" not in p.output()
    if "mode" in message:
        assert str(tmp_path / "link.key") in p.output(), "the message names the key file"


@pytest.mark.ros
# on a loaded machine the node's exit after SIGINT has been seen to be reported as killed by it (a
# ROS shutdown edge, not the bridge's logic): one rerun
@pytest.mark.flaky(reruns=1)
def test_node_realtime_mode(ros, ros_process, model):
    bridge = ros_process(_bridge_cmd("mode:=realtime", "command_timeout_s:=0.1"), name="hw_bridge_rt", seconds=60)
    bridge.wait_for_output("hw_bridge ready", timeout=30)
    c = BridgeClient(ros)
    try:
        c.spin_until(lambda: c.status is not None and c.latest is not None, 15, "first state")
        assert not c.status.lockstep and c.status.state == "damping"
        a = c.latest
        c.spin(0.3)
        assert c.latest > a, "real time: the simulation runs without commands (damped)"
        pol = _hold_policy(model)
        c.policy = lambda stamp, p, v, e: pol(stamp, p, v, e) if stamp % (10 * DT_NS) == 0 else None
        c.spin_until(lambda: c.status.state == "ok", 10, "ok with commands")
        c.policy = None
        c.spin_until(lambda: c.status.state == "damping" and "timeout" in c.status.fault, 10, "timeout")
    finally:
        c.close()
    assert bridge.stop() == 0
