"""Tests of the planar model (bezier_leap.model) and its URDF/MJCF descriptions.

References: ``test/data/model_vectors.json`` (values computed independently from the conventions of
``docs/model.md``), paper Table 1/3,
Pinocchio (from the generated URDF) and MuJoCo (from the generated MJCF).
"""

from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from bezier_leap.kinematics import leg_point
from bezier_leap.model import FEET, LEG_JOINTS, PlanarModel, planar_cross
from bezier_leap.robot_description import (
    FOOT_GEOMS,
    FOOT_SITES,
    JOINT_NAMES,
    mjcf_string,
    posture_keyframes,
    urdf_string,
)
from bezier_leap.robot_params import (
    CONFIG_ENV_VAR,
    RobotConfigError,
    config_dir,
    load_robot_params,
    robot_params_from_dict,
)

REPO = Path(__file__).resolve().parents[2]
ROBOT_YAML = REPO / "config" / "robot.yaml"


def _reference_file() -> Path:
    env = os.environ.get("BEZIER_LEAP_REFERENCE_DIR")
    # test/data/model_vectors.json is a verbatim copy of ../shared/reference/model_vectors.json
    # (computed independently from the conventions of docs/model.md), so the check runs on any checkout; the shared
    # original is preferred where it exists, and the two must be identical.
    shared = REPO.parent / "shared" / "reference"
    candidates = ([Path(env)] if env else []) + [shared, REPO / "test" / "data"]
    if (shared / "model_vectors.json").is_file():
        ours = (REPO / "test" / "data" / "model_vectors.json").read_bytes()
        assert (shared / "model_vectors.json").read_bytes() == ours, \
            "test/data/model_vectors.json differs from ../shared/reference/model_vectors.json"
    for c in candidates:
        if (c / "model_vectors.json").is_file():
            return c / "model_vectors.json"
    pytest.fail(f"model_vectors.json not found in {candidates} (set BEZIER_LEAP_REFERENCE_DIR)")


# ------------------------------------------------------------------------------ fixtures

@pytest.fixture(scope="module")
def params():
    return load_robot_params(ROBOT_YAML)


@pytest.fixture(scope="module")
def model(params):
    return PlanarModel(params)


@pytest.fixture(scope="module")
def reference():
    with open(_reference_file()) as f:
        return json.load(f)


def random_states(params, n, seed=0, vel=3.0):
    """Random CoM-base states with body angles inside the joint ranges."""
    rng = np.random.default_rng(seed)
    out = []
    (hl, hu), (kl, ku) = params.hip_range, params.knee_range
    for _ in range(n):
        q = np.array([
            rng.uniform(-0.5, 0.5), rng.uniform(0.05, 0.4), rng.uniform(-0.8, 0.8),
            rng.uniform(hl + 0.1, hu - 0.1), rng.uniform(kl + 0.1, ku - 0.1),
            rng.uniform(hl + 0.1, hu - 0.1), rng.uniform(kl + 0.1, ku - 0.1),
        ])
        dq = rng.uniform(-vel, vel, 7)
        tau = rng.uniform(-5.0, 5.0, 4)
        out.append((q, dq, tau))
    return out


# ------------------------------------------------------------------------------ parameters

def test_table1_parameters_and_total_mass(params, model, reference):
    m0, l0 = 1.9, 0.3
    J0 = m0 * l0**2 / 12
    assert params.m0 == m0 and params.l0 == l0
    assert params.J0 == pytest.approx(J0, rel=1e-15)
    assert params.torso.mass == pytest.approx(2 / 3 * m0, rel=1e-15)
    assert params.thigh.mass == pytest.approx(1 / 6 * m0, rel=1e-15)
    assert params.shank.mass == pytest.approx(1 / 60 * m0, rel=1e-15)
    assert (params.torso.length, params.thigh.length, params.shank.length) == pytest.approx((l0, l0 / 2, l0 / 2))
    assert params.torso.inertia == pytest.approx(2 / 3 * J0, rel=1e-15)
    assert params.thigh.inertia == pytest.approx(1e-4 * J0, rel=1e-15)
    assert params.shank.inertia == pytest.approx(1e-4 * J0, rel=1e-15)
    assert model.mass == pytest.approx(31 / 30 * m0, abs=1e-12)
    assert model.mass == pytest.approx(reference["total_mass"], abs=1e-12)
    assert abs(model.mass - 1.9) > 0.05  # never the paper's m0
    D = model.mass_matrix_np(model.posture_state())
    assert D[0, 0] == pytest.approx(reference["total_mass"], abs=1e-12)


