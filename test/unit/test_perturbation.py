"""The perturbation spec and the perturbed MuJoCo world (bezier_leap.sim.perturbation), ROS-free:
validation names the bad field; every field changes the physics it claims to (mass, inertia, CoM,
torque, latency, damping, friction, ground, noise, encoders, pushes); the nominal spec is the
model bit for bit; the levels are seeded and within their ranges."""
from __future__ import annotations

import json
import math

import mujoco
import numpy as np
import pytest

from bezier_leap.command import TARGET_ADVANCE_MAX_S, ActuatorCommand
from bezier_leap.sim.lockstep import LockstepSim
from bezier_leap.sim.mujoco_driver import MujocoDriver, static_torques
from bezier_leap.sim.perturbation import (
    JOINTS, LINKS, Perturbation, PerturbationError, level_bounds, load_perturbation, sample_level,
)

DT = 0.00025


def _driver(spec=None, contact="all", posture="crouch"):
    d = MujocoDriver(perturbation=spec, contact=contact, posture=posture)
    d.open()
    return d


# ----------------------------------------------------------------------------------------------
# the spec


@pytest.mark.parametrize("data, field", [
    ({"link_mass": [1] * 5}, "link_mass"),                                   # unknown key
    ({"link_mass_scale": [1.0] * 4}, "link_mass_scale"),                      # wrong length
    ({"link_inertia_scale": [1, 1, 1, 1, float("nan")]}, "link_inertia_scale[4]"),
    ({"link_com_offset_m": [0, 0, 0.2, 0, 0]}, "link_com_offset_m[2]"),       # out of range
    ({"torque_scale": "1.0"}, "torque_scale"),                                # not a list
    ({"torque_scale": [1, 1, 1, float("inf")]}, "torque_scale[3]"),
    ({"joint_damping": [0, 0, -0.1, 0]}, "joint_damping[2]"),
    ({"joint_friction_nm": [0, 0, 0, 5]}, "joint_friction_nm[3]"),
    ({"ground_friction": 0.0}, "ground_friction"),
    ({"ground_friction": True}, "ground_friction"),
    ({"ground_height_m": 0.5}, "ground_height_m"),
    ({"ground_slope_rad": -1.0}, "ground_slope_rad"),
    ({"latency_s": -0.001}, "latency_s"),
    ({"q_noise_rad": float("nan")}, "q_noise_rad"),
    ({"dq_noise_rad_s": 50}, "dq_noise_rad_s"),
    ({"encoder_counts_per_rev": 4}, "encoder_counts_per_rev"),
    ({"encoder_counts_per_rev": 1024.5}, "encoder_counts_per_rev"),
    ({"seed": -1}, "seed"),
    ({"pushes": {"t_s": 0}}, "pushes"),
    ({"pushes": [{"t_s": 0.1, "force_n": [1, 2], "duration_s": 0.01, "link": "head"}]}, "pushes[0].link"),
    ({"pushes": [{"t_s": 0.1, "force_n": [1], "duration_s": 0.01}]}, "pushes[0].force_n"),
    ({"pushes": [{"t_s": 0.1, "force_n": [1, 2], "duration_s": 0.0}]}, "pushes[0].duration_s"),
    ({"pushes": [{"t_s": 0.1, "force_n": [1, 2]}]}, "pushes[0].duration_s"),
    ({"pushes": [{"t_s": 0.1, "force_n": [1, 2], "duration_s": 0.1, "where": 1}]}, "pushes[0].where"),
])
def test_bad_specs_are_refused_naming_the_field(data, field):
    with pytest.raises(PerturbationError) as exc:
        Perturbation.from_dict(data)
    assert str(exc.value).startswith(field + ":"), str(exc.value)


def test_spec_round_trips_through_json_and_every_field_is_optional(tmp_path):
    assert Perturbation.from_dict({}) == Perturbation() and Perturbation().is_nominal()
    spec = sample_level("hard", 7, motion_s=(0.1, 0.6))
    path = tmp_path / "spec.json"
    path.write_text(json.dumps(spec.to_dict()))
    assert load_perturbation(path) == spec
    path.write_text("{not json")
    with pytest.raises(PerturbationError, match="not JSON"):
        load_perturbation(path)
    assert set(spec.to_dict()) == set(Perturbation.__dataclass_fields__)


