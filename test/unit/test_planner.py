"""The planner solves the shipped tasks, and the plans satisfy the physics — checked here
independently of the planner's own self-check (quadrature with scipy, the numeric model)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from bezier_leap import bezier
from bezier_leap.model import default_model
from bezier_leap.plan import Plan
from planner_node.selfcheck import closed_form_com
from planner_node.solver import FEASIBILITY_TOL, Planner
from planner_node.tasks import load_task

MODEL = default_model()
M, G = MODEL.mass, MODEL.gravity


@pytest.fixture(scope="module")
def planner() -> Planner:
    return Planner()


@pytest.fixture(scope="module")
def plans(planner) -> dict[str, Plan]:
    out = {}
    for name in ("standup", "standup_smooth", "leap", "jump"):
        r = planner.solve(load_task(name))
        assert r.success, f"{name}: {r.message}"
        out[name] = r.plan
    return out


def dense(ph, n=400):
    return np.linspace(0.0, ph.duration, n)


def quadrature_com(plan: Plan) -> tuple[np.ndarray, np.ndarray]:
    """CoM (x, z) by integrating m r̈ = ΣF − m g with scipy from the initial state through all
    phases (impulses applied at touchdowns), at dense absolute times."""
    y = np.r_[plan.initial_q[0:2], plan.initial_dq[0:2]]
    ts, rs = [], []
    for ph in plan.phases:
        for lam in ph.extra.get("impulse", {}).values():
            y[2:4] += np.asarray(lam) / M

        def rhs(t, s, ph=ph):
            F = np.zeros(2)
            for g in ph.grf.values():
                F += [bezier.evaluate(g.fx, t, ph.duration), bezier.evaluate(g.fz, t, ph.duration)]
            return [s[2], s[3], F[0] / M, F[1] / M - G]

        tl = dense(ph, 50)
        sol = solve_ivp(rhs, (0, ph.duration), y, method="DOP853", t_eval=tl, rtol=1e-13, atol=1e-14)
        ts.append(ph.t_start + tl)
        rs.append(sol.y[0:2].T)
        y = sol.y[:, -1].copy()
    return np.concatenate(ts), np.vstack(rs)


def check_grf_limits(plan: Plan, task: dict) -> float:
    b = task["bounds"]["grf"]
    worst = -np.inf
    for ph in plan.phases:
        for g in ph.grf.values():
            fx = bezier.evaluate(g.fx, dense(ph), ph.duration)
            fz = bezier.evaluate(g.fz, dense(ph), ph.duration)
            worst = max(worst, np.max(np.abs(fx) - b["friction"] * fz), np.max(fx - b["fx"][1]),
                        np.max(b["fx"][0] - fx), np.max(fz - b["fz"][1]), np.max(b["fz"][0] - fz))
    return worst


@pytest.mark.parametrize("name", ["standup", "standup_smooth"])
def test_standup_reaches_the_target_at_rest(plans, name):
    plan = plans[name]
    task = load_task(name)
    end = closed_form_com(plan, np.array([plan.duration]))[0]
    assert end[1] == pytest.approx(0.18, abs=1e-4)
    assert end[0] == pytest.approx(plan.initial_q[0], abs=1e-4)
    assert plan.duration >= 0.5 - 1e-7  # IPOPT relaxes bounds by 1e-8 (bound_relax_factor)
    # the last node is the same state: CoM at 0.18 m and every velocity zero
    ph = plan.phases[-1]
    assert ph.node_q[-1][1] == pytest.approx(0.18, abs=1e-4)
    np.testing.assert_allclose(ph.node_dq[-1], 0.0, atol=1e-6)
    np.testing.assert_allclose(ph.node_dq[0], 0.0, atol=1e-9)
    # closed form vs quadrature CoM over the whole motion
    ts, r_quad = quadrature_com(plan)
    assert np.max(np.abs(closed_form_com(plan, ts) - r_quad)) < 1e-9
    # GRF box and friction cone on a dense grid, not only at the nodes
    assert check_grf_limits(plan, task) < FEASIBILITY_TOL  # see bound_relax_factor above
    # joint velocities within 30 rad/s at the nodes
    assert np.max(np.abs(ph.node_dq[:, 2:])) <= 30.0 + 1e-6
    # the feet in contact do not move: on their contact points and at rest at every node
    for q, dq in zip(ph.node_q, ph.node_dq):
        for f in ("hind", "front"):
            np.testing.assert_allclose(MODEL.foot_position_np(q, f), ph.contacts[f], atol=1e-7)
            np.testing.assert_allclose(MODEL.foot_velocity_np(q, dq, f), 0.0, atol=1e-7)
    # the feet are where the initial posture put them, on the ground
    for f in ("hind", "front"):
        np.testing.assert_allclose(ph.contacts[f], MODEL.foot_position_np(plan.initial_q, f), atol=1e-12)
        assert abs(ph.contacts[f][1]) < 1e-9


def test_cm_equality_holds_at_the_nodes(plans):
    for name, plan in plans.items():
        for ph in plan.phases:
            cf = {k: np.asarray(v) for k, v in ph.extra["closed_form"].items()}
            for t, q, dq in zip(ph.node_t, ph.node_q, ph.node_dq):
                tau = t - ph.t_start
                h = [bezier.evaluate(cf[k], tau, ph.duration) for k in ("k", "lx", "lz")]
                np.testing.assert_allclose(MODEL.centroidal_momentum_np(q, dq), h, atol=1e-6,
                                           err_msg=f"{name} {ph.type} t={t}")


def test_regularization_lowers_the_eq36_cost(plans):
    from scipy.integrate import quad

    def eq36(plan):  # ∫ (1·F_x² + 0.6·F_z²) dt over the feet (eq. 36 as an integral, by quadrature)
        return sum(quad(lambda t, g=g, ph=ph: bezier.evaluate(g.fx, t, ph.duration) ** 2
                        + 0.6 * bezier.evaluate(g.fz, t, ph.duration) ** 2, 0, ph.duration, epsabs=1e-12)[0]
                   for ph in plan.phases for g in ph.grf.values())
    smooth, coarse = plans["standup_smooth"], plans["standup"]
    assert smooth.report.cost == pytest.approx(eq36(smooth), rel=1e-8)
    # the feasibility plan is feasible for the regularized problem too: the optimum costs less
    assert eq36(smooth) < eq36(coarse)
    # and it rises without squatting first: the CoM never drops below its start
    assert np.min(smooth.phases[0].node_q[:, 1]) >= smooth.initial_q[1] - 1e-6


def test_leap_lifts_off_flies_and_lands_on_the_front_foot(plans):
    plan = plans["leap"]
    task = load_task("leap")
    assert [p.type for p in plan.phases] == ["double_stance", "hind_stance", "aerial"]
    assert plan.phases[0].duration == pytest.approx(0.2) and plan.phases[1].duration == pytest.approx(0.16)
    ds, hs, air = plan.phases
    # the front foot's GRF goes to zero at lift-off; the hind foot's at take-off
    assert ds.grf["front"].fx[-1] == pytest.approx(0, abs=1e-6) and ds.grf["front"].fz[-1] == pytest.approx(0, abs=1e-6)
    assert hs.grf["hind"].fz[-1] == pytest.approx(0, abs=1e-6)
    assert check_grf_limits(plan, task) < FEASIBILITY_TOL  # IPOPT relaxes bounds by 1e-8 relative: 3e-7 N on 30 N
    # hind stance: the hind foot stays on its contact point, the front (swing) foot above the ground
    for q in hs.node_q:
        np.testing.assert_allclose(MODEL.foot_position_np(q, "hind"), hs.contacts["hind"], atol=1e-7)
    for q in hs.node_q[1:]:
        assert MODEL.foot_position_np(q, "front")[1] >= 0.005 - 1e-7
    # flight: ballistic CoM (z'' = -g, x'' = 0 on the closed-form curves), constant k
    cf = {k: np.asarray(v) for k, v in air.extra["closed_form"].items()}
    zdd = bezier.derivative(bezier.derivative(cf["rz"], air.duration), air.duration)
    xdd = bezier.derivative(bezier.derivative(cf["rx"], air.duration), air.duration)
    np.testing.assert_allclose(zdd, -G, atol=1e-9)
    np.testing.assert_allclose(xdd, 0.0, atol=1e-9)
    np.testing.assert_allclose(cf["k"], cf["k"][0], atol=1e-12)
    for q in air.node_q[1:-1]:
        for f in ("hind", "front"):
            assert MODEL.foot_position_np(q, f)[1] >= 0.005 - 1e-7
    # touchdown: the front foot on the ground, moving down; the leap travels forward
    q_td, dq_td = air.node_q[-1], air.node_dq[-1]
    assert MODEL.foot_position_np(q_td, "front")[1] == pytest.approx(0.0, abs=1e-7)
    assert MODEL.foot_velocity_np(q_td, dq_td, "front")[1] <= 1e-9
    distance = closed_form_com(plan, np.array([plan.duration]))[0][0] - plan.initial_q[0]
    assert distance > 0.2
    assert plan.report.extra["self_check"]["distance_m"] == pytest.approx(distance)


def test_jump_impact_maps_and_rest(plans):
    plan = plans["jump"]
    assert [p.type for p in plan.phases] == ["double_stance", "hind_stance", "aerial", "front_stance",
                                             "double_stance"]
    air, fs, ds = plan.phases[2], plan.phases[3], plan.phases[4]
    q = fs.node_q[0]
    np.testing.assert_allclose(q, air.node_q[-1], atol=1e-12)  # positions are continuous
    dq_minus, dq_plus = air.node_dq[-1], fs.node_dq[0]
    # the landing foot stops; the others' momentum jump is the impulse: check against the model's
    # own impact map (KKT solve with D dq⁻ on the right-hand side)
    np.testing.assert_allclose(MODEL.foot_velocity_np(q, dq_plus, "front"), 0.0, atol=1e-8)
    expected, impulse = MODEL.impact_map_np(q, dq_minus, ["front"])
    np.testing.assert_allclose(dq_plus, expected, atol=1e-7)
    np.testing.assert_allclose(fs.extra["impulse"]["front"], impulse, atol=1e-7)
    assert impulse[1] > 0  # the ground pushes up
    # angular momentum about the contact point is conserved by the impact
    c = fs.contacts["front"]

    def k_about(qv, dqv):
        k, lx, lz = MODEL.centroidal_momentum_np(qv, dqv)
        return k + (qv[0] - c[0]) * lz - (qv[1] - c[1]) * lx
    assert k_about(q, dq_plus) == pytest.approx(k_about(q, dq_minus), abs=1e-8)
    # the second touchdown: the hind foot stops too (impact map with both feet's constraint)
    q2, dq2_plus = ds.node_q[0], ds.node_dq[0]
    np.testing.assert_allclose(MODEL.foot_velocity_np(q2, dq2_plus, "hind"), 0.0, atol=1e-8)
    np.testing.assert_allclose(MODEL.foot_velocity_np(q2, dq2_plus, "front"), 0.0, atol=1e-8)
    assert MODEL.foot_position_np(q2, "hind")[1] == pytest.approx(0.0, abs=1e-7)
    # ends at rest in static balance on both feet, having travelled forward
    np.testing.assert_allclose(ds.node_dq[-1], 0.0, atol=1e-6)
    end = closed_form_com(plan, np.array([plan.duration]))[0]
    assert end[0] - plan.initial_q[0] >= 0.15 - 1e-6
    xf, xh = ds.contacts["front"][0], ds.contacts["hind"][0]
    assert min(xf, xh) < end[0] < max(xf, xh)                       # CoM between the feet
    fz = ds.grf["front"].fz[-1] + ds.grf["hind"].fz[-1]
    fx = ds.grf["front"].fx[-1] + ds.grf["hind"].fx[-1]
    assert fz == pytest.approx(M * G, abs=1e-5) and fx == pytest.approx(0.0, abs=1e-5)


def test_build_once_solve_many(planner):
    task = load_task("standup")
    first = planner.solve(task)
    again = planner.solve(load_task("standup", ["constraints.final_com.z=0.17", "bounds.grf.friction=0.6"]))
    assert again.reused_build and again.built is first.built
    assert again.success
    assert closed_form_com(again.plan, np.array([again.plan.duration]))[0][1] == pytest.approx(0.17, abs=1e-6)
    other = planner.solve(load_task("standup", ["nodes=12"]))
    assert not other.reused_build and other.built is not first.built
    assert len(other.plan.phases[0].node_t) == 12


def test_warm_start_converges_to_a_solution_of_the_changed_task(planner):
    base = load_task("standup_smooth")
    cold = planner.solve(base)
    changed = load_task("standup_smooth", ["constraints.final_com.z=0.17"])
    warm = planner.solve(changed, warm_start=True)
    assert warm.success and warm.plan.report.extra["warm_start"]
    cold_changed = planner.solve(changed)
    assert warm.plan.report.cost == pytest.approx(cold_changed.plan.report.cost, rel=1e-4)
    assert cold.success


@pytest.mark.parametrize("overrides,needle", [
    (["constraints.final_com.z=0.29"], "final_com"),          # dynamically unreachable in 3 s
    (["solver.max_iter=2"], "iteration limit"),
])
def test_solver_failures_are_reported_not_published(planner, overrides, needle):
    from planner_node.requests import handle_request
    answer = handle_request(planner, task="standup", overrides=overrides)
    assert not answer.success and answer.plan is None
    assert needle in answer.message, answer.message


def test_cli_writes_a_valid_plan(tmp_path):
    import subprocess
    import sys
    from pathlib import Path
    out = tmp_path / "standup.json"
    exe = Path(sys.executable).parent / "bezier_leap"
    proc = subprocess.run([str(exe), "plan", "standup", "--set", "constraints.final_com.z=0.17", "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "final CoM" in proc.stdout and "peak torque" in proc.stdout
    plan = Plan.load(out)
    assert plan.report.success
    assert closed_form_com(plan, np.array([plan.duration]))[0][1] == pytest.approx(0.17, abs=1e-4)
    bad = subprocess.run([str(exe), "plan", "standup", "--set", "phases.0.duration.min=-1"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 1 and "phases[0].duration.min" in bad.stderr


def test_torque_bound_holds_and_costs_distance(planner, plans):
    r = planner.solve(load_task("leap", ["bounds.torque=3.0"]))
    assert r.success, r.message
    sc = r.plan.report.extra["self_check"]
    assert max(sc["peak_torque_nm"]) <= 3.0 + 1e-6
    assert max(plans["leap"].report.extra["self_check"]["peak_torque_nm"]) > 3.0  # the bound is active
    assert sc["distance_m"] <= plans["leap"].report.extra["self_check"]["distance_m"] + 1e-6
    # the NLP's rows (Newton–Euler, the CoM acceleration from the phase's own forces) are the
    # self-check's torques (mass matrix, forward differences of the node velocities)
    import casadi as ca
    from planner_node.selfcheck import inverse_dynamics
    layout = r.built.layout
    g = np.asarray(ca.Function("g", [layout.x, layout.p], [layout.g])(
        r.x, layout.param_values(load_task("leap", ["bounds.torque=3.0"])))).ravel()
    rows = [g[c.offset:c.offset + c.size // 2] + 3.0 for c in layout.constraints if c.name.startswith("torque_limits")]
    nlp_tau = np.concatenate(rows).reshape(-1, 4)
    np.testing.assert_allclose(nlp_tau, inverse_dynamics(r.plan, MODEL)["node_torques"], atol=1e-8)


def test_touchdown_sink_rate_bound(planner):
    spec = load_task("leap")
    spec["constraints"].append({"name": "final_com_velocity", "vz": [-1.2, 0.0]})
    from planner_node.tasks import validate_task
    r = planner.solve(validate_task(spec))
    assert r.success, r.message
    air = r.plan.phases[-1]
    lz = air.extra["closed_form"]["lz"][-1]
    assert lz / MODEL.mass >= -1.2 - 1e-6
    assert air.node_dq[-1][1] == pytest.approx(lz / MODEL.mass, abs=1e-9)


def test_the_lean_angular_momentum_is_the_models():
    """The lean graph writes k about the CoM from the body coordinates only: the same values."""
    import casadi as ca
    from planner_node.formulation.centroidal import angular_momentum
    qb, dqb = ca.SX.sym("qb", 5), ca.SX.sym("dqb", 5)
    k = ca.Function("k", [qb, dqb], [angular_momentum(MODEL, qb, dqb)])
    rng = np.random.default_rng(11)
    for _ in range(100):
        q, dq = rng.uniform(-3, 3, 7), rng.uniform(-30, 30, 7)
        assert float(k(q[2:], dq[2:])) == pytest.approx(MODEL.centroidal_momentum_np(q, dq)[0], abs=1e-12)


@pytest.mark.parametrize("backend", ["ipopt_reference", "ipopt", "ipopt_vm"])
@pytest.mark.parametrize("name", ["standup", "leap"])
def test_every_backend_returns_plans_that_pass_the_self_check(name, backend):
    task = load_task(name, [f"solver.backend={backend}"])
    r = Planner().solve(task)
    assert r.success, r.message
    sc = r.plan.report.extra["self_check"]
    assert r.plan.report.extra["backend"] == backend
    assert sc["com_quadrature_err_m"] < 1e-9 and sc["cm_equality_err"] < 1e-6
    assert sc["stance_foot_drift_m"] < 1e-7 and sc["max_dense_violation"] <= FEASIBILITY_TOL
    # the same optimum as the baseline (the leap keeps the monotone barrier update for that; the
    # jump's adaptive update reaches a better local optimum, docs/performance.md)
    base = Planner().solve(load_task(name, ["solver.backend=ipopt_reference"]))
    assert r.plan.report.cost == pytest.approx(base.plan.report.cost, rel=1e-6, abs=1e-9)


def test_the_solver_runs_one_blas_thread(plans, monkeypatch):
    """After solves, the OpenBLAS under IPOPT/MUMPS runs one thread: more would spin on the core the
    control loop needs, without making the planner's small KKT systems any faster."""
    from planner_node.blas_threads import openblas

    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    lib = openblas()
    assert lib is not None                 # the pinned CasADi wheel bundles it
    assert lib.openblas_get_num_threads() == 1
    lib.openblas_set_num_threads(2)        # another library of the process asked for more
    Planner()                              # a new planner sets it back
    assert lib.openblas_get_num_threads() == 1