def test_config_lookup_env_var(tmp_path, monkeypatch):
    shutil.copy(ROBOT_YAML, tmp_path / "robot.yaml")
    monkeypatch.setenv(CONFIG_ENV_VAR, str(tmp_path))
    assert config_dir() == tmp_path
    assert load_robot_params().source == str(tmp_path / "robot.yaml")
    monkeypatch.setenv(CONFIG_ENV_VAR, str(tmp_path / "missing"))
    with pytest.raises(FileNotFoundError, match=CONFIG_ENV_VAR):
        config_dir()
    monkeypatch.delenv(CONFIG_ENV_VAR)
    assert (config_dir() / "robot.yaml").is_file()


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d["links"]["thigh"].pop("mass"), "links.thigh.mass"),
    (lambda d: d["links"]["shank"].__setitem__("length", -0.5), "links.shank.length"),
    (lambda d: d["reference"].__setitem__("m0", "heavy"), "reference.m0"),
    (lambda d: d.__setitem__("gravity", float("nan")), "gravity"),
    (lambda d: d["joints"]["knee"].__setitem__("upper", -3.0), "joints.knee"),
    (lambda d: d["postures"].__setitem__("crouch", [0.0, 1.0]), "postures.crouch"),
    (lambda d: d["mujoco"].__setitem__("foot_radius", 0.0), "mujoco.foot_radius"),
    (lambda d: d["mujoco"].__setitem__("solimp", [0.9, 0.95]), "mujoco.solimp"),
    (lambda d: d["mujoco"].__setitem__("bogus", 1), "mujoco.bogus"),
    (lambda d: d.pop("joints"), "joints"),
])
def test_config_validation_names_field(mutate, field):
    data = yaml.safe_load(ROBOT_YAML.read_text())
    mutate(data)
    with pytest.raises(RobotConfigError, match=field.replace(".", r"\.")):
        robot_params_from_dict(data, source="test.yaml")


# ------------------------------------------------------------------------------ reference vectors

def test_reference_vectors(model, reference):
    assert len(reference["cases"]) >= 1
    for i, case in enumerate(reference["cases"]):
        q, dq = np.array(case["q"]), np.array(case["dq"])
        checks = {
            "torso_center": model.torso_center_np(q),
            "foot_front": model.foot_position_np(q, "front"),
            "foot_hind": model.foot_position_np(q, "hind"),
            "knee_front": model.knee_position_np(q, "front"),
            "knee_hind": model.knee_position_np(q, "hind"),
            "centroidal_momentum_k_lx_lz": model.centroidal_momentum_np(q, dq),
            "mass_matrix": model.mass_matrix_np(q),
            "J_foot_front": model.foot_jacobian_np(q, "front"),
            "J_foot_hind": model.foot_jacobian_np(q, "hind"),
        }
        for key, ours in checks.items():
            np.testing.assert_allclose(ours, np.array(case[key]), rtol=0, atol=1e-8,
                                       err_msg=f"case {i}: {key}")


def test_table3_posture(model, params):
    qb = np.radians([0.0, -20.0, -140.0, -20.0, -140.0])
    np.testing.assert_allclose(params.posture("crouch"), qb, atol=1e-15)
    q = model.posture_state("crouch", x_com=0.2)
    pts = model.link_points_np(q)
    for leg in FEET:
        foot, hip = pts[f"{leg}_foot"], pts[f"{leg}_hip"]
        assert foot[0] == pytest.approx(hip[0], abs=1e-12), "foot exactly below its hip"
        assert foot[1] == pytest.approx(0.0, abs=1e-15)
        assert round(hip[1] - foot[1], 4) == 0.1026
    assert pts["front_foot"][0] - pts["hind_foot"][0] == pytest.approx(0.30, abs=1e-12)
    assert round(q[1] - pts["front_foot"][1], 4) == 0.0918  # CoM above the ground
    assert q[0] == 0.2 and pts["com"] == pytest.approx(q[:2], abs=1e-14)


# ------------------------------------------------------------------------------ symbolic API

