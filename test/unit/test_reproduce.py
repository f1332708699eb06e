"""The §3.2 reproduction: the full-body re-simulator on cases with known answers, the two reference
formulations against the proposed one on the same task, and `bezier_leap reproduce --quick --json`."""
from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from bezier_leap import bezier
from bezier_leap.model import default_model
from bezier_leap.plan import Phase, Plan
from planner_node import resimulation
from planner_node.errors import TaskError
from planner_node.selfcheck import closed_form_com
from planner_node.solver import Planner
from planner_node.tasks import load_task

from conftest import ROOT, VENV_BIN

MODEL = default_model()
M, G = MODEL.mass, MODEL.gravity
FORMS = ("proposed", "cm_collocation", "full_body")


# ---- the re-simulator on known answers ------------------------------------------------------


def test_ballistic_flight_is_a_parabola_with_constant_angular_momentum():
    """Flight with all four joints moving along Bézier curves: the CoM follows the parabola of its
    initial velocity and the angular momentum about the CoM stays constant, whatever the joints do;
    the joints follow their curves."""
    T = 0.3
    q0 = MODEL.posture_state("crouch")
    q0[1] = 0.5
    dq0 = np.array([0.4, 1.2, 1.5, 0.0, 0.0, 0.0, 0.0])
    swing = {}
    rng = np.random.default_rng(3)
    for j, idx in resimulation.JOINT_INDEX.items():
        v0 = rng.uniform(-3, 3)
        dq0[idx] = v0
        c0 = q0[idx]
        swing[j] = np.array([c0, c0 + T / 3 * v0, c0 + rng.uniform(-0.3, 0.3), c0 + rng.uniform(-0.3, 0.3)])
    ph = Phase(type="aerial", t_start=0.0, duration=T, swing=swing)
    plan = Plan(task="ballistic", initial_q=q0, initial_dq=dq0, phases=[ph]).validate()
    sim = resimulation.simulate(MODEL, q0, dq0, resimulation.plan_segments(plan, points=200))
    assert sim.diverged_at_s is None and sim.full_body.all()
    t = sim.t
    np.testing.assert_allclose(sim.q[:, 0], q0[0] + dq0[0] * t, atol=1e-9)
    np.testing.assert_allclose(sim.q[:, 1], q0[1] + dq0[1] * t - 0.5 * G * t ** 2, atol=1e-9)
    k0 = MODEL.centroidal_momentum_np(q0, dq0)[0]
    assert abs(k0) > 1e-3  # a non-trivial spin
    k = np.array([MODEL.centroidal_momentum_np(q, dq)[0] for q, dq in zip(sim.q, sim.dq)])
    np.testing.assert_allclose(k, k0, atol=1e-9)
    for j, idx in resimulation.JOINT_INDEX.items():
        np.testing.assert_allclose(sim.q[:, idx], bezier.evaluate(swing[j], t, T), atol=1e-8)
    # no contact, no torque needed beyond moving the joints: the torques are finite and nonzero
    assert np.all(np.isfinite(sim.tau)) and np.abs(sim.tau).max() > 0


def _static_grf(q: np.ndarray) -> dict[str, np.ndarray]:
    """GRFs (no horizontal force) that carry the weight with no moment about the CoM."""
    xh, xf, xc = MODEL.foot_position_np(q, "hind")[0], MODEL.foot_position_np(q, "front")[0], q[0]
    fz_f = M * G * (xc - xh) / (xf - xh)
    return {"hind": np.array([0.0, M * G - fz_f]), "front": np.array([0.0, fz_f])}


def _static_torque(q: np.ndarray, F: dict[str, np.ndarray]) -> np.ndarray:
    gen = MODEL.gravity_forces_np(q).copy()
    for f, v in F.items():
        gen -= MODEL.foot_jacobian_np(q, f).T @ v
    assert np.abs(gen[0:3]).max() < 1e-10  # the base rows balance: a static equilibrium
    return gen[3:7]


