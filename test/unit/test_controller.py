"""controller_node, ROS-free: the control law with real physics, the safety checks, the schedule,
the loop statistics (the CDR codecs: test_cdr.py). No timing asserts (the benchmark measures time).

Physics runs through the shared lockstep simulation (bezier_leap.sim.lockstep.LockstepSim: MuJoCo
and the bridge's command guard: validation, clamps, joint-limit guard).
"""
from __future__ import annotations

import math
import re
import threading
import time

import numpy as np
import pytest

from bezier_leap.model import default_model
from bezier_leap.plan import Grf, Phase, Plan, Report
from helpers import handmade_plans as handmade
from bezier_leap.command import MODE_DAMPING, MODE_TORQUE, TARGET_ADVANCE_MAX_S
from controller_node.gains import gains_from_dict, load_config, load_gains
from bezier_leap.kinematics import (RobotGeometry, centroidal_state, com_state, foot_positions, leg_point,
                                   leg_weight_torques)
from controller_node.tracking_law import TrackingLaw
from bezier_leap.sim.command_guard import command_torque
from bezier_leap.sim.lockstep import LockstepSim
from bezier_leap.sim.mujoco_driver import MujocoDriver
from controller_node.closed_loop import run_closed_loop, tracking_summary
from controller_node.plan_checks import PlanLimits, check_plan
from controller_node.schedule import PhaseSchedule, build_tracks
from controller_node.executor import ARMED, DAMPING, HOLD, IDLE, RUNNING, PlanExecutor

MODEL = default_model()
ROBOT = RobotGeometry(MODEL.params)


def _sim():
    return LockstepSim(posture=None, ground_truth=True)


def _torso_state(q_com, dq_com=None):
    qt, dqt = MODEL.com_to_torso_state(np.asarray(q_com, float), np.zeros(7) if dq_com is None else dq_com)
    return list(qt), list(dqt)


def _gains(**law):
    g = load_gains()
    for k, v in law.items():
        setattr(g, k, v)
    return g


# ----------------------------------------------------------------------------------------------
# configuration


def test_config_has_table5_gains_and_is_a_ros_params_file():
    cfg = load_config()
    g = gains_from_dict(cfg)
    assert (g.phase["double_stance"]["front"].kp, g.phase["double_stance"]["hind"].kd) == (100.0, 0.5)
    assert (g.phase["hind_stance"]["front"].kp, g.phase["hind_stance"]["front"].kd) == (500.0, 4.0)
    assert (g.phase["hind_stance"]["hind"].kp, g.phase["hind_stance"]["hind"].kd) == (100.0, 0.5)
    assert (g.phase["aerial"]["front"].kp, g.phase["aerial"]["hind"].kd) == (500.0, 4.0)
    # front stance mirrors hind stance
    fs, hs = g.phase["front_stance"], g.phase["hind_stance"]
    assert (fs["front"], fs["hind"]) == (hs["hind"], hs["front"])
    assert g.stance_cap == pytest.approx(0.15)
    with pytest.raises(ValueError, match="gains.aerial"):
        gains_from_dict({"gains": {k: v for k, v in cfg["gains"].items() if k != "aerial"}})


def test_task_law_replaces_the_law_options_for_that_tasks_plans_only():
    g = load_gains()
    jump = g.for_task("jump")
    assert (jump.stance_cap, jump.mom_kp, jump.mom_kd) == (0.35, 200.0, 40.0)
    assert jump.landing_cap == g.landing_cap and jump.phase == g.phase
    assert g.for_task("standup") is g and g.stance_cap == 0.15
    leap = g.for_task("leap")                       # the paper's cap, and no re-plans
    assert leap.stance_cap == 0.15 and g.feedback_replan and not leap.feedback_replan
    assert g.for_task("leap_land").stance_cap == 0.35
    # the executor builds a jump plan's law with them
    plan = handmade.standup_plan()
    plan.task = "jump"
    sup = PlanExecutor(g, state_timeout_s=1e9)
    ok, msg = sup.set_plan(plan)
    assert ok, msg
    assert sup.law.gains.stance_cap == 0.35
    # ROS parameters: the rows and back
    from controller_node.params import gain_params, gains_from_parameters
    rows = {r.name: r for r in gain_params(g)}
    assert rows["task_law.jump.stance_cap"].default == 0.35 and rows["task_law.jump.stance_cap"].hi == 1.0
    values = {name: r.default for name, r in rows.items()}
    values["task_law.jump.mom_kp"] = 150.0
    assert gains_from_dict(gains_from_parameters(values)).for_task("jump").mom_kp == 150.0


@pytest.mark.parametrize("task_law, field", [
    ({"jump": {"stance_kap": 0.3}}, "task_law.jump.stance_kap"),
    ({"jump": {"stance_cap": 1.5}}, "task_law.jump.stance_cap"),
    ({"jump": {"mom_kp": "stiff"}}, "task_law.jump.mom_kp"),
    ({"jump": {"touchdown": "clock"}}, "task_law.jump.touchdown"),
    ({"jump": 0.35}, "task_law.jump"),
    (["jump"], "task_law"),
])
def test_bad_task_law_is_refused_naming_the_field(task_law, field):
    cfg = load_config()
    with pytest.raises(ValueError, match=re.escape(field)):
        gains_from_dict({**cfg, "task_law": task_law})


def test_a_law_option_outside_its_range_is_refused_as_its_parameter_would_be():
    cfg = load_config()
    with pytest.raises(ValueError, match=re.escape("law.stance_cap: 1.5 outside [0.0, 1.0]")):
        gains_from_dict({**cfg, "law": {**cfg["law"], "stance_cap": 1.5}})


# ----------------------------------------------------------------------------------------------
# the law, point checks


def test_float_kinematics_match_the_model():
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, dq = rng.normal(size=7) * 0.5, rng.normal(size=7)
        qt, dqt = _torso_state(q, dq)
        x, z, vx, vz, k = centroidal_state(qt, dqt, ROBOT)
        h = MODEL.centroidal_momentum_np(q, dq)
        assert np.allclose([x, z, vx, vz], [q[0], q[1], dq[0], dq[1]], atol=1e-12)
        assert k == pytest.approx(h[0], abs=1e-12)
        assert np.allclose(com_state(qt, dqt, ROBOT), [q[0], q[1], dq[0], dq[1]], atol=1e-12)
        ff, fh = foot_positions(qt, ROBOT)
        assert np.allclose(ff, MODEL.foot_position_np(q, "front"), atol=1e-12)
        assert np.allclose(fh, MODEL.foot_position_np(q, "hind"), atol=1e-12)