def test_symbolic_sx_mx_match_numeric(model, params):
    (q, dq, tau), = random_states(params, 1, seed=7)
    for sym in (ca.SX, ca.MX):
        qs, dqs, ts = sym.sym("q", 7), sym.sym("dq", 7), sym.sym("tau", 4)
        exprs = [
            model.foot_position(qs, "front"), model.knee_position(qs, "hind"),
            model.hip_position(qs, "F"), model.torso_center(qs), model.com_offset(qs[2:]),
            model.foot_jacobian(qs, "hind"), model.centroidal_matrix(qs), model.mass_matrix(qs),
            model.bias_forces(qs, dqs), model.centroidal_momentum(qs, dqs),
            model.link_points(qs)["hind_foot"],
            *model.impact_map(qs, dqs, ("front", "hind")),
            model.forward_dynamics(qs, dqs, ts, "front")[0],
        ]
        f = ca.Function("f", [qs, dqs, ts], exprs)
        vals = [np.asarray(v.full()) for v in f(q, dq, tau)]
        expected = [
            model.foot_position_np(q, "front"), model.knee_position_np(q, "hind"),
            model.hip_position_np(q, "front"), model.torso_center_np(q), model.com_offset_np(q[2:]),
            model.foot_jacobian_np(q, "hind"), model.centroidal_matrix_np(q), model.mass_matrix_np(q),
            model.bias_forces_np(q, dq), model.centroidal_momentum_np(q, dq),
            model.foot_position_np(q, "hind"),
            *model.impact_map_np(q, dq, ("hind", "front")),
            model.forward_dynamics_np(q, dq, tau, ("front",))[0],
        ]
        for i, (a, b) in enumerate(zip(vals, expected)):
            np.testing.assert_allclose(a.reshape(np.shape(b)), b, rtol=0, atol=1e-9, err_msg=f"{sym.__name__} #{i}")
    with pytest.raises(ValueError, match="unknown foot"):
        model.foot_position_np(q, "middle")


def test_bias_forces_equal_euler_lagrange(model, params):
    q, dq = ca.SX.sym("q", 7), ca.SX.sym("dq", 7)
    Ddq = ca.mtimes(model.mass_matrix(q), dq)
    h_el = (ca.mtimes(ca.jacobian(Ddq, q), dq) - ca.gradient(0.5 * ca.dot(dq, Ddq), q)
            + ca.gradient(model.potential_energy(q), q))
    f = ca.Function("f", [q, dq], [h_el])
    for qn, dqn, _ in random_states(params, 5, seed=3):
        np.testing.assert_allclose(np.asarray(f(qn, dqn)).ravel(), model.bias_forces_np(qn, dqn), atol=1e-12)


def test_newton_euler_joint_torques_equal_the_lagrangian_rows(model, params):
    """For any acceleration (also one that breaks the CoM dynamics) and any foot forces."""
    rng = np.random.default_rng(5)
    f = model.functions["joint_torques"]
    for qn, dqn, _ in random_states(params, 20, seed=7):
        ddq, f_front, f_hind = rng.normal(0, 30, 7), rng.normal(0, 10, 2), rng.normal(0, 10, 2)
        gen = (model.mass_matrix_np(qn) @ ddq + model.bias_forces_np(qn, dqn)
               - model.foot_jacobian_np(qn, "front").T @ f_front - model.foot_jacobian_np(qn, "hind").T @ f_hind)
        np.testing.assert_allclose(np.asarray(f(qn, dqn, ddq, f_front, f_hind)).ravel(), gen[3:7], atol=1e-11)
    assert f.n_instructions() < model.functions["mass_matrix"].n_instructions()


# ------------------------------------------------------------------------------ momentum, gravity

def test_gravity_bias(model, params):
    for q, _, _ in random_states(params, 5, seed=11):
        h0 = model.bias_forces_np(q, np.zeros(7))
        np.testing.assert_allclose(h0, [0.0, model.mass * params.gravity, 0, 0, 0, 0, 0], atol=1e-12)


def test_centroidal_linear_rows(model, params):
    q = ca.SX.sym("q", 7)
    com_links = model.link_points(q)["com"]  # Σ m_i p_i / m from the link CoMs
    f = ca.Function("f", [q], [model.mass * ca.jacobian(com_links, q), com_links])
    for qn, dqn, _ in random_states(params, 5, seed=5):
        A = model.centroidal_matrix_np(qn)
        mJ, com = (np.asarray(x) for x in f(qn))
        np.testing.assert_allclose(A[1:], mJ, atol=1e-12)
        np.testing.assert_allclose(A[1:], model.mass * np.eye(2, 7), atol=1e-12)
        np.testing.assert_allclose(com.ravel(), qn[:2], atol=1e-14)
        h = model.centroidal_momentum_np(qn, dqn)
        np.testing.assert_allclose(h[1:], model.mass * dqn[:2], atol=1e-12)


