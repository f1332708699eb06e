"""Self-check of a plan, independent of the NLP that produced it.

The closed-form CoM and centroidal momentum against a numerical quadrature of the plan's GRFs,
the CM equality and contact velocity at the nodes with the stance feet's drift, the GRF and
swing-joint bounds on a dense time grid (not only at the nodes), joint torques by inverse
dynamics at the nodes and the cost of transport (paper eq. 37). :func:`self_check` runs them
all; the planner puts the result in the plan's report.
"""
from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from bezier_leap import bezier
from bezier_leap.model import PlanarModel, default_model
from bezier_leap.plan import Plan
from planner_node.formulation.transcription import JOINT_INDEX, joint_range

#: samples per phase of the dense-grid checks
DENSE_PER_PHASE = 200


def closed_form_com(plan: Plan, t: np.ndarray) -> np.ndarray:
    """Closed-form CoM (x, z) [m] at absolute times t (shape (n, 2))."""
    m = default_model()
    return plan.com_at(np.atleast_1d(t), m.mass, m.gravity)


def _grf_curves(ph: Any) -> dict[str, tuple[bezier.BezierCurve, bezier.BezierCurve]]:
    return {f: (bezier.BezierCurve(g.fx, ph.duration), bezier.BezierCurve(g.fz, ph.duration))
            for f, g in ph.grf.items()}


def quadrature_check(plan: Plan, model: PlanarModel) -> dict[str, float]:
    """Integrate l̇ = ΣF − m g, ṙ = l/m, k̇ = Σ(c − r) × F numerically through all phases and
    compare with the closed form. Returns max abs errors [m], [kg m/s], [kg m²/s]."""
    m, g = model.mass, model.gravity
    q0, dq0 = plan.initial_q, plan.initial_dq
    y = np.r_[m * dq0[0:2], q0[0:2], model.centroidal_momentum_np(q0, dq0)[0]]
    err_r = err_l = err_k = 0.0
    for ph in plan.phases:
        if "impulse" in ph.extra:
            for f, lam in ph.extra["impulse"].items():
                lam = np.asarray(lam)
                c = ph.contacts[f]
                y[0:2] += lam
                y[4] += (c[0] - y[2]) * lam[1] - (c[1] - y[3]) * lam[0]
        curves = _grf_curves(ph)

        def rhs(t, s, curves=curves, ph=ph):
            fx = sum(cx(t) for cx, _ in curves.values())
            fz = sum(cz(t) for _, cz in curves.values())
            kd = sum((ph.contacts[f][0] - s[2]) * cz(t) - (ph.contacts[f][1] - s[3]) * cx(t)
                     for f, (cx, cz) in curves.items())
            return [fx, fz - m * g, s[0] / m, s[1] / m, kd]

        ts = np.linspace(0.0, ph.duration, DENSE_PER_PHASE)
        sol = solve_ivp(rhs, (0.0, ph.duration), y, method="DOP853", t_eval=ts, rtol=1e-12, atol=1e-13)
        cf = {k: np.asarray(v) for k, v in ph.extra["closed_form"].items()}
        closed = np.vstack([bezier.evaluate(cf[k], ts, ph.duration) for k in ("lx", "lz", "rx", "rz", "k")])
        diff = np.abs(closed - sol.y)
        err_l = max(err_l, float(diff[0:2].max()))
        err_r = max(err_r, float(diff[2:4].max()))
        err_k = max(err_k, float(diff[4].max()))
        y = sol.y[:, -1].copy()
    return {"com_quadrature_err_m": err_r, "linear_momentum_quadrature_err": err_l,
            "angular_momentum_quadrature_err": err_k}


def _mapped(model: PlanarModel, name: str, n: int) -> Any:
    """The model's CasADi function ``name`` evaluated on n columns at once (one call per phase
    instead of one per node)."""
    cache = _MAPPED.setdefault(id(model), {})
    fn = cache.get((name, n))
    if fn is None:
        fn = cache[(name, n)] = model.functions[name].map(n)
    return fn


_MAPPED: dict[int, dict[tuple[str, int], Any]] = {}