def test_stance_torques_equal_minus_JT_F():
    """The plain law (no leg compensation, no stance impedance) is exactly τ = −J_legᵀ F_des, with
    J_leg checked by finite differences of the model's foot position in torso coordinates."""
    plan = handmade.standup_plan()
    law = TrackingLaw(plan, _gains(leg_compensation="none", stance_cap=0.0))
    ph = plan.phases[0]
    for t in (0.0, 0.2, 0.45):
        i = int(np.argmin(np.abs(ph.node_t - t)))
        qt, dqt = _torso_state(ph.node_q[i], ph.node_dq[i])
        cmd = law.tick(t, qt, dqt)
        assert cmd.mode == MODE_TORQUE
        for leg, (a, b) in (("front", (3, 4)), ("hind", (5, 6))):
            F = np.array(plan.grf_at(t, leg))
            # J_leg = d(foot - hip)/d(q_hip, q_knee) by central differences on the CasADi model
            J = np.zeros((2, 2))
            for c, j in enumerate((a, b)):
                e = np.zeros(7)
                e[j] = 1e-6
                pp = MODEL.foot_position_np(MODEL.torso_to_com_state(np.array(qt) + e)[0], leg)
                pm = MODEL.foot_position_np(MODEL.torso_to_com_state(np.array(qt) - e)[0], leg)
                J[:, c] = (pp - pm) / 2e-6
            k = 0 if leg == "front" else 2
            assert np.allclose(cmd.effort[k:k + 2], -J.T @ F, atol=1e-6)
            _, _, Jl = leg_point(qt[2], qt[a], qt[b], ROBOT.l1, ROBOT.l2)
            tau = (-(Jl[0][0] * F[0] + Jl[1][0] * F[1]), -(Jl[0][1] * F[0] + Jl[1][1] * F[1]))
            assert np.allclose(cmd.effort[k:k + 2], tau, atol=1e-12)


def test_a_stance_foot_in_the_air_holds_the_planned_leg_instead_of_pushing():
    """The contact estimate puts the front foot (knee bent, 4 cm up) in the air: the front leg gets
    the aerial impedance toward the planned foot − hip vector; the hind leg, the one still down,
    pushes both legs' planned forces."""
    plan = handmade.standup_plan()
    g = _gains(leg_compensation="none", stance_cap=0.0)
    ph = plan.phases[0]
    t = 0.2
    i = int(np.argmin(np.abs(ph.node_t - t)))
    qt, dqt = _torso_state(ph.node_q[i], ph.node_dq[i])
    law = TrackingLaw(plan, g)
    law.tick(0.0, qt, dqt)      # the estimate starts with both feet down
    lifted = list(qt)
    lifted[4] -= 0.35           # front knee bent: the foot leaves the ground
    x, z, J = leg_point(lifted[2], lifted[3], lifted[4], ROBOT.l1, ROBOT.l2)
    x0, z0, _ = leg_point(qt[2], qt[3], qt[4], ROBOT.l1, ROBOT.l2)
    assert z - z0 > 0.035
    tau = np.array(law.tick(t, lifted, dqt).effort)
    assert law.contacts.contact == [False, True]
    kp, kd = g.leg("aerial", "front").kp, g.leg("aerial", "front").kd
    xd, zd, vxd, vzd = law.tracks[0].stance_targets["front"].at(t)
    vx, vz = np.array(J) @ np.array([dqt[2] + dqt[3], dqt[4]])
    F = np.array([kp * (xd - x) + kd * (vxd - vx), kp * (zd - z) + kd * (vzd - vz)])
    assert np.allclose(tau[0:2], np.array(J).T @ F, atol=1e-9)
    assert F[1] < 0.0                               # toward the ground
    F_hind, F_front = np.array(plan.grf_at(t, "hind")), np.array(plan.grf_at(t, "front"))
    _, _, Jh = leg_point(qt[2], qt[5], qt[6], ROBOT.l1, ROBOT.l2)
    assert np.allclose(tau[2:4], -np.array(Jh).T @ (F_hind + F_front), atol=1e-9)
    # switched off: the planned forces, feet down or not
    off = TrackingLaw(plan, _gains(leg_compensation="none", stance_cap=0.0, stance_reach=False))
    off.tick(0.0, qt, dqt)
    tau_off = np.array(off.tick(t, lifted, dqt).effort)
    assert np.allclose(tau_off[0:2], -np.array(J).T @ F_front, atol=1e-9)
    assert np.allclose(tau_off[2:4], -np.array(Jh).T @ F_hind, atol=1e-9)


@pytest.mark.parametrize("target", ["leg", "com", "momentum"])
def test_stance_impedance_is_capped_at_15_percent_of_the_grf(target):
    plan = handmade.standup_plan()
    # the pose errors lift feet off the ground: the stance reach would take those legs over
    g = _gains(leg_compensation="none", stance_target=target, stance_reach=False)
    law = TrackingLaw(plan, g)
    law_ff = TrackingLaw(plan, _gains(leg_compensation="none", stance_cap=0.0, stance_reach=False))
    ph = plan.phases[0]
    rng = np.random.default_rng(0)
    for _ in range(20):
        t = float(rng.uniform(0, ph.duration))
        i = int(np.argmin(np.abs(ph.node_t - t)))
        q = ph.node_q[i] + np.r_[rng.normal(size=2) * 0.03, rng.normal(size=5) * 0.2]   # a large pose error
        qt, dqt = _torso_state(q, rng.normal(size=7))
        tau = np.array(law.tick(t, qt, dqt).effort)
        tau0 = np.array(law_ff.tick(t, qt, dqt).effort)
        for leg, (k, a, b) in (("front", (0, 3, 4)), ("hind", (2, 5, 6))):
            _, _, J = _leg_jacobian(qt, a, b)
            f_imp = np.linalg.solve(np.array(J).T, tau[k:k + 2] - tau0[k:k + 2])   # τ_imp = Jᵀ F_imp
            F = np.array(plan.grf_at(t, leg))
            assert np.linalg.norm(f_imp) <= 0.15 * np.linalg.norm(F) * (1 + 1e-9) + 1e-9


def _leg_jacobian(qt, a, b):

    return leg_point(qt[2], qt[a], qt[b], ROBOT.l1, ROBOT.l2)


def _aerial_plan(T=0.3):
    """A ballistic phase from a crouch at height, the legs swinging along given curves."""
    q0 = MODEL.posture_state("crouch")
    q0[1] += 0.2
    sw = {"q_F1": np.linspace(q0[3], q0[3] + 0.5, 6), "q_F2": np.linspace(q0[4], q0[4] + 0.4, 6),
          "q_H1": np.linspace(q0[5], q0[5] - 0.3, 6), "q_H2": np.full(6, q0[6])}
    ph = Phase(type="aerial", t_start=0.0, duration=T, swing=sw,
               node_t=np.array([0.0, T]), node_q=np.tile(q0, (2, 1)), node_dq=np.zeros((2, 7)))
    return Plan(task="aerial_test", initial_q=q0, initial_dq=np.zeros(7), phases=[ph],
                report=Report(status="handmade", success=True)).validate()