def test_angular_momentum_sign_ccw_positive(model):
    """A CCW spin (all body angles' rates equal, joints frozen) has k = +I_total · ω > 0."""
    q = model.posture_state()
    dq = np.array([0, 0, 1.0, 0, 0, 0, 0])
    k = model.centroidal_momentum_np(q, dq)[0]
    pts = model.link_points_np(q)
    p = model.params
    I_tot = p.torso.inertia + 2 * p.thigh.inertia + 2 * p.shank.inertia
    for name, m in (("torso_center", p.torso.mass), ("front_thigh_com", p.thigh.mass),
                    ("hind_thigh_com", p.thigh.mass), ("front_shank_com", p.shank.mass),
                    ("hind_shank_com", p.shank.mass)):
        I_tot += m * float(np.sum((pts[name] - q[:2]) ** 2))
    assert k > 0 and k == pytest.approx(I_tot, rel=1e-12)
    assert planar_cross((1.0, 0.0), (0.0, 1.0)) == 1.0  # x × z = +1 (CCW)


def _impact_case(model, params, seed, feet):
    """A state with the impacting feet at z = 0 and the CoM moving down."""
    q, dq, _ = random_states(params, 1, seed=100 + seed)[0]
    if len(feet) == 2:  # level torso, mirrored legs: both feet at the same height
        q[2] = 0.0
        q[5:7] = q[3:5]
    q[1] -= model.foot_position_np(q, feet[0])[1]
    dq[1] = -abs(dq[1]) - 1.0
    return q, dq


@pytest.mark.parametrize("feet", [("front",), ("hind",), ("front", "hind")])
def test_impact_map_momentum(model, params, feet):
    for seed in range(3):
        q, dqm = _impact_case(model, params, seed, feet)
        dqp, lam = model.impact_map_np(q, dqm, feet)
        for f in feet:  # inelastic: impacting feet stop
            np.testing.assert_allclose(model.foot_velocity_np(q, dqp, f), 0.0, atol=1e-12)
        hm, hp = model.centroidal_momentum_np(q, dqm), model.centroidal_momentum_np(q, dqp)
        r = q[:2]
        lam2 = lam.reshape(-1, 2)
        cs = [model.foot_position_np(q, f) for f in feet]
        # impulse–momentum: Δl = ΣΛ, Δk = Σ (c − r) × Λ
        np.testing.assert_allclose(hp[1:] - hm[1:], lam2.sum(axis=0), atol=1e-10)
        dk = sum(planar_cross(c - r, L) for c, L in zip(cs, lam2))
        assert hp[0] - hm[0] == pytest.approx(dk, abs=1e-10)
        # angular momentum about the contact point is conserved (single foot)
        if len(feet) == 1:
            c = cs[0]
            Hc = lambda h, r=r, c=c: h[0] + planar_cross(r - c, h[1:])  # noqa: E731
            assert Hc(hp) == pytest.approx(Hc(hm), abs=1e-12)
            # paper's literal eq. 20 RHS (dq⁻ instead of D dq⁻) breaks it: the RHS is D dq⁻
            D, J = model.mass_matrix_np(q), model.foot_jacobian_np(q, feet[0])
            K = np.block([[D, -J.T], [J, np.zeros((2, 2))]])
            wrong = np.linalg.solve(K, np.concatenate([dqm, np.zeros(2)]))[:7]
            assert abs(Hc(model.centroidal_momentum_np(q, wrong)) - Hc(hm)) > 1e-3
        for f in feet:
            assert model.foot_position_np(q, f)[1] == pytest.approx(0.0, abs=1e-14)
        # inelastic: kinetic energy is lost; the impulse opposes the pre-impact foot velocity
        assert model.kinetic_energy_np(q, dqp) < model.kinetic_energy_np(q, dqm)
        assert sum(model.foot_velocity_np(q, dqm, f) @ L for f, L in zip(feet, lam2)) < 0


# ------------------------------------------------------------------------------ controller helper

