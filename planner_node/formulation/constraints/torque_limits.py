"""Joint torques implied by the plan within ``±bounds.torque`` [N m] (beyond the paper, whose
Remark 2 leaves torques out): at every node interval, by inverse dynamics of the node states,
``τ = [D(q_i) q̈_i + h(q_i, q̇_i) − Σ J_f(q_i)ᵀ F_f(t_i)]_joints`` with ``q̈_i = (q̇_{i+1} − q̇_i)/h``
— the same torques the self-check reports. Active when ``bounds.torque > 0`` (0: not bounded,
only reported)."""
from __future__ import annotations

import casadi as ca
from planner_node.formulation.nlp import NlpBuilder
from planner_node.formulation.transcription import Transcription


def validate(item: dict, where: str, task: dict) -> None:  # pragma: no cover - base piece
    pass


def build(nlp: NlpBuilder, tr: Transcription, item: dict | None = None) -> None:
    if not nlp.structural_fn("bounds.torque>0", lambda t: t["bounds"]["torque"] > 0):
        return
    model = tr.model
    tau_max = nlp.shared_parameter("torque_limit", 1, lambda t: t["bounds"]["torque"])
    for ph in tr.phases:
        h = ph.T / (len(ph.nodes) - 1)
        rows = []
        for i in range(len(ph.nodes) - 1):
            q, dq = ph.nodes[i].q, ph.nodes[i].dq
            ddq = (ph.nodes[i + 1].dq - dq) / h
            gen = ca.mtimes(model.mass_matrix(q), ddq) + model.bias_forces(q, dq)
            for f in ph.stance:
                fx, fz = ph.grf_nodes[f][i]
                gen -= ca.mtimes(model.foot_jacobian(q, f).T, ca.vertcat(fx, fz))
            rows.append(gen[3:7])
        tau = ca.vertcat(*rows)
        nlp.constrain(f"torque_limits[{ph.index}]", ca.vertcat(tau - tau_max, -tau - tau_max), lb=-ca.inf, ub=0.0)