@pytest.mark.parametrize("frame", ["torso", "world"])
def test_swing_impedance_pulls_a_displaced_foot_toward_the_bezier_target(frame):
    plan = _aerial_plan()
    g = _gains(leg_compensation="none", swing_frame=frame)
    law = TrackingLaw(plan, g)
    t = 0.1
    ph = plan.phases[0]
    qd = plan.initial_q.copy()
    for j, name in ((3, "q_F1"), (4, "q_F2"), (5, "q_H1"), (6, "q_H2")):
        from bezier_leap import bezier

        qd[j] = float(bezier.evaluate(ph.swing[name], t, ph.duration))
    q = qd.copy()
    q[3] += 0.15      # front leg displaced
    q[6] -= 0.2       # hind knee displaced
    qt, dqt = _torso_state(q)
    qdt, _ = _torso_state(qd)
    tau = np.array(law.tick(t, qt, dqt).effort)
    for k, a, b, kp in ((0, 3, 4, 500.0), (2, 5, 6, 500.0)):
        x, z, J = _leg_jacobian(qt, a, b)
        xd, zd, _ = _leg_jacobian(qdt, a, b)
        F = np.linalg.solve(np.array(J).T, tau[k:k + 2])       # τ = Jᵀ F
        err = np.array([xd - x, zd - z])
        assert F @ err > 0                                     # pulls toward the target
        if frame == "torso":   # at rest the force is the spring alone: Kp (p_d − p) (+ Kd·v_d)
            dvz = F - kp * err
            assert np.linalg.norm(dvz) < 0.5 * np.linalg.norm(kp * err) + 4.0 * 0.5


@pytest.mark.parametrize("frame", ["torso", "com"])
def test_command_gains_are_the_swing_impedance_linearized_about_the_state_it_answers(frame):
    """``law.command_gains``: the same effort, plus per joint the diagonal of ``Kp JᵀJ`` and
    ``Kd JᵀJ`` with the measured state as targets. The bridge's law then gives exactly the effort
    on that state, and on a later state the Cartesian law's change to first order (hip and
    knee: the diagonal, the coupling left out)."""
    plan = _aerial_plan()
    off = _gains(leg_compensation="none", swing_frame=frame, command_gains=False)
    on = _gains(leg_compensation="none", swing_frame=frame, command_gains=True)
    t = 0.1
    q = plan.initial_q.copy()
    q[3] += 0.05
    qt, dqt = _torso_state(q)
    dqt[3] = 0.4
    c_on, c_off = TrackingLaw(plan, on).tick(t, qt, dqt), TrackingLaw(plan, off).tick(t, qt, dqt)
    assert list(c_on.effort) == list(c_off.effort) and max(map(abs, c_off.kp + c_off.kd)) == 0.0
    assert list(c_on.position) == qt[3:7] and list(c_on.velocity) == dqt[3:7]
    for k, a, b in ((0, 3, 4), (2, 5, 6)):
        x, z, _ = _leg_jacobian(qt, a, b)
        assert c_on.kp[k] == pytest.approx(500.0 * (x * x + z * z), rel=1e-12)
        assert c_on.kp[k + 1] == pytest.approx(500.0 * ROBOT.l2 ** 2, rel=1e-12)
        assert c_on.kd[k] == pytest.approx(4.0 * (x * x + z * z), rel=1e-12)
        assert c_on.kd[k + 1] == pytest.approx(4.0 * ROBOT.l2 ** 2, rel=1e-12)
    j4, dj4 = qt[3:7], dqt[3:7]
    assert command_torque(c_on, j4, dj4) == list(c_on.effort)
    for j in range(4):   # one joint moved, or turning faster: the bridge's change vs the law's
        for dq_only in (False, True):
            q2, dq2 = list(qt), list(dqt)
            if dq_only:
                dq2[3 + j] += 0.2
            else:
                q2[3 + j] += 0.002
            exact = np.subtract(TrackingLaw(plan, off).tick(t, q2, dq2).effort, c_off.effort)[j]
            bridge = (np.asarray(command_torque(c_on, q2[3:7], dq2[3:7])) - c_on.effort)[j]
            assert abs(bridge - exact) < 0.2 * abs(exact), (j, dq_only, bridge, exact)


def test_the_command_position_target_advances_at_its_velocity_target_for_a_bounded_time():
    """A command evaluated on a later state (latency, a late datagram): its position target has
    moved on at its velocity target since the state it answers, so a leg that keeps turning as
    it did gets the command's effort, not a pull back to where it was — for at most
    ``TARGET_ADVANCE_MAX_S``; later the target holds and the stiffness pulls against the motion,
    the joint damping acting throughout."""
    plan = _aerial_plan()
    on = _gains(leg_compensation="none", swing_frame="torso", command_gains=True)
    qt, dqt = _torso_state(plan.initial_q.copy())
    dqt[3:7] = [3.0, -2.0, 1.5, 4.0]
    cmd = TrackingLaw(plan, on).tick(0.1, qt, dqt)
    cmd.stamp_ns = stamp = 2_000_000_000
    j4, dj4 = np.asarray(qt[3:7]), np.asarray(dqt[3:7])
    eff, kp = np.asarray(cmd.effort), np.asarray(cmd.kp)
    assert min(kp) > 0.0
    for age in (0.25e-3, 1e-3, TARGET_ADVANCE_MAX_S):    # the joints moved on at the same rates
        ns = stamp + int(round(age * 1e9))
        tau = np.asarray(command_torque(cmd, (j4 + dj4 * age).tolist(), dj4.tolist(), ns))
        np.testing.assert_allclose(tau, eff, rtol=0, atol=1e-9 * max(kp))
        held = np.asarray(command_torque(cmd, (j4 + dj4 * age).tolist(), dj4.tolist()))   # no stamp
        np.testing.assert_allclose(held - eff, -kp * dj4 * age, rtol=1e-9)
    age = 3 * TARGET_ADVANCE_MAX_S                          # past the bound: the target holds
    tau = np.asarray(command_torque(cmd, (j4 + dj4 * age).tolist(), dj4.tolist(), stamp + int(age * 1e9)))
    np.testing.assert_allclose(tau - eff, -kp * dj4 * (age - TARGET_ADVANCE_MAX_S), rtol=1e-9)
    # a joint that stopped: pulled toward the advanced target, and damped toward the rate
    tau = np.asarray(command_torque(cmd, j4.tolist(), [0.0] * 4, stamp + 1_000_000))
    np.testing.assert_allclose(tau - eff, kp * dj4 * 1e-3 + np.asarray(cmd.kd) * dj4, rtol=1e-9)
    assert command_torque(cmd, j4.tolist(), dj4.tolist(), stamp) == list(cmd.effort)   # its own state
    assert command_torque(cmd, j4.tolist(), dj4.tolist(), stamp - 1_000_000) == list(cmd.effort)