def test_float_leg_kinematics_match_the_symbolic_model(model, params):
    """bezier_leap.kinematics (the controller's float kinematics) against the CasADi model."""
    l1, l2 = params.thigh.length, params.shank.length
    q = ca.SX.sym("q", 7)
    fns = {}
    for leg in FEET:
        d = model.foot_position(q, leg) - model.hip_position(q, leg)
        i, j = LEG_JOINTS[leg]
        fns[leg] = ca.Function(leg, [q], [d, ca.jacobian(d, q)[:, [i, j]], ca.jacobian(d, q)])
    rng = np.random.default_rng(2)
    for qn, _, _ in random_states(params, 8, seed=9):
        for leg in FEET:
            i, j = LEG_JOINTS[leg]
            x, z, Jl = leg_point(float(qn[2]), float(qn[i]), float(qn[j]), l1, l2)
            d, Jd, Jfull = (np.asarray(v) for v in fns[leg](qn))
            np.testing.assert_allclose([x, z], d.ravel(), atol=1e-14)
            np.testing.assert_allclose(np.array(Jl), Jd, atol=1e-14)
            others = [k for k in range(3, 7) if k not in (i, j)]
            np.testing.assert_allclose(Jfull[:, others], 0.0, atol=0)
            F = rng.normal(size=2) * 10
            Fx, Fz = float(F[0]), float(F[1])
            tau = (-(Jl[0][0] * Fx + Jl[1][0] * Fz), -(Jl[0][1] * Fx + Jl[1][1] * Fz))
            np.testing.assert_allclose(tau, -np.array(Jl).T @ F, atol=1e-13)
            assert all(type(v) is float for v in (x, z, *Jl[0], *Jl[1], *tau))


# ------------------------------------------------------------------------------ conversions

@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-3, 3), min_size=14, max_size=14))
def test_com_torso_roundtrip(model, vals):
    q, dq = np.array(vals[:7]), np.array(vals[7:])
    qt, dqt = model.com_to_torso_state(q, dq)
    np.testing.assert_allclose(qt[:2], model.torso_center_np(q), atol=1e-14)
    np.testing.assert_allclose(qt[2:], q[2:], atol=0)
    T = model.com_to_torso_jacobian_np(q)
    np.testing.assert_allclose(dqt, T @ dq, atol=1e-12)
    q2, dq2 = model.torso_to_com_state(qt, dqt)
    np.testing.assert_allclose(q2, q, atol=1e-13)
    np.testing.assert_allclose(dq2, dq, atol=1e-12)
    assert model.com_to_torso_state(q)[1] is None


# ------------------------------------------------------------------------------ Pinocchio

@pytest.fixture(scope="module")
def pin_model(params):
    pin = pytest.importorskip("pinocchio")
    pm = pin.buildModelFromXML(urdf_string(params))
    pm.gravity.linear = np.array([0.0, 0.0, -params.gravity])
    assert tuple(pm.names[1:]) == JOINT_NAMES and pm.nq == pm.nv == 7
    return pin, pm, pm.createData()


def _sym(M):
    return np.triu(M) + np.triu(M, 1).T


