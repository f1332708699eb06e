"""Joint torques implied by the plan within ``±bounds.torque`` [N m] (beyond the paper, whose
Remark 2 leaves torques out): at every node interval, by inverse dynamics of the node states,
``τ = [D(q_i) q̈_i + h(q_i, q̇_i) − Σ J_f(q_i)ᵀ F_f(t_i)]_joints`` with ``q̈_i = (q̇_{i+1} − q̇_i)/h``
— the same torques the self-check reports, written in the model's Newton–Euler form
(``PlanarModel.joint_torques``), whose graph and Hessian are much smaller than the mass
matrix's. Active when ``bounds.torque > 0`` (0: not bounded, only reported)."""
from __future__ import annotations

import casadi as ca
from bezier_leap.model import FEET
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
            if ph.com_accel is not None:  # the same value with a graph that stays within the phase
                ddq = ca.vertcat(ph.com_accel[i], ddq[2:7])
            forces = {f: ca.vertcat(*ph.grf_nodes[f][i]) if f in ph.stance else ca.SX.zeros(2)
                      for f in FEET}
            rows.append(model.joint_torques(q, dq, ddq, forces["front"], forces["hind"]))
        tau = ca.vertcat(*rows)
        nlp.constrain(f"torque_limits[{ph.index}]", ca.vertcat(tau - tau_max, -tau - tau_max), lb=-ca.inf, ub=0.0)