def node_checks(plan: Plan, model: PlanarModel) -> dict[str, float]:
    """CM equality and contact velocity at the nodes; stance-foot drift (Euler error)."""
    cm_err = contact_v = drift = 0.0
    for ph in plan.phases:
        n = len(ph.node_t)
        if n == 0:
            continue
        cf = {k: np.asarray(v) for k, v in ph.extra.get("closed_form", {}).items()}
        Q, DQ = ph.node_q.T, ph.node_dq.T  # 7 x n
        tau = np.clip(ph.node_t - ph.t_start, 0.0, ph.duration)
        if cf:
            h_closed = np.vstack([bezier.evaluate(cf[k], tau, ph.duration) for k in ("k", "lx", "lz")])
            h_model = np.asarray(_mapped(model, "centroidal_momentum", n)(Q, DQ))
            cm_err = max(cm_err, float(np.abs(h_closed - h_model).max()))
        for f in ph.stance_feet:
            J = np.asarray(_mapped(model, f"{f}_foot_jacobian", n)(Q)).reshape(2, n, 7)  # 2 x (7 n)
            v = np.einsum("inj,jn->in", J, DQ)
            pos = np.asarray(_mapped(model, f"{f}_foot", n)(Q))
            contact_v = max(contact_v, float(np.abs(v).max()))
            drift = max(drift, float(np.linalg.norm(pos - np.asarray(ph.contacts[f])[:, None], axis=0).max()))
    return {"cm_equality_err": cm_err, "contact_velocity_max_mps": contact_v, "stance_foot_drift_m": drift}


@lru_cache(maxsize=64)
def _dense_basis(n_coeffs: int) -> np.ndarray:
    """Bernstein basis of degree n_coeffs − 1 on the dense grid of a phase (DENSE_PER_PHASE x n_coeffs)."""
    s = np.linspace(0.0, 1.0, DENSE_PER_PHASE)
    return np.vstack([bezier.bernstein_basis(n_coeffs - 1, si) for si in s])


def _on_grid(coeffs: np.ndarray) -> np.ndarray:
    c = np.asarray(coeffs, dtype=float)
    return _dense_basis(len(c)) @ c


def dense_violation(plan: Plan, task: dict, model: PlanarModel) -> dict[str, float]:
    """Max violation of the GRF box/cone and the swing-joint range/velocity on a dense grid."""
    b = task["bounds"]
    (fx_lo, fx_hi), (fz_lo, fz_hi), mu = b["grf"]["fx"], b["grf"]["fz"], b["grf"]["friction"]
    vmax = b["joint_velocity"]
    grf_v = joint_v = vel_v = 0.0
    for ph in plan.phases:
        for g in ph.grf.values():
            fx, fz = _on_grid(g.fx), _on_grid(g.fz)
            grf_v = max(grf_v, float(np.max(np.r_[fx_lo - fx, fx - fx_hi, fz_lo - fz, fz - fz_hi,
                                                   np.abs(fx) - mu * fz])))
        for j, c in ph.swing.items():
            lo, hi = joint_range(model, JOINT_INDEX[j])
            qv = _on_grid(c)
            dqv = _on_grid(bezier.derivative(c, ph.duration)) if len(c) > 1 else np.zeros(1)
            joint_v = max(joint_v, float(np.max(np.r_[lo - qv, qv - hi])))
            vel_v = max(vel_v, float(np.max(np.abs(dqv)) - vmax))
    return {"grf_violation_n": max(grf_v, 0.0), "swing_joint_range_violation_rad": max(joint_v, 0.0),
            "swing_velocity_violation_radps": max(vel_v, 0.0)}


