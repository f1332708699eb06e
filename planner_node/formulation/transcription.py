"""What every formulation exposes to the shared constraint and cost pieces.

A *transcription* turns a task into decision variables and dynamics constraints. The three
formulations (the proposed closed-form-GRF method and the two §3.2 references) differ only there;
bounds, targets, transitions checks and costs are written once against this interface:

* per phase: its type, stance feet, swing joints, duration symbol ``T``, absolute start ``t0``;
* node states ``(t, q, dq)`` as CasADi expressions (q in the CoM-base order of DESIGN.md §2);
* ``grf_samples[foot]``: the GRF values that the GRF bounds and friction cone apply to (control
  points of the Bézier curves for the proposed method, node values for the references);
* ``com_end``, ``l_end``, ``k_end``: CoM, linear and angular centroidal momentum at the phase end.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from bezier_leap.plan import LEG_JOINTS, STANCE_FEET, SWING_JOINTS

#: q index of each joint name
JOINT_INDEX = {"q_F1": 3, "q_F2": 4, "q_H1": 5, "q_H2": 6}
FOOT_JOINTS = {f: tuple(JOINT_INDEX[j] for j in js) for f, js in LEG_JOINTS.items()}


def stance_coordinates(phase_type: str) -> tuple[int, ...]:
    """q indices integrated node to node (not closed-form, not Bézier): the torso angle and the
    joints of the legs in contact (paper Table 2's "stance states"; the CoM is closed form)."""
    swing = {JOINT_INDEX[j] for j in SWING_JOINTS[phase_type]}
    return tuple(i for i in range(2, 7) if i not in swing)


@dataclass
class NodeState:
    t: Any  # absolute time [s] (expression of the durations)
    q: ca.SX  # 7x1
    dq: ca.SX  # 7x1


@dataclass
class PhaseTranscript:
    index: int
    type: str
    T: ca.SX  # duration [s]
    t0: Any  # absolute start time [s]
    nodes: list[NodeState] = field(default_factory=list)
    contacts: dict[str, ca.SX] = field(default_factory=dict)  # foot -> 2x1 [m]
    grf_samples: dict[str, list[tuple[ca.SX, ca.SX]]] = field(default_factory=dict)
    grf_nodes: dict[str, list[tuple[ca.SX, ca.SX]]] = field(default_factory=dict)  # GRF at each node
    swing: dict[str, ca.SX] = field(default_factory=dict)  # joint -> Bézier coefficients (proposed)
    grf_coeffs: dict[str, tuple[ca.SX, ca.SX]] = field(default_factory=dict)  # proposed only
    com_end: ca.SX | None = None
    l_end: ca.SX | None = None
    k_end: ca.SX | None = None
    lands: str | None = None  # foot that touches down at the end (aerial phases)
    impulse: dict[str, ca.SX] = field(default_factory=dict)  # impact at this phase's start
    export: dict[str, Any] = field(default_factory=dict)  # formulation-specific values for the plan

    @property
    def stance(self) -> tuple[str, ...]:
        return STANCE_FEET[self.type]

    @property
    def swing_joints(self) -> tuple[str, ...]:
        return SWING_JOINTS[self.type]


@dataclass
class Transcription:
    formulation: str
    model: Any
    q0: ca.SX  # 7x1 parameter
    dq0: ca.SX  # 7x1 parameter
    phases: list[PhaseTranscript] = field(default_factory=list)

    @property
    def mass(self) -> float:
        return self.model.mass

    def all_nodes(self):
        """(phase, node index, NodeState) over all phases."""
        for ph in self.phases:
            for i, n in enumerate(ph.nodes):
                yield ph, i, n


def phase_contacts(model: Any, ph: PhaseTranscript, prev: PhaseTranscript | None,
                   q_first: ca.SX) -> tuple[dict[str, ca.SX], list[str]]:
    """Contact points of phase ``ph`` starting in configuration ``q_first``, and the feet that
    touch down at its start: a foot already in stance keeps its point; a new one (and every foot
    of the first phase) is where the configuration puts it."""
    if prev is None:
        return {f: model.foot_position(q_first, f) for f in ph.stance}, []
    new_feet = [f for f in ph.stance if f not in prev.stance]
    contacts = {f: prev.contacts[f] if f in prev.stance else model.foot_position(q_first, f) for f in ph.stance}
    return contacts, new_feet


def node_basis(n_nodes: int, degree: int) -> np.ndarray:
    """Bernstein basis of ``degree`` at the n_nodes equidistant normalized node times (N x d+1)."""
    from bezier_leap import bezier

    s = np.linspace(0.0, 1.0, n_nodes)
    return np.vstack([bezier.bernstein_basis(degree, si) for si in s])


def at_nodes(coeffs: ca.SX, n_nodes: int) -> ca.SX:
    """Values of a Bézier curve (coefficients column) at the equidistant nodes (N x 1)."""
    return ca.mtimes(ca.DM(node_basis(n_nodes, coeffs.numel() - 1)), coeffs)
