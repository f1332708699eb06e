"""Reference 2 of the paper's §3.2 (eq. 35): full-body dynamics collocation.

The same node transcription as reference 1 (:mod:`planner_node.formulation.cm_collocation`: the
full state ``q[i], q̇[i]`` at every node, the GRF of each stance foot at every node, durations,
bounds, transitions), with the joint-space equation of motion instead of the CM dynamics::

    q[i+1]  = q[i]  + h q̇[i]                                              (35a)
    q̇[i+1] = q̇[i] + h f(q[i], q̇[i], F[i], τ[i])                          (35b)
    f = D(q)⁻¹ (Sᵀ τ + Σ_feet J_footᵀ(q) F_foot − h(q, q̇))                 (D q̈ + h = Sᵀτ + Σ JᵀF)

* the joint torques ``τ[i]`` (4: F1, F2, H1, H2) are node variables on the intervals
  ``i = 0 … N−2`` (a torque at the last node would act on nothing); not bounded (the proposed
  method does not bound torques either — ``bounds.torque`` is reported only);
* (35b) is imposed in the equivalent implicit form ``D(q[i]) (q̇[i+1] − q̇[i]) −
  h (Sᵀτ[i] + Σ JᵀF[i] − h(q[i], q̇[i])) = 0`` (7 rows): the same equations, no symbolic
  ``D⁻¹`` in the NLP;
* contact at the **velocity level**: ``J(q[i]) q̇[i] = 0`` at every node (as in reference 1 and
  the proposed method). With forward Euler this is the discrete counterpart of the
  acceleration-level condition ``J q̈ + J̇ q̇ = 0`` and, unlike it, cannot let the foot velocity
  drift; positions drift by the Euler error in both formulations;
* in CoM coordinates the first two rows of the EoM are ``m r̈ = ΣF − m g``: the CoM update is
  exactly reference 1's; the torso row is the linearized (``D(q[i])``) momentum balance where
  reference 1 differences ``A_k q̇`` exactly, and the joint rows define ``τ``.

Implied controls between nodes: ``F[i]`` and ``τ[i]`` held on ``[t_i, t_{i+1})`` (zero-order
hold, as forward Euler integrates them).
"""
from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from planner_node.formulation.cm_collocation import build_collocation, export_expressions, plan_phases  # noqa: F401
from planner_node.formulation.nlp import NlpBuilder
from planner_node.formulation.transcription import NodeState, PhaseTranscript, Transcription


def build(nlp: NlpBuilder, model: Any) -> Transcription:
    return build_collocation(nlp, model, "full_body", _make_interval(model))


def _static_torque_guess(model: Any, feet: tuple[str, ...]):
    """Guess for τ: the joint rows of ``h(q0, 0) − Σ JᵀF`` with the GRF guess (weight shared
    equally, no horizontal force) — the torques that hold the initial posture (up to the torso
    row's residual)."""
    def fn(task):
        from planner_node.initial import initial_state

        q0 = initial_state(task, model)[0]
        gen = model.gravity_forces_np(q0).copy()
        for f in feet:
            gen -= model.foot_jacobian_np(q0, f).T @ np.array([0.0, model.mass * model.gravity / len(feet)])
        return gen[3:7]
    return fn


def _make_interval(model: Any):
    S_T = ca.DM(model.S.T)

    def interval(nlp: NlpBuilder, model: Any, ph: PhaseTranscript, i: int, a: NodeState, b: NodeState,
                 forces: dict[str, ca.SX], h: Any) -> None:
        k = ph.index
        tau = nlp.variable(f"tau[{k}][{i}]", 4, guess=_static_torque_guess(model, ph.stance))
        gen = ca.mtimes(S_T, tau) - model.bias_forces(a.q, a.dq)
        for f, F in forces.items():
            gen = gen + ca.mtimes(model.foot_jacobian(a.q, f).T, F)
        nlp.constrain(f"eom[{k}][{i + 1}]", ca.mtimes(model.mass_matrix(a.q), b.dq - a.dq) - h * gen)
        taus = ph.export.setdefault("_tau_list", [])
        taus.append(tau.T)
        ph.export["tau"] = ca.vertcat(*taus)  # (N−1) x 4, rows = intervals
    return interval


__all__ = ["build", "plan_phases", "export_expressions"]