def test_swing_impedance_moves_the_foot_to_the_target_in_simulation():
    """Contact-free MuJoCo, the robot in free fall: the displaced swing feet converge to the
    Bézier targets (torso frame: the target is the joint trajectory)."""
    plan = _aerial_plan(0.4)
    g = _gains(leg_compensation="none", swing_frame="torso")
    sim = LockstepSim(posture=None, driver=MujocoDriver(posture=None, contact="none"))
    q0 = plan.initial_q.copy()
    q0[3] += 0.25
    q0[5] -= 0.25
    sim.reset(q=q0)
    sup = PlanExecutor(g, state_timeout_s=1e9)
    assert sup.set_plan(plan)[0]
    sup.start()
    errs = []
    from bezier_leap import bezier

    ph = plan.phases[0]
    for k in range(int(0.3 / sim.dt)):
        st = sim.state()
        q, dq = st.q_t.tolist(), st.dq_t.tolist()
        sup.update(st.t, q, dq)
        if k % 100 == 0:
            t = st.t
            qd = [float(bezier.evaluate(ph.swing[n], min(t, ph.duration), ph.duration))
                  for n in ("q_F1", "q_F2", "q_H1", "q_H2")]
            ef = np.hypot(*np.subtract(_leg_jacobian(q, 3, 4)[:2], _leg_jacobian([0, 0, q[2], *qd], 3, 4)[:2]))
            eh = np.hypot(*np.subtract(_leg_jacobian(q, 5, 6)[:2], _leg_jacobian([0, 0, q[2], *qd], 5, 6)[:2]))
            errs.append((ef, eh))
        sim.apply(sup.last_command)
        sim.step()
    errs = np.array(errs)
    assert errs[0, 0] > 0.02 and errs[0, 1] > 0.02
    assert errs[-1, 0] < 0.25 * errs[0, 0] and errs[-1, 1] < 0.25 * errs[0, 1]


def test_same_state_gives_the_same_command():
    plan = handmade.standup_plan()
    law = TrackingLaw(plan, load_gains())
    qt, dqt = _torso_state(plan.phases[0].node_q[5], plan.phases[0].node_dq[5])
    a = law.tick(0.17, qt, dqt)
    b = law.tick(0.17, qt, dqt)
    assert list(a.effort) == list(b.effort) and a.mode == b.mode


# ----------------------------------------------------------------------------------------------
# real physics: holding, standing up, leg compensation


def test_constant_grf_plan_holds_the_crouch_within_2mm():
    plan = handmade.hold_plan(duration=1.5)
    rec, sup = run_closed_loop(plan, load_gains(), sim=_sim(), after_s=0.0)
    a = rec.arrays()
    run = np.isfinite(a["plan_t"])
    dev = np.linalg.norm(a["com"][run] - plan.initial_q[0:2], axis=1)
    assert float(dev.max()) < 0.002
    assert not np.any(a["body_contact"])


def test_plain_law_vs_leg_compensation():
    """The massless-leg law τ = −JᵀF cannot hold even the crouch (the legs are 16 % of the mass,
    and the capped stance impedance cannot make it up); with the legs' own dynamics compensated
    the same plan is held to the micrometre. (Measured: plain ~10 cm drift and a fall.)"""
    plan = handmade.hold_plan(duration=1.0)
    res = {}
    for comp in ("none", "gravity", "inverse_dynamics"):
        rec, _ = run_closed_loop(plan, _gains(leg_compensation=comp, stance_target="leg"), sim=_sim(), after_s=0.0)
        res[comp] = tracking_summary(plan, rec)["com_max_stance_m"]
    assert res["none"] > 0.01
    assert res["gravity"] < 0.002 and res["inverse_dynamics"] < 0.002


def test_handmade_standup_tracks_the_closed_form_com():
    plan = handmade.standup_plan()
    rec, sup = run_closed_loop(plan, load_gains(), sim=_sim(), after_s=0.5)
    s = tracking_summary(plan, rec)
    assert s["com_rms_stance_m"] < 0.005
    assert not s["body_contact"]
    # the hold after the plan keeps the final height
    assert s["com_final_m"][1] == pytest.approx(0.18, abs=0.01)
    assert sup.mode == HOLD


def _translated_run(plan, dx, dz, gains, n_arm=400, n=800, dt_ns=250_000):
    """The commands of a PlanExecutor fed the plan's initial state (with seeded noise) translated
    by (dx, dz) [m], the start scheduled ``n_arm`` steps after the first."""
    sup = PlanExecutor(gains, state_timeout_s=1e9)
    assert sup.set_plan(plan)[0]
    qt, dqt = _torso_state(plan.initial_q)
    assert sup.start(at_ns=n_arm * dt_ns)[0]
    rng = np.random.default_rng(7)
    taus = []
    for k in range(n):
        q = [v + 1e-3 * rng.standard_normal() for v in qt]
        q[0] += dx
        q[1] += dz
        taus.append(sup.update(k * dt_ns * 1e-9, q, dqt, 0.0, k * dt_ns).tau)
    return sup, np.array(taus)


def test_the_plan_runs_in_the_frame_of_the_measured_stance_feet():
    """A robot standing 4 cm ahead of and 1.2 cm above the plan's origin (a raised floor) runs the
    plan as if it stood at the origin: the plan is translated by the mean offset of its stance
    feet over the armed hold, so the commands agree; without the anchor they pull the CoM back."""
    plan = handmade.standup_plan()
    sup0, ref = _translated_run(plan, 0.0, 0.0, load_gains())
    sup, moved = _translated_run(plan, 0.04, 0.012, load_gains())
    assert sup0.anchor[0] == pytest.approx(0.0, abs=1e-4) and sup0.anchor[1] == pytest.approx(0.0, abs=1e-4)
    assert sup.anchor[0] - sup0.anchor[0] == pytest.approx(0.04, abs=1e-12)
    assert sup.anchor[1] - sup0.anchor[1] == pytest.approx(0.012, abs=1e-12)
    assert np.abs(moved - ref).max() < 1e-9
    assert any("plan frame" in e for _, e in sup.events)
    _, fixed = _translated_run(plan, 0.04, 0.012, _gains(plan_frame="absolute"))
    assert np.abs(fixed[400:] - ref[400:]).max() > 0.05      # [N m]: the absolute targets pull