def test_levels_are_seeded_within_their_ranges_and_scale_to_nominal():
    for level in ("moderate", "hard"):
        b = level_bounds(level)
        for seed in range(20):
            sp = sample_level(level, seed, motion_s=(0.1, 0.6))
            assert sp == sample_level(level, seed, motion_s=(0.1, 0.6))
            assert all(abs(v - 1.0) <= b["mass"] + 1e-12 for v in sp.link_mass_scale)
            assert all(abs(v - 1.0) <= b["inertia"] + 1e-12 for v in sp.link_inertia_scale)
            assert all(abs(v) <= b["com"] + 1e-12 for v in sp.link_com_offset_m)
            assert all(abs(v - 1.0) <= b["torque"] + 1e-12 for v in sp.torque_scale)
            assert all(0.0 <= v <= b["joint_friction"] for v in sp.joint_friction_nm)
            lo, hi = b["ground_friction"]
            assert lo <= sp.ground_friction <= hi
            assert abs(sp.ground_height_m) <= b["height"] and abs(sp.ground_slope_rad) <= b["slope"] + 1e-15
            assert 0.0 <= sp.latency_s <= b["latency"] + 1e-15
            assert sp.latency_s / DT == pytest.approx(round(sp.latency_s / DT), abs=1e-9)
            assert (sp.q_noise_rad, sp.dq_noise_rad_s, sp.encoder_counts_per_rev) == \
                (b["q_noise"], b["dq_noise"], b["counts"])
            assert len(sp.pushes) == (1 if level == "hard" else 0)
            for p in sp.pushes:
                assert math.hypot(*p.impulse_ns) <= 0.3 + 1e-12 and 0.1 <= p.t_s <= 0.6
        assert sample_level(level, 1) != sample_level(level, 2)
        assert sample_level(level, 3, scale=0.0).is_nominal()
    small, big = sample_level("hard", 4, scale=0.25), sample_level("hard", 4)
    assert abs(small.link_mass_scale[0] - 1.0) == pytest.approx(0.25 * abs(big.link_mass_scale[0] - 1.0))
    assert sample_level("nominal", 9).is_nominal()
    with pytest.raises(PerturbationError, match="scale"):
        sample_level("hard", 1, scale=1.5)


# ----------------------------------------------------------------------------------------------
# nominal = no spec, bit for bit


def _run(spec, n=600, seed=0):
    """Stand in the crouch with a joint PD and a random torque sequence: (qpos, qvel) rows."""
    sim = LockstepSim(posture="crouch", driver=_driver(spec, posture=None), ground_truth=True)
    sim.reset(posture="crouch")
    model = sim.driver.model
    tau0 = static_torques(model, model.posture_state("crouch"))
    q0 = sim.state().q_t[3:].copy()
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        st = sim.state()
        tau = tau0 + 20.0 * (q0 - st.q_t[3:]) - 0.3 * st.dq_t[3:] + 0.2 * rng.standard_normal(4)
        sim.apply_torque(tau.tolist())
        st = sim.step()
        out.append(np.concatenate([st.q_t, st.dq_t, st.tau, st.truth.q, st.truth.grf_front]))
    return np.array(out)


def test_a_nominal_spec_is_bit_identical_to_no_spec():
    ref = _run(None)
    written_out = Perturbation.from_dict({"link_mass_scale": [1] * 5, "torque_scale": [1] * 4, "latency_s": 0.0,
                                          "ground_height_m": 0.0, "pushes": [], "seed": 12345})
    for spec in (Perturbation(), written_out):
        assert np.array_equal(_run(spec), ref)
    assert not np.array_equal(_run(Perturbation(torque_scale=(1.0, 1.0, 1.0, 0.99))), ref)


# ----------------------------------------------------------------------------------------------
# the model


def test_mass_inertia_and_com_offsets_change_the_compiled_model():
    nom = _driver()
    sp = Perturbation(link_mass_scale=(1.1, 0.9, 1.2, 1.0, 0.8), link_inertia_scale=(2.0, 1.0, 0.5, 1.0, 1.0),
                      link_com_offset_m=(0.01, -0.005, 0.0, 0.004, 0.0))
    d = _driver(sp)
    m0, m = nom.m, d.m
    total = sum(m0.body_mass[m0.body(n).id] * s for n, s in zip(LINKS, sp.link_mass_scale))
    assert mujoco.mj_getTotalmass(m) == pytest.approx(total, rel=1e-12)
    assert mujoco.mj_getTotalmass(m) != pytest.approx(mujoco.mj_getTotalmass(m0), rel=1e-6)
    for i, name in enumerate(LINKS):
        b = m.body(name).id
        assert np.allclose(m.body_inertia[b], m0.body_inertia[b] * sp.link_inertia_scale[i], rtol=1e-12)
        assert m.body_ipos[b][0] == pytest.approx(m0.body_ipos[b][0] + sp.link_com_offset_m[i], abs=1e-15)
    # the whole-robot CoM (ground truth) moves with the torso's CoM offset and the masses
    assert d.ground_truth().q[0] != pytest.approx(nom.ground_truth().q[0], abs=1e-4)