def test_pinocchio_agrees(model, params, pin_model):
    pin, pm, pd = pin_model
    LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    fids = {f: pm.getFrameId(FOOT_SITES[f]) for f in FEET}
    assert pin.computeTotalMass(pm) == pytest.approx(model.mass, abs=1e-14)
    for q, dq, tau in random_states(params, 6, seed=21):
        qt, dqt = model.com_to_torso_state(q, dq)
        T = model.com_to_torso_jacobian_np(q)
        Tdq = model.com_to_torso_acceleration_np(q, dq, np.zeros(7))
        # mass matrix
        Mt = _sym(pin.crba(pm, pd, qt))
        np.testing.assert_allclose(T.T @ Mt @ T, model.mass_matrix_np(q), atol=1e-9)
        # CoM
        com = pin.centerOfMass(pm, pd, qt)
        np.testing.assert_allclose(com[[0, 2]], q[:2], atol=1e-12)
        assert com[1] == pytest.approx(0.0, abs=1e-15)
        # centroidal momentum: k = −L_y (CCW about −y), l = (l_x, l_z)
        hg = pin.computeCentroidalMomentum(pm, pd, qt, dqt)
        h_pin = np.array([-hg.angular[1], hg.linear[0], hg.linear[2]])
        np.testing.assert_allclose(h_pin, model.centroidal_momentum_np(q, dq), atol=1e-9)
        Ag = pin.computeCentroidalMap(pm, pd, qt)
        A_pin = np.vstack([-Ag[4], Ag[0], Ag[2]]) @ T
        np.testing.assert_allclose(A_pin, model.centroidal_matrix_np(q), atol=1e-9)
        # feet: positions, Jacobians, J̇q̇ (classical acceleration at zero joint acceleration)
        pin.forwardKinematics(pm, pd, qt, dqt, Tdq)
        pin.computeJointJacobians(pm, pd, qt)
        pin.updateFramePlacements(pm, pd)
        for f in FEET:
            np.testing.assert_allclose(pd.oMf[fids[f]].translation[[0, 2]], model.foot_position_np(q, f), atol=1e-12)
            Jt = pin.getFrameJacobian(pm, pd, fids[f], LWA)[[0, 2]]
            np.testing.assert_allclose(Jt @ T, model.foot_jacobian_np(q, f), atol=1e-9)
            i, j = LEG_JOINTS[f]
            _, _, Jl = leg_point(q[2], q[i], q[j], model.params.thigh.length, model.params.shank.length)
            np.testing.assert_allclose(Jt[:, [i, j]], np.array(Jl), atol=1e-12)
            acc = pin.getFrameClassicalAcceleration(pm, pd, fids[f], LWA).linear[[0, 2]]
            np.testing.assert_allclose(acc, model.foot_bias_acceleration_np(q, dq, f), atol=1e-9)
        # bias forces and forward dynamics (aba), torso coordinates
        ht = pin.rnea(pm, pd, qt, dqt, np.zeros(7))
        np.testing.assert_allclose(T.T @ (ht + Mt @ Tdq), model.bias_forces_np(q, dq), atol=1e-9)
        tau_t = np.concatenate([np.zeros(3), tau])
        ddq_t = pin.aba(pm, pd, qt, dqt, tau_t)
        ddq, _ = model.forward_dynamics_np(q, dq, tau)
        np.testing.assert_allclose(model.com_to_torso_acceleration_np(q, dq, ddq), ddq_t, atol=1e-9)


def test_constrained_forward_dynamics(model, params, pin_model):
    pin, pm, pd = pin_model
    LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    for feet in (("front",), ("hind",), ("front", "hind")):
        for q, dq, tau in random_states(params, 3, seed=31):
            ddq, forces = model.forward_dynamics_np(q, dq, tau, feet)
            assert set(forces) == set(feet)
            D, h = model.mass_matrix_np(q), model.bias_forces_np(q, dq)
            gen = model.S.T @ tau + sum(model.foot_jacobian_np(q, f).T @ forces[f] for f in feet)
            np.testing.assert_allclose(D @ ddq + h, gen, atol=1e-10)
            for f in feet:
                acc = model.foot_jacobian_np(q, f) @ ddq + model.foot_bias_acceleration_np(q, dq, f)
                np.testing.assert_allclose(acc, 0.0, atol=1e-10)
            # Pinocchio's KKT contact dynamics in torso coordinates
            qt, dqt = model.com_to_torso_state(q, dq)
            pin.forwardKinematics(pm, pd, qt, dqt, np.zeros(7))
            pin.computeJointJacobians(pm, pd, qt)
            pin.updateFramePlacements(pm, pd)
            fid = [pm.getFrameId(FOOT_SITES[f]) for f in feet]
            Jc = np.vstack([pin.getFrameJacobian(pm, pd, i, LWA)[[0, 2]] for i in fid])
            gamma = np.concatenate([pin.getFrameClassicalAcceleration(pm, pd, i, LWA).linear[[0, 2]] for i in fid])
            ddq_t = pin.forwardDynamics(pm, pd, qt, dqt, np.concatenate([np.zeros(3), tau]), Jc, gamma)
            np.testing.assert_allclose(model.com_to_torso_acceleration_np(q, dq, ddq), ddq_t, atol=1e-9)
            lam = np.asarray(pd.lambda_c).ravel()
            np.testing.assert_allclose(lam, np.concatenate([forces[f] for f in feet]), atol=1e-8)
    # prescribed foot forces and Baumgarte terms enter as documented
    q, dq, tau = random_states(params, 1, seed=41)[0]
    Fe = np.array([2.0, 7.0])
    ddq, _ = model.forward_dynamics_np(q, dq, tau, (), foot_forces={"hind": Fe})
    D, h = model.mass_matrix_np(q), model.bias_forces_np(q, dq)
    np.testing.assert_allclose(D @ ddq + h, model.S.T @ tau + model.foot_jacobian_np(q, "hind").T @ Fe, atol=1e-10)
    anchor = model.foot_position_np(q, "front") + [0.01, -0.02]
    ddq, _ = model.forward_dynamics_np(q, dq, tau, "front", baumgarte=(100.0, 20.0), anchors={"front": anchor})
    J = model.foot_jacobian_np(q, "front")
    acc = J @ ddq + model.foot_bias_acceleration_np(q, dq, "front")
    expect = -20.0 * (J @ dq) - 100.0 * (model.foot_position_np(q, "front") - anchor)
    np.testing.assert_allclose(acc, expect, atol=1e-9)