def test_a_standup_on_a_raised_floor_reaches_its_height_above_that_floor():
    """On a floor 1.5 cm above the plan's, the stand-up ends with the CoM at the planned height
    above the floor; executing the plan's absolute heights would leave it 1.5 cm short."""
    from bezier_leap.sim.perturbation import Perturbation

    plan = handmade.standup_plan()
    z_goal = plan.phases[-1].node_q[-1, 1]
    for frame, lo, hi in (("start", -0.004, 0.004), ("absolute", -0.03, -0.008)):
        sim = LockstepSim(posture=None, ground_truth=True, perturbation=Perturbation(ground_height_m=0.015))
        rec, sup = run_closed_loop(plan, _gains(plan_frame=frame), sim=sim, after_s=0.5)
        z_end = tracking_summary(plan, rec)["com_final_m"][1]
        assert lo < z_end - 0.015 - z_goal < hi, (frame, z_end)
        assert sup.mode == HOLD


@pytest.mark.parametrize("world,ratio", [("mass", 1.1), ("torque", 1.0 / 0.9), ("mass", 0.9)])
def test_the_armed_hold_weighs_the_robot_and_the_run_carries_that_weight(world, ratio):
    """A robot 10 % heavier or lighter than its model, or with motors 10 % weaker than their
    nominal constant, is weighed during the armed hold from the stance legs' torques (the driver
    reports the torque it commands): the torque scale is the true ratio within 2 %, and the
    stand-up ends within 1.5 mm of its planned height; uncalibrated it sags or overshoots by
    8–9 mm. The model's robot weighs 1 within 0.1 %."""
    from bezier_leap.sim.perturbation import Perturbation

    plan = handmade.standup_plan()
    z_goal = plan.phases[-1].node_q[-1, 1]
    pert = (Perturbation(link_mass_scale=[ratio] * 5) if world == "mass"
            else Perturbation(torque_scale=[1.0 / ratio] * 4))
    errors = {}
    for calibrated in (True, False):
        gains = _gains(weight_calibration=calibrated)
        sup = PlanExecutor(gains, state_timeout_s=1e9)
        sim = LockstepSim(posture=None, ground_truth=True, perturbation=pert)
        rec, sup = run_closed_loop(plan, gains, sim=sim, after_s=0.5, settle_s=0.1, executor=sup)
        errors[calibrated] = tracking_summary(plan, rec)["com_final_m"][1] - z_goal
        if calibrated:
            assert sup.torque_scale == pytest.approx(ratio, rel=0.02)
            assert any("weight calibration" in e for _, e in sup.events)
        else:
            assert sup.torque_scale == 1.0
    assert abs(errors[True]) < 0.0015, errors
    assert abs(errors[False]) > 0.006 and np.sign(errors[False]) == -np.sign(ratio - 1.0), errors
    gains = _gains(weight_calibration=True)
    sup = PlanExecutor(gains, state_timeout_s=1e9)
    run_closed_loop(plan, gains, sim=_sim(), after_s=0.1, settle_s=0.1, executor=sup)
    assert sup.torque_scale == pytest.approx(1.0, abs=1e-3)


def test_the_weight_scales_every_torque_of_the_run_and_not_the_hold():
    """The weight calibration scales the running plan's effort, bridge-side gains and reported
    torque, not the armed hold's (where it is measured); a measurement outside the bounds is
    clamped."""
    from controller_node.executor import WEIGHT_SCALE_BOUNDS

    plan = handmade.standup_plan()
    qt, dqt = _torso_state(plan.initial_q)
    runs = {}
    for scale in (1.0, 1.2, 3.0):
        sup = PlanExecutor(_gains(weight_calibration=True), state_timeout_s=1e9)
        assert sup.set_plan(plan)[0]
        assert sup.start(at_ns=100 * 250_000)[0]
        # the hold's own command, as motors that need `scale` times the model's torque report it
        effort = [scale * v for v in sup.law.armed_tick(qt, dqt).tau]
        taus = [sup.update(k * 250e-6, qt, dqt, 0.0, k * 250_000, effort).tau for k in range(200)]
        runs[scale] = (sup, np.array(taus))
    base, heavy = runs[1.0][0].torque_scale, runs[1.2][0].torque_scale
    assert base == pytest.approx(1.0, abs=0.03) and heavy == pytest.approx(1.2, abs=0.03)
    assert runs[3.0][0].torque_scale == WEIGHT_SCALE_BOUNDS[1]
    np.testing.assert_array_equal(runs[1.2][1][:100], runs[1.0][1][:100])
    np.testing.assert_allclose(runs[1.2][1][100:], heavy / base * runs[1.0][1][100:], rtol=1e-9)


# ----------------------------------------------------------------------------------------------
# plan checks


def _bad_plans():
    good = handmade.standup_plan()
    out = []

    p = Plan.from_dict(good.to_dict())
    p.phases[0].grf["front"].fz[2] = float("nan")
    out.append(("nan GRF", p, "phases[0].grf.front.fz: not finite"))

    p = Plan.from_dict(good.to_dict())
    p.phases[0].t_start = -0.05
    out.append(("negative start", p, "phases[0].t_start"))

    p = Plan.from_dict(good.to_dict())
    p.phases[0].type = "hovering"
    out.append(("unknown phase type", p, "unknown phase type 'hovering'"))

    p = Plan.from_dict(good.to_dict())
    p.phases[0].grf["hind"].fz[:] = 500.0
    out.append(("huge GRF", p, "phases[0].grf.hind: control point"))

    # each phase is at most 10 s (the plan bounds): four of 9 s exceed the 30 s limit
    p = handmade.hold_plan(duration=9.0)
    p.phases = [Phase(**{**vars(p.phases[0]), "t_start": 9.0 * i, "node_t": p.phases[0].node_t + 9.0 * i})
                for i in range(4)]
    out.append(("too long", p, "exceeds max_plan_duration_s"))

    p = _aerial_plan()
    p.phases[0].swing["q_F2"][:] = 1.0   # knee straightened the wrong way
    out.append(("swing outside joint range", p, "phases[0].swing.q_F2"))

    p = Plan.from_dict(good.to_dict())
    p.phases[0].grf["front"].fz[1] = -20.0
    out.append(("pulling ground", p, "the ground cannot pull"))
    return out


@pytest.mark.parametrize("name,plan,reason", _bad_plans(), ids=[b[0] for b in _bad_plans()])
def test_bad_plans_are_rejected_with_a_reason(name, plan, reason):
    sup = PlanExecutor(load_gains())
    ok, msg = sup.set_plan(plan)
    assert not ok
    assert reason in msg
    assert sup.mode == IDLE and sup.law is None
    assert reason in check_plan(plan, PlanLimits())


def test_a_rejected_plan_does_not_replace_the_armed_one():
    sup = PlanExecutor(load_gains())
    good = handmade.hold_plan()
    assert sup.set_plan(good)[0]
    bad = _bad_plans()[0][1]
    assert not sup.set_plan(bad)[0]
    assert sup.mode == ARMED and sup.law.plan is good