def test_torque_scale_scales_the_joint_torque_and_not_the_reported_motor_torque():
    sp = Perturbation(torque_scale=(0.9, 1.1, 1.0, 0.5))
    d = _driver(sp, contact="none")
    tau = [1.0, -2.0, 3.0, 4.0]
    d.write_command(tau)
    d.step()
    assert np.allclose(d.d.actuator_force, tau)                  # the motors' (command) torque
    assert np.allclose(d.d.qfrc_actuator[3:], np.multiply(tau, sp.torque_scale), rtol=1e-12)
    assert np.allclose(d.read_state().tau, tau)


@pytest.mark.parametrize("steps", [1, 4])
def test_latency_delays_a_command_by_exactly_n_steps_and_its_gains_act_on_fresh_states(steps):
    sim = LockstepSim(driver=_driver(Perturbation(latency_s=steps * DT), contact="none"))
    assert sim.driver.command_delay_steps == sim.guard.delay_steps == steps
    applied = []
    for k in range(10):
        sim.apply(ActuatorCommand([1.0 * (k == 2), 0.0, 0.0, 0.0]))   # a one-step pulse sent before step 2
        sim.step()
        applied.append(float(sim.driver.d.actuator_force[0]))
    assert applied.index(1.0) == 2 + steps and sum(applied) == 1.0
    # a command with joint gains about the state it answers: it arrives `steps` later and its
    # stiffness and damping act on each step's state from then on, about a position target that
    # has moved on at the velocity target since that state
    st = sim.state()
    q0, dq0, stamp = st.q_t[3:7].tolist(), st.dq_t[3:7].tolist(), st.stamp_ns
    assert abs(dq0[0]) > 0.1                                     # the pulse set the joint turning
    kp, kd = (3.0, 0.0, 0.0, 0.0), (0.05, 0.0, 0.0, 0.0)
    sim.apply(ActuatorCommand([0.5, 0.0, 0.0, 0.0], q0, dq0, kp, kd, stamp_ns=stamp))
    for _ in range(steps):
        sim.step()
        assert sim.driver.d.actuator_force[0] == 0.0             # the old (zero) command still holds
    for _ in range(3):
        st = sim.state()
        age = min((st.stamp_ns - stamp) * 1e-9, TARGET_ADVANCE_MAX_S)
        assert age >= steps * DT * (1 - 1e-9)
        expect = 0.5 + kp[0] * (q0[0] + dq0[0] * age - st.q_t[3]) + kd[0] * (dq0[0] - st.dq_t[3])
        sim.step()
        assert sim.driver.d.actuator_force[0] == pytest.approx(expect, rel=1e-12)
    assert sim.state().q_t[3] != q0[0]                           # the joint moved: fresh states
    sim.apply(ActuatorCommand([5.0, 0.0, 0.0, 0.0]))
    sim.reset(posture="crouch")                                  # a reset empties the command path
    sim.step(steps + 2)
    assert sim.guard.counters.commands_accepted == 11 and sim.guard.state == "damping"


def test_joint_damping_and_friction_slow_a_free_joint():
    def spin(spec):
        d = _driver(spec, contact="none", posture=None)
        d.reset_torso([0, 0, 0, -1.0, -1.5, -1.0, -1.5], [0, 0, 0, 5.0, 0, 0, 0])
        for _ in range(200):
            d.write_command([0.0] * 4)
            d.step()
        return abs(d.d.qvel[3])

    free = spin(None)
    assert spin(Perturbation(joint_damping=(0.05, 0, 0, 0))) < 0.8 * free
    assert spin(Perturbation(joint_friction_nm=(0.05, 0, 0, 0))) < 0.8 * free
    d = _driver(Perturbation(joint_damping=(0.1, 0.2, 0.3, 0.4), joint_friction_nm=(0.01, 0.02, 0.03, 0.04)))
    for j, damping, friction in zip(JOINTS, (0.1, 0.2, 0.3, 0.4), (0.01, 0.02, 0.03, 0.04)):
        dof = int(d.m.joint(j).dofadr[0])
        assert (d.m.dof_damping[dof], d.m.dof_frictionloss[dof]) == (damping, friction)


def test_ground_friction_is_the_contact_friction_and_lets_a_pushed_stand_slide():
    assert all(_driver(Perturbation(ground_friction=mu)).d.contact[i].friction[0] == mu
               for mu in (0.3, 1.5) for i in range(2))

    def slide(mu):
        """Hold the crouch and push the torso forward with 0.5 of its weight: how far it slides."""
        d = _driver(Perturbation(ground_friction=mu) if mu else None)
        model = d.model
        tau0 = static_torques(model, model.posture_state("crouch"))
        q0 = d.read_state().q_t[3:].copy()
        x0 = d.ground_truth().q[0]
        d.d.xfrc_applied[d.m.body("torso").id][0] = 0.5 * 9.81 * mujoco.mj_getTotalmass(d.m)
        for _ in range(800):
            st = d.read_state()
            d.write_command((tau0 + 30.0 * (q0 - st.q_t[3:]) - 0.5 * st.dq_t[3:]).tolist())
            d.step()
        return d.ground_truth().q[0] - x0

    assert slide(None) < 0.01 < slide(0.3)