# ------------------------------------------------------------------------------ MuJoCo

@pytest.fixture(scope="module")
def mj_free(params):
    mujoco = pytest.importorskip("mujoco")
    m = mujoco.MjModel.from_xml_string(mjcf_string(params, contact="none", joint_limits=False))
    return mujoco, m, mujoco.MjData(m)


def test_mujoco_description(params, mj_free):
    mujoco, m, d = mj_free
    assert m.nq == m.nv == 7 and m.nu == 4
    assert tuple(m.joint(i).name for i in range(m.njnt)) == JOINT_NAMES
    assert m.opt.timestep == 0.00025
    assert list(m.actuator_trnid[:, 0]) == [m.joint(n).id for n in JOINT_NAMES[3:]]
    expected = {"torso": params.torso, "front_thigh": params.thigh, "hind_thigh": params.thigh,
                "front_shank": params.shank, "hind_shank": params.shank}
    for name, link in expected.items():
        b = m.body(name)
        assert b.mass[0] == link.mass  # exactly Table 1: no geom contributions
        assert b.inertia[1] == pytest.approx(link.inertia, rel=1e-15)
        assert b.ipos[0] == (0.0 if name == "torso" else 0.5 * link.length)
        np.testing.assert_allclose(b.iquat, [1, 0, 0, 0], atol=1e-15)
    assert sum(m.body_mass) == pytest.approx(31 / 30 * params.m0, abs=1e-12)
    # hinge axis: CCW (x right, z up) is a rotation about −y
    d.qpos[:] = 0.0
    d.qpos[2] = 0.3
    mujoco.mj_kinematics(m, d)
    hip = d.xpos[m.body("front_thigh").id]
    np.testing.assert_allclose(hip, [0.15 * math.cos(0.3), 0.0, 0.15 * math.sin(0.3)], atol=1e-15)


def test_mujoco_agrees(model, params, mj_free):
    mujoco, m, d = mj_free
    sites = {f: m.site(FOOT_SITES[f]).id for f in FEET}
    torso = m.body("torso").id
    M = np.zeros((7, 7))
    jacp, jacr = np.zeros((3, 7)), np.zeros((3, 7))
    for q, dq, tau in random_states(params, 6, seed=51):
        qt, dqt = model.com_to_torso_state(q, dq)
        T = model.com_to_torso_jacobian_np(q)
        Tdq = model.com_to_torso_acceleration_np(q, dq, np.zeros(7))
        d.qpos[:], d.qvel[:], d.ctrl[:] = qt, dqt, tau
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M)
        np.testing.assert_allclose(T.T @ M @ T, model.mass_matrix_np(q), atol=1e-9)
        np.testing.assert_allclose(d.subtree_com[torso][[0, 2]], q[:2], atol=1e-12)
        for f in FEET:
            np.testing.assert_allclose(d.site_xpos[sites[f]][[0, 2]], model.foot_position_np(q, f), atol=1e-12)
            mujoco.mj_jacSite(m, d, jacp, jacr, sites[f])
            np.testing.assert_allclose(jacp[[0, 2]] @ T, model.foot_jacobian_np(q, f), atol=1e-9)
        np.testing.assert_allclose(T.T @ (d.qfrc_bias + M @ Tdq), model.bias_forces_np(q, dq), atol=1e-9)
        ddq, _ = model.forward_dynamics_np(q, dq, tau)
        assert d.ncon == 0
        np.testing.assert_allclose(model.com_to_torso_acceleration_np(q, dq, ddq), d.qacc, atol=1e-9)