def inverse_dynamics(plan: Plan, model: PlanarModel) -> dict[str, Any]:
    """Joint torques at the nodes [N m] (q̈ by forward differences of the node velocities) and
    the unactuated residual (rows of the floating base, N and N m: how far the node states are
    from exact full-body dynamics); positive mechanical work and the cost of transport."""
    t_all, tau_all, dq_all, resid = [], [], [], 0.0
    for ph in plan.phases:
        n = len(ph.node_t)
        for i in range(n - 1):
            h = ph.node_t[i + 1] - ph.node_t[i]
            q, dq = ph.node_q[i], ph.node_dq[i]
            ddq = (ph.node_dq[i + 1] - dq) / h
            gen = model.mass_matrix_np(q) @ ddq + model.bias_forces_np(q, dq)
            for f, g in ph.grf.items():
                tau_local = ph.node_t[i] - ph.t_start
                F = np.array([bezier.evaluate(g.fx, tau_local, ph.duration),
                              bezier.evaluate(g.fz, tau_local, ph.duration)])
                gen = gen - model.foot_jacobian_np(q, f).T @ F
            resid = max(resid, float(np.abs(gen[2]).max()))  # torso row (the CoM rows hold by construction)
            t_all.append(ph.node_t[i])
            tau_all.append(gen[3:7])
            dq_all.append(dq[3:7])
    tau = np.array(tau_all)
    dqj = np.array(dq_all)
    t = np.array(t_all)
    power = np.maximum(tau * dqj, 0.0).sum(axis=1)
    work = float(np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(t))) if len(t) > 1 else 0.0
    return {"peak_torque_nm": np.abs(tau).max(axis=0).tolist() if len(tau) else [0.0] * 4,
            "torso_dynamics_residual_nm": resid, "positive_work_j": work, "node_torques": tau, "node_times": t}


def cost_of_transport(plan: Plan, model: PlanarModel, positive_work_j: float) -> tuple[float, str]:
    """Eq. 37: positive joint work over m g Δz_CoM for a motion that rises (the stand-up); over
    m g · distance for one that travels. Uses the total mass (Σ links, not m0)."""
    q_end = closed_form_com(plan, np.array([plan.duration]))[0]
    dz = q_end[1] - plan.initial_q[1]
    dx = q_end[0] - plan.initial_q[0]
    mg = model.mass * model.gravity
    if abs(dz) >= abs(dx) and abs(dz) > 1e-6:
        return positive_work_j / (mg * abs(dz)), "eq37_height"
    if abs(dx) > 1e-6:
        return positive_work_j / (mg * abs(dx)), "distance"
    return float("nan"), "undefined"


def fast_check(plan: Plan, task: dict, model: PlanarModel) -> dict[str, Any]:
    """The check a re-plan's answer needs before it is handed out (``max_dense_violation``
    decides success together with the NLP's rows, which include the CM equality and the contact
    rows at the nodes): the GRF and swing bounds on the dense grid, between the nodes. The
    quadrature of the closed form, the node checks recomputed with the numeric model and the
    inverse dynamics (which verify the formulation, not the solve) are left to :func:`self_check`."""
    out: dict[str, Any] = {}
    out.update(dense_violation(plan, task, model))
    out["max_dense_violation"] = max(out["grf_violation_n"], out["swing_joint_range_violation_rad"],
                                     out["swing_velocity_violation_radps"])
    out["checks"] = "fast"
    return out


def self_check(plan: Plan, task: dict, model: PlanarModel) -> dict[str, Any]:
    """All checks; the result goes into ``plan.report.extra['self_check']``."""
    out: dict[str, Any] = {}
    out.update(quadrature_check(plan, model))
    out.update(node_checks(plan, model))
    out.update(dense_violation(plan, task, model))
    inv = inverse_dynamics(plan, model)
    out["peak_torque_nm"] = inv["peak_torque_nm"]
    out["torso_dynamics_residual_nm"] = inv["torso_dynamics_residual_nm"]
    out["positive_work_j"] = inv["positive_work_j"]
    out["cot"], out["cot_definition"] = cost_of_transport(plan, model, inv["positive_work_j"])
    end = closed_form_com(plan, np.array([plan.duration]))[0]
    out["final_com_m"] = end.tolist()
    out["distance_m"] = float(end[0] - plan.initial_q[0])
    out["peak_grf_n"] = {f: float(max(np.max(ph.grf[f].fz) for ph in plan.phases if f in ph.grf))
                         for f in ("hind", "front") if any(f in ph.grf for ph in plan.phases)}
    out["max_dense_violation"] = max(out["grf_violation_n"], out["swing_joint_range_violation_rad"],
                                     out["swing_velocity_violation_radps"])
    return out