def test_background_build_and_queued_start():
    sup = PlanExecutor(load_gains(), state_timeout_s=1e9)
    plan = handmade.standup_plan()
    ok, msg = sup.set_plan(plan, background=True)
    assert ok and "building" in msg
    ok, msg = sup.start()                      # queued while building, or started
    assert ok
    t_end = time.monotonic() + 30
    while sup.building and time.monotonic() < t_end:
        time.sleep(0.01)
    assert sup.mode == RUNNING


class _Answers:
    """Collects ``on_built`` calls and what the executor looked like at each."""

    def __init__(self, sup):
        self.sup = sup
        self.calls = []
        self.event = threading.Event()

    def __call__(self, ok, text):
        law = self.sup.law
        self.calls.append((ok, text, self.sup.mode, law.plan.task if law is not None else None))
        self.event.set()

    def wait(self, timeout=30.0):
        assert self.event.wait(timeout), "on_built was never called"
        return self.calls[0]


def _wait_for_builds(timeout=30.0):
    t_end = time.monotonic() + timeout
    while any(t.name == "plan-build" for t in threading.enumerate()) and time.monotonic() < t_end:
        time.sleep(0.01)


def test_background_build_answers_once_the_law_is_armed():
    """on_built comes after the law is installed: the executor is armed (or running, with start)
    with the new plan when it is called, and it is called once."""
    sup = PlanExecutor(load_gains(), state_timeout_s=1e9)
    answers = [_Answers(sup) for _ in range(3)]
    ok, msg = sup.set_plan(handmade.standup_plan(), background=True, on_built=answers[0])
    assert ok and "(building)" in msg
    ok, text, mode, task = answers[0].wait()
    assert ok and text.startswith("plan accepted: task 'standup'") and mode == ARMED and task == "standup", text
    # with start: the answer says the plan started, and it has
    ok, msg = sup.set_plan(handmade.hold_plan(), start=True, background=True, on_built=answers[1])
    assert ok and "starts when built" in msg
    ok, text, mode, task = answers[1].wait()
    assert ok and "; started plan 'hold'" in text and mode == RUNNING and task == "hold", text
    # a scheduled start (start_at_ns) that has already passed is the answer's failure
    qt, dqt = _torso_state(handmade.hold_plan().initial_q)
    sup.update(5.0, qt, dqt, 0.0, 5_000_000_000)
    assert sup.set_plan(handmade.hold_plan(), start=True, background=True, start_at_ns=4_000_000_000,
                        on_built=answers[2])[0]
    ok, text, mode, _ = answers[2].wait()
    assert not ok and "has passed" in text and mode == ARMED, text
    _wait_for_builds()
    assert [len(a.calls) for a in answers] == [1, 1, 1]


def test_a_control_law_that_cannot_be_built_is_the_answer():
    """A plan the checks accept but whose law cannot be built (here: a law option the schedule
    does not know, which the node's parameter validation would have refused): the answer is the
    build error, nothing is armed, a plan armed before stays."""
    g = _gains(touchdown="never")
    sup = PlanExecutor(g, state_timeout_s=1e9)
    ans = _Answers(sup)
    ok, msg = sup.set_plan(handmade.hold_plan(), start=True, background=True, on_built=ans)
    assert ok and "building" in msg, msg              # the checks passed
    ok, text, mode, task = ans.wait()
    assert not ok and text.startswith("plan rejected: cannot build the control law: ValueError: touchdown"), text
    assert mode == IDLE and task is None and not sup.building and sup.build_error == text
    ok, text = sup.set_plan(handmade.hold_plan())     # the same without a worker thread
    assert not ok and "cannot build the control law" in text and sup.mode == IDLE
    # a plan armed before is kept
    sup = PlanExecutor(load_gains(), state_timeout_s=1e9)
    assert sup.set_plan(handmade.standup_plan())[0]
    sup.gains = g
    ans = _Answers(sup)
    assert sup.set_plan(handmade.hold_plan(), background=True, on_built=ans)[0]
    ok, text, mode, task = ans.wait()
    assert not ok and "cannot build" in text and mode == ARMED and task == "standup"


@pytest.fixture
def held_builds(monkeypatch):
    """Law builds of plans of task 'hold' wait for the returned event (others build at once)."""
    import controller_node.executor as executor_module

    release = threading.Event()

    class HeldLaw(TrackingLaw):
        def __init__(self, plan, *args, **kw):
            if plan.task == "hold":
                assert release.wait(30.0)
            super().__init__(plan, *args, **kw)

    monkeypatch.setattr(executor_module, "TrackingLaw", HeldLaw)
    yield release
    release.set()
    _wait_for_builds()


def test_a_superseded_build_is_answered_at_once_and_only_once(held_builds):
    sup = PlanExecutor(load_gains(), state_timeout_s=1e9)
    first, second = _Answers(sup), _Answers(sup)
    assert sup.set_plan(handmade.hold_plan(), start=True, background=True, on_built=first)[0]
    assert sup.set_plan(handmade.standup_plan(), background=True, on_built=second)[0]
    ok, text, _, _ = first.wait(5.0)                 # answered when the newer plan arrived
    assert not ok and "superseded" in text and "not armed" in text, text
    ok, text, mode, task = second.wait()
    assert ok and mode == ARMED and task == "standup", text
    held_builds.set()
    _wait_for_builds()
    assert len(first.calls) == 1 and len(second.calls) == 1
    assert sup.law.plan.task == "standup" and sup.mode == ARMED, "the older plan's late build changed nothing"


def test_a_build_dropped_by_an_estop_is_answered(held_builds):
    sup = PlanExecutor(load_gains(), state_timeout_s=1e9)
    ans = _Answers(sup)
    assert sup.set_plan(handmade.hold_plan(), start=True, background=True, on_built=ans)[0]
    sup.external_stop("e-stop (/estop)")
    ok, text, mode, task = ans.wait(5.0)
    assert not ok and "dropped" in text and "e-stop (/estop)" in text and "new plan" in text, text
    held_builds.set()
    _wait_for_builds()
    assert len(ans.calls) == 1 and sup.mode == DAMPING and sup.law is None and not sup.building


def _scheduled_run(plan, t_reset_ns, n_arm=400, n=1200, dt_ns=250_000):
    """PlanExecutor fed states on a clock starting at ``t_reset_ns`` with a start scheduled
    ``n_arm`` steps later: (modes, plan times, command torques) per step."""
    sup = PlanExecutor(load_gains(), state_timeout_s=1e9, max_time_gap_s=0.002)
    assert sup.set_plan(plan)[0]
    qt, dqt = _torso_state(plan.initial_q)
    ok, msg = sup.start(at_ns=t_reset_ns + n_arm * dt_ns)
    assert ok and "scheduled" in msg and sup.mode == ARMED, msg
    modes, times, taus = [], [], []
    rng = np.random.default_rng(5)
    for k in range(n):
        ns = t_reset_ns + k * dt_ns
        q = [v + 1e-3 * rng.standard_normal() for v in qt]    # the same state sequence for every clock
        cmd = sup.update(ns * 1e-9, q, dqt, 0.0, ns)
        modes.append(sup.mode)
        times.append(sup.plan_time)
        taus.append(tuple(cmd.tau))
    return sup, modes, times, taus


