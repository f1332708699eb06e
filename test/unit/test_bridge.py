"""The simulation layer and hw_bridge: MuJoCo driver physics (stand, contact forces, ground truth,
falls), the command guard, the in-process LockstepSim and the bridge loop without ROS (the bridge
node as a separate process: test/ros/test_bridge_node.py)."""
from __future__ import annotations

import math
import sys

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


def test_where_the_ground_truth_stops_the_kinematics_judge_the_fall():
    """Ground truth that ends before the record (a faulted bridge drops the driver's ground truth,
    the states of a collapsing robot still come): a knee below the ground after it ended is a fall,
    judged by the kinematics; the same states while the ground truth still comes are its call, and
    ground truth every few steps to the end covers the record."""
    from bezier_leap.run_summary import GROUND_TRUTH_COVER_NS, RunRecord, _points, summarize
    from bezier_leap.robot_description import link_ground_contact_z
    from bezier_leap.robot_params import load_robot_params
    from helpers import handmade_plans as handmade

    p = load_robot_params()
    plan = handmade.hold_plan()
    up = np.array([0.0, 0.0, 0.0, -0.35, 1.2, -0.35, 1.2])
    low = min(float(_points(up[None, :], p)[f"{leg}_knee"][0, 1]) for leg in ("front", "hind"))
    up[1] = 0.05 - low                                   # knees 5 cm up
    down = up.copy()
    down[1] = link_ground_contact_z(p) - 0.002 - low     # a knee 2 mm into the ground
    n, cut = 2000, 800                                   # 0.5 s of states; ground truth up to 0.2 s
    ns = np.arange(n, dtype=np.int64) * 250_000
    q = np.where((np.arange(n) < 1600)[:, None], up, down)

    def summary(gt_until):
        g = ns[:gt_until:10]
        rec = RunRecord(js_t=ns * 1e-9, js_ns=ns, js_q=q, js_tau=np.zeros((n, 4)), gt_t=g * 1e-9, gt_ns=g,
                        gt_contact=np.ones((len(g), 2), bool), gt_body=np.zeros(len(g), bool), plan_start_ns=0)
        return summarize(plan, rec, torso_bound_rad=10.0)

    s = summary(cut)
    assert s["fell"] and "after the ground truth ended (plan time 0.198 s)" in s["fall_reason"], s["fall_reason"]
    assert "knee" in s["fall_reason"]
    assert s["contacts_from"] == "ground truth to plan time 0.198 s, then kinematics", s["contacts_from"]
    assert ns[1600] > ns[cut - 10] + GROUND_TRUTH_COVER_NS
    s = summary(n)          # ground truth to the end says no link touched: its call
    assert not s["fell"], s["fall_reason"]
    assert s["contacts_from"] == "ground truth"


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
