"""Reference 1 of the paper's §3.2 (eq. 34): centroidal-momentum dynamics with the GRF as a free
value at every node — no closed form, the CM is the forward-Euler integral of coarse node GRFs.

The node transcription is :func:`planner_node.formulation.collocation.build_collocation`; this
module adds the CM dynamics rows between two nodes (:func:`cm_interval`). The design notes:
``docs/planner.md`` ("Reference 1").
"""
from __future__ import annotations

from typing import Any

import casadi as ca

from bezier_leap.model import PlanarModel
from planner_node.formulation.collocation import angular_momentum, build_collocation
from planner_node.formulation.nlp import NlpBuilder
from planner_node.formulation.transcription import NodeState, PhaseTranscript, Transcription


def build(nlp: NlpBuilder, model: PlanarModel) -> Transcription:
    """Reference 1 of the task in ``nlp``."""
    return build_collocation(nlp, model, "cm_collocation", cm_interval)


def cm_interval(nlp: NlpBuilder, model: PlanarModel, ph: PhaseTranscript, i: int, a: NodeState, b: NodeState,
                forces: dict[str, ca.SX], h: Any) -> None:
    """Eq. 34b between nodes i and i+1: forward-Euler CM dynamics on the node momenta."""
    m, g = model.mass, model.gravity
    fsum = sum(forces.values(), ca.SX.zeros(2))
    linear = m * (b.dq[0:2] - a.dq[0:2]) - h * (fsum - ca.vertcat(0.0, m * g))
    r = a.q[0:2]
    torque = sum(((ph.contacts[f][0] - r[0]) * F[1] - (ph.contacts[f][1] - r[1]) * F[0] for f, F in forces.items()),
                 ca.SX(0.0))
    angular = (angular_momentum(model, b.q, b.dq) - angular_momentum(model, a.q, a.dq)) - h * torque
    nlp.constrain(f"cm_dynamics[{ph.index}][{i + 1}]", ca.vertcat(linear, angular))


__all__ = ["build", "cm_interval"]