def test_scheduled_start_begins_at_the_stated_step_with_exact_plan_times():
    """start(at_ns): armed until the first state at or after the stated time, then the plan with
    t = (stamp − start) exactly, whatever the absolute clock: bit-identical commands."""
    plan = handmade.standup_plan()
    runs = [_scheduled_run(plan, t0) for t0 in (0, 123_456_789_250_000, 7_000_250_000)]
    for sup, modes, times, _taus in runs:
        assert modes[399] == ARMED and modes[400] == RUNNING
        assert times[400] == 0.0 and times[401] == 0.00025 and times[800] == 0.1
        assert sup.t0_ns is not None
    for other in runs[1:]:
        assert other[1] == runs[0][1] and other[2] == runs[0][2]
        assert other[3] == runs[0][3]          # bit-identical commands


def test_scheduled_start_that_has_passed_is_refused_and_a_retry_replaces_it():
    plan = handmade.hold_plan()
    sup = PlanExecutor(load_gains(), state_timeout_s=1e9)
    assert sup.set_plan(plan)[0]
    qt, dqt = _torso_state(plan.initial_q)
    sup.update(1.0, qt, dqt, 0.0, 1_000_000_000)
    ok, msg = sup.start(at_ns=1_000_000_000)
    assert not ok and "has passed" in msg and sup.mode == ARMED
    assert sup.start(at_ns=1_100_000_000)[0]
    assert sup.start(at_ns=1_000_500_000)[0]          # a retried / corrected start replaces it
    sup.update(1.00025, qt, dqt, 0.0, 1_000_250_000)
    assert sup.mode == ARMED
    sup.update(1.0005, qt, dqt, 0.0, 1_000_500_000)
    assert sup.mode == RUNNING and sup.plan_time == 0.0
    # a new plan cancels a scheduled start
    assert sup.set_plan(plan)[0] and sup.start(at_ns=2_000_000_000)[0]
    assert sup.set_plan(plan)[0] and sup.start_at_ns is None and sup.mode == ARMED


# ----------------------------------------------------------------------------------------------
# state faults


def test_stale_state_goes_to_damping_and_is_latched():
    sup = PlanExecutor(load_gains(), state_timeout_s=0.05)
    plan = handmade.hold_plan()
    sup.set_plan(plan)
    sup.start()
    qt, dqt = _torso_state(plan.initial_q)
    assert sup.update(0.0, qt, dqt, 0.001).mode == MODE_TORQUE
    cmd = sup.update(0.00025, qt, dqt, 0.2)             # a 200 ms old state
    assert sup.mode == DAMPING and "stale state" in sup.fault
    assert cmd.mode == MODE_DAMPING and max(cmd.kd) > 0
    assert sup.update(0.0005, qt, dqt, 0.0).mode == MODE_DAMPING   # latched
    assert sup.start()[0] and sup.mode == RUNNING                  # a start clears it


def test_watchdog_and_time_jump_go_to_damping():
    sup = PlanExecutor(load_gains(), state_timeout_s=1.0, max_time_gap_s=0.002)
    plan = handmade.hold_plan()
    sup.set_plan(plan, start=True)
    qt, dqt = _torso_state(plan.initial_q)
    sup.update(1.0, qt, dqt)
    sup.update(1.00025, qt, dqt)
    assert sup.mode == RUNNING
    sup.update(1.1, qt, dqt)          # the bridge stepped 100 ms without us
    assert sup.mode == DAMPING and "jumped" in sup.fault
    sup.start()
    sup.update(2.0, qt, dqt)
    sup.watchdog(5.0)
    assert sup.mode == DAMPING and "stale state" in sup.fault


def test_realtime_forward_jump_of_the_time_base_goes_to_damping():
    """Real time (realtime_max_gap_s): a forward step of the time base above the bound while
    armed, running or holding is a fault naming the jump and the parameter, and the plan time
    does not skip; steps within the bound, steps back and any step without a plan are not."""
    plan = handmade.hold_plan(duration=5.0)
    qt, dqt = _torso_state(plan.initial_q)

    def ticks(sup, t, n, dt=0.00025):
        for _ in range(n):
            sup.update(t, qt, dqt, 0.0)
            t += dt
        return t

    sup = PlanExecutor(load_gains(), state_timeout_s=1e9, realtime_max_gap_s=0.05)
    t = ticks(sup, 100.0, 10)
    t = ticks(sup, t + 5.0, 10)                       # idle: nothing to skip
    assert sup.mode == IDLE
    assert sup.set_plan(plan)[0]
    t = ticks(sup, t + 0.04, 10)                      # a late tick within the bound
    t = ticks(sup, t - 0.03, 10)                      # a step back (a state lagging the clock)
    assert sup.mode == ARMED and sup.start()[0]
    t = ticks(sup, t, 400)
    t = ticks(sup, t + 0.045, 400)
    assert sup.mode == RUNNING and not sup.fault
    t_before = sup.plan_time
    t = ticks(sup, t + 0.4, 4)                        # the stamps jump 0.4 s
    assert sup.mode == DAMPING, sup.mode
    assert "jumped forward 400." in sup.fault and "realtime_max_gap_s = 50.0 ms" in sup.fault, sup.fault
    assert sup.plan_time == t_before, "the plan clock did not skip"
    # armed, too: a restart of the plan after the jump would otherwise skip its start time
    assert sup.set_plan(plan)[0] and sup.mode == ARMED
    ticks(sup, t + 0.2, 1)
    assert sup.mode == DAMPING and "jumped forward" in sup.fault
    # lockstep (no realtime_max_gap_s): unchanged
    sup = PlanExecutor(load_gains(), state_timeout_s=1e9)
    assert sup.set_plan(plan)[0]
    ticks(sup, ticks(sup, 0.0, 10) + 0.4, 10)
    assert sup.mode == ARMED


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_state_goes_to_damping(bad):
    sup = PlanExecutor(load_gains())
    plan = handmade.hold_plan()
    sup.set_plan(plan, start=True)
    qt, dqt = _torso_state(plan.initial_q)
    qt[4] = bad
    cmd = sup.update(0.0, qt, dqt)
    assert cmd.mode == MODE_DAMPING and sup.mode == DAMPING and "non-finite" in sup.fault
    assert all(math.isfinite(v) for v in (*cmd.effort, *cmd.kd, *cmd.tau))


