"""What every formulation exposes to the shared constraint and cost pieces, and the building
blocks every formulation uses to make it.

A *transcription* turns a task into decision variables and dynamics constraints. The
formulations differ only there; bounds, targets, transition checks and costs are written once
against :class:`Transcription` (the interface is described in ``docs/planner.md``). The helpers
below — a phase's duration variable and landing foot, the initial-state parameters, coordinate
bounds, contact points and the touchdown impact map — are the parts of a transcription that
every formulation builds the same way.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import casadi as ca
import numpy as np

from bezier_leap.model import PlanarModel
from bezier_leap.plan import JOINT_NAMES, Q_NAMES, STANCE_FEET, SWING_JOINTS
from planner_node.formulation.centroidal import angular_momentum
from planner_node.formulation.nlp import NlpBuilder
from planner_node.initial import initial_state

#: q index of each joint name (q in the CoM-base order of ``docs/model.md``)
JOINT_INDEX = {name: Q_NAMES.index(name) for name in JOINT_NAMES}


def stance_coordinates(phase_type: str) -> tuple[int, ...]:
    """q indices integrated node to node (not closed-form, not Bézier): the torso angle and the
    joints of the legs in contact (paper Table 2's "stance states"; the CoM is closed form)."""
    swing = {JOINT_INDEX[j] for j in SWING_JOINTS[phase_type]}
    return tuple(i for i in range(2, 7) if i not in swing)


@dataclass
class NodeState:
    """The state at one node, as CasADi expressions of the decision variables."""

    t: Any  # absolute time [s] (expression of the durations)
    q: ca.SX  # 7x1
    dq: ca.SX  # 7x1


@dataclass
class PhaseTranscript:
    """One phase of a transcription: what the constraint and cost pieces read."""

    index: int
    type: str
    T: ca.SX  # duration [s]
    t0: Any  # absolute start time [s]
    nodes: list[NodeState] = field(default_factory=list)
    contacts: dict[str, ca.SX] = field(default_factory=dict)  # foot -> 2x1 [m]
    # foot -> (F_x, F_z) [N] the GRF bounds and the friction cone apply to: the Bézier control
    # points (proposed) or the node values (references)
    grf_samples: dict[str, list[tuple[ca.SX, ca.SX]]] = field(default_factory=dict)
    grf_nodes: dict[str, list[tuple[ca.SX, ca.SX]]] = field(default_factory=dict)  # GRF at each node
    swing: dict[str, ca.SX] = field(default_factory=dict)  # joint -> Bézier coefficients (proposed)
    grf_coeffs: dict[str, tuple[ca.SX, ca.SX]] = field(default_factory=dict)  # proposed only
    com_end: ca.SX | None = None  # CoM at the phase end, 2x1 [m]
    # CoM acceleration over each node interval, 2x1 [m/s²], equal to the node velocities' forward
    # difference but written from this phase's forces alone (proposed); None: use the difference
    com_accel: list[ca.SX] | None = None
    l_end: ca.SX | None = None  # linear centroidal momentum at the phase end, 2x1 [kg m/s]
    k_end: ca.SX | None = None  # angular centroidal momentum at the phase end [kg m²/s]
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
    """A task transcribed by one formulation: the initial-state parameters and the phases."""

    formulation: str
    model: PlanarModel
    q0: ca.SX  # 7x1 parameter
    dq0: ca.SX  # 7x1 parameter
    phases: list[PhaseTranscript] = field(default_factory=list)
    #: x_com [m] that distances are measured from: the initial CoM, or for a re-plan the
    #: original plan's initial CoM (a parameter; see :func:`distance_origin`)
    origin_x: Any = None

    @property
    def mass(self) -> float:
        return self.model.mass

    @property
    def x_origin(self) -> Any:
        """x_com [m] the travelled distance is measured from."""
        return self.q0[0] if self.origin_x is None else self.origin_x


# --------------------------------------------------------------------------------------------
# building blocks every formulation uses


def open_phase(nlp: NlpBuilder, types: list[str], k: int, t_start: Any) -> tuple[PhaseTranscript, int]:
    """Phase k's transcript (type, duration variable, start time, landing foot) and its number of
    nodes, recorded as structure."""
    N = nlp.structural_fn(f"phases.{k}.nodes", lambda t, k=k: t["phases"][k].get("nodes", t["nodes"]))
    lands = landing_foot(types, k, nlp.structural(f"phases.{k}.lands"))
    return PhaseTranscript(index=k, type=types[k], T=duration_variable(nlp, k), t0=t_start, lands=lands), N


def initial_state_parameters(nlp: NlpBuilder, model: PlanarModel) -> tuple[ca.SX, ca.SX]:
    """The parameters ``q0`` and ``dq0`` (7x1 each), filled from the task's initial state (for
    a re-plan: the measured state, see :func:`planner_node.initial.initial_state`)."""
    q0 = nlp.parameter("q0", 7, lambda task: initial_state(task, model)[0])
    dq0 = nlp.parameter("dq0", 7, lambda task: initial_state(task, model)[1])
    return q0, dq0


def start_feet(nlp: NlpBuilder) -> list[str] | None:
    """For a re-plan task (a task with a ``start``, see :mod:`planner_node.replan_task`): the
    stance feet whose contact points are parameters; None for a task that starts at rest on the
    ground (its contact points are where the initial posture puts the feet). Recorded as
    structure."""
    return nlp.structural_fn("start.contacts", lambda t: sorted(t["start"]["contacts"]) if "start" in t else None)


def first_phase_contacts(nlp: NlpBuilder, model: PlanarModel, ph: PhaseTranscript, q0: ca.SX) -> dict[str, ca.SX]:
    """Contact points of the first phase: where the initial configuration puts the stance
    feet, or, for a re-plan, parameters (the measured contact points, 2x1 each [m])."""
    feet = start_feet(nlp)
    if feet is None:
        return phase_contacts(model, ph, None, q0)[0]
    return {f: nlp.parameter(f"start.contact.{f}", 2, lambda t, f=f: t["start"]["contacts"][f]) for f in feet}


def distance_origin(nlp: NlpBuilder, tr: "Transcription") -> None:
    """For a re-plan, the x_com distances are measured from (the original plan's initial CoM)
    becomes a parameter; a task that starts at rest measures from its own initial state."""
    if start_feet(nlp) is not None:
        tr.origin_x = nlp.parameter("start.x_origin", 1, lambda t: t["start"]["x_origin"])


def first_step_bounds(lb: Callable[[dict], list[float]], ub: Callable[[dict], list[float]],
                      coords: tuple[int, ...], integrated: list[int], n_nodes: int
                      ) -> tuple[Callable[[dict], list[float]], Callable[[dict], list[float]]]:
    """Bounds of node 1 of a re-plan's first phase (coordinates ``coords``). Its forward-Euler
    coordinates (``integrated``) are fixed by the measured state, ``q1 = q0 + h q̇0`` for the
    step h the duration gives: a task bound that the measured state already crosses cannot hold
    there. Their bounds are widened to include ``q0 + h q̇0`` for every step up to the longest
    (the phase's maximum duration); the task's bounds hold again from node 2 on, which the plan
    does control. The other coordinates keep the task's bounds."""
    def widen(side: int) -> Callable[[dict], list[float]]:
        def fn(t: dict) -> list[float]:
            out = list((lb if side == 0 else ub)(t))
            q0, dq0 = t["start"]["q"], t["start"]["dq"]
            h = t["phases"][0]["duration"]["max"] / (n_nodes - 1)
            for a, idx in enumerate(coords):
                if idx in integrated:
                    reach = (q0[idx], q0[idx] + h * dq0[idx])
                    out[a] = min(out[a], *reach) if side == 0 else max(out[a], *reach)
            return out
        return fn
    return widen(0), widen(1)


def angular_momentum_row(model: PlanarModel, q: ca.SX, dq: ca.SX, lean: bool) -> ca.SX:
    """The centroidal angular momentum ``k = A_k(q) q̇`` [kg m²/s].

    ``lean``: the same quantity from the body coordinates only
    (:func:`planner_node.formulation.centroidal.angular_momentum`). The angular momentum about the
    CoM does not depend on where the CoM is or how fast it moves, but the model's ``A_k`` row is an
    expression of all seven coordinates whose CoM terms cancel only numerically; with the CoM being
    the closed-form (GRF-dependent) curve, those terms couple every node with every GRF coefficient
    in the Hessian."""
    if not lean:
        return ca.mtimes(model.centroidal_matrix(q)[0, :], dq)
    return angular_momentum(model, q[2:], dq[2:])


def landing_foot(types: list[str], k: int, lands: str | None) -> str | None:
    """The foot that touches down at the end of phase k: the contact the next phase adds (None if
    it adds none); after the last phase, the task's ``lands``."""
    if k + 1 < len(types):
        new = [f for f in STANCE_FEET[types[k + 1]] if f not in STANCE_FEET[types[k]]]
        return new[0] if new else None
    return lands


def duration_variable(nlp: NlpBuilder, k: int) -> ca.SX:
    """Phase k's duration ``T[k]`` [s], a decision variable within the task's duration bounds."""
    return nlp.variable(f"T[{k}]", 1,
                        lb=lambda t, k=k: t["phases"][k]["duration"]["min"],
                        ub=lambda t, k=k: t["phases"][k]["duration"]["max"],
                        guess=lambda t, k=k: t["phases"][k]["duration"]["guess"])


def joint_range(model: PlanarModel, idx: int) -> tuple[float, float]:
    """The range [rad] of the joint at q index ``idx`` (3, 5: hips; 4, 6: knees)."""
    p = model.params
    return p.hip_range if idx in (3, 5) else p.knee_range


def coordinate_bounds(model: PlanarModel, indices: tuple[int, ...]
                      ) -> tuple[Callable[[dict], list[float]], Callable[[dict], list[float]]]:
    """Bounds [rad] of the body coordinates ``indices`` as functions of the task: the torso
    (index 2) from the task, the joints from the model."""
    ranges = [None if i == 2 else joint_range(model, i) for i in indices]  # read at every solve

    def lb(task):
        lo = math.radians(task["bounds"]["torso_deg"][0])
        return [lo if r is None else r[0] for r in ranges]

    def ub(task):
        hi = math.radians(task["bounds"]["torso_deg"][1])
        return [hi if r is None else r[1] for r in ranges]
    return lb, ub


def phase_contacts(model: PlanarModel, ph: PhaseTranscript, prev: PhaseTranscript | None,
                   q_first: ca.SX) -> tuple[dict[str, ca.SX], list[str]]:
    """Contact points of phase ``ph`` starting in configuration ``q_first``, and the feet that
    touch down at its start: a foot already in stance keeps its point; a new one (and every foot
    of the first phase) is where the configuration puts it."""
    if prev is None:
        return {f: model.foot_position(q_first, f) for f in ph.stance}, []
    new_feet = [f for f in ph.stance if f not in prev.stance]
    contacts = {f: prev.contacts[f] if f in prev.stance else model.foot_position(q_first, f) for f in ph.stance}
    return contacts, new_feet


def touchdown_impact(nlp: NlpBuilder, model: PlanarModel, ph: PhaseTranscript, q: ca.SX, dq_minus: ca.SX,
                     l_minus: ca.SX, k_minus: ca.SX, contacts: dict[str, ca.SX],
                     new_feet: list[str]) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Touchdown of ``new_feet`` at the start of phase ``ph`` (the inelastic impact map, paper
    eq. 19–20): returns (dq⁺ 7x1, l⁺ 2x1, k⁺).

    Variables: the post-impact body velocities and the impulse Λ of every foot in contact after
    the impact (feet already in stance may take an impulse too). With the CoM as base the mass
    matrix is block diagonal (m I₂ for the CoM), so the impact map's CoM rows say
    ``l⁺ = l⁻ + ΣΛ`` and its body rows ``D_bb (q̇_b⁺ − q̇_b⁻) = Σ J_bᵀ Λ``; the feet in contact stop:
    ``J q̇⁺ = 0``. The angular momentum changes by ``Σ (c − r) × Λ``.
    """
    k = ph.index
    m = model.mass
    dqb = nlp.variable(f"dq_impact[{k}]", 5, lb=lambda t: -t["bounds"]["joint_velocity"] * 3,
                       ub=lambda t: t["bounds"]["joint_velocity"] * 3)
    impulses = {}
    for f in ph.stance:
        lam = nlp.variable(f"impulse[{k}].{f}", 2, lb=[-np.inf, 0.0], ub=[np.inf, np.inf])
        impulses[f] = lam
        mu = nlp.shared_parameter("friction", 1, lambda t: t["bounds"]["grf"]["friction"])
        nlp.constrain(f"impulse_cone[{k}].{f}", ca.vertcat(lam[0] - mu * lam[1], -lam[0] - mu * lam[1]),
                      lb=-np.inf, ub=0.0)
    lam_sum = sum((impulses[f] for f in ph.stance), ca.SX.zeros(2))
    l_plus = l_minus + lam_sum
    r = q[0:2]
    k_plus = k_minus + sum((contacts[f][0] - r[0]) * impulses[f][1] - (contacts[f][1] - r[1]) * impulses[f][0]
                           for f in ph.stance)
    dq_plus = ca.vertcat(l_plus / m, dqb)
    D = model.mass_matrix(q)
    rhs = sum((ca.mtimes(model.foot_jacobian(q, f)[:, 2:].T, impulses[f]) for f in ph.stance), ca.SX.zeros(5))
    nlp.constrain(f"impact_map[{k}]", ca.mtimes(D[2:, 2:], dqb - dq_minus[2:]) - rhs)
    for f in ph.stance:
        nlp.constrain(f"impact_contact_velocity[{k}].{f}", ca.mtimes(model.foot_jacobian(q, f), dq_plus))
    for f in new_feet:
        # the foot arrives on the ground (z = 0) moving down
        nlp.constrain(f"touchdown_height[{k}].{f}", contacts[f][1])
        nlp.constrain(f"touchdown_descending[{k}].{f}", ca.mtimes(model.foot_jacobian(q, f)[1, :], dq_minus),
                      lb=-np.inf, ub=0.0)
    ph.impulse = impulses
    return dq_plus, l_plus, k_plus