@pytest.mark.parametrize("height, slope", [(0.01, 0.0), (-0.02, 0.0), (0.0, 0.03), (0.005, -0.035)])
def test_ground_height_and_slope_move_the_contact_and_resets_land_on_it(height, slope):
    d = _driver(Perturbation(ground_height_m=height, ground_slope_rad=slope))
    feet = d.foot_positions()
    for x, z in feet:   # both feet on the perturbed surface z = h + x tan(s) right after the reset
        assert z == pytest.approx(height + x * math.tan(slope), abs=2e-9)
    g = d.ground_truth()
    assert g.contact_front and g.contact_hind and not g.body_contact
    assert d.read_state().q_t[2] == pytest.approx(slope, abs=1e-12)        # the posture rotated by the slope
    # the contact follows the plane: the same posture placed 1 mm higher does not touch it,
    # 0.5 mm lower touches with both feet
    qt = _driver().read_state().q_t.copy()
    for dz, touch in ((0.001, False), (-0.0005, True)):
        d.reset_torso(qt + np.array([0, dz, 0, 0, 0, 0, 0]))
        g = d.ground_truth()
        assert (g.contact_front, g.contact_hind) == (touch, touch)


def test_noise_is_seeded_quantized_and_leaves_the_ground_truth_exact():
    sp = Perturbation(q_noise_rad=0.004, dq_noise_rad_s=0.1, encoder_counts_per_rev=4096, seed=11)

    def record(spec, n=1500):
        d = _driver(spec, contact="none")
        meas, true = [], []
        for _ in range(n):
            d.write_command([0.0] * 4)
            d.step()
            st = d.read_state(ground_truth=True)
            again = d.read_state()                     # a second read of the same state agrees
            assert np.array_equal(again.q_t, st.q_t)
            meas.append(np.concatenate([st.q_t, st.dq_t]))
            true.append(np.concatenate([d.d.qpos, d.d.qvel]))
            assert np.array_equal(st.truth.q[2:], d.d.qpos[2:])
        return np.array(meas), np.array(true)

    m1, t1 = record(sp)
    m2, t2 = record(sp)
    assert np.array_equal(m1, m2) and np.array_equal(t1, t2)          # reproducible
    m3, t3 = record(Perturbation(q_noise_rad=0.004, dq_noise_rad_s=0.1, encoder_counts_per_rev=4096, seed=12))
    assert not np.array_equal(m3, m1)
    # without feedback the motion does not depend on the measurement: the truth is the same
    assert np.array_equal(t3, t1)
    err = m1 - t1
    assert np.all(err[:, 0:2] == 0.0) and np.all(err[:, 7:9] == 0.0)   # boom x/z exact
    res = 2 * math.pi / 4096
    assert np.allclose(np.round(m1[:, 2:7] / res) * res, m1[:, 2:7], atol=1e-12, rtol=0)
    assert np.std(err[:, 2:7]) == pytest.approx(math.sqrt(0.004 ** 2 + res ** 2 / 12), rel=0.1)
    assert np.std(err[:, 9:14]) == pytest.approx(0.1, rel=0.1)
    _, t0 = record(None)
    assert np.array_equal(t0, t1)                                      # the world itself is nominal


def test_a_push_changes_the_momentum_by_its_impulse():
    """Free flight (no contact, no commands): the total linear momentum differs from the unpushed
    run by the applied impulse (force × whole steps) once the push is over, not before it."""
    f = (3.0, -2.0)
    spec = Perturbation.from_dict({"pushes": [{"t_s": 0.01, "force_n": list(f), "duration_s": 0.005,
                                               "link": "front_thigh"}]})

    def momentum(sp):
        d = _driver(sp, contact="none")
        out = []
        for _ in range(100):
            d.write_command([0.0] * 4)
            d.step()
            g = d.ground_truth()
            out.append(mujoco.mj_getTotalmass(d.m) * g.dq[0:2])
        return np.array(out)

    diff = momentum(spec) - momentum(None)
    n = int(round(0.005 / DT))
    k0 = int(round(0.01 / DT))
    assert np.allclose(diff[:k0 - 1], 0.0, atol=1e-12)
    # to the integrator's O(dt) (momentum is evaluated at the new configuration, the step used the old one)
    assert np.allclose(diff[k0 + n:], np.multiply(f, n * DT), rtol=1e-4, atol=1e-12)
    assert np.all(np.abs(diff[k0 + n // 2]) < np.abs(diff[-1]))       # it grows during the push