def test_idle_controller_damps():
    sup = PlanExecutor(load_gains())
    qt, dqt = _torso_state(MODEL.posture_state("crouch"), np.full(7, 0.5))
    cmd = sup.update(0.0, qt, dqt)
    assert sup.mode == IDLE and cmd.mode == MODE_DAMPING
    assert np.allclose(cmd.tau, -load_gains().damping_kd * 0.5)


# ----------------------------------------------------------------------------------------------
# schedule


def test_schedule_switches_on_time_and_on_detected_touchdown():
    q0 = MODEL.posture_state("crouch")
    phs = []
    t = 0.0
    for typ, T in (("double_stance", 0.2), ("aerial", 0.1), ("front_stance", 0.2)):
        feet = {"double_stance": ("hind", "front"), "aerial": (), "front_stance": ("front",)}[typ]
        sw = {j: np.full(3, q0[i]) for j, i in (("q_F1", 3), ("q_F2", 4), ("q_H1", 5), ("q_H2", 6))
              if not (j.startswith("q_F") and "front" in feet) and not (j.startswith("q_H") and "hind" in feet)}
        phs.append(Phase(type=typ, t_start=t, duration=T, contacts={f: np.zeros(2) for f in feet},
                         grf={f: Grf(np.zeros(3), np.full(3, 5.0)) for f in feet}, swing=sw))
        t += T
    plan = Plan(task="s", initial_q=q0, initial_dq=np.zeros(7), phases=phs).validate()
    tracks = build_tracks(plan, ROBOT.l1, ROBOT.l2, ROBOT.m, ROBOT.g)
    s = PhaseSchedule(tracks, "time")
    assert s.locate(0.1)[0] == 0 and s.locate(0.25)[0] == 1 and s.locate(0.35)[0] == 2
    assert s.locate(0.6)[0] == -1 and s.finished
    # kinematic: an early front touchdown (20 ms before the boundary) starts front stance at once
    s = PhaseSchedule(tracks, "event", early_s=0.03, late_s=0.05)
    assert s.locate(0.25)[0] == 1
    k, tau = s.locate(0.28, contact_front=True)
    assert k == 2 and tau == pytest.approx(0.0) and s.offset == pytest.approx(-0.02)
    assert s.locate(0.28, contact_front=True) == (k, tau)         # idempotent
    # a late touchdown holds the end of the aerial phase until the foot lands (or late_s)
    s = PhaseSchedule(tracks, "event", early_s=0.03, late_s=0.05)
    assert s.locate(0.32)[0] == 1
    assert s.locate(0.33)[0] == 1
    assert s.locate(0.34, contact_front=True)[0] == 2 and s.offset == pytest.approx(0.04)
    s = PhaseSchedule(tracks, "event", early_s=0.03, late_s=0.05)
    assert s.locate(0.36)[0] == 2                                 # no contact: late_s elapsed


def test_planned_com_closed_form_matches_the_planner_self_check():
    planner = pytest.importorskip("planner_node.selfcheck")
    plan = handmade.standup_plan()
    t = np.linspace(0, plan.duration, 7)
    tracks = build_tracks(plan, ROBOT.l1, ROBOT.l2, ROBOT.m, ROBOT.g)    # the controller's CoM target
    ours = []
    for ti in t:
        tr = tracks[plan.phase_index_at(ti)]
        cx, cz = tr.com
        ours.append((cx(ti - tr.t_start), cz(ti - tr.t_start)))
    ours = np.array(ours)
    theirs = planner.closed_form_com(plan, t)
    assert np.allclose(ours, np.asarray(theirs).reshape(ours.shape), atol=1e-9)


def test_leg_dynamics_table_reduces_to_the_gravity_torques_at_rest():
    from controller_node.leg_dynamics import leg_dynamics_tables

    plan = handmade.hold_plan()
    law = TrackingLaw(plan, _gains(leg_compensation="gravity"))
    ts, rows = leg_dynamics_tables(plan, law.tracks)[0]
    q = plan.initial_q
    gf = leg_weight_torques(ROBOT, q[2], q[3], q[4])
    gh = leg_weight_torques(ROBOT, q[2], q[5], q[6])
    assert np.allclose(rows[len(rows) // 2], [*gf, *gh], atol=1e-9)


# ----------------------------------------------------------------------------------------------
# the planner's plans, in closed loop (skipped without the planner)


@pytest.fixture(scope="module")
def planner_plans():
    requests = pytest.importorskip("planner_node.requests")
    solver = pytest.importorskip("planner_node.solver")
    pl = solver.Planner()
    out = {}
    for task in ("standup", "leap"):
        ans = requests.handle_request(pl, task=task)
        assert ans.success, ans.message
        out[task] = ans.plan
    return out


def test_planner_standup_in_closed_loop(planner_plans):
    from bezier_leap.run_summary import summarize_offline

    plan = planner_plans["standup"]
    rec, sup = run_closed_loop(plan, load_gains(), sim=_sim(), after_s=1.0)
    s = summarize_offline(plan, rec)
    assert s["com_rms_stance_m"] < 0.01
    assert not s["fell"], s["fall_reason"]


def test_planner_leap_in_closed_loop(planner_plans):
    from bezier_leap.run_summary import summarize_offline

    plan = planner_plans["leap"]
    rec, sup = run_closed_loop(plan, load_gains(), sim=_sim(), after_s=1.5)
    s = summarize_offline(plan, rec)
    assert s["com_rms_stance_m"] < 0.01
    assert not s["fell"], s["fall_reason"]
    assert abs(s["achieved_distance_m"] / s["planned_distance_m"] - 1.0) < 0.05


# ----------------------------------------------------------------------------------------------
# loop, bench


def test_deadline_loop_records_statistics():
    from controller_node.loop import DeadlineLoop

    n = [0]
    loop = DeadlineLoop(lambda now: n.__setitem__(0, n[0] + 1), rate_hz=1000.0)
    st = loop.run(0.2).snapshot()
    assert n[0] == st["ticks"] > 0
    for key in ("period_p50_us", "period_p99_us", "period_max_us", "tick_p99_us", "rate_hz_mean", "overruns"):
        assert key in st and (math.isfinite(st[key]) or key == "overruns")


def test_bench_controller_reports_the_issue_keys():
    from controller_node.bench import bench_controller

    r = bench_controller(seconds=0.3, plan=handmade.standup_plan(), rt_priority=0)
    for key in ("tick_p50_us", "tick_p99_us", "rate_hz_mean", "rate_hz_target", "period_p99_us",
                "period_max_us", "overruns", "duration_s"):
        assert key in r
    assert r["rate_hz_target"] == 4000.0 and r["duration_s"] > 0