@pytest.mark.parametrize("pose", ["crouch", "standup_end"])
def test_standing_pose_held_by_balancing_grfs_and_torques(pose, solved):
    """A double-stance pose with GRFs that carry the weight without moment about the CoM, or with the
    torques that balance gravity, stays put; the torques and the contact forces are the static ones."""
    if pose == "crouch":
        q0 = MODEL.posture_state("crouch")
    else:  # the asymmetric end pose of the proposed stand-up (CoM 0.18 m)
        q0 = solved["proposed"].plan.phases[-1].node_q[-1].copy()
    dq0 = np.zeros(7)
    F = _static_grf(q0)
    tau = _static_torque(q0, F)
    # GRF drive (how the plans are re-simulated)
    seg = resimulation.Segment(duration=1.0, feet=("hind", "front"), grf=lambda s: F, n_eval=50)
    sim = resimulation.simulate(MODEL, q0, dq0, [seg])
    assert sim.diverged_at_s is None
    assert np.abs(sim.q - q0).max() < 1e-9
    assert np.abs(sim.dq).max() < 1e-9
    np.testing.assert_allclose(sim.tau, np.tile(tau, (len(sim.t), 1)), atol=1e-8)
    assert sim.positive_work[-1] < 1e-12
    # torque drive: the gravity-balancing torques hold the pose, the contact forces are the GRFs
    seg = resimulation.Segment(duration=0.5, feet=("hind", "front"), tau=lambda s: tau, n_eval=20)
    sim = resimulation.simulate(MODEL, q0, dq0, [seg])
    assert np.abs(sim.q - q0).max() < 1e-7
    np.testing.assert_allclose(sim.forces, np.tile(np.r_[F["hind"], F["front"]], (len(sim.t), 1)), atol=1e-6)


def test_resim_rejects_a_loose_tolerance():
    with pytest.raises(ValueError):
        resimulation.simulate(MODEL, np.zeros(7), np.zeros(7), [], rtol=1e-6)


# ---- the three formulations on the same task ----------------------------------------------------


@pytest.fixture(scope="module")
def solved():
    planner = Planner()
    return {f: planner.solve(load_task("standup", [f"formulation={f}"])) for f in FORMS}


@pytest.fixture(scope="module")
def resims(solved):
    return {f: resimulation.resimulate(r.plan, MODEL, points=800) for f, r in solved.items()}


@pytest.mark.parametrize("form", FORMS)
def test_formulations_reach_the_same_targets_at_rest(solved, form):
    r = solved[form]
    assert r.success, r.message
    plan = r.plan
    assert plan.report.extra["formulation"] == form
    end = closed_form_com(plan, np.array([plan.duration]))[0]
    assert end[1] == pytest.approx(0.18, abs=1e-6)
    assert end[0] == pytest.approx(plan.initial_q[0], abs=1e-6)
    assert plan.duration >= 0.5 - 1e-9  # t_f >= 0.5 s (Table 3)
    last = plan.phases[-1]
    assert np.abs(last.node_dq[-1]).max() < 1e-6  # at rest
    # the plan file survives a round trip (the references as consecutive same-type phases)
    again = Plan.from_dict(json.loads(plan.to_json()))
    assert len(again.phases) == len(plan.phases)


def test_reference_plans_carry_their_node_controls_exactly(solved):
    n = load_task("standup")["nodes"]
    for form in ("cm_collocation", "full_body"):
        plan = solved[form].plan
        assert len(plan.phases) == n - 1
        assert all(len(ph.grf["hind"].fx) == 1 for ph in plan.phases)  # zero-order hold
        sc = plan.report.extra["self_check"]
        # under the hold forward Euler's momentum update is exact: the quadrature of the plan's
        # GRFs reproduces the node linear momentum (the CoM keeps the Euler position error)
        assert sc["linear_momentum_quadrature_err"] < 1e-9
        assert sc["com_quadrature_err_m"] > 1e-3
    assert "tau" in solved["full_body"].plan.phases[0].extra
    tau_plan = np.array([ph.extra["tau"] for ph in solved["full_body"].plan.phases])
    assert np.all(np.isfinite(tau_plan))


