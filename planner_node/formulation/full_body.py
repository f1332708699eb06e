"""Reference 2 of the paper's §3.2 (eq. 35): full-body dynamics collocation.

The node transcription of reference 1 (:func:`planner_node.formulation.collocation.build_collocation`)
with the joint-space equation of motion between two nodes instead of the CM dynamics, the joint
torques of each node interval as variables. The design notes: ``docs/planner.md``
("Reference 2").
"""
from __future__ import annotations

from typing import Any, Callable

import casadi as ca
import numpy as np

from bezier_leap.model import PlanarModel
from planner_node.formulation.collocation import IntervalDynamics, build_collocation
from planner_node.formulation.nlp import NlpBuilder
from planner_node.formulation.transcription import NodeState, PhaseTranscript, Transcription
from planner_node.initial import initial_state


def build(nlp: NlpBuilder, model: PlanarModel) -> Transcription:
    """Reference 2 of the task in ``nlp``."""
    return build_collocation(nlp, model, "full_body", _make_interval(model))


def _static_torque_guess(model: PlanarModel, feet: tuple[str, ...]) -> Callable[[dict], np.ndarray]:
    """Guess for τ: the joint rows of ``h(q0, 0) − Σ JᵀF`` with the GRF guess (weight shared
    equally, no horizontal force) — the torques that hold the initial posture (up to the torso
    row's residual)."""
    def fn(task):
        q0 = initial_state(task, model)[0]
        gen = model.gravity_forces_np(q0).copy()
        for f in feet:
            gen -= model.foot_jacobian_np(q0, f).T @ np.array([0.0, model.mass * model.gravity / len(feet)])
        return gen[3:7]
    return fn


def _make_interval(model: PlanarModel) -> IntervalDynamics:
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


__all__ = ["build"]
