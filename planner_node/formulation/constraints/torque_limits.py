"""Joint torques implied by the plan within ``±bounds.torque`` [N m] (beyond the paper, whose
Remark 2 leaves torques out): at every node interval, by inverse dynamics of the node states,
``τ = [D(q_i) q̈_i + h(q_i, q̇_i) − Σ J_f(q_i)ᵀ F_f(t_i)]_joints`` with ``q̈_i = (q̇_{i+1} − q̇_i)/h``
— the same torques the self-check reports. The lean graph writes them in the model's
Newton–Euler form (``PlanarModel.joint_torques``) with the CoM acceleration from the phase's own
forces, whose graph and Hessian are a fraction of the mass matrix form's (which the baseline
backend keeps). Active when ``bounds.torque > 0`` (0: not bounded, only reported)."""
from __future__ import annotations

import casadi as ca
from bezier_leap.model import FEET
from planner_node.backends import backend_of
from planner_node.formulation.nlp import NlpBuilder
from planner_node.formulation.transcription import Transcription


def validate(item: dict, where: str, task: dict) -> None:  # pragma: no cover - base piece
    pass


def build(nlp: NlpBuilder, tr: Transcription, item: dict | None = None) -> None:
    if not nlp.structural_fn("bounds.torque>0", lambda t: t["bounds"]["torque"] > 0):
        return
    model = tr.model
    lean = nlp.structural_fn("lean_graph", lambda t: backend_of(t).lean_graph)
    tau_max = nlp.shared_parameter("torque_limit", 1, lambda t: t["bounds"]["torque"])
    for ph in tr.phases:
        h = ph.T / (len(ph.nodes) - 1)
        rows = []
        for i in range(len(ph.nodes) - 1):
            q, dq = ph.nodes[i].q, ph.nodes[i].dq
            ddq = (ph.nodes[i + 1].dq - dq) / h
            if not lean:  # the baseline's graph: the mass matrix form
                gen = ca.mtimes(model.mass_matrix(q), ddq) + model.bias_forces(q, dq)
                for f in ph.stance:
                    gen -= ca.mtimes(model.foot_jacobian(q, f).T, ca.vertcat(*ph.grf_nodes[f][i]))
                rows.append(gen[3:7])
                continue
            if ph.com_accel is not None:  # the same value with a graph that stays within the phase
                ddq = ca.vertcat(ph.com_accel[i], ddq[2:7])
            forces = {f: ca.vertcat(*ph.grf_nodes[f][i]) if f in ph.stance else ca.SX.zeros(2)
                      for f in FEET}
            rows.append(model.joint_torques(q, dq, ddq, forces["front"], forces["hind"]))
        tau = ca.vertcat(*rows)
        nlp.constrain(f"torque_limits[{ph.index}]", ca.vertcat(tau - tau_max, -tau - tau_max), lb=-ca.inf, ub=0.0)