def test_references_reject_other_integrators():
    with pytest.raises(TaskError):
        Planner().solve(load_task("standup", ["formulation=cm_collocation", "integrator=trapezoidal"]))


def test_proposed_com_is_exact_and_the_references_are_not(solved, resims):
    """The paper's claim, measured: the re-simulated CoM of the proposed plan is its closed form;
    the references' node CoM misses the re-simulated one by the forward-Euler error."""
    p = resims["proposed"]
    assert p.completed
    assert p.max_com_height_err_m < 1e-9
    assert p.max_torso_err_rad < 0.1
    assert p.sim.max_foot_drift_m < 1e-8
    assert np.isfinite(p.cot) and 1.0 < p.cot < 5.0  # positive work at least the potential energy gained
    for form in ("cm_collocation", "full_body"):
        r = resims[form]
        assert r.max_com_height_err_m > 1e-3
        # the whole error is forward Euler's: with the GRF held between nodes the momentum is exact
        # and the node CoM lags the true one by (h/2)·ż, so the maximum is (h/2)·max|ż[i]|
        plan = solved[form].plan.phases
        h = plan[0].duration
        vz = np.array([ph.node_dq[0, 1] for ph in plan] + [plan[-1].node_dq[1, 1]])
        assert r.max_com_height_err_m == pytest.approx(0.5 * h * np.abs(vz).max(), rel=1e-6)
        assert r.max_com_height_err_m > 1e4 * max(p.max_com_height_err_m, 1e-12)
        assert (not r.completed) or r.max_torso_err_rad > p.max_torso_err_rad


def test_resim_com_follows_the_grfs_alone(solved, resims):
    """In CoM coordinates the CoM rows of the EoM are m r̈ = ΣF − m g: the full-body CoM equals the
    quadrature of the plan's GRFs (the check that lets the CoM continue after a divergence)."""
    from scipy.integrate import solve_ivp

    for form, res in resims.items():
        plan = solved[form].plan
        y = np.r_[plan.initial_q[0:2], plan.initial_dq[0:2]]
        err = 0.0
        for k, ph in enumerate(plan.phases):
            mask = (res.sim.segment == k) & res.sim.full_body

            def rhs(t, s, ph=ph):
                F = sum(np.array([bezier.evaluate(g.fx, t, ph.duration), bezier.evaluate(g.fz, t, ph.duration)])
                        for g in ph.grf.values())
                return [s[2], s[3], F[0] / M, F[1] / M - G]
            tl = res.t[res.sim.segment == k] - ph.t_start
            sol = solve_ivp(rhs, (0, ph.duration), y, method="DOP853", t_eval=np.clip(tl, 0, ph.duration),
                            rtol=1e-12, atol=1e-13, dense_output=True)
            full = sol.sol(ph.duration)
            sel = mask[res.sim.segment == k]
            if sel.any():
                err = max(err, float(np.abs(sol.y[1][sel] - res.com_z_sim[mask]).max()))
            y = full
        assert err < 1e-8, form


# ---- the command ----------------------------------------------------------------------------------


def test_reproduce_quick_json(tmp_path):
    cmd = [str(VENV_BIN / "bezier_leap"), "reproduce", "--quick", "--json", "--out", str(tmp_path)]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stderr[-2000:]
    data = json.loads(out.stdout)
    rows = data["rows"]
    assert {(r["formulation"], r["grf"]) for r in rows} == {(f, g) for f in FORMS for g in ("coarse", "smooth")}
    for r in rows:
        for key in ("solve_s", "iterations", "max_com_height_err_m", "max_torso_err_rad", "cot"):
            assert key in r
        assert r["solve_s"] > 0 and r["iterations"] > 0
        assert r["cot"] is None or r["cot"] > 1.0
    prop = {r["grf"]: r for r in rows if r["formulation"] == "proposed"}
    assert prop["coarse"]["max_com_height_err_m"] < 1e-9
    for name in ("fig5_coarse.png", "fig6_smooth.png", "fig7_errors.png", "reproduce.json"):
        assert (tmp_path / name).stat().st_size > 1000