def test_mujoco_contact_geometry(model, params):
    mujoco = pytest.importorskip("mujoco")
    m = mujoco.MjModel.from_xml_string(mjcf_string(params, contact="all"))
    d = mujoco.MjData(m)
    rf = params.mujoco.foot_radius
    ground = m.geom("ground").id
    foot_ids = {m.geom(FOOT_GEOMS[f]).id for f in FEET}
    assert m.geom_pos[ground][2] == -rf
    # only robot/ground pairs can collide
    robot = [g for g in range(m.ngeom) if g != ground]
    for a in robot:
        assert (m.geom_contype[a] & m.geom_conaffinity[ground]) or (m.geom_contype[ground] & m.geom_conaffinity[a])
        for b in robot:
            assert not (m.geom_contype[a] & m.geom_conaffinity[b])
    # crouch keyframe: model foot point at z = 0 ⇔ sphere touching the plane
    key = m.key("crouch").id
    mujoco.mj_resetDataKeyframe(m, d, key)
    mujoco.mj_forward(m, d)
    q, _ = model.torso_to_com_state(d.qpos)
    assert d.qpos[0] == 0.0  # keyframes put the torso centre at x = 0
    np.testing.assert_allclose(q, model.posture_state("crouch", x_com=q[0]), atol=1e-12)
    for f in FEET:
        assert d.geom_xpos[m.geom(FOOT_GEOMS[f]).id][2] - rf == pytest.approx(m.geom_pos[ground][2], abs=1e-12)
    d.qpos[1] -= 1e-3  # 1 mm penetration: exactly the two feet touch
    mujoco.mj_forward(m, d)
    pairs = {tuple(sorted((c.geom1, c.geom2))) for c in d.contact[: d.ncon]}
    assert pairs == {tuple(sorted((ground, g))) for g in foot_ids}
    np.testing.assert_allclose([c.dist for c in d.contact[: d.ncon]], -1e-3, atol=1e-9)
    # a fallen robot (torso on the ground) makes non-foot contacts (fall detection) ...
    d.qpos[:] = [0.0, -rf, 0.0, 0.0, -0.5, 0.0, -0.5]
    mujoco.mj_forward(m, d)
    assert any(m.geom("torso").id in (c.geom1, c.geom2) for c in d.contact[: d.ncon])
    # ... which contact="feet" ignores
    m2 = mujoco.MjModel.from_xml_string(mjcf_string(params, contact="feet"))
    d2 = mujoco.MjData(m2)
    d2.qpos[:] = d.qpos
    mujoco.mj_forward(m2, d2)
    assert all({c.geom1, c.geom2} <= {m2.geom("ground").id, *[m2.geom(FOOT_GEOMS[f]).id for f in FEET]}
               for c in d2.contact[: d2.ncon])
    with pytest.raises(ValueError, match="contact"):
        mjcf_string(params, contact="sometimes")
    qt, _ = model.com_to_torso_state(model.posture_state("crouch"))
    np.testing.assert_allclose(posture_keyframes(params)["crouch"][1:], qt[1:], atol=1e-12)


def test_mujoco_stand_holds(model, params):
    """Contact tuning + model consistency: crouch on the ground with the model's static
    equilibrium torques (plus a weak joint PD) stays put for 0.25 s, feet-only contact."""
    mujoco = pytest.importorskip("mujoco")
    m = mujoco.MjModel.from_xml_string(mjcf_string(params, contact="all"))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("crouch").id)
    q0 = d.qpos.copy()
    q = model.posture_state("crouch")
    r = q[:2]
    xf, xh = (model.foot_position_np(q, f)[0] - r[0] for f in FEET)
    mg = model.mass * params.gravity
    Fz_h = mg * xf / (xf - xh)  # vertical forces: Σ = m g, no moment about the CoM
    F = {"front": np.array([0.0, mg - Fz_h]), "hind": np.array([0.0, Fz_h])}
    tau_ff = -sum(model.foot_jacobian_np(q, f)[:, 3:].T @ F[f] for f in FEET)
    residual = model.bias_forces_np(q, np.zeros(7)) - model.S.T @ tau_ff - sum(
        model.foot_jacobian_np(q, f).T @ F[f] for f in FEET)
    np.testing.assert_allclose(residual, 0.0, atol=1e-12)
    for _ in range(1000):
        d.ctrl[:] = tau_ff + 2.0 * (q0[3:] - d.qpos[3:]) - 0.05 * d.qvel[3:]
        mujoco.mj_step(m, d)
    assert np.all(np.isfinite(d.qpos))
    assert np.abs(d.qpos - q0).max() < 3e-3
    feet = {m.geom(FOOT_GEOMS[f]).id for f in FEET}
    touching = {g for c in d.contact[: d.ncon] for g in (c.geom1, c.geom2)} - {m.geom("ground").id}
    assert touching == feet
